//! Fault schedules for `mission run` (`--fault kill:2@5s`, or `[[fault]]` in the mission file)
//! and the per-fault report computed from `events.jsonl`: when the first survivor noticed, and
//! when the live sub-team was back in formation.

use std::path::Path;

use serde::Serialize;

/// What a fault does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// SIGKILL agent i.
    Kill(u32),
    /// Start agent i again (same id).
    Restart(u32),
    /// SIGSTOP agent i (it hangs).
    Stop(u32),
    /// SIGCONT agent i.
    Cont(u32),
    /// SIGKILL the world.
    KillWorld,
    /// Start the world again with `--resume`.
    ResumeWorld,
}

impl Action {
    pub fn name(&self) -> &'static str {
        match self {
            Action::Kill(_) => "kill",
            Action::Restart(_) => "restart",
            Action::Stop(_) => "stop",
            Action::Cont(_) => "cont",
            Action::KillWorld => "kill-world",
            Action::ResumeWorld => "resume-world",
        }
    }

    pub fn robot(&self) -> Option<u32> {
        match *self {
            Action::Kill(i) | Action::Restart(i) | Action::Stop(i) | Action::Cont(i) => Some(i),
            _ => None,
        }
    }
}

/// A fault at `at_s` seconds after the world started stepping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fault {
    pub at_s: f64,
    pub action: Action,
}

/// Parses `kill:2@5s`, `restart:2@12s`, `stop:4@3s`, `cont:4@7s`, `kill-world@9s`,
/// `resume-world@11s` (the `s` is optional).
pub fn parse(spec: &str) -> Result<Fault, String> {
    let (what, at) = spec.split_once('@').ok_or_else(|| format!("fault {spec:?}: expected ACTION[:ROBOT]@SECONDS"))?;
    let at_s: f64 = at
        .trim_end_matches('s')
        .parse()
        .ok()
        .filter(|x: &f64| x.is_finite() && *x >= 0.0)
        .ok_or_else(|| format!("fault {spec:?}: {at:?} is not a time in seconds ≥ 0"))?;
    let (name, robot) = match what.split_once(':') {
        Some((n, r)) => (n, Some(r.parse::<u32>().map_err(|_| format!("fault {spec:?}: {r:?} is not a robot id"))?)),
        None => (what, None),
    };
    from_parts(name, robot, at_s).map_err(|e| format!("fault {spec:?}: {e}"))
}

/// Builds a fault from its action name, robot and time (shared by `--fault` and `[[fault]]`).
pub fn from_parts(name: &str, robot: Option<u32>, at_s: f64) -> Result<Fault, String> {
    let need = |r: Option<u32>| r.ok_or_else(|| format!("action {name:?} needs a robot id"));
    let action = match name {
        "kill" => Action::Kill(need(robot)?),
        "restart" => Action::Restart(need(robot)?),
        "stop" => Action::Stop(need(robot)?),
        "cont" => Action::Cont(need(robot)?),
        "kill-world" | "resume-world" if robot.is_some() => return Err(format!("action {name:?} takes no robot id")),
        "kill-world" => Action::KillWorld,
        "resume-world" => Action::ResumeWorld,
        other => {
            return Err(format!(
                "unknown action {other:?}; expected kill, restart, stop, cont, kill-world or resume-world"
            ))
        }
    };
    Ok(Fault { at_s, action })
}

/// Checks robot ids against the mission and that the schedule makes sense in time order.
pub fn validate(faults: &[Fault], n: usize) -> Result<(), String> {
    let mut world_dead = false;
    for f in faults {
        if let Some(i) = f.action.robot() {
            if i as usize >= n {
                return Err(format!(
                    "fault {}:{i}@{}s: robot {i} is outside the mission's 0..{}",
                    f.action.name(),
                    f.at_s,
                    n - 1
                ));
            }
        }
        match f.action {
            Action::KillWorld if world_dead => {
                return Err(format!("kill-world@{}s: the world is already down", f.at_s))
            }
            Action::ResumeWorld if !world_dead => {
                return Err(format!("resume-world@{}s: the world is not down", f.at_s))
            }
            Action::KillWorld => world_dead = true,
            Action::ResumeWorld => world_dead = false,
            _ => {}
        }
    }
    Ok(())
}

/// One fault's outcome in `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct FaultReport {
    /// The action's name (`kill`, `restart`, …).
    pub action: &'static str,
    pub robot: Option<u32>,
    pub at_s: f64,
    pub unix_ms: u64,
    /// Seconds until the first survivor noticed (membership change, or world down/up).
    pub detection_s: Option<f64>,
    /// The agent that noticed first.
    pub detected_by: Option<u32>,
    /// Seconds until the world's watchdog stopped the robot (kill, stop).
    pub watchdog_stop_s: Option<f64>,
    /// Seconds until the live sub-team was back within tolerance of its target.
    pub reformation_s: Option<f64>,
}

/// A fault as it happened: when (ms since the Unix epoch).
#[derive(Clone, Copy, Debug)]
pub struct Applied {
    pub fault: Fault,
    pub unix_ms: u64,
}

/// Computes each fault's report from the events of the run.
pub fn report(applied: &[Applied], events: &Path) -> Vec<FaultReport> {
    let text = std::fs::read_to_string(events).unwrap_or_default();
    let mut evs: Vec<serde_json::Value> = text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let ms = |e: &serde_json::Value| e["unix_ms"].as_u64().unwrap_or(0);
    // Agents hold their events while the world is down and send them, with their own
    // timestamps, when it is back: the file is not in time order, the timestamps are.
    evs.sort_by_key(ms);
    let ids = |v: &serde_json::Value| -> Vec<u32> {
        v.as_array().map(|a| a.iter().filter_map(|x| x.as_u64().map(|x| x as u32)).collect()).unwrap_or_default()
    };
    let secs = |from: u64, to: u64| to.saturating_sub(from) as f64 / 1000.0;
    applied
        .iter()
        .map(|a| {
            let after = || evs.iter().filter(move |e| ms(e) >= a.unix_ms);
            let agent = |e: &&serde_json::Value| e["source"] == "agent";
            let kind = |k: &'static str| move |e: &&serde_json::Value| e["kind"] == k;
            let (detect, watchdog, reform) = match a.fault.action {
                Action::Kill(i) | Action::Stop(i) => (
                    after().filter(agent).filter(kind("membership")).find(|e| ids(&e["detail"]["left"]).contains(&i)),
                    after().find(|e| e["kind"] == "watchdog-stop" && e["id"].as_u64() == Some(i as u64)),
                    after().filter(kind("formation-in")).find(|e| !ids(&e["detail"]["live"]).contains(&i)),
                ),
                Action::Restart(i) | Action::Cont(i) => (
                    after()
                        .filter(agent)
                        .filter(kind("membership"))
                        .find(|e| e["id"].as_u64() != Some(i as u64) && ids(&e["detail"]["joined"]).contains(&i)),
                    None,
                    after().filter(kind("formation-in")).find(|e| ids(&e["detail"]["live"]).contains(&i)),
                ),
                Action::KillWorld => (after().filter(agent).find(|e| e["kind"] == "world-down"), None, None),
                Action::ResumeWorld => (
                    after().filter(agent).find(|e| e["kind"] == "world-up"),
                    None,
                    after().find(|e| e["kind"] == "formation-in"),
                ),
            };
            FaultReport {
                action: a.fault.action.name(),
                robot: a.fault.action.robot(),
                at_s: a.fault.at_s,
                unix_ms: a.unix_ms,
                detection_s: detect.map(|e| secs(a.unix_ms, ms(e))),
                detected_by: detect.and_then(|e| e["id"].as_u64()).map(|x| x as u32),
                watchdog_stop_s: watchdog.map(|e| secs(a.unix_ms, ms(e))),
                reformation_s: reform.map(|e| secs(a.unix_ms, ms(e))),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_documented_forms_and_rejects_the_rest() {
        assert_eq!(parse("kill:2@5s").unwrap(), Fault { at_s: 5.0, action: Action::Kill(2) });
        assert_eq!(parse("resume-world@11").unwrap(), Fault { at_s: 11.0, action: Action::ResumeWorld });
        assert_eq!(parse("cont:4@7.5s").unwrap().action, Action::Cont(4));
        for bad in ["kill@5s", "kill:x@5s", "boom:1@2s", "kill:1", "kill:1@-3s", "kill-world:2@1s"] {
            assert!(parse(bad).is_err(), "{bad} should be rejected");
        }
        let sched = [parse("kill-world@1").unwrap(), parse("kill-world@2").unwrap()];
        assert!(validate(&sched, 3).is_err());
        assert!(validate(&[parse("kill:5@1").unwrap()], 3).is_err());
        assert!(validate(&[parse("resume-world@1").unwrap()], 3).is_err());
    }

    #[test]
    fn report_reads_detection_and_reformation_from_events() {
        let dir = std::env::temp_dir().join(format!("deformo-fault-report-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ev = dir.join("events.jsonl");
        std::fs::write(
            &ev,
            concat!(
                r#"{"unix_ms":900,"source":"world","kind":"formation-in","detail":{"live":[0,1,2]}}"#,
                "\n",
                r#"{"unix_ms":1200,"source":"agent","id":0,"kind":"membership","detail":{"left":[2],"joined":[]}}"#,
                "\n",
                r#"{"unix_ms":1150,"source":"world","id":2,"kind":"watchdog-stop","detail":{}}"#,
                "\n",
                r#"{"unix_ms":2500,"source":"world","kind":"formation-in","detail":{"live":[0,1]}}"#,
                "\n"
            ),
        )
        .unwrap();
        let r = report(&[Applied { fault: parse("kill:2@1s").unwrap(), unix_ms: 1000 }], &ev);
        assert_eq!(r[0].detection_s, Some(0.2));
        assert_eq!(r[0].detected_by, Some(0));
        assert_eq!(r[0].watchdog_stop_s, Some(0.15));
        assert_eq!(r[0].reformation_s, Some(1.5));
    }
}
