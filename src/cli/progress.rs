//! The command line's progress bar for a sweep: the library reports through
//! [`cliport::eval::Progress`], this draws it with indicatif on stderr.

use cliport::eval::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// done/total episodes, mean reward so far, ETA.
pub struct SweepBar(ProgressBar);

impl SweepBar {
    pub fn new(len: usize) -> Self {
        let bar = ProgressBar::new(len as u64);
        let style = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30.cyan/blue}] {pos}/{len} episodes · {msg} · ETA {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        bar.set_style(style);
        Self(bar)
    }
}

impl Progress for SweepBar {
    fn start(&self, total: usize) {
        self.0.set_length(total as u64);
    }
    fn message(&self, text: String) {
        self.0.set_message(text);
    }
    fn restart_estimate(&self) {
        self.0.reset_eta();
    }
    fn advance(&self) {
        self.0.inc(1);
    }
    fn finish(&self) {
        self.0.finish();
    }
}
