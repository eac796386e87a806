//! Proof trees: why a fact is in the model.
//!
//! Evaluation records the *height* of every fact (the round in which it first appeared,
//! 0 for base facts). To explain a fact of height `h`, [`Model::explain`] looks for an
//! instance of a rule with that head whose positive premises all have heights below
//! `h` (so the search always terminates and the proof is no taller than the fact's
//! height); the premises are explained the same way, breadth first, each fact once.
//! Lookups use the sorted rows of each relation (bound prefix: binary search) or a hash
//! index per bound-position set, built on first use.

use super::eval::{
    Cands, Model, NO_ORIGIN, Val, XArg, XAtom, XExpr, XLit, XRule, compare, eval_expr, val_lookup,
};
use super::term::{BinOp, CmpOp, Interner, Pred, Row, Term, format_fact};
use super::{Origin, RuleRef};
use serde_json::{Map, Value, json};
use std::collections::{HashMap, VecDeque};
use std::fmt;

/// Proofs deeper than this are cut (the node at the limit says so in `checks`). Proofs
/// are built, printed and converted without recursion; only serde_json's own
/// serialisation of [`Proof::to_json`] recurses (see [`Proof::to_json_string`]).
pub const MAX_PROOF_DEPTH: usize = 2000;

/// Why a fact holds: a base fact (with its origin) or a rule instance with premises.
#[derive(Debug, Clone, PartialEq)]
pub struct Proof {
    pub pred: Pred,
    pub args: Vec<Term>,
    /// The fact as printed, with prefixes compacted: `asm:applicableSkill(<...>, asm:screw)`.
    pub fact: String,
    /// The rule that derived it; `None` for base facts.
    pub rule: Option<RuleRef>,
    /// Where a base fact comes from (also facts stated in rule files).
    pub origin: Option<Origin>,
    /// Proofs of the positive body atoms, in the order of the rule body.
    pub premises: Vec<Proof>,
    /// Instantiated negated atoms that were absent (`_` for anonymous variables).
    pub absent: Vec<String>,
    /// Instantiated comparisons and assignments: `0.1 >= 0`, `6.1 - 6.0 = 0.1`.
    pub checks: Vec<String>,
}

impl Proof {
    /// The stable JSON shape (keys print in this order with serde_json's default map):
    /// `{"fact", "rule": {"name","file","line"}|null, "origin": {"file","line"}|null,
    ///   "premises": [...], "absent": [...], "checks": [...]}`.
    ///
    /// Built without recursion (proofs can be thousands of levels deep).
    pub fn to_json(&self) -> Value {
        let mut stack: Vec<(&Proof, bool)> = vec![(self, false)];
        let mut done: Vec<Value> = Vec::new();
        while let Some((p, children_done)) = stack.pop() {
            if !children_done {
                stack.push((p, true));
                stack.extend(p.premises.iter().rev().map(|c| (c, false)));
                continue;
            }
            let premises = done.split_off(done.len() - p.premises.len());
            done.push(p.node_json(premises));
        }
        done.pop().expect("the root")
    }

    fn node_json(&self, premises: Vec<Value>) -> Value {
        let strings =
            |v: &[String]| Value::Array(v.iter().map(|s| Value::String(s.clone())).collect());
        let mut m = Map::new();
        m.insert("fact".into(), Value::String(self.fact.clone()));
        m.insert(
            "rule".into(),
            self.rule.as_ref().map_or(
                Value::Null,
                |r| json!({"name": r.name, "file": r.file, "line": r.line}),
            ),
        );
        m.insert(
            "origin".into(),
            self.origin
                .as_ref()
                .map_or(Value::Null, |o| json!({"file": o.file, "line": o.line})),
        );
        m.insert("premises".into(), Value::Array(premises));
        m.insert("absent".into(), strings(&self.absent));
        m.insert("checks".into(), strings(&self.checks));
        Value::Object(m)
    }

    /// The JSON of [`Proof::to_json`] as compact text, written without recursion:
    /// use it for deep proofs (serde_json serialises a `Value` recursively, about 2 KB
    /// of stack per level in debug builds).
    pub fn to_json_string(&self) -> String {
        enum Item<'a> {
            Open(&'a Proof),
            Close(&'a Proof),
            Comma,
        }
        fn strings(out: &mut String, key: &str, v: &[String]) {
            out.push_str(&format!("\"{key}\":["));
            for (i, s) in v.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(s.clone()).to_string());
            }
            out.push(']');
        }
        let mut out = String::new();
        let mut stack = vec![Item::Open(self)];
        while let Some(item) = stack.pop() {
            match item {
                Item::Open(p) => {
                    let v = p.node_json(Vec::new());
                    out.push('{');
                    strings(&mut out, "absent", &p.absent);
                    out.push(',');
                    strings(&mut out, "checks", &p.checks);
                    out.push_str(&format!(
                        ",\"fact\":{},\"origin\":{},\"premises\":[",
                        v["fact"], v["origin"]
                    ));
                    stack.push(Item::Close(p));
                    for (i, c) in p.premises.iter().enumerate().rev() {
                        stack.push(Item::Open(c));
                        if i > 0 {
                            stack.push(Item::Comma);
                        }
                    }
                }
                Item::Close(p) => {
                    let v = p.node_json(Vec::new());
                    out.push_str(&format!("],\"rule\":{}}}", v["rule"]));
                }
                Item::Comma => out.push(','),
            }
        }
        out
    }

    /// Number of nodes.
    pub fn size(&self) -> usize {
        let mut stack = vec![self];
        let mut n = 0;
        while let Some(p) = stack.pop() {
            n += 1;
            stack.extend(p.premises.iter());
        }
        n
    }

    /// Height of the tree (a base fact has height 1).
    pub fn depth(&self) -> usize {
        let mut stack = vec![(self, 1)];
        let mut max = 0;
        while let Some((p, d)) = stack.pop() {
            max = max.max(d);
            stack.extend(p.premises.iter().map(|c| (c, d + 1)));
        }
        max
    }
}

/// Printed as an indented tree, premises below their conclusion, then the absent
/// facts and the checks of the rule instance.
impl fmt::Display for Proof {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        enum Item<'a> {
            Node(&'a Proof, usize),
            Tail(&'a Proof, usize),
        }
        let mut stack = vec![Item::Node(self, 0)];
        while let Some(item) = stack.pop() {
            match item {
                Item::Node(p, indent) => {
                    let pad = "  ".repeat(indent);
                    write!(f, "{pad}{}", p.fact)?;
                    match (&p.rule, &p.origin) {
                        // Unnamed rules are named by file:line: print it once.
                        (Some(r), _) if r.name == format!("{}:{}", r.file, r.line) => {
                            writeln!(f, "    <- {}:{}", r.file, r.line)?
                        }
                        (Some(r), _) => writeln!(f, "    <- [{}] {}:{}", r.name, r.file, r.line)?,
                        (None, Some(o)) => match o.line {
                            Some(l) => writeln!(f, "    (fact, {}:{l})", o.file)?,
                            None => writeln!(f, "    (fact, {})", o.file)?,
                        },
                        (None, None) => writeln!(f)?,
                    }
                    stack.push(Item::Tail(p, indent));
                    stack.extend(p.premises.iter().rev().map(|c| Item::Node(c, indent + 1)));
                }
                Item::Tail(p, indent) => {
                    let pad = "  ".repeat(indent);
                    for a in &p.absent {
                        writeln!(f, "{pad}  not {a}    (absent)")?;
                    }
                    for c in &p.checks {
                        writeln!(f, "{pad}  check {c}")?;
                    }
                }
            }
        }
        Ok(())
    }
}

/// One rule instance found for a fact.
struct Instance {
    rule: usize,
    premises: Vec<(usize, usize)>,
    absent: Vec<String>,
    checks: Vec<String>,
}

struct Node {
    pred: usize,
    row: usize,
    depth: usize,
    inst: Option<Instance>,
    note: Option<String>,
}

impl Model {
    /// A proof of the fact, or `None` if it is not in the model.
    pub fn explain(&self, pred: &Pred, args: &[Term]) -> Option<Proof> {
        let p = self.pred_id(pred)?;
        let row = self.row_of(args)?;
        if row.len() != self.tables[p].arity {
            return None;
        }
        let r = self.tables[p].find(&row)?;
        Some(self.explain_row(p, r))
    }

    pub(super) fn explain_row(&self, pred: usize, row: usize) -> Proof {
        let mut nodes: Vec<Node> = vec![Node {
            pred,
            row,
            depth: 1,
            inst: None,
            note: None,
        }];
        let mut memo: HashMap<(usize, usize), usize> = HashMap::from([((pred, row), 0)]);
        let mut queue = VecDeque::from([0usize]);
        while let Some(n) = queue.pop_front() {
            let (p, r, depth) = (nodes[n].pred, nodes[n].row, nodes[n].depth);
            let t = &self.tables[p];
            let h = t.heights[r];
            if h == 0 {
                continue;
            }
            if depth >= MAX_PROOF_DEPTH {
                nodes[n].note = Some(format!(
                    "proof cut at depth {MAX_PROOF_DEPTH}: premises not shown"
                ));
                continue;
            }
            let inst = self.rules_by_head[p]
                .iter()
                .find_map(|&ri| self.instance(ri, &t.row(r), h));
            match inst {
                Some(inst) => {
                    for &(pp, pr) in &inst.premises {
                        memo.entry((pp, pr)).or_insert_with(|| {
                            nodes.push(Node {
                                pred: pp,
                                row: pr,
                                depth: depth + 1,
                                inst: None,
                                note: None,
                            });
                            queue.push_back(nodes.len() - 1);
                            nodes.len() - 1
                        });
                    }
                    nodes[n].inst = Some(inst);
                }
                None => nodes[n].note = Some("no derivation found (internal error)".into()),
            }
        }
        // Build bottom-up (premises have smaller heights); move unshared subtrees.
        let height = |n: &Node| self.tables[n.pred].heights[n.row];
        let mut order: Vec<usize> = (0..nodes.len()).collect();
        order.sort_by_key(|&i| height(&nodes[i]));
        let mut uses = vec![0usize; nodes.len()];
        let premise_ids: Vec<Vec<usize>> = nodes
            .iter()
            .map(|n| {
                n.inst
                    .as_ref()
                    .map(|i| i.premises.iter().map(|k| memo[k]).collect())
                    .unwrap_or_default()
            })
            .collect();
        for ids in &premise_ids {
            for &i in ids {
                uses[i] += 1;
            }
        }
        let mut built: Vec<Option<Proof>> = (0..nodes.len()).map(|_| None).collect();
        for &i in &order {
            let n = &nodes[i];
            let t = &self.tables[n.pred];
            let row = &t.row(n.row);
            let mut premises = Vec::new();
            for &c in &premise_ids[i] {
                uses[c] -= 1;
                premises.push(if uses[c] == 0 {
                    built[c].take().expect("premises are built first")
                } else {
                    built[c].clone().expect("premises are built first")
                });
            }
            let (rule, absent, mut checks) = match &n.inst {
                Some(inst) => {
                    let r = &self.rules[inst.rule];
                    (
                        Some(RuleRef {
                            name: r.name.clone(),
                            file: r.file.clone(),
                            line: r.line,
                        }),
                        inst.absent.clone(),
                        inst.checks.clone(),
                    )
                }
                None => (None, Vec::new(), Vec::new()),
            };
            checks.extend(n.note.clone());
            let args = self.terms(row);
            let origin = (t.heights[n.row] == 0 && t.origins[n.row] != NO_ORIGIN).then(|| {
                self.with_line(
                    &self.origins[t.origins[n.row] as usize],
                    &self.preds[n.pred],
                    &args,
                )
            });
            built[i] = Some(Proof {
                fact: format_fact(&self.preds[n.pred], &args, &self.prefixes),
                pred: self.preds[n.pred].clone(),
                args,
                rule,
                origin,
                premises,
                absent,
                checks,
            });
        }
        built[0].take().expect("the root is built")
    }

    /// An instance of rule `ri` deriving `row` from premises of height below `h`.
    fn instance(&self, ri: usize, row: &Row, h: u32) -> Option<Instance> {
        let rule = &self.rules[ri];
        let mut binding: Vec<Option<u32>> = vec![None; rule.var_names.len()];
        if !unify(&rule.head, row, &mut binding) {
            return None;
        }
        let mut done: Vec<bool> = vec![false; rule.body.len()];
        let mut matched: Vec<usize> = vec![usize::MAX; rule.body.len()];
        let binding = self.search(rule, binding, &mut done, &mut matched, h)?;
        let env = |v: usize| binding[v].expect("all variables are bound");
        let mut premises = Vec::new();
        let mut absent = Vec::new();
        let mut checks = Vec::new();
        for (i, lit) in rule.body.iter().enumerate() {
            match lit {
                XLit::Pos(a) => premises.push((a.pred, matched[i])),
                XLit::Neg(a) => {
                    let args: Vec<String> = a
                        .args
                        .iter()
                        .map(|x| match *x {
                            XArg::Var(v) if rule.is_anon(v) => "_".to_string(),
                            XArg::Var(v) => self.show(env(v)),
                            XArg::Const(c) => self.show(c),
                        })
                        .collect();
                    absent.push(format!(
                        "{}({})",
                        self.preds[a.pred].display(&self.prefixes),
                        args.join(", ")
                    ));
                }
                XLit::Cmp { lhs, op, rhs } => checks.push(format!(
                    "{} {} {}",
                    self.show_expr(lhs, &env, 0),
                    op.symbol(),
                    self.show_expr(rhs, &env, 0)
                )),
                XLit::Assign { var, expr } => checks.push(format!(
                    "{} = {}",
                    self.show_expr(expr, &env, 0),
                    self.show(env(*var))
                )),
            }
        }
        Some(Instance {
            rule: ri,
            premises,
            absent,
            checks,
        })
    }

    fn show(&self, id: u32) -> String {
        self.interner.term(id).display(&self.prefixes).to_string()
    }

    /// An instantiated expression; `prec` is the binding strength of the context.
    fn show_expr(&self, e: &XExpr, env: &dyn Fn(usize) -> u32, prec: u8) -> String {
        match e {
            XExpr::Var(v) => self.show(env(*v)),
            XExpr::Const(c) => self.show(*c),
            XExpr::Neg(e) => format!("-{}", self.show_expr(e, env, 3)),
            XExpr::Abs(e) => format!("abs({})", self.show_expr(e, env, 0)),
            XExpr::Bin(op, a, b) => {
                let p = match op {
                    BinOp::Add | BinOp::Sub => 1,
                    _ => 2,
                };
                let s = format!(
                    "{} {} {}",
                    self.show_expr(a, env, p),
                    op.symbol(),
                    self.show_expr(b, env, p + 1)
                );
                if p < prec { format!("({s})") } else { s }
            }
        }
    }

    fn search(
        &self,
        rule: &XRule,
        mut binding: Vec<Option<u32>>,
        done: &mut Vec<bool>,
        matched: &mut Vec<usize>,
        h: u32,
    ) -> Option<Vec<Option<u32>>> {
        // Filters whose variables are bound.
        let mut newly_done = Vec::new();
        let ok = 'filters: loop {
            let mut progress = false;
            for (i, lit) in rule.body.iter().enumerate() {
                if done[i] {
                    continue;
                }
                let b = &binding;
                let all_bound = |e: &XExpr| {
                    let mut vs = Vec::new();
                    e.vars(&mut vs);
                    vs.iter().all(|&v| b[v].is_some())
                };
                let env = |v: usize| b[v].unwrap();
                let result = match lit {
                    XLit::Pos(_) => continue,
                    XLit::Cmp { lhs, op, rhs } => {
                        if !all_bound(lhs) || !all_bound(rhs) {
                            continue;
                        }
                        match (
                            eval_expr(lhs, &env, &self.interner),
                            eval_expr(rhs, &env, &self.interner),
                        ) {
                            (Some(x), Some(y)) => compare(x, *op, y, &self.interner),
                            _ => false,
                        }
                    }
                    XLit::Assign { var, expr } => {
                        if !all_bound(expr) {
                            continue;
                        }
                        match (eval_expr(expr, &env, &self.interner), b[*var]) {
                            (None, _) => false,
                            (Some(v), Some(y)) => {
                                compare(v, CmpOp::Eq, id_num(y, &self.interner), &self.interner)
                            }
                            (Some(v), None) => match val_lookup(v, &self.interner) {
                                Some(x) => {
                                    binding[*var] = Some(x);
                                    true
                                }
                                None => false,
                            },
                        }
                    }
                    XLit::Neg(a) => {
                        if !a.args.iter().all(|x| {
                            matches!(x, XArg::Const(_))
                                || matches!(x, XArg::Var(v) if rule.is_anon(*v) || b[*v].is_some())
                        }) {
                            continue;
                        }
                        let (mask, key) = self.pattern(rule, a, b);
                        self.candidates(a.pred, mask, &key).len() == 0
                    }
                };
                done[i] = true;
                newly_done.push(i);
                progress = true;
                if !result {
                    break 'filters false;
                }
            }
            if !progress {
                break true;
            }
        };
        let undo = |done: &mut Vec<bool>, newly: &[usize]| {
            for &i in newly {
                done[i] = false;
            }
        };
        if !ok {
            undo(done, &newly_done);
            return None;
        }
        // The positive atom with the fewest candidates.
        let mut best: Option<(usize, Cands, u64)> = None;
        for (i, lit) in rule.body.iter().enumerate() {
            let XLit::Pos(a) = lit else { continue };
            if done[i] {
                continue;
            }
            let (mask, key) = self.pattern(rule, a, &binding);
            let c = self.candidates(a.pred, mask, &key);
            if best.as_ref().is_none_or(|(_, b, _)| c.len() < b.len()) {
                let small = c.len() <= 1;
                best = Some((i, c, mask));
                if small {
                    break;
                }
            }
        }
        let Some((i, cands, _)) = best else {
            return Some(binding);
        };
        let XLit::Pos(atom) = &rule.body[i] else {
            unreachable!()
        };
        let t = &self.tables[atom.pred];
        done[i] = true;
        let mut result = None;
        cands.for_each(|r| {
            if t.heights[r] >= h {
                return true;
            }
            let mut b = binding.clone();
            if !unify(atom, &t.row(r), &mut b) {
                return true;
            }
            matched[i] = r;
            result = self.search(rule, b, done, matched, h);
            result.is_none()
        });
        done[i] = false;
        undo(done, &newly_done);
        result
    }

    /// Bound positions of `atom` (mask) and their values, in position order.
    fn pattern(&self, rule: &XRule, atom: &XAtom, binding: &[Option<u32>]) -> (u64, Vec<u32>) {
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
}

fn id_num(id: u32, interner: &Interner) -> Val {
    match interner.term(id).as_num() {
        Some(n) => Val::Num(n),
        None => Val::Id(id),
    }
}

/// Unifies the atom's arguments with `row`, extending `binding`.
fn unify(atom: &XAtom, row: &Row, binding: &mut [Option<u32>]) -> bool {
    let r = row.as_slice();
    if r.len() != atom.args.len() {
        return false;
    }
    for (a, &x) in atom.args.iter().zip(r) {
        match *a {
            XArg::Const(c) => {
                if c != x {
                    return false;
                }
            }
            XArg::Var(v) => match binding[v] {
                Some(y) if y != x => return false,
                Some(_) => {}
                None => binding[v] = Some(x),
            },
        }
    }
    true
}

/// `RuleRef` and `Origin` print as `file:line`.
impl fmt::Display for RuleRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "[{}] {}:{}", self.name, self.file, self.line)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn model_and_proof_are_send_and_sync() {
        fn f<T: Send + Sync>() {}
        f::<super::Model>();
        f::<super::Proof>();
    }
}
