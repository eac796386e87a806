//! The bridge between the store and the rule engine: store triples become the
//! engine's base facts (each with the file, and for missions the line, it came from);
//! derived IRI-predicate facts go back into the store's inferred graph.

use std::path::{Path, PathBuf};

use oxigraph::model::{
    BlankNode, Literal, NamedNode, NamedOrBlankNode, NamedOrBlankNodeRef, Term, TermRef, Triple,
    TripleRef,
};

use super::{KbError, KnowledgeBase};
use crate::diag::{Diagnostic, Location};
use crate::fxhash::FxHashMap;
use crate::rules::{self, Database, Limits, Model, Origin, OriginId, Program, Source};
use crate::vocab;

/// Rule files to load: the shipped `home/rules/*.dl` and the user's own.
#[derive(Debug, Clone)]
pub struct RuleSources {
    pub home: PathBuf,
    pub shipped: bool,
    pub extra: Vec<PathBuf>,
    pub max_file_size: u64,
}

/// Reads and parses the rule files; every problem in every file is reported.
pub fn load_rules(src: &RuleSources) -> Result<Program, Vec<Diagnostic>> {
    let mut files: Vec<(PathBuf, String)> = Vec::new();
    let mut errors = Vec::new();
    if src.shipped {
        let dir = src.home.join("rules");
        match std::fs::read_dir(&dir) {
            Ok(entries) => {
                let mut v: Vec<PathBuf> = entries
                    .flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|e| e == "dl"))
                    .collect();
                v.sort();
                for p in v {
                    let shown = p
                        .strip_prefix(&src.home)
                        .unwrap_or(&p)
                        .display()
                        .to_string();
                    files.push((p, shown));
                }
            }
            Err(e) => errors.push(
                Diagnostic::error("io", format!("cannot list {}: {e}", dir.display()))
                    .hint("set --home (or ASMKB_HOME) to the folder that holds rules/"),
            ),
        }
    }
    for p in &src.extra {
        files.push((p.clone(), p.display().to_string()));
    }
    let mut sources = Vec::new();
    for (path, shown) in &files {
        match read_text(path, shown, src.max_file_size) {
            Ok(t) => sources.push(Source::new(shown.clone(), t)),
            Err(d) => errors.push(d),
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    Program::parse(&sources).map_err(|errs| errs.iter().map(Diagnostic::from).collect())
}

fn read_text(path: &Path, shown: &str, max: u64) -> Result<String, Diagnostic> {
    let bytes = super::load::read_bounded(path, shown, max)?;
    String::from_utf8(bytes).map_err(|e| {
        let valid = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = valid.iter().filter(|b| **b == b'\n').count() + 1;
        Diagnostic::error("invalid-utf8", format!("{shown} is not valid UTF-8"))
            .at(Location::new(shown, line, 1))
            .hint("save the file as UTF-8")
    })
}

/// Store term -> engine term.
pub fn to_rule_term(t: &Term) -> rules::Term {
    to_rule_term_ref(t.as_ref())
}

/// [`to_rule_term`] of a borrowed term.
pub fn to_rule_term_ref(t: TermRef<'_>) -> rules::Term {
    match t {
        TermRef::NamedNode(n) => rules::Term::iri(n.as_str()),
        TermRef::BlankNode(b) => rules::Term::Blank(b.as_str().into()),
        TermRef::Literal(l) => match l.language() {
            Some(lang) => rules::Term::LangStr {
                text: l.value().into(),
                lang: lang.into(),
            },
            None => rules::Term::typed(l.value(), l.datatype().as_str()),
        },
        #[allow(unreachable_patterns)]
        _ => rules::Term::string(&t.to_string()),
    }
}

/// The engine term of an IRI, shared through `cache`.
fn iri_term(cache: &mut FxHashMap<String, rules::Term>, iri: &str) -> rules::Term {
    if let Some(t) = cache.get(iri) {
        return t.clone();
    }
    let t = rules::Term::iri(iri);
    cache.insert(iri.to_string(), t.clone());
    t
}

/// Engine term -> store term.
pub fn to_store_term(t: &rules::Term) -> Term {
    match t {
        rules::Term::Iri(i) => NamedNode::new_unchecked(i.to_string()).into(),
        rules::Term::Blank(b) => BlankNode::new_unchecked(b.to_string()).into(),
        rules::Term::Str(s) => Literal::new_simple_literal(s.to_string()).into(),
        rules::Term::Int(i) => Literal::from(*i).into(),
        rules::Term::Dec(d) => Literal::new_typed_literal(
            d.to_string(),
            NamedNode::new_unchecked(format!("{}decimal", vocab::XSD)),
        )
        .into(),
        rules::Term::Bool(b) => Literal::from(*b).into(),
        rules::Term::Typed { lexical, datatype } => Literal::new_typed_literal(
            lexical.to_string(),
            NamedNode::new_unchecked(datatype.to_string()),
        )
        .into(),
        rules::Term::LangStr { text, lang } => {
            Literal::new_language_tagged_literal_unchecked(text.to_string(), lang.to_string())
                .into()
        }
    }
}

pub(super) fn to_subject(t: &rules::Term) -> Option<NamedOrBlankNode> {
    match to_store_term(t) {
        Term::NamedNode(n) => Some(n.into()),
        Term::BlankNode(b) => Some(b.into()),
        _ => None,
    }
}

impl KnowledgeBase {
    /// Every triple of the store as a base fact of the engine, with its origin.
    pub fn to_database<'a>(&'a self) -> Database {
        let mut db = Database::new();
        let mut origins: FxHashMap<(&str, usize), OriginId> = FxHashMap::default();
        // one engine term per IRI and one predicate per predicate IRI (shared, not
        // allocated again for every triple that mentions them)
        let mut iris: FxHashMap<String, rules::Term> = FxHashMap::default();
        let mut preds: FxHashMap<String, rules::Pred> = FxHashMap::default();
        let provenance = self.mission_provenance();
        let inferred = NamedNode::new_unchecked(vocab::INFERRED_GRAPH);
        let by_graph: FxHashMap<&str, &str> = self
            .sources()
            .iter()
            .map(|s| (s.graph.as_str(), s.display.as_str()))
            .collect();
        let mut origin_of = |file: &'a str, line: usize, db: &mut Database| -> OriginId {
            *origins.entry((file, line)).or_insert_with(|| {
                db.add_origin(Origin {
                    file: file.to_string(),
                    line: (line > 0).then_some(line),
                })
            })
        };
        // `at`: the triple's number among the mission's, when it is one of them
        let mut add =
            |db: &mut Database, file: &'a str, triple: TripleRef<'_>, at: Option<usize>| {
                let written = match at {
                    Some(i) => provenance.file_line_at(i),
                    None => provenance.file_line(triple),
                };
                let origin = match written {
                    Some((file, line)) => origin_of(file, line, db),
                    // a loaded file's triple: its line is found in the file's text when a
                    // proof shows it (the resolver below)
                    None => origin_of(file, 0, db),
                };
                let s = match triple.subject {
                    NamedOrBlankNodeRef::NamedNode(n) => iri_term(&mut iris, n.as_str()),
                    NamedOrBlankNodeRef::BlankNode(b) => rules::Term::Blank(b.as_str().into()),
                };
                let o = match triple.object {
                    TermRef::NamedNode(n) => iri_term(&mut iris, n.as_str()),
                    other => to_rule_term_ref(other),
                };
                let p = match preds.get(triple.predicate.as_str()) {
                    Some(p) => p.clone(),
                    None => {
                        let p = rules::Pred::iri(triple.predicate.as_str());
                        preds.insert(triple.predicate.as_str().to_string(), p.clone());
                        p
                    }
                };
                db.add(&p, &[s, o], origin);
            };
        let turtle = self.turtle.clone();
        db.resolve_lines_with(std::sync::Arc::new(
            move |file: &str, pred: &rules::Pred, args: &[rules::Term]| {
                let (rules::Pred::Iri(p), [s, o]) = (pred, args) else {
                    return None;
                };
                let subject = match to_store_term(s) {
                    Term::NamedNode(n) => NamedOrBlankNode::NamedNode(n),
                    Term::BlankNode(b) => NamedOrBlankNode::BlankNode(b),
                    _ => return None,
                };
                let t = Triple::new(subject, NamedNode::new_unchecked(&**p), to_store_term(o));
                turtle.get(file)?.line_of(&t)
            },
        ));
        let file_of = |g: &NamedNode| by_graph.get(g.as_str()).copied().unwrap_or("<store>");
        // what the store holds (not its inferred graph), then what it does not hold yet
        // (the mission's triples, until a reader needs them there)
        for q in self.store.iter().flatten() {
            let file = match &q.graph_name {
                oxigraph::model::GraphName::NamedNode(g) if *g == inferred => continue,
                oxigraph::model::GraphName::NamedNode(g) => file_of(g),
                _ => "<store>",
            };
            add(&mut db, file, q.as_ref().into(), None);
        }
        self.for_each_deferred(|g, t, i| add(&mut db, file_of(g), t, Some(i)));
        db
    }

    /// Evaluates `program` over the whole KB and writes the derived triples into the
    /// inferred graph (replacing what an earlier run put there).
    pub fn materialize(
        &mut self,
        program: &Program,
        limits: &Limits,
    ) -> Result<Model, ReasonError> {
        let db = self.to_database();
        let model = rules::evaluate(program, db, limits).map_err(ReasonError::Eval)?;
        self.set_inferred(model.derived_triples());
        Ok(model)
    }
}

impl KnowledgeBase {
    /// An IRI predicate used in a rule body that no rule defines, the ontology does not
    /// declare (no file has it as a subject) and no loaded data uses (no fact in
    /// `model`) is most likely a typo: a warning at the atom, with the closest known
    /// predicates.
    pub fn check_rule_predicates(&self, program: &Program, model: &Model) -> Vec<Diagnostic> {
        let mut out = Vec::new();
        let mut known: Option<Vec<String>> = None;
        for (pred, loc) in program.undefined_body_predicates() {
            // Internal relations may be given by the code that evaluates the program
            // (the contingency engine's `attempts`); only the vocabulary is checked.
            let rules::Pred::Iri(iri) = &pred else {
                continue;
            };
            if model.count(&pred) > 0 || self.declares(iri) {
                continue;
            }
            let known = known.get_or_insert_with(|| self.known_predicates(program, model));
            let shown = pred.display(model.prefixes()).to_string();
            let hint = match crate::mission::closest(&shown, known).first() {
                Some(k) => format!("did you mean `{k}`? Otherwise declare the property in ontology/ or add a rule or fact that defines it"),
                None => "fix the spelling, declare the property in ontology/, or add a rule or fact that defines it".into(),
            };
            out.push(
                Diagnostic::warning(
                    "undefined-predicate",
                    format!("`{shown}` is used in a rule body, but no rule defines it, the ontology does not declare it and no loaded data uses it"),
                )
                .at(loc)
                .hint(hint),
            );
        }
        out
    }

    /// Whether a loaded file has `iri` as a subject. Only the files' graphs are asked
    /// (never held back, see `deferred`): the store is read as it is, without inserting
    /// the mission's and the inferred triples, which declare nothing.
    fn declares(&self, iri: &str) -> bool {
        let Ok(n) = NamedNode::new(iri) else {
            return false;
        };
        self.store
            .quads_for_pattern(Some(n.as_ref().into()), None, None, None)
            .next()
            .is_some()
    }

    /// Predicates a rule may mean: those with facts, those rules define, and the
    /// ontology's properties (printed with the model's prefixes).
    fn known_predicates(&self, program: &Program, model: &Model) -> Vec<String> {
        let mut v: Vec<String> = model
            .predicates()
            .filter(|p| model.count(p) > 0)
            .cloned()
            .chain(program.defined_predicates())
            .map(|p| p.display(model.prefixes()).to_string())
            .collect();
        let q = format!(
            "SELECT DISTINCT ?p WHERE {{ ?p a ?k FILTER(STRSTARTS(STR(?p), \"{}\") && ?k IN (<{o}ObjectProperty>, <{o}DatatypeProperty>, <{r}Property>)) }}",
            vocab::ASM,
            o = vocab::OWL,
            r = vocab::RDF,
        );
        // the files' declarations only (as in `declares`)
        if let Ok(super::QueryAnswer::Solutions { rows, .. }) =
            super::query::run(&self.store, &q, None)
        {
            for row in rows {
                if let Some(Term::NamedNode(n)) = &row[0] {
                    v.push(
                        rules::Pred::iri(n.as_str())
                            .display(model.prefixes())
                            .to_string(),
                    );
                }
            }
        }
        v.sort();
        v.dedup();
        v
    }
}

/// Evaluation failed: a limit was reached or the store refused the results.
#[derive(Debug, thiserror::Error)]
pub enum ReasonError {
    #[error(transparent)]
    Eval(rules::EvalError),
    #[error(transparent)]
    Kb(KbError),
}
