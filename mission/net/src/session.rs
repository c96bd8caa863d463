//! A process's life across Zenoh sessions: when to replace the session, sans I/O
//! ([`SessionLife`]), and opening one ([`open`]).
//!
//! One session at a time. A robot whose address inside its `--listen-subnet` changes (its radio
//! back on another address), or whose session is deaf to a linked peer
//! ([`crate::redial::Directory::deaf`]: Zenoh kept a link on which one side's declarations were
//! lost), opens a new session listening at its address — its links are all new — and claims
//! its id again, keeping its node, its id and its records; the peers see a new session, with
//! nothing stale to confuse. At the same address, the old session's listener may take a
//! moment to be released: a new session's "address in use" ([`NetError::AddressInUse`]) is
//! retried until [`ADDRESS_IN_USE_S`], then is the error. The first session gets no such
//! grace: a port in use at start is the user's to fix.

use std::collections::VecDeque;

use crate::{NetError, ZenohArgs};

/// How often the host's listen addresses are read for a change (s).
pub const ADDRESS_CHECK_S: f64 = 1.0;
/// How long a new session's "address in use" is retried (s): the old session's listener was
/// seen released within a few hundred ms; 5 s covers a loaded host.
pub const ADDRESS_IN_USE_S: f64 = 5.0;
/// The pause between two attempts to open (s).
pub const REOPEN_RETRY_S: f64 = 0.1;

/// Why a session is replaced.
#[derive(Clone, Debug, PartialEq)]
pub enum Why {
    /// The host's listen endpoints changed (`from` as the session opened).
    Moved { from: Option<Vec<String>>, to: Vec<String> },
    /// The session is deaf to a peer it is linked to.
    Deaf { peer: String },
}

/// What the process's session life asks its driver to do next.
#[derive(Debug)]
pub enum SessionStep {
    /// Open a session, then [`SessionLife::handle_opened`].
    Open,
    /// The session is up: claim the id, declare, run.
    Up,
    /// Read the host's listen endpoints ([`ZenohArgs::listen_endpoints`]) and hand them to
    /// [`SessionLife::handle_address`].
    CheckAddress,
    /// Undeclare everything and close the session (a [`SessionStep::Open`] follows).
    Close(Why),
    /// Stop: the node's last words, close the session, exit.
    Stop,
    /// Give up.
    Failed(NetError),
}

#[derive(Clone, Debug, PartialEq)]
enum State {
    /// An open is under way; "address in use" is retried until `until`.
    Opening {
        until: f64,
    },
    /// Open again at `at`.
    Retry {
        at: f64,
        until: f64,
    },
    /// The session is up, opened listening on `listening`; the address is read at `check`.
    Up {
        listening: Option<Vec<String>>,
        check: f64,
    },
    Done,
}

/// When a process's session is opened, replaced and given up, sans I/O, time in seconds.
///
/// The contract, as the other machines of this crate: feed it with `handle_opened`,
/// `handle_address`, `handle_deaf`, `handle_stop` and `handle_timeout`; drain
/// [`SessionLife::poll`] until `None`; sleep until [`SessionLife::poll_timeout`] (only the
/// `handle_*` calls change it).
#[derive(Debug)]
pub struct SessionLife {
    watch_address: bool,
    state: State,
    out: VecDeque<SessionStep>,
}

impl SessionLife {
    /// A process starting at `now`; with `watch_address` (it listens inside a subnet), its
    /// address is watched for a change.
    pub fn new(now: f64, watch_address: bool) -> SessionLife {
        SessionLife { watch_address, state: State::Opening { until: now }, out: VecDeque::from([SessionStep::Open]) }
    }

    /// The outcome of [`SessionStep::Open`]: the session opened listening on `listening` (the
    /// host's listen endpoints, if they could be read), or the error.
    pub fn handle_opened(&mut self, now: f64, opened: Result<Option<Vec<String>>, NetError>) {
        let State::Opening { until } = self.state else { return };
        match opened {
            Ok(listening) => {
                self.state = State::Up { listening, check: now + ADDRESS_CHECK_S };
                self.out.push_back(SessionStep::Up);
            }
            Err(e @ NetError::AddressInUse(_)) if now < until => {
                tracing::debug!(error = %e, "the old session's listener is not released yet");
                self.state = State::Retry { at: now + REOPEN_RETRY_S, until };
            }
            Err(e) => self.fail(e),
        }
    }

    /// The host's listen endpoints, read at `now` after [`SessionStep::CheckAddress`]. While
    /// they cannot be read (the address is gone: a cut) nothing changes; a new one moves the
    /// session there.
    pub fn handle_address(&mut self, now: f64, endpoints: Result<Vec<String>, NetError>) {
        let State::Up { listening, .. } = &self.state else { return };
        let Ok(to) = endpoints else { return };
        if Some(&to) != listening.as_ref() {
            tracing::warn!(from = ?listening, to = ?to, "this host's address changed: opening a new session there");
            let from = listening.clone();
            self.replace(now, Why::Moved { from, to });
        }
    }

    /// The session's re-dialler found it deaf to `peer`.
    pub fn handle_deaf(&mut self, now: f64, peer: &str) {
        if matches!(self.state, State::Up { .. }) {
            tracing::warn!(%peer, "deaf to a linked peer: opening a new session");
            self.replace(now, Why::Deaf { peer: peer.to_string() });
        }
    }

    /// The process is asked to stop (a signal, the parent gone).
    pub fn handle_stop(&mut self, _now: f64) {
        if self.state != State::Done {
            self.out.push_back(SessionStep::Stop);
            self.state = State::Done;
        }
    }

    /// Time passed: an open to retry, an address to read.
    pub fn handle_timeout(&mut self, now: f64) {
        match &mut self.state {
            State::Retry { at, until } if now >= *at => {
                self.state = State::Opening { until: *until };
                self.out.push_back(SessionStep::Open);
            }
            State::Up { check, .. } if self.watch_address && now >= *check => {
                *check = now + ADDRESS_CHECK_S;
                self.out.push_back(SessionStep::CheckAddress);
            }
            _ => {}
        }
    }

    fn replace(&mut self, now: f64, why: Why) {
        self.out.push_back(SessionStep::Close(why));
        self.out.push_back(SessionStep::Open);
        self.state = State::Opening { until: now + ADDRESS_IN_USE_S };
    }

    fn fail(&mut self, e: NetError) {
        self.out.push_back(SessionStep::Failed(e));
        self.state = State::Done;
    }

    /// The next thing to do, if any.
    pub fn poll(&mut self) -> Option<SessionStep> {
        self.out.pop_front()
    }

    /// When [`SessionLife::handle_timeout`] is next due.
    pub fn poll_timeout(&self) -> Option<f64> {
        match self.state {
            State::Retry { at, .. } => Some(at),
            State::Up { check, .. } if self.watch_address => Some(check),
            _ => None,
        }
    }
}

/// A Zenoh session and the runtime it was opened on (the re-dialler dials on the runtime).
pub type Opened = (zenoh::Session, zenoh::internal::runtime::Runtime);

/// Opens the session `life` asks for ([`SessionStep::Open`], retried as it says), with
/// `zenoh`'s arguments; `clock` is the origin of `life`'s time. Returns at
/// [`SessionStep::Up`]. Any other step at this point is a caller's bug, reported as an error.
pub async fn open(life: &mut SessionLife, zenoh: &ZenohArgs, clock: std::time::Instant) -> Result<Opened, NetError> {
    let now = || clock.elapsed().as_secs_f64();
    let mut opened = None;
    loop {
        while let Some(step) = life.poll() {
            match step {
                SessionStep::Open => match zenoh.open_with_runtime().await {
                    Ok(s) => {
                        opened = Some(s);
                        life.handle_opened(now(), Ok(zenoh.listen_endpoints().ok()));
                    }
                    Err(e) => life.handle_opened(now(), Err(e)),
                },
                SessionStep::Up => return opened.ok_or_else(|| NetError::Zenoh("up without a session".into())),
                SessionStep::Failed(e) => return Err(e),
                other => return Err(NetError::Zenoh(format!("{other:?} while opening a session"))),
            }
        }
        let Some(at) = life.poll_timeout() else { return Err(NetError::Zenoh("opening stalled".into())) };
        tokio::time::sleep_until((clock + std::time::Duration::from_secs_f64(at.max(0.0))).into()).await;
        life.handle_timeout(now());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mission::exit::BadInput;

    fn in_use() -> NetError {
        NetError::AddressInUse(BadInput("cannot listen on tcp/127.0.0.1:7448: address in use".into()))
    }

    fn drain(l: &mut SessionLife) -> Vec<SessionStep> {
        std::iter::from_fn(|| l.poll()).collect()
    }

    fn eps(e: &[&str]) -> Vec<String> {
        e.iter().map(|s| s.to_string()).collect()
    }

    fn up(l: &mut SessionLife, now: f64, listening: &[&str]) {
        assert!(matches!(drain(l).as_slice(), [SessionStep::Open]));
        l.handle_opened(now, Ok(Some(eps(listening))));
        assert!(matches!(drain(l).as_slice(), [SessionStep::Up]));
    }

    #[test]
    fn a_port_in_use_at_start_is_the_users_at_once() {
        let mut l = SessionLife::new(0.0, false);
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Open]));
        l.handle_opened(0.0, Err(in_use()));
        match drain(&mut l).as_slice() {
            [SessionStep::Failed(e)] => assert_eq!(mission::exit::status_of(e), 2, "{e}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(l.poll_timeout(), None);
    }

    #[test]
    fn a_deaf_link_reopens_and_address_in_use_is_retried_until_the_deadline_then_fails() {
        let mut l = SessionLife::new(0.0, false);
        up(&mut l, 0.0, &["tcp/127.0.0.1:7448"]);
        assert_eq!(l.poll_timeout(), None, "no address to watch");
        l.handle_deaf(10.0, "ab12");
        match drain(&mut l).as_slice() {
            [SessionStep::Close(Why::Deaf { peer }), SessionStep::Open] => assert_eq!(peer, "ab12"),
            other => panic!("{other:?}"),
        }
        // The old listener is not released yet: retried every REOPEN_RETRY_S …
        l.handle_opened(10.0, Err(in_use()));
        assert!(drain(&mut l).is_empty());
        assert_eq!(l.poll_timeout(), Some(10.0 + REOPEN_RETRY_S));
        l.handle_timeout(10.05);
        assert!(drain(&mut l).is_empty(), "retried early");
        l.handle_timeout(10.0 + REOPEN_RETRY_S);
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Open]));
        // … and succeeds: up again, at the same address.
        l.handle_opened(10.2, Ok(Some(eps(&["tcp/127.0.0.1:7448"]))));
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Up]));

        // Deaf again; this time the address stays in use: an error once ADDRESS_IN_USE_S is over.
        l.handle_deaf(20.0, "ab12");
        drain(&mut l);
        let mut now = 20.0;
        loop {
            l.handle_opened(now, Err(in_use()));
            if let [SessionStep::Failed(e)] = drain(&mut l).as_slice() {
                assert!(matches!(e, NetError::AddressInUse(_)), "{e}");
                break;
            }
            now = l.poll_timeout().expect("a retry");
            l.handle_timeout(now);
            assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Open]));
        }
        assert!((20.0 + ADDRESS_IN_USE_S..20.0 + ADDRESS_IN_USE_S + REOPEN_RETRY_S + 1e-9).contains(&now), "{now}");
        // Any other error is not retried.
        let mut l = SessionLife::new(0.0, false);
        up(&mut l, 0.0, &[]);
        l.handle_deaf(1.0, "ab12");
        drain(&mut l);
        l.handle_opened(1.0, Err(NetError::Zenoh("boom".into())));
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Failed(NetError::Zenoh(_))]));
    }

    #[test]
    fn an_address_change_moves_the_session_but_a_vanished_address_does_not() {
        let mut l = SessionLife::new(0.0, true);
        up(&mut l, 0.0, &["tcp/10.0.0.5:7448"]);
        assert_eq!(l.poll_timeout(), Some(ADDRESS_CHECK_S));
        l.handle_timeout(ADDRESS_CHECK_S);
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::CheckAddress]));
        l.handle_address(1.0, Ok(eps(&["tcp/10.0.0.5:7448"])));
        assert!(drain(&mut l).is_empty(), "the same address");
        // The cut: no address in the subnet at all; nothing to do.
        l.handle_timeout(2.0);
        drain(&mut l);
        l.handle_address(2.0, Err(NetError::Bad(BadInput("no address in 10.0.0.0/24".into()))));
        assert!(drain(&mut l).is_empty());
        // Back, on another address: a new session there.
        l.handle_timeout(3.0);
        drain(&mut l);
        l.handle_address(3.0, Ok(eps(&["tcp/10.0.0.9:7448"])));
        match drain(&mut l).as_slice() {
            [SessionStep::Close(Why::Moved { from, to }), SessionStep::Open] => {
                assert_eq!(from.as_deref(), Some(&eps(&["tcp/10.0.0.5:7448"])[..]));
                assert_eq!(to, &eps(&["tcp/10.0.0.9:7448"]));
            }
            other => panic!("{other:?}"),
        }
        // Deafness and addresses are not judged while opening.
        l.handle_deaf(3.1, "ab12");
        l.handle_address(3.1, Ok(eps(&["tcp/10.0.0.1:7448"])));
        assert!(drain(&mut l).is_empty());
        l.handle_opened(3.2, Ok(Some(eps(&["tcp/10.0.0.9:7448"]))));
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Up]));
    }

    #[test]
    fn a_stop_ends_the_life_in_any_state() {
        let mut l = SessionLife::new(0.0, true);
        up(&mut l, 0.0, &[]);
        l.handle_stop(0.5);
        assert!(matches!(drain(&mut l).as_slice(), [SessionStep::Stop]));
        l.handle_deaf(1.0, "ab12");
        l.handle_timeout(5.0);
        l.handle_stop(5.0);
        assert!(drain(&mut l).is_empty());
        assert_eq!(l.poll_timeout(), None);
    }
}
