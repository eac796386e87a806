//! Mission files: the paper's product description (Listing 1) in YAML.
//!
//! This module turns a YAML file into a typed [`Mission`] and reports every structural
//! problem it can see without the knowledge base (unknown keys, undeclared parts,
//! attachments with fewer than two parts, relations naming unknown ids, duplicate ids).
//! Resolving part-type and attachment-type names is the KB layer's job
//! ([`crate::kb`]), since those names are data.
//!
//! Accepted forms (see the README for the full format):
//!
//! ```yaml
//! name: paper-example          # optional; defaults to the file stem
//! parts:
//!   pA: plain-tile             # id: part type
//!   pB: {type: screw0, placement: {x: 25, y: 25, z: 10}}   # with its pose (see below)
//! attachments:
//!   a0: pA, pC                 # comma-separated parts (the paper's form)
//!   a1: [pB, pC]               # a YAML list
//!   a2: {parts: [pB, pD], type: screwing, approach: -z}
//! relations:
//!   blocked-by:
//!     a1: pA                   # one part or a list of parts
//!   stability-dependence:
//!     - [a1, a2]               # groups of attachment ids
//! placements:                  # poses in the assembly frame, beside or instead of
//!   pA: {z: 10}                # `placement:` in a part's map form
//! ```
//!
//! A placement is a map of `x y z` (mm) and `qx qy qz qw` (a unit quaternion); omitted
//! components are 0 (`qw` 1), so `{z: 10}` is a translation.
//!
//! The first part of an attachment is its *moving part*, the one brought to the others.

pub mod yaml;

use std::collections::HashMap;

use thiserror::Error;

use crate::diag::{Diagnostic, Location};
use yaml::{Node, Pos, YamlLimits};

/// A value with the place it was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Spanned<T> {
    pub value: T,
    pub loc: Location,
}

/// A parsed, structurally valid mission.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    /// IRI-safe name: the `name:` key or the file stem.
    pub name: String,
    /// The file as the user named it.
    pub file: String,
    pub parts: Vec<PartDecl>,
    pub attachments: Vec<AttachmentDecl>,
    pub blocked_by: Vec<BlockedBy>,
    pub stability_groups: Vec<StabilityGroup>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PartDecl {
    pub id: Spanned<String>,
    /// The part type as written (resolved against the KB by [`crate::kb`]).
    pub part_type: Spanned<String>,
    /// Where the part ends up in the assembly frame, if stated.
    pub placement: Option<Placement>,
}

/// A part's pose in the assembly frame, as written: the components given (in the order
/// of [`Placement::KEYS`]), each with its place; omitted ones take [`Placement::DEFAULTS`].
/// The quaternion is checked to be a unit quaternion within [`Placement::UNIT_TOLERANCE`].
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    pub components: Vec<(&'static str, Spanned<f64>)>,
    /// The placement map itself.
    pub loc: Location,
}

impl Placement {
    pub const KEYS: &'static [&'static str] = &["x", "y", "z", "qx", "qy", "qz", "qw"];
    pub const DEFAULTS: [f64; 7] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    /// How far the quaternion's norm may be from 1.
    pub const UNIT_TOLERANCE: f64 = 1e-3;
    /// The largest translation component (mm): 1 km.
    pub const MAX_OFFSET: f64 = 1e6;

    /// `[x, y, z, qx, qy, qz, qw]` with the defaults filled in.
    pub fn values(&self) -> [f64; 7] {
        let mut v = Self::DEFAULTS;
        for (k, c) in &self.components {
            if let Some(i) = Self::KEYS.iter().position(|x| x == k) {
                v[i] = c.value;
            }
        }
        v
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct AttachmentDecl {
    pub id: Spanned<String>,
    /// The parts in the order written; the first is the moving part.
    pub parts: Vec<Spanned<String>>,
    /// The attachment type as written (`screwing`, `cylindrical-insertion`, ...), if stated.
    pub kind: Option<Spanned<String>>,
    pub approach: Option<Spanned<Direction>>,
    /// The mates the mission names (`mates: [[peg4/body, board/hole-4]]`): the moving
    /// part's feature, then a passive part's; checked by the rules instead of chosen.
    pub mates: Vec<MateDecl>,
}

/// One declared mate: `[moving-part/feature, passive-part/feature]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MateDecl {
    pub moving: FeatureRef,
    pub passive: FeatureRef,
}

/// `part/feature` as written in a `mates:` pair; `feature` is the feature's local name,
/// with or without its part type's name and a dash before it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureRef {
    pub part: String,
    pub feature: String,
    pub loc: Location,
}

#[derive(Debug, Clone, PartialEq)]
pub struct BlockedBy {
    pub attachment: Spanned<String>,
    pub part: Spanned<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct StabilityGroup {
    pub members: Vec<Spanned<String>>,
    pub loc: Location,
}

/// One of the six axis directions of the assembly frame (see docs/VOCABULARY.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    PosX,
    NegX,
    PosY,
    NegY,
    PosZ,
    NegZ,
}

impl Direction {
    /// Words a mission may write, and the direction each means.
    pub const WORDS: &'static [(&'static str, Direction)] = &[
        ("+x", Direction::PosX),
        ("-x", Direction::NegX),
        ("+y", Direction::PosY),
        ("-y", Direction::NegY),
        ("+z", Direction::PosZ),
        ("-z", Direction::NegZ),
        ("x", Direction::PosX),
        ("y", Direction::PosY),
        ("z", Direction::PosZ),
        ("front", Direction::PosY),
        ("back", Direction::NegY),
        ("left", Direction::PosX),
        ("right", Direction::NegX),
        ("top", Direction::NegZ),
        ("bottom", Direction::PosZ),
    ];

    pub fn parse(word: &str) -> Option<Direction> {
        let w = word.trim().to_ascii_lowercase();
        Self::WORDS.iter().find(|(k, _)| *k == w).map(|(_, d)| *d)
    }

    /// The local name of the `asm:Direction` individual.
    pub fn local_name(self) -> &'static str {
        match self {
            Direction::PosX => "posX",
            Direction::NegX => "negX",
            Direction::PosY => "posY",
            Direction::NegY => "negY",
            Direction::PosZ => "posZ",
            Direction::NegZ => "negZ",
        }
    }

    pub fn vector(self) -> [i32; 3] {
        match self {
            Direction::PosX => [1, 0, 0],
            Direction::NegX => [-1, 0, 0],
            Direction::PosY => [0, 1, 0],
            Direction::NegY => [0, -1, 0],
            Direction::PosZ => [0, 0, 1],
            Direction::NegZ => [0, 0, -1],
        }
    }
}

/// Everything that can be wrong with a mission file on its own.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum MissionError {
    #[error("YAML syntax: {message}")]
    Yaml { loc: Location, message: String },
    /// More YAML nodes than `--max-yaml-nodes` allows (a limit: exit 3).
    #[error("YAML too large: {message}")]
    YamlTooLarge {
        loc: Location,
        message: String,
        limit: usize,
    },
    #[error("{message}")]
    Shape {
        loc: Location,
        message: String,
        hint: String,
    },
    #[error("unknown key `{key}` in {section}")]
    UnknownKey {
        loc: Location,
        key: String,
        section: &'static str,
        known: &'static [&'static str],
    },
    #[error("duplicate {what} `{id}` (first declared at {first})")]
    Duplicate {
        loc: Location,
        what: &'static str,
        id: String,
        first: Location,
    },
    #[error("invalid id `{id}`")]
    InvalidId { loc: Location, id: String },
    #[error("{context} names part `{part}`, which is not declared under `parts:`")]
    UnknownPart {
        loc: Location,
        part: String,
        context: String,
        known: Vec<String>,
    },
    #[error(
        "{context} names attachment `{attachment}`, which is not declared under `attachments:`"
    )]
    UnknownAttachment {
        loc: Location,
        attachment: String,
        context: String,
        known: Vec<String>,
    },
    #[error("attachment `{id}` relates {}; an attachment needs at least two", crate::diag::count(*count, "part"))]
    TooFewParts {
        loc: Location,
        id: String,
        count: usize,
    },
    #[error("attachment `{id}` lists part `{part}` twice")]
    RepeatedPart {
        loc: Location,
        id: String,
        part: String,
    },
    #[error("unknown approach direction `{word}`")]
    UnknownDirection { loc: Location, word: String },
    #[error("a stability-dependence group needs at least two attachments, this one has {count}")]
    SmallGroup { loc: Location, count: usize },
    #[error("{message}")]
    BadPlacement {
        loc: Location,
        message: String,
        hint: String,
    },
}

impl MissionError {
    pub fn location(&self) -> &Location {
        match self {
            MissionError::Yaml { loc, .. }
            | MissionError::YamlTooLarge { loc, .. }
            | MissionError::Shape { loc, .. }
            | MissionError::UnknownKey { loc, .. }
            | MissionError::Duplicate { loc, .. }
            | MissionError::InvalidId { loc, .. }
            | MissionError::UnknownPart { loc, .. }
            | MissionError::UnknownAttachment { loc, .. }
            | MissionError::TooFewParts { loc, .. }
            | MissionError::RepeatedPart { loc, .. }
            | MissionError::UnknownDirection { loc, .. }
            | MissionError::SmallGroup { loc, .. }
            | MissionError::BadPlacement { loc, .. } => loc,
        }
    }

    fn code(&self) -> &'static str {
        match self {
            MissionError::Yaml { .. } => "yaml-syntax",
            MissionError::YamlTooLarge { .. } => "yaml-too-large",
            MissionError::Shape { .. } => "mission-shape",
            MissionError::UnknownKey { .. } => "unknown-key",
            MissionError::Duplicate { .. } => "duplicate-id",
            MissionError::InvalidId { .. } => "invalid-id",
            MissionError::UnknownPart { .. } => "unknown-part",
            MissionError::UnknownAttachment { .. } => "unknown-attachment",
            MissionError::TooFewParts { .. } => "too-few-parts",
            MissionError::RepeatedPart { .. } => "repeated-part",
            MissionError::UnknownDirection { .. } => "unknown-direction",
            MissionError::SmallGroup { .. } => "small-stability-group",
            MissionError::BadPlacement { .. } => "bad-placement",
        }
    }

    fn hint(&self) -> String {
        match self {
            MissionError::Yaml { .. } => {
                "fix the YAML syntax at this position (indentation, a missing `:` or bracket)"
                    .into()
            }
            MissionError::YamlTooLarge { limit, .. } => format!(
                "raise the limit with --max-yaml-nodes N (above {limit}) if the file is meant to be this large"
            ),
            MissionError::Shape { hint, .. } | MissionError::BadPlacement { hint, .. } => {
                hint.clone()
            }
            MissionError::UnknownKey { key, known, .. } => {
                let known: Vec<String> = known.iter().map(|s| s.to_string()).collect();
                suggest(key, &known, "known keys")
            }
            MissionError::Duplicate { what, .. } => {
                format!("give each {what} its own id, or remove one of the two")
            }
            MissionError::InvalidId { .. } => {
                "ids start with a letter or `_` and use letters, digits, `_` and `-`".into()
            }
            MissionError::UnknownPart { part, known, .. } => suggest(part, known, "declared parts"),
            MissionError::UnknownAttachment {
                attachment, known, ..
            } => suggest(attachment, known, "declared attachments"),
            MissionError::TooFewParts { .. } => "list the parts it joins, e.g. `a0: pA, pC`".into(),
            MissionError::RepeatedPart { .. } => "list each part once".into(),
            MissionError::UnknownDirection { word, .. } => {
                let words: Vec<String> = Direction::WORDS
                    .iter()
                    .map(|(w, _)| w.to_string())
                    .collect();
                suggest(word, &words, "directions")
            }
            MissionError::SmallGroup { .. } => {
                "list the attachments done (almost) together, e.g. `- [a7, a8]`".into()
            }
        }
    }
}

impl From<&MissionError> for Diagnostic {
    fn from(e: &MissionError) -> Diagnostic {
        Diagnostic::error(e.code(), e.to_string())
            .at(e.location().clone())
            .hint(e.hint())
    }
}

/// The known names closest to `word` (at most three), best first.
pub fn closest<'k>(word: &str, known: &'k [String]) -> Vec<&'k String> {
    let local = |s: &str| s.rsplit(':').next().unwrap_or(s).to_lowercase();
    let w = local(word);
    let mut scored: Vec<(f64, &String)> = known
        .iter()
        .map(|k| (strsim::normalized_damerau_levenshtein(&w, &local(k)), k))
        .filter(|(s, _)| *s >= 0.6)
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(b.1)));
    scored.into_iter().take(3).map(|(_, k)| k).collect()
}

/// "did you mean `x`?" for the closest names, or else `what: a, b, c ...`.
pub fn suggest(word: &str, known: &[String], what: &str) -> String {
    let close = closest(word, known);
    let quote = |v: &[&String]| {
        v.iter()
            .map(|k| format!("`{k}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match close.as_slice() {
        [] => {
            let mut listed: Vec<&String> = known.iter().collect();
            listed.sort();
            if listed.is_empty() {
                return format!("there are no {what}");
            }
            let more = if listed.len() > 12 {
                format!(" and {} more", listed.len() - 12)
            } else {
                String::new()
            };
            format!("{what}: {}{more}", quote(&listed[..listed.len().min(12)]))
        }
        [one] => format!("did you mean `{one}`?"),
        many => format!("did you mean one of {}?", quote(many)),
    }
}

/// Limits for reading a mission.
#[derive(Debug, Clone, Copy)]
pub struct MissionLimits {
    pub yaml: YamlLimits,
    /// The largest number of parts one attachment may relate.
    pub max_parts_per_attachment: usize,
}

impl Default for MissionLimits {
    fn default() -> Self {
        MissionLimits {
            yaml: YamlLimits::default(),
            max_parts_per_attachment: 10_000,
        }
    }
}

/// Parses a mission. `file` is the name used in messages (and for the default mission name).
pub fn parse_mission(file: &str, text: &str) -> Result<Mission, Vec<MissionError>> {
    parse_mission_with(file, text, MissionLimits::default())
}

pub fn parse_mission_with(
    file: &str,
    text: &str,
    limits: MissionLimits,
) -> Result<Mission, Vec<MissionError>> {
    match parse_mission_partial(file, text, limits) {
        (Some(m), errors) if errors.is_empty() => Ok(m),
        (_, errors) => Err(errors),
    }
}

/// Parses a mission and returns what could be read of it beside every error found.
/// With errors, the mission (`None` when the file is not YAML or is empty) is partial:
/// it holds every part that has a type and every attachment that has parts, even the
/// attachments with errors, so that the checks that need the knowledge base (the part
/// and attachment types) can run in the same pass and report their errors beside these
/// ([`crate::workspace::Workspace::load`]). A partial mission is never planned.
pub fn parse_mission_partial(
    file: &str,
    text: &str,
    limits: MissionLimits,
) -> (Option<Mission>, Vec<MissionError>) {
    let mut p = MissionParser {
        file: file.into(),
        errors: Vec::new(),
        rejected: Vec::new(),
        limits,
    };
    let root = match yaml::parse(text, limits.yaml) {
        Ok(Some(root)) => root,
        Ok(None) => {
            return (
                None,
                vec![MissionError::Shape {
                    loc: Location::new(file, 1, 1),
                    message: "the mission file is empty".into(),
                    hint: "a mission has at least `parts:` and `attachments:`".into(),
                }],
            );
        }
        Err(e) => {
            let loc = Location::new(file, e.pos.line, e.pos.column);
            return (
                None,
                vec![match e.kind {
                    yaml::YamlErrorKind::TooLarge { limit } => MissionError::YamlTooLarge {
                        loc,
                        message: e.message,
                        limit,
                    },
                    yaml::YamlErrorKind::Syntax => MissionError::Yaml {
                        loc,
                        message: e.message,
                    },
                }],
            );
        }
    };
    let mut mission = p.mission(&root);
    if !p.errors.is_empty() {
        mission.attachments.append(&mut p.rejected);
    }
    (Some(mission), p.errors)
}

/// The ids declared so far (parts or attachments), in file order, with a set for the
/// membership tests (a list scan per reference made a 10,000-part mission quadratic).
struct Known {
    list: Vec<String>,
    set: std::collections::HashSet<String>,
}

impl Known {
    fn new(list: Vec<String>) -> Known {
        let set = list.iter().cloned().collect();
        Known { list, set }
    }

    fn contains(&self, id: &String) -> bool {
        self.set.contains(id)
    }
}

struct MissionParser {
    /// The file's name, shared by every location in it.
    file: std::sync::Arc<str>,
    errors: Vec<MissionError>,
    /// The attachments with an error of their own (kept for the type checks of a
    /// partial mission).
    rejected: Vec<AttachmentDecl>,
    limits: MissionLimits,
}

const TOP_KEYS: &[&str] = &["name", "parts", "attachments", "relations", "placements"];
const RELATION_KEYS: &[&str] = &["blocked-by", "stability-dependence"];
const ATTACHMENT_KEYS: &[&str] = &["parts", "type", "approach", "mates"];
const PART_KEYS: &[&str] = &["type", "placement"];
const PLACEMENT_HINT: &str = "a placement is a map such as `{x: 0, y: 0, z: 10, qx: 0, qy: 0, qz: 0, qw: 1}` (mm and a unit quaternion; omitted components are 0, qw 1)";

impl MissionParser {
    fn loc(&self, pos: Pos) -> Location {
        Location::shared(self.file.clone(), pos.line, pos.column)
    }

    fn shape(&mut self, node: &Node, message: String, hint: &str) {
        self.errors.push(MissionError::Shape {
            loc: self.loc(node.pos()),
            message,
            hint: hint.into(),
        });
    }

    /// The entries of a map node; reports duplicate keys and non-scalar keys.
    fn entries<'n>(&mut self, node: &'n Node, section: &str) -> Vec<(Spanned<String>, &'n Node)> {
        let Node::Map { entries, .. } = node else {
            if !node.is_null() {
                self.shape(
                    node,
                    format!("`{section}` must be a map, found {}", node.kind()),
                    "write one `key: value` per line, indented under the section",
                );
            }
            return Vec::new();
        };
        let mut seen: HashMap<String, Location> = HashMap::new();
        let mut out = Vec::new();
        for (k, v) in entries {
            let Some(key) = k.as_str() else {
                self.shape(
                    k,
                    format!(
                        "a key in `{section}` must be a plain name, found {}",
                        k.kind()
                    ),
                    "use a name such as `pA` as the key",
                );
                continue;
            };
            let loc = self.loc(k.pos());
            if let Some(first) = seen.get(key) {
                self.errors.push(MissionError::Duplicate {
                    loc,
                    what: section_item(section),
                    id: key.to_string(),
                    first: first.clone(),
                });
                continue;
            }
            seen.insert(key.to_string(), loc.clone());
            out.push((
                Spanned {
                    value: key.to_string(),
                    loc,
                },
                v,
            ));
        }
        out
    }

    fn check_keys(
        &mut self,
        entries: &[(Spanned<String>, &Node)],
        section: &'static str,
        known: &'static [&'static str],
    ) {
        for (k, _) in entries {
            if !known.contains(&k.value.as_str()) {
                self.errors.push(MissionError::UnknownKey {
                    loc: k.loc.clone(),
                    key: k.value.clone(),
                    section,
                    known,
                });
            }
        }
    }

    fn check_id(&mut self, id: &Spanned<String>) -> bool {
        let ok = is_valid_id(&id.value);
        if !ok {
            self.errors.push(MissionError::InvalidId {
                loc: id.loc.clone(),
                id: id.value.clone(),
            });
        }
        ok
    }

    /// A scalar, or an error naming what was expected.
    fn scalar(&mut self, node: &Node, what: &str) -> Option<Spanned<String>> {
        match node {
            Node::Scalar { value, .. } if !node.is_null() => Some(Spanned {
                value: value.trim().to_string(),
                loc: self.loc(node.pos()),
            }),
            _ => {
                self.shape(
                    node,
                    format!("expected {what}, found {}", node.kind()),
                    &format!("write {what} here"),
                );
                None
            }
        }
    }

    /// A list of names: `a, b`, `[a, b]`, or a single `a`.
    fn name_list(&mut self, node: &Node, what: &str) -> Vec<Spanned<String>> {
        match node {
            Node::Scalar { value, pos, .. } if !node.is_null() => split_commas(value, *pos)
                .into_iter()
                .map(|(name, p)| Spanned {
                    value: name,
                    loc: self.loc(p),
                })
                .collect(),
            Node::Seq { items, .. } => items.iter().filter_map(|i| self.scalar(i, what)).collect(),
            _ => {
                self.shape(
                    node,
                    format!(
                        "expected {what} (one name, `a, b` or `[a, b]`), found {}",
                        node.kind()
                    ),
                    &format!("write {what} here, e.g. `pA, pC`"),
                );
                Vec::new()
            }
        }
    }

    fn mission(&mut self, root: &Node) -> Mission {
        let mut mission = Mission {
            name: default_name(&self.file),
            file: self.file.to_string(),
            parts: Vec::new(),
            attachments: Vec::new(),
            blocked_by: Vec::new(),
            stability_groups: Vec::new(),
        };
        if !matches!(root, Node::Map { .. }) {
            self.shape(
                root,
                format!(
                    "a mission must be a map with `parts:` and `attachments:`, found {}",
                    root.kind()
                ),
                "start the file with `parts:` (see examples/paper-example.yaml)",
            );
            return mission;
        }
        let top = self.entries(root, "the mission");
        self.check_keys(&top, "the mission", TOP_KEYS);
        let get = |k: &str| top.iter().find(|(key, _)| key.value == k).map(|(_, v)| *v);

        if let Some(n) = get("name")
            && let Some(name) = self.scalar(n, "a mission name")
        {
            {
                let clean = sanitize_name(&name.value);
                if clean.is_empty() {
                    self.errors.push(MissionError::InvalidId {
                        loc: name.loc,
                        id: name.value,
                    });
                } else {
                    mission.name = clean;
                }
            }
        }

        // Every id declared under `parts:` and `attachments:`, valid or not: a reference to
        // a declared id with an error of its own is not unknown, and a hint lists them all.
        let mut declared_parts = Vec::new();
        let mut declared_attachments = Vec::new();
        match get("parts") {
            Some(n) => {
                for (id, v) in self.entries(n, "parts") {
                    declared_parts.push(id.value.clone());
                    self.check_id(&id);
                    let mut placement = None;
                    let ty = match v {
                        Node::Map { .. } => {
                            let e = self.entries(v, "a part");
                            self.check_keys(&e, "a part", PART_KEYS);
                            if let Some((_, n)) = e.iter().find(|(k, _)| k.value == "placement") {
                                placement = self.placement(n, &id.value);
                            }
                            match e.iter().find(|(k, _)| k.value == "type") {
                                Some((_, t)) => self.scalar(t, "a part type"),
                                None => {
                                    self.shape(
                                        v,
                                        format!("part `{}` has no `type:`", id.value),
                                        "write the part type, e.g. `pA: plain-tile`",
                                    );
                                    None
                                }
                            }
                        }
                        _ => self.scalar(v, "a part type such as `plain-tile`"),
                    };
                    if let Some(part_type) = ty {
                        mission.parts.push(PartDecl {
                            id,
                            part_type,
                            placement,
                        });
                    }
                }
            }
            None => self.errors.push(MissionError::Shape {
                loc: self.loc(root.pos()),
                message: "the mission has no `parts:` section".into(),
                hint: "add `parts:` with one `id: part-type` line per part".into(),
            }),
        }
        let part_ids = Known::new(declared_parts);

        match get("attachments") {
            Some(n) => {
                for (id, v) in self.entries(n, "attachments") {
                    declared_attachments.push(id.value.clone());
                    self.check_id(&id);
                    match self.attachment(id, v, &part_ids) {
                        (a, true) => mission.attachments.push(a),
                        (a, false) => self.rejected.push(a),
                    }
                }
            }
            None => self.errors.push(MissionError::Shape {
                loc: self.loc(root.pos()),
                message: "the mission has no `attachments:` section".into(),
                hint: "add `attachments:` with one `id: partA, partB` line per attachment".into(),
            }),
        }
        let att_ids = Known::new(declared_attachments);

        if let Some(rel) = get("relations") {
            let rels = self.entries(rel, "relations");
            self.check_keys(&rels, "relations", RELATION_KEYS);
            for (key, v) in &rels {
                match key.value.as_str() {
                    "blocked-by" => {
                        for (a, parts) in self.entries(v, "blocked-by") {
                            self.known_attachment(&a, &att_ids, "blocked-by");
                            for p in self.name_list(parts, "a part") {
                                let ok = self.known_part(
                                    &p,
                                    &part_ids,
                                    format!("blocked-by of `{}`", a.value),
                                );
                                if ok {
                                    mission.blocked_by.push(BlockedBy {
                                        attachment: a.clone(),
                                        part: p,
                                    });
                                }
                            }
                        }
                    }
                    "stability-dependence" => {
                        mission.stability_groups = self.groups(v, &att_ids);
                    }
                    _ => {}
                }
            }
        }
        if let Some(n) = get("placements") {
            for (id, v) in self.entries(n, "placements") {
                if !self.known_part(&id, &part_ids, "placements".into()) {
                    continue;
                }
                let Some(pl) = self.placement(v, &id.value) else {
                    continue;
                };
                let Some(part) = mission.parts.iter_mut().find(|p| p.id.value == id.value) else {
                    continue;
                };
                match &part.placement {
                    Some(first) => self.errors.push(MissionError::BadPlacement {
                        loc: id.loc.clone(),
                        message: format!(
                            "part `{}` is placed twice (first at {})",
                            id.value, first.loc
                        ),
                        hint: "give one placement per part: in the part's map form or under `placements:`".into(),
                    }),
                    None => part.placement = Some(pl),
                }
            }
        }
        mission
    }

    /// A placement map: numbers for `x y z qx qy qz qw`, the quaternion a unit one.
    fn placement(&mut self, node: &Node, part: &str) -> Option<Placement> {
        let loc = self.loc(node.pos());
        if !matches!(node, Node::Map { .. }) {
            self.errors.push(MissionError::BadPlacement {
                loc,
                message: format!(
                    "the placement of `{part}` must be a map, found {}",
                    node.kind()
                ),
                hint: PLACEMENT_HINT.into(),
            });
            return None;
        }
        let e = self.entries(node, "a placement");
        self.check_keys(&e, "a placement", Placement::KEYS);
        let mut ok = e
            .iter()
            .all(|(k, _)| Placement::KEYS.contains(&k.value.as_str()));
        let mut components = Vec::new();
        for key in Placement::KEYS {
            let Some((_, v)) = e.iter().find(|(k, _)| k.value == *key) else {
                continue;
            };
            let text = v.as_str().filter(|_| !v.is_null()).map(str::trim);
            match text
                .and_then(|t| t.parse::<f64>().ok())
                .filter(|x| x.is_finite())
            {
                Some(value) if !key.starts_with('q') && value.abs() > Placement::MAX_OFFSET => {
                    ok = false;
                    self.errors.push(MissionError::BadPlacement {
                        loc: self.loc(v.pos()),
                        message: format!(
                            "`{key}` of the placement of `{part}` is {value} mm, beyond the limit of {} mm",
                            Placement::MAX_OFFSET
                        ),
                        hint: "give the pose in millimetres in the assembly frame".into(),
                    });
                }
                Some(value) => components.push((
                    *key,
                    Spanned {
                        value,
                        loc: self.loc(v.pos()),
                    },
                )),
                None => {
                    ok = false;
                    let found = match text {
                        Some(t) => format!("`{t}`"),
                        None => v.kind().to_string(),
                    };
                    self.errors.push(MissionError::BadPlacement {
                        loc: self.loc(v.pos()),
                        message: format!(
                            "`{key}` of the placement of `{part}` is not a number: {found}"
                        ),
                        hint: if key.starts_with('q') {
                            "write a number, e.g. `qw: 1` (the quaternion is qx qy qz qw)".into()
                        } else {
                            format!("write a number of millimetres, e.g. `{key}: 10`")
                        },
                    });
                }
            }
        }
        if !ok {
            return None;
        }
        let p = Placement { components, loc };
        let v = p.values();
        let norm = v[3..].iter().map(|c| c * c).sum::<f64>().sqrt();
        if (norm - 1.0).abs() > Placement::UNIT_TOLERANCE {
            let at = p
                .components
                .iter()
                .find(|(k, _)| k.starts_with('q'))
                .map(|(_, c)| c.loc.clone())
                .unwrap_or_else(|| p.loc.clone());
            self.errors.push(MissionError::BadPlacement {
                loc: at,
                message: format!(
                    "the placement of `{part}` has a rotation quaternion of norm {}, not a unit quaternion",
                    (norm * 1e6).round() / 1e6
                ),
                hint: format!(
                    "qx² + qy² + qz² + qw² must be 1 (within {}); omitted components are 0 and qw 1, so a quarter turn about z is `qz: 0.7071068, qw: 0.7071068`",
                    Placement::UNIT_TOLERANCE
                ),
            });
            return None;
        }
        Some(p)
    }

    fn known_part(&mut self, p: &Spanned<String>, known: &Known, context: String) -> bool {
        if known.contains(&p.value) {
            return true;
        }
        self.errors.push(MissionError::UnknownPart {
            loc: p.loc.clone(),
            part: p.value.clone(),
            context,
            known: known.list.clone(),
        });
        false
    }

    fn known_attachment(&mut self, a: &Spanned<String>, known: &Known, context: &str) -> bool {
        if known.contains(&a.value) {
            return true;
        }
        self.errors.push(MissionError::UnknownAttachment {
            loc: a.loc.clone(),
            attachment: a.value.clone(),
            context: context.to_string(),
            known: known.list.clone(),
        });
        false
    }

    /// The attachment, and whether it is free of errors of its own (one with errors is
    /// kept for the type checks of a partial mission).
    fn attachment(
        &mut self,
        id: Spanned<String>,
        v: &Node,
        part_ids: &Known,
    ) -> (AttachmentDecl, bool) {
        let mut kind = None;
        let mut approach = None;
        let mut mate_nodes = None;
        let parts = match v {
            Node::Map { .. } => {
                let e = self.entries(v, "an attachment");
                self.check_keys(&e, "an attachment", ATTACHMENT_KEYS);
                let mut parts = None;
                for (k, n) in &e {
                    match k.value.as_str() {
                        "parts" => parts = Some(self.name_list(n, "a part")),
                        "type" => kind = self.scalar(n, "an attachment type such as `screwing`"),
                        "mates" => mate_nodes = Some(*n),
                        "approach" => {
                            if let Some(w) = self.scalar(n, "an approach direction such as `-z`") {
                                match Direction::parse(&w.value) {
                                    Some(d) => {
                                        approach = Some(Spanned {
                                            value: d,
                                            loc: w.loc,
                                        })
                                    }
                                    None => self.errors.push(MissionError::UnknownDirection {
                                        loc: w.loc,
                                        word: w.value,
                                    }),
                                }
                            }
                        }
                        _ => {}
                    }
                }
                match parts {
                    Some(p) => p,
                    None => {
                        self.shape(
                            v,
                            format!("attachment `{}` has no `parts:`", id.value),
                            "write `parts: [pA, pB]`",
                        );
                        let decl = AttachmentDecl {
                            id,
                            parts: Vec::new(),
                            kind,
                            approach,
                            mates: Vec::new(),
                        };
                        return (decl, false);
                    }
                }
            }
            _ => self.name_list(v, "a part"),
        };
        if parts.len() > self.limits.max_parts_per_attachment {
            self.shape(
                v,
                format!(
                    "attachment `{}` relates {} parts, more than the limit of {}",
                    id.value,
                    parts.len(),
                    self.limits.max_parts_per_attachment
                ),
                "split it into smaller attachments",
            );
            let decl = AttachmentDecl {
                id,
                parts: Vec::new(),
                kind,
                approach,
                mates: Vec::new(),
            };
            return (decl, false);
        }
        let mut ok = true;
        let mut seen: Vec<&str> = Vec::new();
        for p in &parts {
            if seen.contains(&p.value.as_str()) {
                self.errors.push(MissionError::RepeatedPart {
                    loc: p.loc.clone(),
                    id: id.value.clone(),
                    part: p.value.clone(),
                });
                ok = false;
            }
            seen.push(&p.value);
            ok &= self.known_part(p, part_ids, format!("attachment `{}`", id.value));
        }
        if parts.len() < 2 {
            self.errors.push(MissionError::TooFewParts {
                loc: self.loc(v.pos()),
                id: id.value.clone(),
                count: parts.len(),
            });
            ok = false;
        }
        let mates = match mate_nodes {
            Some(n) => self.mates(n, &id.value, &parts),
            None => Vec::new(),
        };
        let decl = AttachmentDecl {
            id,
            parts,
            kind,
            approach,
            mates,
        };
        (decl, ok)
    }

    /// `mates: [[moving/feature, passive/feature], ...]`: each pair names the moving part
    /// (the attachment's first part) and another of its parts.
    fn mates(&mut self, v: &Node, id: &str, parts: &[Spanned<String>]) -> Vec<MateDecl> {
        const HINT: &str = "write `mates: [[peg/body, plate/hole-1]]`: the moving part's feature, then a passive part's, as part/feature";
        let Node::Seq { items, .. } = v else {
            self.shape(
                v,
                format!(
                    "`mates` of attachment `{id}` must be a list of pairs, found {}",
                    v.kind()
                ),
                HINT,
            );
            return Vec::new();
        };
        let mut out = Vec::new();
        for item in items {
            let pair = self.name_list(item, "a part/feature pair");
            if pair.len() != 2 {
                self.shape(
                    item,
                    format!(
                        "a mate of attachment `{id}` names {} features; it needs two",
                        pair.len()
                    ),
                    HINT,
                );
                continue;
            }
            let mut refs = Vec::new();
            for (i, s) in pair.iter().enumerate() {
                let Some((part, feature)) = s
                    .value
                    .split_once('/')
                    .map(|(p, f)| (p.trim(), f.trim()))
                    .filter(|(p, f)| !p.is_empty() && !f.is_empty())
                else {
                    self.errors.push(MissionError::Shape {
                        loc: s.loc.clone(),
                        message: format!("`{}` is not part/feature", s.value),
                        hint: HINT.into(),
                    });
                    continue;
                };
                let position = parts.iter().position(|q| q.value == part);
                let bad = match (i, position) {
                    (_, None) => Some(format!(
                        "mate `{}` names part `{part}`, which attachment `{id}` does not join",
                        s.value
                    )),
                    (0, Some(p)) if p != 0 => Some(format!(
                        "mate `{}` starts with `{part}`, but the moving part of `{id}` is `{}`",
                        s.value, parts[0].value
                    )),
                    (1, Some(0)) => Some(format!(
                        "mate `{}` ends with the moving part `{part}`; the second feature belongs to a passive part",
                        s.value
                    )),
                    _ => None,
                };
                if let Some(message) = bad {
                    let known: Vec<&str> = parts.iter().map(|p| p.value.as_str()).collect();
                    self.errors.push(MissionError::Shape {
                        loc: s.loc.clone(),
                        message,
                        hint: format!("{HINT}; the parts of `{id}`: {}", known.join(", ")),
                    });
                    continue;
                }
                refs.push(FeatureRef {
                    part: part.to_string(),
                    feature: feature.to_string(),
                    loc: s.loc.clone(),
                });
            }
            if let (Some(passive), Some(moving), true) = (refs.pop(), refs.pop(), refs.is_empty()) {
                out.push(MateDecl { moving, passive });
            }
        }
        out
    }

    fn groups(&mut self, v: &Node, att_ids: &Known) -> Vec<StabilityGroup> {
        let Node::Seq { items, .. } = v else {
            if !v.is_null() {
                self.shape(
                    v,
                    format!(
                        "`stability-dependence` must be a list of groups, found {}",
                        v.kind()
                    ),
                    "write `- [a7, a8]`, one group per line",
                );
            }
            return Vec::new();
        };
        let mut out = Vec::new();
        for item in items {
            let members = self.name_list(item, "an attachment");
            let loc = self.loc(item.pos());
            let mut ok = true;
            for m in &members {
                ok &= self.known_attachment(m, att_ids, "stability-dependence");
            }
            if members.len() < 2 {
                self.errors.push(MissionError::SmallGroup {
                    loc: loc.clone(),
                    count: members.len(),
                });
                ok = false;
            }
            if ok {
                out.push(StabilityGroup { members, loc });
            }
        }
        out
    }
}

fn section_item(section: &str) -> &'static str {
    match section {
        "parts" => "part",
        "attachments" => "attachment",
        "blocked-by" => "blocked-by entry",
        "placements" => "placement",
        _ => "key",
    }
}

/// Splits `pA, pC` into names with their columns (for plain one-line scalars).
fn split_commas(value: &str, pos: Pos) -> Vec<(String, Pos)> {
    let mut out = Vec::new();
    let mut offset = 0usize;
    for piece in value.split(',') {
        let lead = piece.chars().take_while(|c| c.is_whitespace()).count();
        let name = piece.trim();
        if !name.is_empty() {
            out.push((
                name.to_string(),
                Pos {
                    line: pos.line,
                    column: pos.column + offset + lead,
                },
            ));
        }
        offset += piece.chars().count() + 1;
    }
    out
}

/// Ids become IRI local names: a letter or `_`, then letters, digits, `_`, `-` or `.`.
pub fn is_valid_id(id: &str) -> bool {
    let mut chars = id.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
        && !id.ends_with('.')
}

fn default_name(file: &str) -> String {
    let stem = std::path::Path::new(file)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let clean = sanitize_name(&stem);
    if clean.is_empty() {
        "mission".into()
    } else {
        clean
    }
}

/// Keeps `[A-Za-z0-9_-]`, maps other characters to `-`.
pub fn sanitize_name(s: &str) -> String {
    let mapped: String = s
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '-'
            }
        })
        .collect();
    mapped.trim_matches('-').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    const LISTING_1: &str = "parts:\n  pA: plain-tile\n  pB: screw0\n  pC: tile-with-hole\n  pD: tile-with-hole\nattachments:\n  a0: pA, pC\n  a1: pB, pC\n  a2: pB, pD\nrelations:\n  blocked-by:\n    a1: pA\n    a2: pA\n";

    #[test]
    fn listing_1_parses() {
        let m = parse_mission("examples/paper-example.yaml", LISTING_1).unwrap();
        assert_eq!(m.name, "paper-example");
        assert_eq!(m.parts.len(), 4);
        assert_eq!(m.attachments[2].id.value, "a2");
        let parts: Vec<&str> = m.attachments[2]
            .parts
            .iter()
            .map(|p| p.value.as_str())
            .collect();
        assert_eq!(parts, ["pB", "pD"]);
        assert_eq!(m.attachments[2].parts[1].loc.column, 11);
        assert_eq!(m.blocked_by.len(), 2);
        assert_eq!(m.blocked_by[1].attachment.value, "a2");
    }

    #[test]
    fn list_and_map_forms() {
        let text = "name: t\nparts: {pB: screw0, pD: tile-with-hole, pE: dowel}\nattachments:\n  a1: [pB, pD]\n  a2: {parts: [pE, pD], type: cylindrical-insertion, approach: front}\nrelations:\n  blocked-by:\n    a1: [pE]\n  stability-dependence:\n    - [a1, a2]\n";
        let m = parse_mission("x.yaml", text).unwrap();
        assert_eq!(m.name, "t");
        assert_eq!(
            m.attachments[1].approach.as_ref().unwrap().value,
            Direction::PosY
        );
        assert_eq!(
            m.attachments[1].kind.as_ref().unwrap().value,
            "cylindrical-insertion"
        );
        assert_eq!(m.stability_groups[0].members.len(), 2);
    }

    #[test]
    fn all_errors_are_reported_together() {
        let text = "parts:\n  pA: plain-tile\n  pA: screw0\nattachments:\n  a0: pA\n  a1: pA, pZ\nrelations:\n  blocked-by:\n    a9: pA\n  stability-dependence:\n    - [a1, a7]\n";
        let errs = parse_mission("bad.yaml", text).unwrap_err();
        let codes: Vec<&str> = errs.iter().map(|e| e.code()).collect();
        assert!(codes.contains(&"duplicate-id"), "{codes:?}");
        assert!(codes.contains(&"too-few-parts"), "{codes:?}");
        assert!(codes.contains(&"unknown-part"), "{codes:?}");
        assert!(codes.contains(&"unknown-attachment"), "{codes:?}");
        let dup = errs.iter().find(|e| e.code() == "duplicate-id").unwrap();
        assert_eq!(dup.location().line, 3);
        let unk = errs.iter().find(|e| e.code() == "unknown-part").unwrap();
        assert_eq!((unk.location().line, unk.location().column), (6, 11));
    }

    #[test]
    fn suggestions_name_the_closest() {
        let h = suggest("scrw0", &["screw0".into(), "dowel".into()], "part types");
        assert!(h.starts_with("did you mean `screw0`?"), "{h}");
    }

    #[test]
    fn a_hint_lists_every_name_or_says_how_many_more() {
        let few: Vec<String> = (0..5).map(|i| format!("a{i}")).collect();
        assert_eq!(
            suggest("zzz", &few, "declared attachments"),
            "declared attachments: `a0`, `a1`, `a2`, `a3`, `a4`"
        );
        let many: Vec<String> = (0..20).map(|i| format!("x{i:02}")).collect();
        let h = suggest("zzz", &many, "declared attachments");
        assert!(h.ends_with("`x11` and 8 more"), "{h}");
    }

    #[test]
    fn a_partial_mission_keeps_the_attachments_with_errors() {
        let text = "parts:\n  pA: plain-tile\n  pB: screw0\nattachments:\n  a0: pA\n  a1: {parts: [pA, pB], type: screwin}\n  a2: {type: gluing}\nrelations:\n  blocked-by:\n    a0: pB\n    a9: pB\n";
        let (m, errs) = parse_mission_partial("m.yaml", text, MissionLimits::default());
        let m = m.expect("a partial mission");
        let ids: Vec<&str> = m.attachments.iter().map(|a| a.id.value.as_str()).collect();
        assert_eq!(ids, ["a1", "a0", "a2"], "the valid ones, then the rejected");
        let kinds: Vec<Option<&str>> = m
            .attachments
            .iter()
            .map(|a| a.kind.as_ref().map(|k| k.value.as_str()))
            .collect();
        assert_eq!(kinds, [Some("screwin"), None, Some("gluing")]);
        let codes: Vec<&str> = errs.iter().map(|e| e.code()).collect();
        // a0 is declared (its blocked-by is not unknown); a9 is not
        assert_eq!(
            codes,
            ["too-few-parts", "mission-shape", "unknown-attachment"]
        );
        let a9 = errs.last().expect("a9");
        assert!(
            Diagnostic::from(a9)
                .to_string()
                .contains("`a0`, `a1`, `a2`"),
            "{a9:?}"
        );
        assert!(parse_mission("m.yaml", text).is_err());
    }
}
