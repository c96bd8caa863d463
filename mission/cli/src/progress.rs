//! Progress of the long commands, `mission experiment`, `mission bench` and `mission simulate`
//! (its ticks; nothing printed off a terminal): a bar on a
//! terminal, and where there is none (a pipe, a log file, CI) the plain lines these commands
//! always printed, so that what scripts and logs read does not change.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// What a [`Progress`] prints for a step where no bar is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plain {
    /// The step's description, one line on stderr (`mission bench`'s "team of 6 agents…").
    Lines,
    /// Nothing (`mission experiment`, whose output is its reports).
    Nothing,
}

/// A run of `steps` steps, drawn as a bar on stderr when stderr is a terminal.
pub struct Progress {
    bar: Option<ProgressBar>,
    plain: Plain,
}

/// How often the bar redraws while a step runs (its spinner and elapsed time): often enough to
/// look alive, rarely enough to cost nothing next to the teams `mission bench` measures.
const TICK: Duration = Duration::from_millis(250);

impl Progress {
    pub fn new(steps: usize, plain: Plain) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::with_draw_target(Some(steps as u64), ProgressDrawTarget::stderr());
            // The template is ours and fixed; a bad one would only lose the styling.
            let style = ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {wide_msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar());
            bar.set_style(style);
            bar.enable_steady_tick(TICK);
            bar
        });
        Progress { bar, plain }
    }

    /// A step begins: the bar shows `what`; without a bar it is a line if [`Plain::Lines`].
    pub fn start(&self, what: &str) {
        match &self.bar {
            Some(b) => b.set_message(what.to_string()),
            None if self.plain == Plain::Lines => eprintln!("{what}"),
            None => {}
        }
    }

    /// The step ended.
    pub fn done(&self) {
        if let Some(b) = &self.bar {
            b.inc(1);
        }
    }

    /// Robot time: the bar at `pos` of its steps (`mission simulate`'s ticks).
    pub fn set(&self, pos: u64) {
        if let Some(b) = &self.bar {
            b.set_position(pos);
        }
    }

    /// The bar taken off the terminal (what follows is the command's own output).
    pub fn clear(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }

    /// A line that must stay on stderr (a warning), above the bar.
    pub fn note(&self, line: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| eprintln!("{line}")),
            None => eprintln!("{line}"),
        }
    }

    /// `text` on stdout as it is, the bar cleared meanwhile (both may be the same terminal).
    pub fn print(&self, text: &str) {
        let out = || {
            let mut o = std::io::stdout().lock();
            let _ = o.write_all(text.as_bytes());
            let _ = o.flush();
        };
        match &self.bar {
            Some(b) => b.suspend(out),
            None => out(),
        }
    }
}

impl Drop for Progress {
    /// The bar leaves the terminal as it found it, also when the command fails half-way.
    fn drop(&mut self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
