//! The team's Zenoh network: the Zenoh arguments every binary shares (the letters of zenoh's
//! own examples), session setup and the id-claim protocol. The key expressions themselves are
//! pure and live in [`mission::keys`] (re-exported here).

pub mod driver;
pub mod process;

use std::path::PathBuf;
use std::str::FromStr;

use mission::exit::BadInput;
pub use mission::keys::{Keys, Token, TokenTable, Topic, ROOT};
use zenoh::config::EndPoint;

pub mod subnet;

/// The Zenoh session mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

/// Zenoh arguments shared by every binary (the letters of zenoh's examples' `CommonArgs`).
#[derive(clap::Args, Clone, Debug, Default)]
pub struct ZenohArgs {
    /// A Zenoh configuration file (JSON5); the options below override it.
    #[arg(short = 'c', long = "config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The Zenoh session mode.
    #[arg(short = 'm', long = "mode", value_enum)]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. tcp/192.168.1.10:7447 (repeatable).
    #[arg(short = 'e', long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Disable multicast scouting (do this in containers and tests: multicast is unreliable
    /// there; peers then find each other through the endpoints and gossip).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Listen on this host's address inside a subnet, CIDR:PORT, e.g. 10.77.2.0/24:7448
    /// (repeatable; added to --listen). On a host with several networks, this keeps peers
    /// from linking over the others: gossip advertises every address a peer listens on.
    #[arg(long = "listen-subnet", value_name = "CIDR:PORT")]
    pub listen_subnet: Vec<subnet::SubnetListen>,
}

/// Why the network could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The user's to fix (exit status 2): a malformed endpoint, option or config file, a port
    /// already in use.
    #[error("{0}")]
    Bad(#[source] BadInput),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn bad(msg: String) -> NetError {
    NetError::Bad(BadInput(msg))
}

impl ZenohArgs {
    /// Builds the Zenoh configuration. Malformed endpoints and config files are
    /// [`NetError::Bad`] (the binaries exit with status 2 on them).
    pub fn to_config(&self) -> Result<zenoh::Config, NetError> {
        let mut c = match &self.config {
            Some(path) => {
                if !path.exists() {
                    return Err(bad(format!("zenoh config {}: no such file", path.display())));
                }
                zenoh::Config::from_file(path).map_err(|e| bad(format!("zenoh config {}: {e}", path.display())))?
            }
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| -> Result<(), NetError> {
            c.insert_json5(key, &value).map_err(|e| bad(format!("zenoh option {key}={value}: {e}")))?;
            Ok(())
        };
        if let Some(mode) = self.mode {
            let m = match mode {
                Mode::Peer => "peer",
                Mode::Client => "client",
                Mode::Router => "router",
            };
            set(&mut c, "mode", format!("{m:?}"))?;
        }
        let mut listen = self.listen.clone();
        if !self.listen_subnet.is_empty() {
            let local = subnet::local_addrs().map_err(|e| bad(e.to_string()))?;
            for l in &self.listen_subnet {
                listen.extend(l.endpoints(&local).map_err(|e| bad(format!("--listen-subnet: {e}")))?);
            }
        }
        for (what, list) in [("connect", &self.connect), ("listen", &listen)] {
            for e in list {
                EndPoint::from_str(e).map_err(|err| bad(format!("--{what} {e:?}: not a Zenoh endpoint: {err}")))?;
            }
            if !list.is_empty() {
                set(&mut c, &format!("{what}/endpoints"), serde_json::to_string(list).expect("strings serialise"))?;
            }
        }
        if self.no_multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", "false".into())?;
        }
        // Return from `open` quickly when a connect endpoint is not up yet (the default waits
        // 500 ms); zenoh keeps retrying in the background.
        set(&mut c, "scouting/delay", "100".into())?;
        Ok(c)
    }

    /// Opens the session.
    pub async fn open(&self) -> Result<zenoh::Session, NetError> {
        let config = self.to_config()?;
        match zenoh::open(config).await {
            Ok(s) => Ok(s),
            Err(e) => {
                let msg = e.to_string();
                if msg.contains("Address already in use") || msg.contains("Can not create a new TCP listener") {
                    return Err(bad(format!("cannot listen on {:?}: {msg}", self.listen)));
                }
                Err(NetError::Zenoh(format!("opening the session: {msg}")))
            }
        }
    }
}

/// Why an id could not be claimed.
#[derive(Debug, thiserror::Error)]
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

/// The (id, zid) pairs of the tokens matching `key` right now.
async fn tokens_now(session: &zenoh::Session, keys: &Keys, key: String) -> Result<Vec<Token>, ClaimError> {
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

/// A robot id this session won, still held by its claim token: the caller declares what it
/// receives on, then [`Claim::go_live`] declares the holder token, which the world and the
/// peers act on at once.
pub struct Claim {
    id: u32,
    token: zenoh::liveliness::LivelinessToken,
}

impl Claim {
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Declares `alive/<id>/<zid>`, drops the claim, and looks once more after a short while:
    /// should another claimant have won the id at the same moment, the higher zid yields
    /// ([`ClaimError::Twin`]; an `--id auto` agent claims again).
    pub async fn go_live(
        self,
        session: &zenoh::Session,
        keys: &Keys,
        settle: std::time::Duration,
    ) -> Result<zenoh::liveliness::LivelinessToken, ClaimError> {
        let me = session.zid().to_string();
        let id = self.id;
        let token = session
            .liveliness()
            .declare_token(keys.alive(id, &me))
            .await
            .map_err(|e| ClaimError::Zenoh(e.to_string()))?;
        drop(self.token);
        tokio::time::sleep(settle / 4).await;
        let twin = tokens_now(session, keys, keys.alive_id(id)).await?.into_iter().find_map(|t| match t {
            Token::Robot { zid, .. } if zid < me => Some(zid),
            _ => None,
        });
        match twin {
            Some(holder) => Err(ClaimError::Twin { id, holder }),
            None => Ok(token),
        }
    }
}

/// Claims a robot id for this session (see [`Claim`]).
///
/// `want = Some(i)` claims id i or fails with [`ClaimError::Taken`]; `None` claims a free id:
/// each claimant starts from a different free id (chosen by its Zenoh id), so that a hundred
/// agents started at once settle in a round or two instead of all claiming the lowest free id
/// and winning it one per round; with one id free, that is the one claimed.
///
/// The protocol: look at the live tokens; declare a `claim/<i>/<zid>` token; wait `settle`
/// (long enough for the gossip of a fresh peer to reach everyone); then look again, at the
/// claims and holders of i **in one query** (a winner declares its holder token before it
/// drops its claim, so one snapshot always shows it one way or the other; two queries in a row
/// could miss both). A live holder of i always wins (so a running agent is never disturbed by
/// a newcomer); between two claimants settling at once, the lower zid wins. The winner then
/// declares `alive/<i>/<zid>` with [`Claim::go_live`].
pub async fn claim_id(
    session: &zenoh::Session,
    keys: &Keys,
    n: usize,
    want: Option<u32>,
    settle: std::time::Duration,
) -> Result<Claim, ClaimError> {
    let me = session.zid().to_string();
    // Where in the free ids this claimant starts: its zid is random, so claimants spread.
    let spread = u64::from_str_radix(&me[..me.len().min(15)], 16).unwrap_or(0);
    let mut lost: std::collections::BTreeSet<u32> = std::collections::BTreeSet::new();
    let z = |e: zenoh::Error| ClaimError::Zenoh(e.to_string());
    loop {
        let live = tokens_now(session, keys, keys.alive_all()).await?;
        let held = |id: u32| {
            live.iter().find_map(|t| match t {
                Token::Robot { id: i, zid } if *i == id && *zid != me => Some(zid.clone()),
                _ => None,
            })
        };
        let id = match want {
            Some(i) => {
                if let Some(holder) = held(i) {
                    return Err(ClaimError::Taken { id: i, holder });
                }
                i
            }
            None => {
                let free: Vec<u32> = (0..n as u32).filter(|&i| held(i).is_none() && !lost.contains(&i)).collect();
                if free.is_empty() {
                    return Err(ClaimError::Full { n });
                }
                free[(spread % free.len() as u64) as usize]
            }
        };
        let claim = session.liveliness().declare_token(keys.claim(id, &me)).await.map_err(z)?;
        tokio::time::sleep(settle).await;
        let seen = tokens_now(session, keys, keys.tokens_of_id(id)).await?;
        tracing::debug!(id, ?seen, me = %me, "claim settled");
        let holder = seen.iter().find_map(|t| match t {
            Token::Robot { zid, .. } if *zid != me => Some(zid.clone()),
            _ => None,
        });
        let rival = seen.iter().find_map(|t| match t {
            Token::Claim { zid, .. } if *zid < me => Some(zid.clone()),
            _ => None,
        });
        if let Some(other) = holder.or(rival) {
            drop(claim);
            match want {
                Some(_) => return Err(ClaimError::Taken { id, holder: other }),
                None => {
                    lost.insert(id);
                    continue;
                }
            }
        }
        return Ok(Claim { id, token: claim });
    }
}

/// Why the mission could not be fetched.
#[derive(Debug, thiserror::Error)]
pub enum FetchError {
    #[error("could not fetch the mission: nobody answered on key {key} within {timeout_s:.0} s (is the world running and reachable?)")]
    NoAnswer { key: String, timeout_s: f64 },
    /// The world served a mission this build refuses (the user's to fix: exit status 2).
    #[error("{0}")]
    Mission(#[source] mission::SpecError),
    #[error("zenoh get: {0}")]
    Zenoh(String),
}

/// Asks the world for the mission until `timeout`, saying in the log that it waits.
pub async fn fetch_mission(
    session: &zenoh::Session,
    keys: &Keys,
    timeout: std::time::Duration,
) -> Result<mission::Mission, FetchError> {
    let deadline = std::time::Instant::now() + timeout;
    let mut said = false;
    loop {
        // With nobody serving the key, `get` ends at once with no reply: retry until the deadline.
        let replies = session
            .get(keys.mission())
            .timeout(std::time::Duration::from_secs(1))
            .await
            .map_err(|e| FetchError::Zenoh(e.to_string()))?;
        while let Ok(reply) = replies.recv_async().await {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                // The mission's size is unknown before it is parsed: validate the team only.
                match mission::wire::decode(&bytes, keys.team(), usize::MAX) {
                    Ok(mission::wire::Body::Mission { toml }) => {
                        return mission::Mission::parse(&format!("mission from {}", keys.mission()), &toml)
                            .map_err(FetchError::Mission);
                    }
                    Ok(_) => tracing::warn!("unexpected reply on {}", keys.mission()),
                    Err(e) => tracing::warn!(error = %e, "undecodable mission reply"),
                }
            }
        }
        if std::time::Instant::now() >= deadline {
            return Err(FetchError::NoAnswer { key: keys.mission(), timeout_s: timeout.as_secs_f64() });
        }
        if !said {
            tracing::info!(key = %keys.mission(), "waiting for the world to serve the mission");
            said = true;
        }
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    }
}

/// Milliseconds since the Unix epoch (event timestamps; the only wall-clock read of the
/// network layer).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

/// Whether the process that started us is gone (we were re-parented): children started with
/// `--exit-with-parent` poll this so that no process outlives `mission run`, even when it was
/// SIGKILLed.
pub fn parent_gone(original_parent: u32) -> bool {
    std::os::unix::process::parent_id() != original_parent
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_endpoint_is_bad_input() {
        let a = ZenohArgs { connect: vec!["nonsense".into()], ..Default::default() };
        let e = a.to_config().unwrap_err();
        assert!(matches!(e, NetError::Bad(_)), "{e}");
        assert_eq!(mission::exit::status_of(&e), 2);
        let ok = ZenohArgs {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:0".into()],
            no_multicast_scouting: true,
            listen_subnet: vec!["127.0.0.0/8:0".parse().unwrap()],
            mode: Some(Mode::Peer),
            config: None,
        };
        ok.to_config().unwrap();
    }
}
