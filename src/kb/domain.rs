//! Compiles the HTN task planner's [`Domain`] (skill primitives, skills, step tasks and
//! their methods: RDF in ontology/skills.ttl or any --kb file) and a mission's
//! [`TaskProblem`] (the mission plan's steps, grounded with the KB's facts) from the
//! rules' model of the KB: its base and derived facts, read by term id ([`Pairs`]), as
//! the union of the store's graphs holds them once the model is materialized. Unit tests
//! check both against their SPARQL forms over the store.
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
//! passive part, `?feature` the target's feature of the motion's mate (kb::mates: the
//! passive feature the rules' candidates and the capacity matching give the attachment
//! with that part; a placement targets the part's top face, `asm:topFace`, from the
//! rules; no feature when there is none), `?station` the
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
use std::sync::Arc;

use crate::fxhash::{FxHashMap, FxHashSet};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use oxigraph::model::{NamedNode, NamedNodeRef, TripleRef};

use super::{KnowledgeBase, local_name};
use crate::diag::Location;
use crate::htn::{
    CompoundTask, Domain, HtnError, Method, Motion, MotionBindings, MotionPoses, Operator,
    ProblemStep, Subtask, TaskProblem,
};
use crate::logic::{Arg, Atom, Clause, Cnf, Literal, State, parse_clause};
use crate::mission::Direction;
use crate::mission_planner::{EdgeReason, MissionPlan, StepKind, to_strings};
use crate::rules::{self, Model, Pairs, TermId};
use crate::vocab;
use smol_str::SmolStr;

fn asm(l: &str) -> String {
    vocab::asm(l)
}

/// An engine term as text, as SPARQL gives the store term it came from: IRIs and blank
/// nodes (`_:b`) as strings, literals by value (numbers in their shortest form, which
/// parses back to the same value).
fn rule_text(t: &rules::Term) -> String {
    match t {
        rules::Term::Iri(i) => i.to_string(),
        rules::Term::Blank(b) => format!("_:{b}"),
        rules::Term::Str(s) => s.to_string(),
        rules::Term::Int(i) => i.to_string(),
        rules::Term::Dec(d) => d.get().to_string(),
        rules::Term::Bool(b) => b.to_string(),
        rules::Term::Typed { lexical, .. } => lexical.to_string(),
        rules::Term::LangStr { text, .. } => text.to_string(),
    }
}

/// SPARQL's ORDER BY order of the terms the task facts sort (features, attachments and
/// the objects of their facts): blank nodes, then IRIs, then literals, each kind by its
/// string.
fn rule_order(a: &rules::Term, b: &rules::Term) -> Ordering {
    fn key(t: &rules::Term) -> (u8, std::borrow::Cow<'_, str>) {
        match t {
            rules::Term::Blank(b) => (0, std::borrow::Cow::Borrowed(&**b)),
            rules::Term::Iri(i) => (1, std::borrow::Cow::Borrowed(&**i)),
            other => (2, std::borrow::Cow::Owned(rule_text(other))),
        }
    }
    key(a).cmp(&key(b))
}

/// `[x, y, z, qx, qy, qz, qw]` of one solution of `POSE(?n)`, the pattern `?n asm:x ?x ;
/// asm:y ?y ; asm:z ?z` with `asm:qx` .. `asm:qw` optional, as [`rule_text`] gives
/// them.
type PoseRow = Vec<Option<String>>;

/// The pose components a pose node has, `[x, y, z, qx, qy, qz, qw]`.
const POSE_KEYS: [&str; 7] = ["x", "y", "z", "qx", "qy", "qz", "qw"];

/// The solutions of `POSE(?n)` for one node whose components have the values
/// `vals` (in [`POSE_KEYS`] order): one row per combination; none without x, y and z;
/// the rotation's components optional.
fn pose_rows(mut vals: [Vec<Option<String>>; 7]) -> Vec<PoseRow> {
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
    rows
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

/// Where a literal was written: its file (as the KB's sources show it), and the line
/// and column of its first occurrence in that file when the file can be read.
fn locate(kb: &KnowledgeBase, file: Option<&str>, literal: &str) -> Option<Location> {
    let src = kb
        .sources()
        .iter()
        .find(|s| Some(s.display.as_str()) == file)?;
    let path = src
        .graph
        .strip_prefix("file://")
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
                Some(var) if ident_ok(var) => Arg::Var(var.into()),
                None if ident_ok(v) => Arg::Const(v.into()),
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
    /// `asm:computesPose`: the named poses the primitive computes.
    computes: Vec<String>,
    /// The file that wrote the subject's first condition (as the KB's sources show it).
    file: Option<String>,
}

/// A condition, effect or subtask list: (subject IRI, predicate IRI, text, the file
/// that wrote it).
type CondRow = (String, String, String, Option<String>);

/// The rows [`load_domain`] reads, as their SPARQL form gives them (IRIs as strings,
/// literals by value).
struct DomainRows {
    /// `GRAPH ?g { ?s ?p ?o } VALUES ?p { asm:precondition asm:postcondition
    /// asm:addEffect asm:deleteEffect asm:subtasks }` ORDER BY ?s ?p ?o, with ?g's file.
    conds: Vec<CondRow>,
    /// `?p a asm:SkillPrimitive . OPTIONAL { ?p asm:primitiveOf ?skill }` ORDER BY ?p
    /// ?skill.
    primitives: Vec<(String, Option<String>)>,
    /// `{ ?t a asm:Skill BIND(true AS ?k) } UNION { ?t a asm:StepTask BIND(false AS ?k) }`
    /// ORDER BY ?t: (task, whether it is a skill).
    tasks: Vec<(String, bool)>,
    /// `?m a asm:SkillMethod ; asm:methodOf ?t . OPTIONAL { ?m asm:methodPriority ?prio }
    /// OPTIONAL { ?m asm:usesPrimitive ?prim }` ORDER BY ?m ?t ?prio ?prim.
    methods: Vec<(String, String, Option<String>, Option<String>)>,
}

/// The [`DomainRows`] from the rules' model (base and derived facts, as the union of
/// the store's graphs holds them once the model is materialized).
fn model_domain_rows(model: &Model) -> DomainRows {
    let pairs = |l: &str| model.pairs(&rules::Pred::iri(&asm(l)));
    let text = |t: TermId| rule_text(model.term_of(t));
    let order = |a: &TermId, b: &TermId| rule_order(model.term_of(*a), model.term_of(*b));
    let rdf_type = model.pairs(&rules::Pred::iri(vocab::RDF_TYPE));
    let of_type = |class: &str| -> Vec<TermId> {
        let mut v: Vec<TermId> = model
            .term_id(&rules::Term::iri(&asm(class)))
            .map_or_else(Vec::new, |c| rdf_type.subjects(c).collect());
        v.sort_by(order);
        v
    };
    // the least object of `s` in SPARQL order (`None`, unbound, when it has none)
    let least = |facts: &Pairs, s: TermId| facts.objects(s).min_by(order).map(text);
    let mut conds = Vec::new();
    for p in [
        "precondition",
        "postcondition",
        "addEffect",
        "deleteEffect",
        "subtasks",
        "computesPose",
    ] {
        let facts = pairs(p);
        let iri = asm(p);
        conds.extend(facts.iter().map(|(s, o)| {
            let file = facts.origin(s, o).map(|o| o.file.clone());
            (text(s), iri.clone(), text(o), file)
        }));
    }
    conds.sort_by(|a, b| (&a.0, &a.1, &a.2).cmp(&(&b.0, &b.1, &b.2)));
    let primitive_of = pairs("primitiveOf");
    let primitives = of_type("SkillPrimitive")
        .into_iter()
        .map(|p| (text(p), least(&primitive_of, p)))
        .collect();
    let mut tasks: Vec<(String, bool)> = of_type("Skill")
        .into_iter()
        .map(|t| (text(t), true))
        .chain(of_type("StepTask").into_iter().map(|t| (text(t), false)))
        .collect();
    tasks.sort();
    let (method_of, prim) = (pairs("methodOf"), pairs("usesPrimitive"));
    let priority = pairs("methodPriority");
    let mut methods = Vec::new();
    for m in of_type("SkillMethod") {
        // SPARQL orders numbers by value
        let prio = priority
            .objects(m)
            .min_by(|a, b| match (model.term_of(*a), model.term_of(*b)) {
                (rules::Term::Int(x), rules::Term::Int(y)) => x.cmp(y),
                _ => order(a, b),
            })
            .map(text);
        let mut ts: Vec<TermId> = method_of.objects(m).collect();
        ts.sort_by(order);
        for t in ts {
            methods.push((text(m), text(t), prio.clone(), least(&prim, m)));
        }
    }
    DomainRows {
        conds,
        primitives,
        tasks,
        methods,
    }
}

/// Compiles the planning domain from the KB's rules' `model` (skill primitives,
/// skills, step tasks and methods with their conditions, as the union of the KB's
/// graphs holds them); reports every malformed condition.
pub fn load_domain(kb: &KnowledgeBase, model: &Model) -> Result<Domain, Vec<HtnError>> {
    compile_domain(kb, model_domain_rows(model))
}

/// The [`Domain`] of the [`DomainRows`] `read` (`kb` locates the malformed ones).
fn compile_domain(kb: &KnowledgeBase, read: DomainRows) -> Result<Domain, Vec<HtnError>> {
    let mut errors = Vec::new();
    let mut conds: BTreeMap<String, Conds> = BTreeMap::new();
    let all = &read.conds;
    for (s, p, o, file) in all {
        let c = conds.entry(s.clone()).or_default();
        if c.file.is_none() {
            c.file = file.clone();
        }
        let what = local_name(p).to_string();
        let bad = |message: String| HtnError::BadCondition {
            subject: vocab::compact(s, None),
            what: what.clone(),
            text: o.clone(),
            message,
            location: locate(kb, file.as_deref(), o).map(Box::new),
        };
        match what.as_str() {
            "computesPose" => c.computes.push(o.clone()),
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
    let source = |c: Option<&Conds>| {
        c.and_then(|c| c.file.as_deref())
            .and_then(|f| kb.sources().iter().find(|s| s.display == f))
            .map(|s| Location::file_only(&s.display))
    };
    for (p, skill) in &read.primitives {
        let name = local_name(p).to_string();
        if domain.operators.contains_key(&name) {
            continue;
        }
        let c = conds.get(p);
        domain.operators.insert(
            name.clone(),
            Operator {
                name,
                skill: skill.as_deref().map(local_name).unwrap_or("").to_string(),
                pre: Cnf(c.map(|c| c.pre.clone()).unwrap_or_default()),
                post: Cnf(c.map(|c| c.post.clone()).unwrap_or_default()),
                add: c.map(|c| c.add.clone()).unwrap_or_default(),
                del: c.map(|c| c.del.clone()).unwrap_or_default(),
                computes: c.map(|c| c.computes.clone()).unwrap_or_default(),
                source: source(c),
            },
        );
    }
    for (t, is_skill) in &read.tasks {
        let (name, is_skill) = (local_name(t).to_string(), *is_skill);
        let e = domain.tasks.entry(name.clone()).or_insert(CompoundTask {
            name,
            is_skill,
            methods: Vec::new(),
        });
        e.is_skill |= is_skill;
    }
    let mut seen = BTreeSet::new();
    for (m, t, prio, prim) in &read.methods {
        if !seen.insert((m.clone(), t.clone())) {
            continue;
        }
        let c = conds.get(m);
        let subtasks = match c.and_then(|c| c.subtasks.clone()) {
            Some(s) => s,
            None => prim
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
            priority: prio
                .as_deref()
                .and_then(|p| p.parse().ok())
                .unwrap_or(i64::MAX),
            pre: Cnf(c.map(|c| c.pre.clone()).unwrap_or_default()),
            subtasks,
            post: Cnf(c.map(|c| c.post.clone()).unwrap_or_default()),
            source: source(c),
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
                    let subtasks = asm("subtasks");
                    let text = all
                        .iter()
                        .find(|(s, p, _, _)| *s == iri && *p == subtasks)
                        .map(|(_, _, o, _)| o.clone())
                        .unwrap_or_else(|| st.name.clone());
                    errors.push(HtnError::BadCondition {
                        subject: vocab::compact(&iri, None),
                        what: "subtasks".into(),
                        text: text.clone(),
                        message: format!(
                            "`{}` is neither a skill primitive nor a compound task (asm:Skill, asm:StepTask)",
                            st.name
                        ),
                        location: locate(kb, c.and_then(|c| c.file.as_deref()), &text)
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
        name: name.into(),
        args: args.iter().map(|&a| a.into()).collect(),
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

/// The default tray of the `i`-th part of the mission (see the module docs).
pub fn default_station_pose(i: usize) -> Isometry3<f64> {
    Isometry3::translation(100.0 * (i % 6) as f64, -400.0 - 100.0 * (i / 6) as f64, 0.0)
}

#[derive(Clone)]
struct PartFacts {
    feats: Vec<(String, String, Isometry3<f64>)>,
    placement: Option<Isometry3<f64>>,
    /// The part's top face (`asm:topFace`, the first by IRI), what a placement targets.
    top_face: Option<String>,
}

#[derive(Clone)]
struct AttFacts {
    moving: Option<String>,
    passive: Vec<String>,
    kind: Option<String>,
    arm: Option<String>,
    /// (passive part, its feature's local name) of each mate (kb::mates).
    mates: Vec<(String, String)>,
    /// The direction the moving part travels (`asm:effectiveApproach`).
    approach: Option<Direction>,
}

/// What grounding takes from the mates: each attachment's mates, and each part's top
/// face (for placements), both by id and local name.
#[derive(Clone, Default)]
pub struct MateTargets {
    mates: FxHashMap<String, Vec<(String, String)>>,
    top_faces: FxHashMap<String, String>,
    /// Each attachment's `asm:effectiveApproach` (the first by IRI).
    approaches: FxHashMap<String, Direction>,
}

impl MateTargets {
    /// From the mates kb::mates assigned and the model's `asm:topFace` facts.
    pub fn new(kb: &KnowledgeBase, model: &Model, mates: &super::mates::Mates) -> MateTargets {
        let mut t = MateTargets::default();
        let Some(info) = kb.mission() else {
            return t;
        };
        for a in &info.attachments {
            let ms: Vec<(String, String)> = mates
                .of(a)
                .iter()
                .map(|m| (m.passive_part.clone(), m.passive_feature.clone()))
                .collect();
            if !ms.is_empty() {
                t.mates.insert(a.clone(), ms);
            }
        }
        let id_of = id_in(&info.namespace);
        let mut faces: Vec<(String, String)> = model
            .pairs(&rules::Pred::iri(&asm("topFace")))
            .iter()
            .map(|(p, f)| {
                (
                    id_of(&rule_text(model.term_of(p))),
                    local_name(&rule_text(model.term_of(f))).to_string(),
                )
            })
            .collect();
        faces.sort();
        for (p, f) in faces {
            t.top_faces.entry(p).or_insert(f);
        }
        let mut approaches: Vec<(String, Direction)> = model
            .pairs(&rules::Pred::iri(&asm("effectiveApproach")))
            .iter()
            .filter_map(|(a, d)| {
                let d = super::problem::direction(&rule_text(model.term_of(d)))?;
                Some((id_of(&rule_text(model.term_of(a))), d))
            })
            .collect();
        approaches.sort_by_key(|(a, d)| (a.clone(), d.local_name()));
        for (a, d) in approaches {
            t.approaches.entry(a).or_insert(d);
        }
        t
    }
}

/// `pose` turned so that a motion approaching along `from` approaches along `to`: the
/// same point, the orientation rotated by the shortest rotation taking `from` to `to`
/// (a half turn about an axis across `from` for opposite directions).
fn turned(pose: &Isometry3<f64>, from: Direction, to: Direction) -> Isometry3<f64> {
    let v = |d: Direction| {
        let [x, y, z] = d.vector();
        nalgebra::Vector3::new(f64::from(x), f64::from(y), f64::from(z))
    };
    let (u, w) = (v(from), v(to));
    let q = UnitQuaternion::rotation_between(&u, &w).unwrap_or_else(|| {
        let across = if u.x == 0.0 {
            nalgebra::Vector3::x_axis()
        } else {
            nalgebra::Vector3::y_axis()
        };
        // a half turn, written exactly (no cos(pi/2) residue in the pose)
        UnitQuaternion::from_quaternion(Quaternion::new(0.0, across.x, across.y, across.z))
    });
    Isometry3::from_parts(pose.translation, q * pose.rotation)
}

/// Builds the planning problem for `plan` from the KB's mission and the rules' `model`
/// of it (asm:applicableSkill, asm:assignedArm, asm:attachmentType, asm:fitsInto,
/// rdf:type closure). Equal to `task_facts(kb, model)?.problem(plan)`.
pub fn task_problem(
    kb: &KnowledgeBase,
    model: &Model,
    plan: &MissionPlan,
) -> Result<TaskProblem, HtnError> {
    task_facts(kb, model)?.problem(plan)
}

/// [`task_problem`] with the mission's mates already assigned ([`super::mates::assign`]
/// is a matching over the whole mission: a caller that holds them does not pay twice).
pub fn task_problem_with(
    kb: &KnowledgeBase,
    model: &Model,
    mates: &super::mates::Mates,
    plan: &MissionPlan,
) -> Result<TaskProblem, HtnError> {
    task_facts_with(kb, model, mates)?.problem(plan)
}

/// What the task problem needs from the KB, read once: the facts that do not depend on
/// the mission plan, the parts' features and placements, the attachments' moving and
/// passive parts, types and arms. [`TaskFacts::problem`] then builds the task problem of
/// any mission plan (a replan) without touching the KB.
///
/// The facts are read from the rules' model (base and derived facts, as the union of
/// the store's graphs holds them once the model is materialized), by term id: the rows
/// its SPARQL form would give (see `FactRows`), in the order of that form's ORDER BY
/// where the order matters. Reading them with SPARQL, and later by scanning the store's
/// quads, took most of the task stage at 10,000 parts; a unit test checks that the
/// model and the SPARQL form give the same task problems.
#[derive(Clone)]
pub struct TaskFacts {
    mission: String,
    /// Attachment ids of the mission, in file order (the goal).
    attachments: Vec<String>,
    /// The plan-independent initial facts.
    base: State,
    parts: FxHashMap<String, PartFacts>,
    atts: FxHashMap<String, AttFacts>,
    stable: FxHashSet<String>,
    /// Part ids in mission order, with their station poses.
    stations: Vec<(String, Isometry3<f64>)>,
}

/// The rows [`task_facts`] reads, as its SPARQL form gives them, reduced to what
/// [`assemble`] reads: IRIs it only takes the local name of are local names, pose rows
/// are poses ([`pose_of`]), and the IRIs it keeps are shared (`Arc<str>`): at 10,000
/// parts the rows as strings were a fifth of the task inputs' peak. Features and
/// attachment facts come in the order of their ORDER BY within each part or attachment
/// (the assembly of [`TaskFacts`] depends on it); the rest in any order.
struct FactRows {
    /// `?p asm:partId ?id ; a ?c . ?c rdfs:subClassOf* asm:Part`: (part id, class's
    /// local name).
    categories: Vec<(SmolStr, SmolStr)>,
    /// `?p asm:partId ?id ; asm:hasFeature ?f . ?f a ?fc . ?fc rdfs:subClassOf*
    /// asm:Feature . OPTIONAL { ?f asm:pose ?n . POSE(?n) }` ORDER BY ?p ?f ?fc: (part
    /// id, feature's local name, feature class's local name, the row's pose).
    features: Vec<(SmolStr, SmolStr, SmolStr, Option<Isometry3<f64>>)>,
    /// `?a asm:attachmentId ?id ; ?p ?o . VALUES ?p { applicableSkill assignedArm
    /// attachmentType movingPart involves }` ORDER BY ?a ?p ?o: (attachment IRI,
    /// predicate's local name, object).
    attachments: Vec<(Arc<str>, SmolStr, Arc<str>)>,
    /// `?p asm:partId ?id ; asm:placement ?n . POSE(?n)`: (part IRI, pose), the rows
    /// that are poses.
    placements: Vec<(Arc<str>, Isometry3<f64>)>,
    /// `?p asm:fitsInto ?q . ?p asm:partId ?a . ?q asm:partId ?b`: (p, q) IRIs.
    fits: Vec<(Arc<str>, Arc<str>)>,
    /// `?a a asm:Arm` ORDER BY ?a.
    arms: Vec<String>,
    /// `?g a asm:StabilityGroup ; asm:groupMember ?a . ?a asm:attachmentId ?id`: ?a.
    stable: Vec<String>,
}

/// Reads the [`TaskFacts`] of the KB's mission from the rules' `model` of it.
pub fn task_facts(kb: &KnowledgeBase, model: &Model) -> Result<TaskFacts, HtnError> {
    let (mates, _) = super::mates::assign(kb, model);
    task_facts_with(kb, model, &mates)
}

/// [`task_facts`] with the mission's mates already assigned.
pub fn task_facts_with(
    kb: &KnowledgeBase,
    model: &Model,
    mates: &super::mates::Mates,
) -> Result<TaskFacts, HtnError> {
    task_fact_rows(kb, model, mates)?.assemble(kb)
}

/// What [`TaskFacts`] are made of, read from the rules' model: once they are read, the
/// model may go before the facts are assembled ([`TaskFactRows::assemble`]), so a large
/// mission never holds the model, the rows and the facts at once.
pub struct TaskFactRows {
    info: super::MissionInfo,
    rows: FactRows,
    targets: MateTargets,
}

/// Reads the [`TaskFactRows`] of the KB's mission from the rules' `model` of it.
pub fn task_fact_rows(
    kb: &KnowledgeBase,
    model: &Model,
    mates: &super::mates::Mates,
) -> Result<TaskFactRows, HtnError> {
    let info = mission_info(kb)?;
    let rows = model_rows(model, &id_in(&info.namespace));
    let targets = MateTargets::new(kb, model, mates);
    Ok(TaskFactRows {
        info,
        rows,
        targets,
    })
}

impl TaskFactRows {
    /// The [`TaskFacts`] (the KB gives the file positions that order an attachment's
    /// passive parts).
    pub fn assemble(self, kb: &KnowledgeBase) -> Result<TaskFacts, HtnError> {
        assemble(kb, &self.info, self.rows, &self.targets)
    }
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

/// The [`FactRows`] from the model's facts, by term id (binary searches in the sorted
/// facts of each predicate), as SPARQL over the union graph would give them.
fn model_rows(model: &Model, id_of: &dyn Fn(&str) -> String) -> FactRows {
    let pairs = |iri: &str| model.pairs(&rules::Pred::iri(iri));
    let asm_pairs = |l: &str| pairs(&asm(l));
    let id = |iri: &str| model.term_id(&rules::Term::iri(iri));
    let term = |t: TermId| model.term_of(t);
    let text = |t: TermId| rule_text(model.term_of(t));
    // IRIs many rows name (a part, a skill, an arm), each made once
    let shared = std::cell::RefCell::new(FxHashMap::<TermId, Arc<str>>::default());
    let iri = |t: TermId| -> Arc<str> {
        shared
            .borrow_mut()
            .entry(t)
            .or_insert_with(|| text(t).into())
            .clone()
    };
    let local = |t: TermId| SmolStr::from(local_name(&text(t)));
    let (rdf_type, sub) = (pairs(vocab::RDF_TYPE), pairs(vocab::RDFS_SUBCLASS_OF));
    let (part_id, att_id) = (asm_pairs("partId"), asm_pairs("attachmentId"));
    // `?c rdfs:subClassOf* <root>`: the root and every class below it
    let below = |root: &str| -> FxHashSet<TermId> {
        let Some(root) = id(&asm(root)) else {
            return FxHashSet::default();
        };
        let mut seen = FxHashSet::from_iter([root]);
        let mut todo = vec![root];
        while let Some(c) = todo.pop() {
            for x in sub.subjects(c) {
                if seen.insert(x) {
                    todo.push(x);
                }
            }
        }
        seen
    };
    let pose_parts: Vec<Pairs> = POSE_KEYS.iter().map(|k| asm_pairs(k)).collect();
    let poses_of = |n: TermId| {
        pose_rows(std::array::from_fn(|i| {
            pose_parts[i].objects(n).map(|v| Some(text(v))).collect()
        }))
    };
    // subjects of a predicate, each once (the facts are sorted by subject)
    let subjects = |p: Pairs<'_>| {
        let mut v: Vec<(TermId, usize)> = Vec::new();
        for (s, _) in p.iter() {
            match v.last_mut() {
                Some((last, n)) if *last == s => *n += 1,
                _ => v.push((s, 1)),
            }
        }
        v
    };
    let parts = subjects(part_id);
    let part_classes = below("Part");
    let feature_classes = below("Feature");
    let (has_feature, pose) = (asm_pairs("hasFeature"), asm_pairs("pose"));
    let mut categories = Vec::new();
    let mut features = Vec::new();
    // the classes of a feature (below asm:Feature), each with the feature's and the
    // class's local names and the feature's poses (one per pose row); parts share their
    // types' features, so each is read once
    type FeatureClass = (TermId, SmolStr, SmolStr, Vec<Option<Isometry3<f64>>>);
    let mut feature_info: FxHashMap<TermId, Vec<FeatureClass>> = FxHashMap::default();
    for &(p, _) in &parts {
        let pid = SmolStr::from(id_of(&text(p)));
        for c in rdf_type.objects(p).filter(|c| part_classes.contains(c)) {
            categories.push((pid.clone(), local(c)));
        }
        for f in has_feature.objects(p) {
            feature_info.entry(f).or_insert_with(|| {
                let mut poses: Vec<Option<Isometry3<f64>>> = pose
                    .objects(f)
                    .flat_map(poses_of)
                    .map(|r| pose_of(&r))
                    .collect();
                if poses.is_empty() {
                    poses.push(None);
                }
                rdf_type
                    .objects(f)
                    .filter(|c| feature_classes.contains(c))
                    .map(|c| (c, local(f), local(c), poses.clone()))
                    .collect()
            });
        }
        let mut found: Vec<(TermId, &FeatureClass, Option<Isometry3<f64>>)> = Vec::new();
        for f in has_feature.objects(p) {
            for class in &feature_info[&f] {
                found.extend(class.3.iter().map(|&pose| (f, class, pose)));
            }
        }
        found.sort_by(|a, b| {
            rule_order(term(a.0), term(b.0)).then_with(|| rule_order(term(a.1.0), term(b.1.0)))
        });
        features.extend(
            found
                .into_iter()
                .map(|(_, (_, f, fc, _), pose)| (pid.clone(), f.clone(), fc.clone(), pose)),
        );
    }
    // a row per asm:attachmentId of each attachment, in SPARQL order of (?a, ?p, ?o)
    let mut atts = subjects(att_id);
    atts.sort_by(|a, b| rule_order(term(a.0), term(b.0)));
    let mut preds: Vec<String> = [
        "applicableSkill",
        "assignedArm",
        "attachmentType",
        "movingPart",
        "involves",
    ]
    .iter()
    .map(|l| asm(l))
    .collect();
    preds.sort();
    let preds: Vec<(SmolStr, Pairs)> = preds
        .iter()
        .map(|p| (SmolStr::from(local_name(p)), pairs(p)))
        .collect();
    let mut attachments = Vec::new();
    let mut objects: Vec<TermId> = Vec::new();
    for &(a, n) in &atts {
        let a_text: Arc<str> = text(a).into();
        for (pred, facts) in &preds {
            objects.clear();
            objects.extend(facts.objects(a));
            objects.sort_by(|x, y| rule_order(term(*x), term(*y)));
            for &o in &objects {
                let o = iri(o);
                for _ in 0..n {
                    attachments.push((a_text.clone(), pred.clone(), o.clone()));
                }
            }
        }
    }
    let placement = asm_pairs("placement");
    let mut placements = Vec::new();
    for &(p, n) in &parts {
        for node in placement.objects(p) {
            for pose in poses_of(node).iter().filter_map(|r| pose_of(r)) {
                for _ in 0..n {
                    placements.push((iri(p), pose));
                }
            }
        }
    }
    let has_part_id = |x: TermId| part_id.objects(x).next().is_some();
    let fits = asm_pairs("fitsInto")
        .iter()
        .filter(|&(p, q)| has_part_id(p) && has_part_id(q))
        .map(|(p, q)| (iri(p), iri(q)))
        .collect();
    let of_type = |class: &str| -> Vec<TermId> {
        id(&asm(class)).map_or_else(Vec::new, |c| rdf_type.subjects(c).collect())
    };
    let mut arms: Vec<String> = of_type("Arm").into_iter().map(text).collect();
    arms.sort();
    let member = asm_pairs("groupMember");
    let mut stable = Vec::new();
    for g in of_type("StabilityGroup") {
        for x in member.objects(g) {
            stable.extend(att_id.objects(x).map(|_| text(x)));
        }
    }
    FactRows {
        categories,
        features,
        attachments,
        placements,
        fits,
        arms,
        stable,
    }
}

/// [`TaskFacts`] from the KB's mission and its [`FactRows`] (`read`).
fn assemble(
    kb: &KnowledgeBase,
    info: &super::MissionInfo,
    read: FactRows,
    targets: &MateTargets,
) -> Result<TaskFacts, HtnError> {
    let id_of = id_in(&info.namespace);
    // the initial facts, collected and then built into the sorted set at once
    let mut state: Vec<Atom> = Vec::new();
    for (p, c) in &read.categories {
        state.push(atom(&format!("is-{}", kebab(c)), &[p]));
    }
    let mut parts: FxHashMap<String, PartFacts> =
        FxHashMap::with_capacity_and_hasher(info.parts.len(), Default::default());
    for (id, _) in &info.parts {
        state.push(atom("part", &[id]));
        parts.insert(
            id.clone(),
            PartFacts {
                feats: Vec::new(),
                placement: None,
                top_face: targets.top_faces.get(id).cloned(),
            },
        );
    }
    for (p, f, fc, pose) in &read.features {
        state.push(atom(&format!("has-{}", kebab(fc)), &[p]));
        if let Some(pf) = parts.get_mut(p.as_str()) {
            let pose = pose.unwrap_or_else(Isometry3::identity);
            let e = (f.to_string(), fc.to_string(), pose);
            if !pf.feats.contains(&e) {
                pf.feats.push(e);
            }
        }
    }
    for (p, pose) in &read.placements {
        if let Some(pf) = parts.get_mut(&id_of(p)) {
            pf.placement.get_or_insert(*pose);
        }
    }
    for (p, q) in &read.fits {
        state.push(atom("fits-into", &[&id_of(p), &id_of(q)]));
    }
    let mut arms = Vec::new();
    for a in &read.arms {
        let l = local_name(a);
        let name = l.strip_suffix("Arm").filter(|s| !s.is_empty()).unwrap_or(l);
        arms.push((a.clone(), name.to_string()));
        state.push(atom("arm", &[name]));
        state.push(atom("gripper-empty", &[name]));
    }
    let arm_name = |iri: &str| {
        arms.iter()
            .find(|(a, _)| a == iri)
            .map(|(_, n)| n.clone())
            .unwrap_or_else(|| local_name(iri).to_string())
    };
    // attachments
    let mut atts: FxHashMap<String, AttFacts> =
        FxHashMap::with_capacity_and_hasher(info.attachments.len(), Default::default());
    for a in &info.attachments {
        atts.insert(
            a.clone(),
            AttFacts {
                moving: None,
                passive: Vec::new(),
                kind: None,
                arm: None,
                mates: targets.mates.get(a).cloned().unwrap_or_default(),
                approach: targets.approaches.get(a).copied(),
            },
        );
    }
    let involves = NamedNode::new_unchecked(asm("involves"));
    let prov = kb.mission_provenance();
    // each attachment's passive parts' positions in the file, in the order of its list
    let mut passive_at: FxHashMap<String, Vec<(usize, usize)>> = FxHashMap::default();
    for (a_iri, p, o) in &read.attachments {
        let a = id_of(a_iri);
        let Some(f) = atts.get_mut(&a) else { continue };
        match p.as_str() {
            "applicableSkill" => state.push(atom("applicable", &[&a, local_name(o)])),
            "assignedArm" => {
                let n = arm_name(o);
                f.arm.get_or_insert(n);
            }
            "attachmentType" => {
                state.push(atom("attachment-type", &[&a, local_name(o)]));
                f.kind.get_or_insert(local_name(o).to_string());
            }
            "movingPart" => f.moving = Some(id_of(o)),
            _ => {
                f.passive.push(id_of(o));
                let t = TripleRef::new(
                    NamedNodeRef::new_unchecked(a_iri),
                    involves.as_ref(),
                    NamedNodeRef::new_unchecked(o),
                );
                let at = prov.get(t).map_or((usize::MAX, 0), |l| (l.line, l.column));
                passive_at.entry(a).or_default().push(at);
            }
        }
    }
    for (a, at) in passive_at {
        let Some(f) = atts.get_mut(&a) else { continue };
        let mut listed: Vec<((usize, usize), String)> = at
            .into_iter()
            .zip(std::mem::take(&mut f.passive))
            .filter(|(_, p)| Some(p) != f.moving.as_ref())
            .collect();
        // file order of the mission's part list of this attachment (a stable sort)
        listed.sort_by_key(|(at, _)| *at);
        f.passive = listed.into_iter().map(|(_, p)| p).collect();
    }
    let mut stable = FxHashSet::default();
    for a in &read.stable {
        let a = id_of(a);
        state.push(atom("stability-dependent", &[&a]));
        stable.insert(a);
    }
    let mut stations = Vec::with_capacity(info.parts.len());
    for (i, (id, _)) in info.parts.iter().enumerate() {
        let st = format!("station-{id}");
        stations.push((id.clone(), default_station_pose(i)));
        // where a part is put back when an attachment of it is undone
        state.push(atom("home-station", &[id, &st]));
        state.push(atom("camera-aimed", &[&st]));
    }
    Ok(TaskFacts {
        mission: info.name.clone(),
        attachments: info.attachments.clone(),
        base: State::from_atoms(state),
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
        // the atoms this plan adds to the base facts, merged in once at the end (a
        // sorted set's clone and an insert per atom cost a search per atom)
        let mut added: Vec<Atom> = Vec::new();
        // which parts the done steps used
        let mut used = FxHashSet::default();
        for st in plan.steps.iter() {
            let done_atts: Vec<&SmolStr> = if st.done {
                st.attachments.iter().collect()
            } else {
                st.done_attachments.iter().collect()
            };
            for a in done_atts {
                if st.kind != StepKind::Undo {
                    added.push(atom("attached", &[a]));
                }
                if let Some(m) = atts.get(a.as_str()).and_then(|f| f.moving.clone()) {
                    used.insert(m);
                }
            }
            if st.done && st.kind == StepKind::Place {
                used.extend(st.parts.iter().map(|p| p.to_string()));
            }
        }
        let mut station_pose =
            FxHashMap::with_capacity_and_hasher(self.stations.len(), Default::default());
        for (id, pose) in &self.stations {
            station_pose.insert(id.as_str(), *pose);
            if used.contains(id) {
                // what a motion left partly done is grasped where it is
                added.push(atom("in-assembly", &[id]));
            } else {
                added.push(atom("at-station", &[id, &format!("station-{id}")]));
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
        // the target's feature a motion aims at, by its local name
        let feature_named = |target: &str, name: Option<&str>| {
            let pf = parts.get(target)?;
            let name = name?;
            pf.feats.iter().find(|(n, _, _)| n == name).cloned()
        };
        let make_motion = |task: &str,
                           step: usize,
                           k: usize,
                           part: &str,
                           target: Option<&str>,
                           feature: Option<&str>,
                           attachments: Vec<String>,
                           approach: Option<Direction>,
                           turn: Option<(Direction, Direction)>|
         -> Motion {
            let mut b = MotionBindings::new();
            b.insert("step".into(), format!("s{step}"));
            b.insert("motion".into(), format!("s{step}m{k}"));
            b.insert("part".into(), part.to_string());
            b.insert("station".into(), format!("station-{part}"));
            let mut poses = MotionPoses::new();
            let sp = station_pose
                .get(part)
                .copied()
                .unwrap_or_else(Isometry3::identity);
            poses.insert("station".to_string(), ("station".to_string(), sp));
            poses.insert("grasp".to_string(), ("part".to_string(), sp));
            if let Some(t) = target {
                b.insert("target".into(), t.to_string());
                let f = feature_named(t, feature);
                if let Some((name, _, _)) = &f {
                    b.insert("feature".into(), name.clone());
                }
                let mut pose = target_pose(t, f.as_ref());
                if let Some((from, to)) = turn {
                    pose = turned(&pose, from, to);
                }
                poses.insert("target".to_string(), ("target".to_string(), pose));
            }
            Motion {
                task: task.to_string(),
                bindings: b,
                attachments,
                poses,
                approach: approach.map(crate::mission_planner::direction_label),
            }
        };
        let regrounded: &[crate::mission_planner::Regrounding] = plan
            .contingency
            .as_ref()
            .map_or(&[], |c| c.regrounded.as_slice());
        let mut steps = Vec::new();
        for st in &plan.steps {
            let after: Vec<usize> = after_of.get(st.index).cloned().unwrap_or_default();
            let pending: Vec<String> = st
                .attachments
                .iter()
                .filter(|a| !st.done_attachments.contains(a))
                .map(|a| a.to_string())
                .collect();
            for a in &st.attachments {
                if !atts.contains_key(a.as_str()) {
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
                            if let Some(f) = atts.get(a.as_str()) {
                                for p in &f.passive {
                                    if st.parts.iter().any(|q| q == p) && !order.contains(p) {
                                        order.push(p.clone());
                                    }
                                }
                            }
                        }
                    }
                    for p in &st.parts {
                        if !order.iter().any(|q| q == p) {
                            order.push(p.to_string());
                        }
                    }
                    let arm = next
                        .and_then(|n| n.attachments.first())
                        .and_then(|a| atts.get(a.as_str()))
                        .and_then(|f| f.arm.clone());
                    let mut labels = Vec::new();
                    for k in (0..order.len().saturating_sub(1)).rev() {
                        let (p, t) = (&order[k], &order[k + 1]);
                        let top = parts.get(t.as_str()).and_then(|pf| pf.top_face.as_deref());
                        let m = make_motion(
                            "placeMotion",
                            st.index,
                            motions.len(),
                            p,
                            Some(t),
                            top,
                            Vec::new(),
                            None,
                            None,
                        );
                        if let (Some(arm), Some(motion)) = (&arm, m.bindings.get("motion")) {
                            added.push(atom("assigned-arm", &[motion, arm]));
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
                        && st.attachments.iter().all(|a| stable.contains(a.as_str()));
                    for (k, (part, group)) in groups.iter().enumerate() {
                        let f = &atts[&group[0]];
                        let target = f.passive.first().cloned();
                        let feature = target.as_deref().and_then(|t| {
                            f.mates
                                .iter()
                                .find(|(p, _)| p == t)
                                .map(|(_, pf)| pf.as_str())
                        });
                        // pi-hat: an attachment the mission planner re-grounded is
                        // approached from its alternative side, and its target pose is
                        // turned so that the motion's approach axis is that side's
                        let reg = regrounded.iter().find(|r| group.contains(&r.attachment));
                        let approach = reg.map(|r| r.to).or(f.approach);
                        let turn = reg
                            .and_then(|r| Some((r.from.or(f.approach)?, r.to)))
                            .filter(|(from, to)| from != to);
                        let m = make_motion(
                            task,
                            st.index,
                            k,
                            part,
                            target.as_deref(),
                            feature,
                            group.clone(),
                            approach,
                            turn,
                        );
                        if let (Some(arm), Some(motion)) = (&f.arm, m.bindings.get("motion")) {
                            added.push(atom("assigned-arm", &[motion, arm]));
                        }
                        if stability
                            && groups[k + 1..]
                                .iter()
                                .any(|(_, g)| g.iter().any(|a| atts[a].passive.contains(part)))
                        {
                            added.push(atom("must-hold", &[part]));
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
            let mut fb = MotionBindings::new();
            fb.insert("step".into(), format!("s{}", st.index));
            let finish = Motion {
                task: "finishStep".into(),
                bindings: fb,
                attachments: if st.kind == StepKind::Attach {
                    to_strings(&st.attachments)
                } else {
                    Vec::new()
                },
                poses: MotionPoses::new(),
                approach: None,
            };
            steps.push(ProblemStep {
                index: st.index,
                kind: st.kind.name().to_string(),
                label,
                attachments: to_strings(&st.attachments),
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
            initial: {
                // a merge of two sorted sets (`append` drains both into a new tree)
                let mut initial = self.base.clone();
                initial.0.append(&mut State::from_atoms(added).0);
                initial
            },
            goal,
            steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diag::Diagnostic;
    use crate::generate::{GenSpec, Shape, generate};
    use crate::mission_planner;
    use crate::workspace::{KbSettings, MissionSource, Workspace};
    use oxigraph::model::Term;

    /// A SPARQL solution's value as text: IRIs and blank nodes (`_:b`) as strings,
    /// literals by value.
    fn text(t: &Option<Term>) -> Option<String> {
        match t {
            Some(Term::NamedNode(n)) => Some(n.as_str().to_string()),
            Some(Term::Literal(l)) => Some(l.value().to_string()),
            Some(Term::BlankNode(b)) => Some(format!("_:{}", b.as_str())),
            _ => None,
        }
    }

    fn rows(kb: &KnowledgeBase, q: &str) -> Result<Vec<Vec<Option<String>>>, HtnError> {
        let r = kb.select(q).map_err(|e| HtnError::Problem(e.to_string()))?;
        Ok(r.iter().map(|row| row.iter().map(text).collect()).collect())
    }

    /// The SPARQL pattern of a pose node's components (x, y and z required).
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

    /// The SPARQL form of [`model_rows`] (its first implementation), the reference the
    /// reading of the model is checked against.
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
        .filter_map(|r| {
            Some((
                id_of(r[0].as_ref()?).into(),
                local_name(r[1].as_ref()?).into(),
            ))
        })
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
                id_of(r[7].as_ref()?).into(),
                local_name(r[8].as_ref()?).into(),
                local_name(r[9].as_ref()?).into(),
                pose_of(&r[0..7]),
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
                r[0].as_deref()?.into(),
                local_name(r[1].as_ref()?).into(),
                r[2].as_deref()?.into(),
            ))
        })
        .collect();
        let placements = all(format!(
            "SELECT ?x ?y ?z ?qx ?qy ?qz ?qw ?p WHERE {{ ?p <{pid}> ?id ; <{pl}> ?n . {pat} }}",
            pid = asm("partId"),
            pl = asm("placement"),
            pat = pose_pattern("?n")
        ))
        .into_iter()
        .filter_map(|r| Some((r[7].as_deref()?.into(), pose_of(&r[0..7])?)))
        .collect();
        let fits = all(format!(
            "SELECT ?p ?q WHERE {{ ?p <{fi}> ?q . ?p <{pid}> ?a . ?q <{pid}> ?b }}",
            fi = asm("fitsInto"),
            pid = asm("partId")
        ))
        .into_iter()
        .filter_map(|r| Some((r[0].as_deref()?.into(), r[1].as_deref()?.into())))
        .collect();
        let arms = all(format!(
            "SELECT ?a WHERE {{ ?a a <{}> }} ORDER BY ?a",
            asm("Arm")
        ))
        .into_iter()
        .filter_map(|r| r[0].clone())
        .collect();
        let stable = all(format!(
            "SELECT ?a WHERE {{ ?g a <{sg}> ; <{gm}> ?x . ?x <{aid}> ?id BIND(?x AS ?a) }}",
            sg = asm("StabilityGroup"),
            gm = asm("groupMember"),
            aid = asm("attachmentId")
        ))
        .into_iter()
        .filter_map(|r| r[0].clone())
        .collect();
        FactRows {
            categories,
            features,
            attachments,
            placements,
            fits,
            arms,
            stable,
        }
    }

    /// The model's facts, read by [`task_facts`], give the task problems the SPARQL
    /// queries over the store give.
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
            let Ok(r) = Workspace::shipped(home.clone()).reason(Some(MissionSource::File(&m)))
            else {
                panic!("reasoning over {} failed", m.display());
            };
            let problem = r.kb.plan_problem(&r.model).unwrap();
            let plan = mission_planner::plan(&problem).unwrap();
            let new = task_facts(&r.kb, &r.model).unwrap();
            let info = mission_info(&r.kb).unwrap();
            let targets = MateTargets::new(&r.kb, &r.model, &r.mates);
            let old = assemble(&r.kb, &info, sparql_rows(&r.kb), &targets).unwrap();
            assert_eq!(new.base, old.base, "{}", m.display());
            assert_eq!(
                new.problem(&plan).unwrap(),
                old.problem(&plan).unwrap(),
                "{}",
                m.display()
            );
        }
    }

    /// The SPARQL form of [`model_domain_rows`] (its first implementation).
    fn sparql_domain_rows(kb: &KnowledgeBase) -> DomainRows {
        let all = |q: String| rows(kb, &q).expect("query");
        let file_of = |g: &Option<String>| {
            kb.sources()
                .iter()
                .find(|s| Some(&s.graph) == g.as_ref())
                .map(|s| s.display.clone())
        };
        let conds = all(format!(
            "SELECT ?s ?p ?o ?g WHERE {{ GRAPH ?g {{ ?s ?p ?o }} VALUES ?p {{ <{}> <{}> <{}> <{}> <{}> <{}> }} }} ORDER BY ?s ?p ?o",
            asm("precondition"),
            asm("postcondition"),
            asm("addEffect"),
            asm("deleteEffect"),
            asm("subtasks"),
            asm("computesPose")
        ))
        .into_iter()
        .filter_map(|r| Some((r[0].clone()?, r[1].clone()?, r[2].clone()?, file_of(&r[3]))))
        .collect();
        let primitives = all(format!(
            "SELECT ?p ?skill WHERE {{ ?p a <{}> . OPTIONAL {{ ?p <{}> ?skill }} }} ORDER BY ?p ?skill",
            asm("SkillPrimitive"),
            asm("primitiveOf")
        ))
        .into_iter()
        .filter_map(|r| Some((r[0].clone()?, r[1].clone())))
        .collect();
        let tasks = all(format!(
            "SELECT ?t ?k WHERE {{ {{ ?t a <{}> BIND(1 AS ?k) }} UNION {{ ?t a <{}> BIND(0 AS ?k) }} }} ORDER BY ?t",
            asm("Skill"),
            asm("StepTask")
        ))
        .into_iter()
        .filter_map(|r| Some((r[0].clone()?, r[1].as_deref() == Some("1"))))
        .collect();
        let methods = all(format!(
            "SELECT ?m ?t ?prio ?prim WHERE {{ ?m a <{}> ; <{}> ?t . OPTIONAL {{ ?m <{}> ?prio }} OPTIONAL {{ ?m <{}> ?prim }} }} ORDER BY ?m ?t ?prio ?prim",
            asm("SkillMethod"),
            asm("methodOf"),
            asm("methodPriority"),
            asm("usesPrimitive")
        ))
        .into_iter()
        .filter_map(|r| Some((r[0].clone()?, r[1].clone()?, r[2].clone(), r[3].clone())))
        .collect();
        DomainRows {
            conds,
            primitives,
            tasks,
            methods,
        }
    }

    /// The model's facts, read by [`load_domain`], give the domain (and the same
    /// located errors) that the SPARQL queries over the store give: the shipped KB, and
    /// a KB file that adds a skill with a malformed condition and a method whose
    /// subtask names nothing.
    #[test]
    fn the_domain_agrees_with_its_sparql_form() {
        let home = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let dir = tempfile::tempdir().unwrap();
        let extra = dir.path().join("extra.ttl");
        std::fs::write(
            &extra,
            "@prefix asm: <https://w3id.org/asmkb/ontology#> .\n\
             @prefix kb: <https://w3id.org/asmkb/kb#> .\n\
             kb:wiggle a asm:SkillPrimitive ; asm:primitiveOf kb:wiggling ;\n\
               asm:precondition \"holding(?arm, ?part\" .\n\
             kb:wiggling a asm:Skill .\n\
             kb:wiggleOnce a asm:SkillMethod ; asm:methodOf kb:wiggling ;\n\
               asm:methodPriority 2 ; asm:subtasks \"wiggle ; shake\" .\n",
        )
        .unwrap();
        let mission = home.join("examples/wrs2020-belt-drive.yaml");
        for (kb, malformed) in [
            (KbSettings::shipped(home.clone()), false),
            (
                KbSettings {
                    kb: vec![extra.clone()],
                    ..KbSettings::shipped(home.clone())
                },
                true,
            ),
        ] {
            let Ok(r) =
                Workspace::new(kb, Default::default()).reason(Some(MissionSource::File(&mission)))
            else {
                panic!("reasoning failed");
            };
            let new = compile_domain(&r.kb, model_domain_rows(&r.model));
            let old = compile_domain(&r.kb, sparql_domain_rows(&r.kb));
            assert_eq!(new.is_err(), malformed);
            match (&new, &old) {
                (Ok(a), Ok(b)) => {
                    assert_eq!(a, b);
                    assert!(a.operators.len() > 10 && a.tasks.len() > 5);
                }
                (Err(a), Err(b)) => {
                    let shown = |es: &[HtnError]| -> Vec<String> {
                        es.iter()
                            .map(|e| format!("{:?}", Diagnostic::from(e)))
                            .collect()
                    };
                    assert_eq!(shown(a), shown(b));
                    assert_eq!(a.len(), 2, "{:?}", shown(a));
                }
                _ => panic!("one form failed and the other did not"),
            }
        }
    }
}
