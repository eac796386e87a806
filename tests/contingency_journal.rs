//! Crash-safe execution: a journaled run crashed after k primitives (in process), or
//! killed with SIGKILL through the binary, resumes without repeating any finished
//! attachment, and the journal lists each attachment exactly once.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use asmkb::contingency::engine::{
    JournalEntry, JournalOptions, RunOptions, RunReport, read_journal, run_journaled,
};
use asmkb::contingency::faults::Rng;
use asmkb::kb::contingency::Reasoner;
use asmkb::workspace::Pipeline;

mod contingency_support;
use contingency_support::{build, home, root};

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

/// One journaled run of `p` with a fresh reasoner: `resume` replays `path` first;
/// `crash_after` stops dead after that many live primitives.
fn journaled(
    p: &Pipeline,
    opts: &RunOptions,
    path: &Path,
    resume: bool,
    crash_after: Option<usize>,
) -> RunReport {
    let mut r = Reasoner::new(&p.reasoned.kb, &p.reasoned.model).unwrap();
    let j = JournalOptions {
        path,
        resume,
        crash_after,
        step_delay: None,
    };
    run_journaled(p, opts, &mut r, None, &j).expect("journaled run")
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
        let first = journaled(&p, &opts, &path, false, Some(k));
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
        let second = journaled(&p, &opts, &path, true, None);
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
fn an_attachment_undone_and_done_again_is_journaled_again_and_resumes() {
    // out-of-order@a2 on the paper example: a2 is done early (behind the tree's back),
    // undone (reversible) and done again with a1; the journal lists a1 and a2 once
    // each after their completion by the tree, and a resume from any cut after the
    // undo finishes without redoing them
    let p = build("paper-example.yaml");
    let attaching = attaching_actions(&p);
    let opts = RunOptions {
        faults: vec![asmkb::contingency::FaultSpec::parse("out-of-order@a2").unwrap()],
        ..RunOptions::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.journal");
    let run = journaled(&p, &opts, &full, false, None);
    assert!(run.success(), "{}", run.to_text(true));
    let entries = read_journal(&full).unwrap();
    let undone = entries.iter().position(|e| {
        matches!(e, JournalEntry::Primitive { del, .. }
            if del.iter().any(|d| d.name == "attached" && d.args[0] == "a2"))
    });
    let undone = undone.expect("a2 is undone");
    let listed: Vec<String> = journal_attachments(&full);
    assert!(listed.contains(&"a2".to_string()), "a2 redone: {listed:?}");
    check_journal(&full, &attaching, "full run");
    let primitives = entries
        .iter()
        .filter(|e| matches!(e, JournalEntry::Primitive { .. }))
        .count();
    let at_undo = entries[..=undone]
        .iter()
        .filter(|e| matches!(e, JournalEntry::Primitive { .. }))
        .count();
    for k in (at_undo..primitives).step_by(3) {
        let path = dir.path().join(format!("cut-{k}.journal"));
        let first = journaled(&p, &opts, &path, false, Some(k));
        assert_eq!(first.status, "CRASHED", "k={k}");
        let second = journaled(&p, &opts, &path, true, None);
        assert!(second.success(), "k={k}: {}", second.to_text(true));
        assert_eq!(second.attachments_done, ["a0", "a1", "a2"], "k={k}");
        check_journal(&path, &attaching, &format!("k={k}"));
        assert_eq!(
            read_journal(&path).unwrap(),
            entries,
            "k={k}: crash and resume journal the same run"
        );
    }
}

#[test]
fn a_torn_last_line_is_dropped_on_resume() {
    let p = build("paper-example.yaml");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("torn.journal");
    let opts = RunOptions::default();
    let first = journaled(&p, &opts, &path, false, Some(6));
    assert_eq!(first.status, "CRASHED");
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str("{\"primitive\":\"Scr");
    std::fs::write(&path, text).unwrap();
    let second = journaled(&p, &opts, &path, true, None);
    assert!(second.success(), "{}", second.to_text(false));
    let all: BTreeSet<String> = ["a0", "a1", "a2"].iter().map(|s| s.to_string()).collect();
    assert_once(&journal_attachments(&path), &all, "torn");
}

fn journal_lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|t| t.iter().filter(|&&b| b == b'\n').count())
        .unwrap_or(0)
}

/// The action IDs of the primitives whose effects attach (`Screw`, `Press`, ...).
fn attaching_actions(p: &Pipeline) -> BTreeSet<String> {
    p.task_plan
        .primitives
        .iter()
        .filter(|x| x.add().iter().any(|a| a.name == "attached"))
        .map(|x| asmkb::bt::synth::action_id(&x.name))
        .collect()
}

/// Replays a journal (complete or cut by a kill): no attaching primitive runs for an
/// attachment already done, no attachment is listed twice, and the attachment lines
/// agree with the state changes. Returns the attachments done.
fn check_journal(path: &Path, attaching: &BTreeSet<String>, what: &str) -> BTreeSet<String> {
    let entries = read_journal(path).unwrap_or_else(|e| panic!("{what}: {e}"));
    let mut attached = BTreeSet::new();
    let mut listed = BTreeSet::new();
    for (n, e) in entries.iter().enumerate() {
        match e {
            JournalEntry::Primitive {
                id,
                ports,
                add,
                del,
            } => {
                if attaching.contains(id) {
                    let atts = ports
                        .iter()
                        .find(|(k, _)| k == "attachment")
                        .map(|(_, v)| v.as_str())
                        .unwrap_or("");
                    for a in atts.split('+').filter(|a| !a.is_empty()) {
                        assert!(
                            !attached.contains(a),
                            "{what}: entry {}: {id} ran again for {a}, already done",
                            n + 1
                        );
                    }
                }
                for d in del.iter().filter(|d| d.name == "attached") {
                    // undone: its next completion is listed again
                    attached.remove(d.args[0].as_str());
                    listed.remove(d.args[0].as_str());
                }
                for x in add.iter().filter(|x| x.name == "attached") {
                    attached.insert(x.args[0].to_string());
                }
            }
            JournalEntry::Attachment(a) => {
                assert!(
                    listed.insert(a.clone()),
                    "{what}: entry {}: {a} listed twice",
                    n + 1
                );
                assert!(
                    attached.contains(a),
                    "{what}: entry {}: {a} listed but not done",
                    n + 1
                );
            }
        }
    }
    // a kill between a primitive's line and its attachment's leaves at most the last
    // primitive's attachments unlisted; resume lists them
    assert!(
        listed.is_subset(&attached),
        "{what}: listed {listed:?}, done {attached:?}"
    );
    attached
}

/// How a kill point is chosen.
#[derive(Debug, Clone, Copy)]
enum Trigger {
    /// This many ms after the process starts (possibly before it journals anything).
    AfterStart(u64),
    /// This many ms after the process appends its first line.
    AfterFirstLine(u64),
    /// As soon as the journal has this many lines.
    AtLength(usize),
}

#[derive(Default, Debug)]
struct Tally {
    points: usize,
    /// Killed after the process had appended to the journal.
    mid_run: usize,
    /// Killed before it appended anything (loading the KB, replaying the journal).
    before_journaling: usize,
    /// The process finished before the kill point.
    finished: usize,
}

/// How long one whole journaled run of `name` takes here, in ms (at least 50): the
/// window of the time-triggered kills, so that they land mid-run however fast the
/// machine and the pipeline are (a fixed window let most of them land after the end
/// once synthesis got faster).
fn journaled_run_ms(name: &str, dir: &Path) -> usize {
    let path = dir.join(format!("{name}-calibration.journal"));
    let t0 = Instant::now();
    let out = run_command(name, &path).output().expect("calibration run");
    assert!(out.status.success(), "calibration run of {name}");
    (t0.elapsed().as_millis() as usize).max(50)
}

/// `asmkb run` of the example `name` journaled to `path` (resumed from it when it
/// exists: a run killed before it created its journal starts afresh), 2 ms per step.
fn run_command(name: &str, path: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_asmkb"));
    c.arg("run")
        .arg(root().join("examples").join(name))
        .arg("--home")
        .arg(home())
        .arg(if path.exists() {
            "--resume"
        } else {
            "--journal"
        })
        .arg(path)
        .env("ASMKB_STEP_DELAY_MS", "2");
    c
}

/// A chain of kills on one run: start (`--journal`), kill at a random point, resume
/// (`--resume`), kill again, ... `kills` times, then a last resume to the end. Checks
/// the journal after every kill and at the end. Time triggers fall within `run_ms`, how
/// long one whole journaled run takes (see [`journaled_run_ms`]).
fn kill_chain(
    name: &str,
    chain: u64,
    kills: usize,
    (span, run_ms): (usize, usize),
    dir: &Path,
) -> Tally {
    let p = build(name);
    let attaching = attaching_actions(&p);
    let all: BTreeSet<String> = p
        .task_plan
        .goal
        .iter()
        .filter(|a| a.name == "attached")
        .map(|a| a.args[0].to_string())
        .collect();
    let path = dir.join(format!("{name}-{chain}.journal"));
    let mut rng = Rng::new(0x5eed_0000 + chain);
    let mut tally = Tally::default();
    let command = |path: &Path| run_command(name, path);
    for k in 0..kills {
        let what = format!("{name} chain {chain} kill {k}");
        let len0 = journal_lines(&path);
        let trigger = match rng.below(4) {
            0 => Trigger::AfterStart(rng.below(run_ms) as u64),
            1 => Trigger::AfterFirstLine(rng.below(run_ms / 4 + 1) as u64),
            _ => Trigger::AtLength(len0 + 1 + rng.below(span)),
        };
        let mut child = command(&path)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn");
        let t0 = Instant::now();
        let waited = |child: &mut std::process::Child, done: &dyn Fn() -> bool| {
            while !done() && t0.elapsed() < Duration::from_secs(30) {
                if child.try_wait().unwrap().is_some() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        };
        match trigger {
            Trigger::AfterStart(ms) => {
                waited(&mut child, &|| t0.elapsed() >= Duration::from_millis(ms))
            }
            Trigger::AfterFirstLine(ms) => {
                waited(&mut child, &|| journal_lines(&path) > len0);
                let t1 = Instant::now();
                waited(&mut child, &|| t1.elapsed() >= Duration::from_millis(ms));
            }
            Trigger::AtLength(n) => waited(&mut child, &|| journal_lines(&path) >= n),
        }
        let _ = child.kill(); // SIGKILL on unix
        let status = child.wait().unwrap();
        tally.points += 1;
        if status.success() {
            tally.finished += 1;
        } else if journal_lines(&path) > len0 {
            tally.mid_run += 1;
        } else {
            tally.before_journaling += 1;
        }
        if path.exists() {
            check_journal(&path, &attaching, &format!("{what} ({trigger:?})"));
        }
    }
    let before = if path.exists() {
        journal_attachments(&path)
    } else {
        Vec::new()
    };
    let out = command(&path).arg("--json").output().expect("resume");
    let what = format!("{name} chain {chain}: last resume");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("{what}: {e}: {}", String::from_utf8_lossy(&out.stderr)));
    assert!(out.status.success(), "{what}: {v}");
    assert_eq!(v["status"], "SUCCESS", "{what}");
    assert_eq!(v["goal_reached"], true, "{what}");
    let done: BTreeSet<String> = v["attachments_done"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_str().unwrap().to_string())
        .collect();
    assert_eq!(done, all, "{what}");
    for a in v["attachments_live"].as_array().unwrap() {
        assert!(
            !before.iter().any(|b| b == a.as_str().unwrap()),
            "{what}: {a} done twice"
        );
    }
    let attached = check_journal(&path, &attaching, &what);
    assert_eq!(attached, all, "{what}: the journal's final state");
    assert_once(&journal_attachments(&path), &all, &what);
    tally
}

/// 100 SIGKILLs at random points (deterministic seeds), each followed by a resume
/// through the binary: 90 on the paper example (18 chains of 5 kills; its run journals
/// ~56 lines) and 10 on the WRS belt drive (2 chains of 5; ~590 lines, ten times
/// longer, hence fewer). Chains run on four threads: the runs mostly wait on the
/// journal's fsyncs.
#[test]
fn sigkill_at_a_hundred_points_then_resume_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let start = Instant::now();
    let mut jobs: Vec<(&str, u64, usize)> =
        (0..18).map(|c| ("paper-example.yaml", c, 12)).collect();
    jobs.extend((0..2).map(|c| ("wrs2020-belt-drive.yaml", 100 + c, 150)));
    let jobs = std::sync::Mutex::new(jobs);
    let paper_ms = journaled_run_ms("paper-example.yaml", dir.path());
    let wrs_ms = journaled_run_ms("wrs2020-belt-drive.yaml", dir.path());
    let tallies = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for _ in 0..4 {
            s.spawn(|| {
                loop {
                    let Some((name, chain, span)) = jobs.lock().unwrap().pop() else {
                        break;
                    };
                    let run_ms = if name.starts_with("paper") {
                        paper_ms
                    } else {
                        wrs_ms
                    };
                    let t = kill_chain(name, chain, 5, (span, run_ms), dir.path());
                    tallies.lock().unwrap().push(t);
                }
            });
        }
    });
    let tallies = tallies.into_inner().unwrap();
    let sum = |f: fn(&Tally) -> usize| tallies.iter().map(f).sum::<usize>();
    let (points, mid, early, finished) = (
        sum(|t| t.points),
        sum(|t| t.mid_run),
        sum(|t| t.before_journaling),
        sum(|t| t.finished),
    );
    eprintln!(
        "{points} kill points in {:.1?}: {mid} mid-run, {early} before journaling, {finished} after the run finished",
        start.elapsed()
    );
    assert_eq!(points, 100);
    // Where a kill lands depends on the machine's load (the points are spread over the
    // run's time measured once, before); every kill is checked above whatever it hit, and
    // this only guards that the test exercises mid-run kills at all: a loaded machine
    // landed 33-59 of 100 mid-run where a quiet one lands most.
    assert!(
        mid >= 10,
        "too few kills landed mid-run ({mid}/100, {early} early, {finished} finished)"
    );
}

/// `fsio::write_file` (behind the CLI's `write_atomically`) replaces a file whole or not at all: when the temporary file
/// cannot be made, or the rename fails, the old file (or folder) is left as it was and
/// no temporary file is left behind.
#[test]
fn a_failed_write_keeps_the_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("tree.xml");
    std::fs::write(&out, "old tree").unwrap();
    asmkb::fsio::write_file(&out, b"new tree").expect("write");
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "new tree");
    // the temporary file's name is taken by a folder: creating it fails
    let tmp = dir
        .path()
        .join(format!(".tree.xml.tmp-{}", std::process::id()));
    std::fs::create_dir(&tmp).unwrap();
    std::fs::write(tmp.join("x"), "x").unwrap();
    assert!(asmkb::fsio::write_file(&out, b"newer tree").is_err());
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "new tree");
    std::fs::remove_dir_all(&tmp).unwrap();
    // the target is a non-empty folder: the rename fails, the temporary file is removed
    let folder = dir.path().join("report.json");
    std::fs::create_dir(&folder).unwrap();
    std::fs::write(folder.join("keep"), "keep").unwrap();
    assert!(asmkb::fsio::write_file(&folder, b"{}").is_err());
    assert_eq!(
        std::fs::read_to_string(folder.join("keep")).unwrap(),
        "keep"
    );
    // a folder that does not exist
    assert!(asmkb::fsio::write_file(&dir.path().join("no/such/dir/f"), b"x").is_err());
    let left: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    let mut left = left;
    left.sort();
    assert_eq!(left, ["report.json", "tree.xml"], "no temporary file left");
}

/// `asmkb generate -o FILE` killed at random moments: FILE is the old mission or the
/// whole new one, never a part of it.
#[test]
fn a_killed_write_never_leaves_half_a_file() {
    let bin = env!("CARGO_BIN_EXE_asmkb");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.yaml");
    let old = "name: old\nparts:\n  a: screw0\n";
    let spec = asmkb::generate::GenSpec {
        parts: 60_000,
        seed: 9,
        shape: asmkb::generate::Shape::Layered,
        fasteners: 2,
    };
    let new = asmkb::generate::generate(&spec);
    let command = || {
        let mut c = Command::new(bin);
        c.args(["generate", "--parts", "60000", "--seed", "9"])
            .args(["--shape", "layered", "--fasteners", "2", "-o"])
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        c
    };
    // how long a whole run takes here, to spread the kills over it
    let t0 = Instant::now();
    assert!(command().status().unwrap().success());
    let whole = t0.elapsed().as_millis().max(1) as usize;
    assert!(std::fs::read_to_string(&out).unwrap() == new);
    let mut rng = Rng::new(77);
    let (mut olds, mut news) = (0, 0);
    for _ in 0..12 {
        std::fs::write(&out, old).unwrap();
        let mut child = command().spawn().expect("spawn");
        std::thread::sleep(Duration::from_millis(rng.below(whole * 3 / 2) as u64));
        let _ = child.kill();
        let _ = child.wait();
        let got = std::fs::read_to_string(&out).unwrap();
        if got == old {
            olds += 1;
        } else {
            assert!(
                got == new,
                "a half-written file ({} bytes of {})",
                got.len(),
                new.len()
            );
            news += 1;
        }
    }
    eprintln!("{olds} kills kept the old file, {news} found the new one whole");
}

#[test]
fn a_resume_at_a_robot_s_pace_does_not_wait_for_the_replayed_attachments() {
    // the replay redoes work finished before the crash: nothing to wait for, so the
    // resumed run ends as the uninterrupted one and its report is the same with the
    // worker paced or not
    let p = build("wrs2020-belt-drive.yaml");
    let dir = std::env::temp_dir().join(format!("asmkb-paced-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("run.jsonl");
    let opts = RunOptions {
        faults: vec![asmkb::contingency::FaultSpec::parse("grasp-failed:9").unwrap()],
        ..RunOptions::default()
    };
    let full = journaled(&p, &opts, &path, false, None);
    assert!(full.success(), "{:?}", full.stop_reason);
    let crashed = journaled(&p, &opts, &path, false, Some(300));
    assert_eq!(crashed.status, "CRASHED");
    let paced = RunOptions {
        anticipate: true,
        worker_keeps_up: true,
        ..opts.clone()
    };
    let again = journaled(&p, &paced, &path, true, None);
    assert_eq!(again.status, full.status);
    assert_eq!(again.attachments_done, full.attachments_done);
    assert!(again.replayed > 0, "the journal was replayed");
    let _ = std::fs::remove_dir_all(&dir);
}
