//! One robot cell: a posted mission's pipeline, its tree revisions and the state of
//! its contingencies.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use axum::http::StatusCode;
use serde_json::{Value, json};

use super::HttpError;
use crate::bt::btcpp::{self, Leaf};
use crate::bt::manifest::NodeKind;
use crate::bt::{self, BehaviorTreeDoc};
use crate::contingency::engine::Replanner;
use crate::contingency::faults::FaultCatalog;
use crate::contingency::{Decide, Decision, Observation, Symptom};
use crate::diag::Diagnostic;
use crate::kb::contingency::{Reasoner, fault_catalog};
use crate::kb::query_stream::{QueryEnd, QueryLimits};
use crate::mission_planner::MissionPlan;
use crate::workspace::{Failure, MissionSource, Pipeline, Workspace};

/// One version of the cell's plan and tree (0 the nominal one).
pub(super) struct Revision {
    pub xml: String,
    pub leaves: Vec<Leaf>,
    pub plan_json: Value,
    pub mission_plan: MissionPlan,
}

/// A contingency's attempts so far (by repair strategy) and decisions made for it.
#[derive(Default)]
struct Open {
    attempts: BTreeMap<String, u32>,
    decisions: usize,
    /// The attachments done when it opened: it is over once the world has moved past
    /// it (an attachment done since).
    done: Vec<String>,
}

pub(super) struct Cell {
    pub name: String,
    pub warnings: Vec<Diagnostic>,
    pipeline: Pipeline,
    replanner: Replanner,
    reasoner: Reasoner,
    catalog: FaultCatalog,
    revisions: Vec<Revision>,
    open: HashMap<String, Open>,
    /// The last replan, with the done list it was made from.
    replanned: Option<(Vec<String>, Replanned)>,
}

/// What a replan gave: its tree and mission plan.
#[derive(Clone)]
struct Replanned {
    doc: std::sync::Arc<BehaviorTreeDoc>,
    mission_plan: Option<std::sync::Arc<MissionPlan>>,
}

fn internal(e: impl std::fmt::Display) -> Failure {
    Failure::Internal(e.to_string())
}

fn revision(doc: &BehaviorTreeDoc, mission_plan: MissionPlan) -> Revision {
    let plan_json = serde_json::to_value(mission_plan.json(None)).unwrap_or(Value::Null);
    Revision {
        xml: bt::write_xml(doc),
        leaves: btcpp::leaves(doc),
        plan_json,
        mission_plan,
    }
}

fn bad(code: &str, message: impl Into<String>, hint: &str) -> HttpError {
    HttpError::new(StatusCode::UNPROCESSABLE_ENTITY, code, message, hint)
}

impl Cell {
    /// Builds the pipeline of the mission `text` (diagnostics name `<request>`), its
    /// nominal tree, and the repair brain's state.
    pub fn new(
        ws: &Workspace,
        text: &str,
        learning: Option<&crate::episodes::stats::Learning>,
    ) -> Result<Cell, Failure> {
        let source = MissionSource::Text {
            path: Path::new("<request>"),
            text,
        };
        let pipeline = ws.pipeline(source, &[])?;
        let doc = ws.synthesize(&pipeline)?;
        let replanner = Replanner::new(&pipeline).map_err(internal)?;
        let r = &pipeline.reasoned;
        let reasoner = match learning {
            Some(l) => Reasoner::learning(&r.kb, &r.model, l),
            None => Reasoner::new(&r.kb, &r.model),
        }
        .map_err(Failure::Invalid)?;
        let catalog = fault_catalog(&r.model).map_err(Failure::Invalid)?;
        let nominal = revision(&doc, pipeline.mission_plan.clone());
        let mut warnings = r.warnings.clone();
        warnings.extend(r.mate_diagnostics.iter().filter(|d| !d.is_error()).cloned());
        Ok(Cell {
            name: pipeline.mission_plan.mission.to_string(),
            warnings,
            pipeline,
            replanner,
            reasoner,
            catalog,
            revisions: vec![nominal],
            open: HashMap::new(),
            replanned: None,
        })
    }

    /// The mission's name, graph IRI and part types (part id -> type IRI), for the
    /// episode of a decision.
    pub fn identity(&self) -> (String, String, std::collections::BTreeMap<String, String>) {
        let info = self.pipeline.reasoned.kb.mission();
        (
            self.name.clone(),
            info.map(|m| m.graph.clone()).unwrap_or_default(),
            info.map(|m| m.parts.iter().cloned().collect())
                .unwrap_or_default(),
        )
    }

    /// Revision `n` (the latest without), with its number.
    pub fn revision(&self, n: Option<usize>) -> Result<(usize, &Revision), HttpError> {
        let last = self.revisions.len() - 1;
        let n = n.unwrap_or(last);
        self.revisions.get(n).map(|r| (n, r)).ok_or_else(|| {
            HttpError::new(
                StatusCode::NOT_FOUND,
                "unknown-revision",
                format!("revision {n} does not exist; the latest is {last}"),
                "leave ?revision out for the latest, or give 0 for the nominal version",
            )
        })
    }

    /// Runs a SPARQL query over the KB with this cell's mission.
    pub fn query(&self, text: &str, limits: &QueryLimits) -> Result<String, HttpError> {
        run_query(&self.pipeline.reasoned.kb, text, limits)
    }

    /// Decides on a failure report (see docs/SERVICE.md).
    pub fn failure(&mut self, report: &Value, max_decisions: usize) -> Result<Value, HttpError> {
        let node = report.get("node").cloned().unwrap_or(Value::Null);
        if !node.is_object() {
            return Err(HttpError::new(
                StatusCode::BAD_REQUEST,
                "bad-report",
                "the failure report has no `node` object",
                r#"send {"node": {"path": "...", "id": "...", "ports": {...}}, "done": [...]}"#,
            ));
        }
        let text = |v: &Value, k: &str| v.get(k).and_then(Value::as_str).unwrap_or("").to_string();
        let path = text(&node, "path");
        let leaf_id = text(&node, "id");
        let ports: Vec<(String, String)> = node
            .get("ports")
            .and_then(Value::as_object)
            .map(|m| {
                m.iter()
                    .map(|(k, v)| {
                        let v = v
                            .as_str()
                            .map(str::to_string)
                            .unwrap_or_else(|| v.to_string());
                        (k.clone(), v)
                    })
                    .collect()
            })
            .unwrap_or_default();
        let done: Vec<String> = match report.get("done") {
            None | Some(Value::Null) => Vec::new(),
            Some(Value::Array(a)) if a.iter().all(Value::is_string) => a
                .iter()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect(),
            Some(_) => {
                return Err(HttpError::new(
                    StatusCode::BAD_REQUEST,
                    "bad-report",
                    "`done` must be a list of attachment ids",
                    r#"e.g. "done": ["a0", "a1"]"#,
                ));
            }
        };
        let symptom_kind = report
            .get("symptom")
            .and_then(Value::as_str)
            .map(str::to_string);
        let extra_attempts: BTreeMap<String, u32> = report
            .get("attempts")
            .and_then(Value::as_object)
            .map(|m| {
                m.iter()
                    .filter_map(|(k, v)| Some((k.clone(), u32::try_from(v.as_u64()?).ok()?)))
                    .collect()
            })
            .unwrap_or_default();
        let known: Vec<String> = self
            .pipeline
            .reasoned
            .kb
            .mission()
            .map(|m| m.attachments.clone())
            .unwrap_or_default();
        if let Some(bad_id) = done.iter().find(|a| !known.contains(a)) {
            return Err(bad(
                "unknown-attachment",
                format!("`done` names `{bad_id}`, which the mission does not declare"),
                &crate::mission::suggest(bad_id, &known, "attachments"),
            ));
        }
        // a contingency is over once the world has moved past it: an attachment done
        // since it opened
        self.open
            .retain(|_, o| done.iter().all(|a| o.done.contains(a)));
        let current = self.revisions.len() - 1;

        // Out of order: the attachments done are not a prefix the plan allows. The
        // replan from a done list is kept for the next report with the same list.
        let replanned = match &self.replanned {
            Some((d, p)) if *d == done => p.clone(),
            _ => {
                let p = self
                    .replanner
                    .replan(&self.pipeline.policy, &done)
                    .map_err(|e| {
                        HttpError::from_failure(Failure::Invalid(vec![Diagnostic::error(
                            "replan", e,
                        )]))
                    })?;
                let p = Replanned {
                    doc: p.doc.clone(),
                    mission_plan: p.mission_plan.clone(),
                };
                self.replanned = Some((done.clone(), p.clone()));
                p
            }
        };
        let plan = &self.revisions[current].mission_plan;
        let mission_contingency = replanned
            .mission_plan
            .as_ref()
            .and_then(|m| m.contingency.clone());

        let leaves = &self.revisions[current].leaves;
        let step_done = |l: &Leaf| {
            let step = l
                .ports
                .iter()
                .find(|(k, _)| k == "step")
                .map(|(_, v)| v.as_str());
            let Some(i) = step.and_then(|s| s.strip_prefix('s')?.parse::<usize>().ok()) else {
                return false;
            };
            plan.steps.get(i).is_some_and(|s| {
                s.done
                    || (!s.attachments.is_empty()
                        && s.attachments.iter().all(|a| done.iter().any(|d| d == a)))
            })
        };
        let leaf = btcpp::find(leaves, &path, &leaf_id, &ports, |l| !step_done(l)).cloned();
        if leaf.is_none() && mission_contingency.is_none() {
            let ids: Vec<String> = leaves.iter().map(|l| l.path.clone()).take(5).collect();
            return Err(bad(
                "unknown-node",
                format!(
                    "no leaf of revision {current}'s tree has the path `{path}`, nor the ID `{leaf_id}` with those ports in a step not done"
                ),
                &format!(
                    "send the failed leaf's fullPath() (e.g. {}), or its registration ID and port values; GET /missions/{{id}}/leaves lists them",
                    ids.join(", ")
                ),
            ));
        }
        let part = leaf.as_ref().and_then(|l| {
            l.ports
                .iter()
                .find(|(k, _)| k == "part")
                .map(|(_, v)| v.clone())
        });
        let (kind, symptom) = match (&mission_contingency, &symptom_kind) {
            (Some(_), _) => ("out-of-order".to_string(), Symptom::StateDeviation),
            (None, Some(k)) => {
                let Some(fk) = self.catalog.get(k) else {
                    let names: Vec<String> =
                        self.catalog.names().iter().map(|s| s.to_string()).collect();
                    return Err(bad(
                        "unknown-fault",
                        format!("`symptom` names `{k}`, which no fault kind of the KB is"),
                        &crate::mission::suggest(k, &names, "fault kinds"),
                    ));
                };
                (fk.name.clone(), observed_symptom(leaf.as_ref(), fk.symptom))
            }
            (None, None) => {
                let l = leaf.as_ref().expect("a leaf when no mission contingency");
                match self.diagnose(l) {
                    Some(k) => k,
                    None => {
                        return Ok(json!({
                            "contingency": {"level": "unclassified", "order": null, "axis": null},
                            "repair": {"name": null, "rung": 4},
                            "action": "stop",
                            "revision": current,
                            "node": leaf_json(l),
                            "reason": format!(
                                "no fault kind of the KB strikes `{}` ({:?}): stop and ask the operator; declaring the fault kind in Turtle (asm:strikesNode) teaches the server",
                                l.id, l.kind
                            ),
                            "proof": null,
                        }));
                    }
                }
            }
        };
        let key = match &mission_contingency {
            Some(c) => format!("out-of-order@{}", c.done_attachment),
            None => format!("{kind}@{}", part.clone().unwrap_or_else(|| leaf_id.clone())),
        };
        let open = self.open.entry(key.clone()).or_insert_with(|| Open {
            done: done.clone(),
            ..Open::default()
        });
        for (k, n) in &extra_attempts {
            let e = open.attempts.entry(k.clone()).or_insert(0);
            *e = (*e).max(*n);
        }
        open.decisions += 1;
        let attempts = open.attempts.clone();
        let decisions = open.decisions;
        let step = leaf.as_ref().and_then(|l| {
            l.ports
                .iter()
                .find(|(k, _)| k == "step")
                .and_then(|(_, v)| v.strip_prefix('s')?.parse().ok())
        });
        let obs = Observation {
            fault: kind.clone(),
            node: leaf.as_ref().map(|l| l.path.clone()).unwrap_or_default(),
            node_id: leaf.as_ref().map(|l| l.id.clone()).unwrap_or_default(),
            symptom,
            skill: leaf.as_ref().and_then(|l| l.subtrees.first().cloned()),
            primitive: leaf.as_ref().map(|l| lower_first(&l.id)),
            step,
            attachments: match &mission_contingency {
                Some(c) => vec![c.done_attachment.clone()],
                None => done.clone(),
            },
            part: part.clone(),
            observed_type: None,
            facts: Vec::new(),
            attempts: attempts.clone(),
        };
        if decisions > max_decisions {
            return Ok(self.answer_stop(
                &kind,
                None,
                current,
                leaf.as_ref(),
                format!(
                    "{decisions} decisions for `{key}`, more than the server's limit of {max_decisions}: a safe stop"
                ),
            ));
        }
        let d = self
            .reasoner
            .decide(&obs)
            .map_err(|e| HttpError::from_failure(Failure::Internal(e)))?;
        let rung = d.rung.unwrap_or(4);
        let repair = d.repair.clone();
        if let Some(r) = &repair
            && let Some(o) = self.open.get_mut(&key)
        {
            *o.attempts.entry(r.clone()).or_insert(0) += 1;
        }
        let attempts_after = self
            .open
            .get(&key)
            .map(|o| o.attempts.clone())
            .unwrap_or_default();
        let mut out = json!({
            "contingency": {"level": d.level, "order": d.order, "axis": d.axis, "kind": kind, "key": key},
            "repair": {"name": repair, "rung": rung, "max_attempts": d.max_attempts, "pattern": d.pattern},
            "attempts": attempts_after,
            "node": leaf.as_ref().map(leaf_json),
            "proof": {"class": (*d.class_proof).clone(), "repair": (*d.repair_proof).clone()},
        });
        let (action, reason) = match (rung, &repair) {
            (_, None) | (4, _) => ("stop", stop_reason(&d)),
            (1, Some(r)) => (
                "resume",
                format!(
                    "{r} (rung 1, attempt {} of {}): re-tick the root; the steps done are skipped by their postcondition guards",
                    attempts_after.get(r).copied().unwrap_or(0),
                    d.max_attempts
                        .map(|m| m.to_string())
                        .unwrap_or_else(|| "-".into())
                ),
            ),
            (_, Some(r)) => {
                let doc = (*replanned.doc).clone();
                let mp = replanned
                    .mission_plan
                    .as_ref()
                    .map(|m| (**m).clone())
                    .unwrap_or_else(|| self.pipeline.mission_plan.clone());
                let mut why = format!(
                    "{r} (rung {rung}): replanned from done [{}]",
                    done.join(", ")
                );
                if let Some(c) = &mp.contingency {
                    why += &format!("; {}", c.reason);
                    if !c.undone.is_empty() {
                        why += &format!("; undo {}", c.undone.join(", "));
                    }
                    if !c.regrounded.is_empty() {
                        let names: Vec<String> =
                            c.regrounded.iter().map(|g| g.attachment.clone()).collect();
                        why += &format!("; pi-hat re-grounds {}", names.join(", "));
                    }
                }
                self.revisions.push(revision(&doc, mp));
                out["tree"] = json!(self.revisions.last().map(|r| r.xml.clone()));
                ("replace-tree", why)
            }
        };
        out["action"] = json!(action);
        out["reason"] = json!(reason);
        out["revision"] = json!(self.revisions.len() - 1);
        if action == "stop" {
            self.open.remove(&key);
        }
        Ok(out)
    }

    /// The fault kind a failed leaf shows, from the catalog: the kinds that strike its
    /// ID with the symptom its kind of node gives, the most likely (highest weight)
    /// first.
    fn diagnose(&self, l: &Leaf) -> Option<(String, Symptom)> {
        let want = match l.kind {
            NodeKind::Condition => Symptom::ConditionFailure,
            _ => Symptom::ActionFailure,
        };
        self.catalog
            .kinds()
            .iter()
            .filter(|k| k.leaves.iter().any(|x| x == &l.id))
            .filter(|k| observed_symptom(Some(l), k.symptom) == want)
            .max_by(|a, b| {
                a.weight
                    .total_cmp(&b.weight)
                    .then_with(|| b.name.cmp(&a.name))
            })
            .map(|k| (k.name.clone(), want))
    }

    fn answer_stop(
        &mut self,
        kind: &str,
        d: Option<&Decision>,
        current: usize,
        leaf: Option<&Leaf>,
        reason: String,
    ) -> Value {
        json!({
            "contingency": {"level": d.map(|d| d.level.clone()), "order": d.and_then(|d| d.order.clone()), "axis": d.and_then(|d| d.axis.clone()), "kind": kind},
            "repair": {"name": null, "rung": 4},
            "action": "stop",
            "revision": current,
            "node": leaf.map(leaf_json),
            "reason": reason,
            "proof": null,
        })
    }
}

/// The symptom a leaf shows: a condition node fails as a condition, an action as an
/// action; a kind that shows otherwise (a platform fault, a state deviation) keeps its
/// own.
fn observed_symptom(leaf: Option<&Leaf>, declared: Symptom) -> Symptom {
    match (leaf.map(|l| l.kind), declared) {
        (_, Symptom::PlatformFault | Symptom::StateDeviation) => declared,
        (Some(NodeKind::Condition), _) => Symptom::ConditionFailure,
        (Some(_), _) => Symptom::ActionFailure,
        (None, s) => s,
    }
}

fn stop_reason(d: &Decision) -> String {
    let mut s = match &d.repair {
        Some(r) => format!("{r} (rung 4): stop safely and hand over to the operator"),
        None => "no repair applies: stop safely and hand over to the operator".to_string(),
    };
    if let Some(m) = &d.missing_knowledge {
        s += &format!("; missing knowledge: {m}");
    }
    if !d.rejected.is_empty() {
        let r: Vec<String> = d
            .rejected
            .iter()
            .map(|(name, why)| format!("{name}: {why}"))
            .collect();
        s += &format!("; not chosen: {}", r.join("; "));
    }
    s
}

fn leaf_json(l: &Leaf) -> Value {
    json!({
        "path": l.path,
        "id": l.id,
        "uid": l.uid,
        "ports": l.ports.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<String, Value>>(),
    })
}

fn lower_first(s: &str) -> String {
    let mut c = s.chars();
    match c.next() {
        Some(f) => f.to_lowercase().collect::<String>() + c.as_str(),
        None => String::new(),
    }
}

fn run_query(
    kb: &crate::kb::KnowledgeBase,
    text: &str,
    limits: &QueryLimits,
) -> Result<String, HttpError> {
    crate::kb::query_stream::check_shape(text).map_err(|d| HttpError {
        status: StatusCode::BAD_REQUEST,
        body: json!({"errors": [Diagnostic::from(&d).to_json()]}),
    })?;
    let mut out: Vec<u8> = Vec::new();
    let end = kb
        .query_streamed(text, super::QUERY_FORMAT, limits, &mut out)
        .map_err(|e| HttpError {
            status: StatusCode::BAD_REQUEST,
            body: json!({"errors": [Diagnostic::from(&e).to_json()]}),
        })?;
    if let QueryEnd::Limit(l) = end {
        return Err(HttpError {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            body: json!({"errors": [Diagnostic::error("query-limit", l.describe(limits))
                .hint("narrow the query (LIMIT, tighter patterns), or start the server with larger query limits")
                .to_json()]}),
        });
    }
    String::from_utf8(out).map_err(|e| HttpError::from_failure(Failure::Internal(e.to_string())))
}

/// Runs a SPARQL query over the KB alone (loaded for the query).
pub(super) fn query_kb(
    ws: &Workspace,
    text: &str,
    limits: &QueryLimits,
) -> Result<String, HttpError> {
    let (kb, _) = ws.load(None).map_err(HttpError::from_failure)?;
    run_query(&kb, text, limits)
}
