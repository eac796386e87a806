//! Conditions in conjunctive normal form: the paper's pre- and postconditions
//! (`pa = (head, pre, post)`, pre and post in CNF), shared by the HTN planner, the plan
//! validator, the behavior-tree synthesizer and the simulated world.
//!
//! In the KB each `asm:precondition` / `asm:postcondition` triple is one clause, a
//! string of literals joined by `|`; the clauses of one subject are conjoined:
//!
//! ```text
//! "in-hand(?part, ?arm)"                      one positive literal
//! "is-screw(?part) | is-bolt(?part)"          a disjunction
//! "!gripper-closed(?arm)"                     a negative literal
//! ```

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use thiserror::Error;

/// A predicate's or a constant's name: inline up to 23 bytes (`in-hand`, `p1234`,
/// `left`), so the atoms of a large plan's conditions and effects allocate nothing per
/// name (they were a third of a 10,000-part task plan's heap as `String`s).
pub type Name = smol_str::SmolStr;

/// An argument: a variable (`?part`) or a constant (`pB`, `left`).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Arg {
    Var(Name),
    Const(Name),
}

impl fmt::Display for Arg {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Arg::Var(v) => write!(f, "?{v}"),
            Arg::Const(c) => f.write_str(c),
        }
    }
}

/// `name(args)` or `!name(args)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Literal {
    pub negated: bool,
    pub name: Name,
    pub args: Vec<Arg>,
}

impl Literal {
    pub fn new(name: &str, args: Vec<Arg>) -> Self {
        Literal {
            negated: false,
            name: name.into(),
            args,
        }
    }

    /// Replaces variables by their bindings; unbound variables stay variables.
    pub fn substitute(&self, b: &Bindings) -> Literal {
        Literal {
            negated: self.negated,
            name: self.name.clone(),
            args: self
                .args
                .iter()
                .map(|a| match a {
                    Arg::Var(v) => b
                        .get(v.as_str())
                        .map(|c| Arg::Const(c.into()))
                        .unwrap_or_else(|| a.clone()),
                    c => c.clone(),
                })
                .collect(),
        }
    }

    /// The ground atom (ignoring the sign), if every argument is a constant.
    pub fn atom(&self) -> Option<Atom> {
        let args = self
            .args
            .iter()
            .map(|a| match a {
                Arg::Const(c) => Some(c.clone()),
                Arg::Var(_) => None,
            })
            .collect::<Option<Vec<_>>>()?;
        Some(Atom {
            name: self.name.clone(),
            args,
        })
    }

    pub fn vars(&self) -> impl Iterator<Item = &str> {
        self.args.iter().filter_map(|a| match a {
            Arg::Var(v) => Some(v.as_str()),
            Arg::Const(_) => None,
        })
    }
}

impl fmt::Display for Literal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.negated {
            f.write_str("!")?;
        }
        write!(f, "{}(", self.name)?;
        for (i, a) in self.args.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{a}")?;
        }
        f.write_str(")")
    }
}

/// A disjunction of literals.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Clause(pub Vec<Literal>);

impl fmt::Display for Clause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, l) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" | ")?;
            }
            write!(f, "{l}")?;
        }
        Ok(())
    }
}

/// A conjunction of clauses.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Cnf(pub Vec<Clause>);

impl fmt::Display for Cnf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            return f.write_str("true");
        }
        for (i, c) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(" & ")?;
            }
            if c.0.len() > 1 {
                write!(f, "({c})")?;
            } else {
                write!(f, "{c}")?;
            }
        }
        Ok(())
    }
}

/// A ground atom of the state: `in-hand(pB, left)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Atom {
    pub name: Name,
    pub args: Vec<Name>,
}

impl fmt::Display for Atom {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}({})", self.name, self.args.join(", "))
    }
}

/// Variable bindings: `part -> pB`.
pub type Bindings = BTreeMap<String, String>;

/// A ground atom seen without owning it: an [`Atom`], or a [`Literal`] whose variables
/// are resolved through bindings. Lets [`State`] look atoms up without allocating (the
/// planner, the synthesizer and the simulated world test literals millions of times).
pub trait AtomKey {
    fn name(&self) -> &str;
    fn arity(&self) -> usize;
    fn arg(&self, i: usize) -> &str;
}

impl AtomKey for Atom {
    fn name(&self) -> &str {
        &self.name
    }
    fn arity(&self) -> usize {
        self.args.len()
    }
    fn arg(&self, i: usize) -> &str {
        &self.args[i]
    }
}

impl<'a> std::borrow::Borrow<dyn AtomKey + 'a> for Atom {
    fn borrow(&self) -> &(dyn AtomKey + 'a) {
        self
    }
}

/// The same order as `Atom`'s derived one: name, then the arguments lexicographically.
impl Ord for dyn AtomKey + '_ {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.name().cmp(o.name()).then_with(|| {
            let (n, m) = (self.arity(), o.arity());
            for i in 0..n.min(m) {
                match self.arg(i).cmp(o.arg(i)) {
                    std::cmp::Ordering::Equal => {}
                    other => return other,
                }
            }
            n.cmp(&m)
        })
    }
}
impl PartialOrd for dyn AtomKey + '_ {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl PartialEq for dyn AtomKey + '_ {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == std::cmp::Ordering::Equal
    }
}
impl Eq for dyn AtomKey + '_ {}

/// A ground atom made of borrowed strings, for lookups: `Key::new("attached", &[a])`.
pub struct Key<'a> {
    pub name: &'a str,
    pub args: &'a [&'a str],
}

impl<'a> Key<'a> {
    pub fn new(name: &'a str, args: &'a [&'a str]) -> Key<'a> {
        Key { name, args }
    }
}

impl AtomKey for Key<'_> {
    fn name(&self) -> &str {
        self.name
    }
    fn arity(&self) -> usize {
        self.args.len()
    }
    fn arg(&self, i: usize) -> &str {
        self.args[i]
    }
}

/// A literal's atom with its variables resolved by a lookup (all of them bound).
struct Resolved<'a> {
    lit: &'a Literal,
    args: [&'a str; 8],
    more: Vec<&'a str>,
}

impl<'a> Resolved<'a> {
    fn new(lit: &'a Literal, lookup: &dyn Fn(&str) -> Option<&'a str>) -> Option<Resolved<'a>> {
        let mut r = Resolved {
            lit,
            args: [""; 8],
            more: Vec::new(),
        };
        for (i, a) in lit.args.iter().enumerate() {
            let v = match a {
                Arg::Const(c) => c.as_str(),
                Arg::Var(v) => lookup(v)?,
            };
            if i < 8 {
                r.args[i] = v;
            } else {
                r.more.push(v);
            }
        }
        Some(r)
    }
}

impl AtomKey for Resolved<'_> {
    fn name(&self) -> &str {
        &self.lit.name
    }
    fn arity(&self) -> usize {
        self.lit.args.len()
    }
    fn arg(&self, i: usize) -> &str {
        if i < 8 {
            self.args[i]
        } else {
            self.more[i - 8]
        }
    }
}

/// A set of ground atoms under the closed-world assumption.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct State(pub BTreeSet<Atom>);

/// `atoms` sorted, repeats kept: by a key held inline (the rank of the atom's name among
/// the names, and its first argument's [`prefix_key`]), ties broken by the atoms.
fn sorted_atoms(mut atoms: Vec<Atom>) -> Vec<Atom> {
    let mut ranks: crate::fxhash::FxHashMap<&str, u32> = Default::default();
    for a in &atoms {
        ranks.entry(a.name.as_str()).or_insert(0);
    }
    let mut names: Vec<&str> = ranks.keys().copied().collect();
    names.sort_unstable();
    for (i, n) in names.iter().enumerate() {
        ranks.insert(n, i as u32);
    }
    let mut keys: Vec<(u32, u128, u32)> = atoms
        .iter()
        .enumerate()
        .map(|(i, a)| {
            let first = a.args.first().map_or(0, |x| prefix_key(x));
            (ranks[a.name.as_str()], first, i as u32)
        })
        .collect();
    drop(ranks);
    keys.sort_unstable_by(|x, y| {
        (x.0, x.1)
            .cmp(&(y.0, y.1))
            .then_with(|| atoms[x.2 as usize].cmp(&atoms[y.2 as usize]))
    });
    // the permutation applied in place, cycle by cycle: the atom at `cur` is to be
    // the one now at `keys[cur].2` (`u32::MAX` once placed)
    for start in 0..keys.len() {
        let mut cur = start;
        loop {
            let src = std::mem::replace(&mut keys[cur].2, u32::MAX);
            if src == u32::MAX || src as usize == start {
                break;
            }
            atoms.swap(cur, src as usize);
            cur = src as usize;
        }
    }
    atoms
}

/// The first 16 bytes of `s`, zero-padded, as a big-endian number. It is monotone
/// (`a <= b` gives `prefix_key(a) <= prefix_key(b)`), so a sort by it whose ties are
/// broken by the strings themselves is the sort by the strings; but it compares
/// without reading the strings, which at a million scattered strings is a cache miss
/// per comparison.
pub fn prefix_key(s: &str) -> u128 {
    let mut b = [0u8; 16];
    let n = s.len().min(16);
    b[..n].copy_from_slice(&s.as_bytes()[..n]);
    u128::from_be_bytes(b)
}

impl State {
    /// The state of `atoms`, given in any order and with repeats: equal to collecting
    /// them into the set, but sorted by a key held inline (the rank of the atom's name
    /// among the names, and its first argument's [`prefix_key`]), with ties broken by
    /// the atoms: comparing two keys reads no string, where comparing two atoms reads
    /// their arguments from the heap (a cache miss each, at a million atoms).
    pub fn from_atoms(atoms: Vec<Atom>) -> State {
        // in order, so the set's own sort finds one run and only checks it
        State(sorted_atoms(atoms).into_iter().collect())
    }

    pub fn holds(&self, a: &Atom) -> bool {
        self.0.contains(a as &dyn AtomKey)
    }

    /// Whether an atom given by view holds.
    pub fn holds_key(&self, a: &dyn AtomKey) -> bool {
        self.0.contains(a)
    }

    /// Whether a ground literal holds (negation as absence). `None` if not ground.
    pub fn literal(&self, l: &Literal) -> Option<bool> {
        self.literal_with(l, &|_| None)
    }

    /// Whether a literal holds with its variables resolved by `lookup`; `None` if one is
    /// unbound.
    pub fn literal_with<'a>(
        &self,
        l: &'a Literal,
        lookup: &dyn Fn(&str) -> Option<&'a str>,
    ) -> Option<bool> {
        let r = Resolved::new(l, lookup)?;
        Some(self.0.contains(&r as &dyn AtomKey) != l.negated)
    }

    /// Whether one clause (a disjunction) holds under `b`; `None` if a literal it
    /// reaches is not ground.
    pub fn clause(&self, clause: &Clause, b: &Bindings) -> Option<bool> {
        let lookup = |v: &str| b.get(v).map(String::as_str);
        self.clause_with(clause, &lookup)
    }

    fn clause_with<'a>(
        &self,
        clause: &'a Clause,
        lookup: &dyn Fn(&str) -> Option<&'a str>,
    ) -> Option<bool> {
        for l in &clause.0 {
            if self.literal_with(l, lookup)? {
                return Some(true);
            }
        }
        Some(false)
    }

    /// Whether a CNF holds under `b`; `None` if some literal is not ground.
    pub fn cnf(&self, cnf: &Cnf, b: &Bindings) -> Option<bool> {
        let lookup = |v: &str| b.get(v).map(String::as_str);
        self.cnf_with(cnf, &lookup)
    }

    /// Whether a CNF holds with its variables resolved by `lookup`.
    pub fn cnf_with<'a>(
        &self,
        cnf: &'a Cnf,
        lookup: &dyn Fn(&str) -> Option<&'a str>,
    ) -> Option<bool> {
        for clause in &cnf.0 {
            if !self.clause_with(clause, lookup)? {
                return Some(false);
            }
        }
        Some(true)
    }

    pub fn add(&mut self, a: Atom) {
        self.0.insert(a);
    }

    pub fn remove(&mut self, a: &Atom) {
        self.0.remove(a as &dyn AtomKey);
    }
}

/// A clause string that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("condition `{text}`, column {column}: {message}")]
pub struct ConditionError {
    pub text: String,
    /// 1-based character column in `text`.
    pub column: usize,
    pub message: String,
}

/// Parses one clause: `lit | lit | ...`, each `name(arg, ...)` or `!name(...)`.
pub fn parse_clause(text: &str) -> Result<Clause, ConditionError> {
    let err = |col: usize, msg: &str| ConditionError {
        text: text.to_string(),
        column: col + 1,
        message: msg.to_string(),
    };
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    let skip_ws = |i: &mut usize| {
        while *i < chars.len() && chars[*i].is_whitespace() {
            *i += 1;
        }
    };
    let ident = |i: &mut usize| -> String {
        let start = *i;
        while *i < chars.len()
            && (chars[*i].is_alphanumeric() || matches!(chars[*i], '-' | '_' | '.' | ':'))
        {
            *i += 1;
        }
        chars[start..*i].iter().collect()
    };
    let mut lits = Vec::new();
    loop {
        skip_ws(&mut i);
        let negated = i < chars.len() && (chars[i] == '!' || chars[i] == '~');
        if negated {
            i += 1;
            skip_ws(&mut i);
        }
        let name_at = i;
        let name = ident(&mut i);
        if name.is_empty() {
            return Err(err(name_at, "expected a condition name such as `in-hand`"));
        }
        skip_ws(&mut i);
        let mut args = Vec::new();
        if i < chars.len() && chars[i] == '(' {
            i += 1;
            loop {
                skip_ws(&mut i);
                if i < chars.len() && chars[i] == ')' && args.is_empty() {
                    i += 1;
                    break;
                }
                let var = i < chars.len() && chars[i] == '?';
                if var {
                    i += 1;
                }
                let at = i;
                let a = ident(&mut i);
                if a.is_empty() {
                    return Err(err(at, "expected an argument (`?var` or a name)"));
                }
                args.push(if var {
                    Arg::Var(a.into())
                } else {
                    Arg::Const(a.into())
                });
                skip_ws(&mut i);
                match chars.get(i) {
                    Some(',') => i += 1,
                    Some(')') => {
                        i += 1;
                        break;
                    }
                    _ => return Err(err(i, "expected `,` or `)`")),
                }
            }
        }
        lits.push(Literal {
            negated,
            name: name.into(),
            args,
        });
        skip_ws(&mut i);
        match chars.get(i) {
            None => break,
            Some('|') => i += 1,
            Some(_) => return Err(err(i, "expected `|` between literals, or the end")),
        }
    }
    Ok(Clause(lits))
}

/// Parses the clauses of one subject into a CNF.
pub fn parse_cnf<'a>(clauses: impl IntoIterator<Item = &'a str>) -> Result<Cnf, ConditionError> {
    Ok(Cnf(clauses
        .into_iter()
        .map(parse_clause)
        .collect::<Result<_, _>>()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Strings that tie on their first 16 bytes, hold a NUL or a multibyte
    /// character, are empty, or are prefixes of one another.
    fn word() -> impl Strategy<Value = String> {
        prop_oneof![
            Just(String::new()),
            Just("\0".to_string()),
            "[ab]{0,3}",
            "station-p00000[0-9]{0,3}",
            "has-cylindrical-feature[ab\u{0}é]{0,2}",
        ]
    }

    fn atom_of() -> impl Strategy<Value = Atom> {
        (word(), prop::collection::vec(word(), 0..4)).prop_map(|(n, a)| Atom {
            name: n.into(),
            args: a.into_iter().map(Into::into).collect(),
        })
    }

    proptest! {
        #[test]
        fn a_state_from_atoms_is_the_set_of_them(
            atoms in prop::collection::vec(atom_of(), 0..60),
        ) {
            let want: BTreeSet<Atom> = atoms.iter().cloned().collect();
            let mut sorted = atoms.clone();
            sorted.sort();
            prop_assert_eq!(sorted_atoms(atoms.clone()), sorted);
            prop_assert_eq!(State::from_atoms(atoms).0, want);
        }

        #[test]
        fn the_prefix_key_keeps_the_string_order(a in word(), b in word()) {
            if a <= b {
                prop_assert!(prefix_key(&a) <= prefix_key(&b), "{:?} {:?}", a, b);
            }
            if prefix_key(&a) < prefix_key(&b) {
                prop_assert!(a < b);
            }
        }
    }

    #[test]
    fn parses_disjunctions_negations_and_constants() {
        let c = parse_clause("is-screw(?part) | !gripper-closed(left) | done").unwrap();
        assert_eq!(c.0.len(), 3);
        assert_eq!(c.0[0].args, [Arg::Var("part".into())]);
        assert!(c.0[1].negated);
        assert_eq!(c.0[1].args, [Arg::Const("left".into())]);
        assert!(c.0[2].args.is_empty());
        assert_eq!(
            c.to_string(),
            "is-screw(?part) | !gripper-closed(left) | done()"
        );
    }

    #[test]
    fn errors_name_the_column() {
        let e = parse_clause("in-hand(?part ?arm)").unwrap_err();
        assert_eq!(e.column, 15);
        let e = parse_clause("a(?x) & b(?y)").unwrap_err();
        assert_eq!(e.column, 7);
        assert!(parse_clause("").is_err());
    }

    #[test]
    fn cnf_evaluates_under_bindings_with_closed_world_negation() {
        let cnf =
            parse_cnf(["in-hand(?p, ?a)", "aligned(?p) | seated(?p)", "!jammed(?p)"]).unwrap();
        let mut s = State::default();
        let atom = |n: &str, a: &[&str]| Atom {
            name: n.into(),
            args: a.iter().map(|&x| x.into()).collect(),
        };
        s.add(atom("in-hand", &["pB", "left"]));
        s.add(atom("seated", &["pB"]));
        let mut b = Bindings::new();
        b.insert("p".into(), "pB".into());
        b.insert("a".into(), "left".into());
        assert_eq!(s.cnf(&cnf, &b), Some(true));
        s.add(atom("jammed", &["pB"]));
        assert_eq!(s.cnf(&cnf, &b), Some(false));
        assert_eq!(s.cnf(&cnf, &Bindings::new()), None);
    }

    #[test]
    fn borrowed_lookup_order_matches_the_derived_order() {
        let names = ["a", "ab", "b"];
        let argsets: Vec<Vec<String>> = vec![
            vec![],
            vec!["x".into()],
            vec!["x".into(), "y".into()],
            vec!["xy".into()],
            vec!["y".into()],
            (0..10).map(|i| format!("v{i}")).collect(),
            (0..10).map(|i| format!("v{}", 9 - i)).collect(),
        ];
        let mut atoms = Vec::new();
        for n in names {
            for a in &argsets {
                atoms.push(Atom {
                    name: n.into(),
                    args: a.iter().map(Into::into).collect(),
                });
            }
        }
        for x in &atoms {
            for y in &atoms {
                let k: (&dyn AtomKey, &dyn AtomKey) = (x, y);
                assert_eq!(x.cmp(y), k.0.cmp(k.1), "{x} vs {y}");
            }
        }
        // literals with more than eight arguments resolve through the overflow
        let state = State(atoms.iter().cloned().collect());
        let lit = Literal::new(
            "a",
            (0..10).map(|i| Arg::Var(format!("p{i}").into())).collect(),
        );
        let mut b = Bindings::new();
        for i in 0..10 {
            b.insert(format!("p{i}"), format!("v{i}"));
        }
        assert_eq!(
            state.cnf(&Cnf(vec![Clause(vec![lit.clone()])]), &b),
            Some(true)
        );
        b.insert("p9".into(), "zz".into());
        assert_eq!(state.cnf(&Cnf(vec![Clause(vec![lit])]), &b), Some(false));
    }
}
