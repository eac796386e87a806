//! The one progress bar of the command line: on standard error, drawn only when it is
//! a terminal and the user did not ask for quiet, so pipes, files and CI logs get
//! nothing; and only once the work has lasted [`DELAY`], so a quick command never
//! flickers one. Commands that run long loops (Monte Carlo trials, benchmarks, large
//! generated missions) share it.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How long the work runs before its bar appears.
pub const DELAY: Duration = Duration::from_secs(1);

/// A progress bar over a number of steps, or a hidden one.
pub struct Progress {
    bar: ProgressBar,
    /// Dropped when the work finishes, which tells the thread waiting to show the bar
    /// not to.
    stop: Mutex<Option<Sender<()>>>,
}

impl Progress {
    /// A bar labelled `what` over `total` steps, shown after [`DELAY`] when `on`,
    /// stderr is a terminal (and the user did not pass `--quiet`, which makes `on`
    /// false).
    pub fn new(what: &str, total: u64, on: bool) -> Progress {
        let visible = on && std::io::stderr().is_terminal();
        Progress::with_target(what, total, visible.then(ProgressDrawTarget::stderr), DELAY)
    }

    /// A bar that draws on `target` once `delay` has passed (never with `None`).
    pub fn with_target(
        what: &str,
        total: u64,
        target: Option<ProgressDrawTarget>,
        delay: Duration,
    ) -> Progress {
        let Some(target) = target else {
            return Progress {
                bar: ProgressBar::hidden(),
                stop: Mutex::new(None),
            };
        };
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        if let Ok(style) =
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({elapsed}, eta {eta})")
        {
            bar.set_style(style.progress_chars("#>-"));
        }
        bar.set_message(what.to_string());
        let (tx, rx) = mpsc::channel::<()>();
        let shown = bar.clone();
        // a thread of its own, so the bar appears on time even while the work makes no
        // call (one long stage); it ends at once when the work finishes first
        let spawned = std::thread::Builder::new()
            .name("progress".into())
            .spawn(move || {
                if let Err(RecvTimeoutError::Timeout) = rx.recv_timeout(delay)
                    && !shown.is_finished()
                {
                    shown.set_draw_target(target);
                    shown.enable_steady_tick(Duration::from_millis(100));
                }
            });
        Progress {
            bar,
            // no thread (the machine refused one): no bar, the work goes on
            stop: Mutex::new(spawned.ok().map(|_| tx)),
        }
    }

    /// Sets the steps done so far.
    pub fn set(&self, done: u64) {
        self.bar.set_position(done);
    }

    /// Sets the number of steps (when it is known only once the work has begun).
    pub fn set_total(&self, total: u64) {
        self.bar.set_length(total);
    }

    /// Changes the label.
    pub fn label(&self, what: &str) {
        self.bar.set_message(what.to_string());
    }

    /// Removes the bar (or keeps it from appearing).
    pub fn finish(&self) {
        if let Ok(mut s) = self.stop.lock() {
            s.take();
        }
        self.bar.finish_and_clear();
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use indicatif::TermLike;
    use std::sync::Arc;

    /// A terminal that records what is written to it.
    #[derive(Debug, Default, Clone)]
    struct Screen(Arc<Mutex<String>>);

    impl Screen {
        fn text(&self) -> String {
            self.0.lock().map(|s| s.clone()).unwrap_or_default()
        }
    }

    impl TermLike for Screen {
        fn width(&self) -> u16 {
            100
        }
        fn move_cursor_up(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_down(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_right(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn move_cursor_left(&self, _: usize) -> std::io::Result<()> {
            Ok(())
        }
        fn write_line(&self, s: &str) -> std::io::Result<()> {
            self.write_str(s)?;
            self.write_str("\n")
        }
        fn write_str(&self, s: &str) -> std::io::Result<()> {
            if let Ok(mut t) = self.0.lock() {
                t.push_str(s);
            }
            Ok(())
        }
        fn clear_line(&self) -> std::io::Result<()> {
            Ok(())
        }
        fn flush(&self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn wait_for(screen: &Screen, what: &str) -> bool {
        for _ in 0..100 {
            if screen.text().contains(what) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        false
    }

    #[test]
    fn the_bar_appears_only_after_the_delay() {
        let screen = Screen::default();
        let target = ProgressDrawTarget::term_like(Box::new(screen.clone()));
        let p = Progress::with_target("generating", 10, Some(target), Duration::from_millis(300));
        p.set(3);
        std::thread::sleep(Duration::from_millis(100));
        assert_eq!(screen.text(), "", "drawn before the delay");
        assert!(wait_for(&screen, "generating"), "never drawn");
        assert!(wait_for(&screen, "3/10"), "{}", screen.text());
        p.finish();
    }

    #[test]
    fn work_that_ends_before_the_delay_draws_nothing() {
        let screen = Screen::default();
        let target = ProgressDrawTarget::term_like(Box::new(screen.clone()));
        let p = Progress::with_target("quick", 10, Some(target), Duration::from_millis(150));
        p.set(10);
        p.finish();
        std::thread::sleep(Duration::from_millis(400));
        assert_eq!(screen.text(), "");
    }

    #[test]
    fn no_target_is_a_hidden_bar() {
        let p = Progress::with_target("hidden", 10, None, Duration::ZERO);
        p.set(5);
        assert!(p.bar.is_hidden());
    }
}
