//! The process's periodic chores on one thread of their own: the `SO_LINGER` watcher
//! ([`crate::linger`]) and the parent watch (`mission_process::exit_with_parent`).
//!
//! Why a thread, and why one: a chore must run while Zenoh's only runtime thread is stuck (a
//! close blocked by a lingering socket is the very thing the watcher undoes), so it cannot be a
//! task on that runtime; and every thread of a process is a context switch when it wakes, so
//! the chores share one (issue 24: an agent is three threads — `main`, Zenoh's `app-0` and
//! this one). A chore is a plain function called every period; it must be quick and must never
//! block (it delays the others).

use std::sync::{Mutex, OnceLock};
use std::thread::Thread;
use std::time::{Duration, Instant};

struct Chore {
    period: Duration,
    next: Instant,
    run: Box<dyn FnMut() + Send>,
}

struct Chores {
    list: Mutex<Vec<Chore>>,
    thread: OnceLock<Option<Thread>>,
}

fn chores() -> &'static Chores {
    static CHORES: OnceLock<Chores> = OnceLock::new();
    CHORES.get_or_init(|| Chores { list: Mutex::new(Vec::new()), thread: OnceLock::new() })
}

/// Runs `run` every `period`, first at once, on the chores thread (started by the first
/// chore). Fails only if the thread cannot be started.
pub fn every(period: Duration, run: impl FnMut() + Send + 'static) -> std::io::Result<()> {
    let c = chores();
    lock(&c.list).push(Chore { period, next: Instant::now(), run: Box::new(run) });
    let thread = c
        .thread
        .get_or_init(|| std::thread::Builder::new().name("chores".into()).spawn(work).ok().map(|h| h.thread().clone()));
    match thread {
        // A chore added while the thread sleeps runs now, not at the end of that sleep.
        Some(t) => {
            t.unpark();
            Ok(())
        }
        None => Err(std::io::Error::other("cannot start the chores thread")),
    }
}

fn lock(m: &Mutex<Vec<Chore>>) -> std::sync::MutexGuard<'_, Vec<Chore>> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn work() {
    let c = chores();
    loop {
        let mut list = lock(&c.list);
        let now = Instant::now();
        for chore in list.iter_mut().filter(|c| c.next <= now) {
            (chore.run)();
            // Late chores are not made up: the next is a period after this one ran.
            chore.next = now + chore.period;
        }
        let next = list.iter().map(|c| c.next).min();
        drop(list);
        match next {
            Some(at) => std::thread::park_timeout(at.saturating_duration_since(Instant::now())),
            None => std::thread::park(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;

    #[test]
    fn chores_run_at_once_then_every_period_on_one_thread() {
        let (tx, rx) = mpsc::channel::<(&'static str, Option<String>)>();
        let name = || std::thread::current().name().map(str::to_string);
        let fast = tx.clone();
        every(Duration::from_millis(10), move || {
            let _ = fast.send(("fast", name()));
        })
        .unwrap();
        every(Duration::from_secs(3600), move || {
            let _ = tx.send(("hourly", name()));
        })
        .unwrap();
        // Each run is waited for with a deadline; no fixed sleep.
        let deadline = Instant::now() + Duration::from_secs(10);
        let (mut fast_runs, mut hourly_runs) = (0, 0);
        while fast_runs < 10 {
            let left = deadline.saturating_duration_since(Instant::now());
            let (which, thread) = rx.recv_timeout(left).expect("the chores stopped running");
            assert_eq!(thread.as_deref(), Some("chores"), "{which} ran on another thread");
            match which {
                "fast" => fast_runs += 1,
                _ => hourly_runs += 1,
            }
        }
        // Ten runs of the 10 ms chore (≥ 90 ms): the hourly one ran once, at its start, not again.
        assert_eq!(hourly_runs, 1, "the hourly chore ran {hourly_runs} times");
    }
}
