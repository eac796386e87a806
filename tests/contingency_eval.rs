//! Monte Carlo evaluation of the contingency engine on the WRS 2020 belt drive, and
//! the `run --inject` / `eval` command lines.

use std::process::Command;

use asmkb::contingency::eval::{Arm, CurvePoint, EvalOptions, eval, to_svg, wilson};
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
fn three_arms_on_the_same_draws_differ_for_real_reasons_and_do_not_depend_on_threads() {
    let p = build("paper-example.yaml");
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).expect("reasoner");
    let opts = EvalOptions {
        trials: 60,
        fault_rate: 0.05,
        seed: 7,
        threads: 2,
        ..EvalOptions::default()
    };
    let rep = eval(&p, &mut r, &opts).expect("eval");
    eprintln!("{}", rep.to_text());
    let none = rep.arm(Arm::None).expect("none");
    let retry = rep.arm(Arm::Retry).expect("retry");
    let repairs = rep.arm(Arm::Repairs).expect("repairs");
    for a in [none, retry, repairs] {
        assert_eq!(a.trials, 60);
        assert_eq!(a.successes + a.safe_stops + a.fatal_failures, a.trials);
        assert_eq!(
            a.world_violations,
            0,
            "{}: the world stays physical",
            a.arm.name()
        );
        let (lo, hi) = a.ci95();
        assert!(lo <= a.success_rate() && a.success_rate() <= hi);
    }
    // the first fault ends `none`; a generic retry recovers the one-shot faults; the
    // repairs also clear the causes that stay (an occlusion until the camera moves, a
    // driver down until it is reset), which re-ticking never does
    assert!(
        retry.success_rate() > none.success_rate(),
        "{}",
        rep.to_text()
    );
    assert!(
        repairs.success_rate() > retry.success_rate(),
        "{}",
        rep.to_text()
    );
    let kind = |a: &asmkb::contingency::eval::ArmStats, k: &str| {
        a.by_kind
            .get(k)
            .map(|x| (x.recovered, x.injected))
            .unwrap_or((0, 0))
    };
    let (rec, inj) = kind(retry, "not-detected");
    assert!(
        inj == 0 || rec < inj,
        "a retry does not move the camera: {rec}/{inj}"
    );
    let (rec, inj) = kind(repairs, "not-detected");
    assert!(inj > 0 && rec > 0, "{rec}/{inj}");
    // the ladder ended contingencies on more than one rung
    let rungs: [usize; 4] = repairs.by_kind.values().fold([0; 4], |mut acc, k| {
        for (a, b) in acc.iter_mut().zip(k.by_rung) {
            *a += b;
        }
        acc
    });
    assert!(rungs[0] > 0, "{rungs:?}");
    // the mix covers the KB's kinds
    assert!(repairs.by_kind.len() >= 6, "{:?}", repairs.by_kind.keys());
    // on the WRS belt drive (about 600 actions) at 10% the repairs do not reach 100%:
    // higher-order kinds stop safely, some ladders run out
    let wrs = build("wrs2020-belt-drive.yaml");
    let mut rw = Reasoner::new(&wrs.reasoned.kb, &wrs.reasoned.model).expect("reasoner");
    let big = eval(
        &wrs,
        &mut rw,
        &EvalOptions {
            trials: 30,
            fault_rate: 0.1,
            arms: vec![Arm::Repairs],
            ..opts.clone()
        },
    )
    .expect("eval");
    let a = big.arm(Arm::Repairs).expect("repairs");
    assert!(
        a.successes < a.trials && a.safe_stops > 0,
        "{}",
        big.to_text()
    );
    assert_eq!(a.world_violations, 0, "{}", big.to_text());

    // same seed, same report; the same whatever the number of worker threads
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
}

#[test]
fn wilson_interval() {
    let (lo, hi) = wilson(50, 100);
    assert!(
        (lo - 0.4038).abs() < 1e-3 && (hi - 0.5962).abs() < 1e-3,
        "{lo} {hi}"
    );
    let (lo, hi) = wilson(0, 10);
    assert_eq!(lo, 0.0);
    assert!((hi - 0.2775).abs() < 1e-3, "{hi}");
    let (lo, hi) = wilson(10, 10);
    assert!(
        (lo - 0.7225).abs() < 1e-3 && (hi - 1.0).abs() < 1e-9,
        "{lo} {hi}"
    );
}

#[test]
fn svg_chart_is_well_formed() {
    let pt = |fault_rate: f64, v: [f64; 3]| CurvePoint {
        fault_rate,
        arms: Arm::ALL
            .iter()
            .zip(v)
            .map(|(a, x)| (*a, x, (x - 0.05, x + 0.05)))
            .collect(),
    };
    let pts = [
        pt(0.01, [0.9, 1.0, 1.0]),
        pt(0.1, [0.2, 0.6, 0.9]),
        pt(0.3, [0.0, 0.1, 0.5]),
    ];
    let s = to_svg("t <&>", &pts);
    assert!(s.starts_with("<svg") && s.trim_end().ends_with("</svg>"));
    assert_eq!(s.matches("<polyline").count(), 3);
    assert!(s.contains("t &lt;&amp;&gt;"));
    for a in ["none", "retry", "repairs"] {
        assert!(s.contains(&format!(">{a}</text>")), "{a}");
    }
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
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "no progress bar when stderr is no terminal"
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(keys, ["arms", "fault_rate", "mission", "seed", "trials"]);
    assert_eq!(v["trials"], 20);
    for arm in ["none", "retry", "repairs"] {
        let a = &v["arms"][arm];
        let keys: Vec<&str> = a.as_object().unwrap().keys().map(String::as_str).collect();
        assert_eq!(
            keys,
            [
                "actions_mean",
                "by_kind",
                "ci95",
                "fatal_failures",
                "safe_stops",
                "success_rate",
                "successes",
                "world_violations"
            ],
            "{arm}"
        );
        let rate = a["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate));
        assert!(a["ci95"][0].as_f64().unwrap() <= rate && rate <= a["ci95"][1].as_f64().unwrap());
        for (_, k) in a["by_kind"].as_object().unwrap() {
            for r in ["1", "2", "3", "4"] {
                assert!(k["by_rung"][r].is_u64());
            }
            assert!(k["injected"].is_u64() && k["recovered"].is_u64() && k["safe_stops"].is_u64());
        }
    }
    // a sweep with a chart; one arm; a mix override
    let out = asmkb(&[
        "eval",
        "examples/paper-example.yaml",
        "--trials",
        "5",
        "--sweep",
        "0.05,0.2",
        "--arms",
        "none,repairs",
        "--mix",
        "jammed=0",
        "--svg",
        svg.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert_eq!(v.as_array().unwrap().len(), 2);
    assert!(v[0]["arms"]["retry"].is_null());
    assert!(v[1]["arms"]["repairs"]["by_kind"]["jammed"].is_null());
    let picture = std::fs::read_to_string(&svg).expect("svg written");
    assert_eq!(picture.matches("<polyline").count(), 2);
    // the old flag is gone, bad values are usage errors
    let out = asmkb(&["eval", "examples/paper-example.yaml", "--no-repair"]);
    assert_eq!(out.status.code(), Some(2));
    let out = asmkb(&["eval", "examples/paper-example.yaml", "--arms", "nope"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown arm `nope`"));
    let out = asmkb(&["eval", "examples/paper-example.yaml", "--mix", "jamed=1"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("did you mean `jammed`"));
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
