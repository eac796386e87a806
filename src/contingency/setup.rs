//! Building the pipeline for the engine, and rebuilding it with a part's type changed
//! (`part-substituted`: the mission text is rewritten with the new types in memory,
//! and the whole pipeline (KB, rules, mission plan from the attachments done, HTN) is
//! run again on it, quietly: its geometry warnings are not printed).

use std::path::Path;
use std::sync::Arc;

use super::engine::Retype;
use crate::workspace::{Failure, MissionSource, Pipeline, Workspace, read_mission_text};

/// The engine's [`Retype`] for `mission`: [`retyped_pipeline`] over a copy of the
/// workspace and of the mission's text, read now, once (it may run on the anticipation
/// worker, and a file edited during the run must not change a rebuild).
pub fn retyper(ws: &Workspace, mission: &Path) -> Arc<Retype> {
    let text = read_mission_text(mission, ws.kb.max_file_size)
        .map_err(|ds| Failure::Invalid(ds).to_string());
    retyper_for_text(ws, mission, text)
}

/// [`retyper`] for a mission whose text is already read (or could not be: the error is
/// what every rebuild returns), named `path` in diagnostics.
pub fn retyper_for_text(ws: &Workspace, path: &Path, text: Result<String, String>) -> Arc<Retype> {
    let (ws, path) = (ws.clone(), path.to_path_buf());
    Arc::new(move |subs: &[(String, String)], done: &[String]| {
        let text = text.as_deref().map_err(|e| e.clone())?;
        retyped_pipeline(&ws, &path, text, subs, done)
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

/// Rebuilds the pipeline for `mission` (whose text is `text`) with each `(part, type)`
/// of `substitutions` (applied in order), replanned from `done`. The rewritten mission
/// is parsed from memory as the file it was made from (it keeps the file's lines), so
/// locations in the rebuilt plan name the user's mission, and nothing is written.
pub fn retyped_pipeline(
    ws: &Workspace,
    mission: &Path,
    text: &str,
    substitutions: &[(String, String)],
    done: &[String],
) -> Result<Pipeline, String> {
    let mut new = text.to_string();
    for (part, ty) in substitutions {
        new = retype_mission_text(&new, part, ty)?;
    }
    let what = substitutions
        .iter()
        .map(|(part, ty)| format!("{part}: {ty}"))
        .collect::<Vec<_>>()
        .join(", ");
    let source = MissionSource::Text {
        path: mission,
        text: &new,
    };
    // the geometry's warnings mostly repeat the mission's own; a retype computed ahead
    // of need must not print them either
    ws.pipeline(source, done)
        .map_err(|f| format!("replanning with {what} failed: {f}"))
}
