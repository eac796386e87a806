//! `asmkb bench`: times every pipeline stage on generated missions of growing size
//! and fits the growth exponent (the slope of log time against log size).

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::json;

use super::{Failure, KbArgs, RuleArgs, load_all, write_atomically};
use crate::allocator::Meter;
use crate::bt;
use crate::generate::{GenSpec, Shape, generate};
use crate::htn;
use crate::kb::{domain, policy};
use crate::mission_planner;

/// The stages, in pipeline order.
pub const STAGES: &[&str] = &["load", "rules", "order", "tasks", "bt", "xml", "ticks"];

/// One size's figures: median seconds per stage, and the most heap each stage held
/// at once above what was live when it started (the largest over the repetitions).
pub struct Row {
    pub parts: usize,
    pub attachments: usize,
    pub seconds: Vec<f64>,
    pub peak_bytes: Vec<u64>,
    /// Heap bytes the stage left live (its output, and what it failed to free).
    pub retained_bytes: Vec<u64>,
}

fn median(mut v: Vec<Duration>) -> f64 {
    v.sort();
    v[v.len() / 2].as_secs_f64()
}

/// The meter's figures: (peak, retained).
fn figures(m: &Meter) -> (u64, u64) {
    let u = m.read();
    (u.peak, u.retained)
}

fn internal(e: impl std::fmt::Display) -> Failure {
    Failure::Internal(e.to_string())
}

/// What one repetition at one size measured: each stage's time and its heap figures.
struct Once {
    attachments: usize,
    seconds: Vec<Duration>,
    memory: Vec<(u64, u64)>,
}

/// What every repetition shares: the rules compiled once, and their limits.
struct Setup<'a> {
    kb: &'a KbArgs,
    program: crate::rules::Program,
    limits: crate::rules::Limits,
    plan_limits: crate::workspace::PlanLimits,
}

impl Setup<'_> {
    /// Times the stages once on the generated mission at `path` (`parts` parts);
    /// `progress(k)` is told the stages timed so far (of `STAGES.len()`).
    fn once(&self, path: &Path, parts: usize, progress: &dyn Fn(u64)) -> Result<Once, Failure> {
        let (kb, plan_limits) = (self.kb, &self.plan_limits);
        let mut t: Vec<Duration> = Vec::with_capacity(STAGES.len());
        let mut mem: Vec<(u64, u64)> = Vec::with_capacity(STAGES.len());
        let stage = |k: usize| progress(k as u64);
        let (m, s) = (Meter::start(), Instant::now());
        let mut k = load_all(kb, Some(path))?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(1);
        let (m, s) = (Meter::start(), Instant::now());
        let model = k
            .materialize(&self.program, &self.limits)
            .map_err(internal)?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(2);
        let problem = k.plan_problem(&model)?;
        let attachments = problem.attachments.len();
        let (m, s) = (Meter::start(), Instant::now());
        let mp =
            mission_planner::plan(&problem).map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(3);
        let (m, s) = (Meter::start(), Instant::now());
        let dom = domain::load_domain(&k, &model)
            .map_err(|es| Failure::Invalid(es.iter().map(Into::into).collect()))?;
        let tp = domain::task_problem(&k, &model, &mp)
            .map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
        let plan = htn::plan_tasks_owned(tp, &dom, &plan_limits.htn)
            .map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(4);
        let pol = policy::repair_policy(&model)?;
        let (m, s) = (Meter::start(), Instant::now());
        let doc = bt::synthesize(&plan, &pol).map_err(|e| Failure::Invalid(vec![(&e).into()]))?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(5);
        plan_limits.check_tree(&doc, "the synthesized tree")?;
        let (m, s) = (Meter::start(), Instant::now());
        let xml = bt::write_xml(&doc);
        let back = bt::read_xml(&xml)
            .map_err(|es| Failure::Invalid(es.iter().map(Into::into).collect()))?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(6);
        let (m, s) = (Meter::start(), Instant::now());
        let (report, _) = super::run_tree(&plan, &back, &pol, 1_000_000)?;
        t.push(s.elapsed());
        mem.push(figures(&m));
        stage(7);
        if !report.goal_reached {
            return Err(internal(format!(
                "the generated {parts}-part mission did not reach its goal"
            )));
        }
        Ok(Once {
            attachments,
            seconds: t,
            memory: mem,
        })
    }
}

/// The bench's folder of generated missions, removed when dropped (on an error too).
struct Scratch(std::path::PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Times the stages `reps` times on generated missions of each of `sizes` parts, in
/// rounds: each round measures every size once, so that a slow minute on a loaded
/// machine falls on one repetition of every size rather than on all of one size (which
/// would tilt the fitted exponent). The rules, the rule limits, the planner's and the
/// tree's come from `rules`; `progress(k)` is told the stages timed so far (of
/// `reps * sizes.len() * STAGES.len()`), `log(rep, parts)` when a measurement starts.
pub fn measure(
    kb: &KbArgs,
    rules: &RuleArgs,
    sizes: &[usize],
    seed: u64,
    reps: usize,
    progress: &dyn Fn(u64),
    log: &dyn Fn(usize, usize),
) -> Result<Vec<Row>, Failure> {
    let scratch = Scratch(std::env::temp_dir().join(format!("asmkb-bench-{}", std::process::id())));
    let dir = scratch.0.as_path();
    std::fs::create_dir_all(dir).map_err(internal)?;
    let mut paths = Vec::with_capacity(sizes.len());
    for &parts in sizes {
        let path = dir.join(format!("gen-{parts}.yaml"));
        let text = generate(&GenSpec {
            parts,
            seed,
            shape: Shape::Layered,
            fasteners: 1,
        });
        write_atomically(&path, text.as_bytes())?;
        paths.push(path);
    }
    let setup = Setup {
        kb,
        program: super::reason::program(kb, rules)?,
        limits: rules.limits()?,
        plan_limits: rules.plan.limits()?,
    };
    let n = STAGES.len();
    let mut runs: Vec<Vec<Once>> = sizes.iter().map(|_| Vec::new()).collect();
    for rep in 0..reps.max(1) {
        for (i, (&parts, path)) in sizes.iter().zip(&paths).enumerate() {
            log(rep, parts);
            let base = ((rep * sizes.len() + i) * n) as u64;
            runs[i].push(setup.once(path, parts, &|k| progress(base + k))?);
        }
    }
    Ok(sizes
        .iter()
        .zip(runs)
        .map(|(&parts, runs)| {
            let mut mem: Vec<(u64, u64)> = vec![(0, 0); n];
            for r in &runs {
                for (slot, m) in mem.iter_mut().zip(&r.memory) {
                    *slot = (slot.0.max(m.0), slot.1.max(m.1));
                }
            }
            Row {
                parts,
                attachments: runs.first().map_or(0, |r| r.attachments),
                seconds: (0..n)
                    .map(|k| median(runs.iter().map(|r| r.seconds[k]).collect()))
                    .collect(),
                peak_bytes: mem.iter().map(|m| m.0).collect(),
                retained_bytes: mem.iter().map(|m| m.1).collect(),
            }
        })
        .collect())
}

/// Least-squares slope of log(time) on log(size) over the rows with size >= `from`.
pub fn exponent(rows: &[Row], stage: usize, from: usize) -> Option<f64> {
    log_log_fit(rows.iter().map(|r| (r.parts, r.seconds[stage])), from).map(|(slope, _)| slope)
}

/// The same slope for a stage's peak heap bytes.
pub fn memory_exponent(rows: &[Row], stage: usize, from: usize) -> Option<f64> {
    log_log_fit(
        rows.iter().map(|r| (r.parts, r.peak_bytes[stage] as f64)),
        from,
    )
    .map(|(slope, _)| slope)
}

/// The least-squares line of ln(seconds) on ln(size) through the points of size >=
/// `from` (points of zero time are left out): `(slope, intercept)`, the slope being the
/// growth exponent. `None` with fewer than two distinct sizes. `asmkb bench` and
/// `asmkb bench-report` both fit with this.
pub fn log_log_fit(
    points: impl IntoIterator<Item = (usize, f64)>,
    from: usize,
) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = points
        .into_iter()
        .filter(|&(n, t)| n >= from && n > 0 && t > 0.0)
        .map(|(n, t)| ((n as f64).ln(), t.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    (sxx > 0.0).then(|| {
        let slope = sxy / sxx;
        (slope, my - slope * mx)
    })
}

/// `asmkb bench`: what to measure and how to report it.
pub struct Settings<'a> {
    pub sizes: &'a [usize],
    pub reps: usize,
    pub seed: u64,
    pub json: bool,
    /// No progress bar and no "measuring" lines.
    pub quiet: bool,
}

pub fn cmd_bench(kb: &KbArgs, rules: &RuleArgs, set: &Settings) -> Result<(), Failure> {
    let (sizes, reps, seed, json) = (set.sizes, set.reps, set.seed, set.json);
    let steps = (reps.max(1) * sizes.len() * STAGES.len()) as u64;
    let bar = crate::progress::Progress::new("bench", steps, !set.quiet);
    // where no bar can be drawn (stderr a file or a pipe), one line per size says how
    // far it is, unless quiet
    let log = !json && !set.quiet && !std::io::IsTerminal::is_terminal(&std::io::stderr());
    let rounds = reps.max(1);
    let rows = measure(kb, rules, sizes, seed, reps, &|k| bar.set(k), &|rep, n| {
        if log {
            eprintln!("round {}/{rounds}: measuring {n} parts ...", rep + 1);
        }
        bar.label(&format!("bench: round {}/{rounds}, {n} parts", rep + 1));
    })?;
    bar.finish();
    let from = sizes
        .iter()
        .copied()
        .filter(|&s| s >= FIT_FROM)
        .min()
        .unwrap_or(FIT_FROM);
    let note = exponent_note(sizes);
    if json {
        let v = json!({
            "stages": STAGES,
            "rows": rows.iter().map(|r| json!({
                "parts": r.parts, "attachments": r.attachments,
                "seconds": STAGES.iter().zip(&r.seconds).map(|(s, t)| (s.to_string(), json!(t))).collect::<serde_json::Map<_, _>>(),
                "peak_bytes": STAGES.iter().zip(&r.peak_bytes).map(|(s, b)| (s.to_string(), json!(b))).collect::<serde_json::Map<_, _>>(),
                "retained_bytes": STAGES.iter().zip(&r.retained_bytes).map(|(s, b)| (s.to_string(), json!(b))).collect::<serde_json::Map<_, _>>(),
            })).collect::<Vec<_>>(),
            "exponents": STAGES.iter().enumerate().map(|(i, s)| (s.to_string(), json!(exponent(&rows, i, from)))).collect::<serde_json::Map<_, _>>(),
            "memory_exponents": STAGES.iter().enumerate().map(|(i, s)| (s.to_string(), json!(memory_exponent(&rows, i, from)))).collect::<serde_json::Map<_, _>>(),
            "fit_from": from,
            "exponent_note": note,
        });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return Ok(());
    }
    print!("{:>7} {:>6}", "parts", "atts");
    for s in STAGES {
        print!(" {s:>10}");
    }
    println!(" {:>10}", "total");
    let ms = |t: f64| format!("{:>8.2}ms", t * 1000.0);
    let mb = |b: u64| format!("{:>8.1}MB", b as f64 / 1e6);
    let total = |v: &[f64]| v.iter().sum::<f64>();
    print_rows(&rows, |r| {
        (
            r.seconds.iter().map(|&t| ms(t)).collect(),
            ms(total(&r.seconds)),
        )
    });
    exponent_line(note.is_none(), from, |i| exponent(&rows, i, from));
    println!("peak heap per stage (MB above the stage's start; the last column the largest):");
    print_rows(&rows, |r| {
        let max = r.peak_bytes.iter().copied().max().unwrap_or(0);
        (r.peak_bytes.iter().map(|&b| mb(b)).collect(), mb(max))
    });
    exponent_line(note.is_none(), from, |i| memory_exponent(&rows, i, from));
    println!("heap each stage left live (MB; the total is what the pipeline holds at the end):");
    print_rows(&rows, |r| {
        let sum = r.retained_bytes.iter().sum::<u64>();
        (r.retained_bytes.iter().map(|&b| mb(b)).collect(), mb(sum))
    });
    if let Some(why) = note {
        println!("{why}");
    }
    Ok(())
}

/// One line per size: parts, attachments, the stage cells and the last column.
fn print_rows(rows: &[Row], cells: impl Fn(&Row) -> (Vec<String>, String)) {
    for r in rows {
        let (stages, last) = cells(r);
        println!(
            "{:>7} {:>6} {} {last}",
            r.parts,
            r.attachments,
            stages.join(" ")
        );
    }
}

/// The row of growth exponents under a table, when there are sizes to fit.
fn exponent_line(fitted: bool, from: usize, exp: impl Fn(usize) -> Option<f64>) {
    if !fitted {
        return;
    }
    print!("{:>14}", format!("exp >= {from}"));
    for i in 0..STAGES.len() {
        match exp(i) {
            Some(e) => print!(" {e:>10.2}"),
            None => print!(" {:>10}", "-"),
        }
    }
    println!();
}

/// The smallest size the growth exponents are fitted from (smaller missions measure
/// the fixed costs: loading the shipped KB, compiling the rules).
pub const FIT_FROM: usize = 1000;

/// Why no growth exponent is shown for these sizes, if none is: one line.
pub fn exponent_note(sizes: &[usize]) -> Option<String> {
    let mut large: Vec<usize> = sizes.iter().copied().filter(|&s| s >= FIT_FROM).collect();
    large.sort_unstable();
    large.dedup();
    (large.len() < 2).then(|| {
        format!(
            "no growth exponent: it is fitted from sizes of at least {FIT_FROM} parts and {} given (e.g. --sizes 1000,3000,10000)",
            match large.len() {
                0 => "none was".to_string(),
                _ => "only one was".to_string(),
            }
        )
    })
}

#[cfg(test)]
mod tests {
    use super::exponent_note;

    #[test]
    fn the_default_sizes_give_an_exponent() {
        assert_eq!(exponent_note(&[1000, 3000, 10_000]), None);
        assert_eq!(exponent_note(&[1000, 10_000, 10]), None);
        assert!(
            exponent_note(&[10, 100, 1000])
                .unwrap()
                .contains("only one was")
        );
        assert!(exponent_note(&[10, 100]).unwrap().contains("none was"));
        assert!(
            exponent_note(&[1000, 1000])
                .unwrap()
                .contains("only one was")
        );
    }
}
