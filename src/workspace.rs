//! The composition root: the pipeline's stages put together from plain settings.
//!
//! A [`Workspace`] knows where the knowledge comes from (the shipped ontology, KB and
//! rules, plus the user's files) and how far each stage may go. From it:
//!
//! - [`Workspace::reason`]: load the KB and a mission, run the rules → [`Reasoned`]
//!   (which skills apply to which attachment and why: [`Reasoned::attachment_skills`]);
//! - [`Workspace::pipeline`]: mission plan (replanned from the attachments done) and the
//!   validated HTN task plan → [`Pipeline`];
//! - [`Workspace::synthesize`]: the behavior tree with the KB's precompiled repairs;
//! - [`run_tree`] (or [`Run`], to drop the document and the plan first): tick it in the
//!   simulated world;
//! - the contingency engine (`crate::contingency`) decides on a failure and replans
//!   from a [`Pipeline`].
//!
//! The command line, the demo, the contingency engine and `asmkb serve` all go through
//! this module; it knows nothing of clap or HTTP. Nothing here prints: warnings come
//! back with the values ([`Reasoned::warnings`]), errors as a [`Failure`].
//!
//! ```
//! use asmkb::workspace::{MissionSource, Workspace};
//! # let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
//! let ws = Workspace::shipped(&home);
//! let mission = home.join("examples/paper-example.yaml");
//! let p = ws.pipeline(MissionSource::File(&mission), &[])?;
//! assert!(!p.mission_plan.steps.is_empty());
//! let tree = ws.synthesize(&p)?;
//! let (run, _world) = asmkb::workspace::run_tree(&p.task_plan, &tree, &p.policy, 10_000)?;
//! assert!(run.goal_reached);
//! # Ok::<(), asmkb::workspace::Failure>(())
//! ```

use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::bt::{self, BehaviorTreeDoc, RepairPolicy, SimWorld, Status, Tree};
use crate::diag::{self, Diagnostic};
use crate::htn::{self, HtnLimits, TaskPlan};
use crate::kb::geometry::{self, Grounding};
use crate::kb::mates::{self, Mates};
use crate::kb::reason::{ReasonError, RuleSources, load_rules};
use crate::kb::{KbSources, KnowledgeBase, domain, policy};
use crate::mission;
use crate::mission_planner::{self, MissionPlan};
use crate::rules::{self, Limits, Model, Pred, Program, Term};
use crate::vocab;

/// How a request to the workspace failed.
#[derive(Debug)]
pub enum Failure {
    /// The input is invalid: these diagnostics say what, where and how to fix it.
    Invalid(Vec<Diagnostic>),
    /// Already reported to the user by a front end (e.g. as JSON); exit with this code.
    Reported(u8),
    /// A resource limit stopped the work; the diagnostic names the setting to raise.
    Limit(Diagnostic),
    /// Not the user's fault (a bug, or the machine).
    Internal(String),
}

impl std::fmt::Display for Failure {
    /// One line: the diagnostics (with their hints, `; `-separated), the limit or the
    /// internal error.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let one_line = |d: &Diagnostic| {
            d.to_string()
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join("; ")
        };
        match self {
            Failure::Invalid(ds) => {
                let texts: Vec<String> = ds.iter().map(one_line).collect();
                f.write_str(&texts.join("; "))
            }
            Failure::Reported(code) => write!(f, "already reported (exit {code})"),
            Failure::Limit(d) => f.write_str(&one_line(d)),
            Failure::Internal(e) => write!(f, "internal error: {e}"),
        }
    }
}

impl std::error::Error for Failure {}

impl Failure {
    /// The exit code, as README's table gives it: 1 invalid input, 3 a limit reached,
    /// 4 an internal or I/O error (a file that cannot be read, listed or written).
    pub fn exit_code(&self) -> u8 {
        match self {
            Failure::Invalid(d) if d.iter().any(|d| d.is_error() && d.code == "io") => 4,
            // a limit reported among the input's diagnostics (it names its flag)
            Failure::Invalid(d)
                if d.iter()
                    .any(|d| d.is_error() && LIMIT_CODES.contains(&d.code)) =>
            {
                3
            }
            Failure::Invalid(_) => 1,
            Failure::Reported(c) => *c,
            Failure::Limit(_) => 3,
            Failure::Internal(_) => 4,
        }
    }
}

impl From<Vec<Diagnostic>> for Failure {
    fn from(d: Vec<Diagnostic>) -> Self {
        Failure::Invalid(d)
    }
}

impl From<Diagnostic> for Failure {
    fn from(d: Diagnostic) -> Self {
        Failure::Invalid(vec![d])
    }
}

/// Diagnostic codes of limits reached while reading an input: exit 3, like
/// [`Failure::Limit`].
pub const LIMIT_CODES: &[&str] = &["yaml-too-large"];

/// The folder holding ontology/, kb/ and rules/: `flag`, else `$ASMKB_HOME`, else the
/// folder asmkb was built from, else the current folder.
pub fn resolve_home(flag: Option<&Path>) -> PathBuf {
    if let Some(h) = flag {
        return h.to_path_buf();
    }
    if let Some(h) = std::env::var_os("ASMKB_HOME") {
        return PathBuf::from(h);
    }
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    if built.join("ontology").is_dir() {
        return built;
    }
    PathBuf::from(".")
}

/// Where the knowledge comes from.
#[derive(Clone, Debug)]
pub struct KbSettings {
    /// The folder holding the shipped ontology/, kb/ and rules/ (`None`: see
    /// [`resolve_home`]).
    pub home: Option<PathBuf>,
    /// The user's own Turtle files or folders.
    pub kb: Vec<PathBuf>,
    /// Do not load the shipped ontology/, kb/ and rules/.
    pub no_kb: bool,
    /// Input files larger than this many bytes are refused before being read.
    pub max_file_size: u64,
    /// The most YAML nodes a mission may have (`--max-yaml-nodes`; `None`: scaled with
    /// the file, see [`mission::yaml::YamlLimits`]).
    pub max_yaml_nodes: Option<usize>,
    /// SPARQL endpoints to read the KB from (`--kb-endpoint`), which graphs, and the
    /// snapshot read (once per process: see [`crate::store`]).
    pub remote: crate::store::kb::RemoteKb,
}

impl KbSettings {
    /// The shipped ontology and KB under `home`, no extra files, the default size limit.
    pub fn shipped(home: impl Into<PathBuf>) -> KbSettings {
        KbSettings {
            home: Some(home.into()),
            kb: Vec::new(),
            no_kb: false,
            max_file_size: crate::kb::DEFAULT_MAX_FILE_SIZE,
            max_yaml_nodes: None,
            remote: Default::default(),
        }
    }

    /// The resolved home folder.
    pub fn home(&self) -> PathBuf {
        resolve_home(self.home.as_deref())
    }

    /// The KB loader's sources.
    pub fn sources(&self) -> KbSources {
        let mut s = KbSources::new(self.home());
        s.shipped = !self.no_kb;
        s.extra = self.kb.clone();
        s.max_file_size = self.max_file_size;
        s
    }
}

/// The largest behavior tree asmkb builds or reads, in nodes (a 1,000-part mission's
/// tree has about 12,000).
pub const DEFAULT_MAX_TREE_NODES: usize = 1_000_000;

/// How far the task planner searches and how large a tree may grow.
#[derive(Clone, Debug)]
pub struct PlanLimits {
    pub htn: HtnLimits,
    /// Trees of more nodes than this (SubTrees expanded) are refused, unless
    /// `tree_growth` allows more.
    pub max_tree_nodes: usize,
    /// A tree may also have this many expanded nodes per node as written (SubTrees
    /// counted once), so the bound grows with the mission while a SubTree bomb (each
    /// level naming the next twice) is still refused; 0 makes `max_tree_nodes` fixed.
    pub tree_growth: usize,
}

impl Default for PlanLimits {
    fn default() -> Self {
        PlanLimits {
            htn: HtnLimits::default(),
            max_tree_nodes: DEFAULT_MAX_TREE_NODES,
            tree_growth: 16,
        }
    }
}

impl PlanLimits {
    /// The bound for a tree of `written` nodes as written.
    pub fn tree_node_limit(&self, written: usize) -> usize {
        self.max_tree_nodes
            .max(self.tree_growth.saturating_mul(written))
    }

    /// The most nodes read from an XML text of `len` bytes (a node takes at least 4
    /// bytes, `<A/>`): with a growing bound, what the text can hold.
    pub fn read_limit(&self, len: usize) -> usize {
        if self.tree_growth == 0 {
            self.max_tree_nodes
        } else {
            self.max_tree_nodes.max(len / 4)
        }
    }

    /// A tree of more nodes than [`PlanLimits::tree_node_limit`] is a limit failure.
    /// The nodes counted are the built tree's: every SubTree instance with its body.
    pub fn check_tree(&self, doc: &BehaviorTreeDoc, what: &str) -> Result<(), Failure> {
        let n = doc.node_count();
        let built = bt::engine::expanded_node_count(doc);
        let limit = self.tree_node_limit(n);
        if n.max(built) <= limit {
            return Ok(());
        }
        let shown = if built == usize::MAX {
            "more than 18446744073709551615".to_string()
        } else {
            n.max(built).to_string()
        };
        let why = if limit > self.max_tree_nodes {
            format!(" ({} per node of the tree as written)", self.tree_growth)
        } else {
            String::new()
        };
        Err(Failure::Limit(
            Diagnostic::error(
                "tree-limit",
                format!(
                    "{what} has {shown} nodes with its SubTrees expanded, more than the limit of {limit}{why}"
                ),
            )
            .hint("raise the limit with --max-tree-nodes N"),
        ))
    }
}

/// Which rules run and how far.
#[derive(Clone, Debug, Default)]
pub struct RuleSettings {
    /// The user's own rule files, run together with the shipped rules/*.dl.
    pub rules: Vec<PathBuf>,
    /// Bounds of rule evaluation.
    pub limits: Limits,
    /// Bounds of the task planner and the tree.
    pub plan: PlanLimits,
}

/// Where a mission comes from: its file, or text that stands for a file (a mission
/// rewritten in memory, such as a part's type changed, or posted to the server: its
/// diagnostics and locations name `path`).
#[derive(Clone, Copy, Debug)]
pub enum MissionSource<'a> {
    File(&'a Path),
    Text { path: &'a Path, text: &'a str },
}

impl MissionSource<'_> {
    fn path(&self) -> &Path {
        match self {
            MissionSource::File(p) | MissionSource::Text { path: p, .. } => p,
        }
    }
}

/// Reads a mission (bounded, UTF-8 checked) and parses it.
pub fn read_mission(
    source: MissionSource<'_>,
    max_bytes: u64,
) -> Result<mission::Mission, Vec<Diagnostic>> {
    read_mission_partial(source, max_bytes, None).map_err(|(_, d)| d)
}

/// [`read_mission`] with at most `max_yaml_nodes` YAML nodes (`None`: the default).
pub fn read_mission_with(
    source: MissionSource<'_>,
    max_bytes: u64,
    max_yaml_nodes: Option<usize>,
) -> Result<mission::Mission, Vec<Diagnostic>> {
    read_mission_partial(source, max_bytes, max_yaml_nodes).map_err(|(_, d)| d)
}

/// [`read_mission_with`], returning with the errors the partial mission that could be
/// read ([`mission::parse_mission_partial`]), for the checks that need the KB.
fn read_mission_partial(
    source: MissionSource<'_>,
    max_bytes: u64,
    max_yaml_nodes: Option<usize>,
) -> Result<mission::Mission, (Option<Box<mission::Mission>>, Vec<Diagnostic>)> {
    let display = source.path().display().to_string();
    let read;
    let text = match source {
        MissionSource::Text { text, .. } => text,
        MissionSource::File(path) => {
            read = read_mission_text(path, max_bytes).map_err(|d| (None, d))?;
            read.as_str()
        }
    };
    let mut limits = mission::MissionLimits::default();
    limits.yaml.max_nodes = max_yaml_nodes;
    match mission::parse_mission_partial(&display, text, limits) {
        (Some(m), errs) if errs.is_empty() => Ok(m),
        (partial, errs) => Err((
            partial.map(Box::new),
            errs.iter().map(Diagnostic::from).collect(),
        )),
    }
}

/// A mission file's text: read bounded, UTF-8 checked (an invalid byte is reported at
/// its line and column).
pub fn read_mission_text(path: &Path, max_bytes: u64) -> Result<String, Vec<Diagnostic>> {
    let display = path.display().to_string();
    let bytes = crate::kb::load::read_bounded(path, &display, max_bytes).map_err(|d| vec![d])?;
    match String::from_utf8(bytes) {
        Ok(t) => Ok(t),
        Err(e) => {
            let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let line = valid.iter().filter(|b| **b == b'\n').count() + 1;
            let col = String::from_utf8_lossy(valid)
                .rsplit('\n')
                .next()
                .map(|l| l.chars().count() + 1)
                .unwrap_or(1);
            Err(vec![
                Diagnostic::error("invalid-utf8", "the mission file is not valid UTF-8")
                    .at(diag::Location::new(display, line, col))
                    .hint("save the file as UTF-8"),
            ])
        }
    }
}

/// A KB with its rules evaluated and the derived triples in its inferred graph.
pub struct Reasoned {
    pub kb: KnowledgeBase,
    pub program: Program,
    pub model: Model,
    /// The mission's mates (kb::mates), and what their checks found.
    pub mates: Mates,
    pub mate_diagnostics: Vec<Diagnostic>,
    /// What loading found that does not stop the work (and, from
    /// [`Workspace::reason`] and [`Workspace::pipeline`], the geometry's warnings).
    pub warnings: Vec<Diagnostic>,
}

/// What the rules say of one attachment: its type, arm and applicable skills.
#[derive(Clone, Debug, PartialEq)]
pub struct AttachmentSkills {
    /// The attachment's id in the mission.
    pub id: String,
    /// Its IRI in the mission's namespace.
    pub term: Term,
    /// Its attachment types (one when the mission is well formed).
    pub types: Vec<Term>,
    /// The skills that apply to it (`asm:applicableSkill`).
    pub skills: Vec<Term>,
    /// The arms assigned to it.
    pub arms: Vec<Term>,
}

impl Reasoned {
    /// Refuses a mission whose attachments cannot be built (no mate, a contradicted
    /// type, a fit no primitive makes).
    pub fn require_mates(&self) -> Result<(), Failure> {
        if self.mate_diagnostics.iter().any(Diagnostic::is_error) {
            return Err(Failure::Invalid(self.mate_diagnostics.clone()));
        }
        Ok(())
    }

    /// The mission's attachments (or only `only`) with their types, skills and arms; an
    /// unknown id is an error with a suggestion.
    ///
    /// ```
    /// use asmkb::workspace::{MissionSource, Workspace};
    /// # let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    /// let ws = Workspace::shipped(&home);
    /// let m = home.join("examples/paper-example.yaml");
    /// let r = ws.reason(Some(MissionSource::File(&m)))?;
    /// let rows = r.attachment_skills(None)?;
    /// let first = &rows[0];
    /// assert!(!first.skills.is_empty());
    /// // and why the first skill applies: a proof tree down to the KB's facts
    /// let proof = r.why_skill(first, &first.skills[0]).expect("a derived fact has a proof");
    /// assert!(proof.to_string().contains("applicableSkill"));
    /// # Ok::<(), asmkb::workspace::Failure>(())
    /// ```
    pub fn attachment_skills(&self, only: Option<&str>) -> Result<Vec<AttachmentSkills>, Failure> {
        let Some(info) = self.kb.mission() else {
            return Err(Diagnostic::error("no-mission", "no mission is loaded")
                .hint("pass a mission file")
                .into());
        };
        if let Some(a) = only
            && !info.attachments.iter().any(|x| x == a)
        {
            return Err(Diagnostic::error(
                "unknown-attachment",
                format!("mission `{}` has no attachment `{a}`", info.name),
            )
            .hint(mission::suggest(a, &info.attachments, "attachments"))
            .into());
        }
        let m = &self.model;
        let objects = |pred: &Pred, s: &Term| -> Vec<Term> {
            let mut v: Vec<Term> = m
                .facts(pred)
                .into_iter()
                .filter(|row| row[0] == *s)
                .map(|row| row[1].clone())
                .collect();
            v.sort();
            v.dedup();
            v
        };
        let asm = |local: &str| Pred::iri(&vocab::asm(local));
        let (skill_p, type_p, arm_p) = (
            asm("applicableSkill"),
            asm("attachmentType"),
            asm("assignedArm"),
        );
        Ok(info
            .attachments
            .iter()
            .filter(|id| only.is_none_or(|a| a == id.as_str()))
            .map(|id| {
                let term = Term::iri(&format!("{}{id}", info.namespace));
                AttachmentSkills {
                    id: id.clone(),
                    types: objects(&type_p, &term),
                    skills: objects(&skill_p, &term),
                    arms: objects(&arm_p, &term),
                    term,
                }
            })
            .collect())
    }

    /// Why `skill` applies to the attachment: the proof of `asm:applicableSkill`.
    pub fn why_skill(&self, a: &AttachmentSkills, skill: &Term) -> Option<rules::Proof> {
        self.model.explain(
            &Pred::iri(&vocab::asm("applicableSkill")),
            &[a.term.clone(), skill.clone()],
        )
    }
}

/// What the geometry grounding computed on the way to the model.
pub struct GeometryOutcome {
    /// Features inferred from shapes.
    pub features: Grounding,
    /// Casts and the blocked-by relations they derive.
    pub casts: Grounding,
    /// Disagreements between derived and declared relations (and, when shapes are not
    /// strict, the shapes that could not be built), then the rule-body predicates that
    /// nothing defines (`undefined-predicate`).
    pub warnings: Vec<Diagnostic>,
}

/// Everything the pipeline produced for one mission.
pub struct Pipeline {
    pub reasoned: Reasoned,
    pub mission_plan: MissionPlan,
    pub task_plan: TaskPlan,
    pub policy: RepairPolicy,
}

/// The plans of a mission without the KB they were read from
/// ([`Workspace::plans`]).
pub struct Plans {
    /// The mission's name (its plan is dropped before the task planner runs).
    pub mission: String,
    pub task_plan: TaskPlan,
    pub policy: RepairPolicy,
}

/// The task planner's inputs, read from the KB and the model.
struct TaskInputs {
    domain: htn::Domain,
    problem: htn::TaskProblem,
    policy: RepairPolicy,
}

/// The task inputs but the task problem, which is built from the mission plan.
struct TaskInputsHead {
    mission_plan: MissionPlan,
    domain: htn::Domain,
    policy: RepairPolicy,
}

impl TaskInputsHead {
    fn with(self, problem: htn::TaskProblem) -> (TaskInputs, MissionPlan) {
        let inputs = TaskInputs {
            domain: self.domain,
            problem,
            policy: self.policy,
        };
        (inputs, self.mission_plan)
    }
}

/// The result of running a tree in the simulated world.
pub struct RunReport {
    pub status: Status,
    pub ticks: usize,
    pub actions: usize,
    pub attachments_done: Vec<String>,
    pub goal_reached: bool,
}

/// The knowledge's sources and the stages' limits: everything the pipeline needs
/// besides a mission.
#[derive(Clone, Debug)]
pub struct Workspace {
    pub kb: KbSettings,
    pub rules: RuleSettings,
}

fn invalid<E>(e: &E) -> Failure
where
    for<'a> &'a E: Into<Diagnostic>,
{
    Failure::Invalid(vec![e.into()])
}

/// A rule-evaluation failure (a limit is [`Failure::Limit`]).
pub fn reason_failure(e: ReasonError) -> Failure {
    match e {
        ReasonError::Eval(e) => Failure::Limit(Diagnostic::from(&e)),
        ReasonError::Kb(e) => Failure::Internal(e.to_string()),
    }
}

impl Workspace {
    /// The shipped knowledge under `home` with the default limits.
    pub fn shipped(home: impl Into<PathBuf>) -> Workspace {
        Workspace::new(KbSettings::shipped(home), RuleSettings::default())
    }

    pub fn new(kb: KbSettings, rules: RuleSettings) -> Workspace {
        Workspace { kb, rules }
    }

    /// Loads the KB and, if given, a mission; collects the diagnostics of both. Returns
    /// the KB's warnings beside it. A mission with errors of its own still has its part
    /// and attachment types checked against the KB, so one run reports every error.
    pub fn load(
        &self,
        mission: Option<MissionSource<'_>>,
    ) -> Result<(KnowledgeBase, Vec<Diagnostic>), Failure> {
        let loaded = match self.kb.remote.graphs() {
            Ok(remote) => {
                let mut sources = self.kb.sources();
                sources.remote = remote;
                KnowledgeBase::load(&sources)
            }
            Err(d) => Err(d),
        };
        let parsed =
            mission.map(|m| read_mission_partial(m, self.kb.max_file_size, self.kb.max_yaml_nodes));
        match (loaded, parsed) {
            (Ok((kbase, warnings)), None) => Ok((kbase, warnings)),
            (Ok((mut kbase, mut warnings)), Some(Ok(m))) => match kbase.add_mission(&m) {
                Ok(_) => Ok((kbase, warnings)),
                Err(errors) => {
                    warnings.extend(errors);
                    Err(Failure::Invalid(warnings))
                }
            },
            (Ok((kbase, mut warnings)), Some(Err((partial, d)))) => {
                warnings.extend(d);
                if let Some(m) = partial {
                    warnings.extend(kbase.mission_type_errors(&m));
                }
                Err(Failure::Invalid(warnings))
            }
            (Err(mut d), parsed) => {
                if let Some(Err((_, more))) = parsed {
                    d.extend(more);
                }
                Err(Failure::Invalid(d))
            }
        }
    }

    /// Parses the rules (shipped unless `no_kb`, plus the user's); errors are
    /// diagnostics.
    pub fn program(&self) -> Result<Program, Vec<Diagnostic>> {
        load_rules(&RuleSources {
            home: self.kb.home(),
            shipped: !self.kb.no_kb,
            extra: self.rules.rules.clone(),
            max_file_size: self.kb.max_file_size,
        })
    }

    /// Loads the KB (and mission) and the rules, reporting the problems of both
    /// together, then evaluates. A shape that cannot be built is an error; the
    /// geometry's warnings join [`Reasoned::warnings`].
    pub fn reason(&self, mission: Option<MissionSource<'_>>) -> Result<Reasoned, Failure> {
        let (mut r, geometry) = self.reason_with_geometry(mission, true)?;
        r.warnings.extend(geometry.warnings);
        Ok(r)
    }

    /// [`Workspace::reason`], returning what geometry computed. With `strict_shapes`, a
    /// shape that cannot be built is an input error; without, it is one of the
    /// geometry's warnings.
    pub fn reason_with_geometry(
        &self,
        mission: Option<MissionSource<'_>>,
        strict_shapes: bool,
    ) -> Result<(Reasoned, GeometryOutcome), Failure> {
        let (kbase, load_warnings, program) = self.load_with_program(mission)?;
        crate::allocator::mark("loaded");
        self.reason_loaded(kbase, load_warnings, program, strict_shapes)
    }

    /// Loads the KB (and mission) and parses the rules, reporting the problems of both
    /// together; returns the KB's warnings beside them. [`Workspace::reason_loaded`]
    /// evaluates (`asmkb query` does when the query can see what the rules derive).
    pub fn load_with_program(
        &self,
        mission: Option<MissionSource<'_>>,
    ) -> Result<(KnowledgeBase, Vec<Diagnostic>, Program), Failure> {
        let loaded = self.load(mission);
        let program = self.program();
        match (loaded, program) {
            (Ok((k, w)), Ok(p)) => Ok((k, w, p)),
            (Err(Failure::Invalid(mut a)), Err(b)) => {
                a.extend(b);
                Err(Failure::Invalid(a))
            }
            (Err(e), _) => Err(e),
            (Ok((_, mut w)), Err(b)) => {
                w.extend(b);
                Err(Failure::Invalid(w))
            }
        }
    }

    /// The second half of [`Workspace::reason_with_geometry`]: shapes, geometry and the
    /// rules over a KB [`Workspace::load_with_program`] loaded.
    pub fn reason_loaded(
        &self,
        mut kbase: KnowledgeBase,
        load_warnings: Vec<Diagnostic>,
        program: Program,
        strict_shapes: bool,
    ) -> Result<(Reasoned, GeometryOutcome), Failure> {
        let limits = &self.rules.limits;
        // Shapes first: features inferred from them feed the rules (an unknown
        // cylindrical part gets a cylindrical body, hence insertion).
        let bad_shapes = geometry::check_shapes(&kbase);
        if strict_shapes && bad_shapes.iter().any(Diagnostic::is_error) {
            let mut all = load_warnings;
            all.extend(bad_shapes);
            return Err(Failure::Invalid(all));
        }
        let features =
            geometry::ground(&mut kbase).map_err(|e| Failure::Internal(e.to_string()))?;
        let model = kbase
            .materialize(&program, limits)
            .map_err(reason_failure)?;
        crate::allocator::mark("materialized");
        // Blocked-by relations derived from placements join the declared ones (warned
        // where they disagree).
        let (mut model, casts, mut warnings) =
            geometry::merge_blocks(&mut kbase, &program, limits, model).map_err(reason_failure)?;
        if !strict_shapes {
            warnings.extend(bad_shapes);
            diag::sort(&mut warnings);
        }
        // A rule-body predicate nothing defines, declares or uses (a typo).
        warnings.extend(kbase.check_rule_predicates(&program, &model));
        for (name, ns) in kbase.prefixes() {
            if model.prefixes().get(name).is_none() {
                model.prefixes_mut().insert(name, ns);
            }
        }
        if let Some(m) = kbase.mission() {
            model.prefixes_mut().insert("m", &m.namespace);
        }
        let (mates, mate_diagnostics) = mates::assign(&kbase, &model);
        crate::allocator::mark("mates");
        Ok((
            Reasoned {
                kb: kbase,
                program,
                model,
                mates,
                mate_diagnostics,
                warnings: load_warnings,
            },
            GeometryOutcome {
                features,
                casts,
                warnings,
            },
        ))
    }

    /// KB + rules -> mission plan (replanned from the attachments `done`) -> validated
    /// task plan. The KB's and the geometry's warnings are in
    /// `pipeline.reasoned.warnings`.
    pub fn pipeline(
        &self,
        mission: MissionSource<'_>,
        done: &[String],
    ) -> Result<Pipeline, Failure> {
        let r = self.reason(Some(mission))?;
        let (inputs, mission_plan) = Self::task_inputs(&r, done)?;
        let (task_plan, policy) = self.plan_tasks(inputs)?;
        Ok(Pipeline {
            reasoned: r,
            mission_plan,
            task_plan,
            policy,
        })
    }

    /// [`Workspace::pipeline`] for a caller that needs only the task plan: the KB and
    /// the model are dropped once the task planner's inputs are read from them, and the
    /// mission plan before the planner runs, so a large mission never holds the store,
    /// the facts and the task plan at once (`asmkb bt`). The warnings come back beside
    /// the plans.
    pub fn plans(
        &self,
        mission: MissionSource<'_>,
        done: &[String],
    ) -> Result<(Plans, Vec<Diagnostic>), Failure> {
        let r = self.reason(Some(mission))?;
        let (inputs, mission, warnings) = Self::task_inputs_consuming(r, done)?;
        crate::allocator::mark("task inputs");
        let (task_plan, policy) = self.plan_tasks(inputs)?;
        crate::allocator::mark("task plan");
        Ok((
            Plans {
                mission,
                task_plan,
                policy,
            },
            warnings,
        ))
    }

    /// What the task planner needs, read from the KB and the model, and the mission
    /// plan it refines.
    fn task_inputs(r: &Reasoned, done: &[String]) -> Result<(TaskInputs, MissionPlan), Failure> {
        let head = Self::mission_and_domain(r, done)?;
        let problem = domain::task_problem_with(&r.kb, &r.model, &r.mates, &head.mission_plan)
            .map_err(|e| invalid(&e))?;
        Ok(head.with(problem))
    }

    /// [`Workspace::task_inputs`], dropping the rules' model as soon as the task facts'
    /// rows are read from it, the KB once the facts are assembled and the mission plan
    /// once the task problem is made from it, so the store, the facts and the task
    /// problem are never held at once. The mission's name and the KB's warnings come
    /// back beside the inputs.
    fn task_inputs_consuming(
        r: Reasoned,
        done: &[String],
    ) -> Result<(TaskInputs, String, Vec<Diagnostic>), Failure> {
        let head = Self::mission_and_domain(&r, done)?;
        let Reasoned {
            kb,
            model,
            mates,
            warnings,
            ..
        } = r;
        let rows = domain::task_fact_rows(&kb, &model, &mates).map_err(|e| invalid(&e))?;
        drop((model, mates));
        crate::allocator::mark("model dropped");
        let facts = rows.assemble(&kb).map_err(|e| invalid(&e))?;
        drop(kb);
        crate::allocator::mark("kb dropped");
        let problem = facts.problem(&head.mission_plan).map_err(|e| invalid(&e))?;
        let (inputs, mission_plan) = head.with(problem);
        Ok((inputs, mission_plan.mission, warnings))
    }

    /// The mission plan (replanned from the attachments `done`), the task domain and the
    /// repair policy: the task inputs that do not need the task facts.
    fn mission_and_domain(r: &Reasoned, done: &[String]) -> Result<TaskInputsHead, Failure> {
        r.require_mates()?;
        let problem = r.kb.plan_problem(&r.model)?;
        let idx = resolve_done(&problem, done)?;
        let mission_plan = if idx.is_empty() {
            mission_planner::plan(&problem)
        } else {
            mission_planner::replan(&problem, &idx)
        }
        .map_err(|e| invalid(&e))?;
        drop(problem);
        let domain = domain::load_domain(&r.kb, &r.model)
            .map_err(|es| Failure::Invalid(es.iter().map(Diagnostic::from).collect()))?;
        let policy = policy::repair_policy(&r.model)?;
        Ok(TaskInputsHead {
            mission_plan,
            domain,
            policy,
        })
    }

    /// The validated task plan, and the repair policy that goes with it.
    fn plan_tasks(&self, i: TaskInputs) -> Result<(TaskPlan, RepairPolicy), Failure> {
        let task_plan = htn::plan_tasks_owned(i.problem, &i.domain, &self.rules.plan.htn)
            .map_err(htn_failure)?;
        htn::validate(&task_plan).map_err(|e| {
            Failure::Internal(format!(
                "the task plan does not validate: {}",
                Diagnostic::from(&e)
            ))
        })?;
        Ok((task_plan, i.policy))
    }

    /// The behavior tree of a pipeline's task plan, with the KB's precompiled repairs;
    /// a tree over the node limit is a [`Failure::Limit`].
    pub fn synthesize(&self, p: &Pipeline) -> Result<BehaviorTreeDoc, Failure> {
        let doc = bt::synthesize(&p.task_plan, &p.policy).map_err(|e| invalid(&e))?;
        self.rules.plan.check_tree(&doc, "the synthesized tree")?;
        Ok(doc)
    }
}

/// A task-planner error as a failure: a limit names the setting to raise.
fn htn_failure(e: htn::HtnError) -> Failure {
    let mut d: Diagnostic = (&e).into();
    if let htn::HtnError::Limit { kind, .. } = &e {
        d.hint = Some(
            match kind {
                htn::LimitKind::Time => "raise the limit with --plan-timeout SECONDS",
                htn::LimitKind::Expansions => {
                    "raise the limit with --max-expansions N, or give methods stronger preconditions"
                }
                htn::LimitKind::Depth => {
                    "a method probably recurses without progress (check its subtasks); --max-plan-depth N raises the limit"
                }
            }
            .into(),
        );
        Failure::Limit(d)
    } else {
        Failure::Invalid(vec![d])
    }
}

/// Attachment ids as indices into the problem's attachments; an unknown id is an error
/// with a suggestion.
pub fn resolve_done(
    problem: &mission_planner::PlanProblem,
    done: &[String],
) -> Result<Vec<usize>, Failure> {
    done.iter()
        .map(|id| {
            problem
                .attachments
                .iter()
                .position(|a| &a.id == id)
                .ok_or_else(|| {
                    let ids: Vec<String> =
                        problem.attachments.iter().map(|a| a.id.clone()).collect();
                    Failure::Invalid(vec![
                        Diagnostic::error(
                            "unknown-attachment",
                            format!("`{id}` is named as done, but the mission does not declare it"),
                        )
                        .hint(mission::suggest(id, &ids, "attachments")),
                    ])
                })
        })
        .collect()
}

/// Ticks `doc` in the simulated world until it stops running (at most `max_ticks`):
/// [`Run::new`], then [`Run::finish`].
pub fn run_tree(
    plan: &TaskPlan,
    doc: &BehaviorTreeDoc,
    policy: &RepairPolicy,
    max_ticks: usize,
) -> Result<(RunReport, SimWorld), Failure> {
    Ok(Run::new(plan, doc, policy)?.finish(max_ticks))
}

/// A tree built to run in the simulated world, not yet ticked. It holds neither the
/// document nor the plan (only the plan's goal), so a caller may drop them before the
/// run: the built tree and the world's model are the run's memory.
pub struct Run {
    tree: Tree,
    world: SimWorld,
    goal: Vec<crate::logic::Atom>,
}

impl Run {
    /// Builds `doc` into a tickable tree (an invalid document is refused with its
    /// errors) and the world at `plan`'s initial state, acting as its primitives and
    /// `policy`'s achievers. The world keeps no event log (`SimWorld::log`, a string
    /// per port of every action): the report counts the events, and a caller that
    /// wants them builds the world itself.
    pub fn new(
        plan: &TaskPlan,
        doc: &BehaviorTreeDoc,
        policy: &RepairPolicy,
    ) -> Result<Run, Failure> {
        Run::in_world(doc, SimWorld::new(plan, doc, policy), plan.goal.clone())
    }

    /// A run of `doc` in `world`, made for the plan whose goal is `goal`: the world may
    /// be made before the document ([`SimWorld::with_manifests`] from a staged
    /// synthesis's manifests), so that the plan is dropped before the tree is built.
    pub fn in_world(
        doc: &BehaviorTreeDoc,
        mut world: SimWorld,
        goal: Vec<crate::logic::Atom>,
    ) -> Result<Run, Failure> {
        let tree = Tree::build_validated(doc)
            .map_err(|es| Failure::Invalid(es.iter().map(Diagnostic::from).collect()))?;
        world.keep_log = false;
        Ok(Run { tree, world, goal })
    }

    /// Ticks the tree until it stops running (at most `max_ticks` ticks); the report,
    /// and the world as the run left it.
    pub fn finish(mut self, max_ticks: usize) -> (RunReport, SimWorld) {
        let mut ticks = 0;
        let mut status = Status::Running;
        while status == Status::Running && ticks < max_ticks {
            status = self.tree.tick_once(&mut self.world);
            ticks += 1;
        }
        let world = self.world;
        (
            RunReport {
                status,
                ticks,
                actions: world.recorded,
                attachments_done: world.attachments_done(),
                goal_reached: world.all_hold(&self.goal),
            },
            world,
        )
    }
}

/// A rule-limit setting in seconds as a duration; not a positive number is a usage
/// error naming `flag`.
pub fn seconds(value: f64, flag: &str) -> Result<Duration, Failure> {
    if !(value.is_finite() && value > 0.0) {
        return Err(Diagnostic::error(
            "usage",
            format!("{flag} {value} is not a positive number of seconds"),
        )
        .hint(format!("pass e.g. {flag} 60"))
        .into());
    }
    Ok(Duration::from_secs_f64(value))
}
