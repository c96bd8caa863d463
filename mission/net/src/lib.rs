//! The team's Zenoh network: the Zenoh arguments every binary shares (the letters of zenoh's
//! own examples) and session setup; the agent's decisions on the network as sans-I/O machines,
//! each with its thin driver — the id claim ([`claim`]), the mission fetch ([`fetch`]), a
//! session's life ([`session`]) and the re-dialler ([`redial`]). The key expressions themselves
//! are pure and live in [`mission::keys`] (re-exported here).

pub mod chores;
pub mod claim;
pub mod driver;
pub mod fetch;
pub mod session;

pub use claim::ClaimError;
pub use fetch::{fetch_mission, FetchError};

use std::path::PathBuf;
use std::str::FromStr;

use mission::exit::BadInput;
pub use mission::keys::{Keys, Token, TokenTable, Topic, ROOT};
use zenoh::config::EndPoint;

pub mod linger;
pub mod redial;
pub mod ros2_acl;
pub mod subnet;
pub mod tls;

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
    /// Zenoh's lease (ms): a peer silent this long is gone and its links close. Shorter than
    /// the default 10 s, a cut closes links sooner, and the re-dialler (peer agents) re-forms
    /// them as soon as the network is back, from a new address too.
    #[arg(long = "lease-ms", value_parser = clap::value_parser!(u64).range(500..=3_600_000))]
    pub lease_ms: Option<u64>,
    /// How long one attempt to open a link may take (ms): the TCP connect and Zenoh's
    /// handshake (Zenoh's `transport/unicast/open_timeout`, 10 s by default). A failed attempt
    /// is tried again (`redial`, Zenoh's own retries), so short is safe on a LAN and is what
    /// heals a cut quickly: a dial made while the network was down keeps the route it was
    /// given then and is retried by the kernel only at 1, 3, 7 s…, and Zenoh makes no other
    /// attempt to that peer until it ends. Raise it for links with round trips of 100s of ms.
    /// [default: 1000]
    #[arg(long = "dial-timeout-ms", value_parser = clap::value_parser!(u64).range(100..=60_000))]
    pub dial_timeout_ms: Option<u64>,
    /// Secure mode: the directory of this process's certificates (`mission certs` makes them;
    /// an identity's directory, or the team's, where the process takes its own). Every link
    /// is then mutual TLS with the team's CA and every endpoint `tls/…`; what each identity
    /// may publish is enforced on receipt (see README, "Security"). Without it, any host that
    /// reaches an endpoint can read and drive the team.
    #[arg(long = "tls", value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// The credentials loaded from `--tls` ([`ZenohArgs::secure`]).
    #[arg(skip)]
    pub credentials: Option<tls::Credentials>,
}

/// Zenoh's lease when `--lease-ms` is not given (ms).
pub const ZENOH_LEASE_MS: u64 = 10_000;

/// The default of `--dial-timeout-ms`.
pub const DIAL_TIMEOUT_MS: u64 = 1000;

/// Why the network could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum NetError {
    /// The user's to fix (exit status 2): a malformed endpoint, option or config file, a
    /// listener that cannot be made.
    #[error("{0}")]
    Bad(#[source] BadInput),
    /// A listen endpoint's port is in use (exit status 2 too): at start the user's to fix; for
    /// a process's next session, maybe its old session's listener not released yet
    /// ([`session::SessionLife`] retries it for a while).
    #[error("{0}")]
    AddressInUse(#[source] BadInput),
    #[error("zenoh: {0}")]
    Zenoh(String),
}

fn bad(msg: String) -> NetError {
    NetError::Bad(BadInput(msg))
}

impl ZenohArgs {
    /// Loads and checks `--tls`'s credentials for the identity this process runs as (in
    /// `team`, when known): the identity found, or `None` in open mode, which is logged once
    /// as a warning. Call before opening a session.
    pub fn secure(&mut self, want: tls::Want, team: Option<&str>) -> Result<Option<tls::Identity>, NetError> {
        match &self.tls {
            Some(dir) => {
                let c = tls::Credentials::load(dir, want, team).map_err(|e| match e {
                    tls::TlsError::Bad(b) => NetError::Bad(b),
                    other => bad(other.to_string()),
                })?;
                let id = c.identity;
                tracing::info!(identity = %id, team = %c.team.team, dir = %c.dir.display(), "secure mode: mutual TLS and the team's access rules");
                self.credentials = Some(c);
                Ok(Some(id))
            }
            None => {
                static WARNED: std::sync::Once = std::sync::Once::new();
                WARNED.call_once(|| {
                    tracing::warn!(
                        "open mode (no --tls): any host that reaches this process's endpoints can read the team's traffic and drive its robots"
                    )
                });
                Ok(None)
            }
        }
    }

    /// The link protocol of every endpoint: `tls` in secure mode, else `tcp`.
    pub fn proto(&self) -> &'static str {
        if self.tls.is_some() {
            "tls"
        } else {
            "tcp"
        }
    }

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
        let listen = self.listen_endpoints()?;
        let proto = self.proto();
        for (what, list) in [("connect", &self.connect), ("listen", &listen)] {
            for e in list {
                let ep =
                    EndPoint::from_str(e).map_err(|err| bad(format!("--{what} {e:?}: not a Zenoh endpoint: {err}")))?;
                let p = ep.protocol();
                if p.as_str() != proto {
                    return Err(bad(if self.tls.is_some() {
                        format!("--{what} {e:?}: with --tls every endpoint is tls/… (a {p}/ link has no certificate)")
                    } else {
                        format!("--{what} {e:?}: a {p}/ endpoint needs --tls DIR (the team's certificates)")
                    }));
                }
            }
            if !list.is_empty() {
                set(&mut c, &format!("{what}/endpoints"), serde_json::to_string(list).expect("strings serialise"))?;
            }
        }
        if self.no_multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", "false".into())?;
        }
        if let Some(ms) = self.lease_ms {
            set(&mut c, "transport/link/tx/lease", ms.to_string())?;
        }
        set(&mut c, "transport/unicast/open_timeout", self.dial_timeout_ms.unwrap_or(DIAL_TIMEOUT_MS).to_string())?;
        // Of two peers, only the greater Zenoh id dials the other (through gossip, and through
        // `redial`, which follows the same rule): two links opened at once, one refused, were
        // seen to leave the pair deaf to each other.
        set(
            &mut c,
            "scouting/gossip/autoconnect_strategy",
            r#"{"peer": {"to_router": "always", "to_peer": "greater-zid"}}"#.into(),
        )?;
        // Return from `open` quickly when a connect endpoint is not up yet (the default waits
        // 500 ms); zenoh keeps retrying in the background.
        set(&mut c, "scouting/delay", "100".into())?;
        match (&self.tls, &self.credentials) {
            (Some(_), Some(cred)) => cred.apply(&mut c).map_err(|e| bad(format!("--tls: {e}")))?,
            (Some(dir), None) => {
                return Err(NetError::Zenoh(format!("--tls {}: credentials not loaded before opening", dir.display())))
            }
            (None, _) => {}
        }
        Ok(c)
    }

    /// The endpoints to listen on: `--listen` and those `--listen-subnet` finds on this host.
    pub fn listen_endpoints(&self) -> Result<Vec<String>, NetError> {
        let mut listen = self.listen.clone();
        if !self.listen_subnet.is_empty() {
            let local = subnet::local_addrs().map_err(|e| bad(e.to_string()))?;
            for l in &self.listen_subnet {
                listen.extend(l.endpoints_of(self.proto(), &local).map_err(|e| bad(format!("--listen-subnet: {e}")))?);
            }
        }
        Ok(listen)
    }

    /// The listen endpoints a peer can be dialled at (an unspecified address such as
    /// `0.0.0.0` or a port 0 names no place to dial): what the re-dialler announces.
    pub fn dialable_locators(&self) -> Vec<String> {
        let listen = self.listen_endpoints().unwrap_or_default();
        listen
            .into_iter()
            .filter(|e| {
                let addr = e
                    .strip_prefix("tcp/")
                    .or_else(|| e.strip_prefix("tls/"))
                    .and_then(|a| a.split('#').next())
                    .and_then(|a| a.parse::<std::net::SocketAddr>().ok());
                addr.is_some_and(|a| !a.ip().is_unspecified() && a.port() != 0)
            })
            .collect()
    }

    /// Opens the session on a runtime the caller keeps (for [`redial::Redial`]: dialling a peer
    /// is the runtime's, not the session's).
    pub async fn open_with_runtime(&self) -> Result<(zenoh::Session, zenoh::internal::runtime::Runtime), NetError> {
        let config = self.to_config()?;
        linger::Unlinger::ensure();
        let opened = async {
            let mut rt = zenoh::internal::runtime::RuntimeBuilder::new(config).build().await?;
            let session = zenoh::session::init(rt.clone().into()).await?;
            rt.start().await?;
            Ok::<_, zenoh::Error>((session, rt))
        };
        opened.await.map_err(|e| self.open_error(e))
    }

    /// Zenoh's error, typed. Zenoh reports a listener it could not make as text only
    /// (zenoh-link-tcp's `new_listener`: "Can not create a new TCP listener bound to …", the
    /// OS error formatted inside), so this is the one place that reads it.
    fn open_error(&self, e: zenoh::Error) -> NetError {
        let msg = e.to_string();
        let what = || BadInput(format!("cannot listen on {:?}: {msg}", self.listen_endpoints().unwrap_or_default()));
        if msg.contains("Address already in use") || msg.contains("AddrInUse") {
            return NetError::AddressInUse(what());
        }
        if msg.contains("Can not create a new TCP listener") || msg.contains("Can not create a new TLS listener") {
            return NetError::Bad(what());
        }
        NetError::Zenoh(format!("opening the session: {msg}"))
    }

    /// Whether this process re-dials the peers it lost ([`redial`]): a peer does (a cut longer
    /// than the lease closes links for good in Zenoh 1.10); a client's router is re-dialled by
    /// Zenoh itself.
    pub fn redials(&self) -> bool {
        self.mode != Some(Mode::Client)
    }

    /// Zenoh's lease in this process (s): `--lease-ms`, or Zenoh's default.
    pub fn lease_s(&self) -> f64 {
        self.lease_ms.unwrap_or(ZENOH_LEASE_MS) as f64 / 1000.0
    }

    /// Opens the session.
    pub async fn open(&self) -> Result<zenoh::Session, NetError> {
        let config = self.to_config()?;
        linger::Unlinger::ensure();
        zenoh::open(config).await.map_err(|e| self.open_error(e))
    }
}

/// Nanoseconds since the Unix epoch (the ROS 2 robots' clock grid and stamps; with
/// [`unix_ms`], the only wall-clock reads of the network layer).
pub fn unix_ns() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as i64).unwrap_or(0)
}

/// Milliseconds since the Unix epoch (event timestamps).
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
            lease_ms: Some(3000),
            dial_timeout_ms: Some(800),
            tls: None,
            credentials: None,
        };
        let c = ok.to_config().unwrap();
        assert_eq!(c.get_json("transport/unicast/open_timeout").unwrap(), "800");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
        // Zenoh's 10 s by default would keep a dial made during a cut alive long after it.
        let default = ZenohArgs::default().to_config().unwrap();
        assert_eq!(default.get_json("transport/unicast/open_timeout").unwrap(), DIAL_TIMEOUT_MS.to_string());
    }

    #[test]
    fn secure_mode_takes_tls_endpoints_only_and_open_mode_none() {
        let dir = std::env::temp_dir().join(format!("deformo-net-tls-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        tls::make_team("t9", 2, &dir, 1, false).unwrap();
        let mut a = ZenohArgs { tls: Some(dir.clone()), listen: vec!["tls/127.0.0.1:0".into()], ..Default::default() };
        // Not loaded yet: refused rather than opened without credentials.
        assert!(a.to_config().is_err());
        assert_eq!(
            a.secure(tls::Want::Exactly(tls::Identity::Robot(1)), Some("t9")).unwrap(),
            Some(tls::Identity::Robot(1))
        );
        let c = a.to_config().unwrap();
        let acl = c.get_json("access_control").unwrap();
        assert!(acl.contains("\"deny\"") && acl.contains("cn-robot-1"), "{acl}");
        a.connect = vec!["tcp/127.0.0.1:7447".into()];
        let e = a.to_config().unwrap_err();
        assert!(matches!(e, NetError::Bad(_)) && e.to_string().contains("every endpoint is tls/"), "{e}");
        let open = ZenohArgs { connect: vec!["tls/127.0.0.1:7447".into()], ..Default::default() };
        let e = open.to_config().unwrap_err();
        assert!(e.to_string().contains("needs --tls"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
