//! Monte Carlo evaluation: many trials of one mission with random faults of the KB's
//! mix (every kind it declares, with its `asm:mixWeight` or a `--mix` override) at a
//! per-action rate, in three arms on the same trial seeds:
//!
//! - `none`: the tree without precompiled repairs; the first fault observed ends the
//!   trial;
//! - `retry`: the tree without precompiled repairs; a root failure is answered by
//!   ticking the root again, up to `retry_limit` times (a generic retry, no ladder);
//! - `repairs`: the precompiled repairs and the whole escalation ladder.
//!
//! The pipeline, the trees and the decider are built once per worker; each trial only
//! resets the simulated world and the injector. Counts merge by integer sums, so the
//! report does not depend on the thread count. Deterministic per seed.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::engine::{Engine, Retype, RunOptions, RunReport};
use super::faults::Rng;
use super::model::Decide;
use crate::workspace::Pipeline;

/// An arm of the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Arm {
    None,
    Retry,
    Repairs,
}

impl Arm {
    pub const ALL: [Arm; 3] = [Arm::None, Arm::Retry, Arm::Repairs];

    pub fn name(self) -> &'static str {
        match self {
            Arm::None => "none",
            Arm::Retry => "retry",
            Arm::Repairs => "repairs",
        }
    }

    pub fn parse(s: &str) -> Option<Arm> {
        Arm::ALL.into_iter().find(|a| a.name() == s)
    }
}

/// Settings of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub trials: usize,
    /// Per-action probability of a random fault.
    pub fault_rate: f64,
    pub seed: u64,
    /// The arms to run (in [`Arm::ALL`] order in the report).
    pub arms: Vec<Arm>,
    /// Root re-ticks of the `retry` arm.
    pub retry_limit: usize,
    /// Weights overriding the KB's mix (`--mix NAME=W`).
    pub mix: BTreeMap<String, f64>,
    /// Draw a progress bar on stderr (only if stderr is a terminal).
    pub progress: bool,
    pub max_ticks: usize,
    /// Worker threads (trials are independent; the report does not depend on this).
    pub threads: usize,
    /// Called after each trial of the `repairs` arm, on its worker thread
    /// (`--record-to`: the trial becomes an episode).
    pub on_trial: Option<TrialHook>,
}

/// One finished trial, for [`EvalOptions::on_trial`].
#[derive(Debug, Clone, Copy)]
pub struct TrialInfo {
    pub arm: Arm,
    pub trial: usize,
    pub seed: u64,
    pub started: std::time::SystemTime,
    pub ended: std::time::SystemTime,
}

/// What [`TrialHook`] calls; `false` stops the evaluation (with
/// [`STOPPED_BY_HOOK`]).
pub type TrialFn = dyn Fn(&TrialInfo, &RunReport) -> bool + Send + Sync;

/// The error of an evaluation a [`TrialHook`] stopped.
pub const STOPPED_BY_HOOK: &str = "the evaluation was stopped after a trial";

/// A callback on finished trials.
#[derive(Clone)]
pub struct TrialHook(pub Arc<TrialFn>);

impl std::fmt::Debug for TrialHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TrialHook")
    }
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            trials: 1000,
            fault_rate: 0.1,
            seed: 1,
            arms: Arm::ALL.to_vec(),
            retry_limit: 3,
            mix: BTreeMap::new(),
            progress: false,
            max_ticks: 100_000,
            threads: default_threads(),
            on_trial: None,
        }
    }
}

/// One worker per core the machine offers.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// What happened to the contingencies of one kind in one arm.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct KindStats {
    /// Contingencies of the kind (a fault that recurs at one step is one).
    pub injected: usize,
    /// Those that ended recovered.
    pub recovered: usize,
    /// The rung that ended each (1..4; 4 is the operator: a safe stop); only the
    /// `repairs` arm climbs a ladder.
    pub by_rung: [usize; 4],
    pub safe_stops: usize,
}

/// The statistics of one arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmStats {
    pub arm: Arm,
    pub trials: usize,
    pub successes: usize,
    /// Trials that ended in a safe stop (the operator, or the decision cap).
    pub safe_stops: usize,
    /// Trials that failed otherwise (a failure nothing repaired, a tick limit, a world
    /// invariant violated).
    pub fatal_failures: usize,
    /// Trials in which the simulated world broke an invariant (an engine fault).
    pub world_violations: usize,
    pub actions: u64,
    pub by_kind: BTreeMap<String, KindStats>,
}

/// Wilson's score interval at 95 % for `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (k as f64, n as f64);
    let z = 1.959_963_984_540_054_f64;
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    // exact at the ends (the formula gives 1 - 1e-16 for k = n)
    let lo = if k == 0.0 { 0.0 } else { (c - h).max(0.0) };
    let hi = if k == n { 1.0 } else { (c + h).min(1.0) };
    (lo.min(p), hi.max(p))
}

impl ArmStats {
    fn new(arm: Arm) -> ArmStats {
        ArmStats {
            arm,
            trials: 0,
            successes: 0,
            safe_stops: 0,
            fatal_failures: 0,
            world_violations: 0,
            actions: 0,
            by_kind: BTreeMap::new(),
        }
    }

    pub fn success_rate(&self) -> f64 {
        self.successes as f64 / self.trials.max(1) as f64
    }

    pub fn ci95(&self) -> (f64, f64) {
        wilson(self.successes, self.trials)
    }

    fn add(&mut self, r: &RunReport) {
        self.trials += 1;
        if r.success() {
            self.successes += 1;
        } else if r.status == "STOPPED" {
            self.safe_stops += 1;
        } else {
            self.fatal_failures += 1;
        }
        if !r.world_violations.is_empty() {
            self.world_violations += 1;
        }
        self.actions += r.actions as u64;
        // the last entry of each contingency says how it ended
        let mut last: BTreeMap<usize, usize> = BTreeMap::new();
        for (i, c) in r.contingencies.iter().enumerate() {
            last.insert(c.contingency, i);
        }
        for &i in last.values() {
            let c = &r.contingencies[i];
            let k = self.by_kind.entry(c.name.clone()).or_default();
            k.injected += 1;
            let rung = c.decision.rung.unwrap_or(4).clamp(1, 4) as usize;
            match c.outcome.as_str() {
                "recovered" => {
                    k.recovered += 1;
                    if self.arm == Arm::Repairs {
                        k.by_rung[rung - 1] += 1;
                    }
                }
                "stopped" => {
                    k.safe_stops += 1;
                    if self.arm == Arm::Repairs {
                        k.by_rung[3] += 1;
                    }
                }
                _ => {}
            }
        }
    }

    /// Adds another worker's counts; every figure is an integer sum, so the merged
    /// result does not depend on how trials were split.
    fn merge(&mut self, o: ArmStats) {
        self.trials += o.trials;
        self.successes += o.successes;
        self.safe_stops += o.safe_stops;
        self.fatal_failures += o.fatal_failures;
        self.world_violations += o.world_violations;
        self.actions += o.actions;
        for (name, k) in o.by_kind {
            let m = self.by_kind.entry(name).or_default();
            m.injected += k.injected;
            m.recovered += k.recovered;
            m.safe_stops += k.safe_stops;
            for (a, b) in m.by_rung.iter_mut().zip(k.by_rung) {
                *a += b;
            }
        }
    }

    pub fn to_json(&self) -> Value {
        let (lo, hi) = self.ci95();
        let by_kind: serde_json::Map<String, Value> = self
            .by_kind
            .iter()
            .map(|(name, k)| {
                (
                    name.clone(),
                    json!({
                        "injected": k.injected,
                        "recovered": k.recovered,
                        "by_rung": {"1": k.by_rung[0], "2": k.by_rung[1], "3": k.by_rung[2], "4": k.by_rung[3]},
                        "safe_stops": k.safe_stops,
                    }),
                )
            })
            .collect();
        json!({
            "success_rate": self.success_rate(),
            "ci95": [lo, hi],
            "successes": self.successes,
            "safe_stops": self.safe_stops,
            "fatal_failures": self.fatal_failures,
            "world_violations": self.world_violations,
            "actions_mean": self.actions as f64 / self.trials.max(1) as f64,
            "by_kind": by_kind,
        })
    }
}

/// The result of [`eval`].
#[derive(Debug, Clone)]
pub struct EvalReport {
    pub mission: String,
    pub trials: usize,
    pub fault_rate: f64,
    pub seed: u64,
    /// In [`Arm::ALL`] order, the arms run.
    pub arms: Vec<ArmStats>,
    /// Wall time (not part of the JSON, which is deterministic).
    pub elapsed: Duration,
}

impl EvalReport {
    pub fn arm(&self, a: Arm) -> Option<&ArmStats> {
        self.arms.iter().find(|s| s.arm == a)
    }

    /// Deterministic JSON: `{"mission", "trials", "fault_rate", "seed", "arms": {NAME: ..}}`.
    pub fn to_json(&self) -> Value {
        let arms: serde_json::Map<String, Value> = self
            .arms
            .iter()
            .map(|a| (a.arm.name().to_string(), a.to_json()))
            .collect();
        json!({
            "mission": self.mission,
            "trials": self.trials,
            "fault_rate": self.fault_rate,
            "seed": self.seed,
            "arms": arms,
        })
    }

    /// One table, the arms as columns.
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{}: {} per arm at fault rate {} per action (seed {})\n",
            self.mission,
            crate::diag::count(self.trials, "trial"),
            self.fault_rate,
            self.seed
        );
        let w = 18;
        let row = |s: &mut String, label: &str, cells: Vec<String>| {
            *s += &format!("{label:<24}");
            for c in cells {
                *s += &format!("{c:>w$}");
            }
            *s += "\n";
        };
        row(
            &mut s,
            "",
            self.arms.iter().map(|a| a.arm.name().to_string()).collect(),
        );
        let pct = |x: f64| format!("{:.1}%", x * 100.0);
        row(
            &mut s,
            "success",
            self.arms.iter().map(|a| pct(a.success_rate())).collect(),
        );
        row(
            &mut s,
            "  95% interval",
            self.arms
                .iter()
                .map(|a| {
                    let (lo, hi) = a.ci95();
                    format!("{:.1}-{:.1}%", lo * 100.0, hi * 100.0)
                })
                .collect(),
        );
        let count = |f: fn(&ArmStats) -> usize| -> Vec<String> {
            self.arms.iter().map(|a| f(a).to_string()).collect()
        };
        row(&mut s, "successes", count(|a| a.successes));
        row(&mut s, "safe stops", count(|a| a.safe_stops));
        row(&mut s, "fatal failures", count(|a| a.fatal_failures));
        row(&mut s, "world violations", count(|a| a.world_violations));
        row(
            &mut s,
            "actions per trial",
            self.arms
                .iter()
                .map(|a| format!("{:.1}", a.actions as f64 / a.trials.max(1) as f64))
                .collect(),
        );
        let mut kinds: Vec<&String> = self.arms.iter().flat_map(|a| a.by_kind.keys()).collect();
        kinds.sort();
        kinds.dedup();
        if !kinds.is_empty() {
            s += "recovered / contingencies, by kind:\n";
        }
        for k in kinds {
            row(
                &mut s,
                &format!("  {k}"),
                self.arms
                    .iter()
                    .map(|a| {
                        a.by_kind
                            .get(k)
                            .map(|x| format!("{}/{}", x.recovered, x.injected))
                            .unwrap_or_else(|| "0/0".into())
                    })
                    .collect(),
            );
        }
        s
    }
}

/// The seed of trial `i` (shared by every arm).
pub fn trial_seed(seed: u64, i: usize) -> u64 {
    Rng::new(seed ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
}

/// Runs the Monte Carlo evaluation of `p`'s mission, deciding with `decide` (each worker
/// thread decides with its own clone). Without a way to re-type parts, a part found to
/// be of another type stops safely ([`eval_retyped`] gives one).
pub fn eval<D: Decide + Clone + Send>(
    p: &Pipeline,
    decide: &mut D,
    opts: &EvalOptions,
) -> Result<EvalReport, String> {
    eval_retyped(p, decide, opts, None)
}

/// [`eval`] whose `repairs` arm can rebuild the pipeline with a part's type changed
/// (`replanTaskWithNewType`), as `asmkb run` does.
pub fn eval_retyped<D: Decide + Clone + Send>(
    p: &Pipeline,
    decide: &mut D,
    opts: &EvalOptions,
    retype: Option<Arc<Retype>>,
) -> Result<EvalReport, String> {
    let start = Instant::now();
    let mut arms = opts.arms.clone();
    arms.sort();
    arms.dedup();
    let threads = opts.threads.clamp(1, opts.trials.max(1));
    let done = AtomicUsize::new(0);
    let total = opts.trials * arms.len();
    let bar = crate::progress::Progress::new(
        &format!("eval at fault rate {}", opts.fault_rate),
        total as u64,
        opts.progress,
    );
    let arms_ref = &arms;
    let results: Vec<Result<Vec<ArmStats>, String>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                let mut d = decide.clone();
                let done = &done;
                let rt = retype.clone();
                scope.spawn(move || run_trials(p, &mut d, opts, arms_ref, (t, threads), rt, done))
            })
            .collect();
        while !workers.iter().all(|w| w.is_finished()) {
            bar.set(done.load(Ordering::Relaxed) as u64);
            std::thread::sleep(Duration::from_millis(50));
        }
        workers
            .into_iter()
            .map(|w| {
                w.join()
                    .unwrap_or_else(|_| Err("a Monte Carlo worker panicked".into()))
            })
            .collect()
    });
    bar.finish();
    let mut merged: Vec<ArmStats> = arms.iter().map(|&a| ArmStats::new(a)).collect();
    for r in results {
        for (m, s) in merged.iter_mut().zip(r?) {
            m.merge(s);
        }
    }
    Ok(EvalReport {
        mission: p.mission_plan.mission.clone(),
        trials: opts.trials,
        fault_rate: opts.fault_rate,
        seed: opts.seed,
        arms: merged,
        elapsed: start.elapsed(),
    })
}

/// Worker `t` of `threads`: the trials `i` with `i % threads == t`, every arm.
fn run_trials(
    p: &Pipeline,
    decide: &mut dyn Decide,
    opts: &EvalOptions,
    arms: &[Arm],
    (t, threads): (usize, usize),
    retype: Option<Arc<Retype>>,
    done: &AtomicUsize,
) -> Result<Vec<ArmStats>, String> {
    let mut engines = Vec::new();
    for &a in arms {
        let mut e = Engine::new(p, a == Arm::Repairs)?;
        if a == Arm::Repairs {
            e.retype = retype.clone();
        }
        engines.push((a, e, ArmStats::new(a)));
    }
    for i in (t..opts.trials).step_by(threads) {
        for (a, e, stats) in engines.iter_mut() {
            let ro = RunOptions {
                faults: Vec::new(),
                fault_rate: opts.fault_rate,
                seed: trial_seed(opts.seed, i),
                repairs: *a == Arm::Repairs,
                max_ticks: opts.max_ticks,
                retry_limit: if *a == Arm::Retry {
                    opts.retry_limit
                } else {
                    0
                },
                stop_at_first_fault: *a == Arm::None,
                mix: opts.mix.clone(),
                ..RunOptions::default()
            };
            let started = std::time::SystemTime::now();
            let r = e.run(&ro, decide);
            if let (Some(hook), Arm::Repairs) = (&opts.on_trial, *a) {
                let info = TrialInfo {
                    arm: *a,
                    trial: i,
                    seed: ro.seed,
                    started,
                    ended: std::time::SystemTime::now(),
                };
                if !(hook.0)(&info, &r) {
                    return Err(STOPPED_BY_HOOK.into());
                }
            }
            stats.add(&r);
            done.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok(engines.into_iter().map(|(_, _, s)| s).collect())
}

/// One point of a success-rate curve: each arm's rate and interval.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePoint {
    pub fault_rate: f64,
    /// (arm, success rate, 95 % interval)
    pub arms: Vec<(Arm, f64, (f64, f64))>,
}

/// Evaluates at each rate (same trials and seed) and returns the curve.
pub fn sweep<D: Decide + Clone + Send>(
    p: &Pipeline,
    decide: &mut D,
    rates: &[f64],
    opts: &EvalOptions,
    retype: Option<Arc<Retype>>,
) -> Result<(Vec<CurvePoint>, Vec<EvalReport>), String> {
    let mut out = Vec::new();
    let mut reports = Vec::new();
    for &r in rates {
        let rep = eval_retyped(
            p,
            decide,
            &EvalOptions {
                fault_rate: r,
                ..opts.clone()
            },
            retype.clone(),
        )?;
        out.push(CurvePoint {
            fault_rate: r,
            arms: rep
                .arms
                .iter()
                .map(|a| (a.arm, a.success_rate(), a.ci95()))
                .collect(),
        });
        reports.push(rep);
    }
    Ok((out, reports))
}

/// A hand-written SVG line chart of success rate (0..100%) against the per-action
/// fault rate, one line per arm with its 95 % intervals as error bars.
pub fn to_svg(title: &str, points: &[CurvePoint]) -> String {
    let (w, h) = (680.0, 420.0);
    let (l, r, t, b) = (70.0, 20.0, 40.0, 60.0);
    let pw = w - l - r;
    let ph = h - t - b;
    let xmax = points
        .iter()
        .map(|p| p.fault_rate)
        .fold(0.0_f64, f64::max)
        .max(1e-9);
    let x = |v: f64| l + v / xmax * pw;
    let y = |v: f64| t + (1.0 - v.clamp(0.0, 1.0)) * ph;
    let esc = |s: &str| {
        s.replace('&', "&amp;")
            .replace('<', "&lt;")
            .replace('>', "&gt;")
    };
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n"
    );
    s += &format!("<rect x=\"0\" y=\"0\" width=\"{w}\" height=\"{h}\" fill=\"white\"/>\n");
    s += &format!(
        "<text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"13\">{}</text>\n",
        w / 2.0,
        esc(title)
    );
    for k in 0..=5 {
        let v = k as f64 / 5.0;
        s += &format!(
            "<line x1=\"{l}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#ddd\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"end\">{}%</text>\n",
            y(v),
            l + pw,
            y(v),
            l - 6.0,
            y(v) + 4.0,
            (v * 100.0).round()
        );
    }
    for p in points {
        s += &format!(
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#333\"/>\n<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">{}</text>\n",
            x(p.fault_rate),
            t + ph,
            x(p.fault_rate),
            t + ph + 5.0,
            x(p.fault_rate),
            t + ph + 18.0,
            (p.fault_rate * 1000.0).round() / 1000.0
        );
    }
    s += &format!(
        "<line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{:.1}\" stroke=\"#333\"/>\n<line x1=\"{l}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#333\"/>\n",
        t + ph,
        t + ph,
        l + pw,
        t + ph
    );
    s += &format!(
        "<text x=\"{:.1}\" y=\"{:.1}\" text-anchor=\"middle\">fault rate per action</text>\n",
        l + pw / 2.0,
        h - 15.0
    );
    s += &format!(
        "<text x=\"18\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 18 {:.1})\">success rate (95% Wilson interval)</text>\n",
        t + ph / 2.0,
        t + ph / 2.0
    );
    let colors = [
        (Arm::None, "#d62728"),
        (Arm::Retry, "#ff7f0e"),
        (Arm::Repairs, "#1f77b4"),
    ];
    for (i, (arm, color)) in colors.iter().enumerate() {
        let series: Vec<(f64, f64, (f64, f64))> = points
            .iter()
            .filter_map(|p| {
                p.arms
                    .iter()
                    .find(|a| a.0 == *arm)
                    .map(|a| (p.fault_rate, a.1, a.2))
            })
            .collect();
        if series.is_empty() {
            continue;
        }
        let pts: Vec<String> = series
            .iter()
            .map(|(fr, v, _)| format!("{:.1},{:.1}", x(*fr), y(*v)))
            .collect();
        s += &format!(
            "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"2\" points=\"{}\"/>\n",
            pts.join(" ")
        );
        for (fr, v, (lo, hi)) in &series {
            let cx = x(*fr) + (i as f64 - 1.0) * 3.0;
            s += &format!(
                "<line x1=\"{cx:.1}\" y1=\"{:.1}\" x2=\"{cx:.1}\" y2=\"{:.1}\" stroke=\"{color}\"/>\n<circle cx=\"{cx:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{color}\"/>\n",
                y(*lo),
                y(*hi),
                y(*v)
            );
        }
        let ly = t + ph - 50.0 + 18.0 * i as f64;
        let lx = l + 16.0;
        s += &format!(
            "<line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{color}\" stroke-width=\"2\"/>\n<text x=\"{:.1}\" y=\"{:.1}\">{}</text>\n",
            ly - 4.0,
            lx + 20.0,
            ly - 4.0,
            lx + 26.0,
            ly,
            arm.name()
        );
    }
    s += "</svg>\n";
    s
}
