//! Output discipline: with `--json`, stdout carries exactly one JSON document
//! and stderr stays quiet except for errors; otherwise progress goes to stderr
//! (bars on a terminal, plain milestone lines when stderr is not a terminal).
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;

/// Where and how to report.
#[derive(Debug, Clone, Copy)]
pub struct Ui {
    /// `--json` given.
    pub json: bool,
    /// stderr is a terminal.
    pub tty: bool,
}

impl Ui {
    /// From the `--json` flag and the terminal state of stderr.
    pub fn new(json: bool) -> Self {
        Self {
            json,
            tty: std::io::stderr().is_terminal(),
        }
    }
    /// A progress bar of `len` steps (hidden with `--json` or without a terminal).
    pub fn bar(&self, len: u64, what: &str) -> ProgressBar {
        if self.json || !self.tty {
            return ProgressBar::hidden();
        }
        let b = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {percent:>3}% {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        b.set_prefix(what.to_string());
        b
    }
    /// A status line on stderr (not with `--json`).
    pub fn line(&self, s: impl AsRef<str>) {
        if !self.json {
            eprintln!("{}", s.as_ref());
        }
    }
    /// A progress milestone: printed above the bar on a terminal, as a plain
    /// line otherwise; nothing with `--json`.
    pub fn progress_line(&self, bar: &ProgressBar, s: impl AsRef<str>) {
        if self.json {
            return;
        }
        if self.tty {
            bar.println(s.as_ref());
        } else {
            eprintln!("{}", s.as_ref());
        }
    }
}
