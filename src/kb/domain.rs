//! Compiles the HTN task planner's [`Domain`] (skill primitives, skills, step tasks and
//! their methods: RDF in ontology/skills.ttl or any --kb file) and a mission's
//! [`TaskProblem`] (the mission plan's steps, grounded with the KB's facts) from the store.
//!
//! # The domain in RDF
//!
//! - an `asm:SkillPrimitive` is an operator: `asm:precondition` / `asm:postcondition`
//!   clauses (CNF, one clause a triple), `asm:addEffect` / `asm:deleteEffect` literals,
//!   `asm:primitiveOf` its skill;
//! - an `asm:Skill` or `asm:StepTask` is a compound task;
//! - an `asm:SkillMethod` is a method of the task it is `asm:methodOf`, tried in
//!   `asm:methodPriority` order, with precondition and postcondition clauses and ordered
//!   `asm:subtasks` ("detect ; pickUp", "openGripper(arm=?helper, part=?held)"); without
//!   subtasks its `asm:usesPrimitive` is its only subtask.
//!
//! Every condition string is parsed here; a malformed one, or a subtask naming nothing,
//! is a `bad-condition` error located in the file (and line, when the literal can be
//! found in it) that wrote it.
//!
//! # The problem's facts
//!
//! Initial state (predicates used by the methods' preconditions): `part(p)`,
//! `is-<category>(p)` for each class of `p` below `asm:Part` (kebab case of the local
//! name: `is-screw`, `is-elastic-part`, `is-screw0`), `has-<feature class>(p)`,
//! `fits-into(p, q)` (asm:fitsInto), `at-station(p, station-p)` and
//! `camera-aimed(station-p)` for parts not yet used, `arm(a)` and `gripper-empty(a)` for
//! each `asm:Arm` (`left`, `right`: the local name without `Arm`),
//! `applicable(a, prim)` (asm:applicableSkill), `attachment-type(a, t)`,
//! `stability-dependent(a)`, `assigned-arm(motion, arm)`, `must-hold(p)`, and
//! `attached(a)` for attachments already made. Goal: `attached(a)` for every attachment.
//!
//! # Grounding
//!
//! A mission step becomes motions: an attach step one `attachMotion` per moving part (in
//! the step's attachment order), with `?part` the moving part, `?target` its first
//! passive part, `?feature` the target's feature that the attachment type uses (screwing:
//! a threaded hole, then a through hole; insertion: bore, through hole, slot, threaded
//! hole; mounting: groove; placing and gluing: the top planar face; otherwise first by IRI), `?station` the
//! part's tray and `?attachment` the motion's attachments. A place step puts each of its
//! parts onto the next in the motion order of the attach step it prepares (the last part
//! is the base): C on D. The motion's arm is `asm:assignedArm` of its first attachment (a
//! placement: of the step it prepares). In a stability-dependent step, a moving part that
//! a later motion of the step works on is `must-hold` (held by its arm while the other
//! arm works).
//!
//! Poses (`Isometry3`, mm): `station` and `grasp` are the part's tray, `target` is the
//! target's `asm:placement` composed with its feature's `asm:pose`. Defaults where the KB
//! has none: trays on a grid in front of the task plane (part `i` of the mission at
//! x = 100 (i mod 6), y = -400 - 100 (i div 6), z = 0, identity rotation); a part without
//! `asm:placement` sits at the assembly origin; a feature without a pose at its part's origin.

use std::cmp::Ordering;
use std::collections::{BTreeMap, BTreeSet};

use crate::fxhash::{FxHashMap, FxHashSet};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use oxigraph::model::{NamedNode, NamedOrBlankNode, Term, Triple};

use super::{KnowledgeBase, local_name};
use crate::diag::Location;
use crate::htn::{
    CompoundTask, Domain, HtnError, Method, Motion, Operator, ProblemStep, Subtask, TaskProblem,
};
use crate::logic::{Arg, Atom, Bindings, Clause, Cnf, Literal, State, parse_clause};
use crate::mission_planner::{EdgeReason, MissionPlan, StepKind};
use crate::vocab;

fn asm(l: &str) -> String {
    vocab::asm(l)
}

fn text(t: &Option<Term>) -> Option<String> {
    match t {
        Some(Term::NamedNode(n)) => Some(n.as_str().to_string()),
        Some(Term::Literal(l)) => Some(l.value().to_string()),
        Some(Term::BlankNode(b)) => Some(format!("_:{}", b.as_str())),
        _ => None,
    }
}

/// A term as [`text`] gives it.
fn term_text(t: &Term) -> String {
    match t {
        Term::NamedNode(n) => n.as_str().to_string(),
        Term::Literal(l) => l.value().to_string(),
        Term::BlankNode(b) => format!("_:{}", b.as_str()),
    }
}

/// SPARQL's ORDER BY order of terms: blank nodes, then IRIs, then literals; IRIs and
/// blank nodes by their strings, literals by value, datatype and language (SPARQL
/// compares numeric and date literals by value: these keys are IRIs in the KB).
fn term_cmp(a: &Term, b: &Term) -> Ordering {
    fn rank(t: &Term) -> u8 {
        match t {
            Term::BlankNode(_) => 0,
            Term::NamedNode(_) => 1,
            Term::Literal(_) => 2,
        }
    }
    match (a, b) {
        (Term::BlankNode(x), Term::BlankNode(y)) => x.as_str().cmp(y.as_str()),
        (Term::NamedNode(x), Term::NamedNode(y)) => x.as_str().cmp(y.as_str()),
        (Term::Literal(x), Term::Literal(y)) => {
            (x.value(), x.datatype(), x.language()).cmp(&(y.value(), y.datatype(), y.language()))
        }
        _ => rank(a).cmp(&rank(b)),
    }
}

fn store_err(e: impl std::fmt::Display) -> HtnError {
    HtnError::Problem(e.to_string())
}

fn subject_of(t: &Term) -> Option<NamedOrBlankNode> {
    match t {
        Term::NamedNode(n) => Some(n.clone().into()),
        Term::BlankNode(b) => Some(b.clone().into()),
        Term::Literal(_) => None,
    }
}

/// `?c rdfs:subClassOf* <root>`: the root and every class below it.
fn subclasses(kb: &KnowledgeBase, root: &str) -> Result<FxHashSet<Term>, HtnError> {
    let sub = NamedNode::new_unchecked(vocab::RDFS_SUBCLASS_OF);
    let root: Term = NamedNode::new_unchecked(root).into();
    let mut seen = FxHashSet::from_iter([root.clone()]);
    let mut todo = vec![root];
    while let Some(c) = todo.pop() {
        for q in kb
            .store
            .quads_for_pattern(None, Some(sub.as_ref()), Some(c.as_ref()), None)
        {
            let x: Term = q.map_err(store_err)?.subject.into();
            if seen.insert(x.clone()) {
                todo.push(x);
            }
        }
    }
    Ok(seen)
}

/// `[x, y, z, qx, qy, qz, qw]` of one solution of [`pose_pattern`], as [`text`] gives
/// them.
type PoseRow = Vec<Option<String>>;

/// A feature's classes, each with the feature's pose rows.
type FeatureRows = Vec<(Term, Vec<PoseRow>)>;

/// A feature's classes at or below asm:Feature (one per `?f a ?fc` quad), each with the
/// rows of `OPTIONAL { ?f asm:pose ?n . POSE(?n) }` (one row of unbound values when
/// there is none).
fn feature_rows(
    kb: &KnowledgeBase,
    f: &Term,
    classes: &FxHashSet<Term>,
) -> Result<FeatureRows, HtnError> {
    let Some(fs) = subject_of(f) else {
        return Ok(Vec::new());
    };
    let (rdf_type, pose) = (vocab::RDF_TYPE, asm("pose"));
    let mut types = Vec::new();
    let mut poses = Vec::new();
    for q in kb
        .store
        .quads_for_pattern(Some(fs.as_ref()), None, None, None)
    {
        let q = q.map_err(store_err)?;
        if q.predicate.as_str() == rdf_type {
            if classes.contains(&q.object) {
                types.push(q.object);
            }
        } else if q.predicate.as_str() == pose
            && let Some(n) = subject_of(&q.object)
        {
            poses.extend(pose_rows(kb, &n)?);
        }
    }
    if poses.is_empty() {
        poses.push(vec![None; 7]);
    }
    Ok(types.into_iter().map(|t| (t, poses.clone())).collect())
}

/// The solutions of [`pose_pattern`] for one node: `[x, y, z, qx, qy, qz, qw]` as
/// [`text`] gives them (the rotation's components optional).
fn pose_rows(kb: &KnowledgeBase, n: &NamedOrBlankNode) -> Result<Vec<PoseRow>, HtnError> {
    const KEYS: [&str; 7] = ["x", "y", "z", "qx", "qy", "qz", "qw"];
    let mut vals: [Vec<Option<String>>; 7] = Default::default();
    for q in kb
        .store
        .quads_for_pattern(Some(n.as_ref()), None, None, None)
    {
        let q = q.map_err(store_err)?;
        if let Some(i) = q
            .predicate
            .as_str()
            .strip_prefix(vocab::ASM)
            .and_then(|l| KEYS.iter().position(|k| *k == l))
        {
            vals[i].push(Some(term_text(&q.object)));
        }
    }
    let mut rows: Vec<PoseRow> = vec![Vec::new()];
    for (i, v) in vals.iter_mut().enumerate() {
        if v.is_empty() && i >= 3 {
            v.push(None);
        }
        rows = rows
            .iter()
            .flat_map(|r| {
                v.iter().map(move |x| {
                    let mut r = r.clone();
                    r.push(x.clone());
                    r
                })
            })
            .collect();
    }
    Ok(rows)
}

fn rows(kb: &KnowledgeBase, q: &str) -> Result<Vec<Vec<Option<String>>>, HtnError> {
    let r = kb.select(q).map_err(|e| HtnError::Problem(e.to_string()))?;
    Ok(r.iter().map(|row| row.iter().map(text).collect()).collect())
}

/// Kebab case of a local name: `ElasticPart` -> `elastic-part`.
pub fn kebab(name: &str) -> String {
    let mut s = String::new();
    let mut prev_lower = false;
    for c in name.chars() {
        if c.is_uppercase() {
            if prev_lower {
                s.push('-');
            }
            s.extend(c.to_lowercase());
            prev_lower = false;
        } else {
            s.push(c);
            prev_lower = c.is_lowercase() || c.is_ascii_digit();
        }
    }
    s
}

/// Where a literal was written: the file of its graph, and the line and column of its
/// first occurrence in that file when the file can be read.
fn locate(kb: &KnowledgeBase, graph: Option<&str>, literal: &str) -> Option<Location> {
    let src = kb
        .sources()
        .iter()
        .find(|s| Some(s.graph.as_str()) == graph)?;
    let path = graph
        .and_then(|g| g.strip_prefix("file://"))
        .map(std::path::PathBuf::from)
        .filter(|p| p.exists())
        .unwrap_or_else(|| std::path::PathBuf::from(&src.display));
    let Ok(content) = std::fs::read_to_string(&path) else {
        return Some(Location::file_only(&src.display));
    };
    let needle = format!("\"{literal}\"");
    match content.find(&needle) {
        Some(at) => {
            let before = &content[..at];
            let line = before.matches('\n').count() + 1;
            let col = before
                .rsplit('\n')
                .next()
                .map(|l| l.chars().count())
                .unwrap_or(0)
                + 2;
            Some(Location::new(&src.display, line, col))
        }
        None => Some(Location::file_only(&src.display)),
    }
}

/// Parses `name` or `name(param=?var, param=const, ...)`.
fn parse_subtask(s: &str) -> Result<Subtask, String> {
    let s = s.trim();
    let ident_ok = |x: &str| {
        !x.is_empty()
            && x.chars()
                .all(|c| c.is_alphanumeric() || matches!(c, '-' | '_' | '.'))
    };
    let (name, rest) = match s.find('(') {
        Some(i) => (&s[..i], Some(&s[i + 1..])),
        None => (s, None),
    };
    let name = name.trim();
    if !ident_ok(name) {
        return Err(format!("`{s}` is not a task name"));
    }
    let mut bind = Vec::new();
    if let Some(rest) = rest {
        let inner = rest
            .trim_end()
            .strip_suffix(')')
            .ok_or_else(|| format!("`{s}`: expected `)` at the end"))?;
        for part in inner.split(',').filter(|p| !p.trim().is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("`{}`: expected `param=?var`", part.trim()))?;
            let (k, v) = (k.trim(), v.trim());
            let arg = match v.strip_prefix('?') {
                Some(var) if ident_ok(var) => Arg::Var(var.to_string()),
                None if ident_ok(v) => Arg::Const(v.to_string()),
                _ => return Err(format!("`{v}` is not a variable or a name")),
            };
            if !ident_ok(k) {
                return Err(format!("`{k}` is not a parameter name"));
            }
            bind.push((k.to_string(), arg));
        }
    }
    Ok(Subtask {
        name: name.to_string(),
        bind,
    })
}

#[derive(Default)]
struct Conds {
    pre: Vec<Clause>,
    post: Vec<Clause>,
    add: Vec<Literal>,
    del: Vec<Literal>,
    subtasks: Option<Vec<Subtask>>,
    graph: Option<String>,
}

/// Compiles the planning domain from the KB; reports every malformed condition.
pub fn load_domain(kb: &KnowledgeBase) -> Result<Domain, Vec<HtnError>> {
    let mut errors = Vec::new();
    let q = format!(
        "SELECT ?s ?p ?o ?g WHERE {{ GRAPH ?g {{ ?s ?p ?o }} VALUES ?p {{ <{}> <{}> <{}> <{}> <{}> }} }} ORDER BY ?s ?p ?o",
        asm("precondition"),
        asm("postcondition"),
        asm("addEffect"),
        asm("deleteEffect"),
        asm("subtasks")
    );
    let mut conds: BTreeMap<String, Conds> = BTreeMap::new();
    let all = rows(kb, &q).map_err(|e| vec![e])?;
    for r in &all {
        let (Some(s), Some(p), Some(o)) = (&r[0], &r[1], &r[2]) else {
            continue;
        };
        let c = conds.entry(s.clone()).or_default();
        if c.graph.is_none() {
            c.graph = r[3].clone();
        }
        let what = local_name(p).to_string();
        let bad = |message: String| HtnError::BadCondition {
            subject: vocab::compact(s, None),
            what: what.clone(),
            text: o.clone(),
            message,
            location: locate(kb, r[3].as_deref(), o).map(Box::new),
        };
        match what.as_str() {
            "subtasks" => {
                let mut list = Vec::new();
                for part in o.split(';') {
                    match parse_subtask(part) {
                        Ok(st) => list.push(st),
                        Err(m) => errors.push(bad(m)),
                    }
                }
                c.subtasks = Some(list);
            }
            _ => match parse_clause(o) {
                Err(e) => errors.push(bad(format!("column {}: {}", e.column, e.message))),
                Ok(cl) => match what.as_str() {
                    "precondition" => c.pre.push(cl),
                    "postcondition" => c.post.push(cl),
                    _ if cl.0.len() != 1 => {
                        errors.push(bad("an effect is one literal, not a disjunction".into()))
                    }
                    "addEffect" => c.add.extend(cl.0),
                    _ => c.del.extend(cl.0),
                },
            },
        }
    }
    let mut domain = Domain::default();
    let q = format!(
        "SELECT ?p ?skill WHERE {{ ?p a <{}> . OPTIONAL {{ ?p <{}> ?skill }} }} ORDER BY ?p ?skill",
        asm("SkillPrimitive"),
        asm("primitiveOf")
    );
    for r in rows(kb, &q).map_err(|e| vec![e])? {
        let Some(p) = &r[0] else { continue };
        let name = local_name(p).to_string();
        if domain.operators.contains_key(&name) {
            continue;
        }
        let c = conds.get(p);
        domain.operators.insert(
            name.clone(),
            Operator {
                name,
                skill: r[1].as_deref().map(local_name).unwrap_or("").to_string(),
                pre: Cnf(c.map(|c| c.pre.clone()).unwrap_or_default()),
                post: Cnf(c.map(|c| c.post.clone()).unwrap_or_default()),
                add: c.map(|c| c.add.clone()).unwrap_or_default(),
                del: c.map(|c| c.del.clone()).unwrap_or_default(),
                source: c
                    .and_then(|c| c.graph.as_deref())
                    .and_then(|g| kb.sources().iter().find(|s| s.graph == g))
                    .map(|s| Location::file_only(&s.display)),
            },
        );
    }
    let q = format!(
        "SELECT ?t ?k WHERE {{ {{ ?t a <{}> BIND(1 AS ?k) }} UNION {{ ?t a <{}> BIND(0 AS ?k) }} }} ORDER BY ?t",
        asm("Skill"),
        asm("StepTask")
    );
    for r in rows(kb, &q).map_err(|e| vec![e])? {
        let Some(t) = &r[0] else { continue };
        let name = local_name(t).to_string();
        let is_skill = r[1].as_deref() == Some("1");
        let e = domain.tasks.entry(name.clone()).or_insert(CompoundTask {
            name,
            is_skill,
            methods: Vec::new(),
        });
        e.is_skill |= is_skill;
    }
    let q = format!(
        "SELECT ?m ?t ?prio ?prim WHERE {{ ?m a <{}> ; <{}> ?t . OPTIONAL {{ ?m <{}> ?prio }} OPTIONAL {{ ?m <{}> ?prim }} }} ORDER BY ?m",
        asm("SkillMethod"),
        asm("methodOf"),
        asm("methodPriority"),
        asm("usesPrimitive")
    );
    let mut seen = BTreeSet::new();
    for r in rows(kb, &q).map_err(|e| vec![e])? {
        let (Some(m), Some(t)) = (&r[0], &r[1]) else {
            continue;
        };
        if !seen.insert((m.clone(), t.clone())) {
            continue;
        }
        let c = conds.get(m);
        let subtasks = match c.and_then(|c| c.subtasks.clone()) {
            Some(s) => s,
            None => r[3]
                .as_deref()
                .map(|p| {
                    vec![Subtask {
                        name: local_name(p).to_string(),
                        bind: Vec::new(),
                    }]
                })
                .unwrap_or_default(),
        };
        let task = local_name(t).to_string();
        let method = Method {
            name: local_name(m).to_string(),
            task: task.clone(),
            priority: r[2]
                .as_deref()
                .and_then(|p| p.parse().ok())
                .unwrap_or(i64::MAX),
            pre: Cnf(c.map(|c| c.pre.clone()).unwrap_or_default()),
            subtasks,
            post: Cnf(c.map(|c| c.post.clone()).unwrap_or_default()),
            source: c
                .and_then(|c| c.graph.as_deref())
                .and_then(|g| kb.sources().iter().find(|s| s.graph == g))
                .map(|s| Location::file_only(&s.display)),
        };
        domain
            .tasks
            .entry(task.clone())
            .or_insert(CompoundTask {
                name: task,
                is_skill: false,
                methods: Vec::new(),
            })
            .methods
            .push(method);
    }
    // every subtask must name an operator or a compound task
    for t in domain.tasks.values() {
        for m in &t.methods {
            for st in &m.subtasks {
                if !domain.operators.contains_key(&st.name) && !domain.tasks.contains_key(&st.name)
                {
                    let iri = conds
                        .keys()
                        .find(|k| local_name(k) == m.name)
                        .cloned()
                        .unwrap_or_else(|| m.name.clone());
                    let c = conds.get(&iri);
                    let text = all
                        .iter()
                        .find(|r| {
                            r[0].as_deref() == Some(iri.as_str())
                                && r[1].as_deref() == Some(asm("subtasks").as_str())
                        })
                        .and_then(|r| r[2].clone())
                        .unwrap_or_else(|| st.name.clone());
                    errors.push(HtnError::BadCondition {
                        subject: vocab::compact(&iri, None),
                        what: "subtasks".into(),
                        text: text.clone(),
                        message: format!(
                            "`{}` is neither a skill primitive nor a compound task (asm:Skill, asm:StepTask)",
                            st.name
                        ),
                        location: locate(kb, c.and_then(|c| c.graph.as_deref()), &text)
                            .or_else(|| m.source.clone())
                            .map(Box::new),
                    });
                }
            }
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    domain.sort_methods();
    Ok(domain)
}

fn atom(name: &str, args: &[&str]) -> Atom {
    Atom {
        name: name.to_string(),
        args: args.iter().map(|a| a.to_string()).collect(),
    }
}

fn num(x: &Option<String>) -> Option<f64> {
    x.as_deref().and_then(|v| v.parse().ok())
}

fn pose_of(r: &[Option<String>]) -> Option<Isometry3<f64>> {
    let (x, y, z) = (num(&r[0])?, num(&r[1])?, num(&r[2])?);
    let (qx, qy, qz, qw) = (
        num(&r[3]).unwrap_or(0.0),
        num(&r[4]).unwrap_or(0.0),
        num(&r[5]).unwrap_or(0.0),
        num(&r[6]).unwrap_or(1.0),
    );
    let q = Quaternion::new(qw, qx, qy, qz);
    let rot = if q.norm() > 1e-12 {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    };
    Some(Isometry3::from_parts(Translation3::new(x, y, z), rot))
}

fn pose_pattern(node: &str) -> String {
    format!(
        "{node} <{x}> ?x ; <{y}> ?y ; <{z}> ?z . OPTIONAL {{ {node} <{qx}> ?qx }} OPTIONAL {{ {node} <{qy}> ?qy }} OPTIONAL {{ {node} <{qz}> ?qz }} OPTIONAL {{ {node} <{qw}> ?qw }}",
        x = asm("x"),
        y = asm("y"),
        z = asm("z"),
        qx = asm("qx"),
        qy = asm("qy"),
        qz = asm("qz"),
        qw = asm("qw")
    )
}

/// The default tray of the `i`-th part of the mission (see the module docs).
pub fn default_station_pose(i: usize) -> Isometry3<f64> {
    Isometry3::translation(100.0 * (i % 6) as f64, -400.0 - 100.0 * (i / 6) as f64, 0.0)
}

/// Which feature classes of the target an attachment type uses, in preference order.
fn feature_preference(kind: Option<&str>) -> &'static [&'static str] {
    match kind {
        Some("screwing") | Some("unscrewing") => &["ThreadedHole", "ThroughHole"],
        Some("cylindricalInsertion") | Some("extraction") => &[
            "Bore",
            "ThroughHole",
            "Slot",
            "ThreadedHole",
            "ShaftTip",
            "CylindricalBody",
            "Thread",
        ],
        Some("mounting") | Some("dismounting") => &["Groove"],
        _ => &["PlanarFace"],
    }
}

#[derive(Clone)]
struct PartFacts {
    feats: Vec<(String, String, Isometry3<f64>)>,
    placement: Option<Isometry3<f64>>,
}

#[derive(Clone)]
struct AttFacts {
    moving: Option<String>,
    passive: Vec<String>,
    kind: Option<String>,
    arm: Option<String>,
}

/// Builds the planning problem for `plan` from the KB's mission facts (the KB must have
/// the mission loaded and the rules materialized: asm:applicableSkill, asm:assignedArm,
/// asm:attachmentType, asm:fitsInto, rdf:type closure). Equal to
/// `task_facts(kb)?.problem(plan)`.
pub fn task_problem(kb: &KnowledgeBase, plan: &MissionPlan) -> Result<TaskProblem, HtnError> {
    task_facts(kb)?.problem(plan)
}

/// What the task problem needs from the KB, read once: the facts that do not depend on
/// the mission plan, the parts' features and placements, the attachments' moving and
/// passive parts, types and arms. [`TaskFacts::problem`] then builds the task problem of
/// any mission plan (a replan) without touching the KB.
///
/// The parts' categories and features and the attachments' facts (one triple each per
/// part or attachment: most of the reading at scale) are read by scanning the store's
/// quads, as SPARQL over the union graph would give them (a row per quad, in the order
/// of its ORDER BY where the order matters); placements, fits, arms and stability groups
/// by SPARQL queries. The scans were queries once (sorting 65,000 rows by decoded terms
/// took most of the 2 s of this function at 10,000 parts); a unit test checks that both
/// give the same task problems.
#[derive(Clone)]
pub struct TaskFacts {
    mission: String,
    /// Attachment ids of the mission, in file order (the goal).
    attachments: Vec<String>,
    /// The plan-independent initial facts.
    base: State,
    parts: BTreeMap<String, PartFacts>,
    atts: BTreeMap<String, AttFacts>,
    stable: BTreeSet<String>,
    /// Part ids in mission order, with their station poses.
    stations: Vec<(String, Isometry3<f64>)>,
}

/// The rows [`task_facts`] reads per part and per attachment. Features and attachment
/// facts come in the order of their SPARQL form's ORDER BY within each part or
/// attachment (the assembly of [`TaskFacts`] depends on it); categories in any order.
struct FactRows {
    /// `?p asm:partId ?id ; a ?c . ?c rdfs:subClassOf* asm:Part` ORDER BY ?p ?c: (part
    /// id, class IRI).
    categories: Vec<(String, String)>,
    /// `?p asm:partId ?id ; asm:hasFeature ?f . ?f a ?fc . ?fc rdfs:subClassOf*
    /// asm:Feature . OPTIONAL { ?f asm:pose ?n . POSE(?n) }` ORDER BY ?p ?f ?fc: (part
    /// id, feature IRI, feature class IRI, pose row).
    features: Vec<(String, String, String, PoseRow)>,
    /// `?a asm:attachmentId ?id ; ?p ?o . VALUES ?p { applicableSkill assignedArm
    /// attachmentType movingPart involves }` ORDER BY ?a ?p ?o: (attachment IRI,
    /// predicate's local name, object).
    attachments: Vec<(String, String, String)>,
}

/// Reads the [`TaskFacts`] of the KB's mission.
pub fn task_facts(kb: &KnowledgeBase) -> Result<TaskFacts, HtnError> {
    let info = mission_info(kb)?;
    let id_of = id_in(&info.namespace);
    let read = scan_rows(kb, &id_of)?;
    assemble(kb, &info, read)
}

fn mission_info(kb: &KnowledgeBase) -> Result<super::MissionInfo, HtnError> {
    kb.mission()
        .cloned()
        .ok_or_else(|| HtnError::Problem("no mission is loaded in the KB".into()))
}

/// A mission IRI's id: the IRI without the mission's namespace (else its local name).
fn id_in(ns: &str) -> impl Fn(&str) -> String + '_ {
    move |iri: &str| iri.strip_prefix(ns).unwrap_or(local_name(iri)).to_string()
}

/// The [`FactRows`] by scanning the store's quads (a sort in Rust where the order
/// matters), as SPARQL over the union graph would give them.
fn scan_rows(kb: &KnowledgeBase, id_of: &dyn Fn(&str) -> String) -> Result<FactRows, HtnError> {
    let mut categories = Vec::new();
    // the mission's parts (subjects of asm:partId) and their categories: classes at or
    // below asm:Part
    let subjects = |p: &str| -> Result<Vec<NamedOrBlankNode>, HtnError> {
        let p = NamedNode::new_unchecked(asm(p));
        let mut seen = FxHashSet::default();
        let mut out = Vec::new();
        for q in kb
            .store
            .quads_for_pattern(None, Some(p.as_ref()), None, None)
        {
            let q = q.map_err(store_err)?;
            if seen.insert(q.subject.clone()) {
                out.push(q.subject);
            }
        }
        Ok(out)
    };
    let rdf_type = NamedNode::new_unchecked(vocab::RDF_TYPE);
    let has_feature = NamedNode::new_unchecked(asm("hasFeature"));
    let part_classes = subclasses(kb, &asm("Part"))?;
    // each part's types and features, one scan of its triples
    let mut part_nodes: Vec<(String, Vec<Term>)> = Vec::new();
    for p in subjects("partId")? {
        let pid = id_of(&term_text(&p.clone().into()));
        let mut feats = Vec::new();
        for q in kb
            .store
            .quads_for_pattern(Some(p.as_ref()), None, None, None)
        {
            let q = q.map_err(store_err)?;
            if q.predicate == rdf_type {
                if part_classes.contains(&q.object) {
                    categories.push((pid.clone(), q.object));
                }
            } else if q.predicate == has_feature {
                feats.push(q.object);
            }
        }
        part_nodes.push((pid, feats));
    }
    let categories = categories
        .into_iter()
        .map(|(p, c)| (p, term_text(&c)))
        .collect();
    // features with their poses, per part in SPARQL order of (feature, class): `?p
    // asm:partId ?id ; asm:hasFeature ?f . ?f a ?fc . ?fc rdfs:subClassOf* asm:Feature .
    // OPTIONAL { ?f asm:pose ?n . POSE(?n) }`
    let feature_classes = subclasses(kb, &asm("Feature"))?;
    let mut features = Vec::new();
    // the classes of a feature (below asm:Feature), each with the feature's pose rows;
    // parts share their types' features, so each is read once
    let mut feature_info: FxHashMap<Term, FeatureRows> = FxHashMap::default();
    for (pid, feats) in &part_nodes {
        let mut found: Vec<(&Term, &Term, &PoseRow)> = Vec::new();
        for f in feats {
            if !feature_info.contains_key(f) {
                let info = feature_rows(kb, f, &feature_classes)?;
                feature_info.insert(f.clone(), info);
            }
        }
        for f in feats {
            for (fc, poses) in &feature_info[f] {
                found.extend(poses.iter().map(|r| (f, fc, r)));
            }
        }
        found.sort_by(|a, b| term_cmp(a.0, b.0).then_with(|| term_cmp(a.1, b.1)));
        features.extend(
            found
                .into_iter()
                .map(|(f, fc, r)| (pid.clone(), term_text(f), term_text(fc), r.clone())),
        );
    }
    // `?a asm:attachmentId ?id ; ?p ?o . VALUES ?p { ... }`, in SPARQL order of
    // (?a, ?p, ?o), a row for each asm:attachmentId of ?a: one scan of each
    // attachment's triples
    let mut att_ids: Vec<(NamedOrBlankNode, usize)> = Vec::new();
    let mut at: FxHashMap<NamedOrBlankNode, usize> = FxHashMap::default();
    let aid = NamedNode::new_unchecked(asm("attachmentId"));
    for q in kb
        .store
        .quads_for_pattern(None, Some(aid.as_ref()), None, None)
    {
        let s = q.map_err(store_err)?.subject;
        match at.get(&s) {
            Some(&i) => att_ids[i].1 += 1,
            None => {
                at.insert(s.clone(), att_ids.len());
                att_ids.push((s, 1));
            }
        }
    }
    drop(at);
    // as `term_cmp`: blank nodes first, each kind by its string
    let node_key = |s: &NamedOrBlankNode| match s {
        NamedOrBlankNode::BlankNode(b) => (0, b.as_str().to_string()),
        NamedOrBlankNode::NamedNode(n) => (1, n.as_str().to_string()),
    };
    att_ids.sort_by_cached_key(|x| node_key(&x.0));
    let mut preds: Vec<NamedNode> = [
        "applicableSkill",
        "assignedArm",
        "attachmentType",
        "movingPart",
        "involves",
    ]
    .iter()
    .map(|l| NamedNode::new_unchecked(asm(l)))
    .collect();
    preds.sort_by(|a, b| a.as_str().cmp(b.as_str()));
    let mut attachments: Vec<(String, String, String)> = Vec::new();
    let mut rows_of: Vec<(usize, Term)> = Vec::new();
    for (s, n) in &att_ids {
        rows_of.clear();
        for q in kb
            .store
            .quads_for_pattern(Some(s.as_ref()), None, None, None)
        {
            let q = q.map_err(store_err)?;
            if let Some(k) = preds.iter().position(|p| *p == q.predicate) {
                rows_of.push((k, q.object));
            }
        }
        rows_of.sort_by(|x, y| x.0.cmp(&y.0).then_with(|| term_cmp(&x.1, &y.1)));
        let a = term_text(&s.clone().into());
        for (k, o) in &rows_of {
            let (p, o) = (local_name(preds[*k].as_str()).to_string(), term_text(o));
            for _ in 0..*n {
                attachments.push((a.clone(), p.clone(), o.clone()));
            }
        }
    }
    Ok(FactRows {
        categories,
        features,
        attachments,
    })
}

/// [`TaskFacts`] from the KB's mission, its [`FactRows`] (`read`) and the small queries
/// (placements, fits, arms, stability groups).
fn assemble(
    kb: &KnowledgeBase,
    info: &super::MissionInfo,
    read: FactRows,
) -> Result<TaskFacts, HtnError> {
    let id_of = id_in(&info.namespace);
    let mut state = State::default();
    for (p, c) in &read.categories {
        state.add(atom(&format!("is-{}", kebab(local_name(c))), &[p]));
    }
    let mut parts: BTreeMap<String, PartFacts> = BTreeMap::new();
    for (id, _) in &info.parts {
        state.add(atom("part", &[id]));
        parts.insert(
            id.clone(),
            PartFacts {
                feats: Vec::new(),
                placement: None,
            },
        );
    }
    for (p, f, fc, r) in &read.features {
        state.add(atom(&format!("has-{}", kebab(local_name(fc))), &[p]));
        if let Some(pf) = parts.get_mut(p) {
            let pose = pose_of(r).unwrap_or_else(Isometry3::identity);
            let e = (local_name(f).to_string(), local_name(fc).to_string(), pose);
            if !pf.feats.contains(&e) {
                pf.feats.push(e);
            }
        }
    }
    // placements
    let q = format!(
        "SELECT ?x ?y ?z ?qx ?qy ?qz ?qw ?p WHERE {{ ?p <{pid}> ?id ; <{pl}> ?n . {pat} }}",
        pid = asm("partId"),
        pl = asm("placement"),
        pat = pose_pattern("?n")
    );
    for r in rows(kb, &q)? {
        let Some(p) = &r[7] else { continue };
        if let (Some(pf), Some(pose)) = (parts.get_mut(&id_of(p)), pose_of(&r[0..7])) {
            pf.placement.get_or_insert(pose);
        }
    }
    // fits-into
    let q = format!(
        "SELECT ?p ?q WHERE {{ ?p <{fi}> ?q . ?p <{pid}> ?a . ?q <{pid}> ?b }}",
        fi = asm("fitsInto"),
        pid = asm("partId")
    );
    for r in rows(kb, &q)? {
        if let (Some(p), Some(q)) = (&r[0], &r[1]) {
            state.add(atom("fits-into", &[&id_of(p), &id_of(q)]));
        }
    }
    // arms
    let q = format!("SELECT ?a WHERE {{ ?a a <{}> }} ORDER BY ?a", asm("Arm"));
    let mut arms = Vec::new();
    for r in rows(kb, &q)? {
        if let Some(a) = &r[0] {
            let l = local_name(a);
            let name = l.strip_suffix("Arm").filter(|s| !s.is_empty()).unwrap_or(l);
            arms.push((a.clone(), name.to_string()));
            state.add(atom("arm", &[name]));
            state.add(atom("gripper-empty", &[name]));
        }
    }
    let arm_name = |iri: &str| {
        arms.iter()
            .find(|(a, _)| a == iri)
            .map(|(_, n)| n.clone())
            .unwrap_or_else(|| local_name(iri).to_string())
    };
    // attachments
    let mut atts: BTreeMap<String, AttFacts> = BTreeMap::new();
    for a in &info.attachments {
        atts.insert(
            a.clone(),
            AttFacts {
                moving: None,
                passive: Vec::new(),
                kind: None,
                arm: None,
            },
        );
    }
    let involves = NamedNode::new_unchecked(asm("involves"));
    let prov = kb.mission_provenance();
    let mut passive_loc: FxHashMap<(String, String), Option<Location>> = FxHashMap::default();
    for (a_iri, p, o) in &read.attachments {
        let a = id_of(a_iri);
        let Some(f) = atts.get_mut(&a) else { continue };
        match p.as_str() {
            "applicableSkill" => state.add(atom("applicable", &[&a, local_name(o)])),
            "assignedArm" => {
                let n = arm_name(o);
                f.arm.get_or_insert(n);
            }
            "attachmentType" => {
                state.add(atom("attachment-type", &[&a, local_name(o)]));
                f.kind.get_or_insert(local_name(o).to_string());
            }
            "movingPart" => f.moving = Some(id_of(o)),
            _ => {
                f.passive.push(id_of(o));
                let t = Triple::new(
                    NamedNode::new_unchecked(a_iri.clone()),
                    involves.clone(),
                    NamedNode::new_unchecked(o.clone()),
                );
                passive_loc.insert((a.clone(), id_of(o)), prov.get(&t).cloned());
            }
        }
    }
    for (a, f) in atts.iter_mut() {
        let m = f.moving.clone();
        f.passive.retain(|p| Some(p) != m.as_ref());
        // file order of the mission's part list of this attachment
        f.passive.sort_by_key(|p| {
            passive_loc
                .get(&(a.clone(), p.clone()))
                .cloned()
                .flatten()
                .map(|l| (l.line, l.column))
                .unwrap_or((usize::MAX, 0))
        });
    }
    // stability groups
    let q = format!(
        "SELECT ?a WHERE {{ ?g a <{sg}> ; <{gm}> ?x . ?x <{aid}> ?id BIND(?x AS ?a) }}",
        sg = asm("StabilityGroup"),
        gm = asm("groupMember"),
        aid = asm("attachmentId")
    );
    let mut stable = BTreeSet::new();
    for r in rows(kb, &q)? {
        if let Some(a) = &r[0] {
            let a = id_of(a);
            state.add(atom("stability-dependent", &[&a]));
            stable.insert(a);
        }
    }
    let mut stations = Vec::with_capacity(info.parts.len());
    for (i, (id, _)) in info.parts.iter().enumerate() {
        let st = format!("station-{id}");
        stations.push((id.clone(), default_station_pose(i)));
        // where a part is put back when an attachment of it is undone
        state.add(atom("home-station", &[id, &st]));
        state.add(atom("camera-aimed", &[&st]));
    }
    Ok(TaskFacts {
        mission: info.name.clone(),
        attachments: info.attachments.clone(),
        base: state,
        parts,
        atts,
        stable,
        stations,
    })
}

impl TaskFacts {
    /// The task problem of `plan` (a plan of this mission: its steps name only the
    /// mission's attachments).
    pub fn problem(&self, plan: &MissionPlan) -> Result<TaskProblem, HtnError> {
        let TaskFacts {
            parts,
            atts,
            stable,
            ..
        } = self;
        let mut state = self.base.clone();
        // which parts the done steps used
        let mut used = BTreeSet::new();
        for st in plan.steps.iter() {
            let done_atts: Vec<&String> = if st.done {
                st.attachments.iter().collect()
            } else {
                st.done_attachments.iter().collect()
            };
            for a in done_atts {
                if st.kind != StepKind::Undo {
                    state.add(atom("attached", &[a]));
                }
                if let Some(m) = atts.get(a).and_then(|f| f.moving.clone()) {
                    used.insert(m);
                }
            }
            if st.done && st.kind == StepKind::Place {
                used.extend(st.parts.iter().cloned());
            }
        }
        let mut station_pose =
            FxHashMap::with_capacity_and_hasher(self.stations.len(), Default::default());
        for (id, pose) in &self.stations {
            station_pose.insert(id.as_str(), *pose);
            if used.contains(id) {
                // what a motion left partly done is grasped where it is
                state.add(atom("in-assembly", &[id]));
            } else {
                state.add(atom("at-station", &[id, &format!("station-{id}")]));
            }
        }
        // the precedence links into each step, and each step's placement successor
        let mut after_of: Vec<Vec<usize>> = vec![Vec::new(); plan.steps.len()];
        let mut placement_next: FxHashMap<usize, usize> = FxHashMap::default();
        for e in &plan.edges {
            if let Some(v) = after_of.get_mut(e.to) {
                v.push(e.from);
            }
            if e.reasons.iter().any(|r| matches!(r, EdgeReason::Placement)) {
                placement_next.entry(e.from).or_insert(e.to);
            }
        }
        let target_pose = |target: &str, feature: Option<&(String, String, Isometry3<f64>)>| {
            let base = parts
                .get(target)
                .and_then(|p| p.placement)
                .unwrap_or_else(Isometry3::identity);
            match feature {
                Some((_, _, f)) => base * f,
                None => base,
            }
        };
        let pick_feature = |target: &str, kind: Option<&str>| {
            let pf = parts.get(target)?;
            // within a class, the first by IRI; planar faces: the top one (largest z)
            feature_preference(kind).iter().find_map(|c| {
                pf.feats
                    .iter()
                    .filter(|(_, fc, _)| fc == c)
                    .fold(
                        None::<&(String, String, Isometry3<f64>)>,
                        |best, f| match best {
                            Some(b)
                                if c != &"PlanarFace" || b.2.translation.z >= f.2.translation.z =>
                            {
                                Some(b)
                            }
                            _ => Some(f),
                        },
                    )
                    .cloned()
            })
        };
        let make_motion = |task: &str,
                           step: usize,
                           k: usize,
                           part: &str,
                           target: Option<&str>,
                           kind: Option<&str>,
                           attachments: Vec<String>|
         -> Motion {
            let mut b = Bindings::new();
            b.insert("step".into(), format!("s{step}"));
            b.insert("motion".into(), format!("s{step}m{k}"));
            b.insert("part".into(), part.to_string());
            b.insert("station".into(), format!("station-{part}"));
            let mut poses = BTreeMap::new();
            let sp = station_pose
                .get(part)
                .copied()
                .unwrap_or_else(Isometry3::identity);
            poses.insert("station".to_string(), ("station".to_string(), sp));
            poses.insert("grasp".to_string(), ("part".to_string(), sp));
            if let Some(t) = target {
                b.insert("target".into(), t.to_string());
                let f = pick_feature(t, kind);
                if let Some((name, _, _)) = &f {
                    b.insert("feature".into(), name.clone());
                }
                poses.insert(
                    "target".to_string(),
                    ("target".to_string(), target_pose(t, f.as_ref())),
                );
            }
            Motion {
                task: task.to_string(),
                bindings: b,
                attachments,
                poses,
            }
        };
        let mut steps = Vec::new();
        for st in &plan.steps {
            let after: Vec<usize> = after_of.get(st.index).cloned().unwrap_or_default();
            let pending: Vec<String> = st
                .attachments
                .iter()
                .filter(|a| !st.done_attachments.contains(a))
                .cloned()
                .collect();
            for a in &st.attachments {
                if !atts.contains_key(a) {
                    return Err(HtnError::Problem(format!(
                        "step {} names attachment `{a}`, which the KB's mission `{}` does not have",
                        st.index, self.mission
                    )));
                }
            }
            let mut motions = Vec::new();
            let label = match st.kind {
                StepKind::Place => {
                    // the attach step this placement prepares gives the motion order
                    let next = placement_next
                        .get(&st.index)
                        .and_then(|&to| plan.steps.get(to));
                    let mut order: Vec<String> = Vec::new();
                    if let Some(n) = next {
                        for a in &n.attachments {
                            if let Some(f) = atts.get(a) {
                                for p in &f.passive {
                                    if st.parts.contains(p) && !order.contains(p) {
                                        order.push(p.clone());
                                    }
                                }
                            }
                        }
                    }
                    for p in &st.parts {
                        if !order.contains(p) {
                            order.push(p.clone());
                        }
                    }
                    let arm = next
                        .and_then(|n| n.attachments.first())
                        .and_then(|a| atts.get(a))
                        .and_then(|f| f.arm.clone());
                    let mut labels = Vec::new();
                    for k in (0..order.len().saturating_sub(1)).rev() {
                        let (p, t) = (&order[k], &order[k + 1]);
                        let m = make_motion(
                            "placeMotion",
                            st.index,
                            motions.len(),
                            p,
                            Some(t),
                            None,
                            Vec::new(),
                        );
                        if let Some(arm) = &arm {
                            state.add(atom("assigned-arm", &[&m.bindings["motion"], arm]));
                        }
                        labels.push(format!("{p} on {t}"));
                        motions.push(m);
                    }
                    format!("place {}", labels.join(", "))
                }
                StepKind::Attach | StepKind::Undo => {
                    let task = if st.kind == StepKind::Attach {
                        "attachMotion"
                    } else {
                        "undoMotion"
                    };
                    // one motion per moving part, in attachment order
                    let mut groups: Vec<(String, Vec<String>)> = Vec::new();
                    for a in &pending {
                        let m = atts[a].moving.clone().unwrap_or_default();
                        match groups.iter_mut().find(|(g, _)| *g == m) {
                            Some((_, v)) => v.push(a.clone()),
                            None => groups.push((m, vec![a.clone()])),
                        }
                    }
                    let stability = st.kind == StepKind::Attach
                        && st.attachments.len() > 1
                        && st.attachments.iter().all(|a| stable.contains(a));
                    for (k, (part, group)) in groups.iter().enumerate() {
                        let f = &atts[&group[0]];
                        let target = f.passive.first().cloned();
                        let m = make_motion(
                            task,
                            st.index,
                            k,
                            part,
                            target.as_deref(),
                            f.kind.as_deref(),
                            group.clone(),
                        );
                        if let Some(arm) = &f.arm {
                            state.add(atom("assigned-arm", &[&m.bindings["motion"], arm]));
                        }
                        if stability
                            && groups[k + 1..]
                                .iter()
                                .any(|(_, g)| g.iter().any(|a| atts[a].passive.contains(part)))
                        {
                            state.add(atom("must-hold", &[part]));
                        }
                        motions.push(m);
                    }
                    let movers: Vec<&str> = groups.iter().map(|(p, _)| p.as_str()).collect();
                    format!(
                        "{} {} ({})",
                        st.kind.name(),
                        st.attachments.join("+"),
                        movers.join(", ")
                    )
                }
            };
            let mut fb = Bindings::new();
            fb.insert("step".into(), format!("s{}", st.index));
            let finish = Motion {
                task: "finishStep".into(),
                bindings: fb,
                attachments: if st.kind == StepKind::Attach {
                    st.attachments.clone()
                } else {
                    Vec::new()
                },
                poses: BTreeMap::new(),
            };
            steps.push(ProblemStep {
                index: st.index,
                kind: st.kind.name().to_string(),
                label,
                attachments: st.attachments.clone(),
                done: st.done,
                after,
                motions,
                finish: Some(finish),
            });
        }
        let goal = self
            .attachments
            .iter()
            .map(|a| atom("attached", &[a]))
            .collect();
        Ok(TaskProblem {
            mission: self.mission.clone(),
            initial: state,
            goal,
            steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{KbArgs, RuleArgs, reason};
    use crate::generate::{GenSpec, Shape, generate};
    use crate::mission_planner;

    /// The SPARQL form of [`scan_rows`] (its first implementation), the reference the
    /// quad scans are checked against.
    fn sparql_rows(kb: &KnowledgeBase) -> FactRows {
        let all = |q: String| rows(kb, &q).expect("query");
        let id_of = id_in(&kb.mission().expect("mission").namespace);
        let categories = all(format!(
            "SELECT ?p ?c WHERE {{ ?p <{pid}> ?id ; a ?c . ?c <{sub}>* <{part}> }} ORDER BY ?p ?c",
            pid = asm("partId"),
            sub = vocab::RDFS_SUBCLASS_OF,
            part = asm("Part")
        ))
        .into_iter()
        .filter_map(|r| Some((id_of(r[0].as_ref()?), r[1].clone()?)))
        .collect();
        let features = all(format!(
            "SELECT ?x ?y ?z ?qx ?qy ?qz ?qw ?p ?f ?fc WHERE {{ ?p <{pid}> ?id ; <{hf}> ?f . ?f a ?fc . ?fc <{sub}>* <{feat}> . OPTIONAL {{ ?f <{pose}> ?n . {pat} }} }} ORDER BY ?p ?f ?fc",
            pid = asm("partId"),
            hf = asm("hasFeature"),
            sub = vocab::RDFS_SUBCLASS_OF,
            feat = asm("Feature"),
            pose = asm("pose"),
            pat = pose_pattern("?n")
        ))
        .into_iter()
        .filter_map(|r| {
            Some((
                id_of(r[7].as_ref()?),
                r[8].clone()?,
                r[9].clone()?,
                r[0..7].to_vec(),
            ))
        })
        .collect();
        let attachments = all(format!(
            "SELECT ?a ?p ?o WHERE {{ ?a <{aid}> ?id ; ?p ?o . VALUES ?p {{ <{sk}> <{arm}> <{ty}> <{mv}> <{inv}> }} }} ORDER BY ?a ?p ?o",
            aid = asm("attachmentId"),
            sk = asm("applicableSkill"),
            arm = asm("assignedArm"),
            ty = asm("attachmentType"),
            mv = asm("movingPart"),
            inv = asm("involves")
        ))
        .into_iter()
        .filter_map(|r| {
            Some((
                r[0].clone()?,
                local_name(r[1].as_ref()?).to_string(),
                r[2].clone()?,
            ))
        })
        .collect();
        FactRows {
            categories,
            features,
            attachments,
        }
    }

    /// The quad scans of [`task_facts`] give the task problems the SPARQL queries gave.
    #[test]
    fn task_facts_agree_with_their_sparql_form() {
        let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let dir = tempfile::tempdir().unwrap();
        let mut missions = vec![
            home.join("examples/paper-example.yaml"),
            home.join("examples/wrs2020-belt-drive.yaml"),
            home.join("tests/fixtures/htn/paper-dowel.yaml"),
        ];
        for (i, shape) in [Shape::Layered, Shape::Random, Shape::Tree]
            .into_iter()
            .enumerate()
        {
            let m = dir.path().join(format!("g{i}.yaml"));
            let text = generate(&GenSpec {
                parts: 40,
                seed: i as u64 + 1,
                shape,
                fasteners: i + 1,
            });
            std::fs::write(&m, text).unwrap();
            missions.push(m);
        }
        for m in missions {
            let Ok(r) = reason(
                &KbArgs::shipped(home.clone()),
                &RuleArgs::default(),
                Some(&m),
            ) else {
                panic!("reasoning over {} failed", m.display());
            };
            let problem = r.kb.plan_problem(&r.model).unwrap();
            let plan = mission_planner::plan(&problem).unwrap();
            let new = task_facts(&r.kb).unwrap();
            let info = mission_info(&r.kb).unwrap();
            let old = assemble(&r.kb, &info, sparql_rows(&r.kb)).unwrap();
            assert_eq!(new.base, old.base, "{}", m.display());
            assert_eq!(
                new.problem(&plan).unwrap(),
                old.problem(&plan).unwrap(),
                "{}",
                m.display()
            );
        }
    }
}
