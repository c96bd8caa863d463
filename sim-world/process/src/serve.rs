//! The world serves its mission (what an agent's `mission_net::fetch` asks for) from a thread of
//! its own, never from Zenoh's.
//!
//! A reply takes its query's congestion control, and a Zenoh `get` asks with `Block` by default
//! (ours and any other client's). On a full transmit queue, a blocking push waits for Zenoh's
//! transmit task to drain it; the world's loop and that task share Zenoh's one thread
//! (`mission_process::run_on_zenoh`, issue 24). Answered from the loop, a burst of queries (a
//! hundred agents fetching a 9 KB mission at start-up: ~900 KB against a queue of two 64 KB
//! batches) stopped the thread until Zenoh gave up and closed the world's link after its
//! `wait_before_close` of 5 s — again and again, so that agents gave up after 30 s
//! (BENCHMARKS.md, issue 24). Zenoh's callback only hands the query over, and this thread
//! replies: it may wait, while Zenoh's thread transmits.
//!
//! The hand-over never blocks and never drops on Zenoh's thread either: dropping a query sends
//! its final message, a blocking push too. A flood is dropped here, past [`BACKLOG`] waiting;
//! the asker asks again.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::sync::Arc;

use zenoh::query::{Query, Queryable};
use zenoh::Wait;

/// Queries waiting for the replier beyond which new ones are dropped (answered by nobody):
/// ten times a 100-robot team fetching at once.
pub const BACKLOG: usize = 1000;

/// The mission's queryable and its replier thread; both end with the session.
pub struct MissionServer {
    _queryable: Queryable<()>,
}

impl MissionServer {
    /// Declares `key` on `session` and answers every query on it with `reply` (the encoded
    /// mission).
    pub async fn start(session: &zenoh::Session, key: String, reply: Vec<u8>) -> anyhow::Result<MissionServer> {
        let (tx, rx) = mpsc::channel::<Query>();
        let waiting = Arc::new(AtomicUsize::new(0));
        let w = waiting.clone();
        let reply_key = key.clone();
        std::thread::Builder::new().name("replier".into()).spawn(move || {
            for q in rx {
                let backlog = w.fetch_sub(1, Ordering::Relaxed);
                if backlog > BACKLOG {
                    tracing::debug!(backlog, "a mission query dropped: too many waiting");
                    continue;
                }
                if let Err(e) = q.reply(&reply_key, reply.clone()).wait() {
                    tracing::warn!(error = %e, "answering a mission query failed");
                }
            }
        })?;
        let queryable = session
            .declare_queryable(key)
            .callback(move |q| {
                waiting.fetch_add(1, Ordering::Relaxed);
                // The replier ends only with this callback (when the queryable goes).
                let _ = tx.send(q);
            })
            .await
            .map_err(|e| anyhow::anyhow!("zenoh: {e}"))?;
        Ok(MissionServer { _queryable: queryable })
    }
}
