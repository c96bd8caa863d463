//! The in-process team's agents stepped on several threads (issue 35), deterministically: the
//! agents that act at one instant are independent (each its own state, its own link's draws),
//! so each thread takes a contiguous share of them, and the team routes what they sent
//! afterwards, in id order, as one after the other would.
//!
//! Scoped threads, started per instant, not a pool and no new dependency: a 1 000-robot
//! instant is ~1 ms of work, so starting a thread (~20 µs) is noise, and a run with rayon's
//! pool measured no faster (issue 35's note).

/// The fewest agents worth a thread of their own: below it, starting one (~20 µs) costs more
/// than it saves.
pub const MIN_PER_THREAD: usize = 64;

/// Calls `f(&mut a[i], &mut b[i])` for every i, on up to `threads` threads (the caller's
/// among them), each taking one contiguous share.
pub fn zip<A: Send, B: Send>(threads: usize, a: &mut [A], b: &mut [B], f: impl Fn(&mut A, &mut B) + Sync) {
    assert_eq!(a.len(), b.len(), "one b for every a");
    let threads = threads.min(a.len() / MIN_PER_THREAD).max(1);
    if threads == 1 {
        a.iter_mut().zip(b.iter_mut()).for_each(|(x, y)| f(x, y));
        return;
    }
    let share = a.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|s| {
        let mut parts = a.chunks_mut(share).zip(b.chunks_mut(share));
        let first = parts.next().expect("threads ≥ 2 shares");
        for (xs, ys) in parts {
            s.spawn(move || xs.iter_mut().zip(ys.iter_mut()).for_each(|(x, y)| f(x, y)));
        }
        first.0.iter_mut().zip(first.1.iter_mut()).for_each(|(x, y)| f(x, y));
    });
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_element_is_visited_once_with_any_number_of_threads() {
        for threads in [1, 2, 3, 8] {
            for n in [0, 1, 63, 64, 129, 1000] {
                let mut a: Vec<u64> = (0..n).collect();
                let mut b = vec![0u64; n as usize];
                super::zip(threads, &mut a, &mut b, |x, y| {
                    *y = *x * 2 + 1;
                    *x += 1;
                });
                assert!(a.iter().enumerate().all(|(i, &x)| x == i as u64 + 1), "threads {threads}, n {n}");
                assert!(b.iter().enumerate().all(|(i, &y)| y == 2 * i as u64 + 1), "threads {threads}, n {n}");
            }
        }
    }
}
