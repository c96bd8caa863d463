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
//! The rows go over in batches, an event or a checkpoint at once with the rows before it: the
//! rule is [`sim_world::batch::Batch`]'s.

use std::sync::mpsc::{sync_channel, SyncSender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use mission::event::EventRecord;
use sim_world::batch::Batch;
use sim_world::node::Checkpoint;
use sim_world::records::write::Record;
use sim_world::rundir::RunDir;
use sim_world::summary::Summary;

/// How many batches may wait for the disk before the loop waits too (at least 40 s of rows at
/// 100 Hz).
pub const QUEUE: usize = 4096;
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
    batch: Batch<Write>,
    clock: Instant,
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
        Ok(Disk { tx: Some(tx), batch: Batch::default(), clock: Instant::now(), thread: Some(thread) })
    }

    /// Queues `w` for the writer, in order; the batch goes over when it is due (see the
    /// module). If the writer has stopped, its error.
    pub fn write(&mut self, w: Write) -> anyhow::Result<()> {
        let urgent = !matches!(w, Write::Record(_));
        match self.batch.push(w, urgent, self.clock.elapsed().as_secs_f64()) {
            Some(batch) => self.send(batch),
            None => Ok(()),
        }
    }

    fn hand_over(&mut self) -> anyhow::Result<()> {
        let batch = self.batch.take();
        self.send(batch)
    }

    fn send(&mut self, batch: Vec<Write>) -> anyhow::Result<()> {
        if batch.is_empty() {
            return Ok(());
        }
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
