//! Where the triples we generate were written: each mission triple's line and column,
//! and the file of the geometry graph's triples.
//!
//! The mission's triples are held here once, in the order the mission writes them,
//! with their positions in a parallel vector and a hash index of their numbers (not a
//! map keyed by a second copy of every triple). The deferred inserts
//! ([`super::deferred`]) name ranges of these triples instead of copying them: at
//! 10,000 parts the mission's 174,000 triples were held three times (the map's keys,
//! the deferred copy, and the store once a query needs them).

use std::hash::{Hash, Hasher};
use std::ops::Range;
use std::sync::Arc;

use hashbrown::HashTable;
use oxigraph::model::Triple;

use crate::diag::Location;
use crate::fxhash::{FxHashMap, FxHasher};

fn hash_of(t: &Triple) -> u64 {
    let mut h = FxHasher::default();
    t.hash(&mut h);
    h.finish()
}

/// The positions of generated triples.
#[derive(Default)]
pub(crate) struct Provenance {
    /// The mission's triples, and each one's (line, column).
    triples: Vec<Triple>,
    at: Vec<(u32, u32)>,
    /// The file of the triples from each number on (a run of triples shares one).
    files: Vec<(usize, Arc<str>)>,
    /// Numbers of `triples`, by the triple's hash (of the first writing of each).
    index: HashTable<u32>,
    /// A triple written again: its number -> the first writing's.
    again: FxHashMap<u32, u32>,
    /// Triples whose position is given otherwise (the geometry graph's); these come
    /// first.
    other: FxHashMap<Triple, Location>,
}

impl Provenance {
    /// Adds a mission's triples with their positions; returns the range of their
    /// numbers (for [`Provenance::mission`]). A triple written twice keeps its first
    /// position.
    pub fn add_mission(&mut self, triples: Vec<(Triple, Location)>) -> Range<usize> {
        let start = self.triples.len();
        for (t, loc) in triples {
            if self.files.last().is_none_or(|(_, f)| *f != loc.file) {
                self.files.push((self.triples.len(), loc.file.clone()));
            }
            let at = (
                u32::try_from(loc.line).unwrap_or(u32::MAX),
                u32::try_from(loc.column).unwrap_or(u32::MAX),
            );
            self.push(t, at);
        }
        start..self.triples.len()
    }

    /// Numbers `t`; a triple written again is found at its first writing.
    fn push(&mut self, t: Triple, at: (u32, u32)) {
        let h = hash_of(&t);
        let n = self.triples.len() as u32;
        let triples = &self.triples;
        match self.index.find(h, |&i| triples[i as usize] == t) {
            Some(&first) => {
                self.again.insert(n, first);
            }
            None => {
                self.index
                    .insert_unique(h, n, |&i| hash_of(&triples[i as usize]));
            }
        }
        self.triples.push(t);
        self.at.push(at);
    }

    /// The mission triples numbered `range`.
    pub fn mission(&self, range: Range<usize>) -> &[Triple] {
        &self.triples[range]
    }

    /// The file and line of `t` (line 0: the file only).
    pub fn file_line(&self, t: &Triple) -> Option<(&str, usize)> {
        if let Some(l) = self.other.get(t) {
            return Some((&l.file, l.line));
        }
        let (file, line, _) = self.position(self.find(t)?);
        Some((file, line as usize))
    }

    /// [`Provenance::file_line`] of the mission triple numbered `i`: no hash lookup
    /// unless a position was given otherwise; a triple written twice answers with its
    /// first writing, as a lookup by the triple does.
    pub fn file_line_at(&self, i: usize) -> Option<(&str, usize)> {
        let t = self.triples.get(i)?;
        if let Some(l) = self.other.get(t) {
            return Some((&l.file, l.line));
        }
        let i = self.again.get(&(i as u32)).map_or(i, |&f| f as usize);
        let (file, line, _) = self.position(i);
        Some((file, line as usize))
    }

    /// The file, line and column of the mission triple numbered `i` (in range).
    fn position(&self, i: usize) -> (&Arc<str>, u32, u32) {
        let run = self.files.partition_point(|(start, _)| *start <= i) - 1;
        let (line, column) = self.at[i];
        (&self.files[run].1, line, column)
    }

    fn find(&self, t: &Triple) -> Option<usize> {
        let i = *self
            .index
            .find(hash_of(t), |&i| self.triples[i as usize] == *t)?;
        Some(i as usize)
    }

    /// Where `t` was written.
    pub fn get(&self, t: &Triple) -> Option<Location> {
        if let Some(l) = self.other.get(t) {
            return Some(l.clone());
        }
        let (file, line, column) = self.position(self.find(t)?);
        Some(Location::shared(
            file.clone(),
            line as usize,
            column as usize,
        ))
    }

    /// Records where a triple we added was written (it takes precedence over a mission
    /// position of the same triple).
    pub fn insert(&mut self, t: Triple, loc: Location) {
        self.other.insert(t, loc);
    }

    /// Forgets a position given by [`Provenance::insert`].
    pub fn remove(&mut self, t: &Triple) {
        self.other.remove(t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use oxigraph::model::{Literal, NamedNode};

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
        let r = p.add_mission(vec![
            (triple("a", 1), m(1)),
            (triple("b", 2), m(2)),
            (triple("a", 1), m(9)),
            (triple("c", 3), Location::new("other.yaml", 4, 1)),
        ]);
        assert_eq!(r, 0..4);
        assert_eq!(p.mission(r.clone()).len(), 4);
        assert_eq!(p.get(&triple("a", 1)), Some(m(1)));
        assert_eq!(p.file_line(&triple("b", 2)), Some(("m.yaml", 2)));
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
            p.get(&triple("c", 3)),
            Some(Location::new("other.yaml", 4, 1))
        );
        assert_eq!(p.get(&triple("d", 4)), None);
        let r2 = p.add_mission(vec![(triple("d", 4), m(7))]);
        assert_eq!(r2, 4..5);
        assert_eq!(p.get(&triple("d", 4)), Some(m(7)));
        p.insert(triple("a", 1), Location::file_only("geometry"));
        assert_eq!(p.file_line(&triple("a", 1)), Some(("geometry", 0)));
        p.remove(&triple("a", 1));
        assert_eq!(p.get(&triple("a", 1)), Some(m(1)));
        // a triple of another file keeps its file after a geometry position comes and
        // goes, and a file written after it is its own run
        p.insert(triple("c", 3), Location::file_only("geometry"));
        p.remove(&triple("c", 3));
        assert_eq!(p.file_line_at(3), Some(("other.yaml", 4)));
        assert_eq!(p.file_line_at(4), Some(("m.yaml", 7)));
        for i in 0..2000 {
            p.add_mission(vec![(triple("many", i), m(i as usize + 10))]);
        }
        assert_eq!(p.get(&triple("many", 1234)), Some(m(1244)));
    }
}
