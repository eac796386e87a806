//! Helpers shared by the tests that drive the `asmkb` binary.
// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// The source tree: the shipped ontology/, kb/, rules/ and examples/.
pub fn home() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Runs the binary with `args`, `--home` set to the source tree, from the source tree.
pub fn asmkb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .arg("--home")
        .arg(home())
        .current_dir(home())
        .output()
        .expect("run asmkb")
}

/// Runs the binary with `args` only (no `--home`: for the commands that load no KB),
/// from the source tree.
pub fn asmkb_bare(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_asmkb"))
        .args(args)
        .current_dir(home())
        .output()
        .expect("run asmkb")
}
