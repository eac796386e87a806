//! Planning and semi-naive evaluation on datafrog.
//!
//! # Representation
//!
//! Terms are interned to `u32`; a tuple is a [`Row`] (inline up to five ids, so
//! relations of up to five places never allocate per tuple). Every join input is an
//! *index* of a predicate (a selection by the atom's constants and repeated variables,
//! projected onto the join key and the newly bound variables), a datafrog relation sorted
//! by key. An index whose key and value together are at most two ids (every index of a
//! binary predicate, and a first atom's index keyed by one of its two variables, whose
//! key is then not stored twice) is *packed*: one `u64` per element, its ids in the
//! high then the low half ([`Lay`]), a sixth of a `(Row, Row)` pair and ordered as it.
//! Wider indexes are `(key, value)` row pairs. Keys of up to two ids compare as `u64`s
//! whatever the layouts of the two sides.
//!
//! A complete relation is a [`Table`]: its sorted rows (packed `u64`s for arity up to
//! two, else rows) with parallel vectors of heights and origins.
//!
//! # Plan of a rule
//!
//! The positive atoms are ordered greedily: first the atom with the most constants
//! (smaller known relation first), then repeatedly the atom with the most bound
//! positions (connected atoms before cross products; smaller relation first). A rule's
//! *binding* is the row of its variable values in the order they get bound (atom
//! variables, then assignments). Comparisons, assignments and negations run as soon
//! as their variables are bound, inside the join that binds them.
//!
//! # Evaluation
//!
//! Strata are evaluated bottom-up, each with its own datafrog [`Iteration`]. A predicate
//! of the current stratum is one variable per index the stratum's rules need;
//! predicates of lower strata are complete, and their indexes are relations (or, for the
//! first atom of a rule, a variable loaded once). Each join step is a semi-naive merge
//! join over datafrog's `recent`/`stable` batches (`recent ⋈ stable`, `stable ⋈ recent`,
//! `recent ⋈ recent`, exactly the batches `Variable::from_join` uses), flat-mapping each
//! match through the filters of that step, so that a rule costs no extra round per
//! filter. Negation is a lookup in the sorted projection of the complete lower-stratum
//! relation (the membership test of `from_antijoin`). Intermediate bindings of rules
//! with three or more atoms are datafrog variables (deduplicated, so recursion
//! terminates).
//!
//! The facts of a stratum's predicate are stored once, in its *primary* index: the first
//! of its indexes that holds every fact exactly once (no selection; key and value a
//! permutation of the positions), or else one made for that (no key, the whole row as
//! value). The rules put the facts they derive straight into the primary index's
//! variable, so datafrog's deduplication of its batches is what finds new facts: after
//! `Iteration::changed()`, the new facts of a predicate are exactly its primary index's
//! `recent` batch. They are projected into the `recent` batch of the predicate's other
//! indexes (no second deduplication: a fact is new once), and the batch is logged with
//! the round number, which is global across strata; the first batch of a stratum is its
//! base facts. The round of a fact is its *height*: every fact has a derivation from
//! facts of smaller height, which is what [`Model::explain`] looks for. When the stratum
//! is done its variables are dropped and its tables are made from the logs, sorted.

use super::check::{Arg, Expr, Lit, Rule};
use super::error::EvalError;
use super::term::{BinOp, CmpOp, FxMap, Interner, Num, Pred, Prefixes, Row, Term};
use super::{Limits, Origin, Program};
use datafrog::{Iteration, JoinInput, Relation, Variable};
use std::collections::HashMap;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

/// Refers to one [`Origin`] of a [`Database`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct OriginId(pub(crate) u32);

pub(crate) const NO_ORIGIN: u32 = u32::MAX;

#[derive(Clone)]
pub(crate) struct BaseRel {
    pub arity: usize,
    pub rows: FxMap<Row, u32>,
}

/// Finds the line of a base fact whose [`Origin`] names a file but no line, when a
/// proof shows it: `(file, predicate, arguments)`. Looking lines up for the few facts a
/// proof shows, not for every fact loaded, keeps the load linear in the facts alone.
pub type LineResolver = Arc<dyn Fn(&str, &Pred, &[Term]) -> Option<usize> + Send + Sync>;

/// The base facts given to [`evaluate`]: triples of the store and facts of internal
/// relations, each with its origin.
#[derive(Default, Clone)]
pub struct Database {
    pub(crate) interner: Interner,
    pub(crate) origins: Vec<Origin>,
    pub(crate) lines: Option<LineResolver>,
    pub(crate) preds: FxMap<Pred, BaseRel>,
    pub(crate) mismatch: Option<EvalError>,
    len: usize,
}

impl Database {
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers where facts come from; pass the id to [`Database::add`].
    pub fn add_origin(&mut self, o: Origin) -> OriginId {
        self.origins.push(o);
        OriginId((self.origins.len() - 1) as u32)
    }

    /// Adds a base fact (duplicates keep their first origin). A predicate used with two
    /// arities is reported by [`evaluate`].
    pub fn add(&mut self, pred: &Pred, args: &[Term], origin: OriginId) {
        let row = Row::build(args.len(), |i| self.interner.intern(&args[i]));
        let rel = self.preds.entry(pred.clone()).or_insert_with(|| BaseRel {
            arity: args.len(),
            rows: FxMap::default(),
        });
        if rel.arity != args.len() {
            if self.mismatch.is_none() {
                self.mismatch = Some(EvalError::ArityMismatch {
                    pred: pred.display(&Prefixes::new()).to_string(),
                    arity: args.len(),
                    expected: rel.arity,
                });
            }
            return;
        }
        if let std::collections::hash_map::Entry::Vacant(e) = rel.rows.entry(row) {
            e.insert(origin.0);
            self.len += 1;
        }
    }

    /// Adds the triple `s p o` (`p` a full IRI).
    pub fn add_triple(&mut self, s: Term, p: &str, o: Term, origin: OriginId) {
        self.add(&Pred::iri(p), &[s, o], origin);
    }

    /// How the lines of facts whose origin has none are found ([`LineResolver`]).
    pub fn resolve_lines_with(&mut self, f: LineResolver) {
        self.lines = Some(f);
    }

    /// Number of distinct facts.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

// ---------------------------------------------------------------------------------------
// Compiled rules (interned constants, predicate ids); shared by evaluation and proofs.

#[derive(Debug, Clone, Copy)]
pub(crate) enum XArg {
    Var(usize),
    Const(u32),
}

#[derive(Debug, Clone)]
pub(crate) struct XAtom {
    pub pred: usize,
    pub args: Vec<XArg>,
}

#[derive(Debug, Clone)]
pub(crate) enum XExpr {
    Var(usize),
    Const(u32),
    Neg(Box<XExpr>),
    Abs(Box<XExpr>),
    Bin(BinOp, Box<XExpr>, Box<XExpr>),
}

impl XExpr {
    pub fn vars(&self, out: &mut Vec<usize>) {
        match self {
            XExpr::Var(v) => out.push(*v),
            XExpr::Const(_) => {}
            XExpr::Neg(e) | XExpr::Abs(e) => e.vars(out),
            XExpr::Bin(_, a, b) => {
                a.vars(out);
                b.vars(out);
            }
        }
    }
}

#[derive(Debug, Clone)]
pub(crate) enum XLit {
    Pos(XAtom),
    Neg(XAtom),
    Cmp { lhs: XExpr, op: CmpOp, rhs: XExpr },
    Assign { var: usize, expr: XExpr },
}

#[derive(Debug, Clone)]
pub(crate) struct XRule {
    pub name: String,
    pub file: String,
    pub line: usize,
    pub head: XAtom,
    pub body: Vec<XLit>,
    pub var_names: Vec<String>,
}

impl XRule {
    pub fn is_anon(&self, v: usize) -> bool {
        self.var_names[v] == "_"
    }
}

/// A value during expression evaluation: a number, or any other term by id.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Val {
    Num(Num),
    Id(u32),
}

fn id_val(id: u32, interner: &Interner) -> Val {
    match interner.term(id).as_num() {
        Some(n) => Val::Num(n),
        None => Val::Id(id),
    }
}

pub(crate) fn eval_expr(e: &XExpr, env: &dyn Fn(usize) -> u32, interner: &Interner) -> Option<Val> {
    Some(match e {
        XExpr::Var(v) => id_val(env(*v), interner),
        XExpr::Const(c) => id_val(*c, interner),
        XExpr::Neg(e) => match eval_expr(e, env, interner)? {
            Val::Num(Num::Int(i)) => Val::Num(Num::Int(i.checked_neg()?)),
            Val::Num(Num::Dec(d)) => Val::Num(Num::Dec(-d)),
            Val::Id(_) => return None,
        },
        XExpr::Abs(e) => match eval_expr(e, env, interner)? {
            Val::Num(Num::Int(i)) => Val::Num(Num::Int(i.checked_abs()?)),
            Val::Num(Num::Dec(d)) => Val::Num(Num::Dec(d.abs())),
            Val::Id(_) => return None,
        },
        XExpr::Bin(op, a, b) => {
            let (Val::Num(x), Val::Num(y)) =
                (eval_expr(a, env, interner)?, eval_expr(b, env, interner)?)
            else {
                return None;
            };
            Val::Num(op.apply(x, y)?)
        }
    })
}

/// Numbers compare numerically; other terms are equal when identical, and strings are
/// ordered lexicographically; ordering other kinds of terms is false.
pub(crate) fn compare(a: Val, op: CmpOp, b: Val, interner: &Interner) -> bool {
    match (a, b) {
        (Val::Num(x), Val::Num(y)) => op.holds(x.cmp_num(y)),
        (Val::Id(x), Val::Id(y)) => match op {
            CmpOp::Eq => x == y,
            CmpOp::Ne => x != y,
            _ => match (interner.term(x), interner.term(y)) {
                (Term::Str(s), Term::Str(t)) => op.holds(s.cmp(t)),
                _ => false,
            },
        },
        _ => op == CmpOp::Ne,
    }
}

pub(crate) fn val_id(v: Val, interner: &mut Interner) -> u32 {
    match v {
        Val::Num(n) => interner.intern(&n.to_term()),
        Val::Id(i) => i,
    }
}

pub(crate) fn val_lookup(v: Val, interner: &Interner) -> Option<u32> {
    match v {
        Val::Num(n) => interner.get(&n.to_term()),
        Val::Id(i) => Some(i),
    }
}

// ---------------------------------------------------------------------------------------
// Plans

/// A selection of a predicate projected to `(key, value)` rows.
#[derive(Debug, Clone, Default, PartialEq, Eq, Hash)]
struct IndexSpec {
    pred: usize,
    select: Vec<(usize, u32)>,
    eq: Vec<(usize, usize)>,
    key: Vec<usize>,
    val: Vec<usize>,
}

/// How a packed index element (a `u64`) holds its ids: `n` ids, the first in the high
/// half; the first `ka` are the key and ids `lo..n` the value. `lo` is 0 when the
/// value starts with the key (then stored once: a first atom's index keyed by one of
/// its variables), else `ka` (the ids are the key's then the value's). The order of
/// the `u64`s is the order of `(key, value)`.
#[derive(Debug, Clone, Copy)]
struct Lay {
    ka: u8,
    lo: u8,
    n: u8,
}

/// The layout of a unit source (no key, no value).
const UNIT: Lay = Lay { ka: 0, lo: 0, n: 0 };

#[inline]
fn pack2(a: u32, b: u32) -> u64 {
    (u64::from(a) << 32) | u64::from(b)
}

/// Up to two ids as a `u64`, the first in the high half (zero-padded): ordered as the
/// ids.
#[inline]
fn pack(ids: &[u32]) -> u64 {
    pack2(
        ids.first().copied().unwrap_or(0),
        ids.get(1).copied().unwrap_or(0),
    )
}

/// The `i`th (0 or 1) id of a packed element.
#[inline]
fn id_at(e: u64, i: usize) -> u32 {
    if i == 0 { (e >> 32) as u32 } else { e as u32 }
}

/// A key of up to two ids as the packed key of [`Elem::key64`].
#[inline]
fn key64_of(k: &[u32]) -> u64 {
    match k.len() {
        0 => 0,
        1 => u64::from(k[0]),
        _ => pack2(k[0], k[1]),
    }
}

/// An element of an index: a packed `u64` ([`Lay`]) or a `(key, value)` pair of rows.
trait Elem: Ord + Clone + 'static {
    /// The key as a `u64` (keys of at most two ids; ordered as the key).
    fn key64(&self, l: Lay) -> u64;
    /// Appends the value's ids.
    fn push_val(&self, l: Lay, out: &mut Vec<u32>);
}

impl Elem for u64 {
    #[inline]
    fn key64(&self, l: Lay) -> u64 {
        match l.ka {
            0 => 0,
            1 => *self >> 32,
            _ => *self,
        }
    }
    #[inline]
    fn push_val(&self, l: Lay, out: &mut Vec<u32>) {
        for i in l.lo..l.n {
            out.push(id_at(*self, i as usize));
        }
    }
}

impl Elem for (Row, Row) {
    #[inline]
    fn key64(&self, _: Lay) -> u64 {
        key64_of(self.0.as_slice())
    }
    #[inline]
    fn push_val(&self, _: Lay, out: &mut Vec<u32>) {
        out.extend_from_slice(self.1.as_slice());
    }
}

/// A sorted index (or an unsorted buffer of one): packed when its elements fit in a
/// `u64` ([`IndexSpec::lay`]), else `(key, value)` row pairs.
enum IxRel {
    P(Relation<u64>, Lay),
    W(Relation<(Row, Row)>),
}

/// An index as a datafrog variable, packed as [`IxRel`].
enum IxVar {
    P(Variable<u64>, Lay),
    W(Variable<(Row, Row)>),
}

impl IxRel {
    fn empty(lay: Option<Lay>) -> IxRel {
        match lay {
            Some(l) => IxRel::P(
                Relation {
                    elements: Vec::new(),
                },
                l,
            ),
            None => IxRel::W(Relation {
                elements: Vec::new(),
            }),
        }
    }

    fn len(&self) -> usize {
        match self {
            IxRel::P(r, _) => r.elements.len(),
            IxRel::W(r) => r.elements.len(),
        }
    }

    /// Sorted and deduplicated like `Relation::from_vec`, but with an unstable sort (the
    /// order of equal elements is immaterial: they are merged), which is about twice as
    /// fast on the large index projections.
    fn sorted(self) -> IxRel {
        match self {
            IxRel::P(mut r, l) => {
                r.elements.sort_unstable();
                r.elements.dedup();
                IxRel::P(r, l)
            }
            IxRel::W(r) => IxRel::W(relation(r.elements)),
        }
    }
}

impl IxVar {
    fn new(it: &mut Iteration, name: &str, lay: Option<Lay>) -> IxVar {
        match lay {
            Some(l) => IxVar::P(it.variable(name), l),
            None => IxVar::W(it.variable(name)),
        }
    }

    /// Adds the (sorted) elements of `r` to the variable's next batch.
    fn insert(&self, r: IxRel) {
        match (self, r) {
            (IxVar::P(v, _), IxRel::P(r, _)) => v.insert(r),
            (IxVar::W(v), IxRel::W(r)) => v.insert(r),
            _ => unreachable!("an index and its elements have one layout"),
        }
    }

    /// Makes the (sorted) elements of `r` the variable's recent batch.
    fn set_recent(&self, r: IxRel) {
        match (self, r) {
            (IxVar::P(v, _), IxRel::P(r, _)) => *v.recent.borrow_mut() = r,
            (IxVar::W(v), IxRel::W(r)) => *v.recent.borrow_mut() = r,
            _ => unreachable!("an index and its elements have one layout"),
        }
    }

    fn recent_len(&self) -> usize {
        match self {
            IxVar::P(v, _) => v.recent.borrow().len(),
            IxVar::W(v) => v.recent.borrow().len(),
        }
    }
}

impl IndexSpec {
    /// The packed layout of the index's elements, if they fit in a `u64`.
    fn lay(&self) -> Option<Lay> {
        let (k, v) = (self.key.len(), self.val.len());
        if v <= 2 && v >= k && self.val[..k] == self.key[..] {
            Some(Lay {
                ka: k as u8,
                lo: 0,
                n: v as u8,
            })
        } else if k + v <= 2 {
            Some(Lay {
                ka: k as u8,
                lo: k as u8,
                n: (k + v) as u8,
            })
        } else {
            None
        }
    }

    /// Whether the index holds every fact of an `arity`-ary predicate exactly once:
    /// no selection, and key and value together a permutation of the positions.
    fn bijective(&self, arity: usize) -> bool {
        let mut seen = vec![false; arity];
        self.select.is_empty()
            && self.eq.is_empty()
            && self.key.len() + self.val.len() == arity
            && self
                .key
                .iter()
                .chain(&self.val)
                .all(|&p| p < arity && !std::mem::replace(&mut seen[p], true))
    }

    #[inline]
    fn selects(&self, r: &[u32]) -> bool {
        !(self.select.iter().any(|&(p, c)| r[p] != c) || self.eq.iter().any(|&(a, b)| r[a] != r[b]))
    }

    /// The packed element of the row `r` (which the index selects).
    #[inline]
    fn pack_row(&self, l: Lay, r: &[u32]) -> u64 {
        let mut ids = [0u32; 2];
        let mut n = 0;
        if l.lo != 0 {
            for &p in &self.key {
                ids[n] = r[p];
                n += 1;
            }
        }
        for &p in &self.val {
            ids[n] = r[p];
            n += 1;
        }
        pack2(ids[0], ids[1])
    }

    #[inline]
    fn project(&self, r: &[u32]) -> Option<(Row, Row)> {
        if !self.selects(r) {
            return None;
        }
        Some((
            Row::build(self.key.len(), |i| r[self.key[i]]),
            Row::build(self.val.len(), |i| r[self.val[i]]),
        ))
    }

    /// Adds the element of row `r` to the buffer `out`, if the index selects `r`.
    #[inline]
    fn project_into(&self, r: &[u32], out: &mut IxRel) {
        match out {
            IxRel::P(v, l) => {
                if self.selects(r) {
                    v.elements.push(self.pack_row(*l, r));
                }
            }
            IxRel::W(v) => v.elements.extend(self.project(r)),
        }
    }

    fn project_all(&self, t: &Table) -> IxRel {
        let mut out = IxRel::empty(self.lay());
        t.for_each_row(|r| self.project_into(r, &mut out));
        out.sorted()
    }

    /// The row of an element of a bijective index, from the element's ids (the key's
    /// then the value's).
    #[inline]
    fn unproject(&self, ids: impl Fn(usize) -> u32, out: &mut [u32]) {
        for (i, &p) in self.key.iter().chain(&self.val).enumerate() {
            out[p] = ids(i);
        }
    }

    /// Calls `f` with the row of each element of `r`, an index of this bijective spec.
    fn for_each_row(&self, r: &IxRel, buf: &mut Vec<u32>, mut f: impl FnMut(&[u32])) {
        buf.clear();
        buf.resize(self.key.len() + self.val.len(), 0);
        match r {
            IxRel::P(r, _) => {
                for &e in &r.elements {
                    self.unproject(|i| id_at(e, i), buf);
                    f(buf);
                }
            }
            IxRel::W(r) => {
                let k = self.key.len();
                for (a, b) in &r.elements {
                    let (a, b) = (a.as_slice(), b.as_slice());
                    self.unproject(|i| if i < k { a[i] } else { b[i - k] }, buf);
                    f(buf);
                }
            }
        }
    }
}

/// A datafrog relation of `v`: sorted and deduplicated (see [`IxRel::sorted`]).
fn relation(mut v: Vec<(Row, Row)>) -> Relation<(Row, Row)> {
    v.sort_unstable();
    v.dedup();
    Relation { elements: v }
}

#[derive(Debug, Clone, Copy)]
enum Slot {
    Pos(usize),
    Const(u32),
}

#[derive(Debug)]
enum Filter {
    Cmp(XExpr, CmpOp, XExpr),
    Assign(XExpr),
    /// Equality with an already bound variable (an assignment whose variable was bound
    /// earlier by the join order).
    AssignEq(usize, XExpr),
    Neg {
        rel: usize,
        key: Vec<Slot>,
    },
}

#[derive(Debug)]
enum Out {
    Next {
        var: usize,
        key: Vec<usize>,
    },
    Head {
        pred: usize,
        slots: Vec<Slot>,
    },
    /// Looks the binding's `key` up in the complete static relation `rel` and runs
    /// `next` on the binding extended by each match: the next join, done as an index
    /// nested-loop join instead of materializing (and sorting) the bindings as a
    /// variable for a merge join. Only for a static right side: it never changes, so
    /// the join of a new binding with it is complete at once.
    Probe {
        rel: usize,
        key: Vec<usize>,
        next: Box<Stage>,
    },
}

#[derive(Debug)]
struct Stage {
    filters: Vec<Filter>,
    out: Out,
}

#[derive(Debug, Clone, Copy)]
enum Source {
    Dyn(usize),
    Static(usize),
    Unit,
}

#[derive(Debug, Clone, Copy)]
enum Left {
    Source,
    Inter(usize),
}

#[derive(Debug, Clone, Copy)]
enum Right {
    Dyn(usize),
    Static(usize),
}

#[derive(Debug)]
struct Join {
    left: Left,
    right: Right,
    stage: Stage,
}

#[derive(Debug)]
struct RulePlan {
    source: Source,
    /// Filters right after the first atom (when there are any, or no join at all).
    pre: Option<Stage>,
    joins: Vec<Join>,
    /// Binding position of each rule variable.
    pos_of: Vec<usize>,
}

/// Everything the plans of one stratum refer to.
#[derive(Default)]
struct Registry {
    dyn_specs: Vec<IndexSpec>,
    static_var_specs: Vec<IndexSpec>,
    static_rel_specs: Vec<IndexSpec>,
    neg_specs: Vec<(usize, Vec<usize>)>,
    inter: usize,
}

fn intern_spec(list: &mut Vec<IndexSpec>, spec: IndexSpec) -> usize {
    if let Some(i) = list.iter().position(|s| *s == spec) {
        return i;
    }
    list.push(spec);
    list.len() - 1
}

/// Selection `(position, constant)`, equalities `(first, other)` and new variables
/// `(position, variable)` of an atom.
type Shape = (Vec<(usize, u32)>, Vec<(usize, usize)>, Vec<(usize, usize)>);

struct Planner<'a> {
    rule: &'a XRule,
    bound: Vec<bool>,
    pos_of: Vec<usize>,
    len: usize,
    applied: Vec<bool>,
}

impl Planner<'_> {
    fn bind(&mut self, v: usize) {
        self.bound[v] = true;
        self.pos_of[v] = self.len;
        self.len += 1;
    }

    /// The filters that became applicable, in dependency order.
    fn filters(&mut self, reg: &mut Registry) -> Vec<Filter> {
        let mut out = Vec::new();
        loop {
            let mut progress = false;
            for (i, lit) in self.rule.body.iter().enumerate() {
                if self.applied[i] {
                    continue;
                }
                let mut vs = Vec::new();
                let ok = match lit {
                    XLit::Pos(_) => false,
                    XLit::Cmp { lhs, rhs, .. } => {
                        lhs.vars(&mut vs);
                        rhs.vars(&mut vs);
                        vs.iter().all(|&v| self.bound[v])
                    }
                    XLit::Assign { expr, .. } => {
                        expr.vars(&mut vs);
                        vs.iter().all(|&v| self.bound[v])
                    }
                    XLit::Neg(a) => a.args.iter().all(|a| match a {
                        XArg::Var(v) => self.rule.is_anon(*v) || self.bound[*v],
                        XArg::Const(_) => true,
                    }),
                };
                if !ok {
                    continue;
                }
                self.applied[i] = true;
                progress = true;
                out.push(match lit {
                    XLit::Cmp { lhs, op, rhs } => Filter::Cmp(lhs.clone(), *op, rhs.clone()),
                    XLit::Assign { var, expr } => {
                        if self.bound[*var] {
                            Filter::AssignEq(*var, expr.clone())
                        } else {
                            self.bind(*var);
                            Filter::Assign(expr.clone())
                        }
                    }
                    XLit::Neg(a) => {
                        let mut positions = Vec::new();
                        let mut key = Vec::new();
                        for (p, arg) in a.args.iter().enumerate() {
                            match *arg {
                                XArg::Var(v) if self.rule.is_anon(v) => {}
                                XArg::Var(v) => {
                                    positions.push(p);
                                    key.push(Slot::Pos(self.pos_of[v]));
                                }
                                XArg::Const(c) => {
                                    positions.push(p);
                                    key.push(Slot::Const(c));
                                }
                            }
                        }
                        let spec = (a.pred, positions);
                        let rel = match reg.neg_specs.iter().position(|s| *s == spec) {
                            Some(i) => i,
                            None => {
                                reg.neg_specs.push(spec);
                                reg.neg_specs.len() - 1
                            }
                        };
                        Filter::Neg { rel, key }
                    }
                    XLit::Pos(_) => unreachable!(),
                });
            }
            if !progress {
                return out;
            }
        }
    }

    /// The join key of `atom` given the bound variables: `(position in atom, var)`.
    fn key_of(&self, atom: &XAtom) -> Vec<(usize, usize)> {
        atom.args
            .iter()
            .enumerate()
            .filter_map(|(p, a)| match *a {
                XArg::Var(v) if !self.rule.is_anon(v) && self.bound[v] => Some((p, v)),
                _ => None,
            })
            .collect()
    }

    /// Selection, equalities and new variables (first occurrences) of `atom`.
    fn shape(&self, atom: &XAtom) -> Shape {
        let mut select = Vec::new();
        let mut eq = Vec::new();
        let mut new: Vec<(usize, usize)> = Vec::new();
        for (p, a) in atom.args.iter().enumerate() {
            match *a {
                XArg::Const(c) => select.push((p, c)),
                XArg::Var(v) if self.rule.is_anon(v) || self.bound[v] => {}
                XArg::Var(v) => match new.iter().find(|(_, w)| *w == v) {
                    Some(&(first, _)) => eq.push((first, p)),
                    None => new.push((p, v)),
                },
            }
        }
        (select, eq, new)
    }

    fn head_slots(&self) -> Vec<Slot> {
        self.rule
            .head
            .args
            .iter()
            .map(|a| match *a {
                XArg::Var(v) => Slot::Pos(self.pos_of[v]),
                XArg::Const(c) => Slot::Const(c),
            })
            .collect()
    }
}

fn plan_rule(
    rule: &XRule,
    in_stratum: &dyn Fn(usize) -> bool,
    sizes: &dyn Fn(usize) -> usize,
    reg: &mut Registry,
) -> RulePlan {
    let n = rule.var_names.len();
    let mut pl = Planner {
        rule,
        bound: vec![false; n],
        pos_of: vec![usize::MAX; n],
        len: 0,
        applied: rule
            .body
            .iter()
            .map(|l| matches!(l, XLit::Pos(_)))
            .collect(),
    };
    let atoms: Vec<&XAtom> = rule
        .body
        .iter()
        .filter_map(|l| match l {
            XLit::Pos(a) => Some(a),
            _ => None,
        })
        .collect();
    let size = |a: &XAtom| {
        if in_stratum(a.pred) {
            usize::MAX
        } else {
            sizes(a.pred)
        }
    };
    let head_pred = rule.head.pred;
    if atoms.is_empty() {
        let filters = pl.filters(reg);
        return RulePlan {
            source: Source::Unit,
            pre: Some(Stage {
                filters,
                out: Out::Head {
                    pred: head_pred,
                    slots: pl.head_slots(),
                },
            }),
            joins: Vec::new(),
            pos_of: pl.pos_of,
        };
    }
    // Join order.
    let mut remaining: Vec<usize> = (0..atoms.len()).collect();
    let consts = |a: &XAtom| {
        a.args
            .iter()
            .filter(|x| matches!(x, XArg::Const(_)))
            .count()
    };
    let first = *remaining
        .iter()
        .max_by_key(|&&i| {
            (
                consts(atoms[i]),
                std::cmp::Reverse(size(atoms[i])),
                std::cmp::Reverse(i),
            )
        })
        .unwrap();
    remaining.retain(|&i| i != first);
    let a1 = atoms[first];
    let (select1, eq1, new1) = pl.shape(a1);
    for &(_, v) in &new1 {
        pl.bind(v);
    }
    let val1: Vec<usize> = new1.iter().map(|&(p, _)| p).collect();
    let filters1 = pl.filters(reg);

    // Picks the next atom given the current bindings.
    let pick = |pl: &Planner, remaining: &[usize]| -> usize {
        *remaining
            .iter()
            .max_by_key(|&&i| {
                let bound = pl.key_of(atoms[i]).len() + consts(atoms[i]);
                (
                    bound > 0,
                    bound,
                    std::cmp::Reverse(size(atoms[i])),
                    std::cmp::Reverse(i),
                )
            })
            .unwrap()
    };

    let make_source = |spec: IndexSpec, reg: &mut Registry| {
        if in_stratum(spec.pred) {
            Source::Dyn(intern_spec(&mut reg.dyn_specs, spec))
        } else {
            Source::Static(intern_spec(&mut reg.static_var_specs, spec))
        }
    };

    if remaining.is_empty() {
        let spec = IndexSpec {
            pred: a1.pred,
            select: select1,
            eq: eq1,
            key: Vec::new(),
            val: val1,
        };
        let source = make_source(spec, reg);
        return RulePlan {
            source,
            pre: Some(Stage {
                filters: filters1,
                out: Out::Head {
                    pred: head_pred,
                    slots: pl.head_slots(),
                },
            }),
            joins: Vec::new(),
            pos_of: pl.pos_of,
        };
    }

    let mut next = pick(&pl, &remaining);
    let mut key = pl.key_of(atoms[next]);
    let (source, mut pre, mut left) = if filters1.is_empty() {
        // The first atom's index is keyed directly for the first join.
        let key_pos: Vec<usize> = key
            .iter()
            .map(|&(_, v)| new1.iter().find(|(_, w)| *w == v).unwrap().0)
            .collect();
        let spec = IndexSpec {
            pred: a1.pred,
            select: select1,
            eq: eq1,
            key: key_pos,
            val: val1,
        };
        (make_source(spec, reg), None, Left::Source)
    } else {
        let spec = IndexSpec {
            pred: a1.pred,
            select: select1,
            eq: eq1,
            key: Vec::new(),
            val: val1,
        };
        let var = reg.inter;
        reg.inter += 1;
        let stage = Stage {
            filters: filters1,
            out: Out::Next {
                var,
                key: key.iter().map(|&(_, v)| pl.pos_of[v]).collect(),
            },
        };
        (make_source(spec, reg), Some(stage), Left::Inter(var))
    };
    let mut joins = Vec::new();
    loop {
        remaining.retain(|&i| i != next);
        let atom = atoms[next];
        let (select, eq, new) = pl.shape(atom);
        let spec = IndexSpec {
            pred: atom.pred,
            select,
            eq,
            key: key.iter().map(|&(p, _)| p).collect(),
            val: new.iter().map(|&(p, _)| p).collect(),
        };
        let right = if in_stratum(atom.pred) {
            Right::Dyn(intern_spec(&mut reg.dyn_specs, spec))
        } else {
            Right::Static(intern_spec(&mut reg.static_rel_specs, spec))
        };
        for &(_, v) in &new {
            pl.bind(v);
        }
        let filters = pl.filters(reg);
        if remaining.is_empty() {
            joins.push(Join {
                left,
                right,
                stage: Stage {
                    filters,
                    out: Out::Head {
                        pred: head_pred,
                        slots: pl.head_slots(),
                    },
                },
            });
            break;
        }
        next = pick(&pl, &remaining);
        key = pl.key_of(atoms[next]);
        let var = reg.inter;
        reg.inter += 1;
        joins.push(Join {
            left,
            right,
            stage: Stage {
                filters,
                out: Out::Next {
                    var,
                    key: key.iter().map(|&(_, v)| pl.pos_of[v]).collect(),
                },
            },
        });
        left = Left::Inter(var);
    }
    debug_assert!(
        pl.applied.iter().all(|&a| a),
        "a filter was never applicable"
    );
    fold_static_joins(&mut pre, &mut joins);
    RulePlan {
        source,
        pre,
        joins,
        pos_of: pl.pos_of,
    }
}

/// Turns every join of bindings with a static relation into a probe of the stage that
/// makes the bindings (see [`Out::Probe`]), from the last join back, so chains of
/// static joins become nested probes. The intermediate variables they fed stay empty.
fn fold_static_joins(pre: &mut Option<Stage>, joins: &mut Vec<Join>) {
    let folds = |out: &Out, j: &Join| match (out, j.left, j.right) {
        (Out::Next { var, .. }, Left::Inter(v), Right::Static(rel)) if *var == v => Some(rel),
        _ => None,
    };
    let mut i = joins.len();
    while i > 1 {
        i -= 1;
        if let Some(rel) = folds(&joins[i - 1].stage.out, &joins[i]) {
            let next = joins.remove(i);
            probe_into(&mut joins[i - 1].stage, rel, next.stage);
        }
    }
    if let (Some(stage), Some(first)) = (pre.as_mut(), joins.first())
        && let Some(rel) = folds(&stage.out, first)
    {
        let next = joins.remove(0);
        probe_into(stage, rel, next.stage);
    }
}

fn probe_into(stage: &mut Stage, rel: usize, next: Stage) {
    let Out::Next { key, .. } = &mut stage.out else {
        unreachable!("only a stage that feeds bindings folds")
    };
    let key = std::mem::take(key);
    stage.out = Out::Probe {
        rel,
        key,
        next: Box::new(next),
    };
}

// ---------------------------------------------------------------------------------------
// Joins

/// Galloping search: skips the prefix of `slice` for which `cmp` holds (datafrog's).
fn gallop<T>(mut slice: &[T], mut cmp: impl FnMut(&T) -> bool) -> &[T] {
    if !slice.is_empty() && cmp(&slice[0]) {
        let mut step = 1;
        while step < slice.len() && cmp(&slice[step]) {
            slice = &slice[step..];
            step <<= 1;
        }
        step >>= 1;
        while step > 0 {
            if step < slice.len() && cmp(&slice[step]) {
                slice = &slice[step..];
            }
            step >>= 1;
        }
        slice = &slice[1..];
    }
    slice
}

/// Merge join of two key-sorted batches (`cmp` compares keys); `f` returns false to
/// stop.
#[inline]
fn merge_join<A, B>(
    mut a: &[A],
    mut b: &[B],
    cmp: impl Fn(&A, &B) -> std::cmp::Ordering + Copy,
    f: &mut impl FnMut(&A, &B) -> bool,
) -> bool {
    use std::cmp::Ordering::{Equal, Greater, Less};
    while !a.is_empty() && !b.is_empty() {
        match cmp(&a[0], &b[0]) {
            Less => {
                let y = &b[0];
                a = gallop(a, |x| cmp(x, y) == Less);
            }
            Greater => {
                let x = &a[0];
                b = gallop(b, |y| cmp(x, y) == Greater);
            }
            Equal => {
                let (x0, y0) = (&a[0], &b[0]);
                let ca = a.iter().take_while(|x| cmp(x, y0) == Equal).count();
                let cb = b.iter().take_while(|y| cmp(x0, y) == Equal).count();
                for x in &a[..ca] {
                    for y in &b[..cb] {
                        if !f(x, y) {
                            return false;
                        }
                    }
                }
                a = &a[ca..];
                b = &b[cb..];
            }
        }
    }
    true
}

/// Semi-naive join of a variable with a variable or relation, over the same batches as
/// datafrog's `Variable::from_join`, running `stage` on each match's binding (the left
/// value, then the right value).
#[allow(clippy::too_many_arguments)]
fn join_flat<'me, A: Elem, B: Elem, R: JoinInput<'me, B>>(
    left: &'me Variable<A>,
    la: Lay,
    right: R,
    lb: Lay,
    cmp: impl Fn(&A, &B) -> std::cmp::Ordering + Copy,
    ctx: &mut Ctx,
    stage: &Stage,
    pos_of: &[usize],
) -> bool {
    let mut f = |x: &A, y: &B| {
        ctx.scratch.clear();
        x.push_val(la, &mut ctx.scratch);
        y.push_val(lb, &mut ctx.scratch);
        ctx.run(stage, pos_of)
    };
    let recent1 = left.recent.borrow();
    let recent2 = right.recent();
    for batch2 in right.stable().iter() {
        if !merge_join(&recent1, batch2, cmp, &mut f) {
            return false;
        }
    }
    for batch1 in left.stable.borrow().iter() {
        if !merge_join(batch1, &recent2, cmp, &mut f) {
            return false;
        }
    }
    merge_join(&recent1, &recent2, cmp, &mut f)
}

/// The right side of a join: an index of the stratum or a complete one.
#[derive(Clone, Copy)]
enum RightIx<'a> {
    Var(&'a IxVar),
    Rel(&'a IxRel),
}

/// [`join_flat`] of `left` and `right` on a key of `ka` ids, whatever their layouts:
/// keys of up to two ids compare as `u64`s, wider ones (only of row pairs) as rows.
fn join_any(
    left: &IxVar,
    right: RightIx,
    ka: usize,
    ctx: &mut Ctx,
    stage: &Stage,
    pos_of: &[usize],
) -> bool {
    macro_rules! go {
        ($l:expr, $la:expr, $r:expr, $lb:expr) => {{
            let (la, lb) = ($la, $lb);
            join_flat(
                $l,
                la,
                $r,
                lb,
                |x, y| x.key64(la).cmp(&y.key64(lb)),
                ctx,
                stage,
                pos_of,
            )
        }};
    }
    let rows = |x: &(Row, Row), y: &(Row, Row)| x.0.cmp(&y.0);
    match (left, right) {
        (IxVar::W(l), RightIx::Var(IxVar::W(r))) if ka > 2 => {
            join_flat(l, UNIT, r, UNIT, rows, ctx, stage, pos_of)
        }
        (IxVar::W(l), RightIx::Rel(IxRel::W(r))) if ka > 2 => {
            join_flat(l, UNIT, r, UNIT, rows, ctx, stage, pos_of)
        }
        (IxVar::P(l, la), RightIx::Var(IxVar::P(r, lb))) => go!(l, *la, r, *lb),
        (IxVar::P(l, la), RightIx::Var(IxVar::W(r))) => go!(l, *la, r, UNIT),
        (IxVar::W(l), RightIx::Var(IxVar::P(r, lb))) => go!(l, UNIT, r, *lb),
        (IxVar::W(l), RightIx::Var(IxVar::W(r))) => go!(l, UNIT, r, UNIT),
        (IxVar::P(l, la), RightIx::Rel(IxRel::P(r, lb))) => go!(l, *la, r, *lb),
        (IxVar::P(l, la), RightIx::Rel(IxRel::W(r))) => go!(l, *la, r, UNIT),
        (IxVar::W(l), RightIx::Rel(IxRel::P(r, lb))) => go!(l, UNIT, r, *lb),
        (IxVar::W(l), RightIx::Rel(IxRel::W(r))) => go!(l, UNIT, r, UNIT),
    }
}

// ---------------------------------------------------------------------------------------
// Evaluation

/// Where the rules of a stratum put the facts they derive for one predicate: elements
/// of the predicate's *primary* index (a bijective one, see [`IndexSpec::bijective`]),
/// deduplicated by its variable.
#[derive(Default)]
struct Sink {
    spec: IndexSpec,
    lay: Option<Lay>,
    /// When packed: the positions of the row's ids in the element, in order (the
    /// primary index is bijective: its key's then its value's).
    order: [usize; 2],
    p: Vec<u64>,
    w: Vec<(Row, Row)>,
}

impl Sink {
    fn new(spec: &IndexSpec) -> Sink {
        let mut order = [0; 2];
        for (o, &p) in order.iter_mut().zip(spec.key.iter().chain(&spec.val)) {
            *o = p;
        }
        Sink {
            spec: spec.clone(),
            lay: spec.lay(),
            order,
            ..Sink::default()
        }
    }

    #[inline]
    fn push(&mut self, row: &[u32]) {
        match (self.lay, row.len()) {
            (Some(_), 2) => self.p.push(pack2(row[self.order[0]], row[self.order[1]])),
            (Some(l), _) => self.p.push(self.spec.pack_row(l, row)),
            (None, _) => self.w.extend(self.spec.project(row)),
        }
    }

    /// The facts pushed since the last call, sorted.
    fn take(&mut self) -> IxRel {
        match self.lay {
            Some(l) => IxRel::P(
                Relation {
                    elements: std::mem::take(&mut self.p),
                },
                l,
            ),
            None => IxRel::W(Relation {
                elements: std::mem::take(&mut self.w),
            }),
        }
        .sorted()
    }
}

/// The sorted rows of a [`Table`]: of arity up to two packed in a `u64` each (see
/// [`pack`]; a third of a [`Row`], and ordered as the rows), wider ones as rows.
#[derive(Clone)]
pub(crate) enum Rows {
    Packed(Vec<u64>),
    Wide(Vec<Row>),
}

/// A complete relation: sorted rows with their heights and origins.
#[derive(Clone)]
pub(crate) struct Table {
    pub arity: usize,
    pub rows: Rows,
    pub heights: Vec<u32>,
    pub origins: Vec<u32>,
}

impl Table {
    /// The table of sorted, distinct `rows` of `arity` ids.
    pub fn new(arity: usize, rows: Vec<Row>, heights: Vec<u32>, origins: Vec<u32>) -> Table {
        let rows = if arity <= 2 {
            Rows::Packed(rows.iter().map(|r| pack(r.as_slice())).collect())
        } else {
            Rows::Wide(rows)
        };
        Table {
            arity,
            rows,
            heights,
            origins,
        }
    }

    pub fn len(&self) -> usize {
        match &self.rows {
            Rows::Packed(v) => v.len(),
            Rows::Wide(v) => v.len(),
        }
    }

    /// Id `j` of row `i`.
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> u32 {
        match &self.rows {
            Rows::Packed(v) => id_at(v[i], j),
            Rows::Wide(v) => v[i].get(j),
        }
    }

    /// Row `i`.
    #[inline]
    pub fn row(&self, i: usize) -> Row {
        match &self.rows {
            Rows::Packed(v) => Row::build(self.arity, |j| id_at(v[i], j)),
            Rows::Wide(v) => v[i].clone(),
        }
    }

    /// Calls `f` with the ids of each row, in order.
    pub fn for_each_row(&self, mut f: impl FnMut(&[u32])) {
        match &self.rows {
            Rows::Packed(v) => {
                for &e in v {
                    f(&[id_at(e, 0), id_at(e, 1)][..self.arity]);
                }
            }
            Rows::Wide(v) => {
                for r in v {
                    f(r.as_slice());
                }
            }
        }
    }

    pub fn find(&self, row: &Row) -> Option<usize> {
        if row.len() != self.arity {
            return None;
        }
        match &self.rows {
            Rows::Packed(v) => v.binary_search(&pack(row.as_slice())).ok(),
            Rows::Wide(v) => v.binary_search(row).ok(),
        }
    }

    /// The rows whose first ids are `key`.
    pub fn prefix(&self, key: &[u32]) -> std::ops::Range<usize> {
        let k = key.len();
        let (lo, hi) = match &self.rows {
            Rows::Packed(v) => {
                let ids = |e: u64| [id_at(e, 0), id_at(e, 1)];
                let lo = v.partition_point(|&e| ids(e)[..k] < *key);
                (lo, lo + v[lo..].partition_point(|&e| ids(e)[..k] == *key))
            }
            Rows::Wide(v) => {
                let lo = v.partition_point(|r| &r.as_slice()[..k] < key);
                (
                    lo,
                    lo + v[lo..].partition_point(|r| &r.as_slice()[..k] == key),
                )
            }
        };
        lo..hi
    }
}

/// A hash index of a table on some bound positions: key values to row numbers.
pub(crate) type LazyIndex = Arc<FxMap<Row, Vec<u32>>>;

/// Counters of one evaluation.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EvalStats {
    pub base_facts: usize,
    pub derived_facts: usize,
    /// Semi-naive rounds over all strata.
    pub rounds: usize,
    /// Strata that had rules.
    pub strata: usize,
    pub rules: usize,
    pub elapsed: Duration,
}

/// The result of [`evaluate`]: base and derived facts, with what is needed to explain
/// them.
pub struct Model {
    pub(crate) pred_ids: Arc<FxMap<Pred, usize>>,
    pub(crate) preds: Arc<Vec<Pred>>,
    pub(crate) tables: Vec<Table>,
    pub(crate) interner: Interner,
    pub(crate) origins: Vec<Origin>,
    pub(crate) lines: Option<LineResolver>,
    pub(crate) prefixes: Prefixes,
    pub(crate) rules: Arc<Vec<XRule>>,
    pub(crate) rules_by_head: Arc<Vec<Vec<usize>>>,
    pub(crate) stats: EvalStats,
    pub(crate) indexes: RwLock<HashMap<(usize, u64), LazyIndex>>,
}

struct Ctx<'a> {
    interner: &'a mut Interner,
    negs: &'a [Vec<Row>],
    /// The stratum's complete static relations, for [`Out::Probe`].
    statics: &'a [&'a IxRel],
    bufs: &'a mut [Vec<(Row, Row)>],
    sinks: &'a mut [Sink],
    scratch: Vec<u32>,
    /// The head row being emitted.
    head: Vec<u32>,
    emitted: usize,
    calls: usize,
    start: Instant,
    limits: &'a Limits,
    /// Set when a limit stopped the join: `Some(true)` for the timeout.
    abort: Option<bool>,
}

impl Ctx<'_> {
    /// Runs `stage` on the binding in `scratch`; false stops the join (limit reached).
    fn run(&mut self, stage: &Stage, pos_of: &[usize]) -> bool {
        self.calls += 1;
        if self.calls & 0xfff == 0 && self.start.elapsed() > self.limits.timeout {
            self.abort = Some(true);
            return false;
        }
        for f in &stage.filters {
            match f {
                Filter::Cmp(l, op, r) => {
                    let s = &self.scratch;
                    let env = |v: usize| s[pos_of[v]];
                    let (Some(a), Some(b)) = (
                        eval_expr(l, &env, self.interner),
                        eval_expr(r, &env, self.interner),
                    ) else {
                        return true;
                    };
                    if !compare(a, *op, b, self.interner) {
                        return true;
                    }
                }
                Filter::Assign(e) => {
                    let s = &self.scratch;
                    let env = |v: usize| s[pos_of[v]];
                    let Some(v) = eval_expr(e, &env, self.interner) else {
                        return true;
                    };
                    let id = val_id(v, self.interner);
                    self.scratch.push(id);
                }
                Filter::AssignEq(var, e) => {
                    let s = &self.scratch;
                    let env = |v: usize| s[pos_of[v]];
                    let Some(v) = eval_expr(e, &env, self.interner) else {
                        return true;
                    };
                    if !compare(
                        id_val(s[pos_of[*var]], self.interner),
                        CmpOp::Eq,
                        v,
                        self.interner,
                    ) {
                        return true;
                    }
                }
                Filter::Neg { rel, key } => {
                    let s = &self.scratch;
                    let row = Row::build(key.len(), |i| match key[i] {
                        Slot::Pos(p) => s[p],
                        Slot::Const(c) => c,
                    });
                    if self.negs[*rel].binary_search(&row).is_ok() {
                        return true;
                    }
                }
            }
        }
        let s = &self.scratch;
        match &stage.out {
            Out::Probe { rel, key, next } => {
                let statics = self.statics;
                let len = self.scratch.len();
                match statics[*rel] {
                    IxRel::P(r, l) => {
                        let k = match key.len() {
                            0 => 0,
                            1 => u64::from(s[key[0]]),
                            _ => pack2(s[key[0]], s[key[1]]),
                        };
                        let rows = &r.elements;
                        let from = rows.partition_point(|e| e.key64(*l) < k);
                        for e in &rows[from..] {
                            if e.key64(*l) != k {
                                break;
                            }
                            e.push_val(*l, &mut self.scratch);
                            let ok = self.run(next, pos_of);
                            self.scratch.truncate(len);
                            if !ok {
                                return false;
                            }
                        }
                    }
                    IxRel::W(r) => {
                        let k = Row::build(key.len(), |i| s[key[i]]);
                        let rows = &r.elements;
                        let from = rows.partition_point(|e| e.0 < k);
                        for (rk, v) in &rows[from..] {
                            if *rk != k {
                                break;
                            }
                            self.scratch.extend_from_slice(v.as_slice());
                            let ok = self.run(next, pos_of);
                            self.scratch.truncate(len);
                            if !ok {
                                return false;
                            }
                        }
                    }
                }
                return true;
            }
            Out::Next { var, key } => {
                self.bufs[*var].push((Row::build(key.len(), |i| s[key[i]]), Row::from_slice(s)));
            }
            Out::Head { pred, slots } => {
                self.head.clear();
                self.head.extend(slots.iter().map(|slot| match *slot {
                    Slot::Pos(p) => s[p],
                    Slot::Const(c) => c,
                }));
                self.sinks[*pred].push(&self.head);
            }
        }
        self.emitted += 1;
        if self.emitted > self.limits.max_facts {
            self.abort = Some(false);
            return false;
        }
        true
    }
}

fn compile_rule(r: &Rule, pred_id: &FxMap<Pred, usize>, interner: &mut Interner) -> XRule {
    let atom = |a: &super::check::Atom, interner: &mut Interner| XAtom {
        pred: pred_id[&a.pred],
        args: a
            .args
            .iter()
            .map(|x| match x {
                Arg::Var(v) => XArg::Var(*v),
                Arg::Const(c) => XArg::Const(interner.intern(c)),
            })
            .collect(),
    };
    fn expr(e: &Expr, interner: &mut Interner) -> XExpr {
        match e {
            Expr::Var(v) => XExpr::Var(*v),
            Expr::Const(c) => XExpr::Const(interner.intern(c)),
            Expr::Neg(e) => XExpr::Neg(Box::new(expr(e, interner))),
            Expr::Abs(e) => XExpr::Abs(Box::new(expr(e, interner))),
            Expr::Bin(op, a, b) => XExpr::Bin(
                *op,
                Box::new(expr(a, interner)),
                Box::new(expr(b, interner)),
            ),
        }
    }
    XRule {
        name: r.name.clone(),
        file: r.file.clone(),
        line: r.line,
        head: atom(&r.head, interner),
        body: r
            .body
            .iter()
            .map(|l| match l {
                Lit::Pos(a) => XLit::Pos(atom(a, interner)),
                Lit::Neg(a) => XLit::Neg(atom(a, interner)),
                Lit::Cmp { lhs, op, rhs } => XLit::Cmp {
                    lhs: expr(lhs, interner),
                    op: *op,
                    rhs: expr(rhs, interner),
                },
                Lit::Assign { var, expr: e } => XLit::Assign {
                    var: *var,
                    expr: expr(e, interner),
                },
            })
            .collect(),
        var_names: r.var_names.clone(),
    }
}

/// The table of a predicate of a stratum from its log (the elements of its primary
/// index `spec` with their heights, by round) and its base facts.
fn stratum_table(
    arity: usize,
    spec: &IndexSpec,
    log: Vec<(u32, IxRel)>,
    base: Option<FxMap<Row, u32>>,
    buf: &mut Vec<u32>,
) -> Table {
    let n: usize = log.iter().map(|(_, r)| r.len()).sum();
    let mut heights = Vec::with_capacity(n);
    let rows = if arity <= 2 {
        let mut entries: Vec<(u64, u32)> = Vec::with_capacity(n);
        for (h, batch) in log {
            spec.for_each_row(&batch, buf, |r| entries.push((pack(r), h)));
        }
        entries.sort_unstable_by_key(|e| e.0);
        let mut rows = Vec::with_capacity(n);
        for (k, h) in entries {
            rows.push(k);
            heights.push(h);
        }
        Rows::Packed(rows)
    } else {
        let mut entries: Vec<(Row, u32)> = Vec::with_capacity(n);
        for (h, batch) in log {
            spec.for_each_row(&batch, buf, |r| entries.push((Row::from_slice(r), h)));
        }
        entries.sort_unstable_by(|a, b| a.0.cmp(&b.0));
        let mut rows = Vec::with_capacity(n);
        for (r, h) in entries {
            rows.push(r);
            heights.push(h);
        }
        Rows::Wide(rows)
    };
    let mut t = Table {
        arity,
        rows,
        heights,
        origins: Vec::new(),
    };
    t.origins = match &base {
        Some(b) => (0..n)
            .map(|i| b.get(&t.row(i)).copied().unwrap_or(NO_ORIGIN))
            .collect(),
        None => vec![NO_ORIGIN; n],
    };
    t
}

/// The sorted table of base facts `base` (row -> origin).
fn base_table(arity: usize, base: Option<&FxMap<Row, u32>>) -> Table {
    let empty = FxMap::default();
    let base = base.unwrap_or(&empty);
    if arity <= 2 {
        let mut rows: Vec<(u64, u32)> =
            base.iter().map(|(r, o)| (pack(r.as_slice()), *o)).collect();
        rows.sort_unstable_by_key(|r| r.0);
        Table {
            arity,
            heights: vec![0; rows.len()],
            origins: rows.iter().map(|r| r.1).collect(),
            rows: Rows::Packed(rows.into_iter().map(|r| r.0).collect()),
        }
    } else {
        let mut rows: Vec<(Row, u32)> = base.iter().map(|(r, o)| (r.clone(), *o)).collect();
        rows.sort_unstable_by(|a, b| a.0.cmp(&b.0));
        Table {
            arity,
            heights: vec![0; rows.len()],
            origins: rows.iter().map(|r| r.1).collect(),
            rows: Rows::Wide(rows.into_iter().map(|r| r.0).collect()),
        }
    }
}

/// What evaluation knows of a program and its predicates before any stratum runs; the
/// same for every evaluation of a [`Prepared`] program, and shared with its models.
struct Compiled {
    preds: Arc<Vec<Pred>>,
    pred_ids: Arc<FxMap<Pred, usize>>,
    arity: Vec<usize>,
    rules: Arc<Vec<XRule>>,
    rules_by_head: Arc<Vec<Vec<usize>>>,
    /// The component (below: "stratum") of each predicate with rules.
    stratum_of: Vec<Option<usize>>,
    /// The rules of each component, by rule number.
    rules_of: Vec<Vec<usize>>,
    /// By predicate, the last component whose rules read it: the indexes of its
    /// complete relation are dropped after that component (kept to the end, the
    /// indexes of every lower component were a third of a large mission's evaluation
    /// peak).
    last_read: Vec<Option<usize>>,
    /// How many strata of the checked program have rules (for [`EvalStats::strata`]).
    strata_run: usize,
    prefixes: Prefixes,
}

/// The facts one evaluation starts from.
struct Start {
    interner: Interner,
    origins: Vec<Origin>,
    lines: Option<LineResolver>,
    /// Complete from the start: the tables of the predicates without rules.
    tables: Vec<Option<Table>>,
    /// The base facts of the predicates with rules, with their origins.
    seeds: Vec<Option<FxMap<Row, u32>>>,
    base_facts: usize,
}

/// The plan of one stratum: its rules' plans and the indexes they use.
struct StratumPlan {
    plans: Vec<RulePlan>,
    reg: Registry,
}

fn plan_stratum(c: &Compiled, s: usize, tables: &[Option<Table>]) -> StratumPlan {
    // looked up per atom, not made per stratum: a program of 100,000 components
    // would make 100,000 vectors of every predicate
    let in_stratum = |p: usize| c.stratum_of[p] == Some(s);
    let sizes = |p: usize| tables[p].as_ref().map_or(0, |t| t.len());
    let mut reg = Registry::default();
    let plans = c.rules_of[s]
        .iter()
        .map(|&i| plan_rule(&c.rules[i], &in_stratum, &sizes, &mut reg))
        .collect();
    StratumPlan { plans, reg }
}

/// Checks `db` against `program`, adds the rule files' facts, numbers the predicates
/// and compiles the rules.
fn compile(
    program: &Program,
    mut db: Database,
    more: &[(Pred, usize)],
) -> Result<(Compiled, Start), EvalError> {
    let checked = &program.checked;
    if let Some(e) = db.mismatch.take() {
        return Err(e);
    }
    // Facts of the rule files are base facts.
    for f in &checked.facts {
        let o = db.add_origin(Origin {
            file: f.file.clone(),
            line: Some(f.line),
        });
        db.add(&f.pred, &f.args, o);
    }
    if let Some(e) = db.mismatch.take() {
        return Err(e);
    }
    let prefixes = program.prefixes.clone();
    // Predicates.
    let mut preds: Vec<Pred> = checked.arities.keys().cloned().collect();
    for p in db.preds.keys().chain(more.iter().map(|(p, _)| p)) {
        if !checked.arities.contains_key(p) {
            preds.push(p.clone());
        }
    }
    preds.sort();
    preds.dedup();
    let pred_ids: FxMap<Pred, usize> = preds
        .iter()
        .cloned()
        .enumerate()
        .map(|(i, p)| (p, i))
        .collect();
    let arity: Vec<usize> = preds
        .iter()
        .map(|p| {
            checked
                .arities
                .get(p)
                .copied()
                .or_else(|| db.preds.get(p).map(|r| r.arity))
                .or_else(|| more.iter().find(|m| &m.0 == p).map(|m| m.1))
                .expect("a predicate of the rules, the data or `more`")
        })
        .collect();
    // the data's and the declared predicates against the rules' arities (and a
    // declared one against the data's)
    let data = db
        .preds
        .iter()
        .map(|(p, r)| (p, r.arity, checked.arities.get(p).copied()));
    let declared = more.iter().map(|(p, a)| {
        let known = checked
            .arities
            .get(p)
            .or_else(|| db.preds.get(p).map(|r| &r.arity));
        (p, *a, known.copied())
    });
    for (p, a, expected) in data.chain(declared) {
        if let Some(e) = expected
            && e != a
        {
            return Err(EvalError::ArityMismatch {
                pred: p.display(&prefixes).to_string(),
                arity: a,
                expected: e,
            });
        }
    }
    let mut interner = std::mem::take(&mut db.interner);
    let rules: Vec<XRule> = checked
        .rules
        .iter()
        .map(|r| compile_rule(r, &pred_ids, &mut interner))
        .collect();
    let mut rules_by_head = vec![Vec::new(); preds.len()];
    for (i, r) in rules.iter().enumerate() {
        rules_by_head[r.head.pred].push(i);
    }
    // Evaluated one strongly connected component of the predicate graph at a time,
    // dependencies first: a rule's atoms of lower components are complete (static), so
    // its joins with them are probes (`Out::Probe`) rather than semi-naive joins of
    // variables. (Below, "stratum" is such a component.)
    let stratum_of: Vec<Option<usize>> = preds
        .iter()
        .map(|p| checked.components.get(p).copied())
        .collect();
    let mut rules_of: Vec<Vec<usize>> = vec![Vec::new(); checked.n_components];
    let mut strata = std::collections::BTreeSet::new();
    for (i, r) in checked.rules.iter().enumerate() {
        rules_of[r.component].push(i);
        strata.insert(r.stratum);
    }
    let mut last_read: Vec<Option<usize>> = vec![None; preds.len()];
    for (s, of) in rules_of.iter().enumerate() {
        for &ri in of {
            for l in &rules[ri].body {
                if let XLit::Pos(a) | XLit::Neg(a) = l {
                    last_read[a.pred] = Some(s);
                }
            }
        }
    }
    // Tables of predicates without rules are complete from the start.
    let base_facts = db.len();
    let mut tables = Vec::with_capacity(preds.len());
    let mut seeds = Vec::with_capacity(preds.len());
    for (i, p) in preds.iter().enumerate() {
        let rows = db.preds.remove(p).map(|r| r.rows);
        if stratum_of[i].is_none() {
            tables.push(Some(base_table(arity[i], rows.as_ref())));
            seeds.push(None);
        } else {
            tables.push(None);
            seeds.push(rows);
        }
    }
    Ok((
        Compiled {
            preds: Arc::new(preds),
            pred_ids: Arc::new(pred_ids),
            arity,
            rules: Arc::new(rules),
            rules_by_head: Arc::new(rules_by_head),
            stratum_of,
            rules_of,
            last_read,
            strata_run: strata.len(),
            prefixes,
        },
        Start {
            interner,
            origins: db.origins,
            lines: db.lines,
            tables,
            seeds,
            base_facts,
        },
    ))
}

/// Evaluates `program` over the base facts of `db` to its least (stratified) model.
pub fn evaluate(program: &Program, db: Database, limits: &Limits) -> Result<Model, EvalError> {
    let start = Instant::now();
    let (c, s) = compile(program, db, &[])?;
    run(&c, s, None, limits, start)
}

/// A program compiled against fixed base facts, for evaluating it many times over those
/// facts plus a few more ([`Prepared::with`]): the checks, the numbering of predicates,
/// the compiled rules, the sorted tables of the base and (after the first evaluation)
/// the stratum plans are made once. The contingency reasoner evaluates its rules this
/// way once per observed contingency, with the record's facts added.
///
/// The plans are made with the relation sizes of the first evaluation; sizes only
/// order a rule's joins, so later evaluations get the same model either way.
pub struct Prepared {
    compiled: Compiled,
    start: Start,
    plans: Vec<std::sync::OnceLock<StratumPlan>>,
}

impl Prepared {
    /// Compiles `program` over the base facts of `db` (the errors of [`evaluate`]).
    /// The facts added later may use the predicates of the program and of `db`, and
    /// those of `more` (with their arities).
    pub fn new(
        program: &Program,
        db: Database,
        more: &[(Pred, usize)],
    ) -> Result<Prepared, EvalError> {
        let (compiled, start) = compile(program, db, more)?;
        let plans = (0..compiled.rules_of.len())
            .map(|_| std::sync::OnceLock::new())
            .collect();
        Ok(Prepared {
            compiled,
            start,
            plans,
        })
    }

    /// Starts an evaluation over the base facts plus the ones added to the returned
    /// [`Extra`].
    pub fn with(&self) -> Extra<'_> {
        Extra {
            prepared: self,
            interner: self.start.interner.clone(),
            origins: self.start.origins.clone(),
            facts: Vec::new(),
            error: None,
        }
    }
}

/// Facts added to a [`Prepared`] program's base for one evaluation.
pub struct Extra<'p> {
    prepared: &'p Prepared,
    interner: Interner,
    origins: Vec<Origin>,
    /// (predicate id, row, origin)
    facts: Vec<(usize, Row, u32)>,
    error: Option<EvalError>,
}

impl Extra<'_> {
    /// Registers where facts come from (as [`Database::add_origin`]).
    pub fn add_origin(&mut self, o: Origin) -> OriginId {
        self.origins.push(o);
        OriginId((self.origins.len() - 1) as u32)
    }

    /// Adds a fact. Its predicate must be one the program or the base facts have, with
    /// the same arity; otherwise [`Extra::evaluate`] reports it.
    pub fn add(&mut self, pred: &Pred, args: &[Term], origin: OriginId) {
        let c = &self.prepared.compiled;
        let Some(&p) = c.pred_ids.get(pred) else {
            self.error
                .get_or_insert_with(|| EvalError::UnknownPredicate {
                    pred: pred.display(&c.prefixes).to_string(),
                });
            return;
        };
        if c.arity[p] != args.len() {
            self.error.get_or_insert_with(|| EvalError::ArityMismatch {
                pred: pred.display(&c.prefixes).to_string(),
                arity: args.len(),
                expected: c.arity[p],
            });
            return;
        }
        let row = Row::build(args.len(), |i| self.interner.intern(&args[i]));
        self.facts.push((p, row, origin.0));
    }

    /// Adds the triple `s p o` (`p` a full IRI).
    pub fn add_triple(&mut self, s: Term, p: &str, o: Term, origin: OriginId) {
        self.add(&Pred::iri(p), &[s, o], origin);
    }

    /// Evaluates the program over the base and the added facts.
    pub fn evaluate(self, limits: &Limits) -> Result<Model, EvalError> {
        let begin = Instant::now();
        if let Some(e) = self.error {
            return Err(e);
        }
        let prepared = self.prepared;
        let mut start = Start {
            interner: self.interner,
            origins: self.origins,
            lines: prepared.start.lines.clone(),
            tables: prepared.start.tables.clone(),
            seeds: prepared.start.seeds.clone(),
            base_facts: prepared.start.base_facts,
        };
        // (predicate, row, origin) of the predicates without rules, by predicate
        let mut added: Vec<(usize, Row, u32)> = Vec::new();
        for (p, row, origin) in self.facts {
            if start.tables[p].is_some() {
                added.push((p, row, origin));
            } else {
                let seeds = start.seeds[p].get_or_insert_with(FxMap::default);
                if let std::collections::hash_map::Entry::Vacant(e) = seeds.entry(row) {
                    e.insert(origin);
                    start.base_facts += 1;
                }
            }
        }
        // stable: a duplicate keeps its first origin
        added.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
        added.dedup_by(|b, a| a.0 == b.0 && a.1 == b.1);
        for group in added.chunk_by(|a, b| a.0 == b.0) {
            let t = start.tables[group[0].0].as_mut().expect("a complete table");
            let new: Vec<&(usize, Row, u32)> = group
                .iter()
                .filter(|(_, r, _)| t.find(r).is_none())
                .collect();
            if new.is_empty() {
                continue;
            }
            start.base_facts += new.len();
            // merge two sorted runs
            let origins = std::mem::take(&mut t.origins);
            let n = origins.len() + new.len();
            let (mut rows, mut merged) = (Vec::with_capacity(n), Vec::with_capacity(n));
            let (mut i, mut j) = (0, 0);
            while i < origins.len() || j < new.len() {
                if j == new.len() || (i < origins.len() && t.row(i) < new[j].1) {
                    rows.push(t.row(i));
                    merged.push(origins[i]);
                    i += 1;
                } else {
                    rows.push(new[j].1.clone());
                    merged.push(new[j].2);
                    j += 1;
                }
            }
            *t = Table::new(t.arity, rows, vec![0; n], merged);
        }
        run(
            &prepared.compiled,
            start,
            Some(&prepared.plans),
            limits,
            begin,
        )
    }
}

/// Runs the strata of `c` from `s` (planning each with the sizes at hand, or taking
/// the plans cached in `cached`).
fn run(
    c: &Compiled,
    s: Start,
    cached: Option<&[std::sync::OnceLock<StratumPlan>]>,
    limits: &Limits,
    start: Instant,
) -> Result<Model, EvalError> {
    let Start {
        mut interner,
        origins,
        lines,
        mut tables,
        mut seeds,
        base_facts,
    } = s;
    let preds = &c.preds;
    let arity = &c.arity;
    let rules = &c.rules;
    let prefixes = &c.prefixes;
    let mut projections: FxMap<IndexSpec, IxRel> = FxMap::default();
    let mut total = base_facts;
    let mut round: u32 = 0;
    let name = |p: usize| preds[p].display(prefixes).to_string();
    // the predicates of each stratum, and the per-predicate buffers, made once: a
    // program of many small components (100,000 rules with distinct heads) must not
    // pay for every predicate in each of them
    let mut preds_of: Vec<Vec<usize>> = vec![Vec::new(); c.rules_of.len()];
    for p in 0..preds.len() {
        if let Some(s) = c.stratum_of[p]
            && let Some(v) = preds_of.get_mut(s)
        {
            v.push(p);
        }
    }
    let mut sinks: Vec<Sink> = (0..preds.len()).map(|_| Sink::default()).collect();
    let mut row_buf: Vec<u32> = Vec::new();

    for (s, stratum_rules) in c.rules_of.iter().enumerate() {
        if stratum_rules.is_empty() {
            continue;
        }
        let fresh_plan;
        let StratumPlan { plans, reg } = match cached {
            Some(cache) => cache[s].get_or_init(|| plan_stratum(c, s, &tables)),
            None => {
                fresh_plan = plan_stratum(c, s, &tables);
                &fresh_plan
            }
        };

        let mut it = Iteration::new();
        let stratum_preds: Vec<usize> = std::mem::take(&mut preds_of[s]);
        // The indexes of the stratum's predicates: those the rules join on, then one
        // of all facts for each predicate none of those is bijective for. The first
        // bijective index of a predicate is its *primary* one: the rules put their
        // facts in its variable, whose deduplication finds the new facts.
        let mut specs: Vec<IndexSpec> = reg.dyn_specs.clone();
        let mut by_pred: FxMap<usize, (usize, Vec<usize>)> = FxMap::default();
        for &p in &stratum_preds {
            let primary = match specs
                .iter()
                .position(|spec| spec.pred == p && spec.bijective(arity[p]))
            {
                Some(i) => i,
                None => {
                    specs.push(IndexSpec {
                        pred: p,
                        val: (0..arity[p]).collect(),
                        ..IndexSpec::default()
                    });
                    specs.len() - 1
                }
            };
            let others = (0..reg.dyn_specs.len())
                .filter(|&i| i != primary && specs[i].pred == p)
                .collect();
            by_pred.insert(p, (primary, others));
            let spec = &specs[primary];
            sinks[p] = Sink::new(spec);
        }
        let dyn_vars: Vec<IxVar> = specs
            .iter()
            .map(|spec| IxVar::new(&mut it, "index", spec.lay()))
            .collect();
        // the base facts are the primary indexes' first batch
        for &p in &stratum_preds {
            if let Some(b) = &seeds[p] {
                for r in b.keys() {
                    sinks[p].push(r.as_slice());
                }
                dyn_vars[by_pred[&p].0].insert(sinks[p].take());
            }
        }
        // The new facts of each predicate, by round, as elements of its primary index:
        // their heights (the first batch, the base facts, has height 0).
        let mut log: FxMap<usize, Vec<(u32, IxRel)>> = FxMap::default();
        let table = |p: usize| tables[p].as_ref().expect("lower strata are complete");
        // indexes of complete relations are made once and kept for later components
        for spec in reg.static_var_specs.iter().chain(&reg.static_rel_specs) {
            if !projections.contains_key(spec) {
                let rel = spec.project_all(table(spec.pred));
                projections.insert(spec.clone(), rel);
            }
        }
        let static_vars: Vec<IxVar> = reg
            .static_var_specs
            .iter()
            .map(|spec| {
                let v = IxVar::new(&mut it, "static", spec.lay());
                v.insert(match &projections[spec] {
                    IxRel::P(r, l) => IxRel::P(
                        Relation {
                            elements: r.elements.clone(),
                        },
                        *l,
                    ),
                    IxRel::W(r) => IxRel::W(Relation {
                        elements: r.elements.clone(),
                    }),
                });
                v
            })
            .collect();
        let static_rels: Vec<&IxRel> = reg
            .static_rel_specs
            .iter()
            .map(|spec| &projections[spec])
            .collect();
        let negs: Vec<Vec<Row>> = reg
            .neg_specs
            .iter()
            .map(|(p, pos)| {
                let t = table(*p);
                let mut v: Vec<Row> = (0..t.len())
                    .map(|r| Row::build(pos.len(), |i| t.get(r, pos[i])))
                    .collect();
                v.sort_unstable();
                v.dedup();
                v
            })
            .collect();
        let inter_vars: Vec<IxVar> = (0..reg.inter)
            .map(|_| IxVar::new(&mut it, "binding", None))
            .collect();
        let unit = IxVar::new(&mut it, "unit", Some(UNIT));
        unit.insert(IxRel::P(Relation { elements: vec![0] }, UNIT));

        let mut bufs: Vec<Vec<(Row, Row)>> = vec![Vec::new(); reg.inter];
        let mut first = true;
        loop {
            let vars_changed = it.changed();
            round += 1;
            // New facts: log them with their height and feed them to the other indexes.
            let mut growing = (0usize, usize::MAX);
            let mut any_new = false;
            for &p in &stratum_preds {
                let (primary, others) = &by_pred[&p];
                let n = dyn_vars[*primary].recent_len();
                if !first {
                    if n >= growing.0 && n > 0 {
                        growing = (n, p);
                    }
                    total += n;
                }
                if n == 0 {
                    continue;
                }
                any_new = true;
                let new = match &dyn_vars[*primary] {
                    IxVar::P(v, l) => IxRel::P(
                        Relation {
                            elements: v.recent.borrow().elements.clone(),
                        },
                        *l,
                    ),
                    IxVar::W(v) => IxRel::W(Relation {
                        elements: v.recent.borrow().elements.clone(),
                    }),
                };
                if !others.is_empty() {
                    let mut outs: Vec<IxRel> = others
                        .iter()
                        .map(|&i| IxRel::empty(specs[i].lay()))
                        .collect();
                    specs[*primary].for_each_row(&new, &mut row_buf, |r| {
                        for (&i, out) in others.iter().zip(outs.iter_mut()) {
                            specs[i].project_into(r, out);
                        }
                    });
                    for (&i, out) in others.iter().zip(outs) {
                        dyn_vars[i].set_recent(out.sorted());
                    }
                }
                log.entry(p)
                    .or_default()
                    .push((if first { 0 } else { round }, new));
            }
            first = false;
            if !vars_changed && !any_new {
                round -= 1;
                break;
            }
            if total > limits.max_facts {
                return Err(EvalError::TooManyFacts {
                    pred: if growing.1 == usize::MAX {
                        "?".into()
                    } else {
                        name(growing.1)
                    },
                    count: total,
                    limit: limits.max_facts,
                });
            }
            if start.elapsed() > limits.timeout {
                return Err(EvalError::Timeout {
                    pred: if growing.1 == usize::MAX {
                        "?".into()
                    } else {
                        name(growing.1)
                    },
                    count: total,
                    elapsed: start.elapsed(),
                    limit: limits.timeout,
                });
            }
            // Rules.
            let mut ctx = Ctx {
                interner: &mut interner,
                negs: &negs,
                statics: &static_rels,
                bufs: &mut bufs,
                sinks: &mut sinks,
                scratch: Vec::new(),
                head: Vec::new(),
                emitted: 0,
                calls: 0,
                start,
                limits,
                abort: None,
            };
            for (plan, &ri) in plans.iter().zip(stratum_rules) {
                let source = match plan.source {
                    Source::Dyn(i) => &dyn_vars[i],
                    Source::Static(i) => &static_vars[i],
                    Source::Unit => &unit,
                };
                let mut ok = true;
                if let Some(stage) = &plan.pre {
                    let each = |ctx: &mut Ctx, push: &dyn Fn(&mut Vec<u32>)| {
                        ctx.scratch.clear();
                        push(&mut ctx.scratch);
                        ctx.run(stage, &plan.pos_of)
                    };
                    ok = match source {
                        IxVar::P(v, l) => v
                            .recent
                            .borrow()
                            .iter()
                            .all(|e| each(&mut ctx, &|s| e.push_val(*l, s))),
                        IxVar::W(v) => v
                            .recent
                            .borrow()
                            .iter()
                            .all(|e| each(&mut ctx, &|s| s.extend_from_slice(e.1.as_slice()))),
                    };
                }
                for j in &plan.joins {
                    if !ok {
                        break;
                    }
                    let left = match j.left {
                        Left::Source => source,
                        Left::Inter(v) => &inter_vars[v],
                    };
                    let (right, ka) = match j.right {
                        Right::Dyn(i) => (RightIx::Var(&dyn_vars[i]), specs[i].key.len()),
                        Right::Static(i) => (
                            RightIx::Rel(static_rels[i]),
                            reg.static_rel_specs[i].key.len(),
                        ),
                    };
                    ok = join_any(left, right, ka, &mut ctx, &j.stage, &plan.pos_of);
                }
                if let Some(timeout) = ctx.abort {
                    let head = rules[ri].head.pred;
                    return Err(if timeout {
                        EvalError::Timeout {
                            pred: name(head),
                            count: total,
                            elapsed: start.elapsed(),
                            limit: limits.timeout,
                        }
                    } else {
                        EvalError::TooManyFacts {
                            pred: name(head),
                            count: total + ctx.emitted,
                            limit: limits.max_facts,
                        }
                    });
                }
            }
            for (i, buf) in bufs.iter_mut().enumerate() {
                if !buf.is_empty() {
                    inter_vars[i].insert(IxRel::W(relation(std::mem::take(buf))));
                }
            }
            for &p in &stratum_preds {
                dyn_vars[by_pred[&p].0].insert(sinks[p].take());
            }
        }
        // Complete tables of this stratum (the indexes are no longer needed).
        drop((it, dyn_vars, static_vars, inter_vars, unit));
        for &p in &stratum_preds {
            let base = seeds[p].take();
            let spec = &specs[by_pred[&p].0];
            let batches = log.remove(&p).unwrap_or_default();
            tables[p] = Some(stratum_table(arity[p], spec, batches, base, &mut row_buf));
            sinks[p] = Sink::default();
        }
        projections.retain(|spec, _| c.last_read[spec.pred].is_some_and(|l| l > s));
    }
    let tables: Vec<Table> = tables
        .into_iter()
        .enumerate()
        .map(|(i, t)| t.unwrap_or_else(|| base_table(arity[i], seeds[i].as_ref())))
        .collect();
    let all: usize = tables.iter().map(|t| t.len()).sum();
    let stats = EvalStats {
        base_facts,
        derived_facts: all - base_facts,
        rounds: round as usize,
        strata: c.strata_run,
        rules: rules.len(),
        elapsed: start.elapsed(),
    };
    Ok(Model {
        pred_ids: c.pred_ids.clone(),
        preds: c.preds.clone(),
        tables,
        interner,
        origins,
        lines,
        prefixes: prefixes.clone(),
        rules: c.rules.clone(),
        rules_by_head: c.rules_by_head.clone(),
        stats,
        indexes: RwLock::new(HashMap::new()),
    })
}

// ---------------------------------------------------------------------------------------
// Model queries

/// Candidate rows of a lookup.
pub(crate) enum Cands {
    Range(std::ops::Range<usize>),
    List(LazyIndex, Row),
}

impl Cands {
    pub fn len(&self) -> usize {
        match self {
            Cands::Range(r) => r.len(),
            Cands::List(m, k) => m.get(k).map_or(0, |v| v.len()),
        }
    }
    pub fn for_each(&self, mut f: impl FnMut(usize) -> bool) {
        match self {
            Cands::Range(r) => {
                for i in r.clone() {
                    if !f(i) {
                        return;
                    }
                }
            }
            Cands::List(m, k) => {
                for &i in m.get(k).map(|v| v.as_slice()).unwrap_or(&[]) {
                    if !f(i as usize) {
                        return;
                    }
                }
            }
        }
    }
}

impl Model {
    pub(crate) fn pred_id(&self, pred: &Pred) -> Option<usize> {
        self.pred_ids.get(pred).copied()
    }

    pub(crate) fn row_of(&self, args: &[Term]) -> Option<Row> {
        let ids: Option<Vec<u32>> = args.iter().map(|t| self.interner.get(t)).collect();
        ids.map(|ids| Row::from_slice(&ids))
    }

    pub(crate) fn terms(&self, row: &Row) -> Vec<Term> {
        row.as_slice()
            .iter()
            .map(|&i| self.interner.term(i).clone())
            .collect()
    }

    /// Rows of `pred` whose positions in `mask` equal `key` (in position order).
    pub(crate) fn candidates(&self, pred: usize, mask: u64, key: &[u32]) -> Cands {
        let t = &self.tables[pred];
        if mask == 0 || t.arity >= 64 {
            return Cands::Range(0..t.len());
        }
        let k = key.len();
        if mask == (1u64 << k) - 1 {
            return Cands::Range(t.prefix(key));
        }
        let existing = self.indexes.read().unwrap().get(&(pred, mask)).cloned();
        let index = match existing {
            Some(i) => i,
            None => {
                let positions: Vec<usize> = (0..t.arity).filter(|p| mask & (1 << p) != 0).collect();
                let mut m: FxMap<Row, Vec<u32>> = FxMap::default();
                for i in 0..t.len() {
                    m.entry(Row::build(positions.len(), |j| t.get(i, positions[j])))
                        .or_default()
                        .push(i as u32);
                }
                let m = Arc::new(m);
                self.indexes
                    .write()
                    .unwrap()
                    .insert((pred, mask), m.clone());
                m
            }
        };
        Cands::List(index, Row::from_slice(key))
    }

    /// All facts of `pred` (base and derived), in a stable order.
    pub fn facts(&self, pred: &Pred) -> Vec<Vec<Term>> {
        match self.pred_id(pred) {
            Some(p) => {
                let t = &self.tables[p];
                (0..t.len()).map(|i| self.terms(&t.row(i))).collect()
            }
            None => Vec::new(),
        }
    }

    pub fn count(&self, pred: &Pred) -> usize {
        self.pred_id(pred).map_or(0, |p| self.tables[p].len())
    }

    pub fn contains(&self, pred: &Pred, args: &[Term]) -> bool {
        self.height(pred, args).is_some()
    }

    /// The round in which the fact was first derived (0 for base facts), or `None` if it
    /// is not in the model. Premises of a proof have strictly smaller heights.
    pub fn height(&self, pred: &Pred, args: &[Term]) -> Option<usize> {
        let p = self.pred_id(pred)?;
        let row = self.row_of(args)?;
        let t = &self.tables[p];
        if row.len() != t.arity {
            return None;
        }
        t.find(&row).map(|i| t.heights[i] as usize)
    }

    /// The origin of a base fact.
    pub fn origin(&self, pred: &Pred, args: &[Term]) -> Option<Origin> {
        let p = self.pred_id(pred)?;
        let t = &self.tables[p];
        let i = t.find(&self.row_of(args)?)?;
        let o = self.origins.get(t.origins[i] as usize)?;
        Some(self.with_line(o, pred, args))
    }

    /// `o` with its line found by the database's [`LineResolver`] if it has none.
    pub(crate) fn with_line(&self, o: &Origin, pred: &Pred, args: &[Term]) -> Origin {
        match (&o.line, &self.lines) {
            (None, Some(f)) => Origin {
                file: o.file.clone(),
                line: f(&o.file, pred, args),
            },
            _ => o.clone(),
        }
    }

    /// Derived facts of IRI predicates that were not base facts, as triples.
    pub fn derived_triples(&self) -> impl Iterator<Item = (Term, Arc<str>, Term)> + '_ {
        self.preds.iter().enumerate().flat_map(move |(p, pred)| {
            let iri = match pred {
                Pred::Iri(i) if self.tables[p].arity == 2 => Some(i.clone()),
                _ => None,
            };
            let t = &self.tables[p];
            iri.into_iter().flat_map(move |iri| {
                (0..t.len())
                    .filter(|&i| t.origins[i] == NO_ORIGIN)
                    .map(move |i| {
                        (
                            self.interner.term(t.get(i, 0)).clone(),
                            iri.clone(),
                            self.interner.term(t.get(i, 1)).clone(),
                        )
                    })
            })
        })
    }

    /// Predicates of the model (those of the rules and of the data).
    pub fn predicates(&self) -> impl Iterator<Item = &Pred> {
        self.preds.iter()
    }

    pub fn stats(&self) -> EvalStats {
        self.stats.clone()
    }

    /// The prefixes used to print facts (the program's).
    pub fn prefixes(&self) -> &Prefixes {
        &self.prefixes
    }

    /// Lets the caller add prefixes (e.g. the mission's `m:`) for printing proofs.
    pub fn prefixes_mut(&mut self) -> &mut Prefixes {
        &mut self.prefixes
    }
}
