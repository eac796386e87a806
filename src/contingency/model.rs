//! What the monitor observes and what the classifier decides: the typed boundary
//! between the execution side (behavior trees, the simulated world, fault injection)
//! and the knowledge side (the KB and its classification and repair rules).

use std::collections::BTreeMap;

use crate::logic::Atom;

/// How the failure showed itself in the tree (the paper's monitoring rule: an action
/// failure suggests a skill contingency, a condition failure a task contingency).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Symptom {
    /// An action node returned FAILURE.
    ActionFailure,
    /// A condition node (pre/postcondition, VerifyGrasp, VerifyPose) returned FAILURE.
    ConditionFailure,
    /// The world departs from the plan without a node failing (an attachment done early).
    StateDeviation,
    /// The platform misbehaved (a driver dropped out, noisy sensors).
    PlatformFault,
}

impl Symptom {
    /// The local name of the `asm:Symptom` individual.
    pub fn local_name(self) -> &'static str {
        match self {
            Symptom::ActionFailure => "actionFailure",
            Symptom::ConditionFailure => "conditionFailure",
            Symptom::StateDeviation => "stateDeviation",
            Symptom::PlatformFault => "platformFault",
        }
    }
}

/// One contingency as the monitor saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// The contingency kind diagnosed, as the fault catalog names it
    /// (`not-detected`, `part-substituted`, ...); in the simulator, the injected fault.
    pub fault: String,
    /// The failing node's path in the tree (`Main/place pC on pD/DetectByCamera/DetectObject`).
    pub node: String,
    /// The failing node's ID (`DetectObject`, `IsInHand`).
    pub node_id: String,
    pub symptom: Symptom,
    /// Skill and primitive local names where it happened (`detect`, `detectObject`).
    pub skill: Option<String>,
    pub primitive: Option<String>,
    /// Mission step index, attachment ids and part ids involved.
    pub step: Option<usize>,
    pub attachments: Vec<String>,
    pub part: Option<String>,
    /// For `part-substituted`: the part type found instead (its KB local name).
    pub observed_type: Option<String>,
    /// World facts at the moment of failure (for the record and the explanation).
    pub facts: Vec<Atom>,
    /// Repairs already attempted for this contingency: strategy local name -> count.
    pub attempts: BTreeMap<String, u32>,
}

/// The classification and the chosen repair, each with its proof (JSON of the rule
/// engine's proof tree).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// `mission`, `task`, `skill` or `unclassified`.
    pub level: String,
    /// `first` or `higher`; `None` when unclassified.
    pub order: Option<String>,
    /// `procedural`, `elemental` or `grounding`; `None` when unclassified.
    pub axis: Option<String>,
    /// The chosen repair strategy's local name (`moveCameraAndRetry`), if any applies.
    pub repair: Option<String>,
    /// Its rung on the escalation ladder: 1 precompiled local repair, 2 task replan,
    /// 3 mission replan, 4 operator.
    pub rung: Option<u32>,
    /// Its `asm:maxAttempts`.
    pub max_attempts: Option<u32>,
    /// Its behavior-tree pattern when precompiled (`retry`, `move-camera-and-retry`, ...).
    pub pattern: Option<String>,
    /// Missing knowledge to report to the operator (`compliance`), if the repair says so.
    pub missing_knowledge: Option<String>,
    /// Repairs that applied to the kind but were not chosen, with why.
    pub rejected: Vec<(String, String)>,
    pub class_proof: std::sync::Arc<serde_json::Value>,
    pub repair_proof: std::sync::Arc<serde_json::Value>,
}

/// Classifies an observation and chooses a repair; implemented over the KB
/// (`kb::contingency::Reasoner`), or by a stub in tests.
pub trait Decide {
    fn decide(&mut self, obs: &Observation) -> Result<Decision, String>;
}
