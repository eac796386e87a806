//! SHOP-style total-order decomposition with backtracking over methods and bindings.
//!
//! The top-level task `assembly-plan` takes the next not-done, conflict-free step of the
//! mission order (every step it comes after is done) and decomposes the step's motions and
//! its finishing task depth-first. A decomposed step is committed (no backtracking into
//! earlier steps); a step that cannot be decomposed is skipped for now, and the next ready
//! step is tried; when no ready step can be decomposed there is no plan, and the error
//! carries the deepest failure (most primitives planned in the step, then deepest stack).
//!
//! The state is changed in place with an undo trail, so backtracking costs only what it
//! undoes.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::rc::Rc;
use std::time::Instant;

use nalgebra::Isometry3;

use super::domain::{Domain, Motion, Operator, Subtask, TaskProblem};
use super::error::{Failure, HtnError, HtnLimits, LimitKind, MethodFailure};
use super::plan::{PlannedPrimitive, SkillUse, Task, TaskPlan};
use crate::logic::{Arg, Atom, Bindings, Clause, Cnf, Literal, State};

/// The variable that a motion binds to a set of attachments.
pub const ATTACHMENT_VAR: &str = "attachment";

#[derive(Clone)]
struct Env {
    b: Rc<Bindings>,
    atts: Rc<Vec<String>>,
    poses: Rc<BTreeMap<String, (String, Isometry3<f64>)>>,
}

struct Use {
    skill: String,
    method: String,
    id: usize,
}

enum Item {
    Task {
        name: String,
        env: Env,
        parent: Option<Rc<Use>>,
    },
    Post {
        method: String,
        task: String,
        cnf: Cnf,
        env: Env,
    },
}

enum Stop {
    Limit(LimitKind),
}

/// Grounds a CNF under `b`, conjoining each clause that mentions `?attachment` over the
/// attachment set (a clause over an empty set vanishes).
pub(crate) fn expand_cnf(cnf: &Cnf, b: &Bindings, atts: &[String]) -> Cnf {
    let mut out = Vec::with_capacity(cnf.0.len());
    for c in &cnf.0 {
        let multi = !b.contains_key(ATTACHMENT_VAR)
            && c.0.iter().any(|l| l.vars().any(|v| v == ATTACHMENT_VAR));
        if multi {
            for a in atts {
                let mut bb = b.clone();
                bb.insert(ATTACHMENT_VAR.into(), a.clone());
                out.push(Clause(c.0.iter().map(|l| l.substitute(&bb)).collect()));
            }
        } else {
            out.push(Clause(c.0.iter().map(|l| l.substitute(b)).collect()));
        }
    }
    Cnf(out)
}

/// The clauses to satisfy for `cnf` under `b`: `cnf` itself when no clause ranges over
/// the attachment set (`satisfy` resolves variables through the bindings, so nothing
/// needs substituting), else its expansion.
fn clauses_to_satisfy<'c>(cnf: &'c Cnf, b: &Bindings, atts: &[String]) -> Cow<'c, Cnf> {
    let multi = !b.contains_key(ATTACHMENT_VAR)
        && cnf
            .0
            .iter()
            .any(|c| c.0.iter().any(|l| l.vars().any(|v| v == ATTACHMENT_VAR)));
    if multi {
        Cow::Owned(expand_cnf(cnf, b, atts))
    } else {
        Cow::Borrowed(cnf)
    }
}

fn expand_lits(lits: &[Literal], b: &Bindings, atts: &[String]) -> Vec<Literal> {
    let mut out = Vec::new();
    for l in lits {
        if !b.contains_key(ATTACHMENT_VAR) && l.vars().any(|v| v == ATTACHMENT_VAR) {
            for a in atts {
                let mut bb = b.clone();
                bb.insert(ATTACHMENT_VAR.into(), a.clone());
                out.push(l.substitute(&bb));
            }
        } else {
            out.push(l.substitute(b));
        }
    }
    out
}

/// Every extension of `b` under which the (already expanded) clauses hold in `state`;
/// free variables are bound from the state's atoms through positive literals. On
/// failure, `worst` gets the clause reached deepest, as far as it was ground.
fn satisfy(
    state: &State,
    clauses: &[Clause],
    i: usize,
    b: &Bindings,
    out: &mut Vec<Bindings>,
    worst: &mut Option<(usize, Bindings)>,
) {
    if i == clauses.len() {
        if !out.contains(b) {
            out.push(b.clone());
        }
        return;
    }
    // a literal that holds under `b` satisfies the clause; free variables are bound from
    // the state's atoms through the clause's positive literals
    let lookup = |v: &str| b.get(v).map(String::as_str);
    let mut open = false;
    for l in &clauses[i].0 {
        match state.literal_with(l, &lookup) {
            Some(true) => return satisfy(state, clauses, i + 1, b, out, worst),
            Some(false) => {}
            None => open = true,
        }
    }
    let before = out.len();
    if open {
        for l in clauses[i].0.iter().filter(|l| !l.negated) {
            let resolved: Vec<Option<&str>> = l
                .args
                .iter()
                .map(|a| match a {
                    Arg::Const(c) => Some(c.as_str()),
                    Arg::Var(v) => lookup(v),
                })
                .collect();
            if resolved.iter().all(Option::is_some) {
                continue;
            }
            // scan only the atoms that share the literal's leading ground arguments
            let prefix: Vec<&str> = resolved.iter().map_while(|x| *x).collect();
            let lo = Atom {
                name: l.name.clone(),
                args: prefix.iter().map(|x| x.to_string()).collect(),
            };
            for atom in state.0.range(lo..) {
                if atom.name != l.name
                    || atom.args.len() < prefix.len()
                    || atom.args[..prefix.len()]
                        .iter()
                        .zip(&prefix)
                        .any(|(x, y)| x != y)
                {
                    break;
                }
                if let Some(bb) = unify(l, &resolved, atom, b) {
                    satisfy(state, clauses, i + 1, &bb, out, worst);
                }
            }
        }
    }
    if out.len() == before && worst.as_ref().is_none_or(|(w, _)| i >= *w) {
        *worst = Some((i, b.clone()));
    }
}

fn worst_text(cnf: &Cnf, worst: Option<(usize, Bindings)>) -> Option<String> {
    let (i, b) = worst?;
    let c = cnf.0.get(i)?;
    Some(Clause(c.0.iter().map(|l| l.substitute(&b)).collect()).to_string())
}

/// Extends `b` so that `l` (whose arguments resolve to `resolved` under `b`) matches `a`.
fn unify(l: &Literal, resolved: &[Option<&str>], a: &Atom, b: &Bindings) -> Option<Bindings> {
    if l.args.len() != a.args.len() {
        return None;
    }
    // check everything before allocating the extended bindings
    let mut fresh: Vec<(&str, &str)> = Vec::new();
    for ((x, r), v) in l.args.iter().zip(resolved).zip(&a.args) {
        match (r, x) {
            (Some(c), _) if *c != v.as_str() => return None,
            (Some(_), _) => {}
            (None, Arg::Var(name)) => match fresh.iter().find(|(n, _)| n == name) {
                Some((_, prev)) if *prev != v.as_str() => return None,
                Some(_) => {}
                None => fresh.push((name.as_str(), v.as_str())),
            },
            (None, Arg::Const(_)) => return None,
        }
    }
    let mut bb = b.clone();
    for (n, v) in fresh {
        bb.insert(n.to_string(), v.to_string());
    }
    Some(bb)
}

fn ground_atoms(lits: &[Literal]) -> Option<Vec<Atom>> {
    lits.iter().map(|l| l.atom()).collect()
}

fn is_ground(cnf: &Cnf) -> bool {
    cnf.0.iter().all(|c| c.0.iter().all(|l| l.atom().is_some()))
}

fn first_unbound(cnf: &Cnf, lits: &[&[Literal]]) -> Option<String> {
    cnf.0
        .iter()
        .flat_map(|c| c.0.iter())
        .chain(lits.iter().flat_map(|l| l.iter()))
        .find(|l| l.atom().is_none())
        .map(|l| l.to_string())
}

fn false_clause(state: &State, cnf: &Cnf) -> Option<String> {
    cnf.0
        .iter()
        .find(|c| !c.0.iter().any(|l| state.literal(l) == Some(true)))
        .map(|c| c.to_string())
}

fn op_vars(op: &Operator) -> Vec<String> {
    let mut v: Vec<String> = op
        .pre
        .0
        .iter()
        .chain(op.post.0.iter())
        .flat_map(|c| c.0.iter())
        .chain(op.add.iter())
        .chain(op.del.iter())
        .flat_map(|l| l.vars().map(str::to_string).collect::<Vec<_>>())
        .collect();
    v.sort();
    v.dedup();
    v
}

fn task_label(name: &str, env: &Env) -> String {
    let mut parts: Vec<String> = ["part", "target", "arm"]
        .iter()
        .filter_map(|k| env.b.get(*k).map(|v| format!("{k}={v}")))
        .collect();
    if let Some(a) = env.b.get(ATTACHMENT_VAR) {
        parts.push(format!("attachment={a}"));
    } else if !env.atts.is_empty() {
        parts.push(format!("attachment={}", env.atts.join("+")));
    }
    for (k, v) in env.b.iter() {
        if ![
            "part",
            "target",
            "arm",
            ATTACHMENT_VAR,
            "step",
            "motion",
            "station",
            "feature",
        ]
        .contains(&k.as_str())
        {
            parts.push(format!("{k}={v}"));
        }
    }
    format!("{name}({})", parts.join(", "))
}

enum Change {
    Added(Atom),
    Removed(Atom),
}

struct Search<'a> {
    domain: &'a Domain,
    limits: &'a HtnLimits,
    start: Instant,
    expansions: u64,
    state: State,
    trail: Vec<Change>,
    out: Vec<(PlannedPrimitive, Rc<Use>)>,
    next_use: usize,
    step: usize,
    best: Option<(usize, usize, Failure)>,
    vars_cache: BTreeMap<String, Vec<String>>,
}

impl<'a> Search<'a> {
    fn record(&mut self, depth: usize, task: String, methods: Vec<MethodFailure>) {
        let progress = self.out.len();
        if self
            .best
            .as_ref()
            .is_none_or(|(p, d, _)| (progress, depth) > (*p, *d))
        {
            self.best = Some((
                progress,
                depth,
                Failure {
                    step: self.step,
                    task,
                    progress,
                    methods,
                },
            ));
        }
    }

    fn undo(&mut self, mark: usize) {
        while self.trail.len() > mark {
            match self.trail.pop() {
                Some(Change::Added(a)) => self.state.remove(&a),
                Some(Change::Removed(a)) => self.state.add(a),
                None => {}
            }
        }
    }

    fn solve(&mut self, stack: &mut Vec<Item>, depth: usize) -> Result<bool, Stop> {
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
        let ok = match &item {
            Item::Post {
                method,
                task,
                cnf,
                env,
            } => {
                let g = expand_cnf(cnf, &env.b, &env.atts);
                match false_clause(&self.state, &g) {
                    None => self.solve(stack, depth + 1)?,
                    Some(c) => {
                        self.record(
                            depth,
                            task_label(task, env),
                            vec![MethodFailure {
                                method: method.clone(),
                                reason: "postcondition".into(),
                                clause: Some(c),
                            }],
                        );
                        false
                    }
                }
            }
            Item::Task { name, env, parent } => {
                if let Some(op) = self.domain.operators.get(name) {
                    self.apply_operator(op, env, parent, stack, depth)?
                } else if let Some(ct) = self.domain.tasks.get(name) {
                    let mut fails = Vec::new();
                    let mut done = false;
                    'methods: for m in &ct.methods {
                        let pre = clauses_to_satisfy(&m.pre, &env.b, &env.atts);
                        let mut sols = Vec::new();
                        let mut worst = None;
                        satisfy(&self.state, &pre.0, 0, &env.b, &mut sols, &mut worst);
                        if sols.is_empty() {
                            fails.push(MethodFailure {
                                method: m.name.clone(),
                                reason: "precondition".into(),
                                clause: worst_text(&pre, worst),
                            });
                            continue;
                        }
                        for b in sols {
                            self.expansions += 1;
                            let new_env = Env {
                                b: Rc::new(b),
                                atts: env.atts.clone(),
                                poses: env.poses.clone(),
                            };
                            self.next_use += 1;
                            let u = if ct.is_skill {
                                Rc::new(Use {
                                    skill: ct.name.clone(),
                                    method: m.name.clone(),
                                    id: self.next_use,
                                })
                            } else {
                                Rc::new(Use {
                                    skill: String::new(),
                                    method: m.name.clone(),
                                    id: self.next_use,
                                })
                            };
                            let len = stack.len();
                            if !m.post.0.is_empty() {
                                stack.push(Item::Post {
                                    method: m.name.clone(),
                                    task: name.clone(),
                                    cnf: m.post.clone(),
                                    env: new_env.clone(),
                                });
                            }
                            for st in m.subtasks.iter().rev() {
                                stack.push(Item::Task {
                                    name: st.name.clone(),
                                    env: rename(&new_env, st),
                                    parent: Some(u.clone()),
                                });
                            }
                            if self.solve(stack, depth + 1)? {
                                done = true;
                                break 'methods;
                            }
                            stack.truncate(len);
                            fails.push(MethodFailure {
                                method: m.name.clone(),
                                reason: "subtasks failed".into(),
                                clause: None,
                            });
                        }
                    }
                    if !done {
                        self.record(depth, task_label(name, env), fails);
                    }
                    done
                } else {
                    self.record(depth, task_label(name, env), Vec::new());
                    false
                }
            }
        };
        if !ok {
            stack.push(item);
        }
        Ok(ok)
    }

    fn apply_operator(
        &mut self,
        op: &Operator,
        env: &Env,
        parent: &Option<Rc<Use>>,
        stack: &mut Vec<Item>,
        depth: usize,
    ) -> Result<bool, Stop> {
        let pre = clauses_to_satisfy(&op.pre, &env.b, &env.atts);
        let mut sols = Vec::new();
        let mut worst = None;
        satisfy(&self.state, &pre.0, 0, &env.b, &mut sols, &mut worst);
        let mut fails = Vec::new();
        if sols.is_empty() {
            fails.push(MethodFailure {
                method: op.name.clone(),
                reason: "precondition".into(),
                clause: worst_text(&pre, worst),
            });
        }
        for b in sols {
            let gpre = expand_cnf(&op.pre, &b, &env.atts);
            let gpost = expand_cnf(&op.post, &b, &env.atts);
            let add = expand_lits(&op.add, &b, &env.atts);
            let del = expand_lits(&op.del, &b, &env.atts);
            let (Some(add_a), Some(del_a)) = (ground_atoms(&add), ground_atoms(&del)) else {
                fails.push(MethodFailure {
                    method: op.name.clone(),
                    reason: "unbound variable in".into(),
                    clause: first_unbound(&Cnf::default(), &[&add, &del]),
                });
                continue;
            };
            if !is_ground(&gpre) || !is_ground(&gpost) {
                let mut c = gpre.clone();
                c.0.extend(gpost.0.iter().cloned());
                fails.push(MethodFailure {
                    method: op.name.clone(),
                    reason: "unbound variable in".into(),
                    clause: first_unbound(&c, &[]),
                });
                continue;
            }
            let mark = self.trail.len();
            for a in &del_a {
                if self.state.holds(a) {
                    self.state.remove(a);
                    self.trail.push(Change::Removed(a.clone()));
                }
            }
            for a in &add_a {
                if !self.state.holds(a) {
                    self.state.add(a.clone());
                    self.trail.push(Change::Added(a.clone()));
                }
            }
            if let Some(c) = false_clause(&self.state, &gpost) {
                self.undo(mark);
                fails.push(MethodFailure {
                    method: op.name.clone(),
                    reason: "postcondition".into(),
                    clause: Some(c),
                });
                continue;
            }
            let prim = self.primitive(op, &b, env, parent, gpre, gpost, add_a, del_a);
            let u = match parent {
                Some(u) if !u.skill.is_empty() => u.clone(),
                Some(u) => {
                    self.next_use += 1;
                    Rc::new(Use {
                        skill: op.skill.clone(),
                        method: u.method.clone(),
                        id: self.next_use,
                    })
                }
                None => {
                    self.next_use += 1;
                    Rc::new(Use {
                        skill: op.skill.clone(),
                        method: op.name.clone(),
                        id: self.next_use,
                    })
                }
            };
            self.out.push((prim, u));
            if self.solve(stack, depth + 1)? {
                return Ok(true);
            }
            self.out.pop();
            self.undo(mark);
        }
        if !fails.is_empty() {
            self.record(depth, task_label(&op.name, env), fails);
        }
        Ok(false)
    }

    #[allow(clippy::too_many_arguments)]
    fn primitive(
        &mut self,
        op: &Operator,
        b: &Bindings,
        env: &Env,
        parent: &Option<Rc<Use>>,
        pre: Cnf,
        post: Cnf,
        add: Vec<Atom>,
        del: Vec<Atom>,
    ) -> PlannedPrimitive {
        let vars = self
            .vars_cache
            .entry(op.name.clone())
            .or_insert_with(|| op_vars(op))
            .clone();
        let mut params = BTreeMap::new();
        for v in &vars {
            if let Some(x) = b.get(v) {
                params.insert(v.clone(), x.clone());
            } else if v == ATTACHMENT_VAR && !env.atts.is_empty() {
                params.insert(v.clone(), env.atts.join("+"));
            }
        }
        if vars.iter().any(|v| v == "target")
            && let Some(f) = b.get("feature")
        {
            params.insert("feature".into(), f.clone());
        }
        if let Some(s) = b.get("step") {
            params.insert("step".into(), s.clone());
        }
        let poses = env
            .poses
            .iter()
            .filter(|(_, (var, _))| vars.iter().any(|v| v == var) && b.get(var).is_some())
            .map(|(k, (_, p))| (k.clone(), *p))
            .collect();
        let skill = match parent {
            Some(u) if !u.skill.is_empty() => u.skill.clone(),
            _ => op.skill.clone(),
        };
        PlannedPrimitive {
            index: 0,
            step: self.step,
            skill,
            name: op.name.clone(),
            arm: b.get("arm").cloned().unwrap_or_default(),
            params,
            poses,
            pre,
            post,
            add,
            del,
        }
    }
}

fn rename(env: &Env, st: &Subtask) -> Env {
    if st.bind.is_empty() {
        return env.clone();
    }
    let mut b = (*env.b).clone();
    for (param, arg) in &st.bind {
        match arg {
            Arg::Const(c) => {
                b.insert(param.clone(), c.clone());
            }
            Arg::Var(v) => match env.b.get(v) {
                Some(x) => {
                    b.insert(param.clone(), x.clone());
                }
                None => {
                    b.remove(param);
                }
            },
        }
    }
    Env {
        b: Rc::new(b),
        atts: env.atts.clone(),
        poses: env.poses.clone(),
    }
}

fn env_of(m: &Motion) -> Env {
    Env {
        b: Rc::new(m.bindings.clone()),
        atts: Rc::new(m.attachments.clone()),
        poses: Rc::new(m.poses.clone()),
    }
}

/// Plans the problem's steps with the domain's methods: a task plan, no plan (with the
/// deepest failure), or a limit reached.
pub fn plan_tasks(
    problem: &TaskProblem,
    domain: &Domain,
    limits: &HtnLimits,
) -> Result<TaskPlan, HtnError> {
    let mut s = Search {
        domain,
        limits,
        start: Instant::now(),
        expansions: 0,
        state: problem.initial.clone(),
        trail: Vec::new(),
        out: Vec::new(),
        next_use: 0,
        step: 0,
        best: None,
        vars_cache: BTreeMap::new(),
    };
    let n = problem.steps.len();
    let pos: BTreeMap<usize, usize> = problem
        .steps
        .iter()
        .enumerate()
        .map(|(i, st)| (st.index, i))
        .collect();
    let mut done: Vec<bool> = problem.steps.iter().map(|st| st.done).collect();
    let mut failed: Vec<Option<Failure>> = vec![None; n];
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
                name: m.task.clone(),
                env: env_of(m),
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
            }
            Ok(true) => {
                let mut skills: Vec<SkillUse> = Vec::new();
                let mut last_use = usize::MAX;
                for (mut p, u) in s.out.drain(..) {
                    p.index = primitives.len();
                    if u.id != last_use {
                        skills.push(SkillUse {
                            skill: if u.skill.is_empty() {
                                p.skill.clone()
                            } else {
                                u.skill.clone()
                            },
                            method: u.method.clone(),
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
                for f in failed.iter_mut() {
                    *f = None;
                }
            }
        }
    }
    let missing: Vec<&Atom> = problem.goal.iter().filter(|a| !s.state.holds(a)).collect();
    if let Some(a) = missing.first() {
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
    Ok(TaskPlan {
        mission: problem.mission.clone(),
        tasks,
        primitives,
        initial: problem.initial.clone(),
        goal: problem.goal.clone(),
    })
}
