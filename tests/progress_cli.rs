//! The progress bar of `generate` and `bench`: never on a stderr that is not a
//! terminal, never with `--quiet`, and on a terminal once the work has lasted about a
//! second (checked in a tmux pane where tmux is installed).

use std::process::Command;
use std::time::Duration;

mod common;
use common::{asmkb, asmkb_bare};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn generate_writes_nothing_to_a_piped_stderr_with_or_without_quiet() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("g.yaml");
    let path = out.to_str().expect("utf-8");
    for quiet in [false, true] {
        let mut args = vec!["generate", "--parts", "200000", "-o", path];
        if quiet {
            args.push("--quiet");
        }
        let o = asmkb_bare(&args);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        assert_eq!(stderr(&o), "", "quiet: {quiet}");
        assert!(out.metadata().expect("written").len() > 1_000_000);
    }
    let o = asmkb_bare(&["generate", "--parts", "10", "-q"]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("parts:"));
    assert_eq!(stderr(&o), "");
}

#[test]
fn bench_on_a_piped_stderr_logs_lines_and_no_bar_and_quiet_silences_it() {
    let o = asmkb(&["bench", "--sizes", "20,40", "--reps", "2"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    // in rounds: every size once, then every size again
    assert_eq!(
        err.lines().collect::<Vec<_>>(),
        [
            "round 1/2: measuring 20 parts ...",
            "round 1/2: measuring 40 parts ...",
            "round 2/2: measuring 20 parts ...",
            "round 2/2: measuring 40 parts ...",
        ],
        "{err}"
    );
    let o = asmkb(&["bench", "--sizes", "20,40", "--reps", "1", "--quiet"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(stderr(&o), "");
    assert!(String::from_utf8_lossy(&o.stdout).contains("parts"));
}

/// Runs `cmd` in a new tmux pane and captures its screen every 100 ms for `wait`:
/// the screens with the time since the call, or `None` without tmux.
fn screens(name: &str, cmd: &str, wait: Duration) -> Option<Vec<(Duration, String)>> {
    let t0 = std::time::Instant::now();
    let tmux = |args: &[&str]| Command::new("tmux").args(args).output().ok();
    let started = tmux(&[
        "new-session",
        "-d",
        "-s",
        name,
        "-x",
        "160",
        "-y",
        "12",
        cmd,
    ])?;
    if !started.status.success() {
        return None;
    }
    let mut out = Vec::new();
    while t0.elapsed() < wait {
        std::thread::sleep(Duration::from_millis(100));
        if let Some(o) = tmux(&["capture-pane", "-t", name, "-p"]) {
            out.push((
                t0.elapsed(),
                String::from_utf8_lossy(&o.stdout).into_owned(),
            ));
        }
    }
    let _ = tmux(&["kill-session", "-t", name]);
    Some(out)
}

#[test]
fn on_a_terminal_the_bar_appears_after_about_a_second_unless_quiet() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bin = env!("CARGO_BIN_EXE_asmkb");
    let out = dir.path().join("g.yaml");
    // a 1,000,000-part mission takes seconds; the pane stays open after it (sleep)
    let run = |quiet: &str| {
        format!(
            "{bin} generate --parts 1000000 -o {} {quiet}; sleep 30",
            out.display()
        )
    };
    let pid = std::process::id();
    let Some(seen) = screens(
        &format!("asmkb-progress-{pid}"),
        &run(""),
        Duration::from_millis(4000),
    ) else {
        eprintln!("no tmux here: the terminal case is not checked");
        return;
    };
    let bar = |s: &String| s.contains("generate") && s.contains("[#");
    // the process starts after the clock does, and its bar waits a second
    let early = seen
        .iter()
        .find(|(t, s)| *t < Duration::from_millis(900) && bar(s));
    assert!(early.is_none(), "drawn before a second: {early:?}");
    assert!(
        seen.iter().any(|(_, s)| bar(s)),
        "never drawn: {:?}",
        seen.last()
    );
    let quiet = screens(
        &format!("asmkb-progress-quiet-{pid}"),
        &run("--quiet"),
        Duration::from_millis(3000),
    )
    .expect("tmux ran once");
    assert!(
        !quiet.iter().any(|(_, s)| s.contains("[#")),
        "{:?}",
        quiet.last()
    );
}
