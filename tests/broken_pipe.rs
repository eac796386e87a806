//! A closed standard output (`asmkb skills --json | head -1`) ends every command
//! quietly: killed by SIGPIPE as `cat` would be, or exit 0; never a panic (exit 101)
//! and nothing on stderr.

use std::process::{Command, Stdio};

mod common;
use common::home;

/// Runs `args` with a standard output whose reading end is already closed.
fn run_into_closed_pipe(args: &[&str]) {
    let (reader, writer) = std::io::pipe().expect("a pipe");
    drop(reader);
    let o = Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(home())
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run asmkb");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{args:?} panicked: {stderr}");
    assert!(stderr.is_empty(), "{args:?} said: {stderr}");
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        assert!(
            o.status.code() == Some(0) || o.status.signal() == Some(libc_sigpipe()),
            "{args:?}: {:?}",
            o.status
        );
    }
    #[cfg(not(unix))]
    assert_eq!(o.status.code(), Some(0), "{args:?}");
}

#[cfg(unix)]
fn libc_sigpipe() -> i32 {
    13
}

#[test]
fn skills_and_check() {
    run_into_closed_pipe(&["skills", "--json", "examples/paper-example.yaml"]);
    run_into_closed_pipe(&["skills", "examples/wrs2020-belt-drive.yaml"]);
    run_into_closed_pipe(&["check", "examples/paper-example.yaml"]);
    run_into_closed_pipe(&["mates", "examples/paper-example.yaml"]);
}

#[test]
fn plans_and_trees() {
    run_into_closed_pipe(&["plan", "examples/wrs2020-belt-drive.yaml"]);
    run_into_closed_pipe(&["plan", "examples/wrs2020-belt-drive.yaml", "--json"]);
    run_into_closed_pipe(&["plan", "examples/wrs2020-belt-drive.yaml", "--tasks"]);
    run_into_closed_pipe(&["bt", "examples/paper-example.yaml"]);
    run_into_closed_pipe(&["bt", "examples/paper-example.yaml", "--dot"]);
}

#[test]
fn queries_and_runs() {
    run_into_closed_pipe(&[
        "query",
        "--mission",
        "examples/paper-example.yaml",
        "SELECT ?s WHERE { ?s ?p ?o } LIMIT 5",
    ]);
    run_into_closed_pipe(&[
        "explain",
        "asm:attachmentType(m:a1, asm:screwing)",
        "--mission",
        "examples/paper-example.yaml",
    ]);
    run_into_closed_pipe(&["run", "examples/paper-example.yaml"]);
    run_into_closed_pipe(&["geometry", "examples/paper-example.yaml"]);
}
