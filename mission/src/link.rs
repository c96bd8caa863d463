//! What the network does to a message: a delay with jitter, or its loss — the `[world]`
//! section's `delay_ms`, `jitter_ms` and `dropout`.
//!
//! The networked world applies it to the messages it sends and receives, each agent to the
//! poses it receives; the simulator runs those same nodes on a virtual clock, so a perturbed
//! link means the same thing in `mission simulate` and in `mission run`. Pure: times are
//! seconds on whatever monotonic clock the caller uses.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};

use crate::rng::Rng;
use crate::spec::WorldSpec;

/// Delay and loss of one message class, from the `[world]` section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkModel {
    /// Mean one-way delay, ms.
    pub delay_ms: f64,
    /// Uniform jitter ± ms around the mean (the delay never goes below 0).
    pub jitter_ms: f64,
    /// Probability of loss.
    pub dropout: f64,
}

impl LinkModel {
    pub fn from_spec(w: &WorldSpec) -> LinkModel {
        LinkModel { delay_ms: w.delay_ms, jitter_ms: w.jitter_ms, dropout: w.dropout }
    }

    /// A perfect link.
    pub fn ideal() -> LinkModel {
        LinkModel { delay_ms: 0.0, jitter_ms: 0.0, dropout: 0.0 }
    }

    pub fn is_ideal(&self) -> bool {
        self.delay_ms == 0.0 && self.jitter_ms == 0.0 && self.dropout == 0.0
    }

    /// The fate of one message: `None` if lost, else its delay in seconds. Draws nothing from
    /// `rng` for a perfect link, so an ideal run consumes no random numbers here.
    pub fn draw_s(&self, rng: &mut Rng) -> Option<f64> {
        if self.is_ideal() {
            return Some(0.0);
        }
        if rng.chance(self.dropout) {
            return None;
        }
        let jitter = if self.jitter_ms > 0.0 { rng.range(-self.jitter_ms, self.jitter_ms) } else { 0.0 };
        Some((self.delay_ms + jitter).max(0.0) / 1000.0)
    }
}

/// Messages held back until a time (s): the emulation of delay. Released earliest first, equal
/// times in the order they were pushed.
///
/// A message due no earlier than the last one pushed (every message, on a link without jitter)
/// goes to a FIFO at O(1); one that overtakes goes to a binary heap at O(log n). A robot of a
/// 1 000-robot team holds a thousand poses in flight, and the simulator delivers ~10⁶ a tick.
#[derive(Debug)]
pub struct DelayQueue<T> {
    fifo: VecDeque<Due<T>>,
    heap: BinaryHeap<Reverse<Due<T>>>,
    seq: u64,
}

#[derive(Debug)]
struct Due<T> {
    at: f64,
    seq: u64,
    msg: T,
}

impl<T> PartialEq for Due<T> {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl<T> Eq for Due<T> {}
impl<T> PartialOrd for Due<T> {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl<T> Ord for Due<T> {
    /// Earliest first; equal times in the order they were pushed (deterministic).
    fn cmp(&self, o: &Self) -> Ordering {
        self.at.total_cmp(&o.at).then(self.seq.cmp(&o.seq))
    }
}

impl<T> Default for DelayQueue<T> {
    fn default() -> Self {
        DelayQueue { fifo: VecDeque::new(), heap: BinaryHeap::new(), seq: 0 }
    }
}

impl<T> DelayQueue<T> {
    /// Holds `msg` until `due`.
    pub fn push(&mut self, due: f64, msg: T) {
        self.seq += 1;
        let d = Due { at: due, seq: self.seq, msg };
        if self.fifo.back().is_none_or(|b| due >= b.at) {
            self.fifo.push_back(d);
        } else {
            self.heap.push(Reverse(d));
        }
    }

    /// The earliest due time, if any.
    pub fn next_due(&self) -> Option<f64> {
        match (self.fifo.front(), self.heap.peek()) {
            (Some(f), Some(Reverse(h))) => Some(f.at.min(h.at)),
            (Some(f), None) => Some(f.at),
            (None, Some(Reverse(h))) => Some(h.at),
            (None, None) => None,
        }
    }

    /// Removes and returns the earliest message if it is due at or before `now`.
    pub fn pop_due(&mut self, now: f64) -> Option<T> {
        let from_fifo = match (self.fifo.front(), self.heap.peek()) {
            (Some(f), Some(Reverse(h))) => f < h,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (None, None) => return None,
        };
        if from_fifo {
            if self.fifo.front()?.at <= now {
                return self.fifo.pop_front().map(|d| d.msg);
            }
        } else if self.heap.peek()?.0.at <= now {
            return self.heap.pop().map(|Reverse(d)| d.msg);
        }
        None
    }

    pub fn len(&self) -> usize {
        self.fifo.len() + self.heap.len()
    }

    pub fn is_empty(&self) -> bool {
        self.fifo.is_empty() && self.heap.is_empty()
    }

    pub fn clear(&mut self) {
        self.fifo.clear();
        self.heap.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dropout_rate_and_delay_range() {
        let link = LinkModel { delay_ms: 20.0, jitter_ms: 10.0, dropout: 0.1 };
        let mut rng = Rng::new(5);
        let n = 100_000;
        let mut lost = 0;
        for _ in 0..n {
            match link.draw_s(&mut rng) {
                None => lost += 1,
                Some(d) => assert!((0.010..=0.030).contains(&d)),
            }
        }
        let rate = lost as f64 / n as f64;
        assert!((rate - 0.1).abs() < 0.005, "loss rate {rate}");
    }

    #[test]
    fn delay_queue_releases_in_due_order_then_push_order() {
        let mut q = DelayQueue::default();
        q.push(0.3, "c");
        q.push(0.1, "a");
        q.push(0.3, "d");
        q.push(0.2, "b");
        assert_eq!(q.next_due(), Some(0.1));
        assert_eq!(q.pop_due(0.05), None);
        let mut got = Vec::new();
        while let Some(m) = q.pop_due(0.3) {
            got.push(m);
        }
        assert_eq!(got, ["a", "b", "c", "d"]);
        assert!(q.is_empty());
    }

    #[test]
    fn delay_queue_releases_exactly_as_a_sort_by_time_then_push_order() {
        let mut rng = Rng::new(9);
        let mut q = DelayQueue::default();
        let mut all = Vec::new();
        let mut t = 0.0;
        for i in 0..2000 {
            t += 0.001;
            // Mostly in order (the FIFO), sometimes overtaking (the heap), some ties.
            let due = if rng.chance(0.3) { t + rng.range(-0.05, 0.05) } else { (t * 100.0).round() / 100.0 };
            q.push(due, i);
            all.push((due, i));
        }
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut got = Vec::new();
        let mut now = -1.0;
        while !q.is_empty() {
            now += 0.01;
            while let Some(m) = q.pop_due(now) {
                got.push(m);
            }
        }
        assert_eq!(got, all.iter().map(|x| x.1).collect::<Vec<_>>());
    }
}
