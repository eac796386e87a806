//! The simulated world's state, interned: every symbol (predicate name or constant) and
//! every ground atom is numbered, and the state is a bit set over atom numbers.
//!
//! Why: a Monte Carlo evaluation ticks millions of leaves, and each tests preconditions,
//! applies effects and reads conditions. On [`logic::State`] (a sorted set of string
//! atoms) each test is a tree search of string comparisons and each effect clones
//! strings; here a ground literal of the plan is a bit test and an effect a bit flip.
//!
//! The numbering of the plan ([`Interner`]: its initial state, its primitives'
//! conditions and effects, the conditions' constants) is built once per plan and shared
//! by every world ([`Arc`]); what a world meets beyond it (a fault's atoms, an achiever's
//! ports) is numbered in the world's own table, after the shared numbers, so an atom has
//! one number whichever table holds it. [`SimState`] converts to and from
//! [`logic::State`] at the boundaries (journal, reports, tests) and answers the same
//! queries ([`SimState::holds`], [`SimState::holds_key`]); conditions are compiled
//! ([`CCnf`]) and evaluated with the semantics of [`logic::State::cnf_with`].
//!
//! [`logic::State`]: crate::logic::State
//! [`logic::State::cnf_with`]: crate::logic::State::cnf_with

use std::fmt;
use std::sync::Arc;

use crate::fxhash::FxHashMap;
use crate::logic::{Arg, Atom, AtomKey, Cnf, State};

/// Symbols and atoms numbered from an offset (0 for a plan's [`Interner`]; a world's own
/// table continues after the shared one).
#[derive(Debug, Clone, Default)]
struct Table {
    sym_base: u32,
    atom_base: u32,
    syms: FxHashMap<Box<str>, u32>,
    names: Vec<Box<str>>,
    /// The atoms' keys `[name, args...]`, end to end (atom `i`'s is
    /// `data[ends[i - 1]..ends[i]]`), and a hash table of their local numbers by key:
    /// one allocation for all the keys instead of two per atom.
    data: Vec<u32>,
    ends: Vec<u32>,
    atoms: hashbrown::HashTable<u32>,
    /// Symbol -> the atoms named by it, and the atoms with it among their arguments
    /// (what an observation and a report ask for, without a scan of the state).
    named: FxHashMap<u32, Vec<u32>>,
    mentioning: FxHashMap<u32, Vec<u32>>,
}

impl Table {
    fn after(base: &Table) -> Table {
        Table {
            sym_base: base.sym_base + base.names.len() as u32,
            atom_base: base.atom_base + base.ends.len() as u32,
            ..Table::default()
        }
    }

    fn sym(&self, s: &str) -> Option<u32> {
        self.syms.get(s).copied()
    }

    fn add_sym(&mut self, s: &str) -> u32 {
        let id = self.sym_base + self.names.len() as u32;
        self.names.push(s.into());
        self.syms.insert(s.into(), id);
        id
    }

    /// The number of atoms numbered here.
    fn atom_count(&self) -> usize {
        self.ends.len()
    }

    /// The key of the atom numbered `i` here (its number less `atom_base`).
    fn key(&self, i: usize) -> &[u32] {
        key_at(&self.data, &self.ends, i)
    }

    fn atom(&self, key: &[u32]) -> Option<u32> {
        self.atoms
            .find(hash_key(key), |&i| self.key(i as usize) == key)
            .map(|&i| self.atom_base + i)
    }

    /// Numbers the atom of `key`, which is not numbered yet.
    fn add_atom(&mut self, key: &[u32]) -> u32 {
        let i = self.ends.len() as u32;
        let id = self.atom_base + i;
        self.data.extend_from_slice(key);
        self.ends.push(self.data.len() as u32);
        let (data, ends) = (&self.data, &self.ends);
        self.atoms.insert_unique(hash_key(key), i, |&j| {
            hash_key(key_at(data, ends, j as usize))
        });
        self.named.entry(key[0]).or_default().push(id);
        for &a in &key[1..] {
            let m = self.mentioning.entry(a).or_default();
            if m.last() != Some(&id) {
                m.push(id);
            }
        }
        id
    }
}

fn key_at<'a>(data: &'a [u32], ends: &[u32], i: usize) -> &'a [u32] {
    let start = if i == 0 { 0 } else { ends[i - 1] as usize };
    &data[start..ends[i] as usize]
}

fn hash_key(key: &[u32]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = crate::fxhash::FxHasher::default();
    key.hash(&mut h);
    h.finish()
}

/// An atom's key `[name, args...]` built for a lookup: on the stack up to seven arguments.
struct KeyBuf {
    inline: [u32; 8],
    len: usize,
    heap: Vec<u32>,
}

impl KeyBuf {
    fn new() -> KeyBuf {
        KeyBuf {
            inline: [0; 8],
            len: 0,
            heap: Vec::new(),
        }
    }

    fn push(&mut self, x: u32) {
        if self.len < self.inline.len() {
            self.inline[self.len] = x;
        } else {
            if self.heap.is_empty() {
                self.heap.extend_from_slice(&self.inline);
            }
            self.heap.push(x);
        }
        self.len += 1;
    }

    fn as_slice(&self) -> &[u32] {
        if self.len <= self.inline.len() {
            &self.inline[..self.len]
        } else {
            &self.heap
        }
    }
}

/// A compiled argument: a symbol, or a variable resolved when evaluated.
#[derive(Debug, Clone)]
pub enum CArg {
    Sym(u32),
    Var(Box<str>),
}

/// A compiled literal. `atom` is its number when it is ground and numbered in a plan's
/// shared [`Interner`] (then evaluating it is a bit test).
#[derive(Debug, Clone)]
pub struct CLit {
    negated: bool,
    atom: Option<u32>,
    name: u32,
    args: Box<[CArg]>,
}

/// A compiled CNF: clauses of [`CLit`]s, in the source's order.
#[derive(Debug, Clone, Default)]
pub struct CCnf(Vec<Vec<CLit>>);

/// The numbering of one plan, shared by every world that runs it.
#[derive(Debug, Default)]
pub struct Interner {
    table: Table,
}

impl Interner {
    pub fn new() -> Interner {
        Interner::default()
    }

    pub fn sym(&mut self, s: &str) -> u32 {
        match self.table.sym(s) {
            Some(id) => id,
            None => self.table.add_sym(s),
        }
    }

    /// The atom's number, numbering it if new.
    pub fn atom(&mut self, a: &Atom) -> u32 {
        let mut key = KeyBuf::new();
        key.push(self.sym(&a.name));
        for x in &a.args {
            key.push(self.sym(x));
        }
        match self.table.atom(key.as_slice()) {
            Some(id) => id,
            None => self.table.add_atom(key.as_slice()),
        }
    }

    /// Compiles `cnf`, numbering its symbols and its ground atoms.
    pub fn compile(&mut self, cnf: &Cnf) -> CCnf {
        compile(cnf, self)
    }
}

/// Where [`compile`] numbers symbols and finds (or numbers) ground atoms.
trait Numbering {
    fn number_sym(&mut self, s: &str) -> u32;
    /// The number a literal of this ground atom is compiled with, if any.
    fn ground(&mut self, key: &[u32]) -> Option<u32>;
}

impl Numbering for Interner {
    fn number_sym(&mut self, s: &str) -> u32 {
        Interner::sym(self, s)
    }
    fn ground(&mut self, key: &[u32]) -> Option<u32> {
        Some(match self.table.atom(key) {
            Some(id) => id,
            None => self.table.add_atom(key),
        })
    }
}

fn compile(cnf: &Cnf, n: &mut dyn Numbering) -> CCnf {
    let mut out = Vec::with_capacity(cnf.0.len());
    for clause in &cnf.0 {
        let mut lits = Vec::with_capacity(clause.0.len());
        for l in &clause.0 {
            let name = n.number_sym(&l.name);
            let args: Box<[CArg]> = l
                .args
                .iter()
                .map(|a| match a {
                    Arg::Const(c) => CArg::Sym(n.number_sym(c)),
                    Arg::Var(v) => CArg::Var(v.as_str().into()),
                })
                .collect();
            let mut key = KeyBuf::new();
            key.push(name);
            let mut ground = true;
            for a in &args {
                match a {
                    CArg::Sym(s) => key.push(*s),
                    CArg::Var(_) => ground = false,
                }
            }
            lits.push(CLit {
                negated: l.negated,
                atom: if ground {
                    n.ground(key.as_slice())
                } else {
                    None
                },
                name,
                args,
            });
        }
        out.push(lits);
    }
    CCnf(out)
}

/// A set of ground atoms under the closed-world assumption, over a plan's shared
/// numbering and the world's own.
#[derive(Clone)]
pub struct SimState {
    shared: Arc<Interner>,
    own: Table,
    bits: Vec<u64>,
    /// Since [`SimState::mark_changes`]: each changed word with its value before the
    /// first change (`None`: not tracking).
    log: Option<Vec<(u32, u64)>>,
    /// [`SimState::watch`]ed names, each with the numbers of its atoms that hold.
    watched: Vec<(u32, std::collections::BTreeSet<u32>)>,
}

impl fmt::Debug for SimState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.to_state().fmt(f)
    }
}

impl SimState {
    /// The empty state over `shared`'s numbering.
    pub fn empty(shared: Arc<Interner>) -> SimState {
        let own = Table::after(&shared.table);
        SimState {
            shared,
            own,
            bits: Vec::new(),
            log: None,
            watched: Vec::new(),
        }
    }

    /// The atoms numbered `ids` (in `shared`) hold.
    pub fn with_atoms(shared: Arc<Interner>, ids: &[u32]) -> SimState {
        let mut s = SimState::empty(shared);
        for &id in ids {
            s.set(id, true);
        }
        s
    }

    /// `state`'s atoms.
    pub fn from_state(shared: Arc<Interner>, state: &State) -> SimState {
        let mut s = SimState::empty(shared);
        for a in &state.0 {
            s.add(a);
        }
        s
    }

    /// The same atoms as a [`State`].
    pub fn to_state(&self) -> State {
        State(self.ids().map(|id| self.atom_of(id)).collect())
    }

    /// Copies the state's bit set into `buf` (for [`SimState::changed_since`]).
    pub fn snapshot_into(&self, buf: &mut Vec<u64>) {
        buf.clear();
        buf.extend_from_slice(&self.bits);
    }

    /// Starts recording which words change, for [`SimState::changes_since_mark`]: the
    /// simulated world's invariant check after each action then costs the action's
    /// changes, not a copy and a scan of the whole state (which made a run quadratic
    /// in the mission).
    pub fn mark_changes(&mut self) {
        match &mut self.log {
            Some(l) => l.clear(),
            None => self.log = Some(Vec::new()),
        }
    }

    /// The atoms whose truth changed (either way) since [`SimState::mark_changes`],
    /// by word then bit; recording stops.
    pub fn changes_since_mark(&mut self) -> Vec<Atom> {
        let mut log = self.log.take().unwrap_or_default();
        log.sort_unstable_by_key(|e| e.0);
        let mut out = Vec::new();
        for (w, was) in log {
            let now = self.bits.get(w as usize).copied().unwrap_or(0);
            let mut b = now ^ was;
            while b != 0 {
                let i = b.trailing_zeros();
                b &= b - 1;
                out.push(self.atom_of(w * 64 + i));
            }
        }
        out
    }

    /// The atoms whose truth changed (either way) since `before`, a
    /// [`SimState::snapshot_into`] of this state: in time proportional to the state's
    /// words and the changes.
    pub fn changed_since(&self, before: &[u64]) -> Vec<Atom> {
        let mut out = Vec::new();
        for w in 0..self.bits.len().max(before.len()) {
            let now = self.bits.get(w).copied().unwrap_or(0);
            let was = before.get(w).copied().unwrap_or(0);
            let mut b = now ^ was;
            while b != 0 {
                let i = b.trailing_zeros();
                b &= b - 1;
                out.push(self.atom_of(w as u32 * 64 + i));
            }
        }
        out
    }

    /// The atoms that hold here and not in `before`, and those that held there and not
    /// here, each sorted as a [`State`] orders them: what a primitive changed, for the
    /// journal, in time proportional to the state's words and the changes (not two
    /// whole [`State`]s per primitive). `before` is an earlier state of this world
    /// (numbered by the same tables or a prefix of them).
    pub fn changes_since(&self, before: &SimState) -> (Vec<Atom>, Vec<Atom>) {
        let (mut add, mut del) = (Vec::new(), Vec::new());
        let n = self.bits.len().max(before.bits.len());
        for w in 0..n {
            let now = self.bits.get(w).copied().unwrap_or(0);
            let was = before.bits.get(w).copied().unwrap_or(0);
            for (mut b, out, from) in [(now & !was, &mut add, self), (was & !now, &mut del, before)]
            {
                while b != 0 {
                    let i = b.trailing_zeros();
                    b &= b - 1;
                    out.push(from.atom_of(w as u32 * 64 + i));
                }
            }
        }
        add.sort();
        del.sort();
        (add, del)
    }

    fn sym(&self, s: &str) -> Option<u32> {
        self.shared.table.sym(s).or_else(|| self.own.sym(s))
    }

    fn sym_or_add(&mut self, s: &str) -> u32 {
        match self.sym(s) {
            Some(id) => id,
            None => self.own.add_sym(s),
        }
    }

    fn name(&self, id: u32) -> &str {
        let shared = &self.shared.table.names;
        match shared.get(id as usize) {
            Some(n) => n,
            None => &self.own.names[id as usize - shared.len()],
        }
    }

    fn atom_id(&self, key: &[u32]) -> Option<u32> {
        self.shared.table.atom(key).or_else(|| self.own.atom(key))
    }

    fn key(&self, id: u32) -> &[u32] {
        let shared = &self.shared.table;
        match (id as usize).checked_sub(shared.atom_count()) {
            None => shared.key(id as usize),
            Some(i) => self.own.key(i),
        }
    }

    fn atom_of(&self, id: u32) -> Atom {
        let k = self.key(id);
        Atom {
            name: self.name(k[0]).into(),
            args: k[1..].iter().map(|&x| self.name(x).into()).collect(),
        }
    }

    /// The number of an atom given by view, if it has one.
    fn find(&self, a: &dyn AtomKey) -> Option<u32> {
        let mut key = KeyBuf::new();
        key.push(self.sym(a.name())?);
        for i in 0..a.arity() {
            key.push(self.sym(a.arg(i))?);
        }
        self.atom_id(key.as_slice())
    }

    fn number(&mut self, a: &Atom) -> u32 {
        let mut key = KeyBuf::new();
        key.push(self.sym_or_add(&a.name));
        for x in &a.args {
            let s = self.sym_or_add(x);
            key.push(s);
        }
        match self.atom_id(key.as_slice()) {
            Some(id) => id,
            None => self.own.add_atom(key.as_slice()),
        }
    }

    /// Whether the atom numbered `id` holds.
    #[inline]
    pub fn has(&self, id: u32) -> bool {
        self.bits
            .get(id as usize / 64)
            .is_some_and(|w| w >> (id % 64) & 1 == 1)
    }

    /// Makes the atom numbered `id` hold (`on`) or not.
    #[inline]
    pub fn set(&mut self, id: u32, on: bool) {
        let w = id as usize / 64;
        if w >= self.bits.len() {
            if !on {
                return;
            }
            self.bits.resize(w + 1, 0);
        }
        let old = self.bits[w];
        let new = if on {
            old | 1 << (id % 64)
        } else {
            old & !(1 << (id % 64))
        };
        if new != old {
            if let Some(log) = &mut self.log
                && !log.iter().any(|e| e.0 == w as u32)
            {
                log.push((w as u32, old));
            }
            self.bits[w] = new;
            if !self.watched.is_empty() {
                let name = self.key(id)[0];
                if let Some((_, set)) = self.watched.iter_mut().find(|(n, _)| *n == name) {
                    if on {
                        set.insert(id);
                    } else {
                        set.remove(&id);
                    }
                }
            }
        }
    }

    /// Keeps the atoms named `name` that hold in a set from now on, so that
    /// [`SimState::atoms_named`] costs the atoms that hold, not every atom ever
    /// numbered under that name (the world's `in-hand` atoms number two per part, of
    /// which an arm holds at most one: listing them after every action made a run
    /// quadratic in the parts).
    pub fn watch(&mut self, name: &str) {
        let sym = self.sym_or_add(name);
        if self.watched.iter().any(|(n, _)| *n == sym) {
            return;
        }
        let set = self.indexed_ids(sym, |t| &t.named).collect();
        self.watched.push((sym, set));
    }

    /// The numbers of the atoms that hold, ascending.
    fn ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.bits.iter().enumerate().flat_map(|(w, &bits)| {
            let mut b = bits;
            std::iter::from_fn(move || {
                (b != 0).then(|| {
                    let i = b.trailing_zeros();
                    b &= b - 1;
                    w as u32 * 64 + i
                })
            })
        })
    }

    pub fn holds(&self, a: &Atom) -> bool {
        self.holds_key(a)
    }

    /// Whether an atom given by view holds.
    pub fn holds_key(&self, a: &dyn AtomKey) -> bool {
        self.find(a).is_some_and(|id| self.has(id))
    }

    pub fn add(&mut self, a: &Atom) {
        let id = self.number(a);
        self.set(id, true);
    }

    pub fn remove(&mut self, a: &Atom) {
        if let Some(id) = self.find(a) {
            self.set(id, false);
        }
    }

    /// The atoms that hold with `c` among their arguments, in [`Atom`] order (the order
    /// a [`State`] iterates them in).
    pub fn atoms_mentioning(&self, c: &str) -> Vec<Atom> {
        self.indexed(c, |t| &t.mentioning)
    }

    /// The atoms named `name` that hold, in [`Atom`] order.
    pub fn atoms_named(&self, name: &str) -> Vec<Atom> {
        if let Some(sym) = self.sym(name)
            && let Some((_, set)) = self.watched.iter().find(|(n, _)| *n == sym)
        {
            let mut v: Vec<Atom> = set.iter().map(|&id| self.atom_of(id)).collect();
            v.sort();
            return v;
        }
        self.indexed(name, |t| &t.named)
    }

    /// The numbers of the atoms that hold among those a table's `index` lists under
    /// symbol `s`.
    fn indexed_ids(
        &self,
        s: u32,
        index: impl Fn(&Table) -> &FxHashMap<u32, Vec<u32>>,
    ) -> impl Iterator<Item = u32> + '_ {
        let shared = index(&self.shared.table).get(&s);
        let own = index(&self.own).get(&s);
        shared
            .into_iter()
            .chain(own)
            .flatten()
            .copied()
            .filter(|&id| self.has(id))
    }

    /// The atoms that hold among those a table's `index` lists under symbol `s`.
    fn indexed(&self, s: &str, index: impl Fn(&Table) -> &FxHashMap<u32, Vec<u32>>) -> Vec<Atom> {
        let Some(s) = self.sym(s) else {
            return Vec::new();
        };
        let mut v: Vec<Atom> = self
            .indexed_ids(s, index)
            .map(|id| self.atom_of(id))
            .collect();
        v.sort();
        v
    }

    /// Compiles `cnf` over this state's numbering (new symbols are numbered in the
    /// world's own table; atoms are not numbered, so a literal outside the shared
    /// numbering is looked up when evaluated).
    pub fn compile(&mut self, cnf: &Cnf) -> CCnf {
        compile(cnf, self)
    }

    /// Whether a literal holds with its variables resolved by `lookup`; `None` if one is
    /// unbound (as [`State::literal_with`]).
    fn literal<'a>(&self, l: &CLit, lookup: &dyn Fn(&str) -> Option<&'a str>) -> Option<bool> {
        if let Some(id) = l.atom {
            return Some(self.has(id) != l.negated);
        }
        let mut key = KeyBuf::new();
        key.push(l.name);
        // a value without a number is in no atom: the literal's atom does not hold
        let mut numbered = true;
        for a in l.args.iter() {
            match a {
                CArg::Sym(s) => key.push(*s),
                CArg::Var(v) => match self.sym(lookup(v)?) {
                    Some(s) => key.push(s),
                    None => numbered = false,
                },
            }
        }
        let holds = numbered && self.atom_id(key.as_slice()).is_some_and(|id| self.has(id));
        Some(holds != l.negated)
    }

    /// Whether a clause holds (`None` from an unbound literal counts as not).
    fn clause<'a>(&self, clause: &[CLit], lookup: &dyn Fn(&str) -> Option<&'a str>) -> bool {
        for l in clause {
            match self.literal(l, lookup) {
                Some(true) => return true,
                Some(false) => {}
                None => return false,
            }
        }
        false
    }

    /// Whether `cnf` holds with its variables resolved by `lookup`: true exactly when
    /// [`State::cnf_with`] on the same atoms gives `Some(true)`.
    pub fn cnf_holds<'a>(&self, cnf: &CCnf, lookup: &dyn Fn(&str) -> Option<&'a str>) -> bool {
        cnf.0.iter().all(|c| self.clause(c, lookup))
    }

    /// The index of the first clause of `cnf` that does not hold (as [`State::clause`]
    /// giving other than `Some(true)`).
    pub fn first_failing<'a>(
        &self,
        cnf: &CCnf,
        lookup: &dyn Fn(&str) -> Option<&'a str>,
    ) -> Option<usize> {
        cnf.0.iter().position(|c| !self.clause(c, lookup))
    }
}

impl Numbering for SimState {
    fn number_sym(&mut self, s: &str) -> u32 {
        self.sym_or_add(s)
    }
    fn ground(&mut self, key: &[u32]) -> Option<u32> {
        self.shared.table.atom(key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contingency::faults::Rng;
    use crate::logic::{Bindings, Clause, Key, Literal};

    const NAMES: &[&str] = &["in-hand", "at", "attached", "a", "ab"];
    const CONSTS: &[&str] = &["pB", "pC", "left", "right", "s0", "x"];

    fn random_atom(r: &mut Rng, consts: &[&str]) -> Atom {
        let arity = r.below(4);
        Atom {
            name: NAMES[r.below(NAMES.len())].into(),
            args: (0..arity)
                .map(|_| consts[r.below(consts.len())].into())
                .collect(),
        }
    }

    fn random_literal(r: &mut Rng) -> Literal {
        let arity = r.below(4);
        Literal {
            negated: r.below(2) == 0,
            name: NAMES[r.below(NAMES.len())].into(),
            args: (0..arity)
                .map(|i| match r.below(3) {
                    0 => Arg::Var(format!("v{i}").into()),
                    // "new" is numbered nowhere
                    1 if r.below(4) == 0 => Arg::Const("new".into()),
                    _ => Arg::Const(CONSTS[r.below(CONSTS.len())].into()),
                })
                .collect(),
        }
    }

    fn random_cnf(r: &mut Rng) -> Cnf {
        Cnf((0..r.below(4))
            .map(|_| Clause((0..1 + r.below(3)).map(|_| random_literal(r)).collect()))
            .collect())
    }

    /// The interned state agrees with `logic::State` on random sequences of adds and
    /// removes (of atoms numbered in the shared table or not), on membership, on
    /// conversion, on the filtered atom lists (of a watched name too) and on compiled
    /// CNFs under bindings.
    #[test]
    fn agrees_with_the_plain_state_on_random_sequences() {
        for seed in 0..40 {
            let mut r = Rng::new(seed);
            // the plan numbers some atoms and some CNFs; the rest is met at run time
            let mut interner = Interner::new();
            let mut plain = State::default();
            let mut ids = Vec::new();
            for _ in 0..r.below(12) {
                let a = random_atom(&mut r, &CONSTS[..4]);
                ids.push(interner.atom(&a));
                plain.add(a);
            }
            let plan_cnfs: Vec<Cnf> = (0..4).map(|_| random_cnf(&mut r)).collect();
            let plan_compiled: Vec<CCnf> = plan_cnfs.iter().map(|c| interner.compile(c)).collect();
            let shared = Arc::new(interner);
            let mut s = SimState::with_atoms(shared.clone(), &ids);
            assert_eq!(s.to_state(), plain);
            // half the runs watch a name from the start, the others halfway
            let watch_at = if seed % 2 == 0 { 0 } else { 100 };
            let mut more = CONSTS.to_vec();
            more.push("elsewhere");
            for step in 0..200 {
                if step == watch_at {
                    s.watch(NAMES[0]);
                }
                let a = random_atom(&mut r, &more);
                if r.below(3) == 0 {
                    plain.remove(&a);
                    s.remove(&a);
                } else {
                    s.add(&a);
                    plain.add(a);
                }
                let probe = random_atom(&mut r, &more);
                assert_eq!(s.holds(&probe), plain.holds(&probe), "{probe}");
                let args: Vec<&str> = probe.args.iter().map(smol_str::SmolStr::as_str).collect();
                let key = Key::new(&probe.name, &args);
                assert_eq!(s.holds_key(&key), plain.holds_key(&key));
                // CNFs compiled by the plan and at run time, under random bindings
                let mut b = Bindings::new();
                for i in 0..3 {
                    if r.below(4) > 0 {
                        b.insert(format!("v{i}"), more[r.below(more.len())].to_string());
                    }
                }
                let lookup = |v: &str| b.get(v).map(String::as_str);
                let fresh = random_cnf(&mut r);
                let compiled = s.compile(&fresh);
                for (cnf, c) in plan_cnfs
                    .iter()
                    .zip(&plan_compiled)
                    .chain([(&fresh, &compiled)])
                {
                    let want = plain.cnf(cnf, &b) == Some(true);
                    assert_eq!(s.cnf_holds(c, &lookup), want, "{cnf} under {b:?}");
                    let failing = cnf
                        .0
                        .iter()
                        .position(|cl| plain.clause(cl, &b) != Some(true));
                    assert_eq!(s.first_failing(c, &lookup), failing, "{cnf}");
                }
            }
            assert_eq!(s.to_state(), plain);
            for c in &more {
                let want: Vec<Atom> = plain
                    .0
                    .iter()
                    .filter(|a| a.args.iter().any(|x| x == c))
                    .cloned()
                    .collect();
                assert_eq!(s.atoms_mentioning(c), want);
            }
            for n in NAMES {
                let want: Vec<Atom> = plain.0.iter().filter(|a| a.name == *n).cloned().collect();
                assert_eq!(s.atoms_named(n), want);
            }
            let back = SimState::from_state(shared, &plain);
            assert_eq!(back.to_state(), plain);
        }
    }

    #[test]
    fn keys_of_many_arguments_spill_to_the_heap() {
        let a = Atom {
            name: "wide".into(),
            args: (0..12).map(|i| format!("c{i}").into()).collect(),
        };
        let mut interner = Interner::new();
        let id = interner.atom(&a);
        let mut s = SimState::with_atoms(Arc::new(interner), &[id]);
        assert!(s.holds(&a));
        let mut b = a.clone();
        b.args[11] = "other".into();
        assert!(!s.holds(&b));
        s.add(&b);
        s.remove(&a);
        assert!(s.holds(&b) && !s.holds(&a));
        assert_eq!(s.to_state().0.into_iter().collect::<Vec<_>>(), vec![b]);
    }
}
