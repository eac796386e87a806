//! Fault injection in the simulated world: the fault kinds the KB declares
//! ([`FaultCatalog`], read by `kb::contingency::fault_catalog` from
//! `ontology/contingency.ttl` and any `--kb` file), spec strings (`NAME[@TARGET][:ARG]`),
//! a seeded PRNG and the [`Injector`] (a [`FaultHook`]).
//!
//! Nothing about a kind is Rust: where it strikes (`asm:strikesLeaf`, a behavior-tree
//! node ID), how it shows (`asm:symptom`: an action that fails, an action that reports
//! success without its effects, `asm:skipsEffects`, shown by the next condition on the
//! part that reads false; a condition that reads false; a platform error; a state
//! deviation), what its cause does to the world (`asm:causeAdds` / `asm:causeDeletes`,
//! with `asm:causeContext` binding what the struck node's ports do not), how long the
//! cause lasts (`asm:persistence`: once per firing; until an action of
//! `asm:clearedBy` succeeds, with `asm:clearProbability`; permanent) and its weight in
//! the random mix (`asm:mixWeight`). The symptom the monitor observes is where the
//! fault showed: an action node or a condition node (the injector reports which), or
//! the platform's error; the rules classify from that, not from the kind.
//!
//! `NAME:N` fires a once-kind N times; a kind that persists fires whenever it strikes
//! while its cause is in force. `@TARGET` names a part, an attachment, the skill the
//! kind occurs in, or one of the node IDs it strikes.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashSet};
use std::rc::Rc;
use std::sync::Arc;

use crate::bt::{Fault, FaultHook, SimState, Status};
use crate::logic::{Arg, Atom, Literal};

use super::model::Symptom;

/// How long a fault's cause lasts (`asm:persistence`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Persistence {
    /// Each firing is over once it has struck.
    Once,
    /// Until an action of `cleared_by` succeeds (with `clear_probability`).
    UntilCleared,
    /// For good (a type found different: until the plan adopts the type).
    Permanent,
}

/// What `NAME:ARG` means for a kind (`asm:faultArgument`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultArg {
    /// How many times it fires (the default).
    Count,
    /// The part type found instead (`part-substituted:dowel`).
    Type,
}

/// One fault kind of the KB.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultKind {
    pub name: String,
    /// How it shows (the injector's mechanics).
    pub symptom: Symptom,
    /// The skill it occurs in (local name), if the KB says.
    pub skill: Option<String>,
    /// The behavior-tree node IDs it strikes.
    pub leaves: Vec<String>,
    pub persistence: Persistence,
    pub cleared_by: Vec<String>,
    pub clear_probability: f64,
    /// Weight in the random mix (0: never drawn).
    pub weight: f64,
    /// The struck action reports success without its effects.
    pub skips_effects: bool,
    pub adds: Vec<Literal>,
    pub deletes: Vec<Literal>,
    pub context: Vec<Literal>,
    pub arg: FaultArg,
    /// The port of the struck node naming the part the fault is about
    /// (`asm:subjectPort`, default `part`; `target` for a part found in the wrong
    /// configuration when another is aligned to it).
    pub subject: String,
    /// The cause, in words.
    pub cause: Option<String>,
}

impl FaultKind {
    /// Whether it strikes conditions (a condition that reads false).
    fn strikes(&self, leaf: &str) -> bool {
        self.leaves.iter().any(|l| l == leaf)
    }
}

/// The fault kinds of a KB, by name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultCatalog {
    kinds: Vec<FaultKind>,
}

impl FaultCatalog {
    pub fn new(mut kinds: Vec<FaultKind>) -> FaultCatalog {
        kinds.sort_by(|a, b| a.name.cmp(&b.name));
        kinds.dedup_by(|a, b| a.name == b.name);
        FaultCatalog { kinds }
    }
    pub fn kinds(&self) -> &[FaultKind] {
        &self.kinds
    }
    pub fn get(&self, name: &str) -> Option<&FaultKind> {
        self.kinds
            .binary_search_by(|k| k.name.as_str().cmp(name))
            .ok()
            .map(|i| &self.kinds[i])
    }
    fn index(&self, name: &str) -> Option<usize> {
        self.kinds
            .binary_search_by(|k| k.name.as_str().cmp(name))
            .ok()
    }
    pub fn names(&self) -> Vec<&str> {
        self.kinds.iter().map(|k| k.name.as_str()).collect()
    }
}

/// A parsed `NAME[@TARGET][:ARG]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FaultSpec {
    pub name: String,
    pub target: Option<String>,
    /// How many times it fires (default 1).
    pub count: u32,
    /// For a kind whose argument is a type: the type found instead.
    pub observed_type: Option<String>,
}

impl FaultSpec {
    /// Parses the syntax only: `:ARG` is a count when it is a whole number, else a
    /// type. [`FaultSpec::parse_in`] checks it against the KB's kinds.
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
        if name.is_empty() {
            return Err(format!("`{t}`: no fault name"));
        }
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
        match arg {
            None => {}
            Some("") => return Err(format!("`{t}`: empty argument after `:`")),
            Some(a) if a.bytes().all(|b| b.is_ascii_digit()) => {
                spec.count = a.parse::<u32>().ok().filter(|&n| n >= 1).ok_or_else(|| {
                    format!("`{t}`: `{a}` is not a failure count (a whole number >= 1)")
                })?;
            }
            Some(a) => spec.observed_type = Some(a.to_string()),
        }
        Ok(spec)
    }

    /// Parses and checks against `catalog`: the name is a kind the KB declares (else
    /// the closest one is suggested) and the argument is what the kind takes.
    pub fn parse_in(text: &str, catalog: &FaultCatalog) -> Result<FaultSpec, String> {
        let t = text.trim();
        let mut spec = FaultSpec::parse(t)?;
        let name = spec.name.clone();
        let Some(kind) = catalog.get(&name) else {
            let names = catalog.names();
            let best = names
                .iter()
                .map(|n| (strsim::jaro_winkler(n, &name), *n))
                .fold((0.0, ""), |a, b| if b.0 > a.0 { b } else { a });
            let hint = if best.0 > 0.7 {
                format!("did you mean `{}`?", best.1)
            } else {
                format!("the KB declares: {}", names.join(", "))
            };
            return Err(format!("unknown fault `{name}` in `{t}`: {hint}"));
        };
        match kind.arg {
            FaultArg::Type => {
                if spec.observed_type.is_none() {
                    return Err(format!(
                        "`{t}`: `{name}` needs the type found instead, e.g. `{name}:dowel`"
                    ));
                }
            }
            FaultArg::Count => {
                if let Some(a) = spec.observed_type.take() {
                    return Err(format!(
                        "`{t}`: `{a}` is not a failure count (a whole number >= 1)"
                    ));
                }
            }
        }
        if kind.symptom == Symptom::StateDeviation && spec.target.is_none() {
            return Err(format!(
                "`{t}`: {name} needs the attachment done early, e.g. `{name}@a2`"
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

/// The generator of the faults (shared with `generate`).
pub use crate::rng::Rng;

/// A fault that fired: the monitor turns it into an [`super::Observation`].
#[derive(Debug, Clone, PartialEq)]
pub struct Fired {
    /// Identifies the injection (repeated firings of one spec or one cause share it).
    pub instance: usize,
    pub name: String,
    /// The symptom observed: an action node or a condition node failed, the platform
    /// reported an error, or the state deviates.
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
    kind: usize,
    remaining: u32,
    instance: usize,
}

/// A cause in force (a kind that persists, once struck).
#[derive(Debug, Clone)]
struct Active {
    kind: usize,
    instance: usize,
    /// The part it is about (`None`: the platform, every action).
    part: Option<String>,
    observed_type: Option<String>,
}

/// A skip-effects fault waiting for the condition that shows it.
#[derive(Debug, Clone)]
struct Waiting {
    kind: usize,
    instance: usize,
    part: String,
}

/// What the injector knows of the mission, for random draws of the kinds that need
/// it: the attachments (one done early) and the look-alike types of parts.
#[derive(Debug, Clone, Default)]
pub struct MixContext {
    pub attachments: Vec<String>,
    pub look_alikes: BTreeMap<String, Vec<String>>,
    /// Overrides of the KB's weights (`--mix NAME=W`).
    pub weights: BTreeMap<String, f64>,
}

/// Injects faults: explicit specs, and random faults of the KB's mix at a per-action
/// rate (conditions: once per distinct condition and ports).
pub struct Injector {
    catalog: Arc<FaultCatalog>,
    armed: Vec<Armed>,
    rate: f64,
    rng: Rng,
    mix: MixContext,
    weights: Vec<f64>,
    /// The largest sum of weights of the kinds striking one leaf.
    heaviest: f64,
    next_instance: usize,
    active: Vec<Active>,
    waiting: Vec<Waiting>,
    /// Condition instances already drawn for (random mode).
    drawn: HashSet<String>,
    /// Condition IDs some kind strikes.
    struck_conditions: HashSet<String>,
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

const HELPERS: &[&str] = &[
    "MoveCamera",
    "ResetDriver",
    "RecordDetection",
    "KeepLeastError",
];

/// Grounds `lits` under the ports (`?part` from port `part`, ...) and `extra`; a
/// literal with a variable left unbound is dropped.
fn ground(lits: &[Literal], b: &BTreeMap<String, String>) -> Vec<Atom> {
    lits.iter()
        .filter_map(|l| {
            let args = l
                .args
                .iter()
                .map(|a| match a {
                    Arg::Const(c) => Some(c.clone()),
                    Arg::Var(v) => b.get(v.as_str()).map(|x| x.into()),
                })
                .collect::<Option<Vec<_>>>()?;
            Some(Atom {
                name: l.name.clone(),
                args,
            })
        })
        .collect()
}

/// Binds the variables of `context` patterns against the state (first match each).
fn bind_context(context: &[Literal], state: &SimState, b: &mut BTreeMap<String, String>) {
    for l in context {
        'atoms: for a in state.atoms_named(&l.name) {
            if a.args.len() != l.args.len() {
                continue;
            }
            let mut new = Vec::new();
            for (x, v) in l.args.iter().zip(&a.args) {
                match x {
                    Arg::Const(c) if c != v => continue 'atoms,
                    Arg::Const(_) => {}
                    Arg::Var(n) => match b.get(n.as_str()) {
                        Some(bound) if bound != v => continue 'atoms,
                        Some(_) => {}
                        None => new.push((n.to_string(), v.to_string())),
                    },
                }
            }
            b.extend(new);
            break;
        }
    }
}

impl Injector {
    pub fn new(
        catalog: Arc<FaultCatalog>,
        specs: &[FaultSpec],
        rate: f64,
        seed: u64,
        mix: MixContext,
    ) -> Injector {
        let armed = specs
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                Some(Armed {
                    kind: catalog.index(&s.name)?,
                    spec: s.clone(),
                    remaining: s.count,
                    instance: i,
                })
            })
            .collect();
        let weights: Vec<f64> = catalog
            .kinds()
            .iter()
            .map(|k| {
                mix.weights
                    .get(&k.name)
                    .copied()
                    .unwrap_or(k.weight)
                    .max(0.0)
            })
            .collect();
        let mut by_leaf: BTreeMap<&str, f64> = BTreeMap::new();
        for (k, w) in catalog.kinds().iter().zip(&weights) {
            for l in &k.leaves {
                *by_leaf.entry(l.as_str()).or_default() += *w;
            }
        }
        let heaviest = by_leaf.values().copied().fold(0.0_f64, f64::max).max(1e-12);
        let struck_conditions = catalog
            .kinds()
            .iter()
            .flat_map(|k| k.leaves.iter().cloned())
            .collect();
        Injector {
            armed,
            rate,
            rng: Rng::new(seed),
            mix,
            weights,
            heaviest,
            next_instance: specs.len(),
            active: Vec::new(),
            waiting: Vec::new(),
            drawn: HashSet::new(),
            struck_conditions,
            calls: 0,
            fired: Vec::new(),
            fired_count: BTreeMap::new(),
            first_action_done: false,
            catalog,
        }
    }

    /// A shared handle (the world owns one clone as a hook, the monitor another).
    pub fn shared(self) -> SharedInjector {
        SharedInjector(Rc::new(RefCell::new(self)))
    }

    fn new_instance(&mut self) -> usize {
        self.next_instance += 1;
        self.next_instance - 1
    }

    fn fire(&mut self, f: Fired) {
        *self.fired_count.entry(f.name.clone()).or_default() += 1;
        self.fired.push(f);
    }

    #[allow(clippy::too_many_arguments)]
    fn fired_at(
        &self,
        instance: usize,
        kind: usize,
        symptom: Symptom,
        leaf: &str,
        ports: &[(String, String)],
        observed_type: Option<String>,
        attachments: Vec<String>,
    ) -> Fired {
        let k = &self.catalog.kinds()[kind];
        Fired {
            instance,
            name: k.name.clone(),
            symptom,
            skill: k.skill.clone().unwrap_or_default(),
            leaf: leaf.to_string(),
            ports: ports.to_vec(),
            part: port(ports, &k.subject).map(str::to_string),
            attachments,
            observed_type,
            call: self.calls,
        }
    }

    /// Whether an injection's target matches the struck leaf `leaf` with `ports`.
    fn target_matches(
        &self,
        kind: usize,
        target: Option<&str>,
        leaf: &str,
        ports: &[(String, String)],
    ) -> bool {
        let Some(t) = target else {
            return true;
        };
        let k = &self.catalog.kinds()[kind];
        port(ports, &k.subject) == Some(t)
            || port(ports, "attachment").is_some_and(|a| a.split('+').any(|x| x == t))
            || leaf == t
            || k.skill.as_deref() == Some(t)
    }

    /// The symptom a kind shows at an action.
    fn action_symptom(&self, kind: usize) -> Symptom {
        match self.catalog.kinds()[kind].symptom {
            Symptom::PlatformFault => Symptom::PlatformFault,
            _ => Symptom::ActionFailure,
        }
    }

    /// Kind `kind` strikes action `action`: the cause's effects and how the action
    /// reports.
    fn strike_action(
        &mut self,
        kind: usize,
        instance: usize,
        action: &str,
        ports: &[(String, String)],
        state: &SimState,
        observed_type: Option<String>,
    ) -> Fault {
        let k = self.catalog.kinds()[kind].clone();
        let mut b: BTreeMap<String, String> = ports.iter().cloned().collect();
        bind_context(&k.context, state, &mut b);
        let add = ground(&k.adds, &b);
        let del = ground(&k.deletes, &b);
        let part = port(ports, &k.subject).map(str::to_string);
        if k.persistence != Persistence::Once && !self.active.iter().any(|a| a.instance == instance)
        {
            let global = k.symptom == Symptom::PlatformFault;
            self.active.push(Active {
                kind,
                instance,
                part: if global { None } else { part.clone() },
                observed_type: observed_type.clone(),
            });
        }
        if k.skips_effects {
            if let Some(p) = part {
                self.waiting.push(Waiting {
                    kind,
                    instance,
                    part: p,
                });
            }
            return Fault::Perturb {
                add,
                del,
                fail: false,
                skip_effects: true,
            };
        }
        let symptom = self.action_symptom(kind);
        let f = self.fired_at(
            instance,
            kind,
            symptom,
            action,
            ports,
            observed_type,
            Vec::new(),
        );
        self.fire(f);
        if add.is_empty() && del.is_empty() {
            Fault::Fail
        } else {
            Fault::Perturb {
                add,
                del,
                fail: true,
                skip_effects: false,
            }
        }
    }

    /// Draws a kind from the mix among those `eligible` (by weight), if the rate says a
    /// fault happens.
    fn draw(&mut self, eligible: &dyn Fn(&FaultKind) -> bool) -> Option<usize> {
        if self.rate <= 0.0 {
            return None;
        }
        let cands: Vec<(usize, f64)> = self
            .catalog
            .kinds()
            .iter()
            .enumerate()
            .filter(|(i, k)| self.weights[*i] > 0.0 && eligible(k))
            .map(|(i, _)| (i, self.weights[i]))
            .collect();
        let total: f64 = cands.iter().map(|c| c.1).sum();
        // the rate holds at the leaves whose kinds weigh most; a leaf struck only by
        // rarer kinds (a jam at a screwing) is struck proportionally less often
        if cands.is_empty() || self.rng.next_f64() >= self.rate * total / self.heaviest {
            return None;
        }
        let mut r = self.rng.next_f64() * total;
        for (i, w) in &cands {
            if r < *w {
                return Some(*i);
            }
            r -= w;
        }
        cands.last().map(|c| c.0)
    }

    /// The first action: state deviations (an attachment done early).
    fn first_action(&mut self, action: &str, ports: &[(String, String)]) -> Fault {
        let mut add = Vec::new();
        let mut early = Vec::new();
        for i in 0..self.armed.len() {
            let k = self.armed[i].kind;
            if self.catalog.kinds()[k].symptom == Symptom::StateDeviation
                && self.armed[i].remaining > 0
            {
                self.armed[i].remaining = 0;
                let att = self.armed[i].spec.target.clone().unwrap_or_default();
                early.push((k, self.armed[i].instance, att));
            }
        }
        if self.rate > 0.0 && !self.mix.attachments.is_empty() {
            // a rare draw per trial: the weight scales the rate
            let kinds: Vec<usize> = (0..self.catalog.kinds().len())
                .filter(|&i| self.catalog.kinds()[i].symptom == Symptom::StateDeviation)
                .collect();
            for k in kinds {
                let p = self.rate * self.weights[k].min(1.0);
                if p > 0.0 && self.rng.next_f64() < p {
                    let n = self.mix.attachments.len();
                    let att = self.mix.attachments[self.rng.below(n)].clone();
                    let instance = self.new_instance();
                    early.push((k, instance, att));
                }
            }
        }
        for (k, instance, att) in early {
            let mut f = self.fired_at(
                instance,
                k,
                Symptom::StateDeviation,
                action,
                ports,
                None,
                vec![att.clone()],
            );
            f.part = None;
            self.fire(f);
            let kind = &self.catalog.kinds()[k];
            let b: BTreeMap<String, String> = [
                ("target".to_string(), att.clone()),
                ("attachment".to_string(), att.clone()),
            ]
            .into();
            let mut atoms = ground(&kind.adds, &b);
            if atoms.is_empty() {
                atoms.push(Atom {
                    name: "attached".into(),
                    args: vec![att.into()],
                });
            }
            add.extend(atoms);
        }
        if add.is_empty() {
            Fault::None
        } else {
            Fault::Perturb {
                add,
                del: Vec::new(),
                fail: false,
                skip_effects: false,
            }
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

    /// Told by the monitor after each action: a success of a clearing action clears
    /// the causes it clears (each with its probability).
    pub fn after_action(&self, action: &str, status: Status) {
        if status != Status::Success {
            return;
        }
        let mut inj = self.0.borrow_mut();
        let inj = &mut *inj;
        let mut keep = Vec::new();
        for a in std::mem::take(&mut inj.active) {
            let k = &inj.catalog.kinds()[a.kind];
            if k.cleared_by.iter().any(|c| c == action)
                && (k.clear_probability >= 1.0 || inj.rng.next_f64() < k.clear_probability)
            {
                continue;
            }
            keep.push(a);
        }
        inj.active = keep;
    }

    /// Clears every cause in force that `action` clears, whatever its probability (the
    /// engine applying a repair outside the tree, e.g. a driver reset).
    pub fn clear_by(&self, action: &str) {
        let mut inj = self.0.borrow_mut();
        let inj = &mut *inj;
        let cat = inj.catalog.clone();
        inj.active
            .retain(|a| !cat.kinds()[a.kind].cleared_by.iter().any(|c| c == action));
    }

    /// The plan now knows `part` is of the type a fault found: the causes about its
    /// type are over.
    pub fn adopt_type(&self, part: &str) {
        let mut inj = self.0.borrow_mut();
        inj.active
            .retain(|a| !(a.observed_type.is_some() && a.part.as_deref() == Some(part)));
        for a in &mut inj.armed {
            if a.spec.observed_type.is_some()
                && (a.spec.target.is_none() || a.spec.target.as_deref() == Some(part))
            {
                a.remaining = 0;
            }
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
        let inj = &mut *inj;
        if HELPERS.contains(&action) {
            return Fault::None;
        }
        if !inj.first_action_done {
            inj.first_action_done = true;
            let f = inj.first_action(action, ports);
            if f != Fault::None {
                return f;
            }
        }
        let part = port(ports, "part").map(str::to_string);
        // causes in force: the platform (every action), or this part at a struck leaf
        for i in 0..inj.active.len() {
            let a = inj.active[i].clone();
            let k = &inj.catalog.kinds()[a.kind];
            let hits = match &a.part {
                None => true,
                Some(p) => k.strikes(action) && port(ports, &k.subject) == Some(p.as_str()),
            };
            if hits {
                return inj.strike_action(
                    a.kind,
                    a.instance,
                    action,
                    ports,
                    state,
                    a.observed_type,
                );
            }
        }
        for i in 0..inj.armed.len() {
            let a = &inj.armed[i];
            let k = &inj.catalog.kinds()[a.kind];
            if a.remaining == 0 || !k.strikes(action) {
                continue;
            }
            if !inj.target_matches(a.kind, a.spec.target.as_deref(), action, ports) {
                continue;
            }
            let (kind, instance, ty) = (a.kind, a.instance, a.spec.observed_type.clone());
            inj.armed[i].remaining -= 1;
            return inj.strike_action(kind, instance, action, ports, state, ty);
        }
        let looks = part
            .as_deref()
            .and_then(|p| inj.mix.look_alikes.get(p))
            .cloned()
            .unwrap_or_default();
        let drawn = inj.draw(&|k| {
            k.strikes(action)
                && k.symptom != Symptom::StateDeviation
                && (k.arg != FaultArg::Type || !looks.is_empty())
        });
        if let Some(kind) = drawn {
            let ty = (inj.catalog.kinds()[kind].arg == FaultArg::Type)
                .then(|| looks[inj.rng.below(looks.len())].clone());
            let instance = inj.new_instance();
            return inj.strike_action(kind, instance, action, ports, state, ty);
        }
        Fault::None
    }

    fn watches_condition(&self, condition: &str, value: bool) -> bool {
        let inj = self.0.borrow();
        if value {
            inj.struck_conditions.contains(condition)
        } else {
            !inj.waiting.is_empty()
        }
    }

    fn observe_condition(
        &mut self,
        condition: &str,
        ports: &[(String, String)],
        value: bool,
    ) -> bool {
        let mut inj = self.0.borrow_mut();
        let inj = &mut *inj;
        let part = port(ports, "part").map(str::to_string);
        if !value {
            // a skip-effects fault shows at the first condition on its part that fails
            if let Some(k) = inj
                .waiting
                .iter()
                .position(|w| Some(w.part.as_str()) == part.as_deref())
            {
                let w = inj.waiting.remove(k);
                let f = inj.fired_at(
                    w.instance,
                    w.kind,
                    Symptom::ConditionFailure,
                    condition,
                    ports,
                    None,
                    Vec::new(),
                );
                inj.fire(f);
            }
            return value;
        }
        let mut hit: Option<(usize, usize, Option<String>)> = None;
        for a in &inj.active {
            let k = &inj.catalog.kinds()[a.kind];
            let subject = port(ports, &k.subject);
            if k.strikes(condition) && (a.part.is_none() || a.part.as_deref() == subject) {
                hit = Some((a.kind, a.instance, a.observed_type.clone()));
                break;
            }
        }
        if hit.is_none() {
            for i in 0..inj.armed.len() {
                let a = &inj.armed[i];
                let k = &inj.catalog.kinds()[a.kind];
                if a.remaining == 0 || !k.strikes(condition) {
                    continue;
                }
                if !inj.target_matches(a.kind, a.spec.target.as_deref(), condition, ports) {
                    continue;
                }
                let found = (a.kind, a.instance, a.spec.observed_type.clone());
                inj.armed[i].remaining -= 1;
                hit = Some(found);
                let k = inj.catalog.kinds()[inj.armed[i].kind].clone();
                if k.persistence != Persistence::Once {
                    let (kind, instance, ty) = hit.clone().expect("hit");
                    inj.active.push(Active {
                        kind,
                        instance,
                        part: port(ports, &k.subject).map(str::to_string),
                        observed_type: ty,
                    });
                }
                break;
            }
        }
        if hit.is_none() && inj.rate > 0.0 {
            let key = format!("{condition}{ports:?}");
            if inj.drawn.insert(key) {
                let looks = part
                    .as_deref()
                    .and_then(|p| inj.mix.look_alikes.get(p))
                    .cloned()
                    .unwrap_or_default();
                if let Some(kind) = inj.draw(&|k| {
                    k.strikes(condition) && (k.arg != FaultArg::Type || !looks.is_empty())
                }) {
                    let ty = (inj.catalog.kinds()[kind].arg == FaultArg::Type)
                        .then(|| looks[inj.rng.below(looks.len())].clone());
                    let instance = inj.new_instance();
                    let k = &inj.catalog.kinds()[kind];
                    if k.persistence != Persistence::Once {
                        let subject = port(ports, &k.subject).map(str::to_string);
                        inj.active.push(Active {
                            kind,
                            instance,
                            part: subject,
                            observed_type: ty.clone(),
                        });
                    }
                    hit = Some((kind, instance, ty));
                }
            }
        }
        let Some((kind, instance, ty)) = hit else {
            return value;
        };
        let f = inj.fired_at(
            instance,
            kind,
            Symptom::ConditionFailure,
            condition,
            ports,
            ty,
            Vec::new(),
        );
        inj.fire(f);
        false
    }
}
