//! The live view: a read-only Zenoh observer of a team, feeding the [`Hub`] its page reads.
//!
//! The observer subscribes to the world's `frame` and `log` keys and watches the world's
//! liveliness token; the subscription belongs to the observer's session, not to any world, so
//! a world that is killed and resumed is simply heard again (the hub rewinds its history to
//! the new epoch's ticks).

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use mission::wire;
use mission::Mission;
use mission_net::tls::{Identity, Want};
use mission_net::{Keys, NetError, ZenohArgs};
use zenoh::sample::SampleKind;

use super::http;
use super::hub::Hub;

/// The observer: opens its session (again and again until it succeeds: the team's router or
/// world may not be up yet), subscribes, fetches the mission if `fetch` (`mission view
/// --team`), and holds the session until the hub closes. Returns early only on the user's
/// errors (a mission the world serves that this build refuses).
pub async fn observe(hub: Arc<Hub>, zenoh: ZenohArgs, fetch: bool) -> anyhow::Result<()> {
    let endpoints = zenoh.connect.join(", ");
    let session = loop {
        match zenoh.open().await {
            Ok(s) => break s,
            Err(NetError::Bad(b) | NetError::AddressInUse(b)) => return Err(b.into()),
            Err(e) => hub.set_session(false, Some(format!("connecting to {endpoints}: {e}"))),
        }
        if hub.is_closed() {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    hub.set_session(true, None);
    let keys = Keys::new(&hub.team);
    let h = hub.clone();
    let frames = session
        .declare_subscriber(keys.frame())
        .callback(move |s| {
            if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                return h.refuse("too-large");
            }
            h.frame_bytes(&s.payload().to_bytes())
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.frame()))?;
    let h = hub.clone();
    let log = session
        .declare_subscriber(keys.log())
        .callback(move |s| {
            if s.payload().len() > wire::MAX_MESSAGE_BYTES {
                return h.refuse("too-large");
            }
            h.log_bytes(&s.payload().to_bytes())
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys.log()))?;
    let h = hub.clone();
    let worlds = session
        .liveliness()
        .declare_subscriber(keys.alive_worlds())
        .history(true)
        .callback(move |s| h.world_token(s.key_expr().as_str(), s.kind() == SampleKind::Put))
        .await
        .map_err(|e| anyhow::anyhow!("watching {}: {e}", keys.alive_worlds()))?;
    if fetch {
        let mut said = false;
        while !hub.is_closed() {
            match mission_net::fetch_mission(&session, &keys, Duration::from_secs(5)).await {
                Ok(m) => {
                    eprintln!("view: team {} — mission fetched ({} robots)", hub.team, m.n());
                    hub.set_mission(m);
                    break;
                }
                Err(mission_net::FetchError::Mission(e)) => return Err(e.into()),
                Err(e) => {
                    if !said {
                        eprintln!("view: waiting for the world of team {} to serve the mission ({e})", hub.team);
                        said = true;
                    }
                    hub.set_session(true, Some(format!("waiting for the world to serve the mission ({e})")));
                }
            }
        }
    }
    while !hub.is_closed() {
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    drop((frames, log, worlds));
    let _ = session.close().await;
    Ok(())
}

/// The view of a `mission run --view` and its `--foxglove`: the servers, and the observer on
/// the run's runtime.
pub struct Live {
    hub: Arc<Hub>,
    served: Option<http::Served>,
    task: tokio::task::JoinHandle<()>,
}

impl Live {
    /// Serves the view of the run of `mission` at `view` and Foxglove's protocol at `foxglove`
    /// (none of either: no observer), observing through `endpoint` (the router's, or the
    /// world's in a mesh) with the `observer` identity of `certs` (the team's certificate
    /// directory) in secure mode. A bad address or missing observer certificates are refused
    /// here, before the run starts anything. Call inside the run's runtime.
    pub async fn for_run(
        view: Option<&str>,
        foxglove: Option<&str>,
        mission: &Mission,
        endpoint: &str,
        certs: Option<&Path>,
    ) -> anyhow::Result<Option<Live>> {
        if view.is_none() && foxglove.is_none() {
            return Ok(None);
        }
        let bound = view.map(|addr| http::bind(addr, "--view")).transpose()?;
        let mut zenoh = ZenohArgs {
            mode: Some(mission_net::Mode::Client),
            connect: vec![endpoint.to_string()],
            no_multicast_scouting: true,
            tls: certs.map(|c| c.join("observer")),
            ..Default::default()
        };
        zenoh.secure(Want::Exactly(Identity::Observer), Some(&mission.name))?;
        zenoh.to_config()?;
        let hub = Hub::new(&mission.name, Some(mission.clone()), format!("mission run of {}", mission.name));
        if let Some(addr) = foxglove {
            let f = super::foxglove::Foxglove::start(addr, "--foxglove").await?;
            eprintln!("foxglove: ws://{addr} (Foxglove's WebSocket protocol, port {})", f.port());
            hub.set_foxglove(f);
        }
        let served = match bound {
            Some(bound) => {
                let url = bound.url.clone();
                let served = http::serve(bound, http::Content::Live(hub.clone()))?;
                eprintln!("view: {url} (the live web view of this run)");
                Some(served)
            }
            None => None,
        };
        let h = hub.clone();
        let task = tokio::spawn(async move {
            if let Err(e) = observe(h.clone(), zenoh, false).await {
                eprintln!("warning: the web view's observer stopped: {e:#}");
                h.set_session(false, Some(format!("observer stopped: {e:#}")));
            }
        });
        Ok(Some(Live { hub, served, task }))
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        // Every stream says `end`; the observer's session closes with its task, which the
        // run's runtime would cancel anyway when the run returns.
        self.hub.close();
        if let Some(s) = self.served.as_mut() {
            s.stop();
        }
        self.task.abort();
    }
}
