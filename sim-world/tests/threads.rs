//! The in-process team stepped on one thread and on two writes the same records, byte for byte
//! (issue 35: `mission simulate --threads`): in lockstep, free-running over lossy and delaying
//! links, and under every kind of fault — kills, hangs, a restart, a world crash.

use std::path::{Path, PathBuf};

use mission::Mission;
use sim_world::SimOptions;

/// Enough robots that two threads share them (`par::MIN_PER_THREAD` each).
const N: usize = 160;

fn ring(world: &str, faults: &str) -> Mission {
    let pts = |r: f64, ph: f64| {
        (0..N)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / N as f64 + ph;
                format!("[{:.6}, {:.6}]", r * a.cos(), r * a.sin())
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let text = format!(
        "name = \"ring\"\n[shape]\npoints = [{}]\n[start]\npoints = [{}]\n[[target]]\ncentroid = [3.0, 1.0]\n\
         rotation_deg = 40.0\nscale = 1.2\n[control]\nlaw = \"decoupled\"\nalpha_g = 2.0\nrate_hz = 100.0\n\
         [world]\nduration_s = 0.6\nsensing_noise = 0.001\n{world}\n{faults}",
        pts(1.0, 0.0),
        pts(1.6, 0.3)
    );
    Mission::parse("ring.toml", &text).unwrap()
}

struct Dir(PathBuf);
impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn simulate(m: &Mission, dir: &Path, threads: usize, free_running: bool) {
    let opts = SimOptions { threads, free_running, ..Default::default() };
    sim_world::simulate_as(m, Some(dir), &opts, &|| 0.0).unwrap();
}

#[test]
fn one_thread_and_two_write_the_same_records() {
    let fault = |at: f64, action: &str, robot: Option<u32>| {
        let robot = robot.map(|r| format!("robot = {r}\n")).unwrap_or_default();
        format!("[[fault]]\nat_s = {at}\naction = \"{action}\"\n{robot}\n")
    };
    let faults = [
        fault(0.1, "kill", Some(5)),
        fault(0.15, "stop", Some(70)),
        fault(0.25, "kill-world", None),
        fault(0.3, "resume-world", None),
        fault(0.35, "cont", Some(70)),
        fault(0.4, "restart", Some(5)),
    ]
    .concat();
    let cases = [
        ("lockstep", ring("", ""), false),
        ("lossy links", ring("delay_ms = 20.0\njitter_ms = 5.0\ndropout = 0.2", ""), false),
        ("free-running", ring("gain_spread = 0.2", ""), true),
        ("faults", ring("", &faults), false),
    ];
    for (name, m, free_running) in cases {
        let base =
            std::env::temp_dir().join(format!("sim-world-threads-{}-{}", name.replace(' ', "-"), std::process::id()));
        let _guard = Dir(base.clone());
        let (one, two) = (base.join("1"), base.join("2"));
        simulate(&m, &one, 1, free_running);
        simulate(&m, &two, 2, free_running);
        for f in ["trajectory.csv", "metrics.csv", "events.jsonl", "summary.json"] {
            let (a, b) = (std::fs::read(one.join(f)).unwrap(), std::fs::read(two.join(f)).unwrap());
            assert!(a.len() > 100, "{name}: {f} is nearly empty");
            assert!(a == b, "{name}: {f} differs between one thread and two");
        }
    }
}

#[test]
fn every_kth_ticks_positions_are_written_and_every_ticks_metrics() {
    let m = ring("", "");
    let base = std::env::temp_dir().join(format!("sim-world-every-{}", std::process::id()));
    let _guard = Dir(base.clone());
    let (all, thin) = (base.join("all"), base.join("thin"));
    simulate(&m, &all, 1, false);
    let opts = SimOptions { every: 7, ..Default::default() };
    sim_world::simulate_as(&m, Some(&thin), &opts, &|| 0.0).unwrap();
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    assert_eq!(read(&all, "metrics.csv"), read(&thin, "metrics.csv"), "the metrics keep every tick");
    // The thinned positions are the full run's rows of ticks 0, 7, 14, … and of the last tick.
    let steps = m.steps();
    let ticks: Vec<u64> = (0..=steps).filter(|k| k % 7 == 0 || *k == steps).collect();
    let full: Vec<String> = read(&all, "trajectory.csv").lines().map(String::from).collect();
    let kept: Vec<String> = std::iter::once(full[0].clone())
        .chain(ticks.iter().flat_map(|&k| full[1 + k as usize * N..1 + (k as usize + 1) * N].to_vec()))
        .collect();
    assert_eq!(read(&thin, "trajectory.csv").lines().collect::<Vec<_>>(), kept);
    assert!(ticks.len() < steps as usize / 2 && *ticks.last().unwrap() == steps);
}

/// The rows formatted on the records' own thread (`simulate_as`) and on the stepping thread
/// (`simulate_profiled`, which measures them there) are the same bytes, and the profile adds up.
#[test]
fn records_written_on_their_own_thread_are_the_same_bytes() {
    fn clock() -> f64 {
        static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
        START.get_or_init(std::time::Instant::now).elapsed().as_secs_f64()
    }
    let mut ideal = ring("", "");
    ideal.world.sensing_noise = 0.0;
    for (name, m) in [("nodes", ring("", "")), ("closed", ideal)] {
        let base = std::env::temp_dir().join(format!("sim-world-writer-{name}-{}", std::process::id()));
        let _guard = Dir(base.clone());
        let (bg, inline) = (base.join("background"), base.join("inline"));
        simulate(&m, &bg, 2, false);
        let opts = SimOptions { threads: 2, ..Default::default() };
        let (_, b) = sim_world::simulate_profiled(&m, Some(&inline), &opts, clock).unwrap();
        for f in ["trajectory.csv", "metrics.csv"] {
            let (a, c) = (std::fs::read(bg.join(f)).unwrap(), std::fs::read(inline.join(f)).unwrap());
            assert!(a.len() > 100 && a == c, "{name}: {f} differs with the rows written inline");
        }
        assert!(b.total_s > 0.0 && b.records_s > 0.0, "{name}: {b:?}");
        assert!(
            b.agents_s + b.world_s + b.records_s <= b.total_s * 1.0001,
            "{name}: the parts exceed the whole: {b:?}"
        );
        assert_eq!(b.agents_s > 0.0, name == "nodes", "{name}: only the nodes have agents: {b:?}");
    }
}
