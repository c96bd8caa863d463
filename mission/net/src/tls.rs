//! The team's security: certificates made by the project, mutual TLS on every link, and
//! Zenoh's access control generated from the team (issue 12).
//!
//! A team has one certificate authority and one certificate per *identity* — `world`,
//! `robot-0` … `robot-(N−1)`, `operator`, `observer`, `router`, `fleet` — the identity in the
//! certificate's common name and the team in its organisation. `mission certs` writes them:
//!
//! ```text
//! DIR/team.json                 the team and its size (which identities exist)
//! DIR/ca/ca.pem, DIR/ca/ca.key  the CA (its key issues certificates: keep it off the robots)
//! DIR/<identity>/               what one process needs, and nothing more:
//!     ca.pem cert.pem key.pem team.json
//! ```
//!
//! A process given `--tls DIR` (an identity's directory, or the team's, where it picks its
//! own) opens only `tls/` links, with a certificate of the team's CA required on both ends,
//! and enforces on what it receives the rules of [`acl`]: robot `i` may publish only as robot
//! `i`, the world alone senses and serves the mission, the observer only listens. The
//! receiver's rules are the ones that count — a forger cannot switch them off — so a peer mesh
//! is covered without a router, and a router checks its clients the same way before it
//! forwards.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicU64, Ordering};

use mission::exit::BadInput;
use mission::keys::Keys;
use serde::{Deserialize, Serialize};

/// Who a process is on the team: the common name of its certificate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Identity {
    /// The world process: senses every robot, serves the mission.
    World,
    /// Robot `i`'s agent.
    Robot(u32),
    /// A person steering the team (live targets, issue 13).
    Operator,
    /// Read-only: sees the team, cannot move it.
    Observer,
    /// A host's `deformo-router`: forwards what it has checked.
    Router,
    /// The ROS 2 robots' own side when one process is every robot's base (a simulator, a lab's
    /// bridge): publishes their poses, hears their velocity commands (`ros2_acl`).
    Fleet,
}

impl fmt::Display for Identity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Identity::World => f.write_str("world"),
            Identity::Robot(i) => write!(f, "robot-{i}"),
            Identity::Operator => f.write_str("operator"),
            Identity::Observer => f.write_str("observer"),
            Identity::Router => f.write_str("router"),
            Identity::Fleet => f.write_str("fleet"),
        }
    }
}

impl FromStr for Identity {
    type Err = String;
    fn from_str(s: &str) -> Result<Identity, String> {
        Ok(match s {
            "world" => Identity::World,
            "operator" => Identity::Operator,
            "observer" => Identity::Observer,
            "router" => Identity::Router,
            "fleet" => Identity::Fleet,
            _ => match s.strip_prefix("robot-").map(str::parse::<u32>) {
                Some(Ok(i)) if s == format!("robot-{i}") => Identity::Robot(i),
                _ => {
                    return Err(format!(
                        "{s:?} is not a team identity (world, robot-<i>, operator, observer, router, fleet)"
                    ))
                }
            },
        })
    }
}

/// `team.json`: the team a set of certificates is for, and how many robots it has
/// certificates for (the access rules name each of them).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamInfo {
    pub team: String,
    pub robots: u32,
}

impl TeamInfo {
    /// Every identity of the team, in the order `mission certs` writes them.
    pub fn identities(&self) -> Vec<Identity> {
        let mut ids = vec![Identity::World];
        ids.extend((0..self.robots).map(Identity::Robot));
        ids.extend([Identity::Operator, Identity::Observer, Identity::Router, Identity::Fleet]);
        ids
    }
}

/// Why certificates could not be made or used.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// The user's to fix (exit 2): a missing or mismatched file, an expired certificate, a
    /// directory that would be overwritten.
    #[error("{0}")]
    Bad(#[source] BadInput),
    #[error("{what}: {err}")]
    Io { what: String, err: std::io::Error },
    #[error("making a certificate: {0}")]
    Rcgen(#[from] rcgen::Error),
}

fn bad(msg: String) -> TlsError {
    TlsError::Bad(BadInput(msg))
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> TlsError {
    let what = what.into();
    move |err| TlsError::Io { what, err }
}

/// The most robots `mission certs` makes certificates for: every robot is a subject of the
/// access rules every process loads.
pub const MAX_ROBOTS: u32 = 1000;

/// A team's certificate authority, in memory: it issues the identities' certificates.
pub struct Authority {
    team: String,
    cert: rcgen::Certificate,
    key: rcgen::KeyPair,
}

/// One issued certificate and its key, PEM.
pub struct Issued {
    pub cert_pem: String,
    pub key_pem: String,
}

fn time_of(unix_s: i64) -> Result<time::OffsetDateTime, TlsError> {
    time::OffsetDateTime::from_unix_timestamp(unix_s).map_err(|e| bad(format!("certificate time {unix_s}: {e}")))
}

/// Seconds since the Unix epoch, now.
pub fn unix_now() -> i64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs() as i64).unwrap_or(0)
}

fn subject(team: &str, cn: &str) -> rcgen::DistinguishedName {
    let mut dn = rcgen::DistinguishedName::new();
    dn.push(rcgen::DnType::OrganizationName, team);
    dn.push(rcgen::DnType::CommonName, cn);
    dn
}

impl Authority {
    /// A new CA for `team`, valid from now for `days`.
    pub fn new(team: &str, days: u32) -> Result<Authority, TlsError> {
        mission::spec::validate_team_name(team).map_err(|m| bad(format!("--team: {m}")))?;
        let mut params = rcgen::CertificateParams::default();
        params.distinguished_name = subject(team, &format!("deformo team {team} CA"));
        params.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Constrained(0));
        params.key_usages = vec![rcgen::KeyUsagePurpose::KeyCertSign, rcgen::KeyUsagePurpose::CrlSign];
        let now = unix_now();
        params.not_before = time_of(now - 60)?;
        params.not_after = time_of(now + i64::from(days) * 86_400)?;
        let key = rcgen::KeyPair::generate()?;
        let cert = params.self_signed(&key)?;
        Ok(Authority { team: team.to_string(), cert, key })
    }

    pub fn cert_pem(&self) -> String {
        self.cert.pem()
    }

    /// The CA's private key, PEM. Written to `ca/ca.key` (owner-only), never printed.
    pub fn key_pem(&self) -> String {
        self.key.serialize_pem()
    }

    /// A certificate for `identity`, valid over `[not_before, not_after]` (Unix seconds), for
    /// both ends of a link (server and client authentication). The identity is the common
    /// name, the team the organisation; no host name is bound (peers move between addresses;
    /// what a peer may do is decided by its identity, see [`acl`]).
    pub fn issue(&self, identity: Identity, not_before: i64, not_after: i64) -> Result<Issued, TlsError> {
        let mut params = rcgen::CertificateParams::default();
        params.distinguished_name = subject(&self.team, &identity.to_string());
        params.is_ca = rcgen::IsCa::ExplicitNoCa;
        params.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages =
            vec![rcgen::ExtendedKeyUsagePurpose::ServerAuth, rcgen::ExtendedKeyUsagePurpose::ClientAuth];
        params.not_before = time_of(not_before)?;
        params.not_after = time_of(not_after)?;
        let key = rcgen::KeyPair::generate()?;
        let cert = params.signed_by(&key, &self.cert, &self.key)?;
        Ok(Issued { cert_pem: cert.pem(), key_pem: key.serialize_pem() })
    }
}

/// Writes `text` to `path`, readable and writable by its owner only (keys and certificates
/// alike: a directory of them is one identity's).
fn write_private(path: &Path, text: &str) -> Result<(), TlsError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)
        .map_err(io(format!("writing {}", path.display())))?;
    f.write_all(text.as_bytes()).map_err(io(format!("writing {}", path.display())))?;
    f.sync_all().map_err(io(format!("writing {}", path.display())))
}

fn make_private_dir(path: &Path) -> Result<(), TlsError> {
    use std::os::unix::fs::DirBuilderExt;
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(path)
        .map_err(io(format!("creating {}", path.display())))
}

/// Writes one identity's directory: the CA's certificate, its own certificate and key, and
/// `team.json`.
pub fn write_identity(dir: &Path, ca_pem: &str, team: &TeamInfo, issued: &Issued) -> Result<(), TlsError> {
    make_private_dir(dir)?;
    write_private(&dir.join("ca.pem"), ca_pem)?;
    write_private(&dir.join("cert.pem"), &issued.cert_pem)?;
    write_private(&dir.join("key.pem"), &issued.key_pem)?;
    write_private(&dir.join("team.json"), &(serde_json::to_string_pretty(team).expect("serialises") + "\n"))
}

/// `mission certs`: a team CA and one certificate per identity under `out` (layout in the
/// module's docs), valid for `days`. An `out` that already holds files is refused unless
/// `force`, which replaces the team's files (and only them). Returns the team and its CA (to
/// issue more, e.g. a test's expired certificate).
pub fn make_team(
    team: &str,
    robots: u32,
    out: &Path,
    days: u32,
    force: bool,
) -> Result<(TeamInfo, Authority), TlsError> {
    if robots == 0 || robots > MAX_ROBOTS {
        return Err(bad(format!("--robots {robots}: must be 1 to {MAX_ROBOTS}")));
    }
    if days == 0 || days > 36_500 {
        return Err(bad(format!("--days {days}: must be 1 to 36500")));
    }
    let occupied = std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(false);
    if occupied && !force {
        return Err(bad(format!(
            "{} is not empty: refusing to overwrite certificates (give --force to replace them)",
            out.display()
        )));
    }
    if out.exists() && !out.is_dir() {
        return Err(bad(format!("{} is not a directory", out.display())));
    }
    let info = TeamInfo { team: team.to_string(), robots };
    let ca = Authority::new(team, days)?;
    if force {
        // Only what a previous `mission certs` wrote: identities of any team size.
        for entry in std::fs::read_dir(out).into_iter().flatten().flatten() {
            let name = entry.file_name().to_string_lossy().to_string();
            if name == "ca" || name.parse::<Identity>().is_ok() {
                std::fs::remove_dir_all(entry.path()).map_err(io(format!("removing {}", entry.path().display())))?;
            }
        }
    }
    make_private_dir(out)?;
    make_private_dir(&out.join("ca"))?;
    write_private(&out.join("ca").join("ca.pem"), &ca.cert_pem())?;
    write_private(&out.join("ca").join("ca.key"), &ca.key_pem())?;
    let now = unix_now();
    let ids = info.identities();
    for &id in &ids {
        let issued = ca.issue(id, now - 60, now + i64::from(days) * 86_400)?;
        write_identity(&out.join(id.to_string()), &ca.cert_pem(), &info, &issued)?;
    }
    write_private(&out.join("team.json"), &(serde_json::to_string_pretty(&info).expect("serialises") + "\n"))?;
    Ok((info, ca))
}

/// The identity a process wants to run as.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Want {
    /// Exactly this one.
    Exactly(Identity),
    /// Some robot (`agent --id auto`): the certificate says which.
    AnyRobot,
}

/// One process's credentials, checked: files present, the certificate of the team's CA, of
/// the identity it runs as, of the team it runs in, and valid now.
#[derive(Clone, Debug)]
pub struct Credentials {
    pub identity: Identity,
    pub team: TeamInfo,
    pub dir: PathBuf,
    /// A router standing in for the robots' `rmw_zenohd` also confines each identity to its
    /// own ROS 2 topics ([`crate::ros2_acl`]; `deformo-router --mission`).
    pub ros2: Option<crate::ros2_acl::Ros2Acl>,
}

impl Credentials {
    pub fn ca(&self) -> PathBuf {
        self.dir.join("ca.pem")
    }
    pub fn cert(&self) -> PathBuf {
        self.dir.join("cert.pem")
    }
    pub fn key(&self) -> PathBuf {
        self.dir.join("key.pem")
    }

    /// Loads and checks the credentials in `dir` — an identity's directory, or a team's
    /// directory holding one for the wanted identity. `team`, when the process knows it, must
    /// be the certificates' team. Every mismatch is [`TlsError::Bad`], naming the file.
    pub fn load(dir: &Path, want: Want, team: Option<&str>) -> Result<Credentials, TlsError> {
        let dir = match want {
            _ if dir.join("cert.pem").exists() => dir.to_path_buf(),
            Want::Exactly(id) if dir.join(id.to_string()).join("cert.pem").exists() => dir.join(id.to_string()),
            Want::Exactly(id) => {
                return Err(bad(format!(
                    "--tls {}: neither it nor {}/{id} holds a cert.pem (make them with `mission certs`)",
                    dir.display(),
                    dir.display()
                )))
            }
            Want::AnyRobot => {
                return Err(bad(format!(
                    "--tls {}: no cert.pem there; with --id auto give the robot's own directory (e.g. {}/robot-3)",
                    dir.display(),
                    dir.display()
                )))
            }
        };
        let read = |name: &str| {
            let p = dir.join(name);
            std::fs::read(&p).map_err(|e| bad(format!("--tls: reading {}: {e}", p.display())))
        };
        let info: TeamInfo = serde_json::from_slice(&read("team.json")?)
            .map_err(|e| bad(format!("--tls: {}: {e}", dir.join("team.json").display())))?;
        if let Some(t) = team {
            if t != info.team {
                return Err(bad(format!(
                    "--tls {}: the certificates are for team {:?}, this process runs in team {t:?}",
                    dir.display(),
                    info.team
                )));
            }
        }
        let _ = read("key.pem")?;
        let cert_path = dir.join("cert.pem");
        let ca_der = pem_der(&read("ca.pem")?, &dir.join("ca.pem"))?;
        let cert_der = pem_der(&read("cert.pem")?, &cert_path)?;
        let (_, ca) = x509_parser::parse_x509_certificate(&ca_der)
            .map_err(|e| bad(format!("--tls: {}: not a certificate: {e}", dir.join("ca.pem").display())))?;
        let (_, cert) = x509_parser::parse_x509_certificate(&cert_der)
            .map_err(|e| bad(format!("--tls: {}: not a certificate: {e}", cert_path.display())))?;
        if cert.issuer() != ca.subject() {
            return Err(bad(format!(
                "--tls: {} was issued by {:?}, not by this team's CA {:?} ({})",
                cert_path.display(),
                cert.issuer().to_string(),
                ca.subject().to_string(),
                dir.join("ca.pem").display()
            )));
        }
        if cert.verify_signature(Some(ca.public_key())).is_err() {
            return Err(bad(format!(
                "--tls: {} is not signed by {}",
                cert_path.display(),
                dir.join("ca.pem").display()
            )));
        }
        let first = |it: &mut dyn Iterator<Item = &x509_parser::x509::AttributeTypeAndValue>| {
            it.next().and_then(|a| a.as_str().ok()).map(str::to_string)
        };
        let cn = first(&mut cert.subject().iter_common_name()).unwrap_or_default();
        let org = first(&mut cert.subject().iter_organization()).unwrap_or_default();
        if org != info.team {
            return Err(bad(format!(
                "--tls: {} is for team {org:?}, its team.json says {:?}",
                cert_path.display(),
                info.team
            )));
        }
        let identity: Identity = cn.parse().map_err(|e| bad(format!("--tls: {}: {e}", cert_path.display())))?;
        match want {
            Want::Exactly(w) if w != identity => {
                return Err(bad(format!(
                    "--tls: {} is {identity}'s certificate; this process runs as {w}",
                    cert_path.display()
                )))
            }
            Want::AnyRobot if !matches!(identity, Identity::Robot(_)) => {
                return Err(bad(format!("--tls: {} is {identity}'s certificate, not a robot's", cert_path.display())))
            }
            _ => {}
        }
        let now = unix_now();
        let validity = cert.validity();
        if now < validity.not_before.timestamp() {
            return Err(bad(format!(
                "--tls: {} is not valid before {} (this host's clock says {})",
                cert_path.display(),
                validity.not_before,
                x509_parser::time::ASN1Time::from_timestamp(now).map(|t| t.to_string()).unwrap_or_default()
            )));
        }
        if now > validity.not_after.timestamp() {
            return Err(bad(format!(
                "--tls: {} expired on {}: make new certificates (`mission certs`)",
                cert_path.display(),
                validity.not_after
            )));
        }
        Ok(Credentials { identity, team: info, dir, ros2: None })
    }

    /// Puts mutual TLS and the team's access rules into a Zenoh configuration.
    pub fn apply(&self, c: &mut zenoh::Config) -> Result<(), String> {
        let path = |p: PathBuf| serde_json::to_string(&p.to_string_lossy()).expect("strings serialise");
        let tls = "transport/link/tls";
        let set = |c: &mut zenoh::Config, k: &str, v: String| c.insert_json5(k, &v).map_err(|e| format!("{k}: {e}"));
        set(c, &format!("{tls}/root_ca_certificate"), path(self.ca()))?;
        for side in ["listen", "connect"] {
            set(c, &format!("{tls}/{side}_certificate"), path(self.cert()))?;
            set(c, &format!("{tls}/{side}_private_key"), path(self.key()))?;
        }
        set(c, &format!("{tls}/enable_mtls"), "true".into())?;
        // Peers are dialled by address, which moves (a robot's radio); a certificate names an
        // identity, not a host. The CA's signature is checked on both ends regardless, and
        // what the other end may do is decided by its identity (the rules below).
        set(c, &format!("{tls}/verify_name_on_connect"), "false".into())?;
        set(c, &format!("{tls}/close_link_on_expiration"), "true".into())?;
        set(c, "access_control", acl(&self.team, self.ros2.as_ref()).to_string())
    }
}

fn pem_der(bytes: &[u8], path: &Path) -> Result<Vec<u8>, TlsError> {
    let (_, pem) = x509_parser::pem::parse_x509_pem(bytes)
        .map_err(|e| bad(format!("--tls: {}: not a PEM certificate: {e}", path.display())))?;
    Ok(pem.contents)
}

/// Zenoh's access control for a team (its `access_control` section), deny by default. What
/// each identity may send to the process that loads it (ingress):
///
/// | identity   | may put                                   | may declare / answer                          |
/// |------------|-------------------------------------------|-----------------------------------------------|
/// | every one  | —                                         | subscribers, liveliness subscribers and queries on the team's keys; queries of `mission` |
/// | `robot-i`  | `pose/i`, `cmd/i`, `event/i`, `stats/i`, `where/*` | tokens `alive/i/*`, `claim/i/*`       |
/// | `world`    | `sense/*`, `frame`, `log`, `target/now`, `goal` | token `alive/world/*`; the `mission` queryable and its replies |
/// | `operator` | `target` (live retargeting)               | —                                             |
/// | `observer` | —                                         | —                                             |
/// | `router`   | anything (it forwards what it checked at its own ingress) | anything                      |
/// | `fleet`    | — (on the team's keys)                    | —                                             |
///
/// With `ros2` (a ROS 2 mission's router), each identity also gets its rules on the robots'
/// topics ([`crate::ros2_acl`]).
///
/// What a process sends (egress) is not restricted: only the team's certificates can open a
/// link, and every receiver applies these rules itself.
pub fn acl(team: &TeamInfo, ros2: Option<&crate::ros2_acl::Ros2Acl>) -> serde_json::Value {
    use serde_json::json;
    let keys = Keys::new(&team.team);
    let all = [
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "reply",
        "declare_queryable",
        "liveliness_token",
        "liveliness_query",
        "declare_liveliness_subscriber",
    ];
    // `**` matches no verbatim chunk (`@…`): the ROS graph's `@ros2_lv` is named on its own
    // (a ROS 2 team's processes declare graph tokens and read the graph through the router).
    let everything = ["**".to_string(), format!("{}/**", mission::ros2::graph::PREFIX)];
    let mut rules = vec![
        json!({"id": "egress", "messages": all, "flows": ["egress"], "permission": "allow", "key_exprs": everything}),
        json!({"id": "listen", "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "flows": ["ingress"], "permission": "allow", "key_exprs": [keys.all()]}),
        json!({"id": "ask-mission", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": [keys.mission()]}),
        json!({"id": "world-put", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": [keys.senses(), keys.frame(), keys.log(), keys.target_now(), keys.goal()]}),
        json!({"id": "world-token", "messages": ["liveliness_token"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": [keys.alive_worlds()]}),
        json!({"id": "world-mission", "messages": ["declare_queryable", "reply"], "flows": ["ingress"],
            "permission": "allow", "key_exprs": [keys.mission()]}),
        json!({"id": "operator-put", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
            "key_exprs": [keys.target()]}),
        json!({"id": "router-all", "messages": all, "flows": ["ingress"], "permission": "allow", "key_exprs": everything}),
    ];
    // One subject per identity, none overlapping: each link then matches exactly one subject,
    // which the refusal counter relies on (see `AclCounter`).
    let common = ["egress", "listen", "ask-mission"];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    if let Some(r) = ros2 {
        rules.extend(r.rules());
    }
    let mut policy = |id: Identity, own: Vec<String>| {
        subjects.push(json!({"id": format!("cn-{id}"), "cert_common_names": [id.to_string()]}));
        let ros: Vec<String> = ros2.map(|r| r.rules_of(id)).unwrap_or_default();
        let rules: Vec<String> = common.iter().map(|r| r.to_string()).chain(own).chain(ros).collect();
        policies.push(json!({"id": id.to_string(), "rules": rules, "subjects": [format!("cn-{id}")]}));
    };
    policy(Identity::World, vec!["world-put".into(), "world-token".into(), "world-mission".into()]);
    policy(Identity::Operator, vec!["operator-put".into()]);
    policy(Identity::Observer, vec![]);
    policy(Identity::Router, vec!["router-all".into()]);
    policy(Identity::Fleet, vec![]);
    for i in 0..team.robots {
        rules.push(json!({"id": format!("robot-{i}-put"), "messages": ["put"], "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.pose(i), keys.cmd(i), keys.event(i), keys.stats(i), keys.wheres()]}));
        rules.push(json!({"id": format!("robot-{i}-token"), "messages": ["liveliness_token"], "flows": ["ingress"],
            "permission": "allow", "key_exprs": [keys.alive_id(i), keys.claims_of(i)]}));
        policy(Identity::Robot(i), vec![format!("robot-{i}-put"), format!("robot-{i}-token")]);
    }
    json!({"enabled": true, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies})
}

/// Messages Zenoh's access control refused, counted by a tracing layer: Zenoh 1.10 reports a
/// refusal only as a trace event of its access-control module (no counter is exposed without
/// its `stats` feature, which would count every message of every run). The drivers report the
/// count with their own refusals, as reason `acl`.
static ACL_DENIED: AtomicU64 = AtomicU64::new(0);

/// The tracing target of Zenoh's access control.
pub const ACL_TARGET: &str = "zenoh::net::routing::interceptor::access_control";

/// Refusals counted so far (since the process started).
pub fn acl_denied() -> u64 {
    ACL_DENIED.load(Ordering::Relaxed)
}

/// A tracing layer that counts Zenoh's access-control refusals of messages.
///
/// Zenoh logs a decision per message (`Using cached result: … is unauthorized …` for a key it
/// has seen, `… is unauthorized …` otherwise), but also one per message kind each time it
/// fills its cache for a new key (`caching permissions for …`, then nine decisions, allowed
/// or not, for no message at all). Each call site says one of these; the first event of a
/// site is read to tell which, and the site is remembered (an allowed message then costs a
/// map lookup). The nine decisions after a `caching` event on the same thread are skipped:
/// [`acl`] gives every link exactly one subject, so each decision logs once.
#[derive(Default)]
pub struct AclCounter {
    sites: std::sync::RwLock<BTreeMap<usize, Site>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Site {
    Caching,
    CachedDeny,
    Decision { deny: bool },
    Other,
}

/// How many decisions Zenoh makes when it fills the cache for a key (one per message kind).
const CACHE_DECISIONS: u32 = 9;

thread_local! {
    static SKIP: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

struct Message(String);

impl tracing::field::Visit for Message {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

fn classify(m: &str) -> Site {
    let deny = m.contains("is unauthorized") || m.contains("has an authorization error");
    if m.contains("caching permissions") {
        Site::Caching
    } else if m.starts_with("Using cached result") {
        if deny {
            Site::CachedDeny
        } else {
            Site::Other
        }
    } else if deny || m.contains("is authorized") {
        Site::Decision { deny }
    } else {
        Site::Other
    }
}

impl AclCounter {
    /// Looks at one tracing event (a logging layer's `on_event`: `mission_process` wraps this
    /// counter in one, so that this library sets up no logging).
    pub fn observe(&self, event: &tracing::Event<'_>) {
        let key = event.metadata() as *const _ as usize;
        let known = self.sites.read().ok().and_then(|s| s.get(&key).copied());
        let site = match known {
            Some(s) => s,
            None => {
                let mut m = Message(String::new());
                event.record(&mut m);
                let s = classify(&m.0);
                if let Ok(mut sites) = self.sites.write() {
                    sites.insert(key, s);
                }
                s
            }
        };
        let refused = match site {
            Site::Caching => {
                SKIP.with(|c| c.set(CACHE_DECISIONS));
                false
            }
            Site::CachedDeny => true,
            Site::Decision { deny } => SKIP.with(|c| match c.get() {
                0 => deny,
                n => {
                    c.set(n - 1);
                    false
                }
            }),
            Site::Other => false,
        };
        if refused {
            ACL_DENIED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identities_round_trip_and_bad_ones_are_named() {
        for id in [Identity::World, Identity::Robot(0), Identity::Robot(17), Identity::Operator, Identity::Observer] {
            assert_eq!(id.to_string().parse::<Identity>(), Ok(id));
        }
        for bad in ["robot-", "robot-x", "robot-03", "robot--1", "admin", ""] {
            assert!(bad.parse::<Identity>().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn a_team_is_made_checked_and_not_overwritten() {
        let dir = std::env::temp_dir().join(format!("deformo-certs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (info, _) = make_team("t1", 3, &dir, 30, false).unwrap();
        assert_eq!(info.identities().len(), 1 + 3 + 4);
        for id in info.identities() {
            assert!(dir.join(id.to_string()).join("cert.pem").exists(), "{id}");
        }
        use std::os::unix::fs::PermissionsExt;
        let key = dir.join("robot-2").join("key.pem");
        assert_eq!(std::fs::metadata(&key).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(std::fs::metadata(dir.join("ca").join("ca.key")).unwrap().permissions().mode() & 0o777, 0o600);
        // An identity's directory, or the team's.
        let c = Credentials::load(&dir.join("robot-2"), Want::AnyRobot, Some("t1")).unwrap();
        assert_eq!(c.identity, Identity::Robot(2));
        assert_eq!(c.team, TeamInfo { team: "t1".into(), robots: 3 });
        let w = Credentials::load(&dir, Want::Exactly(Identity::World), None).unwrap();
        assert_eq!(w.dir, dir.join("world"));
        // The wrong identity, the wrong team, a robot's directory for the world.
        let e = Credentials::load(&dir.join("robot-2"), Want::Exactly(Identity::Robot(1)), None).unwrap_err();
        assert!(e.to_string().contains("robot-2's certificate; this process runs as robot-1"), "{e}");
        let e = Credentials::load(&dir.join("robot-2"), Want::AnyRobot, Some("t2")).unwrap_err();
        assert!(e.to_string().contains("team \"t1\""), "{e}");
        let e = Credentials::load(&dir.join("observer"), Want::AnyRobot, None).unwrap_err();
        assert!(e.to_string().contains("not a robot's"), "{e}");
        // Again: refused, then replaced with --force.
        let e = make_team("t1", 3, &dir, 30, false).err().expect("refused");
        assert!(matches!(e, TlsError::Bad(_)) && e.to_string().contains("--force"), "{e}");
        let before = std::fs::read(&key).unwrap();
        make_team("t1", 2, &dir, 30, true).unwrap();
        assert_ne!(std::fs::read(&key).ok(), Some(before), "robot-2 of a 3-robot team is gone");
        assert!(!dir.join("robot-2").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn expired_and_foreign_certificates_are_refused_at_start() {
        let dir = std::env::temp_dir().join(format!("deformo-certs-bad-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let info = TeamInfo { team: "t3".into(), robots: 4 };
        let ca = Authority::new("t3", 10).unwrap();
        let now = unix_now();
        let old = ca.issue(Identity::Robot(1), now - 10 * 86_400, now - 86_400).unwrap();
        write_identity(&dir.join("old"), &ca.cert_pem(), &info, &old).unwrap();
        let e = Credentials::load(&dir.join("old"), Want::AnyRobot, None).unwrap_err();
        assert!(e.to_string().contains("expired on"), "{e}");
        // Signed by another CA of the same team name: refused by signature, not by name.
        let other = Authority::new("t3", 10).unwrap();
        let forged = other.issue(Identity::Robot(1), now - 60, now + 86_400).unwrap();
        write_identity(&dir.join("forged"), &ca.cert_pem(), &info, &forged).unwrap();
        let e = Credentials::load(&dir.join("forged"), Want::AnyRobot, None).unwrap_err();
        assert!(e.to_string().contains("not signed by"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_rules_name_every_robot_and_zenoh_accepts_them() {
        let info = TeamInfo { team: "hex".into(), robots: 6 };
        let acl = acl(&info, None);
        let text = acl.to_string();
        for i in 0..6 {
            assert!(text.contains(&format!("\"deformo/hex/pose/{i}\"")));
            assert!(text.contains(&format!("\"cn-robot-{i}\"")));
        }
        // Each identity is exactly one subject (the refusal counter relies on it).
        let subjects = acl["subjects"].as_array().unwrap();
        assert_eq!(subjects.len(), info.identities().len());
        for s in subjects {
            assert_eq!(s["cert_common_names"].as_array().map(Vec::len), Some(1), "{s}");
        }
        assert!(!text.contains("pose/6"));
        let mut c = zenoh::Config::default();
        c.insert_json5("access_control", &text).expect("zenoh takes the rules");
    }
}
