//! The task and execution stages on the command line: `plan --tasks`, `bt`, `run`.
//!
//! Each command runs the pipeline up to its stage: KB + rules -> mission plan ->
//! HTN task plan (validated) -> behavior tree (with the KB's precompiled repairs) ->
//! ticks in the simulated world.

use std::path::{Path, PathBuf};

use serde::ser::{Serialize, SerializeMap, Serializer};
use serde_json::{Value, json};

use super::{Failure, KbArgs, Pipeline, RuleArgs, write_atomically};
use crate::bt::{self, RepairPolicy, Status};
use crate::diag::Diagnostic;
use crate::htn::TaskPlan;
use crate::mission_planner::PlanJson;
use crate::workspace::Plans;

fn invalid<E>(e: &E) -> Failure
where
    for<'a> &'a E: Into<Diagnostic>,
{
    Failure::Invalid(vec![e.into()])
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

/// Where `asmkb bt` writes the tree.
pub struct BtOutputs<'a> {
    /// `-o FILE` (the XML on stdout otherwise, unless `dot` or `json`).
    pub xml: Option<&'a Path>,
    pub dot: bool,
    pub svg: Option<&'a Path>,
    /// A JSON summary on stdout instead of the XML.
    pub json: bool,
}

/// What a batch command plans from: the batch's memory guard, the mission's name, the
/// task plan and the repair policy.
type Batch = (
    crate::allocator::BatchMemory,
    String,
    TaskPlan,
    RepairPolicy,
);

/// A batch command's plans (`asmkb bt`, a nominal `asmkb run`), the warnings printed:
/// the KB and the model are dropped once the task planner's inputs are read, and while
/// the guard lives the stages free what the next does not need (freed pages go back to
/// the OS, large blocks as the mission's size goes; allocator docs). A file that cannot
/// be read fails when it is read.
fn batch_plans(kb: &KbArgs, rules: &RuleArgs, mission: &Path) -> Result<Batch, Failure> {
    let input = std::fs::metadata(mission).map_or(0, |m| m.len());
    let memory = crate::allocator::BatchMemory::enable(input);
    let (p, warnings) =
        super::workspace(kb, rules)?.plans(crate::workspace::MissionSource::File(mission), &[])?;
    super::report(&warnings);
    let Plans {
        mission,
        task_plan,
        policy,
    } = p;
    Ok((memory, mission, task_plan, policy))
}

/// `asmkb bt MISSION -o tree.xml [--dot | --svg FILE | --json]`.
pub fn cmd_bt(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    out: &BtOutputs,
) -> Result<(), Failure> {
    // the task plan is dropped before the tree is made of nodes: a large mission never
    // holds the store, the task plan and the tree at once
    let (_memory, mission_name, task_plan, policy) = batch_plans(kb, rules, mission)?;
    let staged = bt::synthesize_staged(&task_plan, &policy).map_err(|e| invalid(&e))?;
    drop((task_plan, policy));
    let doc = staged.finish();
    crate::allocator::mark("tree");
    rules.plan.check_tree(&doc, "the synthesized tree")?;
    let xml = bt::write_xml(&doc);
    crate::allocator::mark("xml");
    match out.xml {
        Some(path) => {
            write_atomically(path, xml.as_bytes())?;
            if !out.json {
                eprintln!(
                    "wrote {}: {}, {}, {}",
                    path.display(),
                    crate::diag::count(doc.trees.len(), "tree"),
                    crate::diag::count(doc.node_count(), "node"),
                    crate::diag::count(doc.models.len(), "node model")
                );
            }
        }
        None if !out.dot && !out.json => print!("{xml}"),
        None => {}
    }
    if out.dot {
        print!("{}", bt::to_dot(&doc));
    }
    if let Some(path) = out.svg {
        write_atomically(path, bt::doc_to_svg(&doc).as_bytes())?;
    }
    if out.json {
        let shown = |p: Option<&Path>| p.map(|p| p.display().to_string());
        super::json_to_stdout(&json!({
            "mission": mission_name,
            "trees": doc.trees.len(),
            "nodes": doc.node_count(),
            "models": doc.models.len(),
            "file": shown(out.xml),
            "svg": shown(out.svg),
        }))?;
    }
    Ok(())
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
    // a batch as `asmkb bt`; the world is made first, so the plan is dropped before the
    // tree is built (and, synthesized, before the document is made of nodes), and the
    // document before the run
    let (_memory, mission_name, task_plan, policy) = batch_plans(kb, rules, mission)?;
    let goal = task_plan.goal.clone();
    let (doc, world) = match tree {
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
            let doc = bt::xml::read_xml_limited(&text, rules.plan.read_limit(text.len())).map_err(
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
            let world = bt::SimWorld::new(&task_plan, &doc, &policy);
            drop((task_plan, policy));
            (doc, world)
        }
        None => {
            let staged = bt::synthesize_staged(&task_plan, &policy).map_err(|e| invalid(&e))?;
            let world = bt::SimWorld::with_manifests(&task_plan, staged.models(), &policy);
            drop((task_plan, policy));
            let doc = staged.finish();
            rules.plan.check_tree(&doc, "the synthesized tree")?;
            (doc, world)
        }
    };
    let run = crate::workspace::Run::in_world(&doc, world, goal)?;
    drop(doc);
    crate::allocator::mark("run built");
    let (report, _world) = run.finish(max_ticks);
    let status = format!("{:?}", report.status).to_uppercase();
    if json {
        let v = json!({
            "mission": mission_name,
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
