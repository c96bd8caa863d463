//! `deformo-zping`: the raw Zenoh pub/sub round trip between two processes, for the benchmark
//! baseline (`mission bench`). `pong` echoes every sample of `<key>/ping` on `<key>/pong`;
//! `ping` sends position-sized messages (a wire `Pose`) and prints the round-trip percentiles.
//! Publishers use the same QoS as the runtime's control traffic.

use std::time::{Duration, Instant};

use clap::{Parser, Subcommand};
use mission::wire::{self, Body};
use mission_net::ZenohArgs;
use zenoh::qos::{CongestionControl, Priority};

/// The raw Zenoh round trip of `mission bench`: a pinger and an echoing ponger.
#[derive(Parser)]
#[command(
    name = "deformo-zping",
    version,
    about = "The raw Zenoh round trip `mission bench` measures deformo against: `ping` sends, `pong` echoes"
)]
struct Args {
    #[command(subcommand)]
    role: Role,
    /// Key prefix (give each run its own).
    #[arg(long, default_value = "deformo/zping")]
    key: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Subcommand)]
enum Role {
    /// Echo pings.
    Pong {
        /// Echo from Zenoh's callback, on Zenoh's own thread (the agent's shape since issue 24),
        /// instead of from a task that receives from the subscriber's queue.
        #[arg(long)]
        callback: bool,
    },
    /// Send pings and report round trips.
    Ping {
        /// Number of round trips measured.
        #[arg(long, default_value_t = 2000)]
        count: usize,
        /// Pause between round trips (ms), to sample at a control-like rate.
        #[arg(long, default_value_t = 1.0)]
        interval_ms: f64,
    },
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    // The baseline is the open transport: a team's access rules name its identities, not
    // this tool's keys.
    anyhow::ensure!(args.zenoh.tls.is_none(), "deformo-zping measures open mode only (no --tls)");
    let session = args.zenoh.open().await?;
    let ping_key = format!("{}/ping", args.key);
    let pong_key = format!("{}/pong", args.key);
    let publisher = |k: String| {
        session
            .declare_publisher(k)
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
    };
    match args.role {
        Role::Pong { callback: false } => {
            let pub_ = publisher(pong_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            let sub = session.declare_subscriber(ping_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            println!("ready");
            while let Ok(s) = sub.recv_async().await {
                let _ = pub_.put(s.payload().to_bytes().into_owned()).await;
            }
        }
        Role::Pong { callback: true } => {
            use zenoh::Wait;
            let pub_ = publisher(pong_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            let _sub = session
                .declare_subscriber(ping_key)
                .callback(move |s| {
                    let _ = pub_.put(s.payload().to_bytes().into_owned()).wait();
                })
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            println!("ready");
            let _ = tokio::signal::ctrl_c().await;
        }
        Role::Ping { count, interval_ms } => {
            let pub_ = publisher(ping_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            let sub = session.declare_subscriber(pong_key).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            let payload = wire::encode(
                "zping",
                &Body::Pose { id: 1, epoch: 1, tick: 0, pos: [1.0, 2.0, 0.0], vel: [0.0; 3], ahead: 0 },
            );
            // Warm up until the pong answers (discovery), up to 10 s.
            let deadline = Instant::now() + Duration::from_secs(10);
            loop {
                pub_.put(payload.clone()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
                if tokio::time::timeout(Duration::from_millis(100), sub.recv_async()).await.is_ok() {
                    break;
                }
                anyhow::ensure!(Instant::now() < deadline, "no pong within 10 s");
            }
            let mut rtts = Vec::with_capacity(count);
            while rtts.len() < count {
                let t = Instant::now();
                pub_.put(payload.clone()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
                if tokio::time::timeout(Duration::from_secs(1), sub.recv_async()).await.is_ok() {
                    rtts.push(t.elapsed().as_secs_f64() * 1e3);
                }
                tokio::time::sleep(Duration::from_secs_f64(interval_ms / 1000.0)).await;
            }
            rtts.sort_by(f64::total_cmp);
            let p = |q: f64| rtts[((q * rtts.len() as f64).ceil() as usize).clamp(1, rtts.len()) - 1];
            println!(
                "{{\"samples\":{},\"payload_bytes\":{},\"p50_ms\":{},\"p99_ms\":{}}}",
                rtts.len(),
                payload.len(),
                p(0.5),
                p(0.99)
            );
        }
    }
    let _ = session.close().await;
    Ok(())
}
