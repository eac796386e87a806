//! The task and execution stages on the command line: `plan --tasks`, `bt`, `run`.
//!
//! Each command runs the pipeline up to its stage: KB + rules -> mission plan ->
//! HTN task plan (validated) -> behavior tree (with the KB's precompiled repairs) ->
//! ticks in the simulated world.

use std::path::{Path, PathBuf};

use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::{Value, json};

use super::reason::reason_from;
use super::{Failure, KbArgs, MissionSource, Reasoned, RuleArgs, write_atomically};
use crate::bt::{self, BehaviorTreeDoc, RepairPolicy, SimWorld, Status, Tree};
use crate::diag::Diagnostic;
use crate::htn::{self, TaskPlan};
use crate::kb::{domain, policy};
use crate::mission_planner::{self, MissionPlan, PlanJson};

/// Everything the pipeline produced for one mission.
pub struct Pipeline {
    pub reasoned: Reasoned,
    pub mission_plan: MissionPlan,
    pub task_plan: TaskPlan,
    pub policy: RepairPolicy,
}

fn invalid<E>(e: &E) -> Failure
where
    for<'a> &'a E: Into<Diagnostic>,
{
    Failure::Invalid(vec![e.into()])
}

/// `--done` ids as attachment indices; an unknown id is an error with a suggestion.
pub fn resolve_done(
    problem: &mission_planner::PlanProblem,
    done: &[String],
) -> Result<Vec<usize>, Failure> {
    done.iter()
        .map(|id| {
            problem
                .attachments
                .iter()
                .position(|a| &a.id == id)
                .ok_or_else(|| {
                    let ids: Vec<String> =
                        problem.attachments.iter().map(|a| a.id.clone()).collect();
                    Failure::Invalid(vec![
                        Diagnostic::error(
                            "unknown-attachment",
                            format!("--done names `{id}`, which the mission does not declare"),
                        )
                        .hint(crate::mission::suggest(
                            id,
                            &ids,
                            "attachments",
                        )),
                    ])
                })
        })
        .collect()
}

/// KB + rules -> mission plan (replanned from `done`) -> validated task plan. The
/// geometry's warnings are reported on stderr.
pub fn pipeline(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    done: &[String],
) -> Result<Pipeline, Failure> {
    let (p, warnings) = pipeline_quiet(kb, rules, MissionSource::File(mission), done)?;
    if !warnings.is_empty() {
        super::report(&warnings);
    }
    Ok(p)
}

/// [`pipeline`] with the mission from a [`MissionSource`], returning the geometry's
/// warnings instead of reporting them (a pipeline rebuilt ahead of need, which nobody
/// may use, should not print them; the KB's own load warnings, printed by
/// [`super::load_all_from`], are the ones the first load printed).
pub fn pipeline_quiet(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: MissionSource<'_>,
    done: &[String],
) -> Result<(Pipeline, Vec<Diagnostic>), Failure> {
    let (r, geometry) = reason_from(kb, rules, Some(mission), true)?;
    r.require_mates()?;
    let problem = r.kb.plan_problem(&r.model)?;
    let idx = resolve_done(&problem, done)?;
    let mission_plan = if idx.is_empty() {
        mission_planner::plan(&problem)
    } else {
        mission_planner::replan(&problem, &idx)
    }
    .map_err(|e| invalid(&e))?;
    let dom = domain::load_domain(&r.kb, &r.model)
        .map_err(|es| Failure::Invalid(es.iter().map(Diagnostic::from).collect()))?;
    let task_problem =
        domain::task_problem(&r.kb, &r.model, &mission_plan).map_err(|e| invalid(&e))?;
    let limits = rules.plan.htn_limits()?;
    let task_plan = htn::plan_tasks_owned(task_problem, &dom, &limits).map_err(|e| {
        let mut d: Diagnostic = (&e).into();
        if let htn::HtnError::Limit { kind, .. } = &e {
            d.hint = Some(
                match kind {
                    htn::LimitKind::Time => "raise the limit with --plan-timeout SECONDS",
                    htn::LimitKind::Expansions => {
                        "raise the limit with --max-expansions N, or give methods stronger preconditions"
                    }
                    htn::LimitKind::Depth => {
                        "a method probably recurses without progress (check its subtasks); --max-plan-depth N raises the limit"
                    }
                }
                .into(),
            );
            Failure::Limit(d)
        } else {
            Failure::Invalid(vec![d])
        }
    })?;
    htn::validate(&task_plan).map_err(|e| {
        Failure::Internal(format!(
            "the task plan does not validate: {}",
            Diagnostic::from(&e)
        ))
    })?;
    let policy = policy::repair_policy(&r.model)?;
    Ok((
        Pipeline {
            reasoned: r,
            mission_plan,
            task_plan,
            policy,
        },
        geometry.warnings,
    ))
}

/// A value of a JSON object written by [`print_tasks`].
enum Entry<'a> {
    Value(&'a Value),
    Plan(&'a PlanJson<'a>),
}

/// A JSON object of [`Entry`]s, in the given order.
struct Entries<'a>(Vec<(&'a str, Entry<'a>)>);

impl Serialize for Entries<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(self.0.len()))?;
        for (k, v) in &self.0 {
            match v {
                Entry::Value(v) => m.serialize_entry(k, v)?,
                Entry::Plan(p) => m.serialize_entry(k, p)?,
            }
        }
        m.end()
    }
}

/// `asmkb plan MISSION --tasks`.
pub fn print_tasks(p: &Pipeline, json: bool) -> Result<(), Failure> {
    if json {
        // the task plan's keys with `mission_plan` and `valid`, in sorted order as a
        // `Value` prints them; the mission plan is serialized as it is written
        let tasks = p.task_plan.to_json();
        let plan = p.mission_plan.json(None);
        let valid = json!(true);
        let mut entries: Vec<(&str, Entry)> = vec![
            ("mission_plan", Entry::Plan(&plan)),
            ("valid", Entry::Value(&valid)),
        ];
        if let Value::Object(m) = &tasks {
            entries.extend(m.iter().map(|(k, v)| (k.as_str(), Entry::Value(v))));
        }
        entries.sort_by_key(|(k, _)| *k);
        super::json_to_stdout(&Entries(entries))
    } else {
        super::to_stdout(|w| {
            // the mission plan in one line per level (its text lists every step's whole
            // subassembly: thousands of characters on the WRS example)
            let m = &p.mission_plan;
            writeln!(
                w,
                "mission plan: {} in {} (asmkb plan MISSION prints the order)",
                crate::diag::count(m.steps.len(), "step"),
                crate::diag::count(m.levels.len(), "level")
            )?;
            write!(w, "{}", p.task_plan.text())?;
            writeln!(
                w,
                "plan valid: every precondition held before its primitive, every postcondition after it, and the goal at the end"
            )
        })
    }
}

/// `asmkb bt MISSION -o tree.xml [--dot | --svg FILE]`.
pub fn cmd_bt(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    output: Option<&Path>,
    dot: bool,
    svg: Option<&Path>,
) -> Result<(), Failure> {
    let p = pipeline(kb, rules, mission, &[])?;
    let doc = bt::synthesize(&p.task_plan, &p.policy).map_err(|e| invalid(&e))?;
    rules.plan.check_tree(&doc, "the synthesized tree")?;
    let xml = bt::write_xml(&doc);
    match output {
        Some(path) => {
            write_atomically(path, xml.as_bytes())?;
            eprintln!(
                "wrote {}: {}, {}, {}",
                path.display(),
                crate::diag::count(doc.trees.len(), "tree"),
                crate::diag::count(doc.node_count(), "node"),
                crate::diag::count(doc.models.len(), "node model")
            );
        }
        None if !dot => print!("{xml}"),
        None => {}
    }
    if dot {
        print!("{}", bt::to_dot(&doc));
    }
    if let Some(path) = svg {
        write_atomically(path, bt::doc_to_svg(&doc).as_bytes())?;
    }
    Ok(())
}

/// The result of running a tree in the simulated world.
pub struct RunReport {
    pub status: Status,
    pub ticks: usize,
    pub actions: usize,
    pub attachments_done: Vec<String>,
    pub goal_reached: bool,
}

/// Ticks `doc` in the simulated world until it stops running (bounded).
pub fn run_tree(
    plan: &TaskPlan,
    doc: &BehaviorTreeDoc,
    policy: &RepairPolicy,
    max_ticks: usize,
) -> Result<(RunReport, SimWorld), Failure> {
    let mut tree = Tree::build_validated(doc)
        .map_err(|es| Failure::Invalid(es.iter().map(Diagnostic::from).collect()))?;
    let mut world = SimWorld::new(plan, doc, policy);
    let mut ticks = 0;
    let mut status = Status::Running;
    while status == Status::Running && ticks < max_ticks {
        status = tree.tick_once(&mut world);
        ticks += 1;
    }
    let goal_reached = world.all_hold(&plan.goal);
    let attachments_done = world.attachments_done();
    let actions = world.log.len();
    Ok((
        RunReport {
            status,
            ticks,
            actions,
            attachments_done,
            goal_reached,
        },
        world,
    ))
}

/// `asmkb run MISSION` or `asmkb run --tree tree.xml --mission MISSION`.
pub fn cmd_run(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    tree: Option<&PathBuf>,
    json: bool,
    max_ticks: usize,
) -> Result<(), Failure> {
    let p = pipeline(kb, rules, mission, &[])?;
    let doc = match tree {
        Some(path) => {
            let shown = path.display().to_string();
            let bytes = crate::kb::load::read_bounded(path, &shown, kb.max_file_size)
                .map_err(|d| Failure::Invalid(vec![d]))?;
            let text = String::from_utf8(bytes).map_err(|_| {
                Failure::Invalid(vec![
                    Diagnostic::error("invalid-utf8", format!("{shown} is not valid UTF-8"))
                        .hint("save the tree as UTF-8"),
                ])
            })?;
            let doc = bt::xml::read_xml_limited(&text, rules.plan.max_tree_nodes).map_err(
                |es| match es
                    .iter()
                    .find(|e| matches!(e, bt::BtError::TooManyNodes { .. }))
                {
                    Some(e) => Failure::Limit(
                        e.to_diagnostic(&shown)
                            .hint("raise the limit with --max-tree-nodes N"),
                    ),
                    None => Failure::Invalid(es.iter().map(|e| e.to_diagnostic(&shown)).collect()),
                },
            )?;
            rules.plan.check_tree(&doc, &shown)?;
            doc
        }
        None => {
            let doc = bt::synthesize(&p.task_plan, &p.policy).map_err(|e| invalid(&e))?;
            rules.plan.check_tree(&doc, "the synthesized tree")?;
            doc
        }
    };
    let (report, _world) = run_tree(&p.task_plan, &doc, &p.policy, max_ticks)?;
    let status = format!("{:?}", report.status).to_uppercase();
    if json {
        let v = json!({
            "mission": p.mission_plan.mission,
            "status": status,
            "ticks": report.ticks,
            "actions": report.actions,
            "attachments_done": report.attachments_done,
            "goal_reached": report.goal_reached,
            "contingencies": [],
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
    } else {
        println!(
            "{status} after {}, {}; {} done; goal {}",
            crate::diag::count(report.ticks, "tick"),
            crate::diag::count(report.actions, "action"),
            crate::diag::count(report.attachments_done.len(), "attachment"),
            if report.goal_reached {
                "reached"
            } else {
                "NOT reached"
            }
        );
    }
    if report.status == Status::Success && report.goal_reached {
        Ok(())
    } else if report.status == Status::Running {
        Err(Failure::Limit(tick_limit(max_ticks)))
    } else {
        Err(Failure::Reported(1))
    }
}

/// The diagnostic of a run stopped by `--max-ticks`.
pub fn tick_limit(max_ticks: usize) -> Diagnostic {
    Diagnostic::error(
        "tick-limit",
        format!(
            "the run stopped after {} of the tree without finishing",
            crate::diag::count(max_ticks, "tick")
        ),
    )
    .hint("raise the limit with --max-ticks N")
}
