//! Why a fact does *not* hold: for each rule whose head unifies with it, the first
//! premise (in rule-body order) that fails, with the bindings at that point, and,
//! for a premise that rules could derive, why that does not hold either (to a depth
//! limit). A negated premise that fails because its fact holds says so, with that
//! fact's proof.
//!
//! The body is tried in its written order, each comparison, assignment or negation as
//! soon as its variables are bound (a filter written before the atoms that bind it
//! waits for them). Every way to match the positive atoms is tried; the failure shown
//! is the one that got furthest into the body (the first such). The search of one rule
//! is bounded ([`WHY_NOT_STEPS`]); past it the attempt says so.

use serde_json::{Map, Value, json};
use std::fmt;

use super::eval::{Model, XArg, XAtom, XExpr, XLit, XRule, compare, eval_expr};
use super::term::{CmpOp, Interner, Pred, Term, format_fact};
use super::{Proof, RuleRef};

/// Matches tried for one rule before the attempt gives up.
pub const WHY_NOT_STEPS: usize = 200_000;

/// Why a fact (or, below the root, a premise pattern) does not hold.
#[derive(Debug, Clone, PartialEq)]
pub struct WhyNot {
    /// The fact as printed (`?x` for a variable of a premise pattern).
    pub fact: String,
    /// One attempt per rule whose head unifies with the fact, in program order.
    pub attempts: Vec<Attempt>,
    /// Said when there is no attempt, or when the explanation stops here (depth limit,
    /// a premise already being explained above).
    pub note: Option<String>,
}

/// One rule that could derive the fact, and where it failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Attempt {
    pub rule: RuleRef,
    /// The variables bound when the failing premise was reached: (`?a`, `m:a1`).
    pub bindings: Vec<(String, String)>,
    /// The premises that held before it, instantiated.
    pub held: Vec<String>,
    pub failed: Option<FailedPremise>,
}

/// The premise at which an attempt stopped.
#[derive(Debug, Clone, PartialEq)]
pub struct FailedPremise {
    /// 1-based position in the rule body as written.
    pub index: usize,
    /// The premise instantiated with the bindings (unbound variables as `?x`).
    pub premise: String,
    /// `no-matching-fact`, `negated-fact-holds`, `check-false`, `search-limit`.
    pub reason: &'static str,
    /// For `negated-fact-holds`: the proof of the fact that holds.
    pub holds: Option<Proof>,
    /// For a positive premise that rules could derive: why it does not hold.
    pub why_not: Option<Box<WhyNot>>,
}

/// A query argument: a known term id, or a variable (shown by name).
#[derive(Debug, Clone)]
enum QArg {
    Id(u32),
    Var(String),
}

struct Ctx<'m> {
    model: &'m Model,
    /// The model's terms plus those the query and the arithmetic make.
    interner: Interner,
    max_depth: usize,
    /// Premise patterns being explained (to stop on recursion).
    path: Vec<(usize, Vec<Option<u32>>)>,
}

/// Where one search got furthest.
#[derive(Clone)]
struct Furthest {
    step: usize,
    binding: Vec<Option<u32>>,
    held: Vec<(usize, usize)>,
    /// The negated fact that holds, for a negation.
    neg_row: Option<(usize, usize)>,
    limit: bool,
    recorded: bool,
}

impl Model {
    /// Why `pred(args)` does not hold, explaining derived premises down to `max_depth`
    /// levels; `None` when the fact holds (then [`Model::explain`] proves it).
    pub fn why_not(&self, pred: &Pred, args: &[Term], max_depth: usize) -> Option<WhyNot> {
        if self.contains(pred, args) {
            return None;
        }
        let mut ctx = Ctx {
            model: self,
            interner: self.interner.clone(),
            max_depth: max_depth.max(1),
            path: Vec::new(),
        };
        let q: Vec<QArg> = args
            .iter()
            .map(|t| QArg::Id(ctx.interner.intern(t)))
            .collect();
        let Some(p) = self.pred_id(pred) else {
            return Some(WhyNot {
                fact: format_fact(pred, args, &self.prefixes),
                attempts: Vec::new(),
                note: Some(format!(
                    "no rule derives `{}` and no loaded fact uses it",
                    pred.display(&self.prefixes)
                )),
            });
        };
        Some(ctx.why_not(p, &q, 1))
    }
}

impl Ctx<'_> {
    fn show(&self, id: u32) -> String {
        self.interner
            .term(id)
            .display(&self.model.prefixes)
            .to_string()
    }

    fn show_q(&self, pred: usize, q: &[QArg]) -> String {
        let args: Vec<String> = q
            .iter()
            .map(|a| match a {
                QArg::Id(i) => self.show(*i),
                QArg::Var(v) => v.clone(),
            })
            .collect();
        format!(
            "{}({})",
            self.model.preds[pred].display(&self.model.prefixes),
            args.join(", ")
        )
    }

    fn why_not(&mut self, pred: usize, q: &[QArg], depth: usize) -> WhyNot {
        let fact = self.show_q(pred, q);
        let key: Vec<Option<u32>> = q
            .iter()
            .map(|a| match a {
                QArg::Id(i) => Some(*i),
                QArg::Var(_) => None,
            })
            .collect();
        if self.path.contains(&(pred, key.clone())) {
            return WhyNot {
                fact,
                attempts: Vec::new(),
                note: Some("recursive: this premise is being explained above".into()),
            };
        }
        let rules: Vec<usize> = self.model.rules_by_head[pred].clone();
        if rules.is_empty() {
            return WhyNot {
                fact,
                attempts: Vec::new(),
                note: Some(format!(
                    "no rule derives `{}` and no loaded fact matches",
                    self.model.preds[pred].display(&self.model.prefixes)
                )),
            };
        }
        self.path.push((pred, key));
        let mut attempts = Vec::new();
        let model = self.model;
        for ri in rules {
            let rule = &model.rules[ri];
            let mut binding: Vec<Option<u32>> = vec![None; rule.var_names.len()];
            if !unify_head(&rule.head, q, &mut binding) {
                continue;
            }
            attempts.push(self.attempt(rule, binding, depth));
        }
        self.path.pop();
        let note = attempts.is_empty().then(|| {
            format!(
                "no rule's head matches `{fact}` ({} rules derive `{}`, with other constants)",
                model.rules_by_head[pred].len(),
                model.preds[pred].display(&model.prefixes)
            )
        });
        WhyNot {
            fact,
            attempts,
            note,
        }
    }

    /// The body's evaluation order: as written, each filter as soon as its variables
    /// are bound.
    fn order(rule: &XRule, binding: &[Option<u32>]) -> Vec<usize> {
        let mut bound: Vec<bool> = binding.iter().map(Option::is_some).collect();
        let needs = |l: &XLit| -> Vec<usize> {
            let mut vs = Vec::new();
            match l {
                XLit::Pos(_) => {}
                XLit::Neg(a) => vs.extend(a.args.iter().filter_map(|x| match x {
                    XArg::Var(v) if !rule.is_anon(*v) => Some(*v),
                    _ => None,
                })),
                XLit::Cmp { lhs, rhs, .. } => {
                    lhs.vars(&mut vs);
                    rhs.vars(&mut vs);
                }
                XLit::Assign { expr, .. } => expr.vars(&mut vs),
            }
            vs
        };
        let mut out = Vec::new();
        let mut pending: Vec<usize> = Vec::new();
        let flush = |out: &mut Vec<usize>, pending: &mut Vec<usize>, bound: &mut Vec<bool>| loop {
            let ready = pending
                .iter()
                .position(|&i| needs(&rule.body[i]).iter().all(|&v| bound[v]));
            let Some(k) = ready else { break };
            let i = pending.remove(k);
            if let XLit::Assign { var, .. } = &rule.body[i] {
                bound[*var] = true;
            }
            out.push(i);
        };
        for (i, l) in rule.body.iter().enumerate() {
            match l {
                XLit::Pos(a) => {
                    out.push(i);
                    for x in &a.args {
                        if let XArg::Var(v) = x {
                            bound[*v] = true;
                        }
                    }
                }
                _ => pending.push(i),
            }
            flush(&mut out, &mut pending, &mut bound);
        }
        out.extend(pending);
        out
    }

    fn attempt(&mut self, rule: &XRule, binding: Vec<Option<u32>>, depth: usize) -> Attempt {
        let order = Self::order(rule, &binding);
        let mut best = Furthest {
            step: 0,
            binding: binding.clone(),
            held: Vec::new(),
            neg_row: None,
            limit: false,
            recorded: false,
        };
        let mut steps = 0usize;
        let mut held = Vec::new();
        let derivable = self.search(rule, &order, 0, binding, &mut held, &mut best, &mut steps);
        let model = self.model;
        let rref = RuleRef {
            name: rule.name.clone(),
            file: rule.file.clone(),
            line: rule.line,
        };
        let bindings: Vec<(String, String)> = best
            .binding
            .iter()
            .enumerate()
            .filter(|(v, b)| b.is_some() && !rule.is_anon(*v))
            .map(|(v, b)| (format!("?{}", rule.var_names[v]), self.show(b.unwrap())))
            .collect();
        let held_text: Vec<String> = best
            .held
            .iter()
            .map(|&(p, r)| {
                let t = &model.tables[p];
                format_fact(&model.preds[p], &model.terms(&t.row(r)), &model.prefixes)
            })
            .collect();
        if derivable {
            // Only when the fact is a pattern (a premise with free variables) that some
            // instance derives: nothing failed.
            return Attempt {
                rule: rref,
                bindings,
                held: held_text,
                failed: None,
            };
        }
        let i = order.get(best.step).copied();
        let failed = i.map(|i| {
            let lit = &rule.body[i];
            let premise = self.show_lit(rule, lit, &best.binding);
            let (reason, holds, why_not) = if best.limit {
                ("search-limit", None, None)
            } else {
                match lit {
                    XLit::Pos(a) => {
                        let q = self.qargs(rule, a, &best.binding);
                        let sub = if model.rules_by_head[a.pred].is_empty() {
                            None
                        } else if depth >= self.max_depth {
                            Some(Box::new(WhyNot {
                                fact: self.show_q(a.pred, &q),
                                attempts: Vec::new(),
                                note: Some(format!(
                                    "depth limit {} reached: not explained further",
                                    self.max_depth
                                )),
                            }))
                        } else {
                            Some(Box::new(self.why_not(a.pred, &q, depth + 1)))
                        };
                        ("no-matching-fact", None, sub)
                    }
                    XLit::Neg(_) => (
                        "negated-fact-holds",
                        best.neg_row.map(|(p, r)| model.explain_row(p, r)),
                        None,
                    ),
                    XLit::Cmp { .. } | XLit::Assign { .. } => ("check-false", None, None),
                }
            };
            FailedPremise {
                index: i + 1,
                premise,
                reason,
                holds,
                why_not,
            }
        });
        Attempt {
            rule: rref,
            bindings,
            held: held_text,
            failed,
        }
    }

    fn qargs(&self, rule: &XRule, a: &XAtom, b: &[Option<u32>]) -> Vec<QArg> {
        a.args
            .iter()
            .map(|x| match *x {
                XArg::Const(c) => QArg::Id(c),
                XArg::Var(v) => match b[v] {
                    Some(id) => QArg::Id(id),
                    None if rule.is_anon(v) => QArg::Var("_".into()),
                    None => QArg::Var(format!("?{}", rule.var_names[v])),
                },
            })
            .collect()
    }

    /// Depth-first over the body in `order`; true when every premise holds.
    #[allow(clippy::too_many_arguments)]
    fn search(
        &mut self,
        rule: &XRule,
        order: &[usize],
        step: usize,
        mut binding: Vec<Option<u32>>,
        held: &mut Vec<(usize, usize)>,
        best: &mut Furthest,
        steps: &mut usize,
    ) -> bool {
        *steps += 1;
        if *steps > WHY_NOT_STEPS {
            if !best.limit {
                best.limit = true;
                best.step = step.min(order.len().saturating_sub(1));
                best.binding = binding;
                best.held = held.clone();
            }
            return false;
        }
        let Some(&i) = order.get(step) else {
            return true;
        };
        let fail = |best: &mut Furthest,
                    binding: Vec<Option<u32>>,
                    held: &[(usize, usize)],
                    neg: Option<(usize, usize)>| {
            if !best.limit && (!best.recorded || step > best.step) {
                best.recorded = true;
                best.step = step;
                best.binding = binding;
                best.held = held.to_vec();
                best.neg_row = neg;
            }
        };
        let model = self.model;
        match &rule.body[i] {
            XLit::Pos(a) => {
                let (mask, key) = pattern(rule, a, &binding);
                let cands = model.candidates(a.pred, mask, &key);
                let rows: Vec<usize> = {
                    let mut v = Vec::new();
                    cands.for_each(|r| {
                        v.push(r);
                        true
                    });
                    v
                };
                let t = &model.tables[a.pred];
                let mut any = false;
                for r in rows {
                    let mut b = binding.clone();
                    if !unify_row(a, t.row(r).as_slice(), &mut b) {
                        continue;
                    }
                    any = true;
                    held.push((a.pred, r));
                    let ok = self.search(rule, order, step + 1, b, held, best, steps);
                    held.pop();
                    if ok {
                        return true;
                    }
                    if best.limit {
                        return false;
                    }
                }
                if !any {
                    fail(best, binding, held, None);
                }
                false
            }
            XLit::Neg(a) => {
                let (mask, key) = pattern(rule, a, &binding);
                let cands = model.candidates(a.pred, mask, &key);
                let mut first = None;
                cands.for_each(|r| {
                    first = Some(r);
                    false
                });
                match first {
                    None => self.search(rule, order, step + 1, binding, held, best, steps),
                    Some(r) => {
                        fail(best, binding, held, Some((a.pred, r)));
                        false
                    }
                }
            }
            XLit::Cmp { lhs, op, rhs } => {
                let ok = {
                    let b = &binding;
                    if !all_bound(lhs, b) || !all_bound(rhs, b) {
                        false
                    } else {
                        let env = |v: usize| b[v].unwrap();
                        match (
                            eval_expr(lhs, &env, &self.interner),
                            eval_expr(rhs, &env, &self.interner),
                        ) {
                            (Some(x), Some(y)) => compare(x, *op, y, &self.interner),
                            _ => false,
                        }
                    }
                };
                if ok {
                    self.search(rule, order, step + 1, binding, held, best, steps)
                } else {
                    fail(best, binding, held, None);
                    false
                }
            }
            XLit::Assign { var, expr } => {
                let value = {
                    let b = &binding;
                    if all_bound(expr, b) {
                        let env = |v: usize| b[v].unwrap();
                        eval_expr(expr, &env, &self.interner)
                    } else {
                        None
                    }
                };
                let ok = match (value, binding[*var]) {
                    (None, _) => false,
                    (Some(v), Some(y)) => {
                        let yv = match self.interner.term(y).as_num() {
                            Some(n) => super::eval::Val::Num(n),
                            None => super::eval::Val::Id(y),
                        };
                        compare(v, CmpOp::Eq, yv, &self.interner)
                    }
                    (Some(v), None) => {
                        binding[*var] = Some(super::eval::val_id(v, &mut self.interner));
                        true
                    }
                };
                if ok {
                    self.search(rule, order, step + 1, binding, held, best, steps)
                } else {
                    fail(best, binding, held, None);
                    false
                }
            }
        }
    }

    fn show_arg(&self, rule: &XRule, x: &XArg, b: &[Option<u32>]) -> String {
        match *x {
            XArg::Const(c) => self.show(c),
            XArg::Var(v) if rule.is_anon(v) => "_".into(),
            XArg::Var(v) => match b[v] {
                Some(id) => self.show(id),
                None => format!("?{}", rule.var_names[v]),
            },
        }
    }

    fn show_expr(&self, rule: &XRule, e: &XExpr, b: &[Option<u32>]) -> String {
        match e {
            XExpr::Var(v) => self.show_arg(rule, &XArg::Var(*v), b),
            XExpr::Const(c) => self.show(*c),
            XExpr::Neg(e) => format!("-{}", self.show_expr(rule, e, b)),
            XExpr::Abs(e) => format!("abs({})", self.show_expr(rule, e, b)),
            XExpr::Bin(op, x, y) => format!(
                "({} {} {})",
                self.show_expr(rule, x, b),
                op.symbol(),
                self.show_expr(rule, y, b)
            ),
        }
    }

    fn show_lit(&self, rule: &XRule, lit: &XLit, b: &[Option<u32>]) -> String {
        let atom = |a: &XAtom| {
            let args: Vec<String> = a.args.iter().map(|x| self.show_arg(rule, x, b)).collect();
            format!(
                "{}({})",
                self.model.preds[a.pred].display(&self.model.prefixes),
                args.join(", ")
            )
        };
        let top = |e: &XExpr| {
            let s = self.show_expr(rule, e, b);
            match e {
                XExpr::Bin(..) => s[1..s.len() - 1].to_string(),
                _ => s,
            }
        };
        match lit {
            XLit::Pos(a) => atom(a),
            XLit::Neg(a) => format!("~{}", atom(a)),
            XLit::Cmp { lhs, op, rhs } => format!("{} {} {}", top(lhs), op.symbol(), top(rhs)),
            XLit::Assign { var, expr } => format!(
                "{} = {}",
                self.show_arg(rule, &XArg::Var(*var), b),
                top(expr)
            ),
        }
    }
}

fn all_bound(e: &XExpr, b: &[Option<u32>]) -> bool {
    let mut vs = Vec::new();
    e.vars(&mut vs);
    vs.iter().all(|&v| b[v].is_some())
}

/// Bound positions of `atom` (mask) and their values, in position order.
fn pattern(rule: &XRule, atom: &XAtom, binding: &[Option<u32>]) -> (u64, Vec<u32>) {
    let mut mask = 0u64;
    let mut key = Vec::new();
    for (p, a) in atom.args.iter().enumerate().take(64) {
        let v = match *a {
            XArg::Const(c) => Some(c),
            XArg::Var(v) if rule.is_anon(v) => None,
            XArg::Var(v) => binding[v],
        };
        if let Some(v) = v {
            mask |= 1 << p;
            key.push(v);
        }
    }
    (mask, key)
}

fn unify_row(atom: &XAtom, row: &[u32], binding: &mut [Option<u32>]) -> bool {
    if row.len() != atom.args.len() {
        return false;
    }
    for (a, &x) in atom.args.iter().zip(row) {
        match *a {
            XArg::Const(c) if c != x => return false,
            XArg::Const(_) => {}
            XArg::Var(v) => match binding[v] {
                Some(y) if y != x => return false,
                Some(_) => {}
                None => binding[v] = Some(x),
            },
        }
    }
    true
}

/// The rule head against the query: constants must agree, head variables take the
/// query's constants (a query variable leaves them free).
fn unify_head(head: &XAtom, q: &[QArg], binding: &mut [Option<u32>]) -> bool {
    if head.args.len() != q.len() {
        return false;
    }
    for (h, a) in head.args.iter().zip(q) {
        match (h, a) {
            (_, QArg::Var(_)) => {}
            (XArg::Const(c), QArg::Id(x)) if c != x => return false,
            (XArg::Const(_), QArg::Id(_)) => {}
            (XArg::Var(v), QArg::Id(x)) => match binding[*v] {
                Some(y) if y != *x => return false,
                Some(_) => {}
                None => binding[*v] = Some(*x),
            },
        }
    }
    true
}

impl WhyNot {
    /// The stable JSON shape:
    /// `{"fact", "holds": false, "note": str|null, "attempts": [{"rule": {"name","file","line"},
    ///   "bindings": {"?v": value}, "held": [fact], "failed": {"index", "premise",
    ///   "reason", "holds": proof|null, "why_not": {...}|null}|null}]}`.
    pub fn to_json(&self) -> Value {
        let attempts: Vec<Value> = self
            .attempts
            .iter()
            .map(|a| {
                let mut bindings = Map::new();
                for (k, v) in &a.bindings {
                    bindings.insert(k.clone(), Value::String(v.clone()));
                }
                json!({
                    "rule": {"name": a.rule.name, "file": a.rule.file, "line": a.rule.line},
                    "bindings": bindings,
                    "held": a.held,
                    "failed": a.failed.as_ref().map(|f| json!({
                        "index": f.index,
                        "premise": f.premise,
                        "reason": f.reason,
                        "holds": f.holds.as_ref().map(Proof::to_json),
                        "why_not": f.why_not.as_ref().map(|w| w.to_json()),
                    })),
                })
            })
            .collect();
        json!({
            "fact": self.fact,
            "holds": false,
            "note": self.note,
            "attempts": attempts,
        })
    }

    fn write(&self, f: &mut fmt::Formatter<'_>, indent: usize) -> fmt::Result {
        let pad = "  ".repeat(indent);
        writeln!(f, "{pad}{} does not hold", self.fact)?;
        if let Some(n) = &self.note {
            writeln!(f, "{pad}  ({n})")?;
        }
        for a in &self.attempts {
            let r = &a.rule;
            let name = if r.name == format!("{}:{}", r.file, r.line) {
                format!("{}:{}", r.file, r.line)
            } else {
                format!("[{}] {}:{}", r.name, r.file, r.line)
            };
            match &a.failed {
                None => writeln!(f, "{pad}  {name}: an instance derives it")?,
                Some(p) => {
                    let why = match p.reason {
                        "negated-fact-holds" => "the negated fact holds",
                        "check-false" => "the check is false",
                        "search-limit" => "search limit reached",
                        _ => "no fact matches",
                    };
                    writeln!(
                        f,
                        "{pad}  {name}: premise {} fails ({why}): {}",
                        p.index, p.premise
                    )?;
                }
            }
            if !a.bindings.is_empty() {
                let b: Vec<String> = a
                    .bindings
                    .iter()
                    .map(|(k, v)| format!("{k} = {v}"))
                    .collect();
                writeln!(f, "{pad}    with {}", b.join(", "))?;
            }
            for h in &a.held {
                writeln!(f, "{pad}    held: {h}")?;
            }
            if let Some(p) = &a.failed {
                if let Some(proof) = &p.holds {
                    writeln!(f, "{pad}    it holds:")?;
                    for line in proof.to_string().lines() {
                        writeln!(f, "{pad}      {line}")?;
                    }
                }
                if let Some(w) = &p.why_not {
                    w.write(f, indent + 2)?;
                }
            }
        }
        Ok(())
    }
}

/// Printed as an indented tree: the fact, then each rule with its failing premise,
/// bindings and the premises that held, then why a derivable premise does not hold.
impl fmt::Display for WhyNot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write(f, 0)
    }
}
