//! Monte Carlo evaluation: many trials of one mission with random first-order and
//! platform faults at a per-action rate (the [`super::Injector`]'s random mode), with
//! and without repairs side by side.
//!
//! - With repairs: the tree carries the KB's precompiled repairs and the engine climbs
//!   the escalation ladder.
//! - Without repairs: the tree is synthesized with an empty repair policy and the first
//!   root failure ends the trial (no escalation).
//!
//! Both arms run the same trial seeds (paired comparison). The pipeline, the trees and
//! the decider are built once; each trial only resets the simulated world and the
//! injector; the KB's reasoner memoizes its decisions, so after the first few trials a
//! contingency costs a hash lookup. Deterministic: the same seed gives the same report.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::engine::{Engine, RunOptions, RunReport};
use super::faults::Rng;
use super::model::Decide;
use crate::cli::Pipeline;

/// Settings of one evaluation.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub trials: usize,
    /// Per-action probability of a random fault.
    pub fault_rate: f64,
    pub seed: u64,
    /// Run the arm with repairs (off: `--no-repair`, only the arm without).
    pub repairs: bool,
    /// Also run the arm without repairs (side by side).
    pub compare: bool,
    /// Draw a progress bar on stderr (only if stderr is a terminal).
    pub progress: bool,
    pub max_ticks: usize,
    /// Worker threads (trials are independent; the report does not depend on this).
    pub threads: usize,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            trials: 1000,
            fault_rate: 0.1,
            seed: 1,
            repairs: true,
            compare: true,
            progress: false,
            max_ticks: 100_000,
            threads: default_threads(),
        }
    }
}

/// One worker per core the machine offers.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The statistics of one arm (with or without repairs).
#[derive(Debug, Clone, PartialEq)]
pub struct ArmStats {
    pub repairs: bool,
    pub trials: usize,
    pub successes: usize,
    /// `successes / trials`, 0..1.
    pub success_rate: f64,
    /// Failed trials by the class of the contingency that ended them: `level/order`
    /// (`skill/first`, `task/first`, `unclassified`), `none` if no contingency was seen.
    pub fatal_failures: BTreeMap<String, usize>,
    /// Failed trials by final status (`FAILURE`, `STOPPED`).
    pub statuses: BTreeMap<String, usize>,
    /// Faults that fired, per trial (mean).
    pub contingencies_per_run: f64,
    /// Repair decisions taken, per trial (mean; a precompiled retry that fires three
    /// times and an escalation count as two decisions).
    pub repairs_per_run: f64,
    /// Repairs by strategy (over all trials).
    pub repairs_by_strategy: BTreeMap<String, usize>,
    pub replans_per_run: f64,
    pub actions_per_run: f64,
}

impl ArmStats {
    fn new(repairs: bool) -> ArmStats {
        ArmStats {
            repairs,
            trials: 0,
            successes: 0,
            success_rate: 0.0,
            fatal_failures: BTreeMap::new(),
            statuses: BTreeMap::new(),
            contingencies_per_run: 0.0,
            repairs_per_run: 0.0,
            repairs_by_strategy: BTreeMap::new(),
            replans_per_run: 0.0,
            actions_per_run: 0.0,
        }
    }

    fn add(&mut self, r: &RunReport) {
        self.trials += 1;
        if r.success() {
            self.successes += 1;
        } else {
            *self.statuses.entry(r.status.clone()).or_default() += 1;
            let class = match r.contingencies.last() {
                None => "none".to_string(),
                Some(c) => match &c.decision.order {
                    Some(o) => format!("{}/{o}", c.decision.level),
                    None => c.decision.level.clone(),
                },
            };
            *self.fatal_failures.entry(class).or_default() += 1;
        }
        let observed: u32 = r.contingencies.iter().map(|c| c.observations).sum();
        self.contingencies_per_run += f64::from(observed);
        if self.repairs {
            for c in &r.contingencies {
                if let Some(rep) = &c.decision.repair {
                    self.repairs_per_run += 1.0;
                    *self.repairs_by_strategy.entry(rep.clone()).or_default() += 1;
                }
            }
        }
        self.replans_per_run += r.replans as f64;
        self.actions_per_run += r.actions as f64;
    }

    /// Adds another worker's counts (before [`ArmStats::finish`]); every figure is a sum
    /// of integers, so the merged result does not depend on how trials were split.
    fn merge(&mut self, o: ArmStats) {
        self.trials += o.trials;
        self.successes += o.successes;
        for (k, n) in o.fatal_failures {
            *self.fatal_failures.entry(k).or_default() += n;
        }
        for (k, n) in o.statuses {
            *self.statuses.entry(k).or_default() += n;
        }
        self.contingencies_per_run += o.contingencies_per_run;
        self.repairs_per_run += o.repairs_per_run;
        for (k, n) in o.repairs_by_strategy {
            *self.repairs_by_strategy.entry(k).or_default() += n;
        }
        self.replans_per_run += o.replans_per_run;
        self.actions_per_run += o.actions_per_run;
    }

    fn finish(&mut self) {
        let n = self.trials.max(1) as f64;
        self.success_rate = self.successes as f64 / n;
        self.contingencies_per_run /= n;
        self.repairs_per_run /= n;
        self.replans_per_run /= n;
        self.actions_per_run /= n;
    }

    pub fn to_json(&self) -> Value {
        json!({
            "repairs": self.repairs,
            "trials": self.trials,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "fatal_failures": self.fatal_failures,
            "failed_by_status": self.statuses,
            "contingencies_per_run": self.contingencies_per_run,
            "repairs_per_run": self.repairs_per_run,
            "repairs_by_strategy": self.repairs_by_strategy,
            "replans_per_run": self.replans_per_run,
            "actions_per_run": self.actions_per_run,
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
    /// The main arm: with repairs, or without under `--no-repair`.
    pub main: ArmStats,
    /// The arm without repairs, when compared side by side.
    pub no_repair: Option<ArmStats>,
    /// Wall time (not part of the JSON, which is deterministic).
    pub elapsed: Duration,
}

impl EvalReport {
    pub fn success_rate(&self) -> f64 {
        self.main.success_rate
    }

    /// Deterministic JSON: the main arm's figures at the top level, the arm without
    /// repairs under `no_repair` (null under `--no-repair`).
    pub fn to_json(&self) -> Value {
        let mut v = self.main.to_json();
        v["mission"] = json!(self.mission);
        v["fault_rate"] = json!(self.fault_rate);
        v["seed"] = json!(self.seed);
        v["no_repair"] = self
            .no_repair
            .as_ref()
            .map(ArmStats::to_json)
            .unwrap_or(Value::Null);
        v
    }

    pub fn to_text(&self) -> String {
        let mut s = format!(
            "{}: {} trials at fault rate {} per action (seed {})\n",
            self.mission, self.trials, self.fault_rate, self.seed
        );
        let arm = |s: &mut String, a: &ArmStats| {
            *s += &format!(
                "  {:<16} success {:6.2}% ({}/{}); {:.2} faults, {:.2} repairs, {:.2} replans per run\n",
                if a.repairs {
                    "with repairs"
                } else {
                    "without repairs"
                },
                a.success_rate * 100.0,
                a.successes,
                a.trials,
                a.contingencies_per_run,
                a.repairs_per_run,
                a.replans_per_run,
            );
            if !a.fatal_failures.is_empty() {
                let f: Vec<String> = a
                    .fatal_failures
                    .iter()
                    .map(|(k, n)| format!("{k}: {n}"))
                    .collect();
                *s += &format!("  {:<16} fatal failures by class: {}\n", "", f.join(", "));
            }
        };
        arm(&mut s, &self.main);
        if let Some(n) = &self.no_repair {
            arm(&mut s, n);
            s += &format!(
                "  repairs add {:+.2} percentage points\n",
                (self.main.success_rate - n.success_rate) * 100.0
            );
        }
        s
    }
}

/// The seed of trial `i` (shared by both arms).
pub fn trial_seed(seed: u64, i: usize) -> u64 {
    Rng::new(seed ^ (i as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)).next_u64()
}

struct Progress {
    on: bool,
    total: usize,
    last: Instant,
}

impl Progress {
    fn new(on: bool, total: usize) -> Progress {
        Progress {
            on: on && std::io::stderr().is_terminal(),
            total,
            last: Instant::now(),
        }
    }
    fn tick(&mut self, done: usize) {
        if !self.on || (done != self.total && self.last.elapsed() < Duration::from_millis(100)) {
            return;
        }
        self.last = Instant::now();
        let width = 30;
        let filled = done * width / self.total.max(1);
        let mut err = std::io::stderr().lock();
        let _ = write!(
            err,
            "\r[{}{}] {done}/{}",
            "#".repeat(filled),
            " ".repeat(width - filled),
            self.total
        );
        if done == self.total {
            let _ = writeln!(err);
        }
        let _ = err.flush();
    }
}

/// Runs the Monte Carlo evaluation of `p`'s mission, deciding with `decide` (each worker
/// thread decides with its own clone).
pub fn eval<D: Decide + Clone + Send>(
    p: &Pipeline,
    decide: &mut D,
    opts: &EvalOptions,
) -> Result<EvalReport, String> {
    let start = Instant::now();
    let arms = usize::from(opts.repairs) + usize::from(!opts.repairs || opts.compare);
    let threads = opts.threads.clamp(1, opts.trials.max(1));
    let done = AtomicUsize::new(0);
    let mut bar = Progress::new(opts.progress, opts.trials * arms);
    let results: Vec<Result<(ArmStats, ArmStats), String>> = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|t| {
                let mut d = decide.clone();
                let done = &done;
                scope.spawn(move || run_trials(p, &mut d, opts, t, threads, done))
            })
            .collect();
        while !workers.iter().all(|w| w.is_finished()) {
            bar.tick(done.load(Ordering::Relaxed));
            std::thread::sleep(Duration::from_millis(20));
        }
        workers
            .into_iter()
            .map(|w| {
                w.join()
                    .unwrap_or_else(|_| Err("a Monte Carlo worker panicked".into()))
            })
            .collect()
    });
    bar.tick(opts.trials * arms);
    let mut a_with = ArmStats::new(true);
    let mut a_without = ArmStats::new(false);
    for r in results {
        let (w, wo) = r?;
        a_with.merge(w);
        a_without.merge(wo);
    }
    a_with.finish();
    a_without.finish();
    let (main, no_repair) = if opts.repairs {
        (a_with, opts.compare.then_some(a_without))
    } else {
        (a_without, None)
    };
    Ok(EvalReport {
        mission: p.mission_plan.mission.clone(),
        trials: opts.trials,
        fault_rate: opts.fault_rate,
        seed: opts.seed,
        main,
        no_repair,
        elapsed: start.elapsed(),
    })
}

/// Worker `t` of `threads`: the trials `i` with `i % threads == t`, both arms.
fn run_trials(
    p: &Pipeline,
    decide: &mut dyn Decide,
    opts: &EvalOptions,
    t: usize,
    threads: usize,
    done: &AtomicUsize,
) -> Result<(ArmStats, ArmStats), String> {
    let mut with = if opts.repairs {
        Some(Engine::new(p, true)?)
    } else {
        None
    };
    let mut without = if !opts.repairs || opts.compare {
        Some(Engine::new(p, false)?)
    } else {
        None
    };
    let mut a_with = ArmStats::new(true);
    let mut a_without = ArmStats::new(false);
    for i in (t..opts.trials).step_by(threads) {
        let ro = RunOptions {
            faults: Vec::new(),
            fault_rate: opts.fault_rate,
            seed: trial_seed(opts.seed, i),
            repairs: true,
            max_ticks: opts.max_ticks,
            ..RunOptions::default()
        };
        if let Some(e) = with.as_mut() {
            let r = e.run(&ro, decide);
            a_with.add(&r);
            done.fetch_add(1, Ordering::Relaxed);
        }
        if let Some(e) = without.as_mut() {
            let r = e.run(
                &RunOptions {
                    repairs: false,
                    ..ro
                },
                decide,
            );
            a_without.add(&r);
            done.fetch_add(1, Ordering::Relaxed);
        }
    }
    Ok((a_with, a_without))
}

/// One point of a success-rate curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub fault_rate: f64,
    pub with_repairs: f64,
    pub without_repairs: f64,
}

/// Evaluates at each rate (same trials and seed) and returns the curve.
pub fn sweep<D: Decide + Clone + Send>(
    p: &Pipeline,
    decide: &mut D,
    rates: &[f64],
    opts: &EvalOptions,
) -> Result<Vec<CurvePoint>, String> {
    let mut out = Vec::new();
    for &r in rates {
        let rep = eval(
            p,
            decide,
            &EvalOptions {
                fault_rate: r,
                repairs: true,
                compare: true,
                ..opts.clone()
            },
        )?;
        out.push(CurvePoint {
            fault_rate: r,
            with_repairs: rep.main.success_rate,
            without_repairs: rep
                .no_repair
                .as_ref()
                .map(|a| a.success_rate)
                .unwrap_or(0.0),
        });
    }
    Ok(out)
}

/// A hand-written SVG line chart of success rate (0..100%) against the per-action
/// fault rate, with and without repairs.
pub fn to_svg(title: &str, points: &[CurvePoint]) -> String {
    let (w, h) = (640.0, 400.0);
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
        "<text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"14\">{}</text>\n",
        w / 2.0,
        esc(title)
    );
    // grid and y ticks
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
    // x ticks at the points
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
        "<line x1=\"{l}\" y1=\"{t}\" x2=\"{l}\" y2=\"{:.1}\" stroke=\"#333\"/>\n",
        t + ph
    );
    s += &format!(
        "<line x1=\"{l}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#333\"/>\n",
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
        "<text x=\"18\" y=\"{:.1}\" text-anchor=\"middle\" transform=\"rotate(-90 18 {:.1})\">success rate</text>\n",
        t + ph / 2.0,
        t + ph / 2.0
    );
    let series = [
        ("with repairs", "#1f77b4", true),
        ("without repairs", "#d62728", false),
    ];
    for (i, (name, color, with)) in series.iter().enumerate() {
        let pts: Vec<String> = points
            .iter()
            .map(|p| {
                format!(
                    "{:.1},{:.1}",
                    x(p.fault_rate),
                    y(if *with {
                        p.with_repairs
                    } else {
                        p.without_repairs
                    })
                )
            })
            .collect();
        s += &format!(
            "<polyline fill=\"none\" stroke=\"{color}\" stroke-width=\"2\" points=\"{}\"/>\n",
            pts.join(" ")
        );
        for pt in &pts {
            let (cx, cy) = pt.split_once(',').unwrap_or(("0", "0"));
            s += &format!("<circle cx=\"{cx}\" cy=\"{cy}\" r=\"3\" fill=\"{color}\"/>\n");
        }
        let ly = t + 14.0 + 18.0 * i as f64;
        let lx = l + pw - 140.0;
        s += &format!(
            "<line x1=\"{lx:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{color}\" stroke-width=\"2\"/>\n<text x=\"{:.1}\" y=\"{:.1}\">{name}</text>\n",
            ly - 4.0,
            lx + 20.0,
            ly - 4.0,
            lx + 26.0,
            ly
        );
    }
    s += "</svg>\n";
    s
}
