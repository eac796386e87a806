//! Where the triples we generate were written: each mission triple's line and column,
//! and the file of the geometry graph's triples.
//!
//! The mission's triples are held here once, in the order the mission writes them, as
//! three numbers into a table of terms that holds each term once ([`MissionTriples`]),
//! with their positions in a parallel vector and a hash index of their numbers. The
//! deferred inserts ([`super::deferred`]) name ranges of these triples instead of
//! copying them. At 10,000 parts the mission's 174,000 triples took 85 MB as oxigraph
//! triples (three strings each, the same part IRI written again in every triple that
//! names it) and take about 9 MB as numbers.

use std::hash::{Hash, Hasher};
use std::ops::Range;
use std::sync::Arc;

use hashbrown::HashTable;
use oxigraph::model::{NamedNodeRef, NamedOrBlankNodeRef, Term, TermRef, Triple, TripleRef};

use crate::diag::Location;
use crate::fxhash::{FxHashMap, FxHasher};

/// The hash the tables below file a term, a triple or a triple's numbers by (a
/// borrowed term or triple hashes as its owned form's `as_ref()`).
fn hash_of(t: impl Hash) -> u64 {
    let mut h = FxHasher::default();
    t.hash(&mut h);
    h.finish()
}

/// Terms, each held once and numbered in the order they came.
#[derive(Default)]
struct Terms {
    terms: Vec<Term>,
    index: HashTable<u32>,
}

impl Terms {
    fn id(&self, t: TermRef<'_>) -> Option<u32> {
        let terms = &self.terms;
        self.index
            .find(hash_of(t), |&i| terms[i as usize].as_ref() == t)
            .copied()
    }

    fn intern(&mut self, t: TermRef<'_>) -> u32 {
        if let Some(i) = self.id(t) {
            return i;
        }
        self.insert(t.into_owned())
    }

    fn intern_owned(&mut self, t: Term) -> u32 {
        match self.id(t.as_ref()) {
            Some(i) => i,
            None => self.insert(t),
        }
    }

    fn insert(&mut self, t: Term) -> u32 {
        let n = self.terms.len() as u32;
        let terms = &self.terms;
        self.index.insert_unique(hash_of(t.as_ref()), n, |&i| {
            hash_of(terms[i as usize].as_ref())
        });
        self.terms.push(t);
        n
    }

    fn get(&self, i: u32) -> TermRef<'_> {
        self.terms[i as usize].as_ref()
    }

    /// Term `i` as a subject: interned from a subject, it is an IRI or a blank node.
    fn subject(&self, i: u32) -> NamedOrBlankNodeRef<'_> {
        match &self.terms[i as usize] {
            Term::NamedNode(n) => n.as_ref().into(),
            Term::BlankNode(b) => b.as_ref().into(),
            other => unreachable!("term {other} was interned as a subject"),
        }
    }

    /// Term `i` as a predicate: interned from a predicate, it is an IRI.
    fn predicate(&self, i: u32) -> NamedNodeRef<'_> {
        match &self.terms[i as usize] {
            Term::NamedNode(n) => n.as_ref(),
            other => unreachable!("term {other} was interned as a predicate"),
        }
    }
}

/// A mission's triples as it writes them, each with its line and column: three
/// numbers into a table of terms per triple. [`super::mission::to_triples`] writes one
/// and [`Provenance::add_mission`] takes it.
#[derive(Default)]
pub(crate) struct MissionTriples {
    terms: Terms,
    triples: Vec<[u32; 3]>,
    /// Each triple's (line, column).
    at: Vec<(u32, u32)>,
    /// The file of the triples from each number on (a run of triples shares one).
    files: Vec<(usize, Arc<str>)>,
}

impl MissionTriples {
    /// Appends a triple written at `loc`.
    pub fn push(
        &mut self,
        s: NamedOrBlankNodeRef<'_>,
        p: NamedNodeRef<'_>,
        o: Term,
        loc: &Location,
    ) {
        let ids = [
            self.terms.intern(s.into()),
            self.terms.intern(p.into()),
            self.terms.intern_owned(o),
        ];
        self.push_ids(ids, &loc.file, loc.line, loc.column);
    }

    fn push_ids(&mut self, ids: [u32; 3], file: &Arc<str>, line: usize, column: usize) {
        if self.files.last().is_none_or(|(_, f)| f != file) {
            self.files.push((self.triples.len(), file.clone()));
        }
        self.triples.push(ids);
        self.at.push((
            u32::try_from(line).unwrap_or(u32::MAX),
            u32::try_from(column).unwrap_or(u32::MAX),
        ));
    }

    pub fn len(&self) -> usize {
        self.triples.len()
    }

    /// Triple `i` (in range).
    fn triple(&self, i: usize) -> TripleRef<'_> {
        let [s, p, o] = self.triples[i];
        TripleRef {
            subject: self.terms.subject(s),
            predicate: self.terms.predicate(p),
            object: self.terms.get(o),
        }
    }

    /// The numbers of `t`'s terms, when every one is in the table.
    fn ids(&self, t: TripleRef<'_>) -> Option<[u32; 3]> {
        Some([
            self.terms.id(t.subject.into())?,
            self.terms.id(t.predicate.into())?,
            self.terms.id(t.object)?,
        ])
    }

    /// The file, line and column of triple `i` (in range).
    fn position(&self, i: usize) -> (&Arc<str>, u32, u32) {
        let run = self.files.partition_point(|(start, _)| *start <= i) - 1;
        let (line, column) = self.at[i];
        (&self.files[run].1, line, column)
    }

    fn shrink_to_fit(&mut self) {
        self.terms.terms.shrink_to_fit();
        self.triples.shrink_to_fit();
        self.at.shrink_to_fit();
    }
}

/// The positions of generated triples.
#[derive(Default)]
pub(crate) struct Provenance {
    /// The mission's triples, and each one's position.
    mission: MissionTriples,
    /// Numbers of the mission's triples, by the hash of their terms' numbers (of the
    /// first writing of each).
    index: HashTable<u32>,
    /// A triple written again: its number -> the first writing's.
    again: FxHashMap<u32, u32>,
    /// Triples whose position is given otherwise (the geometry graph's); these come
    /// first. Found by a borrowed triple's hash, so that a lookup builds no triple.
    other: HashTable<(Triple, Location)>,
}

impl Provenance {
    /// Adds a mission's triples with their positions; returns the range of their
    /// numbers (for [`Provenance::mission`]). A triple written twice keeps its first
    /// position.
    pub fn add_mission(&mut self, mut triples: MissionTriples) -> Range<usize> {
        let start = self.mission.len();
        if start == 0 {
            triples.shrink_to_fit();
            self.mission = triples;
        } else {
            for i in 0..triples.len() {
                let [s, p, o] = triples.triples[i];
                let ids = [
                    self.mission.terms.intern(triples.terms.get(s)),
                    self.mission.terms.intern(triples.terms.get(p)),
                    self.mission.terms.intern(triples.terms.get(o)),
                ];
                let (file, line, column) = triples.position(i);
                self.mission
                    .push_ids(ids, file, line as usize, column as usize);
            }
        }
        for n in start..self.mission.len() {
            self.number(n as u32);
        }
        start..self.mission.len()
    }

    /// Indexes the mission triple numbered `n`; a triple written again is found at its
    /// first writing.
    fn number(&mut self, n: u32) {
        let ids = &self.mission.triples;
        let t = ids[n as usize];
        let h = hash_of(t);
        match self.index.find(h, |&i| ids[i as usize] == t) {
            Some(&first) => {
                self.again.insert(n, first);
            }
            None => {
                self.index
                    .insert_unique(h, n, |&i| hash_of(ids[i as usize]));
            }
        }
    }

    /// The mission triples numbered `range`.
    pub fn mission(&self, range: Range<usize>) -> impl Iterator<Item = TripleRef<'_>> + '_ {
        range.map(|i| self.mission.triple(i))
    }

    /// The given position of `t`, if any ([`Provenance::insert`]).
    fn given(&self, t: TripleRef<'_>) -> Option<&Location> {
        if self.other.is_empty() {
            return None;
        }
        let (_, l) = self.other.find(hash_of(t), |(k, _)| k.as_ref() == t)?;
        Some(l)
    }

    /// The file and line of `t` (line 0: the file only).
    pub fn file_line(&self, t: TripleRef<'_>) -> Option<(&str, usize)> {
        if let Some(l) = self.given(t) {
            return Some((&l.file, l.line));
        }
        let (file, line, _) = self.mission.position(self.find(t)?);
        Some((file, line as usize))
    }

    /// [`Provenance::file_line`] of the mission triple numbered `i`: no hash lookup
    /// unless a position was given otherwise; a triple written twice answers with its
    /// first writing, as a lookup by the triple does.
    pub fn file_line_at(&self, i: usize) -> Option<(&str, usize)> {
        if i >= self.mission.len() {
            return None;
        }
        if let Some(l) = self.given(self.mission.triple(i)) {
            return Some((&l.file, l.line));
        }
        let i = self.again.get(&(i as u32)).map_or(i, |&f| f as usize);
        let (file, line, _) = self.mission.position(i);
        Some((file, line as usize))
    }

    fn find(&self, t: TripleRef<'_>) -> Option<usize> {
        let ids = self.mission.ids(t)?;
        let all = &self.mission.triples;
        let i = *self.index.find(hash_of(ids), |&i| all[i as usize] == ids)?;
        Some(i as usize)
    }

    /// Where `t` was written.
    pub fn get(&self, t: TripleRef<'_>) -> Option<Location> {
        if let Some(l) = self.given(t) {
            return Some(l.clone());
        }
        let (file, line, column) = self.mission.position(self.find(t)?);
        Some(Location::shared(
            file.clone(),
            line as usize,
            column as usize,
        ))
    }

    /// Records where a triple we added was written (it takes precedence over a mission
    /// position of the same triple).
    pub fn insert(&mut self, t: Triple, loc: Location) {
        let h = hash_of(t.as_ref());
        match self.other.find_mut(h, |(k, _)| *k == t) {
            Some((_, l)) => *l = loc,
            None => {
                self.other
                    .insert_unique(h, (t, loc), |(k, _)| hash_of(k.as_ref()));
            }
        }
    }

    /// Forgets a position given by [`Provenance::insert`].
    pub fn remove(&mut self, t: &Triple) {
        if let Ok(entry) = self.other.find_entry(hash_of(t.as_ref()), |(k, _)| k == t) {
            entry.remove();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use oxigraph::model::{Literal, NamedNode};

    fn table(v: Vec<(Triple, Location)>) -> MissionTriples {
        let mut m = MissionTriples::default();
        for (t, loc) in v {
            m.push(t.subject.as_ref(), t.predicate.as_ref(), t.object, &loc);
        }
        m
    }

    fn triple(s: &str, o: i64) -> Triple {
        Triple::new(
            NamedNode::new_unchecked(format!("urn:t:{s}")),
            NamedNode::new_unchecked("urn:t:p"),
            Literal::from(o),
        )
    }

    /// Positions are found by the triple, a repeated triple keeps its first, a triple
    /// from another file and one inserted later come first, and removing the later one
    /// gives the mission's back.
    #[test]
    fn positions_are_found_by_the_triple() {
        let mut p = Provenance::default();
        let m = |l| Location::new("m.yaml", l, 3);
        let r = p.add_mission(table(vec![
            (triple("a", 1), m(1)),
            (triple("b", 2), m(2)),
            (triple("a", 1), m(9)),
            (triple("c", 3), Location::new("other.yaml", 4, 1)),
        ]));
        assert_eq!(r, 0..4);
        assert_eq!(p.mission(r.clone()).count(), 4);
        assert_eq!(p.get(triple("a", 1).as_ref()), Some(m(1)));
        assert_eq!(p.file_line(triple("b", 2).as_ref()), Some(("m.yaml", 2)));
        // by number: the repeated triple has its first line, the other file's its own
        let by_number: Vec<_> = (0..4).map(|i| p.file_line_at(i)).collect();
        assert_eq!(
            by_number,
            [
                Some(("m.yaml", 1)),
                Some(("m.yaml", 2)),
                Some(("m.yaml", 1)),
                Some(("other.yaml", 4))
            ]
        );
        assert_eq!(p.file_line_at(99), None);
        assert_eq!(
            p.get(triple("c", 3).as_ref()),
            Some(Location::new("other.yaml", 4, 1))
        );
        assert_eq!(p.get(triple("d", 4).as_ref()), None);
        let r2 = p.add_mission(table(vec![(triple("d", 4), m(7))]));
        assert_eq!(r2, 4..5);
        assert_eq!(p.get(triple("d", 4).as_ref()), Some(m(7)));
        p.insert(triple("a", 1), Location::file_only("geometry"));
        assert_eq!(p.file_line(triple("a", 1).as_ref()), Some(("geometry", 0)));
        p.remove(&triple("a", 1));
        assert_eq!(p.get(triple("a", 1).as_ref()), Some(m(1)));
        // a triple of another file keeps its file after a geometry position comes and
        // goes, and a file written after it is its own run
        p.insert(triple("c", 3), Location::file_only("geometry"));
        p.remove(&triple("c", 3));
        assert_eq!(p.file_line_at(3), Some(("other.yaml", 4)));
        assert_eq!(p.file_line_at(4), Some(("m.yaml", 7)));
        for i in 0..2000 {
            p.add_mission(table(vec![(triple("many", i), m(i as usize + 10))]));
        }
        assert_eq!(p.get(triple("many", 1234).as_ref()), Some(m(1244)));
    }
}
