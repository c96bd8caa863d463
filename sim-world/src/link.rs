//! What the network does to a message: a delay with jitter, or its loss.
//!
//! The same model serves the networked world (delays in milliseconds on the wall clock) and the
//! centralized simulator (delays rounded to whole control ticks), so an experiment with
//! perturbations means the same thing in both.

use std::collections::VecDeque;

use mission::WorldSpec;

use crate::rng::Rng;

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

    /// The fate of one message: `None` if lost, else its delay in ms. Draws nothing from `rng`
    /// for a perfect link, so an ideal run consumes no random numbers here.
    pub fn draw_ms(&self, rng: &mut Rng) -> Option<f64> {
        if self.is_ideal() {
            return Some(0.0);
        }
        if rng.chance(self.dropout) {
            return None;
        }
        let jitter = if self.jitter_ms > 0.0 { rng.range(-self.jitter_ms, self.jitter_ms) } else { 0.0 };
        Some((self.delay_ms + jitter).max(0.0))
    }

    /// The fate of one message in whole ticks of `dt` seconds.
    pub fn draw_ticks(&self, dt: f64, rng: &mut Rng) -> Option<u64> {
        self.draw_ms(rng).map(|ms| (ms / (1000.0 * dt)).round() as u64)
    }
}

/// A FIFO of messages in flight, delivered at whole ticks (the centralized simulator's network).
#[derive(Clone, Debug)]
pub struct TickChannel<T> {
    in_flight: VecDeque<(u64, T)>,
}

impl<T> Default for TickChannel<T> {
    fn default() -> Self {
        TickChannel { in_flight: VecDeque::new() }
    }
}

impl<T> TickChannel<T> {
    /// Sends `msg` at tick `now`; returns false if the link lost it.
    pub fn send(&mut self, link: &LinkModel, dt: f64, now: u64, msg: T, rng: &mut Rng) -> bool {
        match link.draw_ticks(dt, rng) {
            Some(d) => {
                self.in_flight.push_back((now + d, msg));
                true
            }
            None => false,
        }
    }

    /// Removes and returns every message due at or before `now` (in send order; with jitter a
    /// later message can arrive before an earlier one, as on a real network).
    pub fn deliver(&mut self, now: u64) -> Vec<T> {
        let mut due = Vec::new();
        let mut keep = VecDeque::with_capacity(self.in_flight.len());
        while let Some((at, m)) = self.in_flight.pop_front() {
            if at <= now {
                due.push(m);
            } else {
                keep.push_back((at, m));
            }
        }
        self.in_flight = keep;
        due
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
            match link.draw_ms(&mut rng) {
                None => lost += 1,
                Some(d) => assert!((10.0..=30.0).contains(&d)),
            }
        }
        let rate = lost as f64 / n as f64;
        assert!((rate - 0.1).abs() < 0.005, "loss rate {rate}");
    }

    #[test]
    fn tick_channel_delivers_on_time() {
        let link = LinkModel { delay_ms: 30.0, jitter_ms: 0.0, dropout: 0.0 };
        let mut rng = Rng::new(0);
        let mut ch = TickChannel::default();
        assert!(ch.send(&link, 0.01, 5, "a", &mut rng));
        assert!(ch.deliver(7).is_empty());
        assert_eq!(ch.deliver(8), vec!["a"]);
        assert!(ch.deliver(9).is_empty());
    }
}

/// Messages held back until a wall-clock time (s, driver's monotonic origin): the networked
/// processes' emulation of delay.
#[derive(Debug)]
pub struct DelayQueue<T> {
    items: Vec<(f64, u64, T)>,
    seq: u64,
}

impl<T> Default for DelayQueue<T> {
    fn default() -> Self {
        DelayQueue { items: Vec::new(), seq: 0 }
    }
}

impl<T> DelayQueue<T> {
    /// Holds `msg` until `due`.
    pub fn push(&mut self, due: f64, msg: T) {
        self.seq += 1;
        self.items.push((due, self.seq, msg));
    }

    /// The earliest due time, if any.
    pub fn next_due(&self) -> Option<f64> {
        self.items.iter().map(|(d, _, _)| *d).min_by(f64::total_cmp)
    }

    /// Removes and returns every message due at or before `now`, earliest first.
    pub fn pop_due(&mut self, now: f64) -> Vec<T> {
        let mut due: Vec<(f64, u64, T)> = Vec::new();
        let mut i = 0;
        while i < self.items.len() {
            if self.items[i].0 <= now {
                due.push(self.items.swap_remove(i));
            } else {
                i += 1;
            }
        }
        due.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        due.into_iter().map(|(_, _, m)| m).collect()
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}
