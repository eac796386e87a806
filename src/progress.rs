//! The one progress bar of the command line: on standard error, drawn only when it is
//! a terminal and the user did not ask for quiet, so pipes, files and CI logs get
//! nothing. Commands that run long loops (Monte Carlo trials, benchmarks) share it.

use std::io::IsTerminal;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// A progress bar over `total` steps, or a hidden one.
pub struct Progress {
    bar: ProgressBar,
}

impl Progress {
    /// A bar labelled `what` over `total` steps, visible when `on`, stderr is a
    /// terminal and `quiet` is off.
    pub fn new(what: &str, total: u64, on: bool) -> Progress {
        let visible = on && std::io::stderr().is_terminal();
        let bar = if visible {
            let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            if let Ok(style) =
                ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({elapsed}, eta {eta})")
            {
                b.set_style(style.progress_chars("#>-"));
            }
            b.set_message(what.to_string());
            b
        } else {
            ProgressBar::hidden()
        };
        Progress { bar }
    }

    /// Sets the steps done so far.
    pub fn set(&self, done: u64) {
        self.bar.set_position(done);
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}
