//! Interned symbols and atoms for the HTN search and the plan validator.
//!
//! A symbol (predicate name or constant) is a `u32`; an atom is the slice
//! `[name, arg, ...]` of its symbols ([`Key`]). The search numbers its symbols in string
//! order ([`Symbols::into_sorted`]), so that keys sort exactly as the [`Atom`]s they stand
//! for (name, then the arguments lexicographically, a prefix first): its range scans
//! visit atoms in the same order as scans of a string [`State`], and the plans are the
//! same.
//!
//! [`Atom`]: crate::logic::Atom
//! [`State`]: crate::logic::State

use std::borrow::Borrow;
use std::cmp::Ordering;
use std::hash::{Hash, Hasher};

use smol_str::SmolStr;

/// No symbol: an unbound variable, no attachment override.
pub(super) const NONE: u32 = u32::MAX;

pub(super) use crate::fxhash::{FxBuild, FxHashMap};

/// Strings numbered from 0, borrowed from the domain and the problem.
///
/// The table's keys are copies (inline up to 23 bytes): a lookup compares the string
/// with the table's own slot, not with the first occurrence of the symbol somewhere in
/// the problem, which at a million symbols was a cache miss per lookup.
pub(super) struct Symbols<'a> {
    names: Vec<&'a str>,
    ids: FxHashMap<SmolStr, u32>,
}

impl<'a> Symbols<'a> {
    /// Symbols numbered as they are first met: for membership, or renumbered in string
    /// order by [`Symbols::into_sorted`].
    pub(super) fn growing() -> Symbols<'a> {
        Symbols {
            names: Vec::new(),
            ids: FxHashMap::default(),
        }
    }

    /// Renumbers a [`Symbols::growing`] table in string order: the sorted table, and
    /// each old id's new one.
    pub(super) fn into_sorted(self) -> (Symbols<'a>, Vec<u32>) {
        // sorted by an inline key first: a million symbols' strings are scattered
        let mut keyed: Vec<(u128, u32)> = (self.names.iter().enumerate())
            .map(|(i, s)| (crate::logic::prefix_key(s), i as u32))
            .collect();
        keyed.sort_unstable_by(|x, y| {
            (x.0.cmp(&y.0)).then_with(|| self.names[x.1 as usize].cmp(self.names[y.1 as usize]))
        });
        let mut rank = vec![0; keyed.len()];
        let mut names = Vec::with_capacity(keyed.len());
        for (new, &(_, old)) in keyed.iter().enumerate() {
            rank[old as usize] = new as u32;
            names.push(self.names[old as usize]);
        }
        let mut ids = self.ids;
        for id in ids.values_mut() {
            *id = rank[*id as usize];
        }
        (Symbols { names, ids }, rank)
    }

    pub(super) fn id(&self, s: &str) -> Option<u32> {
        self.ids.get(s).copied()
    }

    /// The id of `s`, numbering it if new (for [`Symbols::growing`] tables).
    pub(super) fn intern(&mut self, s: &'a str) -> u32 {
        if let Some(&id) = self.ids.get(s) {
            return id;
        }
        let id = self.names.len() as u32;
        self.ids.insert(SmolStr::new(s), id);
        self.names.push(s);
        id
    }

    pub(super) fn name(&self, id: u32) -> &'a str {
        self.names[id as usize]
    }

    pub(super) fn len(&self) -> usize {
        self.names.len()
    }
}

const INLINE: usize = 4;

/// An interned ground atom `[name, arg, ...]`, inline up to three arguments. Compares,
/// hashes and borrows as its slice.
#[derive(Clone)]
pub(super) enum Key {
    Inline(u8, [u32; INLINE]),
    Heap(Box<[u32]>),
}

impl Key {
    pub(super) fn new(s: &[u32]) -> Key {
        if s.len() <= INLINE {
            let mut a = [0; INLINE];
            a[..s.len()].copy_from_slice(s);
            Key::Inline(s.len() as u8, a)
        } else {
            Key::Heap(s.into())
        }
    }

    /// The key with each symbol `x` replaced by `map[x]`.
    pub(super) fn renumbered(&self, map: &[u32]) -> Key {
        let mut k = KeyBuf::new(self.as_slice().len());
        for (x, &v) in k.slice_mut().iter_mut().zip(self.as_slice()) {
            *x = map[v as usize];
        }
        Key::new(k.slice())
    }

    #[inline]
    pub(super) fn as_slice(&self) -> &[u32] {
        match self {
            Key::Inline(n, a) => &a[..*n as usize],
            Key::Heap(b) => b,
        }
    }
}

impl Borrow<[u32]> for Key {
    fn borrow(&self) -> &[u32] {
        self.as_slice()
    }
}

impl PartialEq for Key {
    fn eq(&self, o: &Key) -> bool {
        self.as_slice() == o.as_slice()
    }
}
impl Eq for Key {}
impl PartialOrd for Key {
    fn partial_cmp(&self, o: &Key) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Key {
    fn cmp(&self, o: &Key) -> Ordering {
        self.as_slice().cmp(o.as_slice())
    }
}
impl Hash for Key {
    fn hash<H: Hasher>(&self, h: &mut H) {
        self.as_slice().hash(h)
    }
}

/// A key buffer on the stack for atoms of up to seven arguments.
pub(super) struct KeyBuf {
    small: [u32; 8],
    big: Vec<u32>,
    len: usize,
}

impl KeyBuf {
    pub(super) fn new(len: usize) -> KeyBuf {
        KeyBuf {
            small: [0; 8],
            big: if len > 8 { vec![0; len] } else { Vec::new() },
            len,
        }
    }

    #[inline]
    pub(super) fn slice_mut(&mut self) -> &mut [u32] {
        if self.len > 8 {
            &mut self.big
        } else {
            &mut self.small[..self.len]
        }
    }

    #[inline]
    pub(super) fn slice(&self) -> &[u32] {
        if self.len > 8 {
            &self.big
        } else {
            &self.small[..self.len]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    #[test]
    fn sorted_ids_keep_the_string_order_of_atoms() {
        let words = ["b", "a", "ab", "", "ba", "a"];
        let mut g = Symbols::growing();
        for w in words {
            g.intern(w);
        }
        let (s, _) = g.into_sorted();
        assert_eq!(s.len(), 5);
        for x in words {
            for y in words {
                assert_eq!(x.cmp(y), s.id(x).cmp(&s.id(y)), "{x} {y}");
            }
        }
        let atoms: Vec<Vec<&str>> = vec![
            vec!["a"],
            vec!["a", "b"],
            vec!["a", "b", "a", "ab", "ba"],
            vec!["a", "ab"],
            vec!["b", ""],
        ];
        let keys: BTreeSet<Key> = atoms
            .iter()
            .map(|a| Key::new(&a.iter().map(|x| s.id(x).unwrap()).collect::<Vec<_>>()))
            .collect();
        let mut sorted = atoms.clone();
        sorted.sort();
        let back: Vec<Vec<&str>> = keys
            .iter()
            .map(|k| k.as_slice().iter().map(|&i| s.name(i)).collect())
            .collect();
        assert_eq!(back, sorted);
        assert!(keys.contains(&[s.id("a").unwrap(), s.id("ab").unwrap()][..]));
    }

    #[test]
    fn symbols_that_tie_on_their_first_16_bytes_are_still_in_string_order() {
        let words = [
            "station-p0000001",
            "station-p00000010",
            "station-p0000001\0",
            "station-p0000000z",
            "station-p0000001é",
            "station-p000000",
            "",
            "\0",
        ];
        let mut g = Symbols::growing();
        for w in words {
            g.intern(w);
        }
        let (s, _) = g.into_sorted();
        let mut sorted = words.to_vec();
        sorted.sort_unstable();
        let names: Vec<&str> = (0..s.len() as u32).map(|i| s.name(i)).collect();
        assert_eq!(names, sorted);
    }

    #[test]
    fn a_growing_table_renumbers_in_string_order() {
        let mut g = Symbols::growing();
        let words = ["m", "b", "z", "a", "b"];
        let keys: Vec<Key> = words.iter().map(|w| Key::new(&[g.intern(w), 0])).collect();
        let (s, rank) = g.into_sorted();
        assert_eq!((s.name(0), s.name(3)), ("a", "z"));
        for (w, k) in words.iter().zip(&keys) {
            let k = k.renumbered(&rank);
            assert_eq!(s.name(k.as_slice()[0]), *w);
            assert_eq!(s.id(w), Some(k.as_slice()[0]));
        }
    }

    #[test]
    fn growing_tables_number_in_meeting_order() {
        let mut s = Symbols::growing();
        assert_eq!(s.intern("z"), 0);
        assert_eq!(s.intern("a"), 1);
        assert_eq!(s.intern("z"), 0);
        assert_eq!(s.name(1), "a");
        let mut b = KeyBuf::new(10);
        b.slice_mut()[9] = 7;
        assert_eq!(Key::new(b.slice()).as_slice()[9], 7);
    }
}
