//! Progress display on stderr: a spinner for the import phases, a bar over parts while
//! tessellating. Hidden when stderr is not a terminal or with --quiet.

use cadmesh_engine::progress::Progress;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::time::Duration;

/// The terminal side of a command's progress.
#[derive(Clone)]
pub struct Ui {
    quiet: bool,
}

impl Ui {
    pub fn new(quiet: bool) -> Ui {
        Ui { quiet }
    }

    fn bar(&self, len: Option<u64>) -> ProgressBar {
        let bar = match len {
            Some(n) => ProgressBar::new(n),
            None => ProgressBar::new_spinner(),
        };
        if self.quiet {
            bar.set_draw_target(ProgressDrawTarget::hidden());
        } else {
            bar.set_draw_target(ProgressDrawTarget::stderr());
        }
        bar
    }

    /// A spinner showing the kernel's phase; returns the bar and a child of `root` that feeds it.
    pub fn import(&self, file: &str, root: &Progress) -> (ProgressBar, Progress) {
        let bar = self.bar(None);
        bar.set_style(
            ProgressStyle::with_template("{spinner} {prefix} {msg} [{elapsed}]")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.set_prefix(format!("importing {file}"));
        bar.enable_steady_tick(Duration::from_millis(120));
        let shown = bar.clone();
        let progress = root.reporting(move |e| {
            if e.fraction > 0.0 {
                shown.set_message(format!("{} {:.0}%", e.phase, e.fraction * 100.0));
            } else {
                shown.set_message(e.phase.clone());
            }
        });
        (bar, progress)
    }

    /// A bar over `parts` parts.
    pub fn parts(&self, parts: usize, what: &str) -> ProgressBar {
        let bar = self.bar(Some(parts as u64));
        bar.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} parts [{elapsed}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        bar.set_prefix(what.to_owned());
        bar
    }

    /// Prints a line unless quiet (suspending any bar).
    pub fn note(&self, line: &str) {
        if !self.quiet {
            eprintln!("{line}");
        }
    }

    /// Prints a warning, even when quiet.
    pub fn warn(&self, line: &str) {
        eprintln!("warning: {line}");
    }
}
