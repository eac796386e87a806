//! `asmkb man`: the manual pages, rendered by clap_mangen from the same clap definitions
//! as `--help` and the completions, so the three never disagree.

use std::path::Path;

use clap::CommandFactory;

use super::{Cli, Failure, to_stdout, write_atomically};
use crate::diag::Diagnostic;

/// The page of `cmd` (roff), named as `man` finds it.
fn render(cmd: clap::Command, title: &str) -> Result<Vec<u8>, Failure> {
    let mut buf = Vec::new();
    clap_mangen::Man::new(cmd)
        .title(title)
        .render(&mut buf)
        .map_err(|e| Failure::Internal(format!("cannot render the manual page: {e}")))?;
    Ok(buf)
}

/// The root page and one page per subcommand (`asmkb-plan.1`), as (file name, roff).
pub fn pages() -> Result<Vec<(String, Vec<u8>)>, Failure> {
    let mut root = Cli::command();
    root.build();
    let mut out = vec![("asmkb.1".to_string(), render(root.clone(), "asmkb")?)];
    for sub in root.get_subcommands().filter(|s| s.get_name() != "help") {
        let name = format!("asmkb-{}", sub.get_name());
        // the page's title and its usage line name the whole command
        let page = sub
            .clone()
            .name(name.clone())
            .bin_name(format!("asmkb {}", sub.get_name()))
            .version(env!("CARGO_PKG_VERSION"));
        out.push((format!("{name}.1"), render(page, &name)?));
    }
    Ok(out)
}

/// `asmkb man [-o DIR]`.
pub fn cmd_man(out: Option<&Path>) -> Result<(), Failure> {
    let pages = pages()?;
    let Some(dir) = out else {
        let root = &pages[0].1;
        return to_stdout(|w| w.write_all(root));
    };
    std::fs::create_dir_all(dir).map_err(|e| {
        Failure::Invalid(vec![
            Diagnostic::error("io", format!("cannot create {}: {e}", dir.display()))
                .hint("give a folder that can be created and written"),
        ])
    })?;
    for (name, roff) in &pages {
        write_atomically(&dir.join(name), roff)?;
    }
    eprintln!(
        "wrote {} manual pages to {} (man -l {})",
        pages.len(),
        dir.display(),
        dir.join("asmkb.1").display()
    );
    Ok(())
}
