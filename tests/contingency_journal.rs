//! Crash-safe execution: a journaled run crashed after k primitives (in process), or
//! killed with SIGKILL through the binary, resumes without repeating any finished
//! attachment, and the journal lists each attachment exactly once.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use asmkb::cli::{KbArgs, Pipeline, RuleArgs, pipeline};
use asmkb::contingency::engine::{
    JournalEntry, JournalOptions, RunOptions, read_journal, run_journaled,
};
use asmkb::contingency::faults::Rng;
use asmkb::kb::contingency::Reasoner;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn home() -> PathBuf {
    std::env::var_os("ASMKB_HOME")
        .map(PathBuf::from)
        .unwrap_or_else(root)
}

fn build(name: &str) -> Pipeline {
    let kb = KbArgs {
        home: Some(home()),
        kb: Vec::new(),
        no_kb: false,
        max_file_size: asmkb::kb::DEFAULT_MAX_FILE_SIZE,
    };
    pipeline(
        &kb,
        &RuleArgs::default(),
        &root().join("examples").join(name),
        &[],
    )
    .expect("pipeline")
}

fn journal_attachments(path: &Path) -> Vec<String> {
    read_journal(path)
        .expect("journal")
        .into_iter()
        .filter_map(|e| match e {
            JournalEntry::Attachment(a) => Some(a),
            _ => None,
        })
        .collect()
}

fn assert_once(list: &[String], all: &BTreeSet<String>, what: &str) {
    let set: BTreeSet<String> = list.iter().cloned().collect();
    assert_eq!(
        set.len(),
        list.len(),
        "{what}: an attachment is listed twice: {list:?}"
    );
    assert_eq!(&set, all, "{what}: journal attachments {list:?}");
}

#[test]
fn crash_after_k_primitives_then_resume() {
    let p = build("paper-example.yaml");
    let all: BTreeSet<String> = ["a0", "a1", "a2"].iter().map(|s| s.to_string()).collect();
    let dir = tempfile::tempdir().unwrap();
    // one fault on the way, so the journal also covers a repaired contingency
    let opts = RunOptions {
        faults: vec![asmkb::contingency::FaultSpec::parse("grasp-failed@pB").unwrap()],
        ..RunOptions::default()
    };
    let mut finished_without_crash = false;
    for k in [1usize, 2, 3, 5, 8, 13, 21, 34, 1000] {
        let path = dir.path().join(format!("run-{k}.journal"));
        let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
        let j = JournalOptions {
            path: &path,
            resume: false,
            crash_after: Some(k),
            step_delay: None,
        };
        let first = run_journaled(&p, &opts, &mut r, None, &j).expect("run");
        if first.status != "CRASHED" {
            assert!(first.success(), "k={k}: {}", first.to_text(true));
            assert_once(
                &journal_attachments(&path),
                &all,
                &format!("k={k} no crash"),
            );
            finished_without_crash = true;
            continue;
        }
        assert_eq!(first.journaled, read_journal(&path).unwrap().len(), "k={k}");
        let before: Vec<String> = journal_attachments(&path);
        assert_eq!(
            before, first.attachments_live,
            "k={k}: journal = attachments done before the crash"
        );
        let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
        let j = JournalOptions {
            path: &path,
            resume: true,
            crash_after: None,
            step_delay: None,
        };
        let second = run_journaled(&p, &opts, &mut r, None, &j).expect("resume");
        assert!(second.success(), "k={k}: {}", second.to_text(true));
        assert_eq!(second.attachments_done, ["a0", "a1", "a2"], "k={k}");
        assert!(second.replayed > 0, "k={k}: the journal was replayed");
        for a in &second.attachments_live {
            assert!(
                !before.contains(a),
                "k={k}: {a} done twice (before the crash and after)"
            );
        }
        assert_once(&journal_attachments(&path), &all, &format!("k={k}"));
    }
    assert!(
        finished_without_crash,
        "the largest k should exceed the run"
    );
}

#[test]
fn a_torn_last_line_is_dropped_on_resume() {
    let p = build("paper-example.yaml");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("torn.journal");
    let opts = RunOptions::default();
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
    let j = JournalOptions {
        path: &path,
        resume: false,
        crash_after: Some(6),
        step_delay: None,
    };
    let first = run_journaled(&p, &opts, &mut r, None, &j).unwrap();
    assert_eq!(first.status, "CRASHED");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("{\"primitive\":\"Scr");
    std::fs::write(&path, text).unwrap();
    let j = JournalOptions {
        path: &path,
        resume: true,
        crash_after: None,
        step_delay: None,
    };
    let second = run_journaled(&p, &opts, &mut r, None, &j).unwrap();
    assert!(second.success(), "{}", second.to_text(false));
    let all: BTreeSet<String> = ["a0", "a1", "a2"].iter().map(|s| s.to_string()).collect();
    assert_once(&journal_attachments(&path), &all, "torn");
}

fn journal_lines(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

#[test]
fn sigkill_at_ten_points_then_resume_through_the_binary() {
    let bin = env!("CARGO_BIN_EXE_asmkb");
    let dir = tempfile::tempdir().unwrap();
    let mission = root().join("examples").join("paper-example.yaml");
    let all: BTreeSet<String> = ["a0", "a1", "a2"].iter().map(|s| s.to_string()).collect();
    let mut rng = Rng::new(2024);
    let deadline = Instant::now() + Duration::from_secs(120);
    let mut killed_mid_run = 0;
    for point in 0..10 {
        assert!(Instant::now() < deadline, "the kill test took too long");
        let path = dir.path().join(format!("kill-{point}.journal"));
        let mut child = Command::new(bin)
            .arg("run")
            .arg(&mission)
            .arg("--home")
            .arg(home())
            .arg("--journal")
            .arg(&path)
            .env("ASMKB_STEP_DELAY_MS", "15")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn");
        // wait until the run has started journaling, then a random few ms more
        let t0 = Instant::now();
        while journal_lines(&path) == 0 && t0.elapsed() < Duration::from_secs(30) {
            if child.try_wait().unwrap().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        std::thread::sleep(Duration::from_millis(rng.below(400) as u64));
        let _ = child.kill(); // SIGKILL on unix
        let status = child.wait().unwrap();
        if !status.success() {
            killed_mid_run += 1;
        }
        let before = journal_attachments(&path);
        let out = Command::new(bin)
            .arg("run")
            .arg(&mission)
            .arg("--home")
            .arg(home())
            .arg("--resume")
            .arg(&path)
            .arg("--json")
            .output()
            .expect("resume");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
            panic!(
                "point {point}: {e}: {}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
        assert!(out.status.success(), "point {point}: {v}");
        assert_eq!(v["status"], "SUCCESS", "point {point}");
        assert_eq!(v["goal_reached"], true);
        assert_eq!(v["attachments_done"], serde_json::json!(["a0", "a1", "a2"]));
        for a in v["attachments_live"].as_array().unwrap() {
            assert!(
                !before.iter().any(|b| b == a.as_str().unwrap()),
                "point {point}: {a} done twice"
            );
        }
        assert_once(&journal_attachments(&path), &all, &format!("point {point}"));
    }
    assert!(
        killed_mid_run >= 5,
        "most kills should land mid-run ({killed_mid_run}/10)"
    );
}
