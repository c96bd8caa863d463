//! The mission fetch: whom to believe, sans I/O ([`MissionFetch`]), and its thin Zenoh driver
//! ([`fetch_mission`]).
//!
//! Only a session that holds the world's liveliness token (`alive/world/<zid>`) is asked and
//! believed: a reply is taken only if Zenoh says that session sent it, it is at most the wire's
//! size limit, the mission is named as the team, and it passes every check of a mission file
//! (its upper bounds included). Anything else is refused and logged, and asking goes on (issue
//! 11: any peer could answer before, and a fake `rate_hz = 1e10` panicked every agent).

use std::collections::VecDeque;

use mission::keys::{Keys, Token};
use mission::wire::{self, Body};
use mission::{Mission, SpecError};

/// Why the mission could not be fetched.
#[derive(Debug, thiserror::Error)]
pub enum FetchError {
    #[error("could not fetch the mission: no world answered on key {key} within {timeout_s:.0} s (is the world running and reachable?)")]
    NoAnswer { key: String, timeout_s: f64 },
    /// The world served a mission this build refuses (the user's to fix: exit status 2).
    #[error("{0}")]
    Mission(#[source] SpecError),
    #[error("zenoh get: {0}")]
    Zenoh(String),
}

/// Seconds between two rounds of asking (with nobody serving the key, a query ends at once).
pub const RETRY_S: f64 = 0.2;

/// One reply to the mission query, as the driver saw it.
#[derive(Clone, Debug)]
pub enum Reply {
    /// A sample from session `from` (Zenoh's replier id, if it gave one).
    Sample { from: Option<String>, bytes: Vec<u8> },
    /// A sample over the wire's size limit, not copied.
    TooLarge { from: Option<String>, len: usize },
}

/// What the fetch asks its driver to do next.
#[derive(Debug)]
pub enum FetchStep {
    /// Ask who holds a world token (`alive/world/*`), then [`MissionFetch::handle_worlds`].
    QueryWorlds,
    /// Ask for the mission, every reply kept (no consolidation: Zenoh's merge would let a
    /// forger's win), then [`MissionFetch::handle_replies`].
    Ask,
    /// The mission, believed.
    Done(Box<Mission>),
    /// Given up.
    Failed(FetchError),
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum State {
    Worlds,
    Replies,
    Pause { at: f64 },
    Done,
}

/// The mission fetch of team `keys`, sans I/O, time in seconds as an argument: feed it with
/// `handle_worlds`, `handle_replies` and `handle_timeout`; drain [`MissionFetch::poll`]; sleep
/// until [`MissionFetch::poll_timeout`] (only the `handle_*` calls change it).
#[derive(Debug)]
pub struct MissionFetch {
    keys: Keys,
    timeout: f64,
    deadline: f64,
    worlds: Vec<String>,
    /// The last world-served mission that failed our checks: at the deadline, that is the
    /// user's to fix (exit status 2), not a missing world.
    refused: Option<SpecError>,
    said: bool,
    state: State,
    out: VecDeque<FetchStep>,
}

impl MissionFetch {
    /// A fetch started at `now` that gives up `timeout` seconds later.
    pub fn new(keys: &Keys, now: f64, timeout: f64) -> MissionFetch {
        let mut out = VecDeque::new();
        out.push_back(FetchStep::QueryWorlds);
        MissionFetch {
            keys: keys.clone(),
            timeout,
            deadline: now + timeout,
            worlds: Vec::new(),
            refused: None,
            said: false,
            state: State::Worlds,
            out,
        }
    }

    /// The tokens answering [`FetchStep::QueryWorlds`].
    pub fn handle_worlds(&mut self, now: f64, tokens: &[Token]) {
        if self.state != State::Worlds {
            return;
        }
        self.worlds = tokens
            .iter()
            .filter_map(|t| match t {
                Token::World { zid } => Some(zid.clone()),
                _ => None,
            })
            .collect();
        if self.worlds.is_empty() {
            self.again(now);
        } else {
            self.out.push_back(FetchStep::Ask);
            self.state = State::Replies;
        }
    }

    /// Every reply to [`FetchStep::Ask`]: believed if every reply from a world-token holder
    /// that passes the checks carries the same mission text (two sessions holding a world
    /// token and serving different missions: believe neither, and ask again — the forger's,
    /// or a stale world's, goes away).
    pub fn handle_replies(&mut self, now: f64, replies: &[Reply]) {
        if self.state != State::Replies {
            return;
        }
        let mut accepted: Vec<(String, Mission)> = Vec::new();
        for r in replies {
            let (from, bytes) = match r {
                Reply::Sample { from, bytes } => (from, bytes),
                Reply::TooLarge { from, len } => {
                    tracing::warn!(from = ?from, bytes = len, "an oversized mission reply: refused");
                    continue;
                }
            };
            if !from.as_ref().is_some_and(|z| self.worlds.contains(z)) {
                tracing::warn!(from = ?from, worlds = ?self.worlds, "a mission reply from a session that holds no world token: refused");
                continue;
            }
            if bytes.len() > wire::MAX_MESSAGE_BYTES {
                tracing::warn!(bytes = bytes.len(), "an oversized mission reply: refused");
                continue;
            }
            // The mission's size is unknown before it is parsed: validate the team only.
            match wire::decode(bytes, self.keys.team(), usize::MAX) {
                Ok(Body::Mission { toml }) => {
                    let source =
                        format!("mission from {} (world {})", self.keys.mission(), from.as_deref().unwrap_or(""));
                    match Mission::parse(&source, &toml) {
                        Ok(m) if m.name == self.keys.team() => accepted.push((toml, m)),
                        Ok(m) => {
                            tracing::warn!(name = %m.name, team = %self.keys.team(), "a mission of another name: refused")
                        }
                        Err(e) => {
                            tracing::warn!(error = %e, "a mission that does not validate: refused");
                            self.refused = Some(e);
                        }
                    }
                }
                Ok(_) => tracing::warn!("unexpected reply on {}", self.keys.mission()),
                Err(e) => tracing::warn!(error = %e, "undecodable mission reply"),
            }
        }
        match accepted.as_slice() {
            [(text, _), rest @ ..] if rest.iter().all(|(t, _)| t == text) => {
                let (_, m) = accepted.swap_remove(0);
                self.out.push_back(FetchStep::Done(Box::new(m)));
                self.state = State::Done;
            }
            [] => self.again(now),
            _ => {
                tracing::warn!(n = accepted.len(), "world-token holders serve different missions; asking again");
                self.again(now)
            }
        }
    }

    /// No mission this round: give up at the deadline, else ask again after [`RETRY_S`].
    fn again(&mut self, now: f64) {
        if now >= self.deadline {
            let e = match self.refused.take() {
                Some(e) => FetchError::Mission(e),
                None => FetchError::NoAnswer { key: self.keys.mission(), timeout_s: self.timeout },
            };
            self.out.push_back(FetchStep::Failed(e));
            self.state = State::Done;
            return;
        }
        if !std::mem::replace(&mut self.said, true) {
            tracing::info!(key = %self.keys.mission(), "waiting for the world to serve the mission");
        }
        self.state = State::Pause { at: now + RETRY_S };
    }

    /// Time passed: after a pause, ask again.
    pub fn handle_timeout(&mut self, now: f64) {
        if let State::Pause { at } = self.state {
            if now >= at {
                self.out.push_back(FetchStep::QueryWorlds);
                self.state = State::Worlds;
            }
        }
    }

    /// The next thing to do, if any.
    pub fn poll(&mut self) -> Option<FetchStep> {
        self.out.pop_front()
    }

    /// When [`MissionFetch::handle_timeout`] is next due.
    pub fn poll_timeout(&self) -> Option<f64> {
        match self.state {
            State::Pause { at } => Some(at),
            _ => None,
        }
    }
}

/// Asks the world for the mission until `timeout` ([`MissionFetch`] decides whom to believe).
pub async fn fetch_mission(
    session: &zenoh::Session,
    keys: &Keys,
    timeout: std::time::Duration,
) -> Result<Mission, FetchError> {
    let clock = std::time::Instant::now();
    let now = || clock.elapsed().as_secs_f64();
    let mut f = MissionFetch::new(keys, 0.0, timeout.as_secs_f64());
    let z = |e: zenoh::Error| FetchError::Zenoh(e.to_string());
    loop {
        while let Some(step) = f.poll() {
            match step {
                FetchStep::QueryWorlds => {
                    let worlds = crate::claim::tokens_now(session, keys, keys.alive_worlds())
                        .await
                        .map_err(|e| FetchError::Zenoh(e.to_string()))?;
                    f.handle_worlds(now(), &worlds);
                }
                FetchStep::Ask => {
                    let replies = session
                        .get(keys.mission())
                        .consolidation(zenoh::query::ConsolidationMode::None)
                        .timeout(std::time::Duration::from_secs(1))
                        .await
                        .map_err(z)?;
                    let mut got = Vec::new();
                    while let Ok(reply) = replies.recv_async().await {
                        let from = reply.replier_id().map(|g| g.zid().to_string());
                        let Ok(sample) = reply.result() else { continue };
                        let len = sample.payload().len();
                        got.push(if len > wire::MAX_MESSAGE_BYTES {
                            Reply::TooLarge { from, len }
                        } else {
                            Reply::Sample { from, bytes: sample.payload().to_bytes().into_owned() }
                        });
                    }
                    f.handle_replies(now(), &got);
                }
                FetchStep::Done(m) => return Ok(*m),
                FetchStep::Failed(e) => return Err(e),
            }
        }
        let Some(at) = f.poll_timeout() else { return Err(FetchError::Zenoh("the fetch stalled".into())) };
        tokio::time::sleep_until((clock + std::time::Duration::from_secs_f64(at.max(0.0))).into()).await;
        f.handle_timeout(now());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn team_mission(name: &str) -> Mission {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../missions/hexagon.toml")).unwrap();
        Mission::parse("hexagon", &text).unwrap().with_name(name).unwrap()
    }

    fn served(team: &str, m: &Mission) -> Vec<u8> {
        wire::encode(team, &Body::Mission { toml: m.to_toml() })
    }

    fn world(zid: &str) -> Token {
        Token::World { zid: zid.into() }
    }

    fn from(zid: &str, bytes: Vec<u8>) -> Reply {
        Reply::Sample { from: Some(zid.into()), bytes }
    }

    fn drain(f: &mut MissionFetch) -> Vec<FetchStep> {
        std::iter::from_fn(|| f.poll()).collect()
    }

    /// Asks once: the worlds, then the replies; what the fetch says then.
    fn round(f: &mut MissionFetch, now: f64, worlds: &[Token], replies: &[Reply]) -> Vec<FetchStep> {
        assert!(matches!(drain(f).as_slice(), [FetchStep::QueryWorlds]));
        f.handle_worlds(now, worlds);
        if worlds.is_empty() {
            return drain(f);
        }
        assert!(matches!(drain(f).as_slice(), [FetchStep::Ask]));
        f.handle_replies(now, replies);
        drain(f)
    }

    #[test]
    fn only_a_world_token_holder_is_believed() {
        let keys = Keys::new("t1");
        let m = team_mission("t1");
        let mut f = MissionFetch::new(&keys, 0.0, 5.0);
        // A forger without a world token answers first (and a session Zenoh names not at all).
        let mut forged = m.clone();
        forged.targets[0].target.scale *= 2.0;
        let steps = round(
            &mut f,
            0.0,
            &[world("aa")],
            &[from("bb", served("t1", &forged)), Reply::Sample { from: None, bytes: served("t1", &m) }],
        );
        assert!(steps.is_empty(), "{steps:?}");
        assert_eq!(f.poll_timeout(), Some(RETRY_S));
        f.handle_timeout(RETRY_S);
        let steps =
            round(&mut f, RETRY_S, &[world("aa")], &[from("bb", served("t1", &m)), from("aa", served("t1", &m))]);
        match steps.as_slice() {
            [FetchStep::Done(got)] => assert_eq!(got.to_toml(), m.to_toml()),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn two_worlds_serving_different_missions_are_both_disbelieved_until_one_goes() {
        let keys = Keys::new("t1");
        let m = team_mission("t1");
        let mut other = m.clone();
        other.targets[0].target.scale *= 2.0;
        let mut f = MissionFetch::new(&keys, 0.0, 5.0);
        let both = [world("aa"), world("cc")];
        let steps = round(&mut f, 0.0, &both, &[from("aa", served("t1", &m)), from("cc", served("t1", &other))]);
        assert!(steps.is_empty(), "{steps:?}");
        f.handle_timeout(RETRY_S);
        let steps = round(&mut f, RETRY_S, &both, &[from("aa", served("t1", &m)), from("cc", served("t1", &m))]);
        assert!(matches!(steps.as_slice(), [FetchStep::Done(_)]), "the same text twice is one mission");
    }

    #[test]
    fn another_team_an_oversize_or_garbage_is_refused_and_asking_goes_on_to_the_deadline() {
        let keys = Keys::new("t1");
        let mut f = MissionFetch::new(&keys, 0.0, 1.0);
        let replies = [
            from("aa", served("t2", &team_mission("t2"))),
            from("aa", served("t1", &team_mission("t2"))),
            from("aa", vec![1, 2, 3]),
            Reply::TooLarge { from: Some("aa".into()), len: wire::MAX_MESSAGE_BYTES + 1 },
        ];
        let mut now = 0.0;
        loop {
            let steps = round(&mut f, now, &[world("aa")], &replies);
            if let [FetchStep::Failed(e)] = steps.as_slice() {
                assert!(matches!(e, FetchError::NoAnswer { .. }), "{e}");
                assert!(now >= 1.0);
                break;
            }
            assert!(steps.is_empty(), "{steps:?}");
            now = f.poll_timeout().expect("asks again");
            f.handle_timeout(now);
        }
        assert!(now < 1.0 + RETRY_S + 1e-9, "gave up late, at {now}");
    }

    #[test]
    fn no_world_means_waiting_and_a_world_mission_that_fails_the_checks_is_the_users() {
        let keys = Keys::new("t1");
        let mut f = MissionFetch::new(&keys, 0.0, 0.5);
        assert!(round(&mut f, 0.0, &[], &[]).is_empty());
        f.handle_timeout(RETRY_S);
        // A world serving a mission this build refuses (text that does not validate).
        let bad = wire::encode("t1", &Body::Mission { toml: "name = \"t1\"\nunknown = 1\n".into() });
        let steps = round(&mut f, RETRY_S, &[world("aa")], &[from("aa", bad.clone())]);
        assert!(steps.is_empty());
        f.handle_timeout(0.6);
        let steps = round(&mut f, 0.6, &[world("aa")], &[from("aa", bad)]);
        match steps.as_slice() {
            [FetchStep::Failed(e @ FetchError::Mission(_))] => assert_eq!(mission::exit::status_of(e), 2),
            other => panic!("{other:?}"),
        }
        // Nobody at all until the deadline: no answer.
        let mut f = MissionFetch::new(&keys, 0.0, 0.1);
        assert!(round(&mut f, 0.0, &[], &[]).is_empty());
        f.handle_timeout(RETRY_S);
        assert!(matches!(
            round(&mut f, RETRY_S, &[], &[]).as_slice(),
            [FetchStep::Failed(FetchError::NoAnswer { .. })]
        ));
    }
}
