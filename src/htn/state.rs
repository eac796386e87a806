//! The search's state: a set of interned atoms ([`Key`]s) changed in place.
//!
//! Most atoms of a mission's state are unary (`is-plate(p)`, `has-thread(s)`, about ten
//! of the fourteen atoms per part of a generated mission), so each predicate's unary
//! atoms are held as a bitset over the symbol ids: a membership test or a change is a
//! bit, and the sets of a 100,000-part mission take about a megabyte instead of two
//! 24-byte keys per atom in a hash set and a B-tree, which the planner reached with a
//! cache miss each. A bitset spans the symbols up to its predicate's largest argument,
//! so the unary predicates take at most an eighth of a byte per symbol each. The other
//! atoms (nullary, binary and wider) are kept in a hash set for membership and sorted
//! for the scans that bind free variables.
//!
//! Scans visit the atoms of one length with a given prefix in key order, which is the
//! atoms' string order ([`super::intern`]): a unary literal only matches unary atoms, so
//! splitting the atoms by length keeps the order in which the search meets candidates,
//! and with it the plans.

use std::collections::{BTreeSet, HashSet};
use std::ops::Bound;

use super::intern::{FxBuild, FxHashMap, Key};

/// A set of ground atoms, as keys `[name, arg, ...]`.
pub(super) struct IState {
    /// Each predicate with unary atoms: the index of its bitset in `bits`.
    unary: FxHashMap<u32, usize>,
    /// Bit `x` of bitset `i` is set when `name(x)` holds (bitsets grow as needed).
    bits: Vec<Vec<u64>>,
    /// The atoms that are not unary, for membership tests.
    set: HashSet<Key, FxBuild>,
    /// The same atoms, sorted, for the scans.
    sorted: BTreeSet<Key>,
}

impl IState {
    /// The state of the atoms `keys` (in any order; repeats are ignored).
    pub(super) fn new(keys: impl IntoIterator<Item = Key>) -> IState {
        let mut s = IState {
            unary: FxHashMap::default(),
            bits: Vec::new(),
            set: HashSet::default(),
            sorted: BTreeSet::new(),
        };
        let mut wide = Vec::new();
        for k in keys {
            match *k.as_slice() {
                [name, x] => {
                    s.set_bit(name, x);
                }
                _ => wide.push(k),
            }
        }
        s.set.reserve(wide.len());
        s.set.extend(wide.iter().cloned());
        s.sorted = wide.into_iter().collect();
        s
    }

    #[inline]
    pub(super) fn contains(&self, k: &[u32]) -> bool {
        match *k {
            [name, x] => self.unary_bits(name).is_some_and(|w| has_bit(w, x)),
            _ => self.set.contains(k),
        }
    }

    /// The bitset of `name`'s unary atoms, if it has had any.
    #[inline]
    fn unary_bits(&self, name: u32) -> Option<&[u64]> {
        self.unary.get(&name).map(|&i| &self.bits[i][..])
    }

    /// Sets bit `x` of `name`'s bitset; `false` if it was set.
    fn set_bit(&mut self, name: u32, x: u32) -> bool {
        let bits = &mut self.bits;
        let i = *self.unary.entry(name).or_insert_with(|| {
            bits.push(Vec::new());
            bits.len() - 1
        });
        let w = &mut self.bits[i];
        let at = x as usize / 64;
        if w.len() <= at {
            w.resize(at + 1, 0);
        }
        let (word, bit) = (&mut w[at], 1 << (x % 64));
        let was = *word & bit != 0;
        *word |= bit;
        !was
    }

    /// Adds `k`; `false` if it was there.
    pub(super) fn insert(&mut self, k: &Key) -> bool {
        if let [name, x] = *k.as_slice() {
            return self.set_bit(name, x);
        }
        if !self.set.insert(k.clone()) {
            return false;
        }
        self.sorted.insert(k.clone());
        true
    }

    /// Removes `k`; `false` if it was not there.
    pub(super) fn remove(&mut self, k: &Key) -> bool {
        if let [name, x] = *k.as_slice() {
            let Some(&i) = self.unary.get(&name) else {
                return false;
            };
            let Some(word) = self.bits[i].get_mut(x as usize / 64) else {
                return false;
            };
            let bit = 1 << (x % 64);
            let was = *word & bit != 0;
            *word &= !bit;
            return was;
        }
        if !self.set.remove(k) {
            return false;
        }
        self.sorted.remove(k);
        true
    }

    /// Calls `visit` with each atom of `len` symbols (the name and `len - 1` arguments)
    /// that starts with `prefix` (at least the name), in key order.
    pub(super) fn scan(&self, prefix: &[u32], len: usize, mut visit: impl FnMut(&[u32])) {
        if prefix.len() > len || prefix.is_empty() {
            return;
        }
        if len == 2 {
            let Some(w) = self.unary_bits(prefix[0]) else {
                return;
            };
            if let [name, x] = *prefix {
                if has_bit(w, x) {
                    visit(&[name, x]);
                }
                return;
            }
            for (at, &word) in w.iter().enumerate() {
                let mut word = word;
                while word != 0 {
                    let x = (at * 64) as u32 + word.trailing_zeros();
                    visit(&[prefix[0], x]);
                    word &= word - 1;
                }
            }
            return;
        }
        let from = (Bound::Included(prefix), Bound::Unbounded);
        for key in self.sorted.range::<[u32], _>(from) {
            let a = key.as_slice();
            if a.len() < prefix.len() || a[..prefix.len()] != *prefix {
                break;
            }
            if a.len() == len {
                visit(a);
            }
        }
    }
}

/// Whether bit `x` of the bitset `w` is set (bits past its end are not).
#[inline]
fn has_bit(w: &[u64], x: u32) -> bool {
    w.get(x as usize / 64)
        .is_some_and(|word| word & (1 << (x % 64)) != 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn keys(v: &[Vec<u32>]) -> Vec<Key> {
        v.iter().map(|k| Key::new(k)).collect()
    }

    /// What a scan visits, as owned keys.
    fn scanned(s: &IState, prefix: &[u32], len: usize) -> Vec<Vec<u32>> {
        let mut out = Vec::new();
        s.scan(prefix, len, |a| out.push(a.to_vec()));
        out
    }

    #[test]
    fn unary_and_wider_atoms_are_kept_apart_and_scanned_by_length() {
        let mut s = IState::new(keys(&[
            vec![1, 7],
            vec![1, 3],
            vec![1, 3, 4],
            vec![1],
            vec![2, 70],
        ]));
        assert!(s.contains(&[1, 7]) && s.contains(&[1, 3]) && s.contains(&[1, 3, 4]));
        assert!(s.contains(&[1]) && s.contains(&[2, 70]));
        assert!(!s.contains(&[1, 4]) && !s.contains(&[2, 7]) && !s.contains(&[3, 7]));
        assert_eq!(scanned(&s, &[1], 2), vec![vec![1, 3], vec![1, 7]]);
        assert_eq!(scanned(&s, &[1], 3), vec![vec![1, 3, 4]]);
        assert_eq!(scanned(&s, &[1, 3], 3), vec![vec![1, 3, 4]]);
        assert_eq!(scanned(&s, &[1, 7], 2), vec![vec![1, 7]]);
        assert_eq!(scanned(&s, &[1, 8], 2), Vec::<Vec<u32>>::new());
        assert_eq!(scanned(&s, &[1], 1), vec![vec![1]]);
        // a bit past the end of its set, and an unknown name
        assert!(!s.remove(&Key::new(&[2, 7000])) && !s.remove(&Key::new(&[9, 1])));
        assert!(s.insert(&Key::new(&[2, 7000])) && !s.insert(&Key::new(&[2, 7000])));
        assert!(s.remove(&Key::new(&[1, 7])) && !s.remove(&Key::new(&[1, 7])));
        assert!(!s.contains(&[1, 7]));
        assert!(s.remove(&Key::new(&[1, 3, 4])) && !s.contains(&[1, 3, 4]));
        assert_eq!(scanned(&s, &[1], 3), Vec::<Vec<u32>>::new());
        assert_eq!(scanned(&s, &[2], 2), vec![vec![2, 70], vec![2, 7000]]);
    }

    proptest! {
        /// After any inserts and removes, membership and every scan agree with a sorted
        /// set of the same keys filtered by prefix and length.
        #[test]
        fn the_state_behaves_as_a_sorted_set(
            initial in prop::collection::vec(prop::collection::vec(0u32..6, 1..4), 0..30),
            changes in prop::collection::vec(
                (any::<bool>(), prop::collection::vec(0u32..6, 1..4)), 0..60),
        ) {
            let mut model: BTreeSet<Vec<u32>> = initial.iter().cloned().collect();
            let mut s = IState::new(keys(&initial));
            for (add, k) in changes {
                let key = Key::new(&k);
                if add {
                    prop_assert_eq!(s.insert(&key), model.insert(k));
                } else {
                    prop_assert_eq!(s.remove(&key), model.remove(&k));
                }
            }
            for name in 0..6u32 {
                for len in 1..4usize {
                    let mut prefixes = vec![vec![name]];
                    prefixes.extend((0..6).map(|x| vec![name, x]));
                    for p in prefixes {
                        let want: Vec<Vec<u32>> = model
                            .iter()
                            .filter(|k| k.len() == len && k.starts_with(&p))
                            .cloned()
                            .collect();
                        prop_assert_eq!(scanned(&s, &p, len), want);
                    }
                }
                for x in 0..6 {
                    for k in [vec![name], vec![name, x], vec![name, x, x]] {
                        prop_assert_eq!(s.contains(&k), model.contains(&k));
                    }
                }
            }
        }
    }
}
