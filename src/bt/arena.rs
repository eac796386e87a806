//! Scratch trees for synthesis: strings interned to [`Sym`]s and nodes in one flat
//! arena.
//!
//! Synthesis builds a Postcondition-Precondition-Action body for every skill instance of
//! the plan, lifts it over the skill's parameter values and keeps it only when no equal
//! lifting exists yet: at 10,000 parts that is ~70,000 bodies built and ~10 kept. Built as
//! [`Node`]s (strings everywhere, a `Vec` per node), each body cost dozens of allocations
//! per node and a hash of every string to compare liftings. Here a node is three `u32`
//! ranges into shared vectors, strings are interned once, equality and hashing read
//! `u32`s, and only what the document keeps (the main tree's task nodes, each new skill
//! tree) becomes a [`Node`], through [`Arena::to_node`].
//!
//! [`AtomIndex`] numbers the ground atoms of the plan's effects, so that the state the
//! synthesizer advances is a `Vec<bool>` and a literal is looked up by one hash of its
//! strings (no [`crate::logic::Atom`] built, no string interned).

use std::hash::Hasher as _;
use std::rc::Rc;

use crate::fxhash::{FxHashMap, FxHasher};
use crate::logic::Atom;

use super::model::Node;

/// An interned string.
pub(crate) type Sym = u32;

/// The interned empty string (every [`Interner`] starts with it).
pub(crate) const EMPTY: Sym = 0;

/// String <-> [`Sym`].
pub(crate) struct Interner {
    map: FxHashMap<Rc<str>, Sym>,
    strs: Vec<Rc<str>>,
}

impl Default for Interner {
    fn default() -> Self {
        let mut i = Interner {
            map: FxHashMap::default(),
            strs: Vec::new(),
        };
        i.intern("");
        i
    }
}

impl Interner {
    pub(crate) fn intern(&mut self, s: &str) -> Sym {
        if let Some(&x) = self.map.get(s) {
            return x;
        }
        let x = self.strs.len() as Sym;
        let rc: Rc<str> = s.into();
        self.strs.push(rc.clone());
        self.map.insert(rc, x);
        x
    }

    /// The symbol of `s` if it was interned (never adds one).
    pub(crate) fn get(&self, s: &str) -> Option<Sym> {
        self.map.get(s).copied()
    }

    pub(crate) fn str(&self, x: Sym) -> &str {
        &self.strs[x as usize]
    }

    /// Number of symbols (all are below it).
    pub(crate) fn len(&self) -> usize {
        self.strs.len()
    }
}

/// A node of an [`Arena`].
pub(crate) type NodeRef = u32;

#[derive(Debug, Clone, Copy)]
struct Slot {
    id: Sym,
    attrs: (u32, u32),
    kids: (u32, u32),
}

/// Nodes as ranges into shared attribute and child vectors. A node is immutable once
/// made and may be the child of several parents (a repair that repeats its subject):
/// the trees it reads back ([`Arena::to_node`], [`Arena::encode`]) expand such sharing.
#[derive(Debug, Default)]
pub(crate) struct Arena {
    nodes: Vec<Slot>,
    attrs: Vec<(Sym, Sym)>,
    kids: Vec<NodeRef>,
}

impl Arena {
    /// Forgets every node (keeps the memory).
    pub(crate) fn clear(&mut self) {
        self.nodes.clear();
        self.attrs.clear();
        self.kids.clear();
    }

    /// A node `id` with `(key, value)` attributes in order and the children `kids`.
    pub(crate) fn node(
        &mut self,
        id: Sym,
        attrs: impl IntoIterator<Item = (Sym, Sym)>,
        kids: &[NodeRef],
    ) -> NodeRef {
        let a = self.attrs.len() as u32;
        self.attrs.extend(attrs);
        let k = self.kids.len() as u32;
        self.kids.extend_from_slice(kids);
        self.nodes.push(Slot {
            id,
            attrs: (a, self.attrs.len() as u32),
            kids: (k, self.kids.len() as u32),
        });
        (self.nodes.len() - 1) as NodeRef
    }

    /// Number of nodes (made in order: all are below it).
    pub(crate) fn len(&self) -> NodeRef {
        self.nodes.len() as NodeRef
    }

    pub(crate) fn id(&self, n: NodeRef) -> Sym {
        self.nodes[n as usize].id
    }

    pub(crate) fn attrs(&self, n: NodeRef) -> &[(Sym, Sym)] {
        let (s, e) = self.nodes[n as usize].attrs;
        &self.attrs[s as usize..e as usize]
    }

    pub(crate) fn kids(&self, n: NodeRef) -> &[NodeRef] {
        let (s, e) = self.nodes[n as usize].kids;
        &self.kids[s as usize..e as usize]
    }

    /// Structural equality (what `==` is on the [`Node`]s they stand for).
    pub(crate) fn same(&self, a: NodeRef, b: NodeRef) -> bool {
        a == b
            || (self.id(a) == self.id(b)
                && self.attrs(a) == self.attrs(b)
                && self.kids(a).len() == self.kids(b).len()
                && self
                    .kids(a)
                    .iter()
                    .zip(self.kids(b))
                    .all(|(&x, &y)| self.same(x, y)))
    }

    /// Pre-order visit (the order of [`Node::walk`]).
    #[cfg(test)]
    pub(crate) fn walk(&self, root: NodeRef, f: &mut impl FnMut(NodeRef)) {
        let mut stack = vec![root];
        while let Some(n) = stack.pop() {
            f(n);
            stack.extend(self.kids(n).iter().rev());
        }
    }

    /// Appends the pre-order code of `root`'s tree to `out`, each attribute value `v` of a
    /// node `id` written as `value(id, v)`: `id, #attrs, (key, value)..., #children`, then
    /// the children. Two trees have equal codes iff they are equal.
    pub(crate) fn encode(
        &self,
        root: NodeRef,
        value: &impl Fn(Sym, Sym) -> Sym,
        out: &mut Vec<u32>,
    ) {
        let id = self.id(root);
        let attrs = self.attrs(root);
        out.push(id);
        out.push(attrs.len() as u32);
        for &(k, v) in attrs {
            out.push(k);
            out.push(value(id, v));
        }
        let kids = self.kids(root);
        out.push(kids.len() as u32);
        for &c in kids {
            self.encode(c, value, out);
        }
    }

    /// Copies the tree under `root` into `dst` (sharing expanded, as
    /// [`Arena::to_node`] does); returns its root there.
    pub(crate) fn copy_into(&self, root: NodeRef, dst: &mut Arena) -> NodeRef {
        let kids: Vec<NodeRef> = self
            .kids(root)
            .iter()
            .map(|&c| self.copy_into(c, dst))
            .collect();
        dst.node(self.id(root), self.attrs(root).iter().copied(), &kids)
    }

    /// The [`Node`] tree of `root`, each attribute value `v` of a node `id` written as
    /// `value(id, v)`.
    pub(crate) fn to_node(
        &self,
        root: NodeRef,
        strs: &Interner,
        value: &impl Fn(Sym, Sym) -> Sym,
    ) -> Node {
        let id = self.id(root);
        Node {
            id: strs.str(id).into(),
            attrs: self
                .attrs(root)
                .iter()
                .map(|&(k, v)| (strs.str(k).into(), strs.str(value(id, v)).into()))
                .collect(),
            children: self
                .kids(root)
                .iter()
                .map(|&c| self.to_node(c, strs, value))
                .collect(),
            at: None,
        }
    }
}

const NO_ATOM: u32 = u32::MAX;

/// Dense ids for a set of atoms, found by name and arguments; an atom is its interned
/// name and arguments, consecutive in one vector.
#[derive(Debug, Default)]
pub(crate) struct AtomIndex {
    /// hash -> the last atom of that hash (the others chained through `next`)
    heads: FxHashMap<u64, u32>,
    next: Vec<u32>,
    /// The atoms' symbols, each atom's name then its arguments.
    syms: Vec<Sym>,
    /// By atom, where its symbols end in `syms`.
    ends: Vec<u32>,
}

fn atom_hash<'x>(name: &str, args: impl Iterator<Item = &'x str>) -> u64 {
    let mut h = FxHasher::default();
    h.write(name.as_bytes());
    for a in args {
        h.write_u8(0xff);
        h.write(a.as_bytes());
    }
    h.finish()
}

impl AtomIndex {
    /// The symbols of atom `i`: its name, then its arguments.
    pub(crate) fn atom(&self, i: u32) -> &[Sym] {
        let i = i as usize;
        let start = if i == 0 { 0 } else { self.ends[i - 1] as usize };
        &self.syms[start..self.ends[i] as usize]
    }

    /// The id of the atom `name(args)`, if indexed (`s` interned its symbols).
    pub(crate) fn find<'x>(
        &self,
        s: &Interner,
        name: &str,
        args: impl Iterator<Item = &'x str> + Clone,
    ) -> Option<u32> {
        let mut i = *self.heads.get(&atom_hash(name, args.clone()))?;
        while i != NO_ATOM {
            let a = self.atom(i);
            if s.str(a[0]) == name && a[1..].iter().map(|&x| s.str(x)).eq(args.clone()) {
                return Some(i);
            }
            i = self.next[i as usize];
        }
        None
    }

    /// The id of `a`, indexing it (its strings interned in `s`) if new; `true` with a
    /// new id.
    pub(crate) fn insert(&mut self, s: &mut Interner, a: &Atom) -> (u32, bool) {
        let args = a.args.iter().map(smol_str::SmolStr::as_str);
        if let Some(i) = self.find(s, &a.name, args.clone()) {
            return (i, false);
        }
        let i = self.ends.len() as u32;
        let head = self
            .heads
            .entry(atom_hash(&a.name, args))
            .or_insert(NO_ATOM);
        self.next.push(*head);
        *head = i;
        self.syms.push(s.intern(&a.name));
        self.syms.extend(a.args.iter().map(|x| s.intern(x)));
        self.ends.push(self.syms.len() as u32);
        (i, true)
    }

    /// Number of atoms (ids are below it).
    pub(crate) fn len(&self) -> usize {
        self.ends.len()
    }
}

/// Lists of `u32` by dense key, in one vector: key `k`'s list is
/// `items[at[k]..at[k + 1]]`.
#[derive(Debug, Default)]
pub(crate) struct Lists {
    at: Vec<u32>,
    items: Vec<u32>,
}

impl Lists {
    /// The lists of `keys` keys from `(key, item)` pairs, each list in the pairs' order.
    pub(crate) fn new(keys: usize, pairs: impl Iterator<Item = (u32, u32)> + Clone) -> Lists {
        let mut at = vec![0u32; keys + 1];
        for (k, _) in pairs.clone() {
            at[k as usize + 1] += 1;
        }
        for k in 0..keys {
            at[k + 1] += at[k];
        }
        let mut fill = at.clone();
        let mut items = vec![0u32; at[keys] as usize];
        for (k, x) in pairs {
            let f = &mut fill[k as usize];
            items[*f as usize] = x;
            *f += 1;
        }
        Lists { at, items }
    }

    pub(crate) fn get(&self, k: u32) -> &[u32] {
        let k = k as usize;
        &self.items[self.at[k] as usize..self.at[k + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ids are dense, stable, and found exactly for the atoms inserted (as a scan finds).
    #[test]
    fn atom_index_finds_what_a_scan_finds() {
        let atoms: Vec<Atom> = [
            ("at", vec!["p1", "s"]),
            ("at", vec!["p1s", ""]),
            ("at", vec!["p1", "s", ""]),
            ("free", vec!["left"]),
            ("free", vec![]),
            ("at", vec!["p1", "s"]),
        ]
        .iter()
        .map(|(n, a)| Atom {
            name: (*n).into(),
            args: a.iter().map(|&x| x.into()).collect(),
        })
        .collect();
        let mut ix = AtomIndex::default();
        let mut s = Interner::default();
        let ids: Vec<(u32, bool)> = atoms.iter().map(|a| ix.insert(&mut s, a)).collect();
        assert_eq!(ix.len(), 5);
        assert_eq!(
            ids,
            vec![
                (0, true),
                (1, true),
                (2, true),
                (3, true),
                (4, true),
                (0, false)
            ]
        );
        let probes: Vec<(&str, Vec<&str>)> = vec![
            ("at", vec!["p1", "s"]),
            ("at", vec!["p1", "s", ""]),
            ("at", vec!["p1s"]),
            ("free", vec![]),
            ("free", vec!["right"]),
            ("gone", vec![]),
        ];
        for (name, args) in probes {
            let scan = atoms
                .iter()
                .position(|a| a.name == name && a.args == args)
                .map(|i| ids[i].0);
            assert_eq!(
                ix.find(&s, name, args.iter().copied()),
                scan,
                "{name}{args:?}"
            );
            if let Some(i) = scan {
                let text: Vec<&str> = ix.atom(i).iter().map(|&x| s.str(x)).collect();
                assert_eq!(text[0], name);
                assert_eq!(text[1..], args[..]);
            }
        }
    }

    fn leaf(a: &mut Arena, s: &mut Interner, id: &str, attrs: &[(&str, &str)]) -> NodeRef {
        let attrs: Vec<(Sym, Sym)> = attrs
            .iter()
            .map(|(k, v)| (s.intern(k), s.intern(v)))
            .collect();
        let id = s.intern(id);
        a.node(id, attrs, &[])
    }

    #[test]
    fn interner_round_trips_and_starts_with_the_empty_string() {
        let mut s = Interner::default();
        assert_eq!(s.str(EMPTY), "");
        assert_eq!(s.intern(""), EMPTY);
        let x = s.intern("pB");
        assert_eq!(s.intern("pB"), x);
        assert_eq!(s.get("pB"), Some(x));
        assert_eq!(s.get("pC"), None);
        assert_eq!(s.str(x), "pB");
        assert_eq!(s.len(), 2);
    }

    /// The arena's trees read back as the `Node`s built directly, and its equality,
    /// codes and walk agree with `Node`'s `==` and `walk`.
    #[test]
    fn arena_trees_match_the_plain_nodes() {
        let mut s = Interner::default();
        let mut a = Arena::default();
        let x = leaf(&mut a, &mut s, "Grasp", &[("part", "pB"), ("arm", "left")]);
        let c = leaf(&mut a, &mut s, "IsInHand", &[("part", "pB")]);
        let seq = s.intern("Sequence");
        let fb = s.intern("Fallback");
        let name = s.intern("name");
        let grasp = s.intern("grasp");
        let body = a.node(seq, [], &[c, x]);
        let root = a.node(fb, [(name, grasp)], &[c, body, x]);
        let plain = Node::fallback(vec![
            Node::leaf("IsInHand", [("part".to_string(), "pB".to_string())]),
            Node::sequence(vec![
                Node::leaf("IsInHand", [("part".to_string(), "pB".to_string())]),
                Node::leaf(
                    "Grasp",
                    [
                        ("part".to_string(), "pB".to_string()),
                        ("arm".to_string(), "left".to_string()),
                    ],
                ),
            ]),
            Node::leaf(
                "Grasp",
                [
                    ("part".to_string(), "pB".to_string()),
                    ("arm".to_string(), "left".to_string()),
                ],
            ),
        ])
        .named("grasp");
        let same = |_: Sym, v: Sym| v;
        assert_eq!(a.to_node(root, &s, &same), plain);

        let mut ids = Vec::new();
        a.walk(root, &mut |n| ids.push(s.str(a.id(n)).to_string()));
        let mut plain_ids = Vec::new();
        plain.walk(&mut |n| plain_ids.push(n.id.clone()));
        assert_eq!(ids, plain_ids);

        // an equal tree built apart is `same` and has the same code; a different one not
        let x2 = leaf(&mut a, &mut s, "Grasp", &[("part", "pB"), ("arm", "left")]);
        let y = leaf(&mut a, &mut s, "Grasp", &[("part", "pC"), ("arm", "left")]);
        assert!(a.same(x, x2));
        assert!(!a.same(x, y));
        let code = |a: &Arena, n| {
            let mut out = Vec::new();
            a.encode(n, &same, &mut out);
            out
        };
        assert_eq!(code(&a, x), code(&a, x2));
        assert_ne!(code(&a, x), code(&a, y));
        assert_ne!(code(&a, body), code(&a, root));

        // a value mapping applies to every attribute, as to_node shows
        let pb = s.get("pB").unwrap();
        let port = s.intern("{part}");
        let lift = |_: Sym, v: Sym| if v == pb { port } else { v };
        let lifted = a.to_node(x, &s, &lift);
        assert_eq!(lifted.attr("part"), Some("{part}"));
        assert_eq!(lifted.attr("arm"), Some("left"));
        let lx = code(&a, x);
        let mut ly = Vec::new();
        a.encode(y, &lift, &mut ly);
        let mut lxl = Vec::new();
        a.encode(x, &lift, &mut lxl);
        assert_ne!(lx, lxl);
        assert_ne!(ly, lxl);

        a.clear();
        let z = leaf(&mut a, &mut s, "Grasp", &[]);
        assert_eq!(z, 0);
        assert!(a.attrs(z).is_empty() && a.kids(z).is_empty());
    }

    /// Each key's list holds its items in the order given; a key with none is empty.
    #[test]
    fn lists_keep_each_keys_items_in_order() {
        let pairs = [(2u32, 7u32), (0, 1), (2, 3), (0, 9), (2, 5)];
        let l = Lists::new(4, pairs.iter().copied());
        assert_eq!(l.get(0), [1, 9]);
        assert_eq!(l.get(1), [] as [u32; 0]);
        assert_eq!(l.get(2), [7, 3, 5]);
        assert_eq!(l.get(3), [] as [u32; 0]);
    }
}
