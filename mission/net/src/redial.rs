//! Re-dialling peers after a partition of any length (issue 11).
//!
//! Zenoh 1.10 re-dials only the endpoints a session was configured to connect to. A peer it
//! learned through gossip is never dialled again once the link to it closes — and a cut longer
//! than the lease closes it — because gossip sends its link-state lists only on a new link and
//! nothing sends them again (zenoh's `net/protocol/gossip.rs`: `add_link` sends the full list,
//! `remove_link` sends nothing; peers do not forward each other's declarations either). A team
//! cut off its team network for 20 s therefore never re-formed.
//!
//! So each agent announces where it listens, on `where/<zid>`; every agent remembers where its
//! peers listen ([`Directory`]), and twice a second dials every remembered peer it has no link
//! to. The first agent to get through re-forms the link both ways: a robot whose radio comes
//! back with a **new** address dials the peers that kept theirs, so it needs to be reachable at
//! nothing. [`Directory`] is the decision, sans I/O; [`Redial`] the driver.

use std::collections::{HashMap, HashSet};
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mission::keys::Keys;
use zenoh::config::{Locator, ZenohId};
use zenoh::internal::runtime::Runtime;
use zenoh::sample::Locality;
use zenoh::Wait;

/// How often an agent announces itself and dials what it misses. Each dial lasts at most
/// `--dial-timeout-ms` (1 s), so after a cut a fresh attempt is under way within about 1.5 s of
/// the network's return.
pub const PERIOD: Duration = Duration::from_millis(500);
/// A dial still unanswered after this long is given up and tried again: a safety net, since
/// Zenoh ends each dial itself after `--dial-timeout-ms`. (Zenoh's own dial is not cancelled:
/// dropping a `connect_peer` future leaves Zenoh's "already connecting" mark on the peer, and
/// the pair was seen unable to link again.)
const DIAL_TIMEOUT_S: f64 = 5.0;
/// A link is deaf ([`Directory::deaf`]) when a peer's announcements stopped over it for this
/// many leases: a peer that is merely gone has its link closed by the lease first.
pub const DEAF_LEASES: f64 = 2.0;
/// A peer unheard of for this long is forgotten (a robot gone for good; an hour covers any
/// cut worth healing).
const FORGET_S: f64 = 3600.0;
/// At most this many locators in one announcement, each at most this long.
const MAX_LOCATORS: usize = 8;
const MAX_LOCATOR_LEN: usize = 128;

#[derive(Clone, Debug)]
struct Known {
    locators: Vec<String>,
    heard: f64,
    dialing_since: Option<f64>,
    /// This session has had a link to the peer: the peer knows where we listen, and from then
    /// on only the greater Zenoh id of the two re-dials.
    linked_once: bool,
    /// Since when the current link to the peer has been seen.
    linked_since: Option<f64>,
}

/// Where the peers listen, and whom to dial: sans I/O, time in seconds as an argument.
#[derive(Clone, Debug)]
pub struct Directory {
    me: String,
    /// At most this many peers are remembered (forged announcements cannot grow it without
    /// bound); the one heard of longest ago goes first.
    capacity: usize,
    known: HashMap<String, Known>,
}

impl Directory {
    /// The directory of session `me`, remembering at most `capacity` peers.
    pub fn new(me: &str, capacity: usize) -> Directory {
        Directory { me: me.to_string(), capacity: capacity.max(1), known: HashMap::new() }
    }

    /// Parses an announcement's payload: one locator per line, each `tcp/<IP>:<PORT>` or
    /// `tls/<IP>:<PORT>` (no host
    /// names: a forged announcement must not make agents resolve names). `None` if it is not one.
    pub fn parse(payload: &[u8]) -> Option<Vec<String>> {
        let text = std::str::from_utf8(payload).ok()?;
        let locs: Vec<String> = text.lines().map(str::to_string).collect();
        let ok = !locs.is_empty()
            && locs.len() <= MAX_LOCATORS
            && locs.iter().all(|l| {
                let addr = l
                    .strip_prefix("tcp/")
                    .or_else(|| l.strip_prefix("tls/"))
                    .and_then(|a| a.parse::<std::net::SocketAddr>().ok());
                l.len() <= MAX_LOCATOR_LEN
                    && addr.is_some_and(|a| !a.ip().is_unspecified())
                    && Locator::from_str(l).is_ok()
            });
        ok.then_some(locs)
    }

    /// Peer `zid` says at `now` that it listens on `locators`. Another peer remembered at one
    /// of them is forgotten: its address went to this one (a replaced container).
    pub fn heard(&mut self, zid: &str, locators: Vec<String>, now: f64) {
        if zid == self.me {
            return;
        }
        self.known.retain(|z, k| z == zid || !k.locators.iter().any(|l| locators.contains(l)));
        let (dialing_since, linked_since) =
            self.known.get(zid).map_or((None, None), |k| (k.dialing_since, k.linked_since));
        // An announcement travels over a direct link only (peers do not route for each
        // other): hearing one means we are linked, however briefly — a link that lived less
        // than a period between two cuts still counts, so that only the greater id re-dials.
        self.known
            .insert(zid.to_string(), Known { locators, heard: now, dialing_since, linked_once: true, linked_since });
        while self.known.len() > self.capacity {
            let oldest = self.known.iter().min_by(|a, b| a.1.heard.total_cmp(&b.1.heard)).map(|(z, _)| z.clone());
            if let Some(z) = oldest {
                self.known.remove(&z);
            }
        }
    }

    /// Whether this session dials `peer` (rather than waiting to be dialled): the greater Zenoh
    /// id dials, as Zenoh's own gossip does with `autoconnect_strategy = "greater-zid"`
    /// (`ZenohArgs` sets it), so that two peers never open a link to each other at the same
    /// moment — Zenoh refuses one of the two, and the key mappings of the link it keeps were
    /// seen lost ("Route data with unknown scope"), the pair deaf to each other.
    fn dials(&self, peer: &str) -> bool {
        match (ZenohId::from_str(&self.me), ZenohId::from_str(peer)) {
            (Ok(me), Ok(p)) => me.to_le_bytes() > p.to_le_bytes(),
            _ => false,
        }
    }

    /// The same directory for a new session `me` of this process (it moved to a new address):
    /// the peers it knew are still where they were, but none knows the new session yet.
    pub fn for_session(&mut self, me: &str) {
        self.me = me.to_string();
        self.known.remove(me);
        for k in self.known.values_mut() {
            k.linked_once = false;
            k.dialing_since = None;
            k.linked_since = None;
        }
    }

    /// Whom to dial at `now`: every remembered peer not in `linked`, not forgotten, not being
    /// dialled already, and that this session is the one to dial — the greater Zenoh id of a
    /// pair once linked, else this session (the peer cannot know where a session it was never
    /// linked to listens: a session opened on a new address). Each is marked as being dialled
    /// until [`Directory::dialed`].
    pub fn to_dial(&mut self, linked: &HashSet<String>, now: f64) -> Vec<(String, Vec<String>)> {
        self.known.retain(|_, k| now - k.heard <= FORGET_S);
        let mut out = Vec::new();
        let dials: HashSet<String> = self.known.keys().filter(|z| self.dials(z)).cloned().collect();
        for (zid, k) in &mut self.known {
            if linked.contains(zid) {
                k.linked_once = true;
                k.linked_since.get_or_insert(now);
                continue;
            }
            k.linked_since = None;
            let busy = k.dialing_since.is_some_and(|t| now - t < DIAL_TIMEOUT_S);
            if !busy && (dials.contains(zid) || !k.linked_once) {
                k.dialing_since = Some(now);
                out.push((zid.clone(), k.locators.clone()));
            }
        }
        out.sort();
        out
    }

    /// A peer we are linked to but deaf to, at `now` (as of the last [`Directory::to_dial`]):
    /// its link has lasted `after` seconds and none of its announcements (every [`PERIOD`])
    /// came over it for as long. `after` must exceed the lease (see [`DEAF_LEASES`]): a cut
    /// peer's link goes silent too, until the lease closes it. Seen once in the compose tests after links flapped within half a
    /// second: Zenoh kept a link on which one side's declarations were lost, so that side
    /// received nothing from the other, for good. The cure is a new session (what an agent
    /// does for a new address): its links are all new.
    pub fn deaf(&self, now: f64, after: f64) -> Option<String> {
        let mut deaf: Vec<&String> = self
            .known
            .iter()
            .filter(|(_, k)| k.linked_since.is_some_and(|t| now - t >= after) && now - k.heard >= after)
            .map(|(z, _)| z)
            .collect();
        deaf.sort();
        deaf.first().map(|z| z.to_string())
    }

    /// The dial of `zid` ended (it got through or not).
    pub fn dialed(&mut self, zid: &str) {
        if let Some(k) = self.known.get_mut(zid) {
            k.dialing_since = None;
        }
    }

    /// How many peers are remembered.
    pub fn len(&self) -> usize {
        self.known.len()
    }

    pub fn is_empty(&self) -> bool {
        self.known.is_empty()
    }
}

/// The running re-dialler of a peer session: announces `locators` on `where/<zid>`, listens to
/// the peers' announcements, and dials the missing. Stops when dropped.
pub struct Redial {
    task: tokio::task::JoinHandle<()>,
    dir: Arc<Mutex<Directory>>,
    deaf: tokio::sync::mpsc::Receiver<String>,
    sub: Option<zenoh::pubsub::Subscriber<()>>,
}

impl Drop for Redial {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Redial {
    /// Starts re-dialling for `session` (opened on `runtime`, with a lease of `lease_s`), which
    /// listens on `locators`; a team of `n` robots. `known` is the directory of this process's
    /// previous session, if it had one: the new session dials the peers it knew.
    pub async fn start(
        session: &zenoh::Session,
        runtime: Runtime,
        keys: &Keys,
        locators: Vec<String>,
        n: usize,
        lease_s: f64,
        known: Option<Arc<Mutex<Directory>>>,
    ) -> zenoh::Result<Redial> {
        let deaf_after = (DEAF_LEASES * lease_s).max(5.0 * PERIOD.as_secs_f64());
        let me = session.zid().to_string();
        let clock = Instant::now();
        let dir = match known {
            Some(d) => {
                lock(&d).for_session(&me);
                d
            }
            None => Arc::new(Mutex::new(Directory::new(&me, 4 * n + 16))),
        };
        let kept = dir.clone();
        let d = dir.clone();
        // Dial only over our own protocol: a secure team's peers are `tls/` (a `tcp/` locator
        // announced to it would name a link without a certificate, refused anyway).
        let proto = locators.first().and_then(|l| l.split_once('/')).map_or("tcp", |(p, _)| p).to_string() + "/";
        let sub = session
            .declare_subscriber(keys.wheres())
            .allowed_origin(Locality::Remote)
            .callback(move |s| {
                let Some(zid) = s.key_expr().as_str().rsplit('/').next() else { return };
                if ZenohId::from_str(zid).is_err() || s.payload().len() > MAX_LOCATORS * (MAX_LOCATOR_LEN + 1) {
                    return;
                }
                if let Some(mut locs) = Directory::parse(&s.payload().to_bytes()) {
                    locs.retain(|l| l.starts_with(&proto));
                    if !locs.is_empty() {
                        lock(&d).heard(zid, locs, clock.elapsed().as_secs_f64());
                    }
                }
            })
            .await?;
        let publisher = session.declare_publisher(keys.where_(&me)).await?;
        let announcement = locators.join("\n");
        let session = session.clone();
        let (told, deaf) = tokio::sync::mpsc::channel(1);
        let task = tokio::spawn(async move {
            let mut said = false;
            let mut tick = tokio::time::interval(PERIOD);
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
            loop {
                tick.tick().await;
                if !announcement.is_empty() {
                    let _ = publisher.put(announcement.clone()).wait();
                }
                let linked: HashSet<String> = session.info().peers_zid().await.map(|z| z.to_string()).collect();
                let now = clock.elapsed().as_secs_f64();
                let due = lock(&dir).to_dial(&linked, now);
                if let Some(peer) = lock(&dir).deaf(now, deaf_after).filter(|_| !said) {
                    tracing::warn!(%peer, "linked to a peer but hearing nothing from it for {deaf_after} s: a new session");
                    said = true;
                    let _ = told.try_send(peer);
                }
                for (zid, locs) in due {
                    let (rt, dir) = (runtime.clone(), dir.clone());
                    tokio::spawn(async move {
                        let locs: Vec<Locator> = locs.iter().filter_map(|l| Locator::from_str(l).ok()).collect();
                        if let Ok(z) = ZenohId::from_str(&zid) {
                            let ok = rt.connect_peer(&z.into(), &locs).await;
                            tracing::debug!(peer = %zid, ok, "re-dialled");
                        }
                        lock(&dir).dialed(&zid);
                    });
                }
            }
        });
        Ok(Redial { task, dir: kept, deaf, sub: Some(sub) })
    }

    /// Resolves once this session is found deaf to a peer it is linked to
    /// ([`Directory::deaf`]), with that peer's Zenoh id: the caller opens a new session. Once
    /// per session.
    pub async fn deaf(&mut self) -> String {
        match self.deaf.recv().await {
            Some(peer) => peer,
            None => std::future::pending().await,
        }
    }

    /// Test hook: stops hearing the peers' announcements, the links kept — what a session
    /// whose declarations the peers lost goes through ([`Directory::deaf`] then finds it deaf).
    /// The end-to-end test of the cure deafens an agent this way (`agent --test-deafen-s`).
    #[doc(hidden)]
    pub fn deafen(&mut self) {
        self.sub = None;
    }

    /// The directory, for the next session of this process.
    pub fn directory(&self) -> Arc<Mutex<Directory>> {
        self.dir.clone()
    }
}

fn lock(d: &Mutex<Directory>) -> std::sync::MutexGuard<'_, Directory> {
    d.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(z: &[&str]) -> HashSet<String> {
        z.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn a_peer_without_a_link_is_dialled_once_at_a_time_until_it_is_back() {
        let mut d = Directory::new("f5", 10);
        d.heard("a1", vec!["tcp/10.0.0.1:7448".into()], 0.0);
        d.heard("b2", vec!["tcp/10.0.0.2:7448".into()], 0.0);
        d.heard("f5", vec!["tcp/10.0.0.9:7448".into()], 0.0);
        d.heard("ff", vec!["tcp/10.0.0.3:7448".into()], 0.0);
        assert_eq!(d.len(), 3, "an agent does not remember itself");
        // "ff" is the greater Zenoh id (compared as Zenoh does, byte by byte, least significant
        // first): it dials us, we never dial it.
        // Both linked: nobody to dial.
        assert!(d.to_dial(&set(&["a1", "b2", "ff"]), 1.0).is_empty());
        // The cut: b2's link is gone (its lease expired); it is dialled, and not again while
        // that dial is under way.
        assert_eq!(d.to_dial(&set(&["a1"]), 2.0), [("b2".to_string(), vec!["tcp/10.0.0.2:7448".to_string()])]);
        assert!(d.to_dial(&set(&["a1"]), 3.0).is_empty());
        // The dial failed (still cut): the next round dials again — for as long as it takes.
        d.dialed("b2");
        assert_eq!(d.to_dial(&set(&["a1"]), 100.0).len(), 1);
        // A dial that never answers is given up after its timeout and tried again.
        assert_eq!(d.to_dial(&set(&["a1"]), 100.0 + DIAL_TIMEOUT_S).len(), 1);
        d.dialed("b2");
        assert!(d.to_dial(&set(&["a1", "b2"]), 200.0).is_empty(), "a linked peer was dialled");
    }

    #[test]
    fn a_new_session_dials_every_peer_it_knew_and_after_a_link_only_the_greater_id_redials() {
        let mut d = Directory::new("f5", 10);
        // Heard: an announcement comes over a direct link, so "ff" knows where we listen.
        d.heard("ff", vec!["tcp/10.0.0.3:7448".into()], 0.0);
        // Cut: "ff", the greater id, re-dials; we wait (two dials at once leave pairs deaf).
        assert!(d.to_dial(&HashSet::new(), 1.0).is_empty());
        // Our process moved to a new address (a new session, "01"): "ff" knows it not; dial,
        // although "ff" is greater.
        d.for_session("01");
        assert_eq!(d.to_dial(&HashSet::new(), 2.0).len(), 1);
        d.dialed("ff");
        // Linked, even for less than a period (seen in `linked`, or an announcement heard):
        // from then on only "ff" re-dials.
        assert!(d.to_dial(&set(&["ff"]), 2.5).is_empty());
        assert!(d.to_dial(&HashSet::new(), 3.0).is_empty());
    }

    #[test]
    fn a_link_that_carries_no_announcement_for_long_is_deaf() {
        let mut d = Directory::new("f5", 10);
        d.heard("a1", vec!["tcp/10.0.0.1:7448".into()], 0.0);
        d.heard("b2", vec!["tcp/10.0.0.2:7448".into()], 0.0);
        let both = set(&["a1", "b2", "world"]);
        d.to_dial(&both, 0.5);
        // a1 keeps announcing; b2's announcements stop although the link stays.
        for k in 1..=7 {
            let t = 0.5 * k as f64;
            d.heard("a1", vec!["tcp/10.0.0.1:7448".into()], t);
            d.to_dial(&both, t);
            if t < 3.0 {
                assert_eq!(d.deaf(t, 3.0), None, "at {t}");
            }
        }
        assert_eq!(d.deaf(3.5, 3.0).as_deref(), Some("b2"));
        // A link just made is not judged yet, though its peer was last heard long ago; and a
        // peer that never announced (the world, an observer) is never judged.
        let mut d = Directory::new("f5", 10);
        d.heard("b2", vec!["tcp/10.0.0.2:7448".into()], 0.0);
        d.to_dial(&HashSet::new(), 50.0);
        d.to_dial(&set(&["b2", "world"]), 100.0);
        assert_eq!(d.deaf(102.0, 3.0), None);
        d.to_dial(&set(&["b2", "world"]), 103.0);
        assert_eq!(d.deaf(103.0, 3.0).as_deref(), Some("b2"));
    }

    #[test]
    fn a_reused_address_forgets_its_old_owner_and_the_directory_is_bounded() {
        let mut d = Directory::new("ffff", 3);
        d.heard("a0", vec!["tcp/10.0.0.5:7448".into()], 0.0);
        d.heard("b0", vec!["tcp/10.0.0.5:7448".into()], 1.0);
        assert_eq!(d.to_dial(&HashSet::new(), 2.0).into_iter().map(|x| x.0).collect::<Vec<_>>(), ["b0"]);
        for (i, z) in ["c1", "c2", "c3", "c4"].iter().enumerate() {
            d.heard(z, vec![format!("tcp/10.0.1.{i}:7448")], 10.0 + i as f64);
        }
        assert_eq!(d.len(), 3);
        // Forgotten after an hour unheard.
        assert!(d.to_dial(&HashSet::new(), 14.0 + FORGET_S).is_empty());
    }

    #[test]
    fn announcements_are_checked() {
        assert_eq!(Directory::parse(b"tcp/10.0.0.1:7448"), Some(vec!["tcp/10.0.0.1:7448".into()]));
        assert_eq!(Directory::parse(b""), None);
        assert_eq!(Directory::parse(b"udp/10.0.0.1:7448"), None);
        assert_eq!(Directory::parse(b"tcp/not an address"), None);
        assert_eq!(Directory::parse(&[0xff, 0xfe]), None);
        let many = ["tcp/10.0.0.1:7448"; MAX_LOCATORS + 1].join("\n");
        assert_eq!(Directory::parse(many.as_bytes()), None);
    }
}
