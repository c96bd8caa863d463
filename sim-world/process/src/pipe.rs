//! The world's lines to and from the process that started it (`mission run`): progress and
//! due faults out on stdout, applied faults in on stdin.
//!
//! Stdout is written on a thread of its own through a short queue, and a line that finds the
//! queue full is dropped: a parent that stops reading fills the pipe's 64 kB, and a blocking
//! write on the loop's thread would then stop the world (issue 21). Nothing is lost that
//! matters: a status line is superseded by the next one, and a due fault is handed out again
//! until it is reported applied (`sim_world::faults::REANNOUNCE_S`).

use std::io::{BufRead, Write};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};

/// Lines that may wait for the pipe (a few seconds of status lines).
const QUEUE: usize = 64;

/// The writer of the world's stdout.
pub struct Lines {
    tx: SyncSender<String>,
    dropped: u64,
}

impl Lines {
    /// Starts the writer thread.
    pub fn start() -> anyhow::Result<Lines> {
        let (tx, rx) = sync_channel::<String>(QUEUE);
        std::thread::Builder::new().name("stdout".into()).spawn(move || {
            let mut out = std::io::stdout().lock();
            for line in rx {
                if writeln!(out, "{line}").and_then(|_| out.flush()).is_err() {
                    return; // the reader is gone: nothing more to say
                }
            }
        })?;
        Ok(Lines { tx, dropped: 0 })
    }

    /// Queues `line`, or drops it if the reader is that far behind.
    pub fn send(&mut self, line: String) {
        if let Err(TrySendError::Full(_)) = self.tx.try_send(line) {
            self.dropped += 1;
            if self.dropped.is_power_of_two() {
                tracing::warn!(dropped = self.dropped, "stdout's reader is behind: lines dropped");
            }
        }
    }
}

/// Stdin's lines, read on a thread of their own and handed to the loop.
pub fn stdin_lines() -> tokio::sync::mpsc::UnboundedReceiver<String> {
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let spawned = std::thread::Builder::new().name("stdin".into()).spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(l) = line else { return };
            if tx.send(l).is_err() {
                return;
            }
        }
    });
    if let Err(e) = spawned {
        tracing::warn!(error = %e, "cannot read stdin: no fault will be reported applied");
    }
    rx
}
