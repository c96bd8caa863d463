//! The world's records, written on a thread of their own: the control loop hands them over and
//! goes on; it never waits for the disk.
//!
//! A checkpoint (every 0.25 simulated s) syncs trajectory.csv and metrics.csv and writes
//! checkpoint.json by rename: four `fsync`s. On a busy host one of them took seconds, and on
//! the loop's thread that was seconds without sensing for every robot — seen in the compose
//! tests as the whole team stopping at once, in the middle of a network cut that had nothing to
//! do with it (issue 11). Here the writes happen in the order the node emitted them, so a
//! checkpoint still counts exactly the rows before it, and the loop waits only if the disk
//! falls [`QUEUE`] batches behind (back-pressure rather than lost records).
//!
//! The rows go over in batches ([`BATCH_ROWS`] rows or [`BATCH_AGE`], whichever comes first; an
//! event or a checkpoint at once, with the rows before it): handing a row over every control
//! tick woke the writer thread every tick, two context switches per tick for a few hundred
//! bytes (issue 24). A world that stops ticking holds back at most the last batch's rows until
//! its next event, checkpoint or its end; a checkpoint never counts them, so a world resumed
//! from it has every row it counts.

use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use mission::event::EventRecord;
use sim_world::node::Checkpoint;
use sim_world::record::Record;
use sim_world::rundir::RunDir;
use sim_world::summary::Summary;

/// How many batches may wait for the disk before the loop waits too (at least 40 s of rows at
/// 100 Hz).
pub const QUEUE: usize = 4096;
/// Rows handed over together (0.1 s at 100 Hz).
pub const BATCH_ROWS: usize = 10;
/// The oldest row waiting is handed over, with the rest, at the next write after this.
pub const BATCH_AGE: Duration = Duration::from_millis(100);
/// A write slower than this is logged: the disk, not the network, is what is slow.
const SLOW: Duration = Duration::from_secs(1);

/// One write, in the node's order.
pub enum Write {
    Record(Box<Record>),
    Event(EventRecord),
    Checkpoint(Box<Checkpoint>),
}

/// The writer thread and the way to it.
pub struct Disk {
    tx: Option<SyncSender<Vec<Write>>>,
    pending: Vec<Write>,
    oldest: Option<Instant>,
    thread: Option<JoinHandle<anyhow::Result<RunDir>>>,
}

impl Disk {
    /// Starts writing into `dir`'s records.
    pub fn start(mut dir: RunDir) -> anyhow::Result<Disk> {
        let (tx, rx) = sync_channel::<Vec<Write>>(QUEUE);
        let thread = std::thread::Builder::new()
            .name("records".into())
            .spawn(move || {
                for w in rx.into_iter().flatten() {
                    let t = Instant::now();
                    let what = match w {
                        Write::Record(r) => {
                            dir.records.write(&r).context("writing the records")?;
                            "a row"
                        }
                        Write::Event(e) => {
                            dir.records.event(&e).context("writing events.jsonl")?;
                            "an event"
                        }
                        Write::Checkpoint(mut ck) => {
                            dir.checkpoint(&mut ck).context("writing checkpoint.json")?;
                            "a checkpoint"
                        }
                    };
                    if t.elapsed() > SLOW {
                        tracing::warn!(
                            took_s = t.elapsed().as_secs_f64(),
                            "the disk is slow: writing {what} took over 1 s (the control loop did not wait)"
                        );
                    }
                }
                Ok(dir)
            })
            .context("starting the records thread")?;
        Ok(Disk { tx: Some(tx), pending: Vec::with_capacity(BATCH_ROWS), oldest: None, thread: Some(thread) })
    }

    /// Queues `w` for the writer, in order; the batch goes over when it is due (see the
    /// module). If the writer has stopped, its error.
    pub fn write(&mut self, w: Write) -> anyhow::Result<()> {
        let now = Instant::now();
        let urgent = !matches!(w, Write::Record(_));
        self.pending.push(w);
        let oldest = *self.oldest.get_or_insert(now);
        if urgent || self.pending.len() >= BATCH_ROWS || now.duration_since(oldest) >= BATCH_AGE {
            return self.hand_over();
        }
        Ok(())
    }

    fn hand_over(&mut self) -> anyhow::Result<()> {
        self.oldest = None;
        if self.pending.is_empty() {
            return Ok(());
        }
        let batch = std::mem::replace(&mut self.pending, Vec::with_capacity(BATCH_ROWS));
        let sent = self.tx.as_ref().map(|tx| tx.send(batch).is_ok()).unwrap_or(false);
        if sent {
            return Ok(());
        }
        Err(self.join().err().unwrap_or_else(|| anyhow::anyhow!("the records thread stopped")))
    }

    /// Waits for every write handed over, then writes the summary last.
    pub fn finish(mut self, s: &Summary) -> anyhow::Result<()> {
        self.hand_over()?;
        let mut dir = self.join()?;
        dir.records.finish(s).context("writing summary.json")
    }

    fn join(&mut self) -> anyhow::Result<RunDir> {
        drop(self.tx.take());
        match self.thread.take() {
            Some(t) => t.join().map_err(|_| anyhow::anyhow!("the records thread panicked"))?,
            None => Err(anyhow::anyhow!("the records thread already stopped")),
        }
    }
}

impl Drop for Disk {
    /// A world that ends without [`Disk::finish`] (an error) still hands its last rows over.
    fn drop(&mut self) {
        let _ = self.hand_over();
    }
}
