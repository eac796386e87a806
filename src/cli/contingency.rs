//! `asmkb run MISSION --inject ... | --fault-rate R | --journal FILE | --resume FILE`
//! (a run under the contingency engine) and `asmkb eval MISSION` (Monte Carlo).
//!
//! Exit codes of `run` with faults: 0 the assembly completed (goal reached, whatever
//! contingencies were repaired on the way); 1 it did not: a safe stop (`jammed`: rung 4,
//! missing knowledge reported), or a failure no repair recovered; the report is printed
//! on stdout either way (text, or JSON with `--json`). A bad `--inject` spec is invalid
//! input: exit 1 with a `bad-fault` diagnostic. The engine failing to build its tree,
//! or journal I/O trouble that is not the user's, exits 4.
//!
//! `--journal FILE` appends every finished primitive and attachment to FILE (write +
//! fsync) before the next begins; `--resume FILE` replays FILE (checking that the run
//! matches it), then continues live, appending to the same file, so no finished
//! attachment is done again. The environment variable `ASMKB_STEP_DELAY_MS` makes the
//! journaled run sleep after each primitive (for kill tests).

use std::path::Path;

use super::{Failure, KbArgs, RuleArgs, pipeline, write_atomically};
use crate::contingency::FaultSpec;
use crate::contingency::engine::{
    JournalOptions, RunOptions, RunReport, run_journaled_with, run_with_faults,
};
use crate::contingency::eval::{self, EvalOptions};
use crate::contingency::setup::retyper;
use crate::diag::Diagnostic;
use crate::kb::contingency::Reasoner;

/// Parses the `--inject` specs against the fault kinds the KB declares and the names
/// of the mission (a target must be one of its parts, attachments or skills, or a node
/// the kind strikes); a bad one is a `bad-fault` diagnostic (invalid input, exit 1).
pub fn parse_faults(inject: &[String], p: &super::Pipeline) -> Result<Vec<FaultSpec>, Failure> {
    let catalog =
        crate::kb::contingency::fault_catalog(&p.reasoned.model).map_err(Failure::Invalid)?;
    let mut names: Vec<String> = Vec::new();
    for prim in &p.task_plan.primitives {
        names.push(prim.skill.to_string());
        for (k, v) in &prim.params {
            if k == "part" || k == "target" {
                names.push(v.to_string());
            }
        }
    }
    for step in &p.mission_plan.steps {
        names.extend(step.parts.iter().map(|x| x.to_string()));
        names.extend(step.attachments.iter().map(|x| x.to_string()));
    }
    names.sort();
    names.dedup();
    let mut specs = Vec::new();
    let mut diags = Vec::new();
    for text in inject {
        let spec = FaultSpec::parse_in(text, &catalog).and_then(|s| {
            let Some(t) = &s.target else { return Ok(s) };
            let strikes = catalog.get(&s.name).is_some_and(|k| k.leaves.contains(t));
            if names.binary_search(t).is_ok() || strikes {
                return Ok(s);
            }
            let mut known: Vec<String> = names.clone();
            if let Some(k) = catalog.get(&s.name) {
                known.extend(k.leaves.iter().cloned());
            }
            Err(format!(
                "`{}`: target `{t}` names no part, attachment or skill of the mission, nor a node `{}` strikes: {}",
                text.trim(),
                s.name,
                crate::mission::suggest(t, &known, "its parts, attachments and skills")
            ))
        });
        match spec {
            Ok(s) => specs.push(s),
            Err(e) => diags.push(
                Diagnostic::error("bad-fault", format!("--inject {e}"))
                    .hint(format!(
                        "write NAME[@TARGET][:ARG], e.g. `not-detected@pC`, `grasp-failed@pB:3`, `part-substituted:dowel`; the KB declares: {}",
                        catalog.names().join(", ")
                    )),
            ),
        }
    }
    if diags.is_empty() {
        Ok(specs)
    } else {
        Err(Failure::Invalid(diags))
    }
}

fn check_rate(flag: &str, r: f64) -> Result<(), Failure> {
    if (0.0..=1.0).contains(&r) {
        Ok(())
    } else {
        Err(
            Diagnostic::error("usage", format!("{flag} {r} is not a probability"))
                .hint("give a per-action fault rate between 0 and 1, e.g. 0.1")
                .into(),
        )
    }
}

/// The rule-based decider, with the statistics snapshot of past episodes.
fn reasoner(
    kb: &KbArgs,
    episodes: &super::store::EpisodeArgs,
    p: &super::Pipeline,
) -> Result<Reasoner, Failure> {
    let learning = super::store::learning(kb, episodes, p)?;
    Reasoner::learning(&p.reasoned.kb, &p.reasoned.model, &learning).map_err(Failure::Invalid)
}

/// `asmkb run MISSION` with faults injected, a journal, or a resume.
#[allow(clippy::too_many_arguments)]
pub fn cmd_run_faults(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    inject: &[String],
    fault_rate: f64,
    seed: u64,
    explain: bool,
    json: bool,
    journal: Option<&Path>,
    resume: Option<&Path>,
    max_ticks: usize,
    how: Anticipation,
    episodes: &super::store::EpisodeArgs,
) -> Result<(), Failure> {
    check_rate("--fault-rate", fault_rate)?;
    if let (Some(j), Some(r)) = (journal, resume)
        && j != r
    {
        return Err(Diagnostic::error(
            "usage",
            format!(
                "--journal {} and --resume {} name different files",
                j.display(),
                r.display()
            ),
        )
        .hint("--resume FILE replays FILE and keeps appending to it; give it alone")
        .into());
    }
    let p = pipeline(kb, rules, mission, &[])?;
    let faults = parse_faults(inject, &p)?;
    let mut decide = reasoner(kb, episodes, &p)?;
    let recording = super::store::Recording::open(kb, episodes, &p, "run", decide.kinds())?;
    let started = std::time::SystemTime::now();
    let opts = RunOptions {
        faults,
        fault_rate,
        seed,
        max_ticks,
        anticipate: how.on,
        worker_keeps_up: how.wait_for_worker,
        ..RunOptions::default()
    };
    let rt = retyper(&super::workspace(kb, rules)?, mission);
    let report = match resume.or(journal) {
        None => run_with_faults(&p, &opts, &mut decide, Some(rt)).map_err(Failure::Internal),
        Some(path) => {
            let step_delay = std::env::var("ASMKB_STEP_DELAY_MS")
                .ok()
                .and_then(|v| v.trim().parse::<u64>().ok())
                .filter(|&ms| ms > 0)
                .map(std::time::Duration::from_millis);
            if resume.is_some() && !path.exists() {
                return Err(
                    Diagnostic::error("io", format!("no journal at {}", path.display()))
                        .hint("--resume takes the file a run wrote with --journal")
                        .into(),
                );
            }
            let j = JournalOptions {
                path,
                resume: resume.is_some(),
                crash_after: None,
                step_delay,
            };
            // the journal's identity: mission, KB and rule files, and these options
            let options = format!(
                "--inject {inject:?} --fault-rate {fault_rate} --seed {seed} --max-ticks {max_ticks}"
            );
            let how = crate::contingency::journal::JournalOpen {
                resume: j.resume,
                overwrite: how.overwrite,
                identity: Some(super::identity::run_identity(kb, rules, mission, options)?),
            };
            run_journaled_with(&p, &opts, &mut decide, Some(rt), &j, &how).map_err(|e| {
                if e.user {
                    let d = Diagnostic::error("journal", e.message);
                    Failure::Invalid(vec![match e.hint {
                        Some(h) => d.hint(h),
                        None => d,
                    }])
                } else {
                    Failure::Internal(e.to_string())
                }
            })
        }
    }?;
    print_report(&report, explain, json);
    if how.timing {
        print_timing(&report);
    }
    if let Some(rec) = &recording {
        rec.record(
            &report,
            started,
            std::time::SystemTime::now(),
            Some(("run", 0, seed)),
        );
        rec.finish()?;
    }
    if report.success() {
        Ok(())
    } else if report.status == "FAILURE"
        && report.ticks >= max_ticks
        && report
            .stop_reason
            .as_deref()
            .is_some_and(|r| r.starts_with("no result after"))
    {
        Err(Failure::Limit(super::execute::tick_limit(max_ticks)))
    } else {
        Err(Failure::Reported(1))
    }
}

/// `asmkb run`'s anticipation and timing flags.
#[derive(Clone, Copy, Debug, Default)]
pub struct Anticipation {
    /// `--anticipate`
    pub on: bool,
    /// `--wait-for-worker`
    pub wait_for_worker: bool,
    /// `--timing`
    pub timing: bool,
    /// `--overwrite` (of `--journal`)
    pub overwrite: bool,
}

/// `--timing`: each decision's time from the failure to the tree ready, on stderr.
fn print_timing(r: &RunReport) {
    let mut s = String::new();
    for (i, t) in r.repair_latencies.iter().enumerate() {
        s += &format!(
            "timing: decision {}: {:.1} us\n",
            i + 1,
            t.as_secs_f64() * 1e6
        );
    }
    let mut sorted = r.repair_latencies.clone();
    sorted.sort();
    let pct = |q: f64| {
        let k = ((sorted.len() as f64 * q).ceil() as usize).saturating_sub(1);
        sorted[k.min(sorted.len() - 1)].as_secs_f64() * 1e6
    };
    s += &format!(
        "timing: {}, {} of them computed at need (the others cached or anticipated)\n",
        crate::diag::count(r.replans, "replan"),
        r.replans_at_need
    );
    if sorted.is_empty() {
        s += "timing: no decisions\n";
    } else {
        s += &format!(
            "timing: {}, failure -> classified and tree ready: p50 {:.1} us, p99 {:.1} us, max {:.1} us\n",
            crate::diag::count(sorted.len(), "decision"),
            pct(0.5),
            pct(0.99),
            pct(1.0)
        );
    }
    eprint!("{s}");
}

/// Prints to stdout, ignoring a closed pipe (`| head`).
fn out(text: &str) {
    let _ = super::to_stdout(|w| w.write_all(text.as_bytes()));
}

fn print_report(r: &RunReport, explain: bool, json: bool) {
    if json {
        let _ = super::json_to_stdout(&r.to_json());
    } else {
        let mut s = r.to_text(explain);
        if r.replayed > 0 || r.journaled > 0 {
            s += &format!(
                "journal: {} primitives replayed, {} entries written; attachments done live: [{}]\n",
                r.replayed,
                r.journaled,
                r.attachments_live.join(", ")
            );
        }
        out(&s);
    }
}

/// The fault rates of the `--svg` chart without `--sweep`.
pub const SWEEP_RATES: &[f64] = &[0.01, 0.05, 0.1, 0.2, 0.3];

/// `asmkb eval`'s flags.
#[derive(Debug, Clone)]
pub struct EvalArgs {
    pub trials: usize,
    pub fault_rate: f64,
    pub seed: u64,
    pub arms: String,
    pub retry_limit: usize,
    pub mix: Option<String>,
    pub sweep: Option<String>,
    pub svg: Option<std::path::PathBuf>,
    pub json: bool,
    pub quiet: bool,
    pub max_ticks: usize,
    pub threads: Option<usize>,
    pub episodes: super::store::EpisodeArgs,
}

fn usage(msg: String, hint: &str) -> Failure {
    Diagnostic::error("usage", msg)
        .hint(hint.to_string())
        .into()
}

/// `--arms none,retry,repairs`.
fn parse_arms(text: &str) -> Result<Vec<eval::Arm>, Failure> {
    let mut arms = Vec::new();
    for a in text.split(',').map(str::trim).filter(|a| !a.is_empty()) {
        match eval::Arm::parse(a) {
            Some(x) => arms.push(x),
            None => {
                return Err(usage(
                    format!("--arms: unknown arm `{a}`"),
                    "the arms are none, retry and repairs, e.g. --arms none,repairs",
                ));
            }
        }
    }
    if arms.is_empty() {
        return Err(usage(
            "--arms names no arm".into(),
            "e.g. --arms none,retry,repairs",
        ));
    }
    Ok(arms)
}

/// `--sweep 0.01,0.05`.
fn parse_rates(text: &str) -> Result<Vec<f64>, Failure> {
    let mut rates = Vec::new();
    for r in text.split(',').map(str::trim).filter(|r| !r.is_empty()) {
        let v: f64 = r.parse().map_err(|_| {
            usage(
                format!("--sweep: `{r}` is not a number"),
                "give fault rates between 0 and 1, e.g. --sweep 0.01,0.05,0.1",
            )
        })?;
        check_rate("--sweep", v)?;
        rates.push(v);
    }
    if rates.is_empty() {
        return Err(usage(
            "--sweep names no rate".into(),
            "e.g. --sweep 0.01,0.05,0.1",
        ));
    }
    Ok(rates)
}

/// `--mix NAME=W,...`, checked against the KB's fault kinds.
fn parse_mix(
    text: &str,
    catalog: &crate::contingency::FaultCatalog,
) -> Result<std::collections::BTreeMap<String, f64>, Failure> {
    let mut mix = std::collections::BTreeMap::new();
    let names: Vec<String> = catalog.names().iter().map(|s| s.to_string()).collect();
    for item in text.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        let Some((name, w)) = item.split_once('=') else {
            return Err(usage(
                format!("--mix: `{item}` is not NAME=WEIGHT"),
                "e.g. --mix jammed=0,grasp-failed=2",
            ));
        };
        if catalog.get(name.trim()).is_none() {
            return Err(Diagnostic::error(
                "bad-fault",
                format!(
                    "--mix: unknown fault `{}`: {}",
                    name.trim(),
                    crate::mission::suggest(name.trim(), &names, "the KB's fault kinds")
                ),
            )
            .into());
        }
        let w: f64 = w
            .trim()
            .parse()
            .ok()
            .filter(|w: &f64| w.is_finite() && *w >= 0.0)
            .ok_or_else(|| {
                usage(
                    format!(
                        "--mix: weight `{}` of `{}` is not a number >= 0",
                        w.trim(),
                        name.trim()
                    ),
                    "e.g. --mix jammed=0,grasp-failed=2",
                )
            })?;
        mix.insert(name.trim().to_string(), w);
    }
    Ok(mix)
}

/// `asmkb eval MISSION --trials N --fault-rate R --seed S [--arms ..] [--retry-limit N]
/// [--mix NAME=W,..] [--sweep R,..] [--svg FILE] [--json] [--quiet]`.
///
/// Exits 0 when the evaluation ran (whatever the success rates).
pub fn cmd_eval(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    a: &EvalArgs,
) -> Result<(), Failure> {
    check_rate("--fault-rate", a.fault_rate)?;
    if a.threads == Some(0) {
        return Err(usage(
            "--threads 0: no worker to run the trials".into(),
            "omit --threads for one per core, or give 1 or more",
        ));
    }
    if a.trials == 0 {
        return Err(usage(
            "--trials 0: nothing to evaluate".into(),
            "e.g. --trials 1000",
        ));
    }
    let arms = parse_arms(&a.arms)?;
    let rates = a.sweep.as_deref().map(parse_rates).transpose()?;
    let p = pipeline(kb, rules, mission, &[])?;
    let catalog =
        crate::kb::contingency::fault_catalog(&p.reasoned.model).map_err(Failure::Invalid)?;
    let mix = match &a.mix {
        Some(m) => parse_mix(m, &catalog)?,
        None => Default::default(),
    };
    let mut decide = reasoner(kb, &a.episodes, &p)?;
    let recording = super::store::Recording::open(kb, &a.episodes, &p, "eval", decide.kinds())?;
    let on_trial = recording.clone().map(|rec| {
        eval::TrialHook(std::sync::Arc::new(
            move |t: &eval::TrialInfo, r: &crate::contingency::engine::RunReport| {
                rec.record(r, t.started, t.ended, Some((t.arm.name(), t.trial, t.seed)))
            },
        ))
    });
    let opts = EvalOptions {
        trials: a.trials,
        fault_rate: a.fault_rate,
        seed: a.seed,
        arms,
        retry_limit: a.retry_limit,
        mix,
        progress: !a.quiet,
        max_ticks: a.max_ticks,
        threads: a.threads.unwrap_or_else(eval::default_threads),
        on_trial,
    };
    let rt = retyper(&super::workspace(kb, rules)?, mission);
    let sweep_rates = rates
        .clone()
        .or_else(|| a.svg.as_ref().map(|_| SWEEP_RATES.to_vec()));
    // a failed recording stops the evaluation: its error is the one to report
    let failed = |e: String| match &recording {
        Some(rec) if e == eval::STOPPED_BY_HOOK => match rec.finish() {
            Err(f) => f,
            Ok(_) => Failure::Internal(e),
        },
        _ => Failure::Internal(e),
    };
    match sweep_rates {
        None => {
            let report =
                eval::eval_retyped(&p, &mut decide, &opts, Some(rt.clone())).map_err(failed)?;
            if a.json {
                let _ = super::json_to_stdout(&report.to_json());
            } else {
                out(&report.to_text());
                eprintln!(
                    "{} per arm in {:.2?}",
                    crate::diag::count(a.trials, "trial"),
                    report.elapsed
                );
            }
        }
        Some(rs) => {
            let (pts, reports) =
                eval::sweep(&p, &mut decide, &rs, &opts, Some(rt.clone())).map_err(failed)?;
            if a.json {
                let v: Vec<serde_json::Value> = reports.iter().map(|r| r.to_json()).collect();
                let _ = super::json_to_stdout(&serde_json::Value::Array(v));
            } else {
                let mut s = String::new();
                for r in &reports {
                    s += &r.to_text();
                    s += "\n";
                }
                out(&s);
            }
            if let Some(path) = &a.svg {
                let title = format!(
                    "{}: success against fault rate ({} trials per arm and point, seed {})",
                    p.mission_plan.mission, a.trials, a.seed
                );
                write_atomically(path, eval::to_svg(&title, &pts).as_bytes())?;
                if !a.json {
                    eprintln!("wrote {}", path.display());
                }
            }
        }
    }
    if let Some(rec) = &recording {
        let n = rec.finish()?;
        if !a.json {
            eprintln!(
                "recorded {} to {}",
                crate::diag::count(n, "episode"),
                a.episodes
                    .record_to
                    .as_deref()
                    .map(crate::store::redact)
                    .unwrap_or_default()
            );
        }
    }
    Ok(())
}
