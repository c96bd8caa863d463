//! The team's Zenoh network: key expressions, the Zenoh arguments every binary shares (the
//! letters of zenoh's own examples), and session setup.
//!
//! Key expressions, all under the team's namespace `deformo/<team>`:
//!
//! | key                         | from → to       | body                 |
//! |-----------------------------|-----------------|----------------------|
//! | `deformo/<team>/mission`    | world queryable | `Mission`            |
//! | `deformo/<team>/sense/<i>`  | world → robot i | `Sensed`             |
//! | `deformo/<team>/pose/<i>`   | robot i → team  | `Pose`               |
//! | `deformo/<team>/cmd/<i>`    | robot i → world | `Command`            |
//! | `deformo/<team>/event/<i>`  | robot i → world | `Event`              |
//! | `deformo/<team>/stats/<i>`  | robot i → world | `Stats`              |
//! | `deformo/<team>/alive/<i>/<zid>` | liveliness | robot i's token, held by session zid |
//! | `deformo/<team>/alive/world`| liveliness      | token of the world   |
//! | `deformo/<team>/claim/<i>/<zid>` | liveliness | session zid is claiming id i (settling) |

pub mod process;

use std::path::PathBuf;
use std::str::FromStr;

use anyhow::{bail, Context};
use zenoh::config::EndPoint;

pub mod subnet;

/// The root of every key.
pub const ROOT: &str = "deformo";

/// Key expressions of one team.
#[derive(Clone, Debug)]
pub struct Keys {
    team: String,
}

impl Keys {
    pub fn new(team: &str) -> Keys {
        Keys { team: team.to_string() }
    }

    pub fn team(&self) -> &str {
        &self.team
    }

    fn k(&self, rest: &str) -> String {
        format!("{ROOT}/{}/{rest}", self.team)
    }

    pub fn mission(&self) -> String {
        self.k("mission")
    }
    pub fn sense(&self, id: u32) -> String {
        self.k(&format!("sense/{id}"))
    }
    pub fn pose(&self, id: u32) -> String {
        self.k(&format!("pose/{id}"))
    }
    pub fn poses(&self) -> String {
        self.k("pose/*")
    }
    pub fn cmd(&self, id: u32) -> String {
        self.k(&format!("cmd/{id}"))
    }
    pub fn cmds(&self) -> String {
        self.k("cmd/*")
    }
    pub fn event(&self, id: u32) -> String {
        self.k(&format!("event/{id}"))
    }
    pub fn events(&self) -> String {
        self.k("event/*")
    }
    pub fn stats(&self, id: u32) -> String {
        self.k(&format!("stats/{id}"))
    }
    pub fn all_stats(&self) -> String {
        self.k("stats/*")
    }
    /// Robot `id`'s liveliness token, held by the session `zid` (the zid in the key lets a
    /// second claimant of the same id name the holder).
    pub fn alive(&self, id: u32, zid: &str) -> String {
        self.k(&format!("alive/{id}/{zid}"))
    }
    pub fn alive_world(&self) -> String {
        self.k("alive/world")
    }
    /// Every liveliness token of the team (robots and world).
    pub fn alive_all(&self) -> String {
        self.k("alive/**")
    }
    /// Every robot token for one id.
    pub fn alive_id(&self, id: u32) -> String {
        self.k(&format!("alive/{id}/*"))
    }
    pub fn claim(&self, id: u32, zid: &str) -> String {
        self.k(&format!("claim/{id}/{zid}"))
    }
    pub fn claims(&self) -> String {
        self.k("claim/**")
    }

    /// Parses a liveliness key of this team.
    pub fn parse_token(&self, key: &str) -> Option<Token> {
        let rest = key.strip_prefix(&format!("{ROOT}/{}/", self.team))?;
        let mut seg = rest.split('/');
        let kind = seg.next()?;
        let first = seg.next()?;
        match (kind, first) {
            ("alive", "world") => Some(Token::World),
            ("alive", id) => Some(Token::Robot { id: id.parse().ok()?, zid: seg.next()?.to_string() }),
            ("claim", id) => Some(Token::Claim { id: id.parse().ok()?, zid: seg.next()?.to_string() }),
            _ => None,
        }
    }

    /// The robot id at the end of `key` (`…/pose/3` → 3), if it is one.
    pub fn id_of(key: &str) -> Option<u32> {
        key.rsplit('/').next()?.parse().ok()
    }
}

/// A parsed liveliness key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Token {
    World,
    Robot { id: u32, zid: String },
    Claim { id: u32, zid: String },
}

/// Which sessions hold each robot id's token. Two sessions may hold the same id for a moment
/// (a refused duplicate); an id is live while at least one token for it exists.
#[derive(Clone, Debug, Default)]
pub struct TokenTable {
    holders: std::collections::BTreeMap<u32, std::collections::BTreeSet<String>>,
}

impl TokenTable {
    /// Applies a Put (`up`) or Delete of robot `id`'s token held by `zid`. Returns
    /// `Some(true)` when the id became live, `Some(false)` when it stopped being live.
    pub fn apply(&mut self, id: u32, zid: &str, up: bool) -> Option<bool> {
        let set = self.holders.entry(id).or_default();
        let was = !set.is_empty();
        if up {
            set.insert(zid.to_string());
        } else {
            set.remove(zid);
        }
        let is = !set.is_empty();
        (was != is).then_some(is)
    }
}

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

/// A Zenoh-argument error the user must fix.
#[derive(Debug)]
pub struct BadZenohArgs(pub String);

impl std::error::Error for BadZenohArgs {}

impl std::fmt::Display for BadZenohArgs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl ZenohArgs {
    /// Builds the Zenoh configuration. Malformed endpoints and config files are
    /// [`BadZenohArgs`] errors (the binaries exit with status 2 on them).
    pub fn to_config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(path) => {
                if !path.exists() {
                    return Err(BadZenohArgs(format!("zenoh config {}: no such file", path.display())).into());
                }
                zenoh::Config::from_file(path)
                    .map_err(|e| BadZenohArgs(format!("zenoh config {}: {e}", path.display())))?
            }
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| -> anyhow::Result<()> {
            c.insert_json5(key, &value).map_err(|e| BadZenohArgs(format!("zenoh option {key}={value}: {e}")))?;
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
            let local = subnet::local_addrs().map_err(BadZenohArgs)?;
            for l in &self.listen_subnet {
                listen.extend(l.endpoints(&local).map_err(|e| BadZenohArgs(format!("--listen-subnet: {e}")))?);
            }
        }
        for (what, list) in [("connect", &self.connect), ("listen", &listen)] {
            for e in list {
                EndPoint::from_str(e)
                    .map_err(|err| BadZenohArgs(format!("--{what} {e:?}: not a Zenoh endpoint: {err}")))?;
            }
            if !list.is_empty() {
                set(&mut c, &format!("{what}/endpoints"), serde_json::to_string(list).context("endpoints")?)?;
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
    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        let config = self.to_config()?;
        match zenoh::open(config).await {
            Ok(s) => Ok(s),
            Err(e) => {
                let msg = e.to_string();
                if msg.contains("Address already in use") || msg.contains("Can not create a new TCP listener") {
                    bail!(BadZenohArgs(format!("cannot listen on {:?}: {msg}", self.listen)));
                }
                Err(anyhow::anyhow!("opening the zenoh session: {msg}"))
            }
        }
    }
}

/// Why an id could not be claimed.
#[derive(Debug)]
pub enum ClaimError {
    /// The requested id is held (or being claimed first) by another session.
    Taken {
        id: u32,
        holder: String,
    },
    /// `--id auto` found no free id.
    Full {
        n: usize,
    },
    Zenoh(String),
}

impl std::fmt::Display for ClaimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ClaimError::Taken { id, holder } => {
                write!(
                    f,
                    "robot id {id} is already taken by the agent with zenoh id {holder}; refusing to run a duplicate"
                )
            }
            ClaimError::Full { n } => write!(f, "no free robot id: all {n} ids of the mission are taken"),
            ClaimError::Zenoh(e) => write!(f, "zenoh: {e}"),
        }
    }
}

impl std::error::Error for ClaimError {}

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

/// Claims a robot id for this session and returns it with its liveliness token.
///
/// `want = Some(i)` claims id i or fails with [`ClaimError::Taken`]; `None` claims the lowest
/// free id. The protocol: look at the live tokens; declare a `claim/<i>/<zid>` token; wait
/// `settle` (long enough for the gossip of a fresh peer to reach everyone); then look again.
/// A live holder of i always wins (so a running agent is never disturbed by a newcomer); between
/// two claimants settling at once, the lower zid wins. The winner declares `alive/<i>/<zid>`.
pub async fn claim_id(
    session: &zenoh::Session,
    keys: &Keys,
    n: usize,
    want: Option<u32>,
    settle: std::time::Duration,
) -> Result<(u32, zenoh::liveliness::LivelinessToken), ClaimError> {
    let me = session.zid().to_string();
    let mut lost: std::collections::BTreeSet<u32> = std::collections::BTreeSet::new();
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
            None => (0..n as u32).find(|&i| held(i).is_none() && !lost.contains(&i)).ok_or(ClaimError::Full { n })?,
        };
        let claim = session
            .liveliness()
            .declare_token(keys.claim(id, &me))
            .await
            .map_err(|e| ClaimError::Zenoh(e.to_string()))?;
        tokio::time::sleep(settle).await;
        let alive = tokens_now(session, keys, keys.alive_id(id)).await?;
        let claims = tokens_now(session, keys, keys.k(&format!("claim/{id}/*"))).await?;
        let holder = alive.iter().find_map(|t| match t {
            Token::Robot { zid, .. } if *zid != me => Some(zid.clone()),
            _ => None,
        });
        let rival = claims.iter().find_map(|t| match t {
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
        let token = session
            .liveliness()
            .declare_token(keys.alive(id, &me))
            .await
            .map_err(|e| ClaimError::Zenoh(e.to_string()))?;
        drop(claim);
        return Ok((id, token));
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
    fn keys_and_ids() {
        let k = Keys::new("t1");
        assert_eq!(k.pose(3), "deformo/t1/pose/3");
        assert_eq!(Keys::id_of(&k.cmd(12)), Some(12));
        assert_eq!(Keys::id_of(&k.alive_world()), None);
        assert_eq!(k.parse_token(&k.alive(4, "ab12")), Some(Token::Robot { id: 4, zid: "ab12".into() }));
        assert_eq!(k.parse_token(&k.claim(2, "ff")), Some(Token::Claim { id: 2, zid: "ff".into() }));
        assert_eq!(k.parse_token(&k.alive_world()), Some(Token::World));
        assert_eq!(Keys::new("other").parse_token(&k.alive(4, "ab12")), None);
    }

    #[test]
    fn token_table_counts_holders() {
        let mut t = TokenTable::default();
        assert_eq!(t.apply(1, "a", true), Some(true));
        assert_eq!(t.apply(1, "b", true), None);
        assert_eq!(t.apply(1, "a", false), None);
        assert_eq!(t.apply(1, "b", false), Some(false));
    }

    #[test]
    fn malformed_endpoint_is_bad_input() {
        let a = ZenohArgs { connect: vec!["nonsense".into()], ..Default::default() };
        let e = a.to_config().unwrap_err();
        assert!(e.downcast_ref::<BadZenohArgs>().is_some(), "{e}");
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
