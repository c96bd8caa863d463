//! When the world's records go to the disk: the rows in batches, an event or a checkpoint at
//! once with the rows before it (the driver's writer thread, `sim-world/process/src/disk.rs`,
//! moves them). Handing a row over every control tick woke the writer every tick, two context
//! switches per tick for a few hundred bytes (issue 24); a batch is [`Batch::ROWS`] rows or
//! [`Batch::AGE_S`] seconds old, whichever comes first. Time comes in as an argument.
//!
//! A world that stops ticking holds back at most the last batch's rows until its next event,
//! checkpoint or its end; a checkpoint never counts them, so a world resumed from it has every
//! row it counts.

/// The writes waiting to be handed over, in the node's order.
#[derive(Debug)]
pub struct Batch<T> {
    pending: Vec<T>,
    oldest: Option<f64>,
}

impl<T> Default for Batch<T> {
    fn default() -> Self {
        Batch { pending: Vec::with_capacity(Self::ROWS), oldest: None }
    }
}

impl<T> Batch<T> {
    /// Rows handed over together (0.1 s at 100 Hz).
    pub const ROWS: usize = 10;
    /// The oldest row waiting is handed over, with the rest, at the next write after this (s).
    pub const AGE_S: f64 = 0.1;

    /// Queues `w` at `now` (s, any monotonic clock); `urgent` for anything but a row (an event,
    /// a checkpoint). Returns the batch to hand over now, if one is due.
    pub fn push(&mut self, w: T, urgent: bool, now: f64) -> Option<Vec<T>> {
        self.pending.push(w);
        let oldest = *self.oldest.get_or_insert(now);
        (urgent || self.pending.len() >= Self::ROWS || now - oldest >= Self::AGE_S).then(|| self.take())
    }

    /// Everything waiting (at the end, or before a flush), empty if nothing is.
    pub fn take(&mut self) -> Vec<T> {
        self.oldest = None;
        std::mem::replace(&mut self.pending, Vec::with_capacity(Self::ROWS))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_wait_for_a_full_batch_or_its_age_and_anything_else_goes_at_once_with_them() {
        let mut b = Batch::default();
        // Nine rows a hundredth apart wait; the tenth hands over all ten, in order.
        for k in 0..9 {
            assert_eq!(b.push(k, false, k as f64 * 0.01), None);
        }
        assert_eq!(b.push(9, false, 0.09), Some((0..10).collect()));
        // A row older than AGE_S goes with the next write, however few are waiting.
        assert_eq!(b.push(10, false, 1.0), None);
        assert_eq!(b.push(11, false, 1.0 + Batch::<i32>::AGE_S), Some(vec![10, 11]));
        // An event (urgent) goes at once, with the rows before it.
        assert_eq!(b.push(12, false, 2.0), None);
        assert_eq!(b.push(13, true, 2.0), Some(vec![12, 13]));
        // The age restarts with each batch: a row after a hand-over is not "old".
        assert_eq!(b.push(14, false, 2.05), None);
        assert_eq!(b.take(), vec![14]);
        assert!(b.take().is_empty());
    }
}
