//! Monte Carlo evaluation of the contingency engine on the WRS 2020 belt drive, and
//! the `run --inject` / `eval` command lines.

use std::process::Command;

use asmkb::contingency::eval::{CurvePoint, EvalOptions, eval, to_svg};
use asmkb::kb::contingency::Reasoner;

mod contingency_support;
use contingency_support::{build, home, root};

fn asmkb(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(root())
        .output()
        .expect("run asmkb")
}

#[test]
fn repairs_lift_wrs_success_to_99_percent_at_a_10_percent_fault_rate() {
    let p = build("wrs2020-belt-drive.yaml");
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).expect("reasoner");
    let opts = EvalOptions {
        trials: 200,
        fault_rate: 0.1,
        seed: 7,
        ..EvalOptions::default()
    };
    let rep = eval(&p, &mut r, &opts).expect("eval");
    let without = rep.no_repair.as_ref().expect("side by side");
    eprintln!("{}", rep.to_text());
    assert_eq!(rep.main.trials, 200);
    assert!(
        rep.main.success_rate >= 0.99,
        "with repairs: {}",
        rep.to_text()
    );
    assert!(
        rep.main.success_rate - without.success_rate >= 0.30,
        "repairs should add at least 30 points: {}",
        rep.to_text()
    );
    assert!((0.0..=1.0).contains(&without.success_rate));
    // every failed trial without repairs is classified
    let failed: usize = without.fatal_failures.values().sum();
    assert_eq!(failed, without.trials - without.successes);
    assert!(rep.main.repairs_per_run > 0.0);

    // same seed, same report; and the same whatever the number of worker threads
    let again = eval(&p, &mut r, &opts).expect("eval");
    assert_eq!(rep.to_json(), again.to_json());
    for threads in [1, 3] {
        let split = eval(
            &p,
            &mut r,
            &EvalOptions {
                threads,
                ..opts.clone()
            },
        )
        .expect("eval");
        assert_eq!(rep.to_json(), split.to_json(), "{threads} threads");
    }
    // another seed, another sample
    let other = eval(
        &p,
        &mut r,
        &EvalOptions {
            seed: 8,
            trials: 20,
            ..opts.clone()
        },
    )
    .expect("eval");
    assert_eq!(other.main.trials, 20);
}

#[test]
fn svg_chart_is_well_formed() {
    let pts = [
        CurvePoint {
            fault_rate: 0.0,
            with_repairs: 1.0,
            without_repairs: 1.0,
        },
        CurvePoint {
            fault_rate: 0.1,
            with_repairs: 1.0,
            without_repairs: 0.2,
        },
        CurvePoint {
            fault_rate: 0.3,
            with_repairs: 0.9,
            without_repairs: 0.0,
        },
    ];
    let s = to_svg("t <&>", &pts);
    assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
    assert_eq!(s.matches("<polyline").count(), 2);
    assert!(s.contains("t &lt;&amp;&gt;"));
}

#[test]
fn eval_cli_json_shape() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("curve.svg");
    let out = asmkb(&[
        "eval",
        "examples/paper-example.yaml",
        "--trials",
        "20",
        "--fault-rate",
        "0.1",
        "--seed",
        "3",
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["trials"], 20);
    let rate = v["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    assert!(v["fatal_failures"].is_object());
    assert!(v["repairs_per_run"].is_number());
    assert_eq!(v["no_repair"]["trials"], 20);
    assert!(v["no_repair"]["success_rate"].as_f64().unwrap() <= rate);
    assert!(v["no_repair"]["fatal_failures"].is_object());
    let picture = std::fs::read_to_string(&svg).expect("svg written");
    assert!(picture.contains("<polyline"));

    let out = asmkb(&[
        "eval",
        "examples/paper-example.yaml",
        "--trials",
        "5",
        "--no-repair",
        "--json",
    ]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["repairs"], false);
    assert!(v["no_repair"].is_null());
}

#[test]
fn run_inject_not_detected_json() {
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "not-detected@pC",
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["status"], "SUCCESS");
    let c = &v["contingencies"][0];
    assert_eq!(c["name"], "not-detected");
    assert!(c["node"].as_str().unwrap().ends_with("DetectObject"));
    assert_eq!(c["level"], "skill");
    assert_eq!(c["order"], "first");
    assert_eq!(c["axis"], "grounding");
    assert_eq!(c["repair"], "moveCameraAndRetry");
    assert_eq!(c["outcome"], "recovered");
    assert!(
        c["proof"].is_object() && !c["proof"]["class"].is_null() && !c["proof"]["repair"].is_null()
    );
}

#[test]
fn run_jammed_stops_safely_with_exit_1_and_the_report() {
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "jammed",
        "--explain",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("STOPPED") && text.contains("compliance"),
        "{text}"
    );
}

#[test]
fn bad_inject_is_a_bad_fault_diagnostic() {
    let out = asmkb(&[
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "not-detcted@pC",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad-fault") && err.contains("did you mean `not-detected`"),
        "{err}"
    );
}

#[test]
fn run_with_anticipate_prints_the_same_report() {
    let args = [
        "run",
        "examples/paper-example.yaml",
        "--inject",
        "grasp-failed@pB:12",
        "--json",
    ];
    let plain = asmkb(&args);
    let mut with: Vec<&str> = args.to_vec();
    with.push("--anticipate");
    let ahead = asmkb(&with);
    assert!(
        plain.status.success() && ahead.status.success(),
        "{}",
        String::from_utf8_lossy(&ahead.stderr)
    );
    assert_eq!(
        String::from_utf8_lossy(&plain.stdout),
        String::from_utf8_lossy(&ahead.stdout)
    );
    let v: serde_json::Value = serde_json::from_slice(&ahead.stdout).expect("json");
    assert_eq!(v["contingencies"][1]["repair"], "taskReplan");
    // a given tree has no replans to anticipate
    let out = asmkb(&[
        "run",
        "--mission",
        "examples/paper-example.yaml",
        "--tree",
        "examples/paper-example.yaml",
        "--anticipate",
    ]);
    assert_eq!(out.status.code(), Some(2), "a usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--anticipate"));
}

#[test]
fn run_with_timing_reports_each_decision_on_stderr_and_keeps_the_report() {
    let args = [
        "run",
        "examples/wrs2020-belt-drive.yaml",
        "--inject",
        "grasp-failed:9",
        "--json",
    ];
    let plain = asmkb(&args);
    let mut with: Vec<&str> = args.to_vec();
    with.push("--timing");
    let timed = asmkb(&with);
    assert!(
        timed.status.success(),
        "{}",
        String::from_utf8_lossy(&timed.stderr)
    );
    assert_eq!(plain.stdout, timed.stdout, "stdout is the report alone");
    let v: serde_json::Value = serde_json::from_slice(&timed.stdout).expect("json");
    // one decision per firing observed (a contingency's entry counts its observations)
    let decisions: u64 = v["contingencies"]
        .as_array()
        .expect("contingencies")
        .iter()
        .map(|c| c["observations"].as_u64().expect("observations"))
        .sum();
    assert!(decisions > 2, "{decisions}");
    let err = String::from_utf8_lossy(&timed.stderr);
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("timing: decision "))
        .collect();
    assert_eq!(
        lines.len() as u64,
        decisions,
        "one line per decision:\n{err}"
    );
    assert!(
        err.contains(&format!(
            "timing: {decisions} decisions, failure -> classified and tree ready: p50 "
        )),
        "{err}"
    );
    // waiting for a worker that is not asked for is a usage error, naming the flag
    let out = asmkb(&["run", "examples/paper-example.yaml", "--wait-for-worker"]);
    assert_eq!(out.status.code(), Some(2), "a usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--anticipate"));
    // without faults there is nothing to time, and the run still succeeds
    let out = asmkb(&["run", "examples/paper-example.yaml", "--timing"]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("timing: no decisions"));
}

#[test]
fn a_substitution_by_an_unknown_type_stops_with_a_one_line_reason_at_the_mission() {
    let out = asmkb(&[
        "run",
        "examples/wrs2020-belt-drive.yaml",
        "--inject",
        "part-substituted@screw_m1:nosuchtype",
        "--json",
    ]);
    assert_eq!(out.status.code(), Some(1), "a stopped run");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v["status"], "STOPPED");
    let why = v["stop_reason"].as_str().expect("a reason");
    assert!(!why.contains('\n'), "one line: {why}");
    assert!(why.contains("unknown part type `nosuchtype`"), "{why}");
    // the location is the user's mission file, the line of the part's declaration
    assert!(
        why.contains("examples/wrs2020-belt-drive.yaml:42:"),
        "{why}"
    );
    assert!(why.contains("hint: known part types"), "{why}");
}
