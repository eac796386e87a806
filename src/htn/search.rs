//! SHOP-style total-order decomposition with backtracking over methods and bindings.
//!
//! The top-level task `assembly-plan` takes the next not-done, conflict-free step of the
//! mission order (every step it comes after is done) and decomposes the step's motions and
//! its finishing task depth-first. A decomposed step is committed (no backtracking into
//! earlier steps); a step that cannot be decomposed is skipped for now, and the next ready
//! step is tried; when no ready step can be decomposed there is no plan, and the error
//! carries the deepest failure (most primitives planned in the step, then deepest stack).
//!
//! The search runs on interned symbols (`intern`): the domain is compiled once per call
//! (conditions with `u32` predicate names, constants and variables), bindings are dense
//! arrays indexed by variable, and the state is a set of `u32` keys whose order is the
//! string order of the atoms, so candidates are enumerated in the same order as over
//! string atoms. Strings are built only for what the plan outputs (each committed step's
//! primitives) and for the failures the error reports.
//!
//! The state is changed in place with an undo trail, so backtracking costs only what it
//! undoes.

use std::collections::BTreeMap;
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use litemap::LiteMap;
use nalgebra::Isometry3;

use super::domain::{Domain, Motion, TaskProblem};
use super::error::{Failure, HtnError, HtnLimits, LimitKind, MethodFailure};
use super::intern::{FxHashMap, Key, KeyBuf, NONE, Symbols};
use super::plan::{Formulas, Lifted, PlannedPrimitive, SkillUse, Task, TaskPlan};
use super::state::IState;
use crate::logic::{Arg, Atom, Cnf, Literal, Name};

/// The variable that a motion binds to a set of attachments.
pub const ATTACHMENT_VAR: &str = "attachment";

/// Bindings: the value of each variable (by id), [`NONE`] if unbound.
type Binds = Rc<[u32]>;

#[derive(Clone, Copy)]
enum CArg {
    Var(u32),
    Const(u32),
}

/// A compiled literal.
struct CLit<'a> {
    negated: bool,
    name: u32,
    /// The predicate's name, for output.
    text: &'a str,
    args: Vec<CArg>,
}

impl CLit<'_> {
    fn mentions(&self, var: u32) -> bool {
        self.args
            .iter()
            .any(|a| matches!(a, CArg::Var(v) if *v == var))
    }
}

struct CClause<'a> {
    lits: Vec<CLit<'a>>,
    /// A literal mentions `?attachment`.
    att: bool,
}

struct CCnf<'a> {
    clauses: Vec<CClause<'a>>,
    att: bool,
}

#[derive(Clone, Copy)]
enum Target<'a> {
    Op(u32),
    Task(u32),
    Unknown(&'a str),
}

struct COp<'a> {
    name: &'a str,
    skill: &'a str,
    pre: CCnf<'a>,
    post: CCnf<'a>,
    add: Vec<CLit<'a>>,
    del: Vec<CLit<'a>>,
    /// The variables it mentions, sorted by name.
    vars: Vec<(&'a str, u32)>,
    mentions_target: bool,
    computes: &'a [String],
    /// Its formulas over `vars`, shared by the primitives it plans.
    lifted: Arc<Lifted>,
}

struct CSub<'a> {
    target: Target<'a>,
    name: &'a str,
    bind: Vec<(u32, CArg)>,
}

struct CMethod<'a> {
    name: &'a str,
    pre: CCnf<'a>,
    post: CCnf<'a>,
    subtasks: Vec<CSub<'a>>,
}

struct CTask<'a> {
    name: &'a str,
    is_skill: bool,
    methods: Vec<CMethod<'a>>,
}

/// Variable names numbered from 0 (no order needed).
struct Vars<'a> {
    t: Symbols<'a>,
    /// Ids sorted by name.
    by_name: Vec<u32>,
    att: u32,
    part: u32,
    target: u32,
    arm: u32,
    step: u32,
    feature: u32,
}

/// The domain and the problem's symbols, compiled for one search.
struct Compiled<'a> {
    syms: Symbols<'a>,
    vars: Vars<'a>,
    ops: Vec<COp<'a>>,
    tasks: Vec<CTask<'a>>,
    op_index: FxHashMap<&'a str, u32>,
    task_index: FxHashMap<&'a str, u32>,
}

fn lits_of(cnf: &Cnf) -> impl Iterator<Item = &Literal> {
    cnf.0.iter().flat_map(|c| c.0.iter())
}

impl<'a> Compiled<'a> {
    /// The compiled domain, and the problem's initial state.
    fn new(domain: &'a Domain, problem: &'a TaskProblem) -> (Compiled<'a>, Vec<Key>) {
        // every string the search can meet: the state's, the goal's, the motions' and the
        // domain's constants, numbered as met, then renumbered in string order
        let mut all = Symbols::growing();
        let mut vars = Symbols::growing();
        for v in [ATTACHMENT_VAR, "part", "target", "arm", "step", "feature"] {
            vars.intern(v);
        }
        // the atoms come sorted: a predicate's atoms one after another
        let mut last: Option<(&str, u32)> = None;
        let initial: Vec<Key> = problem
            .initial
            .0
            .iter()
            .map(|a| {
                let mut k = KeyBuf::new(a.args.len() + 1);
                let s = k.slice_mut();
                s[0] = match last {
                    Some((name, id)) if name == a.name => id,
                    _ => {
                        let id = all.intern(&a.name);
                        last = Some((&a.name, id));
                        id
                    }
                };
                for (x, v) in s[1..].iter_mut().zip(&a.args) {
                    *x = all.intern(v);
                }
                Key::new(k.slice())
            })
            .collect();
        for a in &problem.goal {
            all.intern(&a.name);
            for v in &a.args {
                all.intern(v);
            }
        }
        for st in &problem.steps {
            for m in st.motions.iter().chain(st.finish.iter()) {
                for (k, v) in &m.bindings {
                    vars.intern(k);
                    all.intern(v);
                }
                for a in &m.attachments {
                    all.intern(a);
                }
            }
        }
        fn lit<'a>(l: &'a Literal, all: &mut Symbols<'a>, vars: &mut Symbols<'a>) {
            all.intern(&l.name);
            for a in &l.args {
                match a {
                    Arg::Const(c) => all.intern(c),
                    Arg::Var(v) => vars.intern(v),
                };
            }
        }
        for op in domain.operators.values() {
            for l in lits_of(&op.pre)
                .chain(lits_of(&op.post))
                .chain(&op.add)
                .chain(&op.del)
            {
                lit(l, &mut all, &mut vars);
            }
        }
        for t in domain.tasks.values() {
            for m in &t.methods {
                for l in lits_of(&m.pre).chain(lits_of(&m.post)) {
                    lit(l, &mut all, &mut vars);
                }
                for st in &m.subtasks {
                    for (p, a) in &st.bind {
                        vars.intern(p);
                        match a {
                            Arg::Const(c) => all.intern(c),
                            Arg::Var(v) => vars.intern(v),
                        };
                    }
                }
            }
        }
        let (syms, rank) = all.into_sorted();
        let initial: Vec<Key> = initial.iter().map(|k| k.renumbered(&rank)).collect();
        let mut by_name: Vec<u32> = (0..vars.len() as u32).collect();
        by_name.sort_by_key(|&i| vars.name(i));
        let id = |v: &str| vars.id(v).unwrap_or(NONE);
        let vars = Vars {
            att: id(ATTACHMENT_VAR),
            part: id("part"),
            target: id("target"),
            arm: id("arm"),
            step: id("step"),
            feature: id("feature"),
            by_name,
            t: vars,
        };
        let op_index = key_index(domain.operators.keys());
        let task_index = key_index(domain.tasks.keys());
        let mut c = Compiled {
            syms,
            vars,
            ops: Vec::new(),
            tasks: Vec::new(),
            op_index,
            task_index,
        };
        c.ops = domain
            .operators
            .values()
            .map(|op| {
                let mut names: Vec<&'a str> = lits_of(&op.pre)
                    .chain(lits_of(&op.post))
                    .chain(&op.add)
                    .chain(&op.del)
                    .flat_map(|l| l.vars())
                    .collect();
                names.sort_unstable();
                names.dedup();
                let lifted = Arc::new(Lifted::new(
                    op.pre.clone(),
                    op.post.clone(),
                    op.add.clone(),
                    op.del.clone(),
                    names.iter().map(|v| Name::from(*v)).collect(),
                    ATTACHMENT_VAR,
                ));
                COp {
                    name: &op.name,
                    skill: &op.skill,
                    lifted,
                    pre: c.cnf(&op.pre),
                    post: c.cnf(&op.post),
                    add: op.add.iter().map(|l| c.lit(l)).collect(),
                    del: op.del.iter().map(|l| c.lit(l)).collect(),
                    mentions_target: names.contains(&"target"),
                    computes: &op.computes,
                    vars: names.iter().map(|v| (*v, c.var(v))).collect(),
                }
            })
            .collect();
        c.tasks = domain
            .tasks
            .values()
            .map(|t| CTask {
                name: &t.name,
                is_skill: t.is_skill,
                methods: t
                    .methods
                    .iter()
                    .map(|m| CMethod {
                        name: &m.name,
                        pre: c.cnf(&m.pre),
                        post: c.cnf(&m.post),
                        subtasks: m
                            .subtasks
                            .iter()
                            .map(|st| CSub {
                                target: c.target(&st.name),
                                name: &st.name,
                                bind: st.bind.iter().map(|(p, a)| (c.var(p), c.arg(a))).collect(),
                            })
                            .collect(),
                    })
                    .collect(),
            })
            .collect();
        (c, initial)
    }

    fn var(&self, v: &str) -> u32 {
        self.vars.t.id(v).unwrap_or(NONE)
    }

    fn arg(&self, a: &Arg) -> CArg {
        match a {
            Arg::Var(v) => CArg::Var(self.var(v)),
            Arg::Const(c) => CArg::Const(self.syms.id(c).unwrap_or(NONE)),
        }
    }

    fn lit(&self, l: &'a Literal) -> CLit<'a> {
        CLit {
            negated: l.negated,
            name: self.syms.id(&l.name).unwrap_or(NONE),
            text: &l.name,
            args: l.args.iter().map(|a| self.arg(a)).collect(),
        }
    }

    fn cnf(&self, cnf: &'a Cnf) -> CCnf<'a> {
        let clauses: Vec<CClause<'a>> = cnf
            .0
            .iter()
            .map(|c| {
                let lits: Vec<CLit<'a>> = c.0.iter().map(|l| self.lit(l)).collect();
                CClause {
                    att: lits.iter().any(|l| l.mentions(self.vars.att)),
                    lits,
                }
            })
            .collect();
        CCnf {
            att: clauses.iter().any(|c| c.att),
            clauses,
        }
    }

    /// An operator first, else a compound task, as the name is looked up.
    fn target(&self, name: &'a str) -> Target<'a> {
        if let Some(&i) = self.op_index.get(name) {
            Target::Op(i)
        } else if let Some(&i) = self.task_index.get(name) {
            Target::Task(i)
        } else {
            Target::Unknown(name)
        }
    }

    fn key_of(&self, a: &Atom) -> Option<Key> {
        let mut k = KeyBuf::new(a.args.len() + 1);
        let s = k.slice_mut();
        s[0] = self.syms.id(&a.name)?;
        for (x, v) in s[1..].iter_mut().zip(&a.args) {
            *x = self.syms.id(v)?;
        }
        Some(Key::new(k.slice()))
    }

    /// The value of `a` under `b`, `?attachment` being `att` when that is not [`NONE`].
    #[inline]
    fn val(&self, a: CArg, b: &[u32], att: u32) -> u32 {
        match a {
            CArg::Const(c) => c,
            CArg::Var(v) if v == self.vars.att && att != NONE => att,
            CArg::Var(v) => b.get(v as usize).copied().unwrap_or(NONE),
        }
    }

    /// The ground key of `l` under `b` into `buf`; `false` if a variable is unbound.
    /// (Every name and constant of the domain is a symbol: [`Compiled::new`] numbers
    /// them all.)
    #[inline]
    fn ground(&self, l: &CLit, b: &[u32], att: u32, buf: &mut KeyBuf) -> bool {
        let s = buf.slice_mut();
        s[0] = l.name;
        for (x, a) in s[1..].iter_mut().zip(&l.args) {
            let v = self.val(*a, b, att);
            if v == NONE {
                return false;
            }
            *x = v;
        }
        true
    }

    /// Whether `l` holds under `b` (negation as absence); `None` if not ground.
    #[inline]
    fn holds(&self, state: &IState, l: &CLit, b: &[u32], att: u32) -> Option<bool> {
        let mut buf = KeyBuf::new(l.args.len() + 1);
        if !self.ground(l, b, att, &mut buf) {
            return None;
        }
        Some(state.contains(buf.slice()) != l.negated)
    }

    /// The literal as far as `b` grounds it: `!name(c, ?v)`.
    fn lit_text(&self, l: &CLit, b: &[u32], att: u32) -> String {
        let mut s = String::new();
        if l.negated {
            s.push('!');
        }
        s.push_str(l.text);
        s.push('(');
        for (i, a) in l.args.iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            match self.val(*a, b, att) {
                NONE => {
                    s.push('?');
                    if let CArg::Var(v) = a {
                        s.push_str(self.vars.t.name(*v));
                    }
                }
                c => s.push_str(self.syms.name(c)),
            }
        }
        s.push(')');
        s
    }

    fn clause_text(&self, g: &Goal, b: &[u32]) -> String {
        g.clause
            .lits
            .iter()
            .map(|l| self.lit_text(l, b, g.att))
            .collect::<Vec<_>>()
            .join(" | ")
    }

    /// The clauses to satisfy for `cnf` under `b`: each clause that mentions
    /// `?attachment` (unbound) once per attachment of the set (none for an empty set).
    fn goals<'c>(&self, cnf: &'c CCnf<'a>, b: &[u32], atts: &[u32]) -> Vec<Goal<'c, 'a>> {
        let multi = cnf.att && self.val(CArg::Var(self.vars.att), b, NONE) == NONE;
        let mut out = Vec::with_capacity(cnf.clauses.len());
        for c in &cnf.clauses {
            if multi && c.att {
                out.extend(atts.iter().map(|&a| Goal { clause: c, att: a }));
            } else {
                out.push(Goal {
                    clause: c,
                    att: NONE,
                });
            }
        }
        out
    }

    /// Effects as ground keys (a literal over `?attachment` once per attachment); `None`
    /// if one is not ground.
    fn effects(&self, lits: &[CLit], b: &[u32], atts: &[u32]) -> Option<Vec<Key>> {
        let mut out = Vec::with_capacity(lits.len());
        let multi = self.val(CArg::Var(self.vars.att), b, NONE) == NONE;
        for l in lits {
            let mut buf = KeyBuf::new(l.args.len() + 1);
            let mut one = |att: u32, out: &mut Vec<Key>| {
                if self.ground(l, b, att, &mut buf) {
                    out.push(Key::new(buf.slice()));
                    true
                } else {
                    false
                }
            };
            if multi && l.mentions(self.vars.att) {
                for &a in atts {
                    if !one(a, &mut out) {
                        return None;
                    }
                }
            } else if !one(NONE, &mut out) {
                return None;
            }
        }
        Some(out)
    }

    /// `(literal, attachment)` of each effect as [`Compiled::effects`] expands them.
    fn effect_instances<'l>(
        &self,
        lits: &'l [CLit<'a>],
        b: &[u32],
        atts: &'l [u32],
    ) -> Vec<(&'l CLit<'a>, u32)> {
        let multi = self.val(CArg::Var(self.vars.att), b, NONE) == NONE;
        let mut out = Vec::new();
        for l in lits {
            if multi && l.mentions(self.vars.att) {
                out.extend(atts.iter().map(|&a| (l, a)));
            } else {
                out.push((l, NONE));
            }
        }
        out
    }

    /// The first clause of `goals` that no ground literal makes true, as text.
    fn false_clause(&self, state: &IState, goals: &[Goal], b: &[u32]) -> Option<String> {
        goals
            .iter()
            .find(|g| {
                !g.clause
                    .lits
                    .iter()
                    .any(|l| self.holds(state, l, b, g.att) == Some(true))
            })
            .map(|g| self.clause_text(g, b))
    }

    fn is_ground(&self, goals: &[Goal], b: &[u32]) -> bool {
        goals.iter().all(|g| {
            g.clause
                .lits
                .iter()
                .all(|l| l.args.iter().all(|a| self.val(*a, b, g.att) != NONE))
        })
    }

    fn first_unbound<'l>(
        &self,
        lits: impl IntoIterator<Item = (&'l CLit<'l>, u32)>,
        b: &[u32],
    ) -> Option<String> {
        lits.into_iter()
            .find(|(l, att)| l.args.iter().any(|a| self.val(*a, b, *att) == NONE))
            .map(|(l, att)| self.lit_text(l, b, att))
    }

    fn binds_of(&self, m: &Motion) -> Binds {
        let mut b = vec![NONE; self.vars.t.len()];
        for (k, v) in &m.bindings {
            if let (Some(k), Some(v)) = (self.vars.t.id(k), self.syms.id(v)) {
                b[k as usize] = v;
            }
        }
        b.into()
    }

    fn bound(&self, b: &[u32], var: u32) -> Option<&'a str> {
        match b.get(var as usize) {
            Some(&v) if v != NONE => Some(self.syms.name(v)),
            _ => None,
        }
    }

    /// `name(part=pX, target=pY, arm=left, attachment=a1+a2, other=...)`.
    fn task_label(&self, name: &str, env: &Env) -> String {
        let b = &env.b[..];
        let v = &self.vars;
        let mut parts: Vec<String> = [("part", v.part), ("target", v.target), ("arm", v.arm)]
            .iter()
            .filter_map(|(k, id)| self.bound(b, *id).map(|x| format!("{k}={x}")))
            .collect();
        if let Some(a) = self.bound(b, v.att) {
            parts.push(format!("attachment={a}"));
        } else if !env.m.atts.is_empty() {
            parts.push(format!("attachment={}", env.m.att_text));
        }
        for &id in &v.by_name {
            let k = v.t.name(id);
            if let Some(x) = self.bound(b, id)
                && ![
                    "part",
                    "target",
                    "arm",
                    ATTACHMENT_VAR,
                    "step",
                    "motion",
                    "station",
                    "feature",
                ]
                .contains(&k)
            {
                parts.push(format!("{k}={x}"));
            }
        }
        format!("{name}({})", parts.join(", "))
    }
}

/// One clause to satisfy, `?attachment` standing for `att` (unless [`NONE`]).
#[derive(Clone, Copy)]
struct Goal<'c, 'a> {
    clause: &'c CClause<'a>,
    att: u32,
}

/// Every extension of `b` under which the goals from `i` on hold in `state`; free
/// variables are bound from the state's atoms through positive literals. On failure,
/// `worst` gets the goal reached deepest with its bindings.
#[allow(clippy::too_many_arguments)]
fn satisfy(
    c: &Compiled,
    state: &IState,
    goals: &[Goal],
    i: usize,
    b: &[u32],
    out: &mut Vec<Binds>,
    worst: &mut Option<(usize, Binds)>,
) {
    if i == goals.len() {
        if !out.iter().any(|o| o[..] == *b) {
            out.push(b.into());
        }
        return;
    }
    // a literal that holds under `b` satisfies the clause; free variables are bound from
    // the state's atoms through the clause's positive literals
    let g = goals[i];
    let mut open = false;
    for l in &g.clause.lits {
        match c.holds(state, l, b, g.att) {
            Some(true) => return satisfy(c, state, goals, i + 1, b, out, worst),
            Some(false) => {}
            None => open = true,
        }
    }
    let before = out.len();
    if open {
        for l in g.clause.lits.iter().filter(|l| !l.negated) {
            let mut res = KeyBuf::new(l.args.len() + 1);
            let r = res.slice_mut();
            r[0] = l.name;
            let mut all = true;
            for (x, a) in r[1..].iter_mut().zip(&l.args) {
                *x = c.val(*a, b, g.att);
                all &= *x != NONE;
            }
            if all {
                continue;
            }
            // scan only the atoms that share the literal's leading ground arguments
            let r = res.slice();
            let k = 1 + r[1..].iter().take_while(|&&x| x != NONE).count();
            state.scan(&r[..k], r.len(), |a| {
                if let Some(bb) = unify(l, r, a, b) {
                    satisfy(c, state, goals, i + 1, &bb, out, worst);
                }
            });
        }
    }
    if out.len() == before && worst.as_ref().is_none_or(|(w, _)| i >= *w) {
        *worst = Some((i, b.into()));
    }
}

/// Extends `b` so that `l` (whose key resolves to `resolved` under `b`, [`NONE`] where
/// unbound) matches the atom `a`.
fn unify(l: &CLit, resolved: &[u32], a: &[u32], b: &[u32]) -> Option<Vec<u32>> {
    if a.len() != resolved.len() {
        return None;
    }
    // check everything before allocating the extended bindings
    let mut fresh: [(u32, u32); 8] = [(NONE, NONE); 8];
    let mut more: Vec<(u32, u32)> = Vec::new();
    let mut n = 0;
    for ((x, &r), &v) in l.args.iter().zip(&resolved[1..]).zip(&a[1..]) {
        if r != NONE {
            if r != v {
                return None;
            }
            continue;
        }
        let CArg::Var(name) = *x else { return None };
        match fresh[..n]
            .iter()
            .chain(more.iter())
            .find(|(f, _)| *f == name)
        {
            Some((_, prev)) if *prev != v => return None,
            Some(_) => {}
            None if n < fresh.len() => {
                fresh[n] = (name, v);
                n += 1;
            }
            None => more.push((name, v)),
        }
    }
    let mut bb = b.to_vec();
    for &(f, v) in fresh[..n].iter().chain(more.iter()) {
        bb[f as usize] = v;
    }
    Some(bb)
}

/// A motion's attachments and poses, shared by every task of its decomposition.
struct MotionCtx<'a> {
    atts: Vec<u32>,
    att_text: String,
    /// `(name, variable, pose)` in name order.
    poses: Vec<(&'a str, u32, Isometry3<f64>)>,
    approach: Option<&'static str>,
}

#[derive(Clone)]
struct Env<'a> {
    b: Binds,
    m: Rc<MotionCtx<'a>>,
}

struct Use<'a> {
    skill: &'a str,
    method: &'a str,
    id: usize,
}

enum Item<'c, 'a> {
    Task {
        target: Target<'a>,
        /// The name the task was called by.
        name: &'a str,
        env: Env<'a>,
        parent: Option<Rc<Use<'a>>>,
    },
    Post {
        method: &'c CMethod<'a>,
        task: &'a str,
        env: Env<'a>,
    },
}

/// A primitive applied in the current step, made into a [`PlannedPrimitive`] when the
/// step is committed.
struct Pending<'c, 'a> {
    op: &'c COp<'a>,
    b: Binds,
    env: Env<'a>,
    skill: &'a str,
}

/// A method's or operator's failure, made into a [`MethodFailure`] only if the search
/// reports it.
enum Fail<'c, 'a> {
    Pre {
        method: &'a str,
        goals: Vec<Goal<'c, 'a>>,
        worst: Option<(usize, Binds)>,
    },
    Done(MethodFailure),
}

enum Stop {
    Limit(LimitKind),
}

enum Change {
    Added(Key),
    Removed(Key),
}

struct Search<'c, 'a> {
    c: &'c Compiled<'a>,
    limits: &'c HtnLimits,
    start: Instant,
    expansions: u64,
    state: IState,
    trail: Vec<Change>,
    out: Vec<(Pending<'c, 'a>, Rc<Use<'a>>)>,
    next_use: usize,
    step: usize,
    best: Option<(usize, usize, Failure)>,
}

impl<'c, 'a> Search<'c, 'a> {
    fn record(&mut self, depth: usize, task: &str, env: &Env<'a>, fails: Vec<Fail<'c, 'a>>) {
        let progress = self.out.len();
        if self
            .best
            .as_ref()
            .is_none_or(|(p, d, _)| (progress, depth) > (*p, *d))
        {
            let c = self.c;
            let methods = fails
                .into_iter()
                .map(|f| match f {
                    Fail::Done(m) => m,
                    Fail::Pre {
                        method,
                        goals,
                        worst,
                    } => MethodFailure {
                        method: method.to_string(),
                        reason: "precondition".into(),
                        clause: worst.and_then(|(i, b)| goals.get(i).map(|g| c.clause_text(g, &b))),
                    },
                })
                .collect();
            self.best = Some((
                progress,
                depth,
                Failure {
                    step: self.step,
                    task: c.task_label(task, env),
                    progress,
                    methods,
                },
            ));
        }
    }

    fn undo(&mut self, mark: usize) {
        while self.trail.len() > mark {
            match self.trail.pop() {
                Some(Change::Added(a)) => {
                    self.state.remove(&a);
                }
                Some(Change::Removed(a)) => {
                    self.state.insert(&a);
                }
                None => {}
            }
        }
    }

    fn solve(&mut self, stack: &mut Vec<Item<'c, 'a>>, depth: usize) -> Result<bool, Stop> {
        self.expansions += 1;
        if self.expansions > self.limits.max_expansions {
            return Err(Stop::Limit(LimitKind::Expansions));
        }
        if self.expansions.is_multiple_of(256) && self.start.elapsed() > self.limits.timeout {
            return Err(Stop::Limit(LimitKind::Time));
        }
        if depth > self.limits.max_depth {
            return Err(Stop::Limit(LimitKind::Depth));
        }
        let Some(item) = stack.pop() else {
            return Ok(true);
        };
        let c = self.c;
        let ok = match &item {
            Item::Post { method, task, env } => {
                let goals = c.goals(&method.post, &env.b, &env.m.atts);
                match c.false_clause(&self.state, &goals, &env.b) {
                    None => self.solve(stack, depth + 1)?,
                    Some(cl) => {
                        self.record(
                            depth,
                            task,
                            env,
                            vec![Fail::Done(MethodFailure {
                                method: method.name.to_string(),
                                reason: "postcondition".into(),
                                clause: Some(cl),
                            })],
                        );
                        false
                    }
                }
            }
            Item::Task {
                target,
                name,
                env,
                parent,
            } => match *target {
                Target::Op(i) => {
                    self.apply_operator(&c.ops[i as usize], env, parent, stack, depth)?
                }
                Target::Task(t) => {
                    let ct = &c.tasks[t as usize];
                    let mut fails = Vec::new();
                    let mut done = false;
                    'methods: for m in &ct.methods {
                        let goals = c.goals(&m.pre, &env.b, &env.m.atts);
                        let mut sols = Vec::new();
                        let mut worst = None;
                        satisfy(c, &self.state, &goals, 0, &env.b, &mut sols, &mut worst);
                        if sols.is_empty() {
                            fails.push(Fail::Pre {
                                method: m.name,
                                goals,
                                worst,
                            });
                            continue;
                        }
                        for b in sols {
                            self.expansions += 1;
                            let new_env = Env {
                                b,
                                m: env.m.clone(),
                            };
                            self.next_use += 1;
                            let u = Rc::new(Use {
                                skill: if ct.is_skill { ct.name } else { "" },
                                method: m.name,
                                id: self.next_use,
                            });
                            let len = stack.len();
                            if !m.post.clauses.is_empty() {
                                stack.push(Item::Post {
                                    method: m,
                                    task: name,
                                    env: new_env.clone(),
                                });
                            }
                            for st in m.subtasks.iter().rev() {
                                stack.push(Item::Task {
                                    target: st.target,
                                    name: st.name,
                                    env: rename(c, &new_env, st),
                                    parent: Some(u.clone()),
                                });
                            }
                            if self.solve(stack, depth + 1)? {
                                done = true;
                                break 'methods;
                            }
                            stack.truncate(len);
                            fails.push(Fail::Done(MethodFailure {
                                method: m.name.to_string(),
                                reason: "subtasks failed".into(),
                                clause: None,
                            }));
                        }
                    }
                    if !done {
                        self.record(depth, name, env, fails);
                    }
                    done
                }
                Target::Unknown(n) => {
                    self.record(depth, n, env, Vec::new());
                    false
                }
            },
        };
        if !ok {
            stack.push(item);
        }
        Ok(ok)
    }

    fn apply_operator(
        &mut self,
        op: &'c COp<'a>,
        env: &Env<'a>,
        parent: &Option<Rc<Use<'a>>>,
        stack: &mut Vec<Item<'c, 'a>>,
        depth: usize,
    ) -> Result<bool, Stop> {
        let c = self.c;
        let atts = &env.m.atts[..];
        let goals = c.goals(&op.pre, &env.b, atts);
        let mut sols = Vec::new();
        let mut worst = None;
        satisfy(c, &self.state, &goals, 0, &env.b, &mut sols, &mut worst);
        let mut fails = Vec::new();
        if sols.is_empty() {
            fails.push(Fail::Pre {
                method: op.name,
                goals,
                worst,
            });
        }
        for b in sols {
            let (Some(add), Some(del)) =
                (c.effects(&op.add, &b, atts), c.effects(&op.del, &b, atts))
            else {
                let mut lits = c.effect_instances(&op.add, &b, atts);
                lits.extend(c.effect_instances(&op.del, &b, atts));
                fails.push(Fail::Done(MethodFailure {
                    method: op.name.to_string(),
                    reason: "unbound variable in".into(),
                    clause: c.first_unbound(lits, &b),
                }));
                continue;
            };
            let gpre = c.goals(&op.pre, &b, atts);
            let gpost = c.goals(&op.post, &b, atts);
            if !c.is_ground(&gpre, &b) || !c.is_ground(&gpost, &b) {
                let lits = gpre
                    .iter()
                    .chain(gpost.iter())
                    .flat_map(|g| g.clause.lits.iter().map(move |l| (l, g.att)));
                fails.push(Fail::Done(MethodFailure {
                    method: op.name.to_string(),
                    reason: "unbound variable in".into(),
                    clause: c.first_unbound(lits, &b),
                }));
                continue;
            }
            let mark = self.trail.len();
            for a in del {
                if self.state.remove(&a) {
                    self.trail.push(Change::Removed(a));
                }
            }
            for a in add {
                if self.state.insert(&a) {
                    self.trail.push(Change::Added(a));
                }
            }
            if let Some(cl) = c.false_clause(&self.state, &gpost, &b) {
                self.undo(mark);
                fails.push(Fail::Done(MethodFailure {
                    method: op.name.to_string(),
                    reason: "postcondition".into(),
                    clause: Some(cl),
                }));
                continue;
            }
            let skill = match parent {
                Some(u) if !u.skill.is_empty() => u.skill,
                _ => op.skill,
            };
            let u = match parent {
                Some(u) if !u.skill.is_empty() => u.clone(),
                Some(u) => {
                    self.next_use += 1;
                    Rc::new(Use {
                        skill: op.skill,
                        method: u.method,
                        id: self.next_use,
                    })
                }
                None => {
                    self.next_use += 1;
                    Rc::new(Use {
                        skill: op.skill,
                        method: op.name,
                        id: self.next_use,
                    })
                }
            };
            self.out.push((
                Pending {
                    op,
                    b,
                    env: env.clone(),
                    skill,
                },
                u,
            ));
            if self.solve(stack, depth + 1)? {
                return Ok(true);
            }
            self.out.pop();
            self.undo(mark);
        }
        if !fails.is_empty() {
            self.record(depth, op.name, env, fails);
        }
        Ok(false)
    }
}

/// The output form of an applied primitive.
fn primitive(c: &Compiled, p: &Pending, step: usize) -> PlannedPrimitive {
    let (op, b, m) = (p.op, &p.b[..], &p.env.m);
    let atts = &m.atts[..];
    let mut params = crate::htn::Params::new();
    for &(v, id) in &op.vars {
        if let Some(x) = c.bound(b, id) {
            params.insert(Name::from(v), Name::from(x));
        } else if v == ATTACHMENT_VAR && !atts.is_empty() {
            params.insert(Name::from(v), Name::from(m.att_text.as_str()));
        }
    }
    if op.mentions_target
        && let Some(f) = c.bound(b, c.vars.feature)
    {
        params.insert("feature".into(), Name::from(f));
    }
    if op.mentions_target
        && c.bound(b, c.vars.target).is_some()
        && let Some(a) = m.approach
    {
        params.insert("approach".into(), Name::from(a));
    }
    if let Some(s) = c.bound(b, c.vars.step) {
        params.insert("step".into(), Name::from(s));
    }
    let poses = m
        .poses
        .iter()
        .filter(|(_, var, _)| op.vars.iter().any(|(_, id)| id == var) && c.bound(b, *var).is_some())
        .map(|(k, _, pose)| (Name::from(*k), *pose))
        .collect::<crate::htn::Poses>();
    let computes = op
        .computes
        .iter()
        .filter(|k| poses.contains_key(k.as_str()))
        .map(|k| Name::from(k.as_str()))
        .collect();
    let params = exact(params);
    let formulas = Formulas::lifted(
        op.lifted.clone(),
        op.vars
            .iter()
            .map(|&(_, id)| c.bound(b, id).map(Name::from))
            .collect(),
        atts.iter().map(|&a| Name::from(c.syms.name(a))),
        &params,
    );
    PlannedPrimitive {
        index: 0,
        step,
        skill: Name::from(p.skill),
        name: Name::from(op.name),
        arm: Name::from(c.bound(b, c.vars.arm).unwrap_or_default()),
        params,
        poses: exact(poses),
        formulas,
        computes,
    }
}

/// Room in `v` for `more` primitives. When it must grow, it grows to the length the
/// plan so far projects (its primitives per planned step times the steps to plan,
/// and a sixteenth more) instead of doubling, and by at least an eighth: at 10,000
/// parts a doubled vector had 13 MB to spare, and the copy made as it doubled was the
/// planner's heap peak.
fn reserve_projected<T>(v: &mut Vec<T>, more: usize, planned: usize, steps: usize) {
    let need = v.len() + more;
    if need <= v.capacity() {
        return;
    }
    let projected = need.saturating_mul(steps.max(planned)) / planned.max(1);
    let target = (projected + projected / 16).max(need + need / 8);
    v.reserve_exact(target - v.len());
}

/// `m` without spare capacity: a plan holds a few maps per primitive, and a map built
/// by inserts or collected through a filter has room for twice its entries (a tenth of
/// a large plan's heap).
fn exact<V>(m: LiteMap<Name, V>) -> LiteMap<Name, V> {
    let mut v = m.into_tuple_vec();
    v.shrink_to_fit();
    LiteMap::from_sorted_store_unchecked(v)
}

fn rename<'a>(c: &Compiled<'a>, env: &Env<'a>, st: &CSub) -> Env<'a> {
    if st.bind.is_empty() {
        return env.clone();
    }
    let mut b = env.b.to_vec();
    for &(param, arg) in &st.bind {
        // a parameter no one mentions is never read
        if let Some(x) = b.get_mut(param as usize) {
            *x = c.val(arg, &env.b, NONE);
        }
    }
    Env {
        b: b.into(),
        m: env.m.clone(),
    }
}

fn motion_ctx<'a>(c: &Compiled<'a>, m: &'a Motion) -> Rc<MotionCtx<'a>> {
    Rc::new(MotionCtx {
        atts: m
            .attachments
            .iter()
            .map(|a| c.syms.id(a).unwrap_or(NONE))
            .collect(),
        att_text: m.attachments.join("+"),
        poses: m
            .poses
            .iter()
            .map(|(k, (var, pose))| (k.as_str(), c.var(var), *pose))
            .collect(),
        approach: m.approach,
    })
}

/// Plans the problem's steps with the domain's methods: a task plan, no plan (with the
/// deepest failure), or a limit reached.
pub fn plan_tasks(
    problem: &TaskProblem,
    domain: &Domain,
    limits: &HtnLimits,
) -> Result<TaskPlan, HtnError> {
    let (tasks, primitives) = search(problem, domain, limits)?;
    Ok(TaskPlan {
        mission: problem.mission.clone(),
        tasks,
        primitives,
        initial: problem.initial.clone(),
        goal: problem.goal.clone(),
    })
}

/// [`plan_tasks`] consuming the problem: the plan takes the problem's initial state and
/// goal instead of copies of them (a replan's problem is made for one search).
pub fn plan_tasks_owned(
    problem: TaskProblem,
    domain: &Domain,
    limits: &HtnLimits,
) -> Result<TaskPlan, HtnError> {
    let (tasks, primitives) = search(&problem, domain, limits)?;
    Ok(TaskPlan {
        mission: problem.mission,
        tasks,
        primitives,
        initial: problem.initial,
        goal: problem.goal,
    })
}

/// The search of [`plan_tasks`]: the plan's tasks and primitives.
fn search(
    problem: &TaskProblem,
    domain: &Domain,
    limits: &HtnLimits,
) -> Result<(Vec<Task>, Vec<PlannedPrimitive>), HtnError> {
    let start = Instant::now();
    let limits = &limits.for_steps(problem.steps.len());
    let (c, initial) = Compiled::new(domain, problem);
    let state = IState::new(initial);
    let mut s = Search {
        c: &c,
        limits,
        start,
        expansions: 0,
        state,
        trail: Vec::new(),
        out: Vec::new(),
        next_use: 0,
        step: 0,
        best: None,
    };
    let n = problem.steps.len();
    let pos: BTreeMap<usize, usize> = problem
        .steps
        .iter()
        .enumerate()
        .map(|(i, st)| (st.index, i))
        .collect();
    let mut done: Vec<bool> = problem.steps.iter().map(|st| st.done).collect();
    let to_plan = done.iter().filter(|&&d| !d).count();
    let mut failed: Vec<Option<Failure>> = vec![None; n];
    // the indices of `failed` that are set
    let mut failed_at: Vec<usize> = Vec::new();
    let mut tasks: Vec<Task> = Vec::new();
    let mut primitives: Vec<PlannedPrimitive> = Vec::new();
    let mut first_open = 0;
    loop {
        while first_open < n && done[first_open] {
            first_open += 1;
        }
        if first_open == n {
            break;
        }
        let ready = (first_open..n).find(|&i| {
            !done[i]
                && failed[i].is_none()
                && problem.steps[i]
                    .after
                    .iter()
                    .all(|a| pos.get(a).is_some_and(|&j| done[j]))
        });
        let Some(i) = ready else {
            if let Some((i, f)) = failed
                .iter()
                .enumerate()
                .find_map(|(i, f)| f.clone().map(|f| (i, f)))
            {
                return Err(HtnError::NoPlan {
                    mission: problem.mission.clone(),
                    step: problem.steps[i].index,
                    label: problem.steps[i].label.clone(),
                    failure: Box::new(f),
                });
            }
            return Err(HtnError::Unreachable {
                mission: problem.mission.clone(),
                step: problem.steps[first_open].index,
            });
        };
        let step = &problem.steps[i];
        s.step = step.index;
        s.best = None;
        s.trail.clear();
        s.out.clear();
        let mut stack: Vec<Item> = Vec::new();
        for m in step.finish.iter().chain(step.motions.iter().rev()) {
            stack.push(Item::Task {
                target: c.target(&m.task),
                name: &m.task,
                env: Env {
                    b: c.binds_of(m),
                    m: motion_ctx(&c, m),
                },
                parent: None,
            });
        }
        match s.solve(&mut stack, 0) {
            Err(Stop::Limit(kind)) => {
                let limit = match kind {
                    LimitKind::Expansions => limits.max_expansions.to_string(),
                    LimitKind::Depth => limits.max_depth.to_string(),
                    LimitKind::Time => format!("{:.3} s", limits.timeout.as_secs_f64()),
                };
                return Err(HtnError::Limit {
                    kind,
                    limit,
                    step: step.index,
                });
            }
            Ok(false) => {
                let f = s.best.take().map(|(_, _, f)| f).unwrap_or(Failure {
                    step: step.index,
                    task: step.label.clone(),
                    progress: 0,
                    methods: Vec::new(),
                });
                failed[i] = Some(f);
                failed_at.push(i);
            }
            Ok(true) => {
                reserve_projected(&mut primitives, s.out.len(), tasks.len() + 1, to_plan);
                let mut skills: Vec<SkillUse> = Vec::new();
                let mut last_use = usize::MAX;
                for (pending, u) in s.out.drain(..) {
                    let mut p = primitive(&c, &pending, step.index);
                    p.index = primitives.len();
                    if u.id != last_use {
                        skills.push(SkillUse {
                            skill: if u.skill.is_empty() {
                                p.skill.to_string()
                            } else {
                                u.skill.to_string()
                            },
                            method: u.method.to_string(),
                            primitives: Vec::new(),
                        });
                        last_use = u.id;
                    }
                    if let Some(sk) = skills.last_mut() {
                        sk.primitives.push(p.index);
                    }
                    primitives.push(p);
                }
                tasks.push(Task {
                    step: step.index,
                    kind: step.kind.clone(),
                    label: step.label.clone(),
                    attachments: step.attachments.clone(),
                    skills,
                });
                done[i] = true;
                // the state changed: steps that failed may now decompose
                for j in failed_at.drain(..) {
                    failed[j] = None;
                }
            }
        }
    }
    let missing = problem
        .goal
        .iter()
        .find(|a| c.key_of(a).is_none_or(|k| !s.state.contains(k.as_slice())));
    if let Some(a) = missing {
        return Err(HtnError::NoPlan {
            mission: problem.mission.clone(),
            step: problem.steps.last().map(|s| s.index).unwrap_or(0),
            label: "goal".into(),
            failure: Box::new(Failure {
                step: problem.steps.last().map(|s| s.index).unwrap_or(0),
                task: "assembly-plan".into(),
                progress: primitives.len(),
                methods: vec![MethodFailure {
                    method: "assembly-plan".into(),
                    reason: "goal".into(),
                    clause: Some(a.to_string()),
                }],
            }),
        });
    }
    // up to a sixteenth of the projected length is spare (`reserve_projected`)
    primitives.shrink_to_fit();
    Ok((tasks, primitives))
}

/// Each name's position among `names` (a sorted map's keys), by name.
fn key_index<'a>(names: impl Iterator<Item = &'a String>) -> FxHashMap<&'a str, u32> {
    names
        .enumerate()
        .map(|(i, k)| (k.as_str(), i as u32))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::reserve_projected;

    /// The vector grows to the projected length (plus a sixteenth), not to double;
    /// a projection below what is needed still grows it by an eighth; room enough
    /// leaves it alone.
    #[test]
    fn the_primitive_vector_grows_to_its_projected_length() {
        let mut v: Vec<u8> = Vec::new();
        // 8 primitives for the first of 100 steps: room for about 800
        reserve_projected(&mut v, 8, 1, 100);
        assert!((800..=860).contains(&v.capacity()), "{}", v.capacity());
        v.resize(8, 0);
        let cap = v.capacity();
        reserve_projected(&mut v, 8, 2, 100);
        assert_eq!(v.capacity(), cap, "room enough: no growth");
        // the projection was low (steps grew longer): at least an eighth more
        v.resize(cap, 0);
        reserve_projected(&mut v, 1, 100, 100);
        assert!(v.capacity() >= cap + 1 + (cap + 1) / 8);
        assert!(v.capacity() < 2 * cap, "not doubled: {}", v.capacity());
    }
}
