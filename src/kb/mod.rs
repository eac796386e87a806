//! The knowledge-base layer: the only module that touches oxigraph.
//!
//! It loads the ontology, the shipped KB, the user's own Turtle (`--kb`) and a mission
//! into one in-memory [`oxigraph::store::Store`], one named graph per source, checks
//! that every `asm:`/`kb:` term used is declared somewhere, answers SPARQL, and hands
//! typed facts to the stages above it (they never see oxigraph types).
//!
//! # Internals
//!
//! the knowledge-base layer, the only module that uses oxigraph. `load` parses RDF
//! files on one thread while a second inserts (one named graph per file, every syntax
//! error collected thanks to oxttl's recovery, size bounded, typo'd `asm:`/`kb:` terms
//! located with a suggestion); `mission` resolves a mission's type names and emits its
//! triples with source locations; `deferred` holds the mission's triples and the
//! inferred graph back from the store until a reader needs them there (a SPARQL query,
//! a count, a read of a predicate, or subject and predicate, that held triples have:
//! `store()`, `store_for()`, `store_for_subject()`), since inserting them was a fifth
//! of the pipeline at 10,000 parts and no stage reads them from the store (the inferred
//! graph is held as the rules derived it, rule terms with a shared predicate IRI, and
//! becomes oxigraph triples only at that insert); `shacl` validates the loaded Turtle
//! against the vocabulary's SHACL shapes (`ontology/shacl/shapes.ttl`, a SHACL Core
//! subset, by the store's indexes) at load time: an error fails the load, each result
//! is located at its triple's value; `mates` assigns each (attachment, passive part)
//! one of the candidate mates `rules/mates.dl` derives, within each feature's capacity
//! (augmenting paths over the whole mission, deterministic, each mate saying why), and
//! refuses what cannot be built (no mate, a contradicted type, a taken hole, a fit no
//! primitive makes) with the pairs tried and why they fail: it enforces capacity and
//! checks, the rules choose; `query` runs SPARQL 1.1 over the union of graphs and
//! formats answers; `query_stream` runs a user's query (`asmkb query`): a pre-scan
//! bounds its nesting and length, it is parsed, evaluated and written on a thread with
//! a 1 GiB stack, a watchdog cancels it at the time or memory limit, and a row limit
//! stops the output, which is closed before the limit is reported; `reason` converts
//! the store's triples and the held mission triples to rule facts (with file and line
//! origins) and hands the derived triples back (held); `problem`, `domain`, `policy`
//! build the planner, HTN and BT inputs from the rules' model, by term id
//! (`rules::Pairs`: binary searches in each predicate's sorted facts), not from the
//! store (`domain::load_domain` reads the primitives, tasks and methods into
//! `DomainRows`, which `compile_domain()` turns into the `Domain`; `domain::task_facts`
//! reads the task problem's facts once into `FactRows`, which one `assemble()` turns
//! into `TaskFacts`; both row sets have a SPARQL form in the unit tests, checked to
//! give the same results; `TaskFacts::problem` turns any mission plan, a replan
//! included, into a task problem without touching the KB (each motion aims at its
//! mate's passive feature, a placement at the part's `asm:topFace`), with
//! `in-assembly(part)` for what done work already placed, so a motion left half made is
//! finished in place); `contingency` is the rule-based `Decide` implementation (a small
//! fact base copied from the model and compiled with the contingency rules once, as a
//! `rules::Prepared`; each observation adds the record's facts to it (`Prepared::with`,
//! an `Extra`) and evaluates; memoized; with a statistics snapshot of past episodes,
//! its rows are `repair_stat` facts of that base, `Reasoner::learning`). Graphs a
//! SPARQL store sent (`--kb-endpoint`, fetched by `crate::store`) are parsed by
//! `load::parse_remote` into their own named graphs, with no line index (a proof names
//! the graph and the endpoint); a shipped file whose stable graph IRI the store holds
//! is not read from disk. `exchange` turns Turtle into N-Triples for `kb push`, writes
//! a graph out (`--write-inferred`) and queries an episodes file (`--episodes`).

pub mod contingency;
mod deferred;
mod provenance;
pub use deferred::Derived;
pub mod domain;
pub mod exchange;
pub mod geometry;
pub mod load;
pub mod mates;
mod mission;
pub mod policy;
pub mod problem;
pub mod query;
pub mod query_stream;
pub mod reason;
pub mod shacl;
pub mod turtle_lines;

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use oxigraph::model::{NamedNode, Quad, Term, Triple};
use oxigraph::store::Store;
use thiserror::Error;

use crate::diag::{Diagnostic, Location};
use crate::fxhash::FxHashMap;
use crate::mission::{Mission, closest};
use crate::vocab;
pub use load::Role;
pub use mission::MissionInfo;
pub use query::{QueryAnswer, QueryForm, QueryFormat, QueryScope};
pub use query_stream::{QueryEnd, QueryLimit, QueryLimits};

/// Where the shipped ontology, KB and rules live, and what else to load.
#[derive(Debug, Clone)]
pub struct KbSources {
    /// The folder holding `ontology/`, `kb/` and `rules/`.
    pub home: PathBuf,
    /// Load `home/ontology` and `home/kb` (false with `--no-kb`).
    pub shipped: bool,
    /// The user's own files or folders (`--kb PATH`, repeatable).
    pub extra: Vec<PathBuf>,
    /// Files larger than this are refused before being read.
    pub max_file_size: u64,
    /// Named graphs read from SPARQL endpoints (`--kb-endpoint`); a shipped file whose
    /// stable graph IRI ([`vocab::SHIPPED_GRAPH_BASE`]) is among them is read from there
    /// instead of from disk.
    pub remote: Vec<RemoteGraph>,
}

/// A named graph read from a SPARQL endpoint: its IRI, the endpoint (as messages show
/// it, no credentials) and its triples as the endpoint sent them (N-Triples).
#[derive(Debug, Clone)]
pub struct RemoteGraph {
    pub graph: String,
    pub endpoint: String,
    pub ntriples: std::sync::Arc<Vec<u8>>,
}

impl RemoteGraph {
    /// How proofs and messages name it: `<graph> at endpoint`.
    pub fn display(&self) -> String {
        format!("<{}> at {}", self.graph, self.endpoint)
    }
}

impl KbSources {
    pub fn new(home: PathBuf) -> Self {
        KbSources {
            home,
            shipped: true,
            extra: Vec::new(),
            max_file_size: DEFAULT_MAX_FILE_SIZE,
            remote: Vec::new(),
        }
    }
}

/// 256 MiB.
pub const DEFAULT_MAX_FILE_SIZE: u64 = 256 * 1024 * 1024;

/// Errors of the KB layer that are not diagnostics of the user's input.
#[derive(Debug, Error)]
pub enum KbError {
    #[error("the in-memory store failed: {0}")]
    Store(String),
    #[error("SPARQL syntax error at {loc}: {message}")]
    QuerySyntax {
        loc: Location,
        message: String,
        hint: String,
    },
    /// `--format` cannot write the query's answer (CSV for a CONSTRUCT).
    #[error("{message}")]
    QueryFormat { message: String, hint: String },
    #[error("the query failed: {0}")]
    QueryEvaluation(String),
    #[error("SPARQL query too large at {loc}: {message}")]
    QueryShape { loc: Location, message: String },
    #[error("cannot write the results: {0}")]
    Output(String),
}

impl From<&KbError> for Diagnostic {
    fn from(e: &KbError) -> Diagnostic {
        match e {
            KbError::QuerySyntax { loc, message, hint } => {
                Diagnostic::error("sparql-syntax", format!("SPARQL syntax: {message}"))
                    .at(loc.clone())
                    .hint(hint.clone())
            }
            KbError::QueryFormat { message, hint } => {
                Diagnostic::error("query-format", message.clone()).hint(hint.clone())
            }
            KbError::QueryShape { loc, message } => {
                Diagnostic::error("sparql-too-large", message.clone())
                    .at(loc.clone())
                    .hint("split the query, or write the nested groups and chains flat")
            }
            other => Diagnostic::error("kb", other.to_string()),
        }
    }
}

fn store_err(e: impl std::fmt::Display) -> KbError {
    KbError::Store(e.to_string())
}

/// A part type of the catalog (or of a user file): a class below `asm:Part` outside
/// the ontology's own namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PartType {
    pub iri: String,
    /// The name missions use: the IRI's local name.
    pub name: String,
    pub label: Option<String>,
}

/// What `asmkb check` prints.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Summary {
    pub files: usize,
    pub triples: usize,
    pub part_types: usize,
    pub features: usize,
    pub skills: usize,
    pub repairs: usize,
    /// Rules evaluated and facts they derived (filled in by the caller that ran them).
    pub rules: usize,
    pub derived: usize,
    pub mission: Option<MissionSummary>,
}

#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct MissionSummary {
    pub name: String,
    pub parts: usize,
    pub attachments: usize,
    pub blocked_by: usize,
    pub stability_groups: usize,
}

/// A loaded source: which file, which graph, how many triples.
#[derive(Debug, Clone)]
pub struct SourceInfo {
    pub display: String,
    pub graph: String,
    pub role: Role,
    pub triples: usize,
}

/// The knowledge base: one in-memory store plus what we know about where each fact came from.
pub struct KnowledgeBase {
    /// The loaded files' graphs, and what of the rest a reader needed there (see
    /// [`deferred`]: read it through `store()` or `store_for()`).
    store: Store,
    /// The mission's triples and the inferred graph, until a reader needs them in
    /// `store`.
    deferred: deferred::DeferredCell,
    sources: Vec<SourceInfo>,
    mission: Option<MissionInfo>,
    /// Source locations of the triples we generated ourselves (missions, geometry),
    /// and the one copy of the mission's triples.
    provenance: provenance::Provenance,
    /// Prefixes the loaded files declare (first declaration of a name wins).
    prefixes: Vec<(String, String)>,
    /// The folder holding ontology/, kb/ and rules/.
    home: PathBuf,
    /// By file (as displayed): where its triples are written, for proofs.
    turtle: FxHashMap<String, std::sync::Arc<turtle_lines::LazyIndex>>,
}

impl std::fmt::Debug for KnowledgeBase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KnowledgeBase")
            .field("sources", &self.sources)
            .field("mission", &self.mission)
            .finish()
    }
}

impl KnowledgeBase {
    /// Loads every source. Returns the KB and its warnings, or every error found.
    pub fn load(sources: &KbSources) -> Result<(KnowledgeBase, Vec<Diagnostic>), Vec<Diagnostic>> {
        let mut inputs: Vec<(PathBuf, String, Role)> = Vec::new();
        let mut errors = Vec::new();
        if sources.shipped {
            for (dir, role) in [("ontology", Role::Ontology), ("kb", Role::Kb)] {
                let path = sources.home.join(dir);
                match load::rdf_files(&path) {
                    Ok(files) => inputs.extend(files.into_iter().filter_map(|f| {
                        let shown = display_path(&f, &sources.home);
                        // the endpoint's copy of a shipped graph replaces the file
                        let stable = shipped_graph(&shown);
                        if sources.remote.iter().any(|r| r.graph == stable) {
                            return None;
                        }
                        Some((f, shown, role))
                    })),
                    Err(d) => errors.push(d.hint(
                        "set --home (or ASMKB_HOME) to the folder that holds ontology/ and kb/",
                    )),
                }
            }
        }
        for extra in &sources.extra {
            match load::rdf_files(extra) {
                Ok(files) if files.is_empty() => errors.push(
                    Diagnostic::error(
                        "no-rdf-files",
                        format!(
                            "{} holds no .ttl, .nt, .nq, .trig or .rdf file",
                            extra.display()
                        ),
                    )
                    .hint("pass a Turtle file or a folder of them with --kb"),
                ),
                Ok(files) => inputs.extend(files.into_iter().map(|f| {
                    let shown = f.display().to_string();
                    (f, shown, Role::User)
                })),
                Err(d) => errors.push(d),
            }
        }
        // Parse on this thread while a second one inserts into the store: the
        // in-memory store's inserts cost as much as parsing, so the two overlap.
        let store = Store::new().map_err(|e| vec![Diagnostic::error("kb", e.to_string())])?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<Quad>>(16);
        let inserter = {
            let store = store.clone();
            std::thread::spawn(move || -> Result<(), KbError> {
                let mut loader = bulk_loader(&store);
                for batch in rx {
                    loader.load_quads(batch).map_err(store_err)?;
                }
                loader.commit().map_err(store_err)
            })
        };
        const BATCH: usize = 16 * 1024;
        let mut batch = Vec::with_capacity(BATCH);
        let mut parsed = Vec::new();
        let watched = |iri: &str| iri.starts_with(vocab::ASM) || iri.starts_with(vocab::KB);
        for (path, display, role) in &inputs {
            let mut sink = |q: Quad| {
                batch.push(q);
                if batch.len() >= BATCH {
                    let full = std::mem::replace(&mut batch, Vec::with_capacity(BATCH));
                    // A send fails only if the inserter stopped; its error is reported below.
                    let _ = tx.send(full);
                }
            };
            match load::parse_file(
                path,
                display,
                *role,
                sources.max_file_size,
                &watched,
                &mut sink,
            ) {
                Ok(p) => parsed.push(p),
                Err(ds) => errors.extend(ds),
            }
        }
        for r in &sources.remote {
            let mut sink = |q: Quad| {
                batch.push(q);
                if batch.len() >= BATCH {
                    let full = std::mem::replace(&mut batch, Vec::with_capacity(BATCH));
                    let _ = tx.send(full);
                }
            };
            match load::parse_remote(r, &watched, &mut sink) {
                Ok(p) => parsed.push(p),
                Err(ds) => errors.extend(ds),
            }
        }
        if !batch.is_empty() {
            let _ = tx.send(batch);
        }
        drop(tx);
        let inserted = inserter
            .join()
            .unwrap_or_else(|_| Err(KbError::Store("the inserting thread panicked".into())));
        errors.extend(check_terms(&parsed));
        if !errors.is_empty() {
            return Err(errors);
        }
        inserted.map_err(|e| vec![Diagnostic::from(&e)])?;
        // The vocabulary's shapes: an error fails the load (so no value that cannot be
        // a dimension reaches the rules); warnings are returned.
        let shapes = if sources.shipped {
            shacl::Shapes::shipped(&sources.home)?
        } else {
            None
        };
        let warnings = validate(shapes.as_ref(), &store, &parsed)?;
        let mut infos = Vec::new();
        let mut prefixes: Vec<(String, String)> = Vec::new();
        let mut turtle = FxHashMap::default();
        for p in parsed {
            // a graph read from an endpoint has no file lines: proofs name the graph
            if !p.remote {
                turtle.insert(
                    p.display.clone(),
                    std::sync::Arc::new(turtle_lines::LazyIndex::new(p.text, p.prefixes.clone())),
                );
            }
            for (name, ns) in &p.prefixes {
                if !prefixes.iter().any(|(n, _)| n == name) {
                    prefixes.push((name.clone(), ns.clone()));
                }
            }
            infos.push(SourceInfo {
                display: p.display,
                graph: p.graph.as_str().to_string(),
                role: p.role,
                triples: p.triples,
            });
        }
        Ok((
            KnowledgeBase {
                store,
                deferred: Default::default(),
                sources: infos,
                mission: None,
                provenance: Default::default(),
                prefixes,
                home: sources.home.clone(),
                turtle,
            },
            warnings,
        ))
    }

    /// The folder holding the shipped ontology/, kb/ and rules/.
    pub fn home(&self) -> &Path {
        &self.home
    }

    /// The prefixes declared by the loaded files, for printing.
    pub fn prefixes(&self) -> &[(String, String)] {
        &self.prefixes
    }

    pub fn sources(&self) -> &[SourceInfo] {
        &self.sources
    }

    pub fn mission(&self) -> Option<&MissionInfo> {
        self.mission.as_ref()
    }

    /// Number of quads in the store (all graphs), the held ones included.
    pub fn len(&self) -> usize {
        self.store()
            .and_then(|s| s.len().map_err(store_err))
            .unwrap_or(0)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The part types known to the KB (classes below `asm:Part` outside `asm:`).
    pub fn part_types(&self) -> Result<Vec<PartType>, KbError> {
        let q = format!(
            "SELECT DISTINCT ?t ?label WHERE {{ ?t <{sub}>+ <{part}> . OPTIONAL {{ ?t <{label}> ?label }} FILTER(isIRI(?t) && !STRSTARTS(STR(?t), \"{asm}\")) }} ORDER BY ?t",
            sub = vocab::RDFS_SUBCLASS_OF,
            part = vocab::asm("Part"),
            label = vocab::RDFS_LABEL,
            asm = vocab::ASM
        );
        let rows = self.select(&q)?;
        let mut out: Vec<PartType> = Vec::new();
        for row in rows {
            let Some(Term::NamedNode(t)) = &row[0] else {
                continue;
            };
            if out.last().is_some_and(|p| p.iri == t.as_str()) {
                continue;
            }
            let label = match &row[1] {
                Some(Term::Literal(l)) => Some(l.value().to_string()),
                _ => None,
            };
            out.push(PartType {
                iri: t.as_str().to_string(),
                name: local_name(t.as_str()).to_string(),
                label,
            });
        }
        Ok(out)
    }

    /// Why `name` (a part type name a mission or `--part-type` wrote) is not a usable
    /// part type although the KB names it: (why, what would fix it). `None` when no
    /// IRI outside the missions has that local name or label.
    pub fn part_type_problem(&self, name: &str) -> Option<(String, String)> {
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | '.'))
        {
            return None;
        }
        let q = format!(
            "SELECT DISTINCT ?s ?g WHERE {{ GRAPH ?g {{ ?s ?p ?o }} FILTER(isIRI(?s) && !STRSTARTS(STR(?s), \"{mission}\") && (STRENDS(STR(?s), \"#{name}\") || STRENDS(STR(?s), \"/{name}\") || (?p = <{label}> && STR(?o) = \"{name}\"))) }} ORDER BY ?s ?g",
            mission = vocab::MISSION_BASE,
            label = vocab::RDFS_LABEL,
        );
        let rows = self.select(&q).ok()?;
        let (Some(Term::NamedNode(s)), g) = (rows.first()?[0].clone(), rows.first()?[1].clone())
        else {
            return None;
        };
        let file = match g {
            Some(Term::NamedNode(g)) => self
                .sources
                .iter()
                .find(|x| x.graph == g.as_str())
                .map(|x| x.display.clone()),
            _ => None,
        }
        .unwrap_or_else(|| "the KB".into());
        let short = vocab::compact(s.as_str(), None);
        let objects = |p: &str| -> Vec<String> {
            let q = format!(
                "SELECT DISTINCT ?o WHERE {{ <{}> <{p}> ?o }} ORDER BY ?o",
                s.as_str()
            );
            self.select(&q)
                .unwrap_or_default()
                .into_iter()
                .filter_map(|r| match &r[0] {
                    Some(Term::NamedNode(n)) => Some(n.as_str().to_string()),
                    _ => None,
                })
                .collect()
        };
        let part = vocab::asm("Part");
        let below_part = |c: &str| -> bool {
            let q = format!(
                "ASK {{ <{c}> <{sub}>* <{part}> }}",
                sub = vocab::RDFS_SUBCLASS_OF
            );
            matches!(self.query(&q), Ok(QueryAnswer::Boolean(true)))
        };
        let classes = [
            format!("{}Class", vocab::OWL),
            format!("{}Class", vocab::RDFS),
        ];
        let types = objects(vocab::RDF_TYPE);
        let supers = objects(vocab::RDFS_SUBCLASS_OF);
        let is_class = !supers.is_empty() || types.iter().any(|t| classes.contains(t));
        let categories = "one of asm:Screw, asm:Bolt, asm:Nut, asm:Washer, asm:Dowel, asm:Pin, asm:Tile, asm:BasePlate, asm:LPlate, asm:Shaft, asm:Pulley, asm:Spacer, asm:Cap, asm:Belt, asm:Housing, asm:Bearing, asm:Motor (ontology/parts.ttl)";
        if s.as_str().starts_with(vocab::ASM) && is_class && below_part(s.as_str()) {
            return Some((
                format!("{short} is a category of the ontology, not a part type"),
                format!(
                    "declare a part type of that category, e.g. `kb:my-{name} a owl:Class ; rdfs:subClassOf {short} .`, and name it in the mission"
                ),
            ));
        }
        if !is_class {
            let of: Vec<String> = types
                .iter()
                .filter(|t| !classes.contains(t))
                .map(|t| vocab::compact(t, None))
                .collect();
            return Some(match of.first() {
                Some(t) => (
                    format!(
                        "{short} ({file}) is declared as an individual (a {t}), not as a class"
                    ),
                    format!(
                        "a part type is a class: write `{short} a owl:Class ; rdfs:subClassOf {t} .` (a category below asm:Part)"
                    ),
                ),
                None => (
                    format!(
                        "{short} ({file}) is named in the KB but declared neither as a class nor with a type"
                    ),
                    format!(
                        "declare it as a part type: `{short} a owl:Class ; rdfs:subClassOf` {categories}"
                    ),
                ),
            });
        }
        if !below_part(s.as_str()) {
            return Some((
                format!("{short} ({file}) is a class with no category: it is not below asm:Part"),
                format!("add `rdfs:subClassOf` {categories}"),
            ));
        }
        None
    }

    /// Attachment types: (IRI, names a mission may write for it).
    pub fn attachment_types(&self) -> Result<Vec<(String, Vec<String>)>, KbError> {
        let q = format!(
            "SELECT ?t ?label WHERE {{ ?t a <{at}> . OPTIONAL {{ ?t <{label}> ?label }} }} ORDER BY ?t",
            at = vocab::asm("AttachmentType"),
            label = vocab::RDFS_LABEL
        );
        let mut out: Vec<(String, Vec<String>)> = Vec::new();
        for row in self.select(&q)? {
            let Some(Term::NamedNode(t)) = &row[0] else {
                continue;
            };
            if out.last().is_none_or(|(iri, _)| iri != t.as_str()) {
                out.push((
                    t.as_str().to_string(),
                    vec![local_name(t.as_str()).to_string()],
                ));
            }
            if let Some(Term::Literal(l)) = &row[1] {
                out.last_mut().unwrap().1.push(l.value().to_string());
            }
        }
        Ok(out)
    }

    /// Adds a mission's triples in its own named graph. Resolves part and attachment
    /// types against the KB; reports every name it cannot resolve.
    pub fn add_mission(&mut self, m: &Mission) -> Result<&MissionInfo, Vec<Diagnostic>> {
        let part_types = self.part_types().map_err(|e| vec![Diagnostic::from(&e)])?;
        let att_types = self
            .attachment_types()
            .map_err(|e| vec![Diagnostic::from(&e)])?;
        let why = |name: &str| self.part_type_problem(name);
        let (info, triples) = mission::to_triples(m, &part_types, &att_types, &why)?;
        let graph = NamedNode::new_unchecked(info.graph.clone());
        let range = self.provenance.add_mission(triples);
        self.defer_graph(graph, range);
        self.sources.push(SourceInfo {
            display: m.file.clone(),
            graph: info.graph.clone(),
            role: Role::User,
            triples: info.triples,
        });
        self.mission = Some(info);
        Ok(self.mission.as_ref().unwrap())
    }

    /// The errors the KB finds in a mission's types (unknown or ambiguous part types,
    /// unknown attachment types), without adding it: for a mission that has errors of
    /// its own, so that every error of the file is reported in one run.
    pub fn mission_type_errors(&self, m: &Mission) -> Vec<Diagnostic> {
        let part_types = match self.part_types() {
            Ok(t) => t,
            Err(e) => return vec![Diagnostic::from(&e)],
        };
        let att_types = match self.attachment_types() {
            Ok(t) => t,
            Err(e) => return vec![Diagnostic::from(&e)],
        };
        let why = |name: &str| self.part_type_problem(name);
        mission::to_triples(m, &part_types, &att_types, &why)
            .err()
            .unwrap_or_default()
    }

    /// Where a triple was written, when we know it (mission triples have a line and
    /// column; Turtle triples name their file through their graph).
    pub fn provenance_of(&self, t: &Triple) -> Option<Location> {
        if let Some(l) = self.provenance.get(t.as_ref()) {
            return Some(l);
        }
        let store = self.store_for(t.predicate.as_str()).ok()?;
        for q in store
            .quads_for_pattern(
                Some(t.subject.as_ref()),
                Some(t.predicate.as_ref()),
                Some(t.object.as_ref()),
                None,
            )
            .flatten()
        {
            if let oxigraph::model::GraphName::NamedNode(g) = &q.graph_name {
                if let Some(s) = self.sources.iter().find(|s| s.graph == g.as_str()) {
                    return Some(Location::file_only(&s.display));
                }
                if g.as_str() == vocab::INFERRED_GRAPH {
                    return Some(Location::file_only("<inferred>"));
                }
            }
        }
        None
    }

    /// Runs a SELECT and returns rows of optional terms (internal helper).
    fn select(&self, q: &str) -> Result<Vec<Vec<Option<Term>>>, KbError> {
        match query::run(self.store()?, q, None)? {
            QueryAnswer::Solutions { rows, .. } => Ok(rows),
            _ => Ok(Vec::new()),
        }
    }

    /// Runs a SPARQL 1.1 query (SELECT, ASK, CONSTRUCT, DESCRIBE) over the union of all graphs.
    pub fn query(&self, q: &str) -> Result<QueryAnswer, KbError> {
        let ns = self.mission.as_ref().map(|m| m.namespace.as_str());
        query::run(self.store()?, q, ns)
    }

    /// The prefixes a user's query may use without declaring them: `asm:`, `kb:`,
    /// `rdf:`, `rdfs:`, `owl:`, `xsd:`, those the loaded Turtle files declare (a
    /// predeclared name keeps its meaning), and `m:`, the loaded mission.
    pub fn query_prefixes(&self) -> Vec<(String, String)> {
        let mut v: Vec<(String, String)> = vocab::PREFIXES
            .iter()
            .map(|(p, i)| (p.to_string(), i.to_string()))
            .collect();
        let mission = self.mission.as_ref().map(|m| m.namespace.as_str());
        for (p, ns) in &self.prefixes {
            let taken = v.iter().any(|(q, _)| q == p) || (mission.is_some() && p == "m");
            if !taken {
                v.push((p.clone(), ns.clone()));
            }
        }
        if let Some(ns) = mission {
            v.push(("m".into(), ns.into()));
        }
        v
    }

    /// Parses a user's query (on a thread with [`query_stream::QUERY_STACK`]) and tells
    /// its form and whether it can see what reasoning adds to the store: a triple of a
    /// predicate that `program` derives (the IRI heads of its rules and facts) or that
    /// the geometry grounding writes, or the inferred or geometry graph.
    pub fn query_scope(
        &self,
        q: &str,
        program: &crate::rules::Program,
    ) -> Result<QueryScope, KbError> {
        let mut derived: HashSet<String> = program
            .defined_predicates()
            .into_iter()
            .filter_map(|p| match p {
                crate::rules::Pred::Iri(i) => Some(i.to_string()),
                crate::rules::Pred::Name(_) => None,
            })
            .collect();
        derived.extend(geometry::GROUNDED_PREDICATES.iter().map(|p| vocab::asm(p)));
        derived.insert(vocab::RDF_TYPE.to_string());
        let prefixes = self.query_prefixes();
        let graphs = [vocab::INFERRED_GRAPH, geometry::GEOMETRY_GRAPH];
        let is_derived = |p: &str| derived.contains(p);
        query_stream::on_query_stack(|| query::scope(q, &prefixes, &is_derived, &graphs))?
    }

    /// Runs a user's query within `limits`, writing its results to `out` in `format` as
    /// they come (see [`query_stream`]).
    pub fn query_streamed<W: std::io::Write + Send>(
        &self,
        q: &str,
        format: QueryFormat,
        limits: &QueryLimits,
        out: &mut W,
    ) -> Result<QueryEnd, KbError> {
        let ns = self.mission.as_ref().map(|m| m.namespace.as_str());
        let prefixes = self.query_prefixes();
        query_stream::run_streamed(self.store()?, q, &prefixes, ns, format, limits, out)
    }

    /// Formats an answer for output.
    pub fn format_answer(
        &self,
        answer: &QueryAnswer,
        format: QueryFormat,
    ) -> Result<String, KbError> {
        let ns = self.mission.as_ref().map(|m| m.namespace.as_str());
        query::format(answer, format, &self.query_prefixes(), ns)
    }

    pub fn summary(&self) -> Result<Summary, KbError> {
        let count = |q: &str| -> Result<usize, KbError> {
            let rows = self.select(q)?;
            Ok(match rows.first().and_then(|r| r[0].as_ref()) {
                Some(Term::Literal(l)) => l.value().parse().unwrap_or(0),
                _ => 0,
            })
        };
        let features = count(&format!(
            "SELECT (COUNT(DISTINCT ?f) AS ?n) WHERE {{ ?f a ?c . ?c <{sub}>* <{feat}> }}",
            sub = vocab::RDFS_SUBCLASS_OF,
            feat = vocab::asm("Feature")
        ))?;
        let skills = count(&format!(
            "SELECT (COUNT(DISTINCT ?s) AS ?n) WHERE {{ {{ ?s a <{sk}> }} UNION {{ ?s a <{pr}> }} }}",
            sk = vocab::asm("Skill"),
            pr = vocab::asm("SkillPrimitive")
        ))?;
        let repairs = count(&format!(
            "SELECT (COUNT(DISTINCT ?s) AS ?n) WHERE {{ ?s a <{r}> }}",
            r = vocab::asm("RepairStrategy")
        ))?;
        Ok(Summary {
            files: self.sources.len(),
            triples: self.len(),
            part_types: self.part_types()?.len(),
            features,
            skills,
            repairs,
            rules: 0,
            derived: 0,
            mission: self.mission.as_ref().map(|m| MissionSummary {
                name: m.name.clone(),
                parts: m.parts.len(),
                attachments: m.attachments.len(),
                blocked_by: m.blocked_by,
                stability_groups: m.stability_groups,
            }),
        })
    }

    /// Mission-triple source locations (for proofs that cite a mission line).
    pub(crate) fn mission_provenance(&self) -> &provenance::Provenance {
        &self.provenance
    }

    /// Asserts an observed contingency into the mission's graph as an
    /// `asm:ContingencyRecord` with `(done, blocked, part)` facts (attachment and part
    /// ids of the mission), for the classification rules. Returns the record's IRI.
    pub fn assert_contingency_record(
        &mut self,
        name: &str,
        blocks: &[(String, String, String)],
    ) -> Result<String, KbError> {
        let Some(info) = &self.mission else {
            return Err(KbError::Store("no mission is loaded".into()));
        };
        let ns = info.namespace.clone();
        let graph = NamedNode::new_unchecked(info.graph.clone());
        let record = NamedNode::new_unchecked(format!("{ns}{name}"));
        let node = |id: &str| NamedNode::new_unchecked(format!("{ns}{id}"));
        let p = |l: &str| NamedNode::new_unchecked(vocab::asm(l));
        let mut quads = vec![Quad::new(
            record.clone(),
            NamedNode::new_unchecked(vocab::RDF_TYPE),
            p("ContingencyRecord"),
            graph.clone(),
        )];
        for (done, blocked, part) in blocks {
            for (prop, id) in [
                ("doneAttachment", done),
                ("blockedAttachment", blocked),
                ("blockingPart", part),
            ] {
                quads.push(Quad::new(record.clone(), p(prop), node(id), graph.clone()));
            }
        }
        bulk_insert(&self.store, quads)?;
        Ok(record.as_str().to_string())
    }

    /// Replaces the inferred graph's content with `triples` (held until a reader needs
    /// them in the store); triples whose subject is a literal are left out. Returns how
    /// many are kept.
    pub fn set_inferred(&mut self, triples: impl IntoIterator<Item = Derived>) -> usize {
        self.defer_inferred(triples)
    }
}

/// The store's bulk loader with batches of 16,000 quads. Its default batch is
/// 1,000,000 quads, a 200 MB buffer allocated up front and filled before the first
/// insert, which the in-memory store (inserting quad by quad) gains nothing from.
fn bulk_loader(store: &Store) -> oxigraph::store::BulkLoader<'_> {
    store
        .bulk_loader()
        .with_num_threads(1)
        .with_max_memory_size_in_megabytes(16)
}

/// Inserts many quads at once (the bulk loader, committed).
fn bulk_insert(store: &Store, quads: impl IntoIterator<Item = Quad>) -> Result<(), KbError> {
    let mut loader = bulk_loader(store);
    loader.load_quads(quads).map_err(store_err)?;
    loader.commit().map_err(store_err)
}

/// The stable IRI of the graph of a shipped file, by its path under the home
/// (`ontology/core.ttl`): what `asmkb kb push` names it in a store.
pub fn shipped_graph(relative: &str) -> String {
    let rel = relative.replace('\\', "/");
    format!("{}{}", vocab::SHIPPED_GRAPH_BASE, rel.replace(' ', "%20"))
}

/// The local name of an IRI: after the last `#`, or else the last `/`.
pub fn local_name(iri: &str) -> &str {
    iri.rsplit_once('#')
        .or_else(|| iri.rsplit_once('/'))
        .map(|(_, l)| l)
        .unwrap_or(iri)
}

/// Checks the loaded data against the vocabulary's shapes: the errors, or the warnings.
fn validate(
    shapes: Option<&shacl::Shapes>,
    store: &Store,
    files: &[load::ParsedFile],
) -> Result<Vec<Diagnostic>, Vec<Diagnostic>> {
    let Some(shapes) = shapes else {
        return Ok(Vec::new());
    };
    let results = shapes.validate(store);
    let mut diags = shacl::to_diagnostics(&results, store, files);
    crate::diag::sort(&mut diags);
    if diags.iter().any(Diagnostic::is_error) {
        return Err(diags);
    }
    Ok(diags)
}

fn display_path(f: &Path, home: &Path) -> String {
    match f.strip_prefix(home) {
        Ok(rel) => rel.display().to_string(),
        Err(_) => f.display().to_string(),
    }
}

/// Every `asm:` or `kb:` IRI used in any file must be declared (be the subject of a
/// triple) in some file: this catches typos such as `asm:ThroughHoel`.
fn check_terms(files: &[load::ParsedFile]) -> Vec<Diagnostic> {
    let declared: HashSet<&str> = files
        .iter()
        .flat_map(|f| f.declared.iter().map(String::as_str))
        .collect();
    let mut out = Vec::new();
    let mut known: Option<Vec<String>> = None;
    for f in files {
        let mut missing: Vec<&String> = f
            .used
            .iter()
            .filter(|iri| !declared.contains(iri.as_str()))
            .collect();
        missing.sort();
        for iri in missing {
            let known = known.get_or_insert_with(|| {
                let mut v: Vec<String> = declared.iter().map(|d| vocab::compact(d, None)).collect();
                v.sort();
                v
            });
            let short = vocab::compact(iri, None);
            let found = (!f.remote)
                .then(|| load::locate_term(&f.text, &f.prefixes, iri))
                .flatten();
            let loc = match found {
                Some((l, c)) => Location::new(&f.display, l, c),
                None => Location::file_only(&f.display),
            };
            out.push(
                Diagnostic::error(
                    "unknown-term",
                    format!("`{short}` is not declared in the ontology or the KB"),
                )
                .at(loc)
                .hint(match closest(&short, known).first() {
                    Some(k) => format!("did you mean `{k}`? Otherwise declare the term in ontology/ with rdfs:label and rdfs:comment"),
                    None => "fix the spelling, or declare the term in ontology/ with rdfs:label and rdfs:comment".into(),
                }),
            );
        }
    }
    out
}
