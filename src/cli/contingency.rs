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

/// Parses the `--inject` specs; a bad one is a `bad-fault` diagnostic.
pub fn parse_faults(inject: &[String]) -> Result<Vec<FaultSpec>, Failure> {
    let mut specs = Vec::new();
    let mut diags = Vec::new();
    for text in inject {
        match FaultSpec::parse(text) {
            Ok(s) => specs.push(s),
            Err(e) => diags.push(
                Diagnostic::error("bad-fault", format!("--inject {e}"))
                    .hint("write NAME[@TARGET][:ARG], e.g. `not-detected@pC`, `grasp-failed@pB:3`, `part-substituted:dowel`"),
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

fn reasoner(p: &super::Pipeline) -> Result<Reasoner, Failure> {
    Reasoner::new(&p.reasoned.kb, &p.reasoned.model).map_err(Failure::Invalid)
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
) -> Result<(), Failure> {
    let faults = parse_faults(inject)?;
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
    let mut decide = reasoner(&p)?;
    let opts = RunOptions {
        faults,
        fault_rate,
        seed,
        max_ticks,
        anticipate: how.on,
        worker_keeps_up: how.wait_for_worker,
        ..RunOptions::default()
    };
    let rt = retyper(kb, rules, mission);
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
        "timing: {} replans, {} of them computed at need (the others cached or anticipated)\n",
        r.replans, r.replans_at_need
    );
    if sorted.is_empty() {
        s += "timing: no decisions\n";
    } else {
        s += &format!(
            "timing: {} decisions, failure -> classified and tree ready: p50 {:.1} us, p99 {:.1} us, max {:.1} us\n",
            sorted.len(),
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

/// The fault rates of the `--svg` chart.
pub const SVG_RATES: &[f64] = &[0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3];

/// `asmkb eval MISSION --trials N --fault-rate R --seed S [--no-repair] [--json] [--svg FILE]`.
///
/// Exits 0 when the evaluation ran (whatever the success rate).
#[allow(clippy::too_many_arguments)]
pub fn cmd_eval(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    trials: usize,
    fault_rate: f64,
    seed: u64,
    no_repair: bool,
    json: bool,
    svg: Option<&Path>,
    max_ticks: usize,
    threads: Option<usize>,
) -> Result<(), Failure> {
    check_rate("--fault-rate", fault_rate)?;
    if threads == Some(0) {
        return Err(
            Diagnostic::error("usage", "--threads 0: no worker to run the trials")
                .hint("omit --threads for one per core, or give 1 or more")
                .into(),
        );
    }
    if trials == 0 {
        return Err(
            Diagnostic::error("usage", "--trials 0: nothing to evaluate")
                .hint("e.g. --trials 1000")
                .into(),
        );
    }
    let p = pipeline(kb, rules, mission, &[])?;
    let mut decide = reasoner(&p)?;
    let opts = EvalOptions {
        trials,
        fault_rate,
        seed,
        repairs: !no_repair,
        compare: true,
        progress: true,
        max_ticks,
        threads: threads.unwrap_or_else(eval::default_threads),
    };
    let report = eval::eval(&p, &mut decide, &opts).map_err(Failure::Internal)?;
    if json {
        let _ = super::json_to_stdout(&report.to_json());
    } else {
        out(&report.to_text());
        eprintln!("{} trials per arm in {:.2?}", trials, report.elapsed);
    }
    if let Some(path) = svg {
        let pts = eval::sweep(&p, &mut decide, SVG_RATES, &opts).map_err(Failure::Internal)?;
        let title = format!(
            "{}: success rate against fault rate ({trials} trials per point, seed {seed})",
            report.mission
        );
        write_atomically(path, eval::to_svg(&title, &pts).as_bytes())?;
        if !json {
            eprintln!("wrote {}", path.display());
        }
    }
    Ok(())
}
