//! Shared helpers of the contingency tests.
#![allow(dead_code)]

use std::path::PathBuf;

use asmkb::contingency::FaultSpec;
use asmkb::contingency::engine::{RunOptions, RunReport, run_with_faults};
use asmkb::contingency::setup::retyper;
use asmkb::kb::contingency::Reasoner;
use asmkb::workspace::{MissionSource, Pipeline, Workspace};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The KB home: `ASMKB_HOME` if set, else the source tree.
pub fn home() -> PathBuf {
    std::env::var_os("ASMKB_HOME")
        .map(PathBuf::from)
        .unwrap_or_else(root)
}

/// The shipped knowledge (under [`home`]) with the default limits.
pub fn workspace() -> Workspace {
    Workspace::shipped(home())
}

pub fn mission(name: &str) -> PathBuf {
    root().join("examples").join(name)
}

pub fn build(name: &str) -> Pipeline {
    workspace()
        .pipeline(MissionSource::File(&mission(name)), &[])
        .expect("pipeline")
}

pub fn reasoner(p: &Pipeline) -> Reasoner {
    Reasoner::new(&p.reasoned.kb, &p.reasoned.model).expect("reasoner")
}

pub fn run(p: &Pipeline, name: &str, faults: &[&str]) -> RunReport {
    let specs: Vec<FaultSpec> = faults
        .iter()
        .map(|f| FaultSpec::parse(f).expect("spec"))
        .collect();
    let opts = RunOptions {
        faults: specs,
        ..RunOptions::default()
    };
    run_opts(p, name, &opts)
}

/// Runs `name`'s pipeline `p` with `opts` (and a retype for `part-substituted`).
pub fn run_opts(p: &Pipeline, name: &str, opts: &RunOptions) -> RunReport {
    let opts = opts.clone();
    let mut r = reasoner(p);
    let path: PathBuf = mission(name);
    let rt = retyper(&workspace(), &path);
    run_with_faults(p, &opts, &mut r, Some(rt)).expect("run")
}

/// The attachments of `p`'s plan's first `k` steps, in plan order.
pub fn done_after(p: &Pipeline, k: usize) -> Vec<String> {
    p.mission_plan.attachments_of_first(k)
}

/// An engine with repairs over `name`'s pipeline `p`, able to re-type parts.
pub fn engine_with_retype<'p>(
    p: &'p Pipeline,
    name: &str,
) -> asmkb::contingency::engine::Engine<'p> {
    let mut e = asmkb::contingency::engine::Engine::new(p, true).expect("engine");
    e.retype = Some(retyper(&workspace(), &mission(name)));
    e
}
