//! The vocabulary's shapes (`ontology/shacl/shapes.ttl`, SHACL Core) checked on the
//! loaded Turtle at load time, by a small SHACL Core validator over the store's
//! indexes (no SPARQL): targets and paths are pattern lookups, `sh:class` uses the
//! subclass closure computed once.
//!
//! The subset evaluated: `sh:NodeShape`, `sh:PropertyShape`; targets `sh:targetClass`,
//! `sh:targetNode`, `sh:targetSubjectsOf`, `sh:targetObjectsOf`; `sh:path` (an IRI,
//! `sh:inversePath`, `sh:oneOrMorePath`, `sh:zeroOrMorePath`); `sh:datatype`,
//! `sh:nodeKind`, `sh:class`, `sh:minExclusive`, `sh:minInclusive`, `sh:maxExclusive`,
//! `sh:maxInclusive`, `sh:minCount`, `sh:maxCount`, `sh:hasValue`, `sh:in`, `sh:or`,
//! `sh:not`, `sh:node`, `sh:property`; `sh:severity`, `sh:message` (`{$this}`,
//! `{$value}`, `{$path}`), `sh:deactivated`. A shapes file using another `sh:` term is
//! refused (`shapes-unsupported`), so no constraint is silently skipped.
//!
//! Each result becomes a [`Diagnostic`] located at the offending triple (file, line and
//! column of its value, found in the file's text), with the shape's `asmsh:code` and
//! `asmsh:hint`. A warning on a value that also has an error is not reported.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use oxigraph::io::{RdfFormat, RdfParser};
use oxigraph::model::{
    GraphName, Literal, NamedNode, NamedNodeRef, NamedOrBlankNode, Term, TermRef,
};
use oxigraph::store::Store;

use super::load::ParsedFile;
use crate::diag::{Diagnostic, Location, Severity};
use crate::vocab;

const SH: &str = "http://www.w3.org/ns/shacl#";
/// The namespace of asmkb's annotations of shapes (`asmsh:code`, `asmsh:hint`).
pub const ASMSH: &str = "https://w3id.org/asmkb/shapes#";

/// The shapes file below the home folder (not loaded as data).
pub const SHAPES_FILE: &str = "ontology/shacl/shapes.ttl";

fn sh(local: &str) -> String {
    format!("{SH}{local}")
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum PathExpr {
    Pred(NamedNode),
    Inverse(Box<PathExpr>),
    OneOrMore(Box<PathExpr>),
    ZeroOrMore(Box<PathExpr>),
}

impl PathExpr {
    fn show(&self) -> String {
        match self {
            PathExpr::Pred(p) => vocab::compact(p.as_str(), None),
            PathExpr::Inverse(p) => format!("^{}", p.show()),
            PathExpr::OneOrMore(p) => format!("{}+", p.show()),
            PathExpr::ZeroOrMore(p) => format!("{}*", p.show()),
        }
    }
}

#[derive(Debug, Clone)]
enum Target {
    Class(NamedNode),
    Node(Term),
    SubjectsOf(NamedNode),
    ObjectsOf(NamedNode),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Bound {
    MinExclusive,
    MinInclusive,
    MaxExclusive,
    MaxInclusive,
}

#[derive(Debug, Clone)]
enum Constraint {
    Datatype(NamedNode),
    NodeKind(String),
    Class(NamedNode),
    Range(Bound, f64),
    MinCount(usize),
    MaxCount(usize),
    HasValue(Term),
    In(Vec<Term>),
    Or(Vec<usize>),
    Not(usize),
    Node(usize),
    Property(usize),
}

#[derive(Debug, Clone)]
struct Shape {
    name: String,
    targets: Vec<Target>,
    path: Option<PathExpr>,
    constraints: Vec<Constraint>,
    severity: Severity,
    message: Option<String>,
    code: Option<String>,
    hint: Option<String>,
    deactivated: bool,
}

/// A parsed shapes graph.
#[derive(Debug, Clone)]
pub struct Shapes {
    shapes: Vec<Shape>,
}

/// The shapes graph's triples by subject.
struct ShapesGraph {
    by_subject: HashMap<Term, Vec<(NamedNode, Term)>>,
}

impl ShapesGraph {
    fn objects(&self, s: &Term, p: &str) -> Vec<Term> {
        self.by_subject
            .get(s)
            .map(|v| {
                v.iter()
                    .filter(|(q, _)| q.as_str() == p)
                    .map(|(_, o)| o.clone())
                    .collect()
            })
            .unwrap_or_default()
    }

    fn object(&self, s: &Term, p: &str) -> Option<Term> {
        self.objects(s, p).into_iter().next()
    }

    /// The members of an RDF list.
    fn list(&self, head: &Term) -> Vec<Term> {
        let mut out = Vec::new();
        let mut cur = head.clone();
        let nil = format!("{}nil", vocab::RDF);
        while !matches!(&cur, Term::NamedNode(n) if n.as_str() == nil) && out.len() < 10_000 {
            let Some(first) = self.object(&cur, &format!("{}first", vocab::RDF)) else {
                break;
            };
            out.push(first);
            match self.object(&cur, &format!("{}rest", vocab::RDF)) {
                Some(r) => cur = r,
                None => break,
            }
        }
        out
    }
}

fn num_of(t: &Term) -> Option<f64> {
    match t {
        Term::Literal(l) => numeric(l),
        _ => None,
    }
}

/// The value of a well-formed numeric literal (`xsd:decimal`, `xsd:integer` and its
/// subtypes, `xsd:double`, `xsd:float`); NaN for `"NaN"`.
fn numeric(l: &Literal) -> Option<f64> {
    let dt = l.datatype().as_str().strip_prefix(vocab::XSD)?;
    let lex = l.value();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let unsigned = lex.strip_prefix(['+', '-']).unwrap_or(lex);
    match dt {
        "integer" | "int" | "long" | "short" | "byte" | "nonNegativeInteger"
        | "positiveInteger" | "nonPositiveInteger" | "negativeInteger" | "unsignedInt"
        | "unsignedLong" | "unsignedShort" | "unsignedByte" => {
            digits(unsigned).then(|| lex.parse::<f64>().ok())?
        }
        "decimal" => {
            let (a, b) = unsigned.split_once('.').unwrap_or((unsigned, ""));
            let ok = (digits(a) && (b.is_empty() || digits(b))) || (a.is_empty() && digits(b));
            ok.then(|| lex.parse::<f64>().ok())?
        }
        "double" | "float" => match lex {
            "INF" | "+INF" => Some(f64::INFINITY),
            "-INF" => Some(f64::NEG_INFINITY),
            "NaN" => Some(f64::NAN),
            _ => {
                let (mantissa, exp) = match unsigned.split_once(['e', 'E']) {
                    Some((m, e)) => (m, Some(e)),
                    None => (unsigned, None),
                };
                let (a, b) = mantissa.split_once('.').unwrap_or((mantissa, ""));
                let m_ok =
                    (digits(a) && (b.is_empty() || digits(b))) || (a.is_empty() && digits(b));
                let e_ok = exp.is_none_or(|e| digits(e.strip_prefix(['+', '-']).unwrap_or(e)));
                (m_ok && e_ok).then(|| lex.parse::<f64>().ok())?
            }
        },
        _ => None,
    }
}

/// Whether a literal's lexical form is valid for its datatype (the datatypes asmkb
/// knows; others are taken as valid).
fn well_formed(l: &Literal) -> bool {
    let Some(dt) = l.datatype().as_str().strip_prefix(vocab::XSD) else {
        return true;
    };
    match dt {
        "boolean" => matches!(l.value(), "true" | "false" | "1" | "0"),
        "string" => true,
        _ if numeric_datatype(dt) => numeric(l).is_some(),
        _ => true,
    }
}

fn numeric_datatype(local: &str) -> bool {
    matches!(
        local,
        "integer"
            | "int"
            | "long"
            | "short"
            | "byte"
            | "nonNegativeInteger"
            | "positiveInteger"
            | "nonPositiveInteger"
            | "negativeInteger"
            | "unsignedInt"
            | "unsignedLong"
            | "unsignedShort"
            | "unsignedByte"
            | "decimal"
            | "double"
            | "float"
    )
}

/// Predicates of the `sh:` namespace that the compiler reads (anything else of `sh:`
/// on a shape is refused).
const KNOWN: &[&str] = &[
    "targetClass",
    "targetNode",
    "targetSubjectsOf",
    "targetObjectsOf",
    "path",
    "datatype",
    "nodeKind",
    "class",
    "minExclusive",
    "minInclusive",
    "maxExclusive",
    "maxInclusive",
    "minCount",
    "maxCount",
    "hasValue",
    "in",
    "or",
    "not",
    "node",
    "property",
    "severity",
    "message",
    "deactivated",
    "name",
    "description",
    "order",
    "group",
];

struct Compiler<'a> {
    g: &'a ShapesGraph,
    shapes: Vec<Shape>,
    ids: HashMap<Term, usize>,
    errors: Vec<String>,
}

impl Compiler<'_> {
    fn shape(&mut self, node: &Term) -> usize {
        if let Some(&i) = self.ids.get(node) {
            return i;
        }
        let i = self.shapes.len();
        self.ids.insert(node.clone(), i);
        let name = match node {
            Term::NamedNode(n) => match n.as_str().strip_prefix(ASMSH) {
                Some(l) => format!("asmsh:{l}"),
                None => vocab::compact(n.as_str(), None),
            },
            _ => "(blank shape)".into(),
        };
        self.shapes.push(Shape {
            name: name.clone(),
            targets: Vec::new(),
            path: None,
            constraints: Vec::new(),
            severity: Severity::Error,
            message: None,
            code: None,
            hint: None,
            deactivated: false,
        });
        let g = self.g;
        let props = g.by_subject.get(node).cloned().unwrap_or_default();
        let mut shape = self.shapes[i].clone();
        let bad = |s: &mut Self, what: String| s.errors.push(format!("{name}: {what}"));
        for (p, o) in &props {
            let p = p.as_str();
            if p == format!("{ASMSH}code") {
                shape.code = literal_text(o);
                continue;
            }
            if p == format!("{ASMSH}hint") {
                shape.hint = literal_text(o);
                continue;
            }
            let Some(local) = p.strip_prefix(SH) else {
                continue;
            };
            if !KNOWN.contains(&local) {
                bad(self, format!("sh:{local} is not evaluated by asmkb"));
                continue;
            }
            let iri = || match o {
                Term::NamedNode(n) => Some(n.clone()),
                _ => None,
            };
            match local {
                "targetClass" => shape.targets.extend(iri().map(Target::Class)),
                "targetNode" => shape.targets.push(Target::Node(o.clone())),
                "targetSubjectsOf" => shape.targets.extend(iri().map(Target::SubjectsOf)),
                "targetObjectsOf" => shape.targets.extend(iri().map(Target::ObjectsOf)),
                "path" => match self.path(o) {
                    Some(path) => shape.path = Some(path),
                    None => bad(self, "a sh:path asmkb cannot evaluate".into()),
                },
                "datatype" => shape.constraints.extend(iri().map(Constraint::Datatype)),
                "nodeKind" => shape.constraints.extend(iri().and_then(|n| {
                    n.as_str()
                        .strip_prefix(SH)
                        .map(|k| Constraint::NodeKind(k.into()))
                })),
                "class" => shape.constraints.extend(iri().map(Constraint::Class)),
                "minExclusive" | "minInclusive" | "maxExclusive" | "maxInclusive" => {
                    let bound = match local {
                        "minExclusive" => Bound::MinExclusive,
                        "minInclusive" => Bound::MinInclusive,
                        "maxExclusive" => Bound::MaxExclusive,
                        _ => Bound::MaxInclusive,
                    };
                    match num_of(o) {
                        Some(v) => shape.constraints.push(Constraint::Range(bound, v)),
                        None => bad(self, format!("sh:{local} is not a number")),
                    }
                }
                "minCount" | "maxCount" => match num_of(o) {
                    Some(v) if v >= 0.0 => shape.constraints.push(if local == "minCount" {
                        Constraint::MinCount(v as usize)
                    } else {
                        Constraint::MaxCount(v as usize)
                    }),
                    _ => bad(self, format!("sh:{local} is not a count")),
                },
                "hasValue" => shape.constraints.push(Constraint::HasValue(o.clone())),
                "in" => shape.constraints.push(Constraint::In(g.list(o))),
                "or" => {
                    let members = g.list(o);
                    let ids = members.iter().map(|m| self.shape(m)).collect();
                    shape.constraints.push(Constraint::Or(ids));
                }
                "not" => {
                    let id = self.shape(o);
                    shape.constraints.push(Constraint::Not(id));
                }
                "node" => {
                    let id = self.shape(o);
                    shape.constraints.push(Constraint::Node(id));
                }
                "property" => {
                    let id = self.shape(o);
                    shape.constraints.push(Constraint::Property(id));
                }
                "severity" => {
                    shape.severity = match iri().as_ref().map(|n| n.as_str()) {
                        Some(s) if s == sh("Violation") => Severity::Error,
                        _ => Severity::Warning,
                    }
                }
                "message" => shape.message = literal_text(o),
                "deactivated" => {
                    shape.deactivated = matches!(o, Term::Literal(l) if l.value() == "true")
                }
                _ => {}
            }
        }
        self.shapes[i] = shape;
        i
    }

    fn path(&self, node: &Term) -> Option<PathExpr> {
        match node {
            Term::NamedNode(n) => Some(PathExpr::Pred(n.clone())),
            Term::BlankNode(_) => {
                for (key, make) in [
                    (
                        "inversePath",
                        PathExpr::Inverse as fn(Box<PathExpr>) -> PathExpr,
                    ),
                    ("oneOrMorePath", PathExpr::OneOrMore),
                    ("zeroOrMorePath", PathExpr::ZeroOrMore),
                ] {
                    if let Some(inner) = self.g.object(node, &sh(key)) {
                        return Some(make(Box::new(self.path(&inner)?)));
                    }
                }
                None
            }
            _ => None,
        }
    }
}

fn literal_text(t: &Term) -> Option<String> {
    match t {
        Term::Literal(l) => Some(l.value().to_string()),
        _ => None,
    }
}

impl Shapes {
    /// Parses a shapes file. Errors name the file (and, for syntax, the line).
    pub fn parse(text: &[u8], display: &str) -> Result<Shapes, Vec<Diagnostic>> {
        let mut by_subject: HashMap<Term, Vec<(NamedNode, Term)>> = HashMap::new();
        let mut errors = Vec::new();
        for t in RdfParser::from_format(RdfFormat::Turtle)
            .rename_blank_nodes()
            .for_slice(text)
        {
            match t {
                Ok(q) => by_subject
                    .entry(q.subject.into())
                    .or_default()
                    .push((q.predicate, q.object)),
                Err(e) => errors.push(
                    Diagnostic::error("rdf-syntax", format!("RDF syntax in the shapes: {e}"))
                        .at(Location::file_only(display)),
                ),
            }
        }
        if !errors.is_empty() {
            return Err(errors);
        }
        let g = ShapesGraph { by_subject };
        let mut roots: Vec<Term> = g
            .by_subject
            .iter()
            .filter(|(_, po)| {
                po.iter().any(|(p, o)| {
                    p.as_str() == vocab::RDF_TYPE
                        && matches!(o, Term::NamedNode(n) if n.as_str() == sh("NodeShape") || n.as_str() == sh("PropertyShape"))
                })
            })
            .map(|(s, _)| s.clone())
            .collect();
        roots.sort_by_key(|t| t.to_string());
        let mut c = Compiler {
            g: &g,
            shapes: Vec::new(),
            ids: HashMap::new(),
            errors: Vec::new(),
        };
        for r in &roots {
            c.shape(r);
        }
        if !c.errors.is_empty() {
            return Err(c
                .errors
                .into_iter()
                .map(|e| {
                    Diagnostic::error("shapes-unsupported", e)
                        .at(Location::file_only(display))
                        .hint("asmkb evaluates a SHACL Core subset (see docs/VOCABULARY.md, \"Shapes\")")
                })
                .collect());
        }
        Ok(Shapes { shapes: c.shapes })
    }

    /// Reads and parses `home/ontology/shacl/shapes.ttl`, if it exists.
    pub fn shipped(home: &Path) -> Result<Option<Shapes>, Vec<Diagnostic>> {
        let path = home.join(SHAPES_FILE);
        if !path.is_file() {
            return Ok(None);
        }
        let bytes = std::fs::read(&path).map_err(|e| {
            vec![Diagnostic::error(
                "io",
                format!("cannot read {SHAPES_FILE}: {e}"),
            )]
        })?;
        Shapes::parse(&bytes, SHAPES_FILE).map(Some)
    }

    /// Number of shapes (named and nested).
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }
}

/// The triple a result is about, and whether to point at its object (else its
/// predicate).
type Anchor = (Term, NamedNode, Term, bool);

/// One validation result (as a SHACL processor reports it).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShaclResult {
    pub(crate) focus: Term,
    /// The result path as written (`asm:diameter`, `rdfs:subClassOf+`), for property shapes.
    pub path: Option<String>,
    pub value: Option<Term>,
    /// The named shape that reported it (its compact name).
    pub shape: String,
    pub severity: Severity,
    pub code: String,
    pub message: String,
    pub hint: Option<String>,
    /// The triple to point at: (subject, predicate, object) as found in the data.
    anchor: Option<Anchor>,
}

impl ShaclResult {
    /// The focus node: an IRI, `_:label` for a blank node, a literal's lexical form.
    pub fn focus_text(&self) -> String {
        match &self.focus {
            Term::NamedNode(n) => n.as_str().to_string(),
            Term::BlankNode(b) => format!("_:{}", b.as_str()),
            Term::Literal(l) => l.value().to_string(),
            #[allow(unreachable_patterns)]
            _ => self.focus.to_string(),
        }
    }
}

/// Loads the files of `sources` (the shipped ontology and KB unless `--no-kb`, and the
/// user's) and validates them against the shipped shapes, returning every result as a
/// SHACL processor reports it (no warning dropped, nothing located): the form the
/// pySHACL oracle test compares.
pub fn validate_sources(sources: &super::KbSources) -> Result<Vec<ShaclResult>, Vec<Diagnostic>> {
    let watched = |_: &str| false;
    let mut quads = Vec::new();
    let mut errors = Vec::new();
    let mut paths = Vec::new();
    if sources.shipped {
        for dir in ["ontology", "kb"] {
            paths.extend(super::load::rdf_files(&sources.home.join(dir)).map_err(|d| vec![d])?);
        }
    }
    for e in &sources.extra {
        paths.extend(super::load::rdf_files(e).map_err(|d| vec![d])?);
    }
    for p in &paths {
        let shown = p.display().to_string();
        let mut sink = |q| quads.push(q);
        if let Err(ds) = super::load::parse_file(
            p,
            &shown,
            super::Role::User,
            sources.max_file_size,
            &watched,
            &mut sink,
        ) {
            errors.extend(ds);
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let store = Store::new().map_err(|e| vec![Diagnostic::error("kb", e.to_string())])?;
    super::bulk_insert(&store, quads).map_err(|e| vec![Diagnostic::from(&e)])?;
    let shapes = Shapes::shipped(&sources.home)?.ok_or_else(|| {
        vec![Diagnostic::error(
            "io",
            format!("no {SHAPES_FILE} below the home folder"),
        )]
    })?;
    Ok(shapes.validate(&store))
}

/// The data graph: the store's union of graphs, read through its indexes.
struct Data<'a> {
    store: &'a Store,
    /// class -> its superclasses (reflexive, transitive), computed once on first use.
    supers: std::cell::OnceCell<HashMap<Term, HashSet<Term>>>,
    /// The triples of the predicates the shapes follow (paths, `rdf:type`), by subject
    /// and predicate and by predicate and object: one scan of the store per predicate,
    /// then hash lookups (a store lookup decodes its terms each time).
    by_sp: HashMap<(Term, NamedNode), Vec<Term>>,
    by_po: HashMap<(NamedNode, Term), Vec<Term>>,
}

impl<'a> Data<'a> {
    fn new(store: &'a Store, shapes: &Shapes) -> Data<'a> {
        fn preds(p: &PathExpr, out: &mut Vec<NamedNode>) {
            match p {
                PathExpr::Pred(n) => out.push(n.clone()),
                PathExpr::Inverse(i) | PathExpr::OneOrMore(i) | PathExpr::ZeroOrMore(i) => {
                    preds(i, out)
                }
            }
        }
        let mut wanted = vec![NamedNode::new_unchecked(vocab::RDF_TYPE)];
        for sh in &shapes.shapes {
            if let Some(p) = &sh.path {
                preds(p, &mut wanted);
            }
        }
        wanted.sort();
        wanted.dedup();
        let mut by_sp: HashMap<(Term, NamedNode), Vec<Term>> = HashMap::new();
        let mut by_po: HashMap<(NamedNode, Term), Vec<Term>> = HashMap::new();
        for p in &wanted {
            for q in store
                .quads_for_pattern(None, Some(p.as_ref()), None, None)
                .flatten()
            {
                let subject: Term = q.subject.into();
                by_sp
                    .entry((subject.clone(), p.clone()))
                    .or_default()
                    .push(q.object.clone());
                by_po
                    .entry((p.clone(), q.object))
                    .or_default()
                    .push(subject);
            }
        }
        for v in by_sp.values_mut().chain(by_po.values_mut()) {
            dedup_terms(v);
        }
        Data {
            store,
            supers: Default::default(),
            by_sp,
            by_po,
        }
    }
}

/// Removes repeated terms keeping the first (a triple in several graphs): the lists
/// are almost always of one or two.
fn dedup_terms(v: &mut Vec<Term>) {
    if v.len() < 2 {
        return;
    }
    if v.len() <= 16 {
        let mut i = 1;
        while i < v.len() {
            if v[..i].contains(&v[i]) {
                v.remove(i);
            } else {
                i += 1;
            }
        }
        return;
    }
    let mut seen: HashSet<Term> = HashSet::with_capacity(v.len());
    v.retain(|t| seen.insert(t.clone()));
}

fn subject_of(t: &Term) -> Option<NamedOrBlankNode> {
    match t {
        Term::NamedNode(n) => Some(n.clone().into()),
        Term::BlankNode(b) => Some(b.clone().into()),
        _ => None,
    }
}

impl Data<'_> {
    fn objects(&self, s: &Term, p: &NamedNode) -> Vec<Term> {
        self.by_sp
            .get(&(s.clone(), p.clone()))
            .cloned()
            .unwrap_or_default()
    }

    fn subjects(&self, p: &NamedNode, o: &Term) -> Vec<Term> {
        self.by_po
            .get(&(p.clone(), o.clone()))
            .cloned()
            .unwrap_or_default()
    }

    fn supers(&self) -> &HashMap<Term, HashSet<Term>> {
        self.supers.get_or_init(|| {
            let sub = NamedNodeRef::new_unchecked(vocab::RDFS_SUBCLASS_OF);
            let mut direct: HashMap<Term, Vec<Term>> = HashMap::new();
            for q in self
                .store
                .quads_for_pattern(None, Some(sub), None, None)
                .flatten()
            {
                direct.entry(q.subject.into()).or_default().push(q.object);
            }
            let mut out: HashMap<Term, HashSet<Term>> = HashMap::new();
            for c in direct.keys() {
                let mut seen: HashSet<Term> = HashSet::from([c.clone()]);
                let mut stack = vec![c.clone()];
                while let Some(x) = stack.pop() {
                    for y in direct.get(&x).into_iter().flatten() {
                        if seen.insert(y.clone()) {
                            stack.push(y.clone());
                        }
                    }
                }
                out.insert(c.clone(), seen);
            }
            out
        })
    }

    fn is_subclass(&self, c: &Term, of: &Term) -> bool {
        c == of || self.supers().get(c).is_some_and(|s| s.contains(of))
    }

    fn is_instance(&self, x: &Term, class: &NamedNode) -> bool {
        let class: Term = class.clone().into();
        let ty = NamedNode::new_unchecked(vocab::RDF_TYPE);
        self.objects(x, &ty)
            .iter()
            .any(|t| self.is_subclass(t, &class))
    }

    fn path(&self, focus: &Term, path: &PathExpr) -> Vec<Term> {
        let mut out = match path {
            PathExpr::Pred(p) => self.objects(focus, p),
            PathExpr::Inverse(inner) => match inner.as_ref() {
                PathExpr::Pred(p) => self.subjects(p, focus),
                _ => Vec::new(),
            },
            PathExpr::OneOrMore(inner) | PathExpr::ZeroOrMore(inner) => {
                let mut seen: HashSet<Term> = HashSet::new();
                let mut out = Vec::new();
                if matches!(path, PathExpr::ZeroOrMore(_)) {
                    seen.insert(focus.clone());
                    out.push(focus.clone());
                }
                let mut stack = vec![focus.clone()];
                while let Some(x) = stack.pop() {
                    for y in self.path(&x, inner) {
                        if seen.insert(y.clone()) {
                            out.push(y.clone());
                            stack.push(y);
                        }
                    }
                }
                out
            }
        };
        dedup_terms(&mut out);
        out
    }

    /// Focus nodes of a target, each with the triple that made it one.
    fn targets(&self, t: &Target) -> Vec<(Term, Option<Anchor>)> {
        let ty = NamedNode::new_unchecked(vocab::RDF_TYPE);
        let mut out: Vec<(Term, Option<Anchor>)> = Vec::new();
        match t {
            Target::Node(n) => out.push((n.clone(), None)),
            Target::Class(c) => {
                let c: Term = c.clone().into();
                let mut classes: Vec<Term> = self
                    .supers()
                    .iter()
                    .filter(|(_, s)| s.contains(&c))
                    .map(|(k, _)| k.clone())
                    .collect();
                if !classes.contains(&c) {
                    classes.push(c.clone());
                }
                classes.sort_by_key(|t| t.to_string());
                for k in classes {
                    for s in self.subjects(&ty, &k) {
                        out.push((s.clone(), Some((s, ty.clone(), k.clone(), false))));
                    }
                }
            }
            Target::SubjectsOf(p) => {
                for q in self
                    .store
                    .quads_for_pattern(None, Some(p.as_ref()), None, None)
                    .flatten()
                {
                    let s: Term = q.subject.into();
                    out.push((s.clone(), Some((s, p.clone(), q.object, false))));
                }
            }
            Target::ObjectsOf(p) => {
                for q in self
                    .store
                    .quads_for_pattern(None, Some(p.as_ref()), None, None)
                    .flatten()
                {
                    out.push((
                        q.object.clone(),
                        Some((q.subject.into(), p.clone(), q.object, true)),
                    ));
                }
            }
        }
        // the first anchor of each focus, in the store's order (results are sorted
        // by location when they become diagnostics)
        let mut seen: HashSet<Term> = HashSet::with_capacity(out.len());
        out.retain(|(f, _)| seen.insert(f.clone()));
        out
    }
}

/// One failed constraint on a value node (or on the value set, `value` None).
struct Failure {
    value: Option<Term>,
}

impl Shapes {
    /// Validates the data graph held in `store` (all its graphs together).
    pub fn validate(&self, store: &Store) -> Vec<ShaclResult> {
        let data = Data::new(store, self);
        let mut targets: HashMap<String, Vec<(Term, Option<Anchor>)>> = HashMap::new();
        let mut out = Vec::new();
        for (i, shape) in self.shapes.iter().enumerate() {
            if shape.deactivated || shape.targets.is_empty() {
                continue;
            }
            let mut seen: HashSet<Term> = HashSet::new();
            for t in &shape.targets {
                // most shapes share a target (the features): found once
                let key = format!("{t:?}");
                let focus_nodes = targets.entry(key).or_insert_with(|| data.targets(t));
                for (focus, anchor) in focus_nodes.iter() {
                    if shape.targets.len() > 1 && !seen.insert(focus.clone()) {
                        continue;
                    }
                    self.check(&data, i, focus, anchor.clone(), &mut out);
                }
            }
        }
        out
    }

    /// Runs shape `i` on `focus`, reporting its results (and those of nested
    /// `sh:property` shapes) into `out`.
    fn check(
        &self,
        data: &Data<'_>,
        i: usize,
        focus: &Term,
        anchor: Option<Anchor>,
        out: &mut Vec<ShaclResult>,
    ) {
        let shape = &self.shapes[i];
        let (values, pred) = match &shape.path {
            Some(p) => (
                data.path(focus, p),
                match p {
                    PathExpr::Pred(n) => Some(n.clone()),
                    _ => None,
                },
            ),
            None => (vec![focus.clone()], None),
        };
        let mut failures: Vec<Failure> = Vec::new();
        for c in &shape.constraints {
            match c {
                Constraint::MinCount(n) if values.len() < *n => {
                    failures.push(Failure { value: None })
                }
                Constraint::MaxCount(n) if values.len() > *n => {
                    failures.push(Failure { value: None })
                }
                Constraint::HasValue(v) if !values.contains(v) => {
                    failures.push(Failure { value: None })
                }
                Constraint::Property(p) => {
                    for v in &values {
                        self.check(data, *p, v, None, out);
                    }
                }
                Constraint::MinCount(_) | Constraint::MaxCount(_) | Constraint::HasValue(_) => {}
                _ => {
                    for v in &values {
                        if !self.value_ok(data, c, v) {
                            failures.push(Failure {
                                value: Some(v.clone()),
                            });
                        }
                    }
                }
            }
        }
        let mut reported: HashSet<Option<Term>> = HashSet::new();
        for f in failures {
            if !reported.insert(f.value.clone()) {
                continue;
            }
            let anchor = match (&pred, &f.value) {
                (Some(p), Some(v)) => Some((focus.clone(), p.clone(), v.clone(), true)),
                (Some(p), None) => match values.first() {
                    Some(v) => Some((focus.clone(), p.clone(), v.clone(), false)),
                    None => anchor.clone(),
                },
                _ => anchor.clone(),
            };
            let path = shape.path.as_ref().map(PathExpr::show);
            let message = shape
                .message
                .clone()
                .unwrap_or_else(|| {
                    format!(
                        "{{$this}} does not conform to {}{}",
                        shape.name,
                        path.as_ref()
                            .map(|p| format!(" on {p}"))
                            .unwrap_or_default()
                    )
                })
                .replace("{$this}", &show_term(focus))
                .replace("{?this}", &show_term(focus))
                .replace(
                    "{$value}",
                    &f.value.as_ref().map(show_term).unwrap_or_default(),
                )
                .replace(
                    "{?value}",
                    &f.value.as_ref().map(show_term).unwrap_or_default(),
                )
                .replace("{$path}", path.as_deref().unwrap_or(""));
            out.push(ShaclResult {
                focus: focus.clone(),
                path,
                value: f.value,
                shape: shape.name.clone(),
                severity: shape.severity,
                code: shape
                    .code
                    .clone()
                    .unwrap_or_else(|| "shape-violation".into()),
                message,
                hint: shape.hint.clone(),
                anchor,
            });
        }
    }

    /// Whether value node `v` satisfies a value constraint.
    fn value_ok(&self, data: &Data<'_>, c: &Constraint, v: &Term) -> bool {
        match c {
            Constraint::Datatype(dt) => match v {
                Term::Literal(l) => l.datatype() == dt.as_ref() && well_formed(l),
                _ => false,
            },
            Constraint::NodeKind(k) => {
                let (iri, blank, lit) = match v {
                    Term::NamedNode(_) => (true, false, false),
                    Term::BlankNode(_) => (false, true, false),
                    _ => (false, false, true),
                };
                match k.as_str() {
                    "IRI" => iri,
                    "BlankNode" => blank,
                    "Literal" => lit,
                    "BlankNodeOrIRI" => blank || iri,
                    "BlankNodeOrLiteral" => blank || lit,
                    "IRIOrLiteral" => iri || lit,
                    _ => false,
                }
            }
            Constraint::Class(cl) => !matches!(v, Term::Literal(_)) && data.is_instance(v, cl),
            Constraint::Range(b, bound) => match num_of(v) {
                Some(x) => match b {
                    Bound::MinExclusive => x > *bound,
                    Bound::MinInclusive => x >= *bound,
                    Bound::MaxExclusive => x < *bound,
                    Bound::MaxInclusive => x <= *bound,
                },
                None => false,
            },
            Constraint::In(list) => list.contains(v),
            Constraint::Or(members) => members.iter().any(|&m| self.conforms(data, m, v)),
            Constraint::Not(m) => !self.conforms(data, *m, v),
            Constraint::Node(m) => self.conforms(data, *m, v),
            Constraint::MinCount(_)
            | Constraint::MaxCount(_)
            | Constraint::HasValue(_)
            | Constraint::Property(_) => true,
        }
    }

    /// Whether `focus` conforms to shape `i` (no results of any severity).
    fn conforms(&self, data: &Data<'_>, i: usize, focus: &Term) -> bool {
        let mut out = Vec::new();
        self.check(data, i, focus, None, &mut out);
        out.is_empty()
    }
}

/// A term as printed in messages: compact IRIs, numbers bare, other literals quoted.
fn show_term(t: &Term) -> String {
    match t {
        Term::NamedNode(n) => vocab::compact(n.as_str(), None),
        Term::BlankNode(b) => format!("_:{}", b.as_str()),
        Term::Literal(l) => {
            let dt = l.datatype().as_str();
            let local = dt.strip_prefix(vocab::XSD).unwrap_or("");
            let value = numeric(l).filter(|x| x.is_finite());
            if let (true, Some(x)) = (numeric_datatype(local), value) {
                let lex = l.value();
                if matches!(local, "double" | "float")
                    && (x.abs() >= 1e15 || x != 0.0 && x.abs() < 1e-6)
                {
                    format!("{x:e}")
                } else if local == "decimal" && !lex.contains('.') {
                    format!("{lex}.0")
                } else {
                    lex.to_string()
                }
            } else if local == "string" {
                format!("{:?}", l.value())
            } else {
                format!("{:?}^^{}", l.value(), vocab::compact(dt, None))
            }
        }
        #[allow(unreachable_patterns)]
        _ => t.to_string(),
    }
}

/// The results as diagnostics, each at the triple it is about (found in the file of
/// the graph that holds it). A warning about a value that has an error is dropped.
pub fn to_diagnostics(
    results: &[ShaclResult],
    store: &Store,
    files: &[ParsedFile],
) -> Vec<Diagnostic> {
    let errors: HashSet<(&Term, Option<&str>, Option<&Term>)> = results
        .iter()
        .filter(|r| r.severity == Severity::Error)
        .map(|r| (&r.focus, r.path.as_deref(), r.value.as_ref()))
        .collect();
    let by_graph: HashMap<&str, &ParsedFile> =
        files.iter().map(|f| (f.graph.as_str(), f)).collect();
    let mut texts: HashMap<String, TextIndex> = HashMap::new();
    let mut out = Vec::new();
    let mut hidden: Option<Severity> = None;
    let mut n_hidden = 0usize;
    // errors first, so that a bound on the count never hides an error behind warnings
    let ordered = results
        .iter()
        .filter(|r| r.severity == Severity::Error)
        .chain(results.iter().filter(|r| r.severity != Severity::Error));
    for r in ordered {
        if r.severity == Severity::Warning
            && r.value.is_some()
            && errors.contains(&(&r.focus, r.path.as_deref(), r.value.as_ref()))
        {
            continue;
        }
        if out.len() >= MAX_SHAPE_DIAGNOSTICS {
            n_hidden += 1;
            hidden = Some(match hidden {
                Some(Severity::Error) => Severity::Error,
                _ => r.severity,
            });
            continue;
        }
        let loc = r.anchor.as_ref().and_then(|(s, p, o, at_object)| {
            locate(store, &by_graph, &mut texts, s, p, o, *at_object)
        });
        let d = match r.severity {
            Severity::Error => Diagnostic::error(leak_code(&r.code), r.message.clone()),
            Severity::Warning => Diagnostic::warning(leak_code(&r.code), r.message.clone()),
        };
        let d = d.at_opt(loc);
        out.push(match &r.hint {
            Some(h) => d.hint(h.clone()),
            None => d,
        });
    }
    if let Some(severity) = hidden {
        let message = format!(
            "more shape results not shown (at most {MAX_SHAPE_DIAGNOSTICS} are reported, {n_hidden} left)"
        );
        out.push(match severity {
            Severity::Error => Diagnostic::error("shape-violation", message),
            Severity::Warning => Diagnostic::warning("shape-violation", message),
        });
    }
    out
}

/// Shape results reported as diagnostics in one load (each is located in its file's
/// text; the rest are counted).
pub const MAX_SHAPE_DIAGNOSTICS: usize = 100;

/// Diagnostic codes are `&'static str`; the shipped shapes' codes are interned here
/// (unknown codes of a user's shapes file become `shape-violation`).
fn leak_code(code: &str) -> &'static str {
    const CODES: &[&str] = &[
        "bad-dimension",
        "dimension-unit",
        "bad-deviation",
        "feature-without-class",
        "has-feature-class",
        "feature-radius",
        "part-type-without-category",
    ];
    CODES
        .iter()
        .find(|c| **c == code)
        .copied()
        .unwrap_or("shape-violation")
}

/// Where the triple is written: the file of a graph that holds it, and the line and
/// column of its object (or of its predicate) in that file's text.
fn locate(
    store: &Store,
    by_graph: &HashMap<&str, &ParsedFile>,
    texts: &mut HashMap<String, TextIndex>,
    s: &Term,
    p: &NamedNode,
    o: &Term,
    at_object: bool,
) -> Option<Location> {
    let subject = subject_of(s)?;
    let mut files: Vec<&ParsedFile> = store
        .quads_for_pattern(
            Some(subject.as_ref()),
            Some(p.as_ref()),
            Some(o.as_ref()),
            None,
        )
        .flatten()
        .filter_map(|q| match q.graph_name {
            GraphName::NamedNode(g) => by_graph.get(g.as_str()).copied(),
            _ => None,
        })
        .collect();
    files.sort_by(|a, b| a.display.cmp(&b.display));
    let f = files.first()?;
    let index = texts
        .entry(f.graph.as_str().to_string())
        .or_insert_with(|| TextIndex::new(&f.text));
    Some(match index.locate(&f.prefixes, s, p, o, at_object) {
        Some((l, c)) => Location::new(&f.display, l, c),
        None => Location::file_only(&f.display),
    })
}

/// The ways a term may be written in Turtle.
fn needles(t: TermRef<'_>, prefixes: &[(String, String)], predicate: bool) -> Vec<String> {
    match t {
        TermRef::NamedNode(n) => {
            let iri = n.as_str();
            let mut v = vec![format!("<{iri}>")];
            for (p, ns) in prefixes {
                if let Some(local) = iri.strip_prefix(ns.as_str()) {
                    v.push(format!("{p}:{local}"));
                }
            }
            if predicate && iri == vocab::RDF_TYPE {
                v.push("a".into());
            }
            v
        }
        TermRef::Literal(l) => {
            let lex = l.value();
            vec![format!("\"{lex}\""), format!("'{lex}'"), lex.to_string()]
        }
        _ => Vec::new(),
    }
}

/// Finds where the triple (s, p, o) is written in a Turtle text: the 1-based line and
/// column of its object with `at_object` (of its predicate otherwise, or when the object
/// cannot be found). The subject is looked up first (a blank node subject is skipped),
/// then the predicate within its statement, then the object before the next `;` (a
/// number by its value: the store keeps numbers in canonical form).
pub fn locate_triple(
    text: &str,
    prefixes: &[(String, String)],
    s: &Term,
    p: &NamedNode,
    o: &Term,
    at_object: bool,
) -> Option<(usize, usize)> {
    TextIndex::new(text).locate(prefixes, s, p, o, at_object)
}

/// A file's text as characters, with what is inside strings, IRIs and comments
/// masked: built once per file, for every triple located in it.
pub(crate) struct TextIndex {
    chars: Vec<char>,
    masked: Vec<bool>,
}

impl TextIndex {
    pub(crate) fn new(text: &str) -> TextIndex {
        let chars: Vec<char> = text.chars().collect();
        let masked = mask(&chars);
        TextIndex { chars, masked }
    }

    /// [`locate_triple`] in this text.
    pub(crate) fn locate(
        &self,
        prefixes: &[(String, String)],
        s: &Term,
        p: &NamedNode,
        o: &Term,
        at_object: bool,
    ) -> Option<(usize, usize)> {
        let (chars, masked) = (&self.chars, &self.masked);
        let find_all = |needle: &str, from: usize, to: usize| -> Vec<usize> {
            let n: Vec<char> = needle.chars().collect();
            let mut out = Vec::new();
            let Some(&first) = n.first() else {
                return out;
            };
            if to < n.len() {
                return out;
            }
            let mut i = from;
            while i + n.len() <= to {
                if chars[i] == first
                    && chars[i..i + n.len()] == n[..]
                    && boundary(chars, i, i + n.len(), masked, &n)
                {
                    out.push(i);
                }
                i += 1;
            }
            out
        };
        let subject_starts: Vec<usize> = match s {
            Term::NamedNode(_) => {
                let mut v: Vec<usize> = needles(s.as_ref(), prefixes, false)
                    .iter()
                    .flat_map(|n| find_all(n, 0, chars.len()))
                    .collect();
                v.sort();
                v
            }
            _ => vec![0],
        };
        let p_needles = needles(p.as_ref().into(), prefixes, true);
        let o_needles = needles(o.as_ref(), prefixes, false);
        let o_number = match o {
            Term::Literal(l) if l.datatype().as_str().starts_with(vocab::XSD) => numeric(l),
            _ => None,
        };
        let mut fallback = None;
        for start in subject_starts {
            let end = if matches!(s, Term::NamedNode(_)) {
                statement_end(chars, masked, start)
            } else {
                chars.len()
            };
            let mut ps: Vec<(usize, usize)> = p_needles
                .iter()
                .flat_map(|n| {
                    find_all(n, start, end)
                        .into_iter()
                        .map(|i| (i, i + n.chars().count()))
                })
                .collect();
            ps.sort();
            for (pi, pe) in ps {
                if masked[pi] {
                    continue;
                }
                fallback.get_or_insert(pi);
                let stop = (pe..end)
                    .find(|&i| {
                        !masked[i] && (chars[i] == ';' || chars[i] == '.' && is_end_dot(chars, i))
                    })
                    .unwrap_or(end);
                let mut os: Vec<usize> = o_needles
                    .iter()
                    .flat_map(|n| find_all(n, pe, stop))
                    .collect();
                if let Some(x) = o_number {
                    os.extend(numbers(chars, masked, pe, stop, x));
                }
                os.sort();
                if let Some(&oi) = os.first() {
                    return Some(line_col(chars, if at_object { oi } else { pi }));
                }
            }
        }
        fallback.map(|i| line_col(chars, i))
    }
}

/// Starts of the bare numeric tokens in `from..to` whose value is `x`.
fn numbers(chars: &[char], masked: &[bool], from: usize, to: usize, x: f64) -> Vec<usize> {
    let num = |c: char| c.is_ascii_digit() || matches!(c, '+' | '-' | '.' | 'e' | 'E');
    let mut out = Vec::new();
    let mut i = from;
    while i < to {
        let starts = !masked[i]
            && (chars[i].is_ascii_digit() || matches!(chars[i], '+' | '-' | '.'))
            && (i == 0 || !(chars[i - 1].is_alphanumeric() || chars[i - 1] == ':'));
        if !starts {
            i += 1;
            continue;
        }
        let mut e = i;
        while e < to && num(chars[e]) {
            e += 1;
        }
        let token: String = chars[i..e].iter().collect();
        let token = token.trim_end_matches('.');
        if let Ok(v) = token.parse::<f64>()
            && (v == x || v.is_nan() && x.is_nan())
        {
            out.push(i);
        }
        i = e.max(i + 1);
    }
    out
}

/// Characters inside strings, IRIs and comments (where statement punctuation does not
/// count). The opening quote of a string is not masked, its content is.
fn mask(chars: &[char]) -> Vec<bool> {
    let mut m = vec![false; chars.len()];
    let mut i = 0;
    while i < chars.len() {
        match chars[i] {
            '#' => {
                while i < chars.len() && chars[i] != '\n' {
                    m[i] = true;
                    i += 1;
                }
            }
            '<' => {
                let mut j = i + 1;
                while j < chars.len() && chars[j] != '>' && !chars[j].is_whitespace() {
                    j += 1;
                }
                if j < chars.len() && chars[j] == '>' {
                    for k in m.iter_mut().take(j + 1).skip(i + 1) {
                        *k = true;
                    }
                    i = j + 1;
                } else {
                    i += 1;
                }
            }
            q @ ('"' | '\'') => {
                let mut j = i + 1;
                while j < chars.len() && chars[j] != q && chars[j] != '\n' {
                    if chars[j] == '\\' {
                        m[j] = true;
                        j += 1;
                    }
                    if j < chars.len() {
                        m[j] = true;
                    }
                    j += 1;
                }
                i = j + 1;
            }
            _ => i += 1,
        }
    }
    m
}

/// A `.` that ends a statement (followed by whitespace, a comment or the end).
fn is_end_dot(chars: &[char], i: usize) -> bool {
    chars
        .get(i + 1)
        .is_none_or(|c| c.is_whitespace() || *c == '#')
}

fn statement_end(chars: &[char], masked: &[bool], from: usize) -> usize {
    (from..chars.len())
        .find(|&i| !masked[i] && chars[i] == '.' && is_end_dot(chars, i))
        .unwrap_or(chars.len())
}

/// `needle` at `i..e` is a whole token.
fn boundary(chars: &[char], i: usize, e: usize, masked: &[bool], needle: &[char]) -> bool {
    let quoted = matches!(needle.first(), Some('"' | '\'' | '<'));
    if !quoted && masked[i] {
        return false;
    }
    let word = |c: char| c.is_alphanumeric() || c == '_' || c == ':' || c == '-';
    let before = i == 0 || !word(chars[i - 1]) && chars[i - 1] != '.' && chars[i - 1] != '"';
    let after = chars.get(e).is_none_or(|&c| {
        let decimal_point = c == '.' && chars.get(e + 1).is_some_and(|d| d.is_ascii_digit());
        !(c.is_alphanumeric() || matches!(c, '_' | '-' | ':') || decimal_point)
    });
    before && after
}

fn line_col(chars: &[char], i: usize) -> (usize, usize) {
    let line = chars[..i].iter().filter(|c| **c == '\n').count() + 1;
    let col = i - chars[..i]
        .iter()
        .rposition(|c| *c == '\n')
        .map_or(0, |p| p + 1)
        + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lit(v: &str, dt: &str) -> Literal {
        Literal::new_typed_literal(v, NamedNode::new_unchecked(format!("{}{dt}", vocab::XSD)))
    }

    #[test]
    fn numeric_literals() {
        assert_eq!(numeric(&lit("8.0", "decimal")), Some(8.0));
        assert_eq!(numeric(&lit("-8", "integer")), Some(-8.0));
        assert_eq!(numeric(&lit("1e308", "double")), Some(1e308));
        assert!(numeric(&lit("NaN", "double")).unwrap().is_nan());
        assert_eq!(numeric(&lit("INF", "double")), Some(f64::INFINITY));
        assert_eq!(numeric(&lit("abc", "double")), None);
        assert_eq!(numeric(&lit("inf", "double")), None);
        assert_eq!(numeric(&lit("1e3", "decimal")), None);
        assert_eq!(numeric(&lit("8.0", "string")), None);
    }

    #[test]
    fn triples_are_located_at_their_object() {
        let text = "@prefix asm: <http://x#> .\n@prefix kb: <http://k#> .\nkb:a asm:hasFeature kb:f1 , kb:f2 .\nkb:f1 a asm:Body ;\n  asm:diameter \"8.0\" ; # 8.0 mm\n  asm:length 8.0 .\n";
        let pre = vec![
            ("asm".to_string(), "http://x#".to_string()),
            ("kb".to_string(), "http://k#".to_string()),
        ];
        let s: Term = NamedNode::new_unchecked("http://k#f1").into();
        let d = NamedNode::new_unchecked("http://x#diameter");
        let o: Term = Literal::new_simple_literal("8.0").into();
        assert_eq!(locate_triple(text, &pre, &s, &d, &o, true), Some((5, 16)));
        assert_eq!(locate_triple(text, &pre, &s, &d, &o, false), Some((5, 3)));
        let l = NamedNode::new_unchecked("http://x#length");
        let o: Term = lit("8.0", "decimal").into();
        assert_eq!(locate_triple(text, &pre, &s, &l, &o, true), Some((6, 14)));
        // the store's canonical form of a number (8 for 8.0) is found by value
        let o: Term = lit("8", "decimal").into();
        assert_eq!(locate_triple(text, &pre, &s, &l, &o, true), Some((6, 14)));
        let a: Term = NamedNode::new_unchecked("http://k#a").into();
        let hf = NamedNode::new_unchecked("http://x#hasFeature");
        let f2: Term = NamedNode::new_unchecked("http://k#f2").into();
        assert_eq!(locate_triple(text, &pre, &a, &hf, &f2, true), Some((3, 29)));
    }
}
