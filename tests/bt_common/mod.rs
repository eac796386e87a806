//! Shared helpers of the behavior-tree tests and bench: hand-built task plans (the
//! paper's walk-through and a longer chain), the paper's repair policy, a scripted world.
#![allow(dead_code)]

use std::collections::{BTreeMap, HashMap};

use asmkb::bt::{
    ActionTemplate, Ports, PrecompiledRepair, RepairKind, RepairPolicy, RepairScope, Status,
    Verifier, World,
};
use asmkb::htn::plan::{Formulas, PlannedPrimitive, SkillUse, Task, TaskPlan};
use asmkb::logic::{Atom, Bindings, Cnf, State, parse_clause, parse_cnf};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

pub fn atom(s: &str) -> Atom {
    let c = parse_clause(s).unwrap();
    c.0[0].atom().unwrap()
}

fn cnf(clauses: &[&str]) -> Cnf {
    parse_cnf(clauses.iter().copied()).unwrap()
}

struct Builder {
    prims: Vec<PlannedPrimitive>,
    tasks: Vec<Task>,
}

impl Builder {
    #[allow(clippy::too_many_arguments)]
    fn prim(
        &mut self,
        step: usize,
        skill: &str,
        name: &str,
        arm: &str,
        params: &[(&str, &str)],
        pre: &[&str],
        post: &[&str],
        add: &[&str],
        del: &[&str],
    ) -> usize {
        let index = self.prims.len();
        let mut poses = asmkb::htn::Poses::new();
        if params.iter().any(|(k, _)| *k == "target") {
            poses.insert(
                "target".into(),
                Isometry3::from_parts(
                    Translation3::new(0.1 * step as f64, 0.25, 0.05),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5),
                ),
            );
        }
        self.prims.push(PlannedPrimitive {
            index,
            step,
            skill: skill.into(),
            name: name.into(),
            arm: arm.into(),
            params: params
                .iter()
                .map(|(k, v)| ((*k).into(), (*v).into()))
                .collect(),
            poses,
            formulas: Formulas::ground(
                cnf(pre),
                cnf(post),
                add.iter().map(|a| atom(a)).collect(),
                del.iter().map(|a| atom(a)).collect(),
            ),
            computes: Vec::new(),
        });
        index
    }

    /// detect, pickUp, move, align, then `finish` (fasten and/or release), verify.
    #[allow(clippy::too_many_arguments)]
    fn task(
        &mut self,
        kind: &str,
        label: &str,
        attachments: &[&str],
        part: &str,
        station: &str,
        target: &str,
        arm: &str,
        screw: Option<&[&str]>,
        release_adds: &[&str],
        extra_grasp_pre: &[&str],
    ) {
        let step = self.tasks.len();
        let s = step.to_string();
        let f = |t: &str| {
            t.replace("?part", part)
                .replace("?station", station)
                .replace("?target", target)
                .replace("?arm", arm)
                .replace("?step", &s)
        };
        let fv = |ts: &[&str]| ts.iter().map(|t| f(t)).collect::<Vec<_>>();
        fn r(v: &[String]) -> Vec<&str> {
            v.iter().map(|x| x.as_str()).collect()
        }
        let mut skills = Vec::new();
        let pp = &[("part", part), ("station", station)];
        let d = self.prim(
            step,
            "detect",
            "detectObject",
            arm,
            pp,
            &r(&fv(&[
                "camera-aimed(?station)",
                "at-station(?part, ?station)",
            ])),
            &r(&fv(&["detected(?part)", "pose-known(?part)"])),
            &r(&fv(&["detected(?part)", "pose-known(?part)"])),
            &[],
        );
        skills.push(SkillUse {
            skill: "detect".into(),
            method: "detect".into(),
            primitives: vec![d],
        });
        let pa = &[("part", part), ("arm", arm)];
        let mut cg_pre = fv(&["pose-known(?part)", "gripper-empty(?arm)"]);
        cg_pre.extend(extra_grasp_pre.iter().map(|t| f(t)));
        let c = self.prim(
            step,
            "pickUp",
            "computeGrasp",
            arm,
            pa,
            &r(&cg_pre),
            &r(&fv(&["grasp-computed(?part, ?arm)"])),
            &r(&fv(&["grasp-computed(?part, ?arm)"])),
            &[],
        );
        let g = self.prim(
            step,
            "pickUp",
            "grasp",
            arm,
            &[("part", part), ("arm", arm), ("station", station)],
            &r(&fv(&["grasp-computed(?part, ?arm)", "gripper-empty(?arm)"])),
            &r(&fv(&["in-hand(?part, ?arm)"])),
            &r(&fv(&["in-hand(?part, ?arm)", "gripper-closed(?arm)"])),
            &r(&fv(&["gripper-empty(?arm)", "at-station(?part, ?station)"])),
        );
        skills.push(SkillUse {
            skill: "pickUp".into(),
            method: "pickUp".into(),
            primitives: vec![c, g],
        });
        let pt = &[("part", part), ("arm", arm), ("target", target)];
        let t = self.prim(
            step,
            "move",
            "transport",
            arm,
            pt,
            &r(&fv(&["in-hand(?part, ?arm)"])),
            &r(&fv(&["near(?part, ?target)"])),
            &r(&fv(&["near(?part, ?target)"])),
            &[],
        );
        skills.push(SkillUse {
            skill: "move".into(),
            method: "move".into(),
            primitives: vec![t],
        });
        let a = self.prim(
            step,
            "align",
            "alignToFeature",
            arm,
            pt,
            &r(&fv(&["in-hand(?part, ?arm)", "near(?part, ?target)"])),
            &r(&fv(&["aligned(?part, ?target)"])),
            &r(&fv(&["aligned(?part, ?target)"])),
            &[],
        );
        skills.push(SkillUse {
            skill: "align".into(),
            method: "align".into(),
            primitives: vec![a],
        });
        if let Some(atts) = screw {
            let mut adds = fv(&["screwed(?part, ?target)"]);
            adds.extend(atts.iter().map(|x| format!("attached({x})")));
            let posts: Vec<String> = atts.iter().map(|x| format!("attached({x})")).collect();
            let sc = self.prim(
                step,
                "fasten",
                "screw",
                arm,
                &[
                    ("part", part),
                    ("arm", arm),
                    ("target", target),
                    ("attachment", atts[0]),
                ],
                &r(&fv(&["in-hand(?part, ?arm)", "aligned(?part, ?target)"])),
                &r(&posts),
                &r(&adds),
                &r(&fv(&["in-hand(?part, ?arm)"])),
            );
            skills.push(SkillUse {
                skill: "fasten".into(),
                method: "fastenByScrewing".into(),
                primitives: vec![sc],
            });
        }
        let mut radds = fv(&["gripper-empty(?arm)", "executed(?step)"]);
        radds.extend(release_adds.iter().map(|t| f(t)));
        let o = self.prim(
            step,
            "release",
            "openGripper",
            arm,
            pa,
            &r(&fv(&["gripper-closed(?arm)"])),
            &r(&fv(&["gripper-empty(?arm)"])),
            &r(&radds),
            &r(&fv(&["gripper-closed(?arm)", "in-hand(?part, ?arm)"])),
        );
        skills.push(SkillUse {
            skill: "release".into(),
            method: "release".into(),
            primitives: vec![o],
        });
        let v = self.prim(
            step,
            "verify",
            "verifyPost",
            arm,
            &[("step", s.as_str())],
            &r(&fv(&["executed(?step)"])),
            &r(&fv(&["postconditions-verified(?step)"])),
            &r(&fv(&["postconditions-verified(?step)"])),
            &[],
        );
        skills.push(SkillUse {
            skill: "verify".into(),
            method: "verify".into(),
            primitives: vec![v],
        });
        self.tasks.push(Task {
            step,
            kind: kind.to_string(),
            label: label.to_string(),
            attachments: attachments.iter().map(|x| x.to_string()).collect(),
            skills,
        });
    }
}

fn state(atoms: &[String]) -> State {
    let mut s = State::default();
    for a in atoms {
        s.add(atom(a));
    }
    s
}

/// The paper's walk-through: C+D -> B+C+D -> A+B+C+D (place pC on pD, screw pB
/// through pC into pD making a1 and a2, place pA on pC making a0). The grasp of pC
/// needs `in-configuration(pC, horizontal)`, a perception decision point.
pub fn paper_plan() -> TaskPlan {
    let mut b = Builder {
        prims: vec![],
        tasks: vec![],
    };
    b.task(
        "place",
        "place pC on pD",
        &[],
        "pC",
        "st1",
        "pD",
        "left",
        None,
        &["placed(pC, pD)"],
        &["in-configuration(pC, horizontal)"],
    );
    b.task(
        "attach",
        "attach a1+a2 (screw pB)",
        &["a1", "a2"],
        "pB",
        "st2",
        "pC",
        "right",
        Some(&["a1", "a2"]),
        &[],
        &[],
    );
    b.task(
        "attach",
        "attach a0 (place pA on pC)",
        &["a0"],
        "pA",
        "st3",
        "pC",
        "left",
        None,
        &["attached(a0)"],
        &[],
    );
    let initial: Vec<String> = [
        "camera-aimed(st1)",
        "camera-aimed(st2)",
        "camera-aimed(st3)",
        "at-station(pA, st3)",
        "at-station(pB, st2)",
        "at-station(pC, st1)",
        "at-station(pD, st4)",
        "gripper-empty(left)",
        "gripper-empty(right)",
        "in-configuration(pC, horizontal)",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    TaskPlan {
        mission: "paper-example".into(),
        tasks: b.tasks,
        primitives: b.prims,
        initial: state(&initial),
        goal: vec![
            atom("attached(a0)"),
            atom("attached(a1)"),
            atom("attached(a2)"),
        ],
    }
}

/// A tower of `n` parts: place p1 on p0, screw s2 into p1 ... alternating, 7-8
/// primitives per task, both arms. `n = 27` gives about 200 primitives.
pub fn chain_plan(n: usize) -> TaskPlan {
    let mut b = Builder {
        prims: vec![],
        tasks: vec![],
    };
    let mut initial = vec![
        "gripper-empty(left)".to_string(),
        "gripper-empty(right)".to_string(),
    ];
    let mut goal = Vec::new();
    for i in 1..=n {
        let part = format!("p{i}");
        let target = format!("p{}", i - 1);
        let station = format!("st{i}");
        let att = format!("a{i}");
        initial.push(format!("camera-aimed({station})"));
        initial.push(format!("at-station({part}, {station})"));
        let arm = if i % 2 == 0 { "right" } else { "left" };
        goal.push(atom(&format!("attached({att})")));
        if i % 3 == 0 {
            b.task(
                "attach",
                &format!("attach {att} (screw {part})"),
                &[&att],
                &part,
                &station,
                &target,
                arm,
                Some(&[att.as_str()]),
                &[],
                &[],
            );
        } else {
            let adds = [format!("attached({att})")];
            let adds: Vec<&str> = adds.iter().map(|s| s.as_str()).collect();
            b.task(
                "attach",
                &format!("attach {att} (place {part} on {target})"),
                &[&att],
                &part,
                &station,
                &target,
                arm,
                None,
                &adds,
                &[],
            );
        }
    }
    TaskPlan {
        mission: format!("chain-{n}"),
        tasks: b.tasks,
        primitives: b.prims,
        initial: state(&initial),
        goal,
    }
}

/// Checks that the plan is executable symbolically (every precondition holds in turn).
pub fn plan_is_sound(plan: &TaskPlan) -> Result<State, String> {
    let mut s = plan.initial.clone();
    for t in &plan.tasks {
        for su in &t.skills {
            for &i in &su.primitives {
                let p = &plan.primitives[i];
                if s.cnf(&p.pre(), &Bindings::new()) != Some(true) {
                    return Err(format!("{} (#{i}) pre {} fails", p.name, p.pre()));
                }
                for a in &p.del() {
                    s.remove(a);
                }
                for a in p.add() {
                    s.add(a);
                }
            }
        }
    }
    Ok(s)
}

/// The paper's policy: Table I repairs, VerifyGrasp after grasp, VerifyPose after
/// transport and alignment, the configuration decision point with its re-orient action.
pub fn paper_policy() -> RepairPolicy {
    let rep = |label: &str, scope: RepairScope, kind: RepairKind| PrecompiledRepair {
        label: label.into(),
        scope,
        kind,
        when: BTreeMap::new(),
    };
    RepairPolicy {
        repairs: vec![
            rep(
                "moveCameraAndRetry",
                RepairScope::Primitive("detectObject".into()),
                RepairKind::MoveCameraAndRetry { attempts: 4 },
            ),
            rep(
                "retryGrasp",
                RepairScope::Primitive("grasp".into()),
                RepairKind::Retry { attempts: 3 },
            ),
            rep(
                "resetDriverAndRetry",
                RepairScope::Primitive("transport".into()),
                RepairKind::ResetDriverAndRetry { attempts: 2 },
            ),
            rep(
                "retryPickUpSegment",
                RepairScope::Skill("pickUp".into()),
                RepairKind::RetryPickUpSegment { attempts: 3 },
            ),
        ],
        verifiers: vec![
            Verifier::new("grasp", "VerifyGrasp"),
            Verifier::new("transport", "VerifyPose"),
            Verifier::new("alignToFeature", "VerifyPose"),
        ],
        perceived: vec!["in-configuration".into()],
        achievers: vec![ActionTemplate {
            name: "reorientPart".into(),
            params: vec!["part".into(), "configuration".into(), "arm".into()],
            pre: parse_cnf(["pose-known(?part)", "gripper-empty(?arm)"]).unwrap(),
            post: parse_cnf(["in-configuration(?part, ?configuration)"]).unwrap(),
            add: vec![
                parse_clause("in-configuration(?part, ?configuration)")
                    .unwrap()
                    .0
                    .remove(0),
            ],
            del: vec![],
        }],
    }
}

/// A scripted world for the engine tests: each leaf ID returns what `results` says
/// (default SUCCESS / true); every tick and halt is counted.
#[derive(Default)]
pub struct Scripted {
    pub results: HashMap<String, Status>,
    /// Results consumed one per tick before falling back to `results`.
    pub queue: HashMap<String, Vec<Status>>,
    pub ticks: HashMap<String, usize>,
    pub halts: HashMap<String, usize>,
    pub order: Vec<String>,
}

impl Scripted {
    pub fn set(&mut self, id: &str, s: Status) {
        self.results.insert(id.to_string(), s);
    }
    pub fn ticks(&self, id: &str) -> usize {
        self.ticks.get(id).copied().unwrap_or(0)
    }
    pub fn halts(&self, id: &str) -> usize {
        self.halts.get(id).copied().unwrap_or(0)
    }
    fn next(&mut self, id: &str) -> Status {
        *self.ticks.entry(id.to_string()).or_default() += 1;
        self.order.push(id.to_string());
        if let Some(q) = self.queue.get_mut(id)
            && !q.is_empty()
        {
            return q.remove(0);
        }
        self.results.get(id).copied().unwrap_or(Status::Success)
    }
}

fn key(id: &str, ports: &Ports<'_>) -> String {
    match ports.get("key") {
        Some(k) if !k.is_empty() => format!("{id}:{k}"),
        _ => id.to_string(),
    }
}

impl World for Scripted {
    fn tick_action(&mut self, id: &str, ports: &mut Ports<'_>) -> Status {
        let key = key(id, ports);
        self.next(&key)
    }
    fn check_condition(&mut self, id: &str, ports: &Ports<'_>) -> bool {
        let key = key(id, ports);
        self.next(&key) == Status::Success
    }
    fn halt(&mut self, id: &str, ports: &Ports<'_>) {
        let key = key(id, ports);
        *self.halts.entry(key).or_default() += 1;
    }
}

/// A document for engine tests from an XML body: custom nodes `A`..`F` (Actions) and
/// `C1`..`C3` (Conditions), each with an optional `key` port.
pub fn test_xml(body: &str) -> String {
    let mut models = String::new();
    for a in ["A", "B", "C", "D", "E", "F", "Echo"] {
        models.push_str(&format!(
            "    <Action ID=\"{a}\">\n      <input_port name=\"key\" type=\"std::string\" default=\"\"/>\n      <output_port name=\"out\" type=\"std::string\" default=\"\"/>\n    </Action>\n"
        ));
    }
    for c in ["C1", "C2", "C3"] {
        models.push_str(&format!(
            "    <Condition ID=\"{c}\">\n      <input_port name=\"key\" type=\"std::string\" default=\"\"/>\n    </Condition>\n"
        ));
    }
    format!(
        "<?xml version=\"1.0\"?>\n<root BTCPP_format=\"4\" main_tree_to_execute=\"Main\">\n{body}\n  <TreeNodesModel>\n{models}  </TreeNodesModel>\n</root>\n"
    )
}
