//! The deaf-link cure (issues 11 and 21): an agent whose session stops hearing its linked peers
//! opens a new session and comes back under the same id, and the team re-forms.
//!
//! The deafness is the agent's own test hook (`--test-deafen-s`): its session undeclares its
//! subscribers and stops taking in the peers' announcements while its links stay up — what a
//! session whose declarations the peers lost goes through (seen in the compose tests after
//! links flapped). Everything after that is the real path: the re-dialler's directory finds
//! the session deaf, the session life closes it and opens another at the same address (its
//! "address in use" retried), and the claim takes the id again.

use std::time::{Duration, Instant};

use deformo_tests::*;
use mission::event::{Event, EventRecord, Source};

/// The world's events, in order (read with the writer's type).
fn world_events(out: &std::path::Path) -> Vec<EventRecord> {
    let text = std::fs::read_to_string(out.join("events.jsonl")).unwrap_or_default();
    text.lines()
        .map(|l| serde_json::from_str::<EventRecord>(l).unwrap_or_else(|e| panic!("events.jsonl line {l:?}: {e}")))
        .filter(|e| e.source == Source::World)
        .collect()
}

/// The (id, zid) of every "agent up" line of an agent's log.
fn ups(log: &str) -> Vec<(u32, String)> {
    let field = |l: &str, k: &str| l.split(k).nth(1).and_then(|v| v.split_whitespace().next()).map(str::to_string);
    log.lines()
        .filter(|l| l.contains("agent up"))
        .map(|l| {
            let id = field(l, " id=").and_then(|v| v.parse().ok()).unwrap_or_else(|| panic!("no id in {l:?}"));
            (id, field(l, "zid=").unwrap_or_else(|| panic!("no zid in {l:?}")))
        })
        .collect()
}

#[test]
fn a_deaf_agent_opens_a_new_session_and_comes_back_under_its_id_and_the_team_reforms() {
    let started = Instant::now();
    let n = 4;
    let deaf = 2;
    let mut t = Team::new("deaf", "square-two-targets.toml", "duration_s = 25.0", n);
    // The whole duration, so that the team cannot finish before the deaf robot is back.
    t.world(&["--full-duration"]);
    for i in 0..n {
        // A 1 s lease: the deafness is judged after two leases (at least 2.5 s).
        let mut args =
            vec!["--team".into(), t.team.clone(), "--id".into(), i.to_string(), "--lease-ms".into(), "1000".into()];
        if i == deaf {
            args.extend(["--test-deafen-s".into(), "2".into()]);
        }
        args.extend(zenoh_args(t.agent_ports[i], Some(t.world_port)));
        let log = t.dir.join(format!("agent-{i}.log"));
        t.procs.0.push(Proc::spawn(&format!("agent {i}"), &bin("agent"), &args, log));
    }
    let name = format!("agent {deaf}");
    let back = wait_until(Duration::from_secs(40), || ups(&t.proc(&name).output()).len() >= 2);
    assert!(back, "the deafened agent never came back in a new session{}", t.procs.report());
    let log = t.proc(&name).output();
    assert!(log.contains("test hook: this session stops hearing its peers"), "{log}");
    assert!(log.contains("hearing nothing from it"), "the re-dialler did not find the session deaf:\n{log}");
    let up = ups(&log);
    assert!(up.iter().all(|(id, _)| *id == deaf as u32), "not under its id: {up:?}");
    assert_ne!(up[0].1, up[1].1, "the same session came back, not a new one");

    let s = t.finish(Duration::from_secs(40));
    let all: Vec<u32> = (0..n as u32).collect();
    assert_eq!(s["final_live"], serde_json::json!(all), "{s:#}{}", t.procs.report());
    // The world saw robot 2 go (its old session closed) and come back, and then the full team
    // live again.
    let events = world_events(&t.out);
    let of_deaf = |e: &EventRecord, want: &Event| e.id == Some(deaf as u32) && &e.event == want;
    let down = events.iter().position(|e| of_deaf(e, &Event::AgentDown {}));
    let down = down.unwrap_or_else(|| panic!("the world never saw robot {deaf}'s old session go: {events:#?}"));
    let again = events[down..].iter().position(|e| of_deaf(e, &Event::AgentUp {})).map(|k| down + k);
    let again = again.unwrap_or_else(|| panic!("robot {deaf} was not taken back: {events:#?}"));
    let reformed = events[again..].iter().any(|e| matches!(&e.event, Event::LiveSet { live } if *live == all));
    assert!(reformed, "the full team was never live again after robot {deaf} came back: {events:#?}");
    assert!(started.elapsed() < Duration::from_secs(60), "took {:?}", started.elapsed());
}
