//! Progress bars: an `indicatif` implementation of the library's `Progress` trait.
//!
//! Bars are drawn on stderr and hidden when stderr is not a terminal or when
//! `--quiet` is given; messages are always printed (to stderr) unless quiet.
//! Each phase's wall time is logged at info level (`-v`) when it ends.

use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use railwatch::core::Progress;

/// Draws one bar per phase.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    quiet: bool,
}

impl Bars {
    pub fn new(quiet: bool) -> Self {
        Self {
            bar: Mutex::new(None),
            quiet,
        }
    }

    fn with_bar(&self, f: impl FnOnce(&ProgressBar)) {
        if let Ok(guard) = self.bar.lock() {
            if let Some(b) = guard.as_ref() {
                f(b);
            }
        }
    }
}

impl Progress for Bars {
    fn start(&self, label: &str, total: u64) {
        let bar = if self.quiet {
            ProgressBar::hidden()
        } else if total > 0 {
            let b = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>18.bold} [{bar:32}] {pos}/{len} {elapsed_precise} eta {eta} {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            b
        } else {
            let b = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>18.bold} {spinner} {pos} {elapsed_precise} {msg}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            b
        };
        bar.set_prefix(label.to_string());
        if let Ok(mut guard) = self.bar.lock() {
            if let Some(old) = guard.take() {
                log_phase(&old);
                old.finish();
            }
            *guard = Some(bar);
        }
    }

    fn inc(&self, n: u64) {
        self.with_bar(|b| b.inc(n));
    }

    fn message(&self, msg: &str) {
        if self.quiet {
            return;
        }
        let mut printed = false;
        self.with_bar(|b| {
            b.println(msg);
            printed = true;
        });
        if !printed {
            eprintln!("{msg}");
        }
    }

    fn finish(&self) {
        if let Ok(mut guard) = self.bar.lock() {
            if let Some(b) = guard.take() {
                log_phase(&b);
                b.finish();
            }
        }
    }
}

/// Logs how long the phase of bar `b` took.
fn log_phase(b: &ProgressBar) {
    tracing::info!("{} took {:.1} s", b.prefix(), b.elapsed().as_secs_f64());
}
