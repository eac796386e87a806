//! Fault injection in the simulated world: the fault catalog, spec strings
//! (`NAME[@TARGET][:ARG]`), a seeded PRNG and the [`Injector`] (a [`FaultHook`]).
//!
//! Every fault is modelled symbolically on the [`crate::bt::SimWorld`] state:
//!
//! | fault | where it fires | what the world does | symptom |
//! |---|---|---|---|
//! | `not-detected` | `DetectObject(part)` | the action fails | action failure |
//! | `sensor-noise` | `DetectObject(part)` | the detection is rejected (fails) | platform fault |
//! | `station-moved` | `IsAtStation(part)` | the condition reads false | condition failure |
//! | `grasp-failed` | `Grasp(part)` | the action fails | action failure |
//! | `part-not-in-hand` | `Grasp(part)` | reports success without its effects; `VerifyGrasp` then fails | condition failure |
//! | `alignment-failed` | `AlignToFeature(part)` | reports success without effects; `VerifyPose` then fails | condition failure |
//! | `part-dropped` | `AlignToFeature(part)` | the part leaves the hand (`in-hand`, `near` deleted, gripper empty), the action fails | action failure |
//! | `driver-dropout` | `Transport(part)` | this and every later action fail until `ResetDriver` runs | platform fault |
//! | `jammed` | `Screw(part)` | the action fails | action failure |
//! | `wrong-configuration` | the first `IsAligned(_, target)` that holds (the fasten's precondition) | reads false | condition failure |
//! | `part-substituted:TYPE` | the first `IsAligned(part, _)` that holds (in the fasten) | reads false; the observation carries the type | condition failure |
//! | `out-of-order@ATT` | the first action | `attached(ATT)` is added | state deviation |
//!
//! A fault fires `count` times (default 1, `NAME:N` for the countable ones), then the
//! world behaves nominally, so retries can succeed.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use crate::bt::{Fault, FaultHook, SimState, Status};
use crate::logic::Atom;

use super::model::Symptom;

/// One catalog entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CatalogEntry {
    pub name: &'static str,
    pub symptom: Symptom,
    /// The skill (local name) it occurs in.
    pub skill: &'static str,
    /// The leaf it fires on.
    pub leaf: &'static str,
    /// First order (recoverable by the ladder without new knowledge): drawn by random
    /// injection.
    pub first_order: bool,
    /// What `:ARG` means: `None` no argument, `Some("count")`, `Some("type")`.
    pub arg: Option<&'static str>,
}

/// The fault catalog (ontology/contingency.ttl, asm:faultName).
pub const CATALOG: &[CatalogEntry] = &[
    CatalogEntry {
        name: "wrong-configuration",
        symptom: Symptom::ConditionFailure,
        skill: "fasten",
        leaf: "IsAligned",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "station-moved",
        symptom: Symptom::ConditionFailure,
        skill: "detect",
        leaf: "IsAtStation",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "part-not-in-hand",
        symptom: Symptom::ConditionFailure,
        skill: "pickUp",
        leaf: "Grasp",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "alignment-failed",
        symptom: Symptom::ConditionFailure,
        skill: "align",
        leaf: "AlignToFeature",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "not-detected",
        symptom: Symptom::ActionFailure,
        skill: "detect",
        leaf: "DetectObject",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "grasp-failed",
        symptom: Symptom::ActionFailure,
        skill: "pickUp",
        leaf: "Grasp",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "driver-dropout",
        symptom: Symptom::PlatformFault,
        skill: "move",
        leaf: "Transport",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "sensor-noise",
        symptom: Symptom::PlatformFault,
        skill: "detect",
        leaf: "DetectObject",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "part-dropped",
        symptom: Symptom::ActionFailure,
        skill: "align",
        leaf: "AlignToFeature",
        first_order: true,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "jammed",
        symptom: Symptom::ActionFailure,
        skill: "fasten",
        leaf: "Screw",
        first_order: false,
        arg: Some("count"),
    },
    CatalogEntry {
        name: "part-substituted",
        symptom: Symptom::ConditionFailure,
        skill: "fasten",
        leaf: "IsAligned",
        first_order: false,
        arg: Some("type"),
    },
    CatalogEntry {
        name: "out-of-order",
        symptom: Symptom::StateDeviation,
        skill: "",
        leaf: "",
        first_order: false,
        arg: None,
    },
];

pub fn catalog_entry(name: &str) -> Option<&'static CatalogEntry> {
    CATALOG.iter().find(|e| e.name == name)
}

/// A parsed `NAME[@TARGET][:ARG]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FaultSpec {
    pub name: String,
    pub target: Option<String>,
    /// How many times it fires (default 1).
    pub count: u32,
    /// For `part-substituted`: the type found instead.
    pub observed_type: Option<String>,
}

impl FaultSpec {
    /// Parses a spec; errors name the problem and suggest the closest catalog name.
    pub fn parse(text: &str) -> Result<FaultSpec, String> {
        let t = text.trim();
        let (head, arg) = match t.split_once(':') {
            Some((h, a)) => (h, Some(a)),
            None => (t, None),
        };
        let (name, target) = match head.split_once('@') {
            Some((n, tg)) => (n, Some(tg)),
            None => (head, None),
        };
        let Some(entry) = catalog_entry(name) else {
            let names: Vec<&str> = CATALOG.iter().map(|e| e.name).collect();
            let best = names
                .iter()
                .map(|n| (strsim::jaro_winkler(n, name), *n))
                .fold((0.0, ""), |a, b| if b.0 > a.0 { b } else { a });
            let hint = if best.0 > 0.7 {
                format!("did you mean `{}`?", best.1)
            } else {
                format!("known faults: {}", names.join(", "))
            };
            return Err(format!("unknown fault `{name}` in `{t}`: {hint}"));
        };
        if let Some(tg) = target
            && tg.is_empty()
        {
            return Err(format!("`{t}`: empty target after `@`"));
        }
        let mut spec = FaultSpec {
            name: name.to_string(),
            target: target.map(str::to_string),
            count: 1,
            observed_type: None,
        };
        match (entry.arg, arg) {
            (_, None) => {
                if entry.arg == Some("type") {
                    return Err(format!(
                        "`{t}`: `{name}` needs the type found instead, e.g. `{name}:dowel`"
                    ));
                }
            }
            (Some("count"), Some(a)) => {
                spec.count = a.parse::<u32>().ok().filter(|&n| n >= 1).ok_or_else(|| {
                    format!("`{t}`: `{a}` is not a failure count (a whole number >= 1)")
                })?;
            }
            (Some("type"), Some(a)) if !a.is_empty() => spec.observed_type = Some(a.to_string()),
            (_, Some(a)) => {
                return Err(format!("`{t}`: `{name}` takes no argument (got `{a}`)"));
            }
        }
        if name == "out-of-order" && spec.target.is_none() {
            return Err(format!(
                "`{t}`: out-of-order needs the attachment done early, e.g. `out-of-order@a2`"
            ));
        }
        Ok(spec)
    }
}

impl std::fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.name)?;
        if let Some(t) = &self.target {
            write!(f, "@{t}")?;
        }
        if let Some(t) = &self.observed_type {
            write!(f, ":{t}")?;
        } else if self.count > 1 {
            write!(f, ":{}", self.count)?;
        }
        Ok(())
    }
}

/// SplitMix64: small, fast, good enough for Monte Carlo.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
}

/// A fault that fired: the monitor turns it into an [`super::Observation`].
#[derive(Debug, Clone, PartialEq)]
pub struct Fired {
    /// Identifies the contingency instance (repeated firings of one spec share it).
    pub instance: usize,
    pub name: String,
    pub symptom: Symptom,
    pub skill: String,
    /// The leaf that shows the symptom, with its ports.
    pub leaf: String,
    pub ports: Vec<(String, String)>,
    pub part: Option<String>,
    pub attachments: Vec<String>,
    pub observed_type: Option<String>,
    /// Index of the leaf call (actions and conditions, from 0) that showed it.
    pub call: usize,
}

#[derive(Debug, Clone)]
struct Armed {
    spec: FaultSpec,
    remaining: u32,
    instance: usize,
    /// `part-not-in-hand` / `alignment-failed`: waiting for the verifier of this part.
    waiting: Option<String>,
}

/// Injects faults: explicit specs, and random first-order faults at a per-action rate.
pub struct Injector {
    armed: Vec<Armed>,
    rate: f64,
    rng: Rng,
    next_instance: usize,
    /// Random one-shot faults waiting for their verifier (name, part, instance).
    random_waiting: Vec<(String, String, usize)>,
    /// driver-dropout in force: (instance) until ResetDriver.
    driver_down: Option<usize>,
    /// Index of the current leaf call (set by the monitor before each call).
    pub calls: usize,
    /// Fired faults not yet taken by the monitor.
    pub fired: Vec<Fired>,
    /// Times each fault name fired (for reports).
    pub fired_count: BTreeMap<String, u32>,
    first_action_done: bool,
}

fn port<'a>(ports: &'a [(String, String)], k: &str) -> Option<&'a str> {
    ports.iter().find(|(p, _)| p == k).map(|(_, v)| v.as_str())
}

fn atom(name: &str, args: &[&str]) -> Atom {
    Atom {
        name: name.into(),
        args: args.iter().map(|s| s.to_string()).collect(),
    }
}

/// Random faults and the action each can hit.
const RANDOM: &[(&str, &str)] = &[
    ("not-detected", "DetectObject"),
    ("sensor-noise", "DetectObject"),
    ("grasp-failed", "Grasp"),
    ("part-not-in-hand", "Grasp"),
    ("alignment-failed", "AlignToFeature"),
    ("part-dropped", "AlignToFeature"),
    ("driver-dropout", "Transport"),
];

impl Injector {
    pub fn new(specs: &[FaultSpec], rate: f64, seed: u64) -> Injector {
        Injector {
            armed: specs
                .iter()
                .enumerate()
                .map(|(i, s)| Armed {
                    spec: s.clone(),
                    remaining: s.count,
                    instance: i,
                    waiting: None,
                })
                .collect(),
            rate,
            rng: Rng::new(seed),
            next_instance: specs.len(),
            random_waiting: Vec::new(),
            driver_down: None,
            calls: 0,
            fired: Vec::new(),
            fired_count: BTreeMap::new(),
            first_action_done: false,
        }
    }

    /// A shared handle (the world owns one clone as a hook, the monitor another).
    pub fn shared(self) -> SharedInjector {
        SharedInjector(Rc::new(RefCell::new(self)))
    }

    /// Resets for a new trial with a new seed (Monte Carlo).
    pub fn reset(&mut self, specs: &[FaultSpec], seed: u64) {
        let rate = self.rate;
        *self = Injector::new(specs, rate, seed);
    }

    fn fire(&mut self, f: Fired) {
        *self.fired_count.entry(f.name.clone()).or_default() += 1;
        self.fired.push(f);
    }

    #[allow(clippy::too_many_arguments)]
    fn fired_at(
        &self,
        instance: usize,
        name: &str,
        leaf: &str,
        ports: &[(String, String)],
        observed_type: Option<String>,
        attachments: Vec<String>,
    ) -> Fired {
        let e = catalog_entry(name);
        Fired {
            instance,
            name: name.to_string(),
            symptom: e.map(|e| e.symptom).unwrap_or(Symptom::ActionFailure),
            skill: e.map(|e| e.skill.to_string()).unwrap_or_default(),
            leaf: leaf.to_string(),
            ports: ports.to_vec(),
            part: port(ports, "part").map(str::to_string),
            attachments,
            observed_type,
            call: self.calls,
        }
    }

    fn action_fault(
        &mut self,
        name: &str,
        action: &str,
        ports: &[(String, String)],
        instance: usize,
    ) -> Fault {
        let part = port(ports, "part").unwrap_or_default().to_string();
        let arm = port(ports, "arm").unwrap_or_default().to_string();
        match name {
            "not-detected" | "sensor-noise" | "grasp-failed" | "jammed" => {
                let f = self.fired_at(instance, name, action, ports, None, Vec::new());
                self.fire(f);
                Fault::Fail
            }
            "driver-dropout" => {
                let f = self.fired_at(instance, name, action, ports, None, Vec::new());
                self.fire(f);
                self.driver_down = Some(instance);
                Fault::Fail
            }
            "part-not-in-hand" | "alignment-failed" => Fault::Perturb {
                add: Vec::new(),
                del: Vec::new(),
                fail: false,
                skip_effects: true,
            },
            "part-dropped" => {
                let f = self.fired_at(instance, name, action, ports, None, Vec::new());
                self.fire(f);
                let target = port(ports, "target").unwrap_or_default().to_string();
                Fault::Perturb {
                    add: vec![atom("gripper-empty", &[&arm])],
                    del: vec![
                        atom("in-hand", &[&part, &arm]),
                        atom("gripper-closed", &[&arm]),
                        atom("near", &[&part, &target]),
                    ],
                    fail: true,
                    skip_effects: false,
                }
            }
            _ => Fault::None,
        }
    }
}

/// An [`Injector`] shared between the world (as its [`FaultHook`]) and the monitor.
#[derive(Clone)]
pub struct SharedInjector(pub Rc<RefCell<Injector>>);

impl SharedInjector {
    pub fn take_fired(&self) -> Vec<Fired> {
        std::mem::take(&mut self.0.borrow_mut().fired)
    }
    /// Told by the monitor after each action (driver resets).
    pub fn after_action(&self, action: &str, status: Status) {
        if action == crate::bt::synth::RESET_DRIVER && status == Status::Success {
            self.0.borrow_mut().driver_down = None;
        }
    }
}

impl FaultHook for SharedInjector {
    fn before_action(
        &mut self,
        action: &str,
        ports: &[(String, String)],
        state: &SimState,
    ) -> Fault {
        let mut inj = self.0.borrow_mut();
        let _ = state;
        let call = inj.calls;
        let helper = matches!(
            action,
            "MoveCamera" | "ResetDriver" | "RecordDetection" | "KeepLeastError"
        );
        if helper {
            return Fault::None;
        }
        if let Some(instance) = inj.driver_down {
            let mut f = inj.fired_at(instance, "driver-dropout", action, ports, None, Vec::new());
            f.call = call;
            inj.fire(f);
            return Fault::Fail;
        }
        if !inj.first_action_done {
            inj.first_action_done = true;
            let mut add = Vec::new();
            for i in 0..inj.armed.len() {
                if inj.armed[i].spec.name == "out-of-order" && inj.armed[i].remaining > 0 {
                    inj.armed[i].remaining = 0;
                    let att = inj.armed[i].spec.target.clone().unwrap_or_default();
                    let instance = inj.armed[i].instance;
                    let mut f = inj.fired_at(
                        instance,
                        "out-of-order",
                        action,
                        ports,
                        None,
                        vec![att.clone()],
                    );
                    f.call = call;
                    f.part = None;
                    inj.fire(f);
                    add.push(atom("attached", &[&att]));
                }
            }
            if !add.is_empty() {
                return Fault::Perturb {
                    add,
                    del: Vec::new(),
                    fail: false,
                    skip_effects: false,
                };
            }
        }
        let part = port(ports, "part");
        for i in 0..inj.armed.len() {
            let a = &inj.armed[i];
            if a.remaining == 0 || a.waiting.is_some() {
                continue;
            }
            let Some(e) = catalog_entry(&a.spec.name) else {
                continue;
            };
            if e.leaf != action {
                continue;
            }
            if let Some(t) = &a.spec.target
                && part != Some(t.as_str())
            {
                continue;
            }
            let name = a.spec.name.clone();
            let instance = a.instance;
            inj.armed[i].remaining -= 1;
            if matches!(name.as_str(), "part-not-in-hand" | "alignment-failed") {
                inj.armed[i].waiting = part.map(str::to_string);
            }
            return inj.action_fault(&name, action, ports, instance);
        }
        if inj.rate > 0.0 {
            let mut cands = RANDOM.iter().filter(|(_, a)| *a == action).map(|(n, _)| *n);
            let n = cands.clone().count();
            if n > 0 && inj.rng.next_f64() < inj.rate {
                let k = inj.rng.below(n);
                let Some(name) = cands.nth(k) else {
                    return Fault::None;
                };
                let instance = inj.next_instance;
                inj.next_instance += 1;
                if matches!(name, "part-not-in-hand" | "alignment-failed") {
                    inj.random_waiting.push((
                        name.to_string(),
                        part.unwrap_or_default().to_string(),
                        instance,
                    ));
                }
                return inj.action_fault(name, action, ports, instance);
            }
        }
        Fault::None
    }

    fn watches_condition(&self, condition: &str, value: bool) -> bool {
        // the conditions `observe_condition` acts on, with the value it acts on
        if value {
            matches!(condition, "IsAtStation" | "IsAligned")
        } else {
            matches!(condition, "VerifyGrasp" | "VerifyPose")
        }
    }

    fn observe_condition(
        &mut self,
        condition: &str,
        ports: &[(String, String)],
        value: bool,
    ) -> bool {
        let mut inj = self.0.borrow_mut();
        let call = inj.calls;
        let part = port(ports, "part");
        // verifiers of perturbed actions
        if !value && (condition == "VerifyGrasp" || condition == "VerifyPose") {
            let want = if condition == "VerifyGrasp" {
                "part-not-in-hand"
            } else {
                "alignment-failed"
            };
            for i in 0..inj.armed.len() {
                if inj.armed[i].spec.name == want
                    && inj.armed[i].waiting.is_some()
                    && inj.armed[i].waiting.as_deref() == part
                {
                    inj.armed[i].waiting = None;
                    let instance = inj.armed[i].instance;
                    let mut f = inj.fired_at(instance, want, condition, ports, None, Vec::new());
                    f.call = call;
                    inj.fire(f);
                    return value;
                }
            }
            if let Some(k) = inj
                .random_waiting
                .iter()
                .position(|(n, p, _)| n == want && Some(p.as_str()) == part)
            {
                let (_, _, instance) = inj.random_waiting.remove(k);
                let mut f = inj.fired_at(instance, want, condition, ports, None, Vec::new());
                f.call = call;
                inj.fire(f);
            }
            return value;
        }
        if value && condition == "IsAtStation" {
            for i in 0..inj.armed.len() {
                let a = &inj.armed[i];
                if a.spec.name != "station-moved" || a.remaining == 0 {
                    continue;
                }
                if a.spec.target.is_some() && a.spec.target.as_deref() != part {
                    continue;
                }
                inj.armed[i].remaining -= 1;
                let instance = inj.armed[i].instance;
                let mut f = inj.fired_at(
                    instance,
                    "station-moved",
                    condition,
                    ports,
                    None,
                    Vec::new(),
                );
                f.call = call;
                inj.fire(f);
                return false;
            }
        }
        if value && condition == "IsAligned" {
            let target = port(ports, "target");
            for i in 0..inj.armed.len() {
                let a = &inj.armed[i];
                if a.remaining == 0 {
                    continue;
                }
                let hit = match a.spec.name.as_str() {
                    "wrong-configuration" => {
                        a.spec.target.is_none() || a.spec.target.as_deref() == target
                    }
                    "part-substituted" => {
                        a.spec.target.is_none() || a.spec.target.as_deref() == part
                    }
                    _ => false,
                };
                if !hit {
                    continue;
                }
                let name = a.spec.name.clone();
                let ty = a.spec.observed_type.clone();
                inj.armed[i].remaining -= 1;
                let instance = inj.armed[i].instance;
                let mut f = inj.fired_at(instance, &name, condition, ports, ty, Vec::new());
                f.call = call;
                if name == "wrong-configuration" {
                    f.part = target.map(str::to_string);
                }
                inj.fire(f);
                return false;
            }
        }
        value
    }
}
