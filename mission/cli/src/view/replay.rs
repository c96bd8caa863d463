//! The replay: a records directory read back into what the page draws at each sample.
//!
//! `trajectory.csv` gives the true positions of each sample (N rows, robots in id order; the
//! k-th group is tick k), `metrics.csv` its errors and active target, `events.jsonl` the rest:
//! who was live (`live-set`), whom the watchdog stopped and let go, whether the live sub-team
//! was in tolerance, and the goals of retargets (target indices past the mission's own). A
//! long run is thinned to at most [`MAX_POINTS`] positions, every stride-th sample (and the
//! last), so the page stays light; the records are read once, a sample at a time, by
//! `sim_world::records::read`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mission::event::{Event, EventRecord, Source};
use mission::exit::BadInput;
use mission::{Mission, TargetSpec, Vec3};
use serde_json::{json, Value};
use sim_world::records::read::{self, MetricsReader, Positions, RecordsDir, RecordsError};
use sim_world::records::write;

use crate::export::records_error;

use super::{bodies_json, scene_json, target_json, timeline_entry};

/// The most positions a replay page carries (samples kept × robots): ~20 MB of JSON at most,
/// which a browser parses in well under a second; a 6-robot run keeps every sample up to
/// 6 000 of them (a minute at 100 Hz).
const MAX_POINTS: usize = 500_000;
/// The most samples a replay keeps, whatever the team's size: more than a slider can tell apart.
const MAX_SAMPLES: usize = 6000;

/// One kept sample.
pub struct Sample {
    /// Its index in the records: the world's tick.
    pub k: u64,
    pub t: f64,
    pub q: Vec<[f64; 3]>,
    /// Unicycles' headings (empty for holonomic robots).
    pub headings: Vec<f64>,
    /// γ, ‖e_0‖, e_θ, e_s, and the active target (none past the end of metrics.csv).
    pub metrics: Option<([f64; 4], u32)>,
    /// The smallest body-to-body gap since the previous kept sample (robots with bodies), so
    /// that thinning never hides a contact.
    pub min_gap: Option<f64>,
}

/// A records directory, read.
pub struct Records {
    pub dir: PathBuf,
    pub mission: Mission,
    pub frames: Vec<Sample>,
    /// Complete samples in trajectory.csv.
    pub samples: u64,
    pub events: Vec<EventRecord>,
    /// events.jsonl lines that did not parse (a torn last line, another version's kind).
    pub bad_events: usize,
}

/// Reads `dir`'s records; `mission_file` stands in for a missing `mission.toml`. The run may
/// still be going on: a torn last line, and a sample whose rows are not all written yet, are
/// where its records end for now.
pub fn load(dir: &Path, mission_file: Option<&Path>) -> anyhow::Result<Records> {
    let rd = RecordsDir::open(dir).map_err(records_error)?;
    let mission_path = mission_file.map(Path::to_path_buf).unwrap_or_else(|| rd.file(write::MISSION));
    let mission = read::read_mission(&mission_path).map_err(|e| match e {
        RecordsError::Missing(p) => BadInput(format!(
            "{}: no such file: a run's records directory holds its mission (for records without one, give \
             --mission FILE)",
            p.display()
        ))
        .into(),
        e => records_error(e),
    })?;
    let none_yet = || -> anyhow::Error {
        let path = rd.file(write::TRAJECTORY);
        BadInput(format!("{}: no complete sample recorded yet", path.display())).into()
    };
    let traj = match rd.trajectory(&mission) {
        Ok(t) => t,
        Err(RecordsError::Empty(_)) => return Err(none_yet()),
        Err(e) => return Err(records_error(e)),
    };
    let (mut frames, samples) = read_trajectory(traj, &mission)?;
    if frames.is_empty() {
        return Err(none_yet());
    }
    match rd.metrics() {
        Ok(m) => read_metrics(m, &rd.file(write::TRAJECTORY), &mut frames)?,
        // Its first rows may not be flushed yet: the frames go without metrics.
        Err(RecordsError::Empty(_)) => {}
        Err(e) => return Err(records_error(e)),
    }
    let ev = rd.events().map_err(records_error)?;
    let bad_events = ev.unparsed.len() + usize::from(ev.torn);
    let events = ev.lines.into_iter().map(|l| l.record).collect();
    Ok(Records { dir: dir.to_path_buf(), mission, frames, samples, events, bad_events })
}

/// Reads trajectory.csv's complete samples, every stride-th (and the last) kept; returns them
/// and how many there were.
fn read_trajectory(mut traj: Positions, m: &Mission) -> anyhow::Result<(Vec<Sample>, u64)> {
    let n = m.n();
    let size = std::fs::metadata(traj.table().path()).map(|md| md.len()).unwrap_or(0);
    let header_bytes = traj.table().bytes_read();
    let max_frames = (MAX_POINTS / n).clamp(2, MAX_SAMPLES) as u64;
    let mut stride: Option<u64> = None;
    let (mut kept, mut held): (Vec<Sample>, Option<Sample>) = (Vec::new(), None);
    let mut k = 0u64;
    let mut q = vec![Vec3::zeros(); n];
    loop {
        let t = match traj.next_sample(&mut q) {
            Ok(Some(t)) => t,
            // The end, or a sample the world is still writing.
            Ok(None) | Err(RecordsError::Unfinished { .. }) => break,
            Err(e) => return Err(records_error(e)),
        };
        // The stride, from the first sample's size: the file holds about size/bytes samples.
        let group_bytes = traj.table().bytes_read() - header_bytes;
        let s = *stride.get_or_insert_with(|| (size / group_bytes.max(1)).div_ceil(max_frames).max(1));
        if kept.len() as u64 >= 2 * max_frames {
            // The first sample was longer than most: thin what is kept, double the stride.
            kept = kept.into_iter().step_by(2).collect();
            stride = Some(2 * s);
        }
        let s = stride.unwrap_or(s);
        let done = Sample {
            k,
            t,
            q: q.iter().map(|p| [p.x, p.y, p.z]).collect(),
            headings: traj.headings().to_vec(),
            metrics: None,
            min_gap: None,
        };
        if k.is_multiple_of(s) {
            kept.push(done);
            held = None;
        } else {
            held = Some(done);
        }
        k += 1;
    }
    kept.extend(held);
    Ok((kept, k))
}

/// Gives each kept sample its row of metrics.csv (the same index; the same t, or the records
/// are not one run's), and the smallest gap of the rows since the previous kept sample.
fn read_metrics(mut metrics: MetricsReader, traj: &Path, frames: &mut [Sample]) -> anyhow::Result<()> {
    let mut next = frames.iter_mut().peekable();
    let mut k = 0u64;
    let mut gap: Option<f64> = None;
    while let Some(f) = next.peek_mut() {
        let Some(row) = metrics.next_row().map_err(records_error)? else { break };
        gap = row.min_gap.map(|g| gap.map_or(g, |m| m.min(g)));
        if k == f.k {
            let t = row.t;
            if (t - f.t).abs() > 1e-9 * t.abs().max(1.0) {
                return Err(BadInput(format!(
                    "{} line {}: t = {t}, but sample {k} of {} has t = {} (records of two runs?)",
                    metrics.table().path().display(),
                    metrics.table().line(),
                    traj.display(),
                    f.t
                ))
                .into());
            }
            f.metrics = Some(([row.gamma, row.e0, row.e_theta, row.e_s], row.target as u32));
            f.min_gap = gap.take();
            next.next();
        }
        k += 1;
    }
    Ok(())
}

/// What the world said at a simulated time that changes what a frame shows.
enum Change {
    Live(Vec<u32>),
    Stopped(u32, bool),
    Inside(bool),
    /// Bodies `a < b` began (true) or stopped (false) touching.
    Touch([u32; 2], bool),
}

/// Places every event at a simulated time: its own, or — for `mission run`'s lines, stamped
/// only with the wall clock — the simulated time of the nearest earlier world event plus the
/// wall-clock time since it (free-running, simulated time runs with the wall clock).
fn place(events: &[EventRecord], t_end: f64) -> Vec<(f64, bool)> {
    let mut calib: Vec<(u64, f64)> =
        events.iter().filter(|e| e.source == Source::World).filter_map(|e| Some((e.unix_ms, e.t?))).collect();
    calib.sort_by_key(|c| c.0);
    events
        .iter()
        .map(|e| match e.t {
            Some(t) => (t, false),
            None => {
                let i = calib.partition_point(|c| c.0 <= e.unix_ms);
                let t = match calib.get(i.saturating_sub(1)) {
                    Some(&(u, t)) => t + (e.unix_ms as f64 - u as f64) / 1000.0,
                    None => 0.0,
                };
                (t.clamp(0.0, t_end.max(0.0)), true)
            }
        })
        .collect()
}

/// The page's opening state for a replay: the scene, the kept samples (each naming its target
/// and its membership), the targets' ghosts, the memberships, the timeline.
pub fn boot(r: &Records) -> Value {
    let m = &r.mission;
    let formation = m.formation();
    let n = m.n() as u32;
    let t_end = r.frames.last().map_or(0.0, |f| f.t);
    let placed = place(&r.events, t_end);

    // The targets by index: the mission's, then those retargets made.
    let mut targets: BTreeMap<usize, TargetSpec> = m.targets.iter().copied().enumerate().collect();
    let mut changes: Vec<(f64, Change)> = Vec::new();
    let mut timeline = Vec::new();
    for (e, &(t, est)) in r.events.iter().zip(&placed) {
        match &e.event {
            Event::Retarget { target, goal, .. } if goal.check().is_ok() => {
                targets.insert(*target, goal.spec());
            }
            Event::LiveSet { live } => changes.push((t, Change::Live(live.clone()))),
            Event::WatchdogStop { .. } if e.source == Source::World => {
                changes.extend(e.id.map(|i| (t, Change::Stopped(i, true))))
            }
            Event::WatchdogResume {} if e.source == Source::World => {
                changes.extend(e.id.map(|i| (t, Change::Stopped(i, false))))
            }
            Event::FormationIn { .. } => changes.push((t, Change::Inside(true))),
            Event::FormationOut { .. } => changes.push((t, Change::Inside(false))),
            Event::Contact { a, b, .. } => changes.push((t, Change::Touch([*a, *b], true))),
            Event::Parted { a, b, .. } => changes.push((t, Change::Touch([*a, *b], false))),
            _ => {}
        }
        timeline.extend(timeline_entry(e, t, est));
    }
    changes.sort_by(|a, b| a.0.total_cmp(&b.0));
    let target_list: Vec<Value> = match targets.keys().next_back() {
        Some(&last) => {
            (0..=last).map(|i| targets.get(&i).map_or(Value::Null, |s| target_json(&formation, s))).collect()
        }
        None => Vec::new(),
    };

    // Who was live and stopped at each kept sample: the changes up to its time, applied in
    // order; each distinct state once, the frames naming theirs.
    let mut live: Vec<u32> = (0..n).collect();
    let mut stopped: Vec<u32> = Vec::new();
    let mut inside = false;
    let mut touching: Vec<[u32; 2]> = Vec::new();
    let mut states: Vec<Value> = Vec::new();
    // (live, stopped, inside, touching)
    type State = (Vec<u32>, Vec<u32>, bool, Vec<[u32; 2]>);
    let mut last_state: Option<State> = None;
    let mut pending = changes.into_iter().peekable();
    let mut frames = Vec::with_capacity(r.frames.len());
    for f in &r.frames {
        while let Some((_, c)) = pending.next_if(|(t, _)| *t <= f.t + 1e-9) {
            match c {
                Change::Live(l) => live = l,
                Change::Stopped(i, true) if !stopped.contains(&i) => {
                    stopped.push(i);
                    stopped.sort_unstable();
                }
                Change::Stopped(i, false) => stopped.retain(|&s| s != i),
                Change::Stopped(..) => {}
                Change::Inside(b) => inside = b,
                Change::Touch(pair, true) if !touching.contains(&pair) => {
                    touching.push(pair);
                    touching.sort_unstable();
                }
                Change::Touch(pair, false) => touching.retain(|&p| p != pair),
                Change::Touch(..) => {}
            }
        }
        let state = (live.clone(), stopped.clone(), inside, touching.clone());
        if last_state.as_ref() != Some(&state) {
            states.push(json!({"live": state.0, "stopped": state.1, "inside": state.2, "touching": state.3}));
            last_state = Some(state);
        }
        let (metrics, target) = match f.metrics {
            Some((mm, tg)) => (json!(mm), json!(tg)),
            None => (Value::Null, Value::Null),
        };
        frames.push(json!({
            "tick": f.k, "t": f.t, "positions": f.q, "metrics": metrics, "target": target, "m": states.len() - 1,
            "bodies": bodies_json(m, &f.q, &f.headings), "min_gap": f.min_gap,
        }));
    }
    let note =
        (r.bad_events > 0).then(|| format!("{} lines of events.jsonl did not parse and are left out", r.bad_events));
    json!({
        "mode": "replay",
        "scene": scene_json(m, &formation, &r.dir.display().to_string()),
        "frames": frames,
        "targets": target_list,
        "memberships": states,
        "events": timeline,
        "samples": r.samples,
        "status": {"note": note},
    })
}

/// The target of index `i` of a replay, for tests.
#[cfg(test)]
fn target_of(boot: &Value, i: usize) -> Option<mission::law::Target> {
    let t = &boot["targets"][i];
    let v = |x: &Value| Some(mission::law::Vec3::new(x[0].as_f64()?, x[1].as_f64()?, x[2].as_f64()?));
    let (theta, scale) = (t["theta_deg"].as_f64()?.to_radians(), t["scale"].as_f64()?);
    Some(mission::law::Target::new(v(&t["centroid"])?, theta, v(&t["axis"])?, scale))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mission::wire::WireTarget;
    use sim_world::records::write::METRICS_HEADER;

    fn dir(name: &str) -> PathBuf {
        dir_of(name, "hexagon.toml")
    }

    fn dir_of(name: &str, mission: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deformo-view-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions").join(mission);
        std::fs::copy(src, d.join("mission.toml")).unwrap();
        d
    }

    /// Robots with bodies: each kept sample shows the smallest gap since the previous one
    /// (a contact between two kept samples is not thinned away) and the pairs in contact, from
    /// the world's `contact` and `parted` events.
    #[test]
    fn a_replay_shows_the_smallest_gap_and_the_pairs_in_contact() {
        let d = dir_of("bodies", "hexagon-lineup.toml");
        let samples = 20_000u64;
        let mut traj = String::from("t,robot,x,y\n");
        let mut met = format!("{METRICS_HEADER},min_gap\n");
        // One tick of contact, at a tick no stride of a thinned replay keeps.
        let gap = |k: u64| if k == 12_347 { -0.004 } else { 0.1 + k as f64 * 1e-6 };
        for k in 0..samples {
            let t = k as f64 * 0.01;
            for i in 0..6 {
                traj.push_str(&format!("{t},{i},{},{k}\n", 2 * i));
            }
            met.push_str(&format!("{t},1,2,3,4,0,{}\n", gap(k)));
        }
        std::fs::write(d.join("trajectory.csv"), traj).unwrap();
        std::fs::write(d.join("metrics.csv"), met).unwrap();
        let events = [
            ev(Some(123.47), 1, Source::World, None, Event::Contact { a: 2, b: 4, depth: 0.004 }),
            ev(Some(150.0), 2, Source::World, None, Event::Parted { a: 2, b: 4, depth: 0.004 }),
        ];
        let text: String = events.iter().map(EventRecord::to_line).collect();
        std::fs::write(d.join("events.jsonl"), text).unwrap();
        let b = boot(&load(&d, None).unwrap());
        let frames = b["frames"].as_array().unwrap();
        assert!(frames.len() < 7000 && !frames.iter().any(|f| f["tick"] == 12_347), "thinned: {}", frames.len());
        let touching = |f: &Value| b["memberships"][f["m"].as_u64().unwrap() as usize]["touching"].clone();
        let first_after = frames.iter().find(|f| f["tick"].as_u64().unwrap() > 12_347).unwrap();
        assert_eq!(first_after["min_gap"], json!(-0.004), "{first_after}");
        assert_eq!(touching(first_after), json!([[2, 4]]));
        assert!(frames.iter().filter(|f| f["min_gap"].as_f64().unwrap() < 0.0).count() == 1);
        let later = frames.iter().find(|f| f["t"].as_f64().unwrap() > 150.0).unwrap();
        assert_eq!(touching(later), json!([]));
        assert_eq!(touching(&frames[0]), json!([]));
        assert_eq!(frames[0]["bodies"], Value::Null, "holonomic bodies are around the positions");
        assert_eq!(b["scene"]["safety"]["radius"], json!(0.2));
    }

    /// Writes `samples` samples of 6 robots (robot i at (i, k)) and a row being written, and
    /// `events` and a torn line.
    fn write(d: &Path, samples: u64, events: &[EventRecord]) {
        let mut traj = String::from("t,robot,x,y\n");
        let mut met = format!("{METRICS_HEADER}\n");
        for k in 0..samples {
            let t = k as f64 * 0.01;
            for i in 0..6 {
                traj.push_str(&format!("{t},{i},{i},{k}\n"));
            }
            met.push_str(&format!("{t},1,2,3,4,{}\n", if k < 50 { 0 } else { 1 }));
        }
        traj.push_str("0.5,0,1"); // a row being written
        std::fs::write(d.join("trajectory.csv"), traj).unwrap();
        std::fs::write(d.join("metrics.csv"), met).unwrap();
        let ev: String = events.iter().map(EventRecord::to_line).collect();
        std::fs::write(d.join("events.jsonl"), ev + "{\"torn").unwrap();
    }

    fn ev(t: Option<f64>, unix_ms: u64, source: Source, id: Option<u32>, event: Event) -> EventRecord {
        EventRecord { t, unix_ms, source, id, event }
    }

    #[test]
    fn a_replay_shows_each_samples_positions_membership_watchdog_and_retargeted_ghost() {
        let d = dir("replay");
        let goal =
            WireTarget { centroid: [-1.0, 5.0, 0.0], theta: 0.0, axis: [0.0, 0.0, 1.0], scale: 2.0, hold_s: 0.0 };
        let events = vec![
            ev(Some(0.0), 1_000, Source::World, None, Event::WorldStart { lockstep: false }),
            // mission run's line: 200 ms of wall clock after the world's start.
            ev(None, 1_200, Source::MissionRun, Some(2), Event::Fault { action: mission::FaultKind::Kill, at_s: 0.2 }),
            ev(Some(0.25), 1_250, Source::World, Some(2), Event::WatchdogStop { command_age_s: 0.1 }),
            ev(Some(0.3), 1_300, Source::World, None, Event::LiveSet { live: vec![0, 1, 3, 4, 5] }),
            ev(
                Some(0.5),
                1_500,
                Source::World,
                None,
                Event::Retarget { target: 1, tick: 50, by: mission::event::RetargetBy::Operator, nonce: 3, goal },
            ),
        ];
        write(&d, 80, &events);
        let r = load(&d, None).unwrap();
        assert_eq!((r.samples, r.frames.len(), r.bad_events), (80, 80, 1));
        let b = boot(&r);
        let f = &b["frames"][40];
        assert_eq!(f["tick"], 40);
        assert_eq!(f["positions"][3], json!([3.0, 40.0, 0.0]));
        let m = &b["memberships"][f["m"].as_u64().unwrap() as usize];
        assert_eq!(m["live"], json!([0, 1, 3, 4, 5]));
        assert_eq!(m["stopped"], json!([2]));
        let early = &b["memberships"][b["frames"][10]["m"].as_u64().unwrap() as usize];
        assert_eq!(early["live"], json!([0, 1, 2, 3, 4, 5]));
        assert_eq!(b["frames"][60]["target"], 1);
        let t1 = target_of(&b, 1).unwrap();
        assert_eq!(t1.centroid, mission::law::Vec3::new(-1.0, 5.0, 0.0));
        let fault = b["events"].as_array().unwrap().iter().find(|e| e["kind"] == "fault").unwrap();
        assert!((fault["t"].as_f64().unwrap() - 0.2).abs() < 1e-9 && fault["est"] == true, "{fault}");
    }

    /// Issue 33: a recorder's robot that never published is NaN in trajectory.csv; the replay
    /// page gets no position for it (null: the page draws it nowhere), the others as written.
    #[test]
    fn a_robot_with_no_pose_has_no_position_on_the_page() {
        let d = dir("no-pose");
        write(&d, 20, &[]);
        let traj = std::fs::read_to_string(d.join("trajectory.csv")).unwrap();
        let traj: String = traj
            .lines()
            .map(|l| match l.split(',').collect::<Vec<_>>()[..] {
                [t, "5", _, _] => format!("{t},5,NaN,NaN\n"),
                _ => format!("{l}\n"),
            })
            .collect();
        std::fs::write(d.join("trajectory.csv"), traj.trim_end_matches('\n')).unwrap();
        let r = load(&d, None).unwrap();
        let b = boot(&r);
        let f = &b["frames"][10];
        assert_eq!(f["positions"][5], json!([null, null, null]), "{f}");
        assert_eq!(f["positions"][4], json!([4.0, 10.0, 0.0]));
    }

    #[test]
    fn a_long_run_is_thinned_to_every_strideth_sample_and_the_last() {
        let d = dir("thin");
        write(&d, 20_000, &[]);
        let r = load(&d, None).unwrap();
        assert_eq!(r.samples, 20_000);
        assert!(r.frames.len() <= MAX_SAMPLES + 1 && r.frames.len() > 1000, "{}", r.frames.len());
        assert_eq!(r.frames.last().unwrap().k, 19_999);
        let stride = r.frames[1].k;
        assert!(r.frames.iter().rev().skip(1).all(|f| f.k % stride == 0));
        assert!(r.frames.iter().all(|f| f.metrics.is_some()));
    }

    #[test]
    fn missing_and_broken_records_are_named() {
        let d = dir("missing");
        let e = load(&d, None).err().unwrap();
        assert!(e.to_string().contains("trajectory.csv: no such file"), "{e}");
        assert_eq!(mission::exit::status_of(e.as_ref()), 2);
        std::fs::remove_file(d.join("mission.toml")).unwrap();
        let e = load(&d, None).err().unwrap();
        assert!(
            e.to_string().contains("mission.toml: no such file") && e.to_string().contains("--mission FILE"),
            "{e}"
        );
        let d = dir("broken");
        write(&d, 3, &[]);
        let text = std::fs::read_to_string(d.join("trajectory.csv")).unwrap().replace("0.01,2,2,1", "0.01,3,2,1");
        std::fs::write(d.join("trajectory.csv"), text).unwrap();
        let e = load(&d, None).err().unwrap();
        assert!(e.to_string().contains("trajectory.csv line 10: robot 3 where robot 2 was due"), "{e}");
        assert_eq!(mission::exit::status_of(e.as_ref()), 2);
    }
}
