//! Deferred inserts: the mission's triples and the inferred graph are held in the KB
//! and put into the store only when a reader needs them there.
//!
//! At 10,000 parts, inserting the mission (250,000 triples) and the inferred graph
//! (270,000) into oxigraph took a fifth of the whole pipeline, and the pipeline's stages
//! do not read them from the store: the rules get the mission's triples from here, and
//! the later stages read the rules' model. So an insert waits until a SPARQL query, a
//! read of a predicate (or of a subject and predicate) that held triples have, or a
//! count of the store needs it.
//!
//! Invariant: the store and the deferred triples together are the KB's content (the
//! deferred inferred triples replacing the store's inferred graph), so every read that
//! goes through [`KnowledgeBase::store`], [`KnowledgeBase::store_for`] or
//! [`KnowledgeBase::store_for_subject`] sees exactly
//! what an eager insert would have given.

use std::hash::{Hash, Hasher};
use std::ops::Range;
use std::sync::{Arc, Mutex, MutexGuard};

use oxigraph::model::{
    GraphNameRef, NamedNode, NamedOrBlankNode, NamedOrBlankNodeRef, Triple, TripleRef,
};
use oxigraph::store::Store;

use super::provenance::Provenance;
use super::reason::{to_store_term, to_subject};
use super::{KbError, KnowledgeBase, bulk_insert, store_err};
use crate::fxhash::{FxHashSet, FxHasher};
use crate::rules;
use crate::vocab;

/// An inferred triple as the rules derived it: subject, predicate IRI, object. It
/// becomes an oxigraph [`Triple`] only when inserted; most runs never insert the
/// inferred graph, and converting its 270,000 triples at 10,000 parts cost three
/// string allocations each.
pub type Derived = (rules::Term, Arc<str>, rules::Term);

/// The inferred triples held: each term and predicate once, a triple three numbers
/// (270,000 triples as [`Derived`] values were 26 MB at 10,000 parts; this is a
/// fifth of that).
#[derive(Default)]
struct Inferred {
    terms: Vec<rules::Term>,
    preds: Vec<Arc<str>>,
    /// (subject, predicate, object): indices into `terms`, `preds`, `terms`.
    triples: Vec<[u32; 3]>,
}

impl Inferred {
    fn new(derived: impl IntoIterator<Item = Derived>) -> Inferred {
        let mut me = Inferred::default();
        let mut ids: crate::fxhash::FxHashMap<rules::Term, u32> = Default::default();
        let mut term = |t: rules::Term, terms: &mut Vec<rules::Term>| -> u32 {
            if let Some(&i) = ids.get(&t) {
                return i;
            }
            let i = terms.len() as u32;
            terms.push(t.clone());
            ids.insert(t, i);
            i
        };
        for (s, p, o) in derived {
            if !is_subject(&s) {
                continue;
            }
            // the derived triples come predicate by predicate
            if me
                .preds
                .last()
                .is_none_or(|l| !Arc::ptr_eq(l, &p) && **l != *p)
            {
                me.preds.push(p);
            }
            let p = me.preds.len() as u32 - 1;
            let s = term(s, &mut me.terms);
            let o = term(o, &mut me.terms);
            me.triples.push([s, p, o]);
        }
        me.terms.shrink_to_fit();
        me.triples.shrink_to_fit();
        me
    }

    fn len(&self) -> usize {
        self.triples.len()
    }

    fn is_empty(&self) -> bool {
        self.triples.is_empty()
    }

    fn iter(&self) -> impl Iterator<Item = (&rules::Term, &Arc<str>, &rules::Term)> {
        self.triples.iter().map(|&[s, p, o]| {
            (
                &self.terms[s as usize],
                &self.preds[p as usize],
                &self.terms[o as usize],
            )
        })
    }
}

/// Whether `t` can be the subject of a triple (an IRI or a blank node).
fn is_subject(t: &rules::Term) -> bool {
    matches!(t, rules::Term::Iri(_) | rules::Term::Blank(_))
}

/// Triples held back from the store.
#[derive(Default)]
pub(super) struct Deferred {
    /// Graphs (the mission's) and their triples, not yet inserted: numbers of the
    /// triples [`Provenance`] holds (one copy of the mission, not two).
    graphs: Vec<(NamedNode, Range<usize>)>,
    /// The inferred graph's new content, not yet inserted; it replaces what the store's
    /// inferred graph holds. Only triples with an IRI or blank subject.
    inferred: Option<Inferred>,
    /// Whether the store's inferred graph may hold triples (stale while `inferred` is
    /// set).
    inferred_in_store: bool,
    /// The predicates' IRIs of the held triples.
    predicates: FxHashSet<String>,
    /// Hashes of the held triples' subjects, made on the first read of one subject's
    /// triples (a collision only makes that read insert the held triples).
    subjects: Option<FxHashSet<u64>>,
}

/// The hash of a subject for [`Deferred::subjects`].
fn subject_key(s: NamedOrBlankNodeRef<'_>) -> u64 {
    match s {
        NamedOrBlankNodeRef::NamedNode(n) => key_of(0, n.as_str()),
        NamedOrBlankNodeRef::BlankNode(b) => key_of(1, b.as_str()),
    }
}

/// [`subject_key`] of a derived triple's subject (the same value for the same node).
fn derived_subject_key(t: &rules::Term) -> Option<u64> {
    match t {
        rules::Term::Iri(i) => Some(key_of(0, i)),
        rules::Term::Blank(b) => Some(key_of(1, b)),
        _ => None,
    }
}

fn key_of(kind: u8, text: &str) -> u64 {
    let mut h = FxHasher::default();
    (kind, text).hash(&mut h);
    h.finish()
}

impl Deferred {
    fn is_empty(&self) -> bool {
        self.graphs.is_empty() && self.inferred.is_none()
    }

    /// Whether a read of `pred`'s triples needs the held triples in the store.
    fn holds(&self, pred: &str) -> bool {
        // a stale inferred graph in the store answers wrongly for any predicate
        (self.inferred.is_some() && self.inferred_in_store) || self.predicates.contains(pred)
    }

    /// Whether a read of `(s, pred)`'s triples needs the held triples in the store.
    fn holds_subject(&mut self, s: &NamedOrBlankNode, pred: &str, prov: &Provenance) -> bool {
        if !self.holds(pred) {
            return false;
        }
        if self.inferred.is_some() && self.inferred_in_store {
            return true;
        }
        let Deferred {
            graphs,
            inferred,
            subjects,
            ..
        } = self;
        subjects
            .get_or_insert_with(|| {
                let held = graphs.iter().flat_map(|(_, r)| prov.mission(r.clone()));
                let derived = inferred.iter().flat_map(Inferred::iter);
                held.map(|t| subject_key(t.subject))
                    .chain(derived.filter_map(|t| derived_subject_key(t.0)))
                    .collect()
            })
            .contains(&subject_key(s.as_ref()))
    }

    /// Inserts everything held; what fails to insert stays held.
    fn flush(&mut self, store: &Store, prov: &Provenance) -> Result<(), KbError> {
        if let Some(triples) = &self.inferred {
            let g = NamedNode::new_unchecked(vocab::INFERRED_GRAPH);
            if self.inferred_in_store {
                store
                    .clear_graph(GraphNameRef::NamedNode(g.as_ref()))
                    .map_err(store_err)?;
            }
            let quads = triples.iter().filter_map(|(s, p, o)| {
                let t = Triple::new(
                    to_subject(s)?,
                    NamedNode::new_unchecked(p.to_string()),
                    to_store_term(o),
                );
                Some(t.in_graph(g.clone()))
            });
            bulk_insert(store, quads)?;
            self.inferred_in_store = !triples.is_empty();
            self.inferred = None;
        }
        while let Some((g, r)) = self.graphs.first() {
            let triples = prov.mission(r.clone());
            bulk_insert(store, triples.map(|t| t.into_owned().in_graph(g.clone())))?;
            self.graphs.remove(0);
        }
        self.predicates.clear();
        self.subjects = None;
        Ok(())
    }

    fn note_predicates<'t>(&mut self, predicates: impl IntoIterator<Item = &'t str>) {
        self.subjects = None;
        for p in predicates {
            if !self.predicates.contains(p) {
                self.predicates.insert(p.to_string());
            }
        }
    }
}

impl KnowledgeBase {
    fn deferred(&self) -> MutexGuard<'_, Deferred> {
        // a panic while the lock was held leaves the held triples as they were
        self.deferred.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The store with every held triple inserted: for SPARQL and any read that is not
    /// of one predicate.
    pub(crate) fn store(&self) -> Result<&Store, KbError> {
        let mut d = self.deferred();
        if !d.is_empty() {
            d.flush(&self.store, &self.provenance)?;
        }
        Ok(&self.store)
    }

    /// The store for a read of the triples of predicate `pred` (the held triples are
    /// inserted only when some of them have it).
    pub(crate) fn store_for(&self, pred: &str) -> Result<&Store, KbError> {
        let mut d = self.deferred();
        if d.holds(pred) {
            d.flush(&self.store, &self.provenance)?;
        }
        Ok(&self.store)
    }

    /// The store for a read of the triples of subject `s` and predicate `pred` (the
    /// held triples are inserted only when some of them have both).
    pub(crate) fn store_for_subject(
        &self,
        s: &NamedOrBlankNode,
        pred: &str,
    ) -> Result<&Store, KbError> {
        let mut d = self.deferred();
        if d.holds_subject(s, pred, &self.provenance) {
            d.flush(&self.store, &self.provenance)?;
        }
        Ok(&self.store)
    }

    /// Holds the mission triples numbered `range` for `graph` (inserted when a reader
    /// needs them).
    pub(super) fn defer_graph(&self, graph: NamedNode, range: Range<usize>) {
        let mut d = self.deferred();
        let triples = self.provenance.mission(range.clone());
        d.note_predicates(triples.map(|t| t.predicate.as_str()));
        d.graphs.push((graph, range));
    }

    /// Holds `triples` as the inferred graph's new content.
    pub(super) fn defer_inferred(&self, triples: impl IntoIterator<Item = Derived>) -> usize {
        let triples = Inferred::new(triples);
        let mut d = self.deferred();
        d.note_predicates(triples.preds.iter().map(|p| &**p));
        let n = triples.len();
        d.inferred = Some(triples);
        n
    }

    /// Calls `f` with each held graph triple (not the inferred ones) and its number in
    /// the KB's provenance, in the order they were held.
    pub(super) fn for_each_deferred(&self, mut f: impl FnMut(&NamedNode, TripleRef<'_>, usize)) {
        let d = self.deferred();
        for (g, r) in &d.graphs {
            for (t, i) in self.provenance.mission(r.clone()).zip(r.clone()) {
                f(g, t, i);
            }
        }
    }

    /// How many triples are held back from the store (mission and inferred).
    pub fn deferred_triples(&self) -> usize {
        let d = self.deferred();
        d.graphs.iter().map(|(_, r)| r.len()).sum::<usize>()
            + d.inferred.as_ref().map_or(0, Inferred::len)
    }
}

/// The lock holding a KB's [`Deferred`] triples.
pub(super) type DeferredCell = Mutex<Deferred>;

#[cfg(test)]
mod tests {
    use super::super::query::QueryAnswer;
    use super::{Derived, Inferred, is_subject};
    use crate::generate::{GenSpec, Shape, generate};
    use crate::kb::{domain, policy};
    use crate::mission_planner;
    use crate::rules::Limits;
    use crate::workspace::{MissionSource, Workspace};
    use oxigraph::model::{NamedNode, Term};

    fn count(kb: &super::KnowledgeBase, graph: &str) -> usize {
        let q = format!("SELECT (COUNT(*) AS ?n) WHERE {{ GRAPH <{graph}> {{ ?s ?p ?o }} }}");
        match kb.query(&q).expect("query") {
            QueryAnswer::Solutions { rows, .. } => match &rows[0][0] {
                Some(Term::Literal(l)) => l.value().parse().expect("a count"),
                other => panic!("not a count: {other:?}"),
            },
            _ => panic!("not solutions"),
        }
    }

    /// On a mission without placements (which geometry reads from the store), the
    /// pipeline's stages (geometry, rules, plan problem, mission plan, domain, task
    /// problem, repair policy) read no held triple from the store; a SPARQL query then
    /// sees the mission and the inferred graph whole; after the rules run again (a
    /// contingency record asserted), the inferred graph the store holds is the new one.
    #[test]
    fn the_pipeline_leaves_the_held_triples_out_of_the_store_and_queries_see_them() {
        let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let dir = tempfile::tempdir().unwrap();
        let mission = dir.path().join("m.yaml");
        let spec = GenSpec {
            parts: 40,
            seed: 3,
            shape: Shape::Layered,
            fasteners: 1,
        };
        std::fs::write(&mission, generate(&spec)).unwrap();
        let Ok(mut r) = Workspace::shipped(home).reason(Some(MissionSource::File(&mission))) else {
            panic!("reasoning failed");
        };
        let held = r.kb.deferred_triples();
        let mission_triples = r.kb.mission().expect("a mission").triples;
        let derived = r.model.derived_triples().count();
        assert_eq!(held, mission_triples + derived);
        let plan = mission_planner::plan(&r.kb.plan_problem(&r.model).unwrap()).unwrap();
        domain::load_domain(&r.kb, &r.model).unwrap();
        domain::task_problem(&r.kb, &r.model, &plan).unwrap();
        policy::repair_policy(&r.model).unwrap();
        assert_eq!(r.kb.deferred_triples(), held, "a stage read the store");
        // reads that no held triple answers leave them held: a predicate none has, a
        // subject none has with a predicate some have
        r.kb.store_for(&crate::vocab::asm("shape")).unwrap();
        let nothing = NamedNode::new_unchecked("urn:asmkb:nothing").into();
        r.kb.store_for_subject(&nothing, crate::vocab::RDF_TYPE)
            .unwrap();
        assert_eq!(r.kb.deferred_triples(), held);
        // a mission part's types are held
        let ns = r.kb.mission().unwrap().namespace.clone();
        let part = NamedNode::new_unchecked(format!("{ns}t0")).into();
        r.kb.store_for_subject(&part, crate::vocab::RDF_TYPE)
            .unwrap();
        assert_eq!(r.kb.deferred_triples(), 0);
        let graph = r.kb.mission().unwrap().graph.clone();
        assert_eq!(count(&r.kb, &graph), mission_triples);
        assert_eq!(count(&r.kb, crate::vocab::INFERRED_GRAPH), derived);
        assert_eq!(r.kb.deferred_triples(), 0);
        // the rules again, over one more fact: the store's inferred graph is replaced
        let record =
            r.kb.assert_contingency_record("held-test", &[("a1".into(), "a2".into(), "p1".into())])
                .unwrap();
        assert!(record.ends_with("held-test"));
        let model = r.kb.materialize(&r.program, &Limits::default()).unwrap();
        let derived_again = model.derived_triples().count();
        assert!(r.kb.deferred_triples() == derived_again && derived_again > 0);
        assert_eq!(count(&r.kb, &graph), mission_triples + 4);
        assert_eq!(count(&r.kb, crate::vocab::INFERRED_GRAPH), derived_again);
    }

    /// The held inferred triples read back as given (literal subjects left out), with
    /// each term and predicate held once.
    #[test]
    fn inferred_triples_are_held_once_per_term() {
        use crate::rules::Term as R;
        use std::sync::Arc;
        let (p, q): (Arc<str>, Arc<str>) = (Arc::from("urn:t#p"), Arc::from("urn:t#q"));
        let given = vec![
            (R::iri("urn:t#a"), p.clone(), R::iri("urn:t#b")),
            (R::iri("urn:t#b"), p.clone(), R::Int(3)),
            (R::string("lit"), p.clone(), R::iri("urn:t#a")),
            (R::iri("urn:t#a"), q.clone(), R::iri("urn:t#b")),
            (R::iri("urn:t#b"), Arc::from("urn:t#q"), R::Int(3)),
        ];
        let held = Inferred::new(given.clone());
        let back: Vec<Derived> = held
            .iter()
            .map(|(s, p, o)| (s.clone(), p.clone(), o.clone()))
            .collect();
        let expected: Vec<Derived> = given.into_iter().filter(|t| is_subject(&t.0)).collect();
        assert_eq!(back, expected);
        assert_eq!(held.len(), 4);
        assert_eq!(held.terms.len(), 3);
        assert_eq!(held.preds.len(), 2);
    }

    /// The inferred triples are held as the rules gave them and become oxigraph triples
    /// at insert: a literal subject (no RDF triple) is left out, and a read of an IRI
    /// or blank subject's triples finds the held ones.
    #[test]
    fn held_inferred_triples_become_store_triples_on_insert() {
        use crate::rules::Term as R;
        use std::sync::Arc;
        let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let Ok((mut kb, _)) = Workspace::shipped(home).load(None) else {
            panic!("the shipped KB loads");
        };
        let p: Arc<str> = Arc::from("urn:asmkb:test#p");
        let kept = kb.set_inferred(vec![
            (R::iri("urn:asmkb:test#s"), p.clone(), R::Int(1)),
            (R::Blank("b0".into()), p.clone(), R::iri("urn:asmkb:test#o")),
            (R::string("not a subject"), p.clone(), R::Int(2)),
        ]);
        assert_eq!(kept, 2);
        assert_eq!(kb.deferred_triples(), 2);
        // a subject none of them has leaves them held; the IRI subject inserts them
        let other = NamedNode::new_unchecked("urn:asmkb:test#other").into();
        kb.store_for_subject(&other, &p).unwrap();
        assert_eq!(kb.deferred_triples(), 2);
        let s = NamedNode::new_unchecked("urn:asmkb:test#s").into();
        kb.store_for_subject(&s, &p).unwrap();
        assert_eq!(kb.deferred_triples(), 0);
        assert_eq!(count(&kb, crate::vocab::INFERRED_GRAPH), 2);
        let q = "SELECT ?o WHERE { GRAPH <urn:asmkb:inferred> { <urn:asmkb:test#s> <urn:asmkb:test#p> ?o } }";
        let q = q.replace("urn:asmkb:inferred", crate::vocab::INFERRED_GRAPH);
        match kb.query(&q).expect("query") {
            QueryAnswer::Solutions { rows, .. } => {
                assert_eq!(rows.len(), 1);
                assert!(matches!(&rows[0][0], Some(Term::Literal(l)) if l.value() == "1"));
            }
            _ => panic!("not solutions"),
        }
    }
}
