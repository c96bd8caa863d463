//! The robot-id claim: who wins an id, sans I/O ([`Claimer`]), and its thin Zenoh driver
//! ([`Claiming`]).
//!
//! The protocol: look at the live tokens; declare a `claim/<i>/<zid>` token; wait `settle`
//! (long enough for the gossip of a fresh peer to reach everyone); then look again, at the
//! claims and holders of i **in one query** (a winner declares its holder token before it
//! drops its claim, so one snapshot always shows it one way or the other; two queries in a row
//! could miss both). A live holder of i always wins (so a running agent is never disturbed by a
//! newcomer); between two claimants settling at once, the lower zid wins. The winner declares
//! what it receives on, then `alive/<i>/<zid>`, drops its claim, and looks once more a quarter
//! of `settle` later: should another claimant have gone live on the same id at the same moment
//! (a twin), the higher zid yields and claims again.

use std::collections::{BTreeSet, VecDeque};

use mission::keys::{Keys, Token};

/// Why an id could not be claimed.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum ClaimError {
    /// The requested id is held (or being claimed first) by another session.
    #[error("robot id {id} is already taken by the agent with zenoh id {holder}; refusing to run a duplicate")]
    Taken { id: u32, holder: String },
    /// `--id auto` found no free id.
    #[error("no free robot id: all {n} ids of the mission are taken")]
    Full { n: usize },
    /// Another agent won the same id at the same moment and has the lower zid.
    #[error("robot id {id} was won at the same moment by the agent with zenoh id {holder}")]
    Twin { id: u32, holder: String },
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Which tokens a [`ClaimStep::Query`] asks for (the driver maps each to its key expression).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Query {
    /// Every live token of the team (`alive/**`): who holds which id.
    Holders,
    /// The claims and the holders of one id, in one query (`*/<id>/*`).
    TokensOf(u32),
    /// The holders of one id (`alive/<id>/*`): the twin check.
    HoldersOf(u32),
}

impl Query {
    /// The key expression of the query.
    pub fn key(self, keys: &Keys) -> String {
        match self {
            Query::Holders => keys.alive_all(),
            Query::TokensOf(id) => keys.tokens_of_id(id),
            Query::HoldersOf(id) => keys.alive_id(id),
        }
    }
}

/// What the claim asks its driver to do next.
#[derive(Debug, PartialEq)]
pub enum ClaimStep {
    /// Ask for the tokens alive now, then hand them to [`Claimer::handle_tokens`].
    Query(Query),
    /// Declare the claim token `claim/<id>/<me>`.
    DeclareClaim(u32),
    /// Undeclare the claim token.
    DropClaim,
    /// The id is won and still held by the claim token: declare everything the robot receives
    /// on, then call [`Claimer::handle_declared`] (the world sends sensing the moment it sees
    /// the holder token, so that comes after).
    Won(u32),
    /// Declare the holder token `alive/<id>/<me>`.
    DeclareHolder(u32),
    /// A twin won this id: undeclare the holder token and what was declared for it; the claim
    /// starts again (an `--id auto` agent may get another id).
    Retract(u32),
    /// The robot is up under this id: keep the holder token for the session's life.
    Live(u32),
    /// The claim failed for good.
    Failed(ClaimError),
}

/// How a claim is made: the team's size, the wanted id, the timings.
#[derive(Clone, Copy, Debug)]
pub struct ClaimRules {
    /// The mission's number of robots.
    pub n: usize,
    /// `Some(i)`: claim id i; `None`: any free id (`--id auto`).
    pub want: Option<u32>,
    /// `--id auto` only: the id to try first if it is free (the one held in the previous
    /// session, issue 33: an auto agent stays auto across sessions, and takes another free id
    /// rather than wait for a twin that kept its old one).
    pub prefer: Option<u32>,
    /// How long a claim settles before it counts (s).
    pub settle: f64,
    /// How long a fixed id held by another session is waited for before it is refused (s): a
    /// holder token that never moves a robot may be a forgery (open mode), and must not stop a
    /// real robot for good; a real duplicate is still refused, `wait` later.
    pub wait: f64,
}

/// Longest pause between two looks at a fixed id's holder (s).
const HOLDER_POLL_S: f64 = 0.5;

#[derive(Clone, Copy, Debug, PartialEq)]
enum State {
    /// Waiting for the answer to [`Query::Holders`].
    Looking,
    /// Look again at `at`.
    Pause {
        at: f64,
    },
    /// The claim of `id` is declared; judge it at `at`.
    Settling {
        id: u32,
        at: f64,
    },
    /// Waiting for the answer to [`Query::TokensOf`].
    Judging {
        id: u32,
    },
    /// [`ClaimStep::Won`] handed out; waiting for [`Claimer::handle_declared`].
    Declaring {
        id: u32,
    },
    /// The holder token is declared; look for a twin at `at`.
    Twins {
        id: u32,
        at: f64,
    },
    /// Waiting for the answer to [`Query::HoldersOf`].
    Checking {
        id: u32,
    },
    Done,
}

/// The id claim of session `me`, sans I/O, time in seconds as an argument.
///
/// The contract, as the other machines of this crate: feed it with [`Claimer::handle_tokens`]
/// (the answer to the last [`ClaimStep::Query`]), [`Claimer::handle_declared`] (after
/// [`ClaimStep::Won`]) and [`Claimer::handle_timeout`]; drain [`Claimer::poll`] until `None`;
/// sleep until [`Claimer::poll_timeout`]. Only the `handle_*` calls change that answer.
#[derive(Debug)]
pub struct Claimer {
    me: String,
    rules: ClaimRules,
    /// Where in the free ids this claimant starts: its zid is random, so that a hundred agents
    /// started at once settle in a round or two instead of all claiming the lowest free id and
    /// winning it one per round.
    spread: u64,
    /// Ids an `--id auto` claimant lost to a rival this round.
    lost: BTreeSet<u32>,
    give_up: f64,
    told: bool,
    state: State,
    out: VecDeque<ClaimStep>,
}

impl Claimer {
    /// A claim by session `me` (its Zenoh id) starting at `now`.
    pub fn new(me: &str, rules: ClaimRules, now: f64) -> Claimer {
        let spread = u64::from_str_radix(&me[..me.len().min(15)], 16).unwrap_or(0);
        let mut c = Claimer {
            me: me.to_string(),
            rules,
            spread,
            lost: BTreeSet::new(),
            give_up: 0.0,
            told: false,
            state: State::Done,
            out: VecDeque::new(),
        };
        c.start(now);
        c
    }

    fn start(&mut self, now: f64) {
        self.give_up = now + self.rules.wait;
        self.told = false;
        self.lost.clear();
        self.look();
    }

    fn look(&mut self) {
        self.out.push_back(ClaimStep::Query(Query::Holders));
        self.state = State::Looking;
    }

    fn fail(&mut self, e: ClaimError) {
        self.out.push_back(ClaimStep::Failed(e));
        self.state = State::Done;
    }

    /// The answer to the last [`ClaimStep::Query`]: the tokens alive at `now`. An answer the
    /// claim is not waiting for is ignored.
    pub fn handle_tokens(&mut self, now: f64, tokens: &[Token]) {
        match self.state {
            State::Looking => self.choose(now, tokens),
            State::Judging { id } => self.judge(now, id, tokens),
            State::Checking { id } => {
                let twin = tokens.iter().find_map(|t| match t {
                    Token::Robot { id: i, zid } if *i == id && *zid < self.me => Some(zid.clone()),
                    _ => None,
                });
                match twin {
                    Some(holder) => {
                        let e = ClaimError::Twin { id, holder };
                        tracing::info!(error = %e, "claiming again");
                        self.out.push_back(ClaimStep::Retract(id));
                        self.start(now);
                    }
                    None => {
                        self.out.push_back(ClaimStep::Live(id));
                        self.state = State::Done;
                    }
                }
            }
            _ => {}
        }
    }

    /// Which id to claim, from the holders alive now.
    fn choose(&mut self, now: f64, live: &[Token]) {
        let held = |id: u32| {
            live.iter().find_map(|t| match t {
                Token::Robot { id: i, zid } if *i == id && *zid != self.me => Some(zid.clone()),
                _ => None,
            })
        };
        let id = match self.rules.want {
            Some(i) => {
                if let Some(holder) = held(i) {
                    if now >= self.give_up {
                        return self.fail(ClaimError::Taken { id: i, holder });
                    }
                    if !std::mem::replace(&mut self.told, true) {
                        tracing::warn!(id = i, %holder, wait_s = self.rules.wait, "robot id held by another session; waiting for it to go");
                    }
                    self.state = State::Pause { at: now + self.rules.settle.min(HOLDER_POLL_S) };
                    return;
                }
                i
            }
            None => {
                let n = self.rules.n;
                let free: Vec<u32> = (0..n as u32).filter(|&i| held(i).is_none() && !self.lost.contains(&i)).collect();
                if free.is_empty() {
                    return self.fail(ClaimError::Full { n });
                }
                match self.rules.prefer.filter(|p| free.contains(p)) {
                    Some(p) => p,
                    None => free[(self.spread % free.len() as u64) as usize],
                }
            }
        };
        self.out.push_back(ClaimStep::DeclareClaim(id));
        self.state = State::Settling { id, at: now + self.rules.settle };
    }

    /// Whether the settled claim of `id` won, from its claims and holders seen in one query.
    fn judge(&mut self, now: f64, id: u32, seen: &[Token]) {
        tracing::debug!(id, ?seen, me = %self.me, "claim settled");
        let holder = seen.iter().find_map(|t| match t {
            Token::Robot { id: i, zid } if *i == id && *zid != self.me => Some(zid.clone()),
            _ => None,
        });
        let rival = seen.iter().find_map(|t| match t {
            Token::Claim { id: i, zid } if *i == id && *zid < self.me => Some(zid.clone()),
            _ => None,
        });
        let Some(other) = holder.clone().or(rival) else {
            self.out.push_back(ClaimStep::Won(id));
            self.state = State::Declaring { id };
            return;
        };
        self.out.push_back(ClaimStep::DropClaim);
        match (self.rules.want, holder) {
            (Some(_), Some(_)) if now >= self.give_up => self.fail(ClaimError::Taken { id, holder: other }),
            // A rival claim of our fixed id, not a holder: it either goes live (and we refuse,
            // once `wait` is over) or goes away — a claim token that lingers without ever going
            // live is a forgery, and must not make a real robot exit.
            (Some(_), _) => {
                tracing::warn!(id, rival = %other, "another session holds or claims this id; claiming again");
                self.state = State::Pause { at: now + self.rules.settle };
            }
            (None, _) => {
                self.lost.insert(id);
                self.look();
            }
        }
    }

    /// What [`ClaimStep::Won`] asked for is declared: go live.
    pub fn handle_declared(&mut self, now: f64) {
        if let State::Declaring { id } = self.state {
            self.out.push_back(ClaimStep::DeclareHolder(id));
            self.out.push_back(ClaimStep::DropClaim);
            self.state = State::Twins { id, at: now + self.rules.settle / 4.0 };
        }
    }

    /// Time passed: a pause or a settle may be over.
    pub fn handle_timeout(&mut self, now: f64) {
        match self.state {
            State::Pause { at } if now >= at => self.look(),
            State::Settling { id, at } if now >= at => {
                self.out.push_back(ClaimStep::Query(Query::TokensOf(id)));
                self.state = State::Judging { id };
            }
            State::Twins { id, at } if now >= at => {
                self.out.push_back(ClaimStep::Query(Query::HoldersOf(id)));
                self.state = State::Checking { id };
            }
            _ => {}
        }
    }

    /// The next thing to do, if any.
    pub fn poll(&mut self) -> Option<ClaimStep> {
        self.out.pop_front()
    }

    /// When [`Claimer::handle_timeout`] is next due (`None`: waiting for an answer, or done).
    pub fn poll_timeout(&self) -> Option<f64> {
        match self.state {
            State::Pause { at } | State::Settling { at, .. } | State::Twins { at, .. } => Some(at),
            _ => None,
        }
    }
}

/// What a [`Claiming`] hands its caller.
pub enum Claimed {
    /// The id is won: declare what the robot receives on, then [`Claiming::declared`].
    Won(u32),
    /// A twin took the id: undeclare what was declared for it.
    Retract(u32),
    /// Up: the holder token, to keep for the session's life.
    Live(u32, zenoh::liveliness::LivelinessToken),
}

/// The claim's driver: runs a [`Claimer`] on a session, making its queries and tokens.
pub struct Claiming<'a> {
    session: &'a zenoh::Session,
    keys: &'a Keys,
    clock: std::time::Instant,
    machine: Claimer,
    claim: Option<zenoh::liveliness::LivelinessToken>,
    holder: Option<zenoh::liveliness::LivelinessToken>,
}

impl<'a> Claiming<'a> {
    pub fn new(session: &'a zenoh::Session, keys: &'a Keys, rules: ClaimRules) -> Claiming<'a> {
        let me = session.zid().to_string();
        Claiming {
            session,
            keys,
            clock: std::time::Instant::now(),
            machine: Claimer::new(&me, rules, 0.0),
            claim: None,
            holder: None,
        }
    }

    fn now(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    /// What [`Claimed::Won`] asked for is declared.
    pub fn declared(&mut self) {
        let now = self.now();
        self.machine.handle_declared(now);
    }

    /// Runs the claim until it has something for the caller.
    pub async fn next(&mut self) -> Result<Claimed, ClaimError> {
        loop {
            while let Some(step) = self.machine.poll() {
                match step {
                    ClaimStep::Query(q) => {
                        let tokens = tokens_now(self.session, self.keys, q.key(self.keys)).await?;
                        let now = self.now();
                        self.machine.handle_tokens(now, &tokens);
                    }
                    ClaimStep::DeclareClaim(id) => {
                        let me = self.session.zid().to_string();
                        self.claim = Some(self.token(self.keys.claim(id, &me)).await?);
                    }
                    ClaimStep::DropClaim => self.claim = None,
                    ClaimStep::Won(id) => return Ok(Claimed::Won(id)),
                    ClaimStep::DeclareHolder(id) => {
                        let me = self.session.zid().to_string();
                        self.holder = Some(self.token(self.keys.alive(id, &me)).await?);
                    }
                    ClaimStep::Retract(id) => {
                        self.holder = None;
                        return Ok(Claimed::Retract(id));
                    }
                    ClaimStep::Live(id) => {
                        let token = self.holder.take().expect("the holder token is declared before Live");
                        return Ok(Claimed::Live(id, token));
                    }
                    ClaimStep::Failed(e) => return Err(e),
                }
            }
            let Some(at) = self.machine.poll_timeout() else {
                return Err(ClaimError::Zenoh("the claim stalled".into()));
            };
            tokio::time::sleep_until((self.clock + std::time::Duration::from_secs_f64(at.max(0.0))).into()).await;
            let now = self.now();
            self.machine.handle_timeout(now);
        }
    }

    async fn token(&self, key: String) -> Result<zenoh::liveliness::LivelinessToken, ClaimError> {
        self.session.liveliness().declare_token(key).await.map_err(|e| ClaimError::Zenoh(e.to_string()))
    }
}

/// The tokens matching `key` right now.
pub(crate) async fn tokens_now(session: &zenoh::Session, keys: &Keys, key: String) -> Result<Vec<Token>, ClaimError> {
    let replies = session
        .liveliness()
        .get(key)
        .timeout(std::time::Duration::from_millis(500))
        .await
        .map_err(|e| ClaimError::Zenoh(e.to_string()))?;
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            if let Some(t) = keys.parse_token(s.key_expr().as_str()) {
                out.push(t);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SETTLE: f64 = 0.6;

    fn rules(want: Option<u32>) -> ClaimRules {
        ClaimRules { n: 3, want, prefer: None, settle: SETTLE, wait: 10.0 }
    }

    /// Issue 33: an `--id auto` agent in a later session tries its previous id first, and
    /// takes another free one, at once, when that id is held by another session.
    #[test]
    fn an_auto_agent_prefers_its_previous_id_and_takes_another_when_it_is_held() {
        let mut c = Claimer::new("5a", ClaimRules { prefer: Some(2), ..rules(None) }, 0.0);
        assert_eq!(drain(&mut c), [ClaimStep::Query(Query::Holders)]);
        c.handle_tokens(0.0, &[robot(0, "77")]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(2)]);
        let mut c = Claimer::new("5a", ClaimRules { prefer: Some(2), ..rules(None) }, 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[robot(0, "77"), robot(2, "88")]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(1)], "the one free id, not a wait for id 2");
    }

    fn robot(id: u32, zid: &str) -> Token {
        Token::Robot { id, zid: zid.into() }
    }

    fn claim(id: u32, zid: &str) -> Token {
        Token::Claim { id, zid: zid.into() }
    }

    fn drain(c: &mut Claimer) -> Vec<ClaimStep> {
        std::iter::from_fn(|| c.poll()).collect()
    }

    /// Steps a claim of id `id` from its declaration through the settle to the judgement.
    fn settle(c: &mut Claimer, now: f64, id: u32, seen: &[Token]) -> Vec<ClaimStep> {
        assert_eq!(c.poll_timeout(), Some(now + SETTLE));
        c.handle_timeout(now + SETTLE - 0.01);
        assert!(drain(c).is_empty(), "judged before the settle");
        c.handle_timeout(now + SETTLE);
        assert_eq!(drain(c), [ClaimStep::Query(Query::TokensOf(id))]);
        c.handle_tokens(now + SETTLE, seen);
        drain(c)
    }

    #[test]
    fn an_uncontested_id_is_won_declared_then_held_and_checked_for_a_twin() {
        let mut c = Claimer::new("5a", rules(Some(1)), 0.0);
        assert_eq!(drain(&mut c), [ClaimStep::Query(Query::Holders)]);
        assert_eq!(c.poll_timeout(), None, "waits for the answer");
        c.handle_tokens(0.0, &[robot(0, "77"), Token::World { zid: "99".into() }]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(1)]);
        assert_eq!(settle(&mut c, 0.0, 1, &[claim(1, "5a")]), [ClaimStep::Won(1)]);
        // The holder token only after the caller declared what it receives on.
        assert_eq!(c.poll_timeout(), None);
        c.handle_declared(1.0);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareHolder(1), ClaimStep::DropClaim]);
        assert_eq!(c.poll_timeout(), Some(1.0 + SETTLE / 4.0));
        c.handle_timeout(1.0 + SETTLE / 4.0);
        assert_eq!(drain(&mut c), [ClaimStep::Query(Query::HoldersOf(1))]);
        // Our own holder token is no twin.
        c.handle_tokens(1.2, &[robot(1, "5a")]);
        assert_eq!(drain(&mut c), [ClaimStep::Live(1)]);
        assert_eq!(c.poll_timeout(), None);
    }

    #[test]
    fn a_contested_id_goes_to_the_live_holder_then_to_the_lower_zid() {
        // Auto: a rival with a lower zid claimed the same id; we lose it and take another.
        let mut c = Claimer::new("50", ClaimRules { n: 2, ..rules(None) }, 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[]);
        let first = match drain(&mut c).as_slice() {
            [ClaimStep::DeclareClaim(id)] => *id,
            other => panic!("{other:?}"),
        };
        let steps = settle(&mut c, 0.0, first, &[claim(first, "50"), claim(first, "4f")]);
        assert_eq!(steps, [ClaimStep::DropClaim, ClaimStep::Query(Query::Holders)]);
        // The other id next, although both look free: the lost one is not tried again.
        c.handle_tokens(0.6, &[]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(1 - first)]);
        // A rival claim with a higher zid does not stop us.
        assert_eq!(settle(&mut c, 0.6, 1 - first, &[claim(1 - first, "51")]), [ClaimStep::Won(1 - first)]);

        // A live holder wins even against a lower zid's claim, whatever our zid: a running
        // agent is never disturbed by a newcomer.
        let mut c = Claimer::new("00", ClaimRules { n: 1, ..rules(None) }, 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(0)]);
        let steps = settle(&mut c, 0.0, 0, &[claim(0, "00"), robot(0, "ff")]);
        assert_eq!(steps, [ClaimStep::DropClaim, ClaimStep::Query(Query::Holders)]);
        // Now held: with every id held, the claim fails.
        c.handle_tokens(0.6, &[robot(0, "ff")]);
        assert!(matches!(drain(&mut c).as_slice(), [ClaimStep::Failed(ClaimError::Full { n: 1 })]));
    }

    #[test]
    fn auto_claimants_spread_over_the_free_ids() {
        let first = |me: &str| {
            let mut c = Claimer::new(me, ClaimRules { n: 10, ..rules(None) }, 0.0);
            drain(&mut c);
            c.handle_tokens(0.0, &[robot(0, "aa"), robot(3, "bb")]);
            match drain(&mut c).as_slice() {
                [ClaimStep::DeclareClaim(id)] => *id,
                other => panic!("{other:?}"),
            }
        };
        let ids: BTreeSet<u32> = ["0001", "0002", "0003", "0004", "0005"].into_iter().map(first).collect();
        assert!(ids.len() >= 4, "claimants piled onto {ids:?}");
        assert!(!ids.contains(&0) && !ids.contains(&3), "a held id was claimed: {ids:?}");
    }

    #[test]
    fn a_held_fixed_id_is_waited_for_until_the_give_up_time_then_refused() {
        let mut c = Claimer::new("5a", rules(Some(2)), 0.0);
        drain(&mut c);
        let mut now = 0.0;
        // The holder stays: looked at again and again (at most every HOLDER_POLL_S), refused
        // only once `wait` is over.
        loop {
            c.handle_tokens(now, &[robot(2, "11")]);
            let steps = drain(&mut c);
            if let [ClaimStep::Failed(e)] = steps.as_slice() {
                assert!(matches!(e, ClaimError::Taken { id: 2, holder } if holder == "11"), "{e}");
                assert!(now >= 10.0, "refused at {now}, before the give-up time");
                break;
            }
            assert!(steps.is_empty(), "{steps:?}");
            let at = c.poll_timeout().expect("a pause");
            assert!(at - now <= HOLDER_POLL_S + 1e-9);
            now = at;
            c.handle_timeout(now);
            assert_eq!(drain(&mut c), [ClaimStep::Query(Query::Holders)]);
        }
        assert!(now < 10.0 + HOLDER_POLL_S + 1e-9, "refused late, at {now}");

        // A holder that goes within the wait (a restarted robot's old session) lets us in.
        let mut c = Claimer::new("5a", rules(Some(2)), 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[robot(2, "11")]);
        c.handle_timeout(0.5);
        drain(&mut c);
        c.handle_tokens(0.5, &[]);
        assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(2)]);
    }

    #[test]
    fn a_rival_claim_of_a_fixed_id_is_outwaited_never_refused() {
        // A claim token that lingers without going live may be a forgery: a fixed id backs
        // off and claims again, past the give-up time too.
        let mut c = Claimer::new("5a", rules(Some(0)), 0.0);
        drain(&mut c);
        let mut now = 0.0;
        for _ in 0..12 {
            c.handle_tokens(now, &[]);
            assert_eq!(drain(&mut c), [ClaimStep::DeclareClaim(0)]);
            let steps = settle(&mut c, now, 0, &[claim(0, "10"), claim(0, "5a")]);
            assert_eq!(steps, [ClaimStep::DropClaim]);
            now += SETTLE;
            assert_eq!(c.poll_timeout(), Some(now + SETTLE), "backs off for a settle");
            now += SETTLE;
            c.handle_timeout(now);
            assert_eq!(drain(&mut c), [ClaimStep::Query(Query::Holders)]);
        }
        assert!(now > 10.0);
        // A holder seen when the claim settles, once the wait is over, is refused.
        c.handle_tokens(now, &[]);
        drain(&mut c);
        let steps = settle(&mut c, now, 0, &[robot(0, "10")]);
        assert!(
            matches!(steps.as_slice(), [ClaimStep::DropClaim, ClaimStep::Failed(ClaimError::Taken { id: 0, .. })]),
            "{steps:?}"
        );
    }

    #[test]
    fn of_two_twins_gone_live_at_once_the_higher_zid_retracts_and_claims_again() {
        let mut c = Claimer::new("5a", rules(None), 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[]);
        let id = match drain(&mut c).as_slice() {
            [ClaimStep::DeclareClaim(id)] => *id,
            other => panic!("{other:?}"),
        };
        assert_eq!(settle(&mut c, 0.0, id, &[claim(id, "5a")]), [ClaimStep::Won(id)]);
        c.handle_declared(0.7);
        drain(&mut c);
        c.handle_timeout(0.7 + SETTLE / 4.0);
        drain(&mut c);
        c.handle_tokens(0.9, &[robot(id, "5a"), robot(id, "3c")]);
        assert_eq!(drain(&mut c), [ClaimStep::Retract(id), ClaimStep::Query(Query::Holders)]);
        // The twin is live now: another id is chosen.
        c.handle_tokens(0.9, &[robot(id, "3c")]);
        match drain(&mut c).as_slice() {
            [ClaimStep::DeclareClaim(other)] => assert_ne!(*other, id),
            other => panic!("{other:?}"),
        }

        // The lower zid of the two stays.
        let mut c = Claimer::new("3c", rules(Some(1)), 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[]);
        drain(&mut c);
        settle(&mut c, 0.0, 1, &[]);
        c.handle_declared(0.6);
        drain(&mut c);
        c.handle_timeout(0.75);
        drain(&mut c);
        c.handle_tokens(0.8, &[robot(1, "5a"), robot(1, "3c")]);
        assert_eq!(drain(&mut c), [ClaimStep::Live(1)]);
    }

    #[test]
    fn answers_out_of_turn_are_ignored() {
        let mut c = Claimer::new("5a", rules(Some(1)), 0.0);
        drain(&mut c);
        c.handle_tokens(0.0, &[]);
        drain(&mut c);
        // Settling: a stray answer changes nothing, nor does an early declared.
        c.handle_tokens(0.1, &[robot(1, "00")]);
        c.handle_declared(0.1);
        assert!(drain(&mut c).is_empty());
        assert_eq!(c.poll_timeout(), Some(SETTLE));
    }
}
