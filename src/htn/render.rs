//! Text and JSON renderings of a task plan (hand-built JSON, stable shape).

use std::fmt::{self, Write};

use nalgebra::Isometry3;
use serde_json::{Value, json};

use super::plan::{PlannedPrimitive, TaskPlan};

fn pose_json(p: &Isometry3<f64>) -> Value {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    json!({"x": t.x, "y": t.y, "z": t.z, "qx": q.i, "qy": q.j, "qz": q.k, "qw": q.w})
}

fn pose_text(p: &Isometry3<f64>) -> String {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    let mut s = format!("({:.1}, {:.1}, {:.1})", t.x, t.y, t.z);
    if (q.w - 1.0).abs() > 1e-9 {
        let _ = write!(s, " q({:.3}, {:.3}, {:.3}, {:.3})", q.i, q.j, q.k, q.w);
    }
    s
}

fn params_text(p: &PlannedPrimitive) -> String {
    p.params
        .iter()
        .filter(|(k, _)| k.as_str() != "arm" && k.as_str() != "step")
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// ` arm left`, or nothing for a primitive no arm performs (`verifyPost`).
fn arm_text(p: &PlannedPrimitive) -> String {
    if p.arm.is_empty() {
        String::new()
    } else {
        format!(" arm {}", p.arm)
    }
}

impl TaskPlan {
    /// The task network (steps > skills > primitives, with arm and parameters), then the
    /// primitive sequence with its pre- and postconditions.
    pub fn to_text(&self) -> String {
        self.text().to_string()
    }

    /// [`TaskPlan::to_text`] written as it is formatted (print a large plan with this).
    pub fn text(&self) -> TaskPlanText<'_> {
        TaskPlanText(self)
    }

    /// `{"mission", "tasks": [{"step","kind","label","attachments","skills":[{"skill","method","primitives"}]}],
    /// "primitives": [{"index","step","skill","name","arm","params","poses","pre","post","add","del"}],
    /// "initial": [...], "goal": [...]}`; conditions are strings, one per clause.
    pub fn to_json(&self) -> Value {
        let clauses = |c: &crate::logic::Cnf| -> Value {
            Value::Array(c.0.iter().map(|c| json!(c.to_string())).collect())
        };
        let atoms = |v: &mut dyn Iterator<Item = &crate::logic::Atom>| -> Value {
            Value::Array(v.map(|a| json!(a.to_string())).collect())
        };
        json!({
            "mission": self.mission,
            "tasks": self.tasks.iter().map(|t| json!({
                "step": t.step,
                "kind": t.kind,
                "label": t.label,
                "attachments": t.attachments,
                "skills": t.skills.iter().map(|sk| json!({
                    "skill": sk.skill,
                    "method": sk.method,
                    "primitives": sk.primitives,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "primitives": self.primitives.iter().map(|p| json!({
                "index": p.index,
                "step": p.step,
                "skill": p.skill,
                "name": p.name,
                "arm": p.arm,
                "params": p.params,
                "poses": p.poses.iter().map(|(k, v)| (k.to_string(), pose_json(v))).collect::<serde_json::Map<_, _>>(),
                "pre": clauses(&p.pre()),
                "post": clauses(&p.post()),
                "add": atoms(&mut p.add().iter()),
                "del": atoms(&mut p.del().iter()),
            })).collect::<Vec<_>>(),
            "initial": atoms(&mut self.initial.0.iter()),
            "goal": atoms(&mut self.goal.iter()),
        })
    }
}

/// A task plan's text (see [`TaskPlan::text`]).
pub struct TaskPlanText<'a>(&'a TaskPlan);

impl fmt::Display for TaskPlanText<'_> {
    fn fmt(&self, s: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plan = self.0;
        writeln!(
            s,
            "task plan for {}: {}, {}",
            plan.mission,
            crate::diag::count(plan.tasks.len(), "step"),
            crate::diag::count(plan.primitives.len(), "primitive")
        )?;
        for t in &plan.tasks {
            writeln!(s, "step {} {}: {}", t.step, t.kind, t.label)?;
            for sk in &t.skills {
                writeln!(s, "  {} [{}]", sk.skill, sk.method)?;
                for &i in &sk.primitives {
                    if let Some(p) = plan.primitives.get(i) {
                        writeln!(s, "    #{i} {}({}){}", p.name, params_text(p), arm_text(p))?;
                    }
                }
            }
        }
        writeln!(s, "primitive sequence:")?;
        for p in &plan.primitives {
            writeln!(
                s,
                "#{} {}({}){}",
                p.index,
                p.name,
                params_text(p),
                arm_text(p)
            )?;
            writeln!(s, "    pre  {}", p.pre())?;
            writeln!(s, "    post {}", p.post())?;
            for (k, pose) in &p.poses {
                writeln!(s, "    pose {k} {}", pose_text(pose))?;
            }
        }
        Ok(())
    }
}
