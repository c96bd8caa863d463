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
//! | `deformo/<team>/alive/<i>`  | liveliness      | token of robot i     |
//! | `deformo/<team>/alive/world`| liveliness      | token of the world   |
//! | `deformo/<team>/claim/<i>/<zid>` | liveliness | an agent claiming id i |

use std::path::PathBuf;
use std::str::FromStr;

use anyhow::{bail, Context};
use zenoh::config::EndPoint;

/// The root of every key.
pub const ROOT: &str = "deformo";

/// Key expressions of one team.
#[derive(Clone, Debug)]
pub struct Keys {
    team: String,
}

impl Keys {
    pub fn new(team: &str) -> Keys {
        Keys {
            team: team.to_string(),
        }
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
    pub fn alive(&self, id: u32) -> String {
        self.k(&format!("alive/{id}"))
    }
    pub fn alive_world(&self) -> String {
        self.k("alive/world")
    }
    pub fn alive_all(&self) -> String {
        self.k("alive/*")
    }
    pub fn claim(&self, id: u32, zid: &str) -> String {
        self.k(&format!("claim/{id}/{zid}"))
    }
    pub fn claims(&self) -> String {
        self.k("claim/**")
    }

    /// The robot id at the end of `key` (`…/pose/3` → 3), if it is one.
    pub fn id_of(key: &str) -> Option<u32> {
        key.rsplit('/').next()?.parse().ok()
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
                    return Err(BadZenohArgs(format!(
                        "zenoh config {}: no such file",
                        path.display()
                    ))
                    .into());
                }
                zenoh::Config::from_file(path)
                    .map_err(|e| BadZenohArgs(format!("zenoh config {}: {e}", path.display())))?
            }
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| -> anyhow::Result<()> {
            c.insert_json5(key, &value)
                .map_err(|e| BadZenohArgs(format!("zenoh option {key}={value}: {e}")))?;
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
        for (what, list) in [("connect", &self.connect), ("listen", &self.listen)] {
            for e in list {
                EndPoint::from_str(e).map_err(|err| {
                    BadZenohArgs(format!("--{what} {e:?}: not a Zenoh endpoint: {err}"))
                })?;
            }
            if !list.is_empty() {
                set(
                    &mut c,
                    &format!("{what}/endpoints"),
                    serde_json::to_string(list).context("endpoints")?,
                )?;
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
                if msg.contains("Address already in use")
                    || msg.contains("Can not create a new TCP listener")
                {
                    bail!(BadZenohArgs(format!(
                        "cannot listen on {:?}: {msg}",
                        self.listen
                    )));
                }
                Err(anyhow::anyhow!("opening the zenoh session: {msg}"))
            }
        }
    }
}

/// Milliseconds since the Unix epoch (event timestamps; the only wall-clock read of the
/// network layer).
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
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
    }

    #[test]
    fn malformed_endpoint_is_bad_input() {
        let a = ZenohArgs {
            connect: vec!["nonsense".into()],
            ..Default::default()
        };
        let e = a.to_config().unwrap_err();
        assert!(e.downcast_ref::<BadZenohArgs>().is_some(), "{e}");
        let ok = ZenohArgs {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            listen: vec!["tcp/127.0.0.1:0".into()],
            no_multicast_scouting: true,
            mode: Some(Mode::Peer),
            config: None,
        };
        ok.to_config().unwrap();
    }
}
