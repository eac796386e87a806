//! Building the pipeline for the engine, and rebuilding it with a part's type changed
//! (`part-substituted`: the mission file is rewritten with the new type into a
//! temporary file, written atomically, and the whole pipeline (KB, rules, mission plan
//! from the attachments done, HTN) is run again on it, quietly: its geometry warnings
//! are not printed).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::engine::Retype;
use crate::cli::{KbArgs, Pipeline, RuleArgs, pipeline_quiet};

/// The engine's [`Retype`] for `mission`: [`retyped_pipeline`] over copies of the KB
/// and rule settings (it may run on the anticipation worker).
pub fn retyper(kb: &KbArgs, rules: &RuleArgs, mission: &Path) -> Arc<Retype> {
    let (kb, rules, mission) = (kb.clone(), rules.clone(), mission.to_path_buf());
    Arc::new(move |part: &str, ty: &str, done: &[String]| {
        retyped_pipeline(&kb, &rules, &mission, part, ty, done)
    })
}

/// The mission text with `part`'s type replaced by `ty` (the line `  part: type` under
/// `parts:`).
pub fn retype_mission_text(text: &str, part: &str, ty: &str) -> Result<String, String> {
    let mut out = String::with_capacity(text.len() + 16);
    let mut in_parts = false;
    let mut done = false;
    for line in text.split_inclusive('\n') {
        let body = line.trim_end_matches(['\n', '\r']);
        let trimmed = body.trim_start();
        if !body.starts_with(' ') && !body.starts_with('#') && !body.is_empty() {
            in_parts = body.trim_end() == "parts:";
        }
        if in_parts
            && !done
            && let Some(rest) = trimmed.strip_prefix(part)
            && let Some(after) = rest.trim_start().strip_prefix(':')
        {
            let indent = &body[..body.len() - trimmed.len()];
            let comment = after.find('#').map(|i| &after[i..]).unwrap_or("");
            out += &format!(
                "{indent}{part}: {ty}{}{}\n",
                if comment.is_empty() { "" } else { "   " },
                comment
            );
            done = true;
            continue;
        }
        out += line;
    }
    if done {
        Ok(out)
    } else {
        Err(format!("part `{part}` is not declared under `parts:`"))
    }
}

/// Rebuilds the pipeline for `mission` with `part` of type `ty`, replanned from `done`.
pub fn retyped_pipeline(
    kb: &KbArgs,
    rules: &RuleArgs,
    mission: &Path,
    part: &str,
    ty: &str,
    done: &[String],
) -> Result<Pipeline, String> {
    let text = std::fs::read_to_string(mission)
        .map_err(|e| format!("cannot read {}: {e}", mission.display()))?;
    let new = retype_mission_text(&text, part, ty)?;
    let dir = std::env::temp_dir();
    let stem = mission
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("mission");
    let path: PathBuf = dir.join(format!(
        "asmkb-{stem}-{part}-{ty}-{}.yaml",
        std::process::id()
    ));
    // Through a temporary file and a rename, like every file asmkb writes: a crash
    // never leaves half a mission behind.
    crate::cli::write_atomically(&path, new.as_bytes()).map_err(|f| match f {
        crate::cli::Failure::Invalid(ds) if !ds.is_empty() => ds[0].message.clone(),
        other => format!("cannot write {}: {other}", path.display()),
    })?;
    // the geometry's warnings name the temporary file and mostly repeat the mission's
    // own; a retype computed ahead of need must not print them either
    let r = pipeline_quiet(kb, rules, &path, done)
        .map(|(p, _warnings)| p)
        .map_err(|f| format!("replanning with {part}: {ty} failed: {f}"));
    let _ = std::fs::remove_file(&path);
    r
}
