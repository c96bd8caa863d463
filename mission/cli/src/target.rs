//! `mission target`: tell a running team "go there now".
//!
//! The operator's side of live retargeting. The target is checked as a mission file's
//! `[[target]]` is (exit 2 naming the option), the team's mission is fetched from its world
//! (which also says the team is there: exit 1 if no world answers), and the request goes to the
//! world on `target`, repeated until the world answers on `target/now` with the tick from which
//! the new target is active — the world decides it, and carries the target in every robot's
//! sensing of that tick and after, so that the world and every agent switch at that one tick.
//! A ROS 2 team's agents hear no sensing: the world announces the switch to them ahead of its
//! tick on the Unix clock's grid (`mission::switch`), and answers when it takes it.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context;
use mission::exit::BadInput;
use mission::keys::Keys;
use mission::wire::{self, Body, WireTarget};
use mission::{Dim, TargetSpec};
use mission_net::tls::{Identity, Want};
use mission_net::ZenohArgs;
use mission_process::args::seconds_arg;

#[derive(clap::Args)]
pub struct TargetArgs {
    /// The team (its mission's `name`).
    #[arg(long)]
    pub team: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
    /// The new centroid q_0d, X,Y (2D) or X,Y,Z (3D).
    #[arg(long, value_parser = coords, allow_hyphen_values = true, value_name = "X,Y[,Z]")]
    pub centroid: Coords,
    /// The new rotation θ_d in degrees (about --axis in 3D).
    #[arg(long = "rotation-deg", default_value_t = 0.0, allow_hyphen_values = true, value_name = "DEG")]
    pub rotation_deg: f64,
    /// The rotation axis of a 3D team, X,Y,Z (default z).
    #[arg(long, value_parser = coords, allow_hyphen_values = true, value_name = "X,Y,Z")]
    pub axis: Option<Coords>,
    /// The new size s_d (> 0).
    #[arg(long, default_value_t = 1.0, allow_hyphen_values = true)]
    pub scale: f64,
    /// Seconds the team must hold the target before it counts as reached.
    #[arg(long = "hold-s", default_value_t = 0.0, allow_hyphen_values = true, value_name = "S")]
    pub hold_s: f64,
    /// Give up (exit 1) when the team has not confirmed within this many seconds.
    #[arg(long = "timeout-s", default_value_t = 5.0, value_parser = seconds_arg, value_name = "S")]
    pub timeout_s: f64,
}

/// A list of coordinates, `1.5,-2,0`.
#[derive(Clone, Debug)]
pub struct Coords(pub Vec<f64>);

fn coords(s: &str) -> Result<Coords, String> {
    s.split(',')
        .map(|x| x.trim().parse::<f64>().map_err(|_| format!("{x:?} is not a number (give X,Y or X,Y,Z)")))
        .collect::<Result<Vec<f64>, String>>()
        .map(Coords)
}

/// How often the request is repeated until the world answers: a Zenoh subscription takes a
/// moment to reach the world, and a request put before it did is lost.
const RESEND: Duration = Duration::from_millis(500);

/// The target the arguments describe, checked for a team of dimension `dim` as a file's
/// `[[target]]` is; an error names the option (`--centroid`, `--hold-s`, …) whose key is wrong.
pub fn target_of(a: &TargetArgs, dim: Dim) -> anyhow::Result<TargetSpec> {
    let what = format!("mission target --team {}", a.team);
    let axis = a.axis.as_ref().map(|c| c.0.as_slice());
    let spec = TargetSpec::from_keys(&what, dim, &a.centroid.0, a.rotation_deg, axis, a.scale, a.hold_s);
    Ok(spec.map_err(|mut e| {
        e.field = format!("--{}", e.field.replace('_', "-"));
        e
    })?)
}

pub fn main(mut args: TargetArgs) -> anyhow::Result<ExitCode> {
    // What can be checked without the team, first: a typo is exit 2 even with no team running.
    let dim = match args.centroid.0.len() {
        2 => Dim::D2,
        3 => Dim::D3,
        n => return Err(BadInput(format!("--centroid: must have 2 or 3 coordinates, got {n}")).into()),
    };
    let spec = target_of(&args, dim)?;
    let team = args.team.clone();
    mission::spec::validate_team_name(&team).map_err(|e| BadInput(format!("--team: {e}")))?;
    args.zenoh.secure(Want::Exactly(Identity::Operator), Some(&team))?;
    let timeout = Duration::from_secs_f64(args.timeout_s);
    // Zenoh needs a multi-threaded tokio runtime; one worker is plenty for one request.
    let rt =
        tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().context("tokio runtime")?;
    rt.block_on(async move {
        let session = args.zenoh.open().await?;
        let keys = Keys::new(&team);
        let deadline = Instant::now() + timeout;
        let mission = match mission_net::fetch_mission(&session, &keys, timeout).await {
            Ok(m) => m,
            Err(e @ mission_net::FetchError::Mission(_)) => return Err(anyhow::Error::from(e)),
            Err(e) => anyhow::bail!("team {team} does not answer: {e}"),
        };
        if mission.dim != dim {
            return Err(BadInput(format!(
                "--centroid: {} coordinates, but team {team}'s mission is {}D",
                args.centroid.0.len(),
                mission.dim.n()
            ))
            .into());
        }
        let z = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
        let answers = session.declare_subscriber(keys.target_now()).await.map_err(z)?;
        let nonce = nonce();
        let goal = WireTarget::from(&spec);
        let request = wire::encode(&team, &Body::Retarget { nonce, goal });
        let mut next_put = Instant::now();
        loop {
            let now = Instant::now();
            if now >= deadline {
                anyhow::bail!(
                    "team {team}'s world did not confirm the retarget within {:.1} s (is the run over? may this \
                     identity put on {}?)",
                    timeout.as_secs_f64(),
                    keys.target()
                );
            }
            if now >= next_put {
                session.put(keys.target(), request.clone()).await.map_err(z)?;
                next_put = now + RESEND;
            }
            let wait = next_put.min(deadline).saturating_duration_since(Instant::now());
            let Ok(Ok(sample)) = tokio::time::timeout(wait, answers.recv_async()).await else { continue };
            let bytes = sample.payload().to_bytes();
            match wire::decode_for_key(&bytes, &team, mission.n(), None) {
                Ok(Body::Retargeted { nonce: n, index, tick, t, .. }) if n == nonce => {
                    println!("team {team}: target {index} active from tick {tick} (t = {t:.3} s)");
                    let _ = session.close().await;
                    return Ok(ExitCode::SUCCESS);
                }
                _ => {} // another operator's, or not an answer
            }
        }
    })
}

/// A request id unlikely to repeat: the clock's nanoseconds and the process id.
fn nonce() -> u64 {
    let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    (ns ^ ((std::process::id() as u64) << 40)) | 1
}
