//! Secure mode (issue 12), on loopback, each test with its own CA: a team with `--tls`
//! converges with nothing of its own refused; outsiders (no certificate, another CA's, an
//! expired one, plain TCP) cannot open a session and hear nothing; a stolen `robot-3`
//! certificate cannot act as robot 4 (its commands, poses, tokens and mission are refused
//! by every receiver, counted as `acl`); the observer sees the team but cannot move it. The
//! intruder is `tests/peer/intruder.py`, on the independent `eclipse-zenoh` Python package.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use deformo_tests::*;
use mission_net::tls::{make_team, unix_now, write_identity, Authority, Identity};

/// What the intruder reported.
pub(crate) struct Verdict {
    pub(crate) opened: bool,
    pub(crate) received: u64,
    sensed: u64,
    pub(crate) sent: BTreeMap<String, u64>,
    pub(crate) said: String,
}

/// Runs the intruder with `args` to its end.
pub(crate) fn intruder(python: &Path, dir: &Path, name: &str, args: &[String]) -> Verdict {
    let mut a = vec![workspace().join("tests/peer/intruder.py").display().to_string()];
    a.extend(args.iter().cloned());
    let mut p = Proc::spawn(name, python, &a, dir.join(format!("{name}.log")));
    let st = p.wait_timeout(Duration::from_secs(60)).unwrap_or_else(|| panic!("{name} hung:\n{}", p.output()));
    let said = p.output();
    assert!(st.success(), "{name} failed:\n{said}");
    let v: serde_json::Value = serde_json::from_str(said.lines().last().unwrap_or_default())
        .unwrap_or_else(|e| panic!("{name}'s verdict: {e}\n{said}"));
    let sent = v["sent"]
        .as_object()
        .map(|o| o.iter().map(|(k, n)| (k.clone(), n.as_u64().unwrap_or(0))).collect())
        .unwrap_or_default();
    Verdict {
        opened: v["opened"].as_bool().unwrap_or(true),
        received: v["received"].as_u64().unwrap_or(u64::MAX),
        sensed: v["sensed"].as_u64().unwrap_or(0),
        sent,
        said,
    }
}

/// The intruder's arguments: connect to `ep` in `team` as `role`, with `certs` (a directory
/// with ca.pem, cert.pem, key.pem; any of them may be absent).
pub(crate) fn role_args(ep: &str, team: &str, role: &str, certs: Option<&Path>, extra: &[&str]) -> Vec<String> {
    let mut a: Vec<String> = ["--connect", ep, "--team", team, "--role", role].iter().map(|s| s.to_string()).collect();
    if let Some(d) = certs {
        for (flag, file) in [("--ca", "ca.pem"), ("--cert", "cert.pem"), ("--key", "key.pem")] {
            if d.join(file).exists() {
                a.extend([flag.to_string(), d.join(file).display().to_string()]);
            }
        }
    }
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

/// Waits for `mission run` to end and returns its summary, after checking that it converged
/// and nothing panicked.
fn converged(run: &mut Proc, out: &Path) -> serde_json::Value {
    let st =
        run.wait_timeout(Duration::from_secs(120)).unwrap_or_else(|| panic!("mission run hung:\n{}", run.output()));
    let log = run.output();
    for p in std::fs::read_dir(out.join("logs")).expect("logs").flatten() {
        let text = std::fs::read_to_string(p.path()).unwrap_or_default();
        assert!(!text.contains("panicked"), "{} panicked:\n{text}", p.path().display());
    }
    assert_eq!(st.code(), Some(0), "the team did not converge:\n{log}");
    let s = read_json(&out.join("summary.json"));
    assert_eq!(s["final_live"].as_array().map(Vec::len), Some(6), "a robot was lost: {}", s["final_live"]);
    s
}

/// The world's count of messages refused for `reason`, and the agents' together.
fn refused(s: &serde_json::Value, reason: &str) -> (u64, u64) {
    let world = s["messages"]["dropped_by_reason"][reason].as_u64().unwrap_or(0);
    let agents = s["messages"]["agents_dropped_by_reason"]
        .as_object()
        .map(|o| o.values().map(|r| r[reason].as_u64().unwrap_or(0)).sum())
        .unwrap_or(0);
    (world, agents)
}

#[test]
fn a_secure_team_converges_in_both_topologies_and_refuses_none_of_its_own() {
    for topology in ["router", "mesh"] {
        let dir = test_dir("secure-team");
        let team = team("secure");
        let file = mission_file(&dir, "hexagon.toml", &team, "");
        let out = dir.join("run");
        let args = run_args(&file, &out, &["--secure", "--quiet", "--topology", topology]);
        let mut run = Proc::spawn("run", &bin("mission"), &args, dir.join("run.log"));
        let s = converged(&mut run, &out);
        assert_eq!(s["security"], "mutual-tls", "{topology}: the records do not say the run was secure");
        assert_eq!(refused(&s, "acl"), (0, 0), "{topology}: the team's own messages were refused: {}", s["messages"]);
        let world = std::fs::read_to_string(out.join("logs/world.log")).expect("world log");
        assert!(world.contains("secure mode") && world.contains("identity=world"), "{topology}: {world}");
        assert!(!world.contains("open mode"), "{topology}: {world}");
        let agent = std::fs::read_to_string(out.join("logs/agent-3.log")).expect("agent log");
        assert!(agent.contains("identity=robot-3"), "{topology}: {agent}");
        use std::os::unix::fs::PermissionsExt;
        let key = out.join("certs/robot-3/key.pem");
        assert_eq!(std::fs::metadata(&key).expect("a key").permissions().mode() & 0o777, 0o600);
    }
}

#[test]
fn outsiders_cannot_open_a_session_and_hear_nothing() {
    let python = peer_python();
    let dir = test_dir("secure-outsiders");
    let team = team("outsiders");
    let certs = dir.join("certs");
    let (info, ca) = make_team(&team, 6, &certs, 1, false).expect("the team's certificates");
    let now = unix_now();
    // Robot 3's certificate, of the team's own CA, expired yesterday.
    let expired = ca.issue(Identity::Robot(3), now - 10 * 86_400, now - 86_400).expect("an expired certificate");
    write_identity(&dir.join("expired"), &ca.cert_pem(), &info, &expired).expect("writing it");
    // Robot 3's certificate from another CA of the same team name; it trusts the team's CA.
    let other = Authority::new(&team, 1).expect("another CA");
    let foreign = other.issue(Identity::Robot(3), now - 60, now + 86_400).expect("a foreign certificate");
    write_identity(&dir.join("foreign"), &ca.cert_pem(), &info, &foreign).expect("writing it");
    // Only the team's CA, no certificate of its own.
    std::fs::create_dir_all(dir.join("bare")).expect("dir");
    std::fs::copy(certs.join("world/ca.pem"), dir.join("bare/ca.pem")).expect("ca.pem");

    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 14.0");
    let base = consecutive_ports(7);
    let out = dir.join("run");
    let (base_s, certs_s) = (base.to_string(), certs.display().to_string());
    let args = run_args(&file, &out, &["--tls", &certs_s, "--full-duration", "--quiet", "--base-port", &base_s]);
    let mut run = Proc::spawn("run", &bin("mission"), &args, dir.join("run.log"));
    let tls = format!("tls/127.0.0.1:{base}");
    assert!(
        wait_until(Duration::from_secs(30), || out.join("trajectory.csv").exists()),
        "the team never started:\n{}",
        run.output()
    );
    // Control: the observer's own certificate opens a session and hears the team, so the
    // refusals below are the certificates', not a dead endpoint.
    let observer =
        intruder(&python, &dir, "observer", &role_args(&tls, &team, "outsider", Some(&certs.join("observer")), &[]));
    assert!(observer.opened && observer.received > 0, "the observer heard nothing:\n{}", observer.said);
    for (name, ep, certs) in [
        ("no-certificate", tls.as_str(), Some(dir.join("bare"))),
        ("expired", tls.as_str(), Some(dir.join("expired"))),
        ("foreign-ca", tls.as_str(), Some(dir.join("foreign"))),
        ("plain-tcp", &format!("tcp/127.0.0.1:{base}"), None),
    ] {
        let v = intruder(&python, &dir, name, &role_args(ep, &team, "outsider", certs.as_deref(), &["--seconds", "2"]));
        assert!(!v.opened && v.received == 0, "{name}: an outsider got in:\n{}", v.said);
    }
    converged(&mut run, &out);
}

#[test]
fn a_stolen_robot_certificate_cannot_act_as_another_robot() {
    // A peer mesh: every process enforces the rules on what it receives (no router to rely on).
    let python = peer_python();
    let dir = test_dir("secure-stolen");
    let team = team("stolen");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 14.0");
    let base = consecutive_ports(7);
    let out = dir.join("run");
    let base_s = base.to_string();
    let args = run_args(
        &file,
        &out,
        &[
            "--secure",
            "--topology",
            "mesh",
            "--full-duration",
            "--quiet",
            "--base-port",
            &base_s,
            // Robot 4 restarted while the intruder holds its tokens and serves a mission: it
            // must still fetch the real mission and claim its id.
            "--fault",
            "restart:4@3s",
        ],
    );
    let mut run = Proc::spawn("run", &bin("mission"), &args, dir.join("run.log"));
    let stolen = out.join("certs/robot-3");
    assert!(
        wait_until(Duration::from_secs(30), || out.join("trajectory.csv").exists() && stolen.join("key.pem").exists()),
        "the team never started:\n{}",
        run.output()
    );
    let v = intruder(
        &python,
        &dir,
        "intruder",
        &role_args(
            &format!("tls/127.0.0.1:{base}"),
            &team,
            "robot",
            Some(&stolen),
            &["--mode", "peer", "--victim", "4", "--seconds", "6"],
        ),
    );
    // It is a member (robot 3 may listen): it read the world's sensing and so sent current
    // commands and poses for robot 4.
    assert!(v.opened && v.sensed > 0, "the intruder never got in:\n{}", v.said);
    for kind in ["cmd", "pose", "token", "target"] {
        assert!(v.sent.get(kind).is_some_and(|&n| n > 0), "the intruder sent no {kind}: {}", v.said);
    }
    let s = converged(&mut run, &out);
    // Only the operator may retarget the team: the robot's requests never reached the world.
    let events = std::fs::read_to_string(out.join("events.jsonl")).unwrap_or_default();
    assert!(!events.contains("\"retarget\""), "a robot's certificate retargeted the team");
    assert_eq!(s["targets"].as_array().map(Vec::len), Some(1), "{}", s["targets"]);
    let (world, agents) = refused(&s, "acl");
    assert!(world > 0, "the world refused none of robot 4's forged commands: {}", s["messages"]);
    assert!(agents > 0, "no agent refused robot 4's forged poses: {}", s["messages"]);
    let f = &s["faults"][0];
    assert!(f["detection_s"].as_f64().is_some(), "robot 4 did not come back after its restart: {f}");
    let agent4 = std::fs::read_to_string(out.join("logs/agent-4.log")).unwrap_or_default();
    assert!(!agent4.contains("refused") && !agent4.contains("already taken"), "robot 4 saw the intruder:\n{agent4}");
}

#[test]
fn the_observer_sees_the_team_but_cannot_move_it() {
    let python = peer_python();
    let dir = test_dir("secure-observer");
    let team = team("observer");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 20.0");
    let base = consecutive_ports(7);
    let out = dir.join("run");
    let base_s = base.to_string();
    let args = run_args(&file, &out, &["--secure", "--full-duration", "--quiet", "--base-port", &base_s]);
    let mut run = Proc::spawn("run", &bin("mission"), &args, dir.join("run.log"));
    let certs = out.join("certs/observer");
    assert!(
        wait_until(Duration::from_secs(30), || out.join("trajectory.csv").exists() && certs.join("key.pem").exists()),
        "the team never started:\n{}",
        run.output()
    );
    let v = intruder(
        &python,
        &dir,
        "observer",
        &role_args(
            &format!("tls/127.0.0.1:{base}"),
            &team,
            "observer",
            Some(&certs),
            &["--victim", "3", "--seconds", "5"],
        ),
    );
    assert!(v.opened && v.received > 100 && v.sensed > 0, "the observer did not see the team:\n{}", v.said);
    assert!(v.sent.get("cmd").is_some_and(|&n| n > 0), "the observer sent no commands: {}", v.said);
    // The operator's certificate may retarget the team (issue 13); the observer's may not
    // even be used for it.
    let target = |identity: &str| -> Vec<String> {
        let tls = out.join("certs").join(identity).display().to_string();
        let ep = format!("tls/127.0.0.1:{base}");
        ["target", "--team", &team, "--tls", &tls, "-e", &ep, "--no-multicast-scouting", "--centroid", "4,2.5"]
            .iter()
            .chain(&["--rotation-deg", "30", "--scale", "1.5"])
            .map(|s| s.to_string())
            .collect()
    };
    let (st, said) = run_to_end("target-observer", &bin("mission"), &target("observer"), &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "the observer's certificate was taken for the operator's: {said}");
    let (st, said) = run_to_end("target", &bin("mission"), &target("operator"), &dir, Duration::from_secs(30));
    assert!(st.success() && said.contains("target 1 active"), "the operator could not retarget: {said}");
    let s = converged(&mut run, &out);
    assert_eq!(s["targets"].as_array().map(Vec::len), Some(2), "{}", s["targets"]);
    // With the router topology the router refuses them before anyone else sees them.
    let router = std::fs::read_to_string(out.join("logs/router.log")).unwrap_or_default();
    let n: u64 = router
        .lines()
        .filter_map(|l| l.split("acl_refused=").nth(1))
        .filter_map(|r| r.split_whitespace().next()?.parse().ok())
        .max()
        .unwrap_or(0);
    assert!(n > 0, "the router refused none of the observer's commands:\n{router}");
}

#[test]
fn wrong_certificates_are_refused_with_exit_2_before_anything_starts() {
    let dir = test_dir("secure-bad-input");
    let team = team("badcerts");
    let certs = dir.join("certs");
    let certs_s = certs.display().to_string();
    let make: Vec<String> =
        ["certs", "--team", &team, "--robots", "6", "--out", &certs_s].iter().map(|s| s.to_string()).collect();
    let (st, said) = run_to_end("certs", &bin("mission"), &make, &dir, Duration::from_secs(30));
    assert!(st.success(), "{said}");
    let (st, said) = run_to_end("certs-again", &bin("mission"), &make, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "overwrote certificates: {said}");
    assert!(said.contains("--force"), "{said}");
    // A mission of another team with these certificates.
    let file = mission_file(&dir, "hexagon.toml", &deformo_tests::team("other"), "");
    let (st, said) = run_to_end(
        "run",
        &bin("mission"),
        &run_args(&file, &dir.join("run"), &["--tls", &certs_s, "-q"]),
        &dir,
        Duration::from_secs(30),
    );
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains(&format!("the certificates are for team \"{team}\"")), "{said}");
    assert!(!dir.join("run/trajectory.csv").exists(), "a process started anyway");
    // An agent with another robot's certificate; a world with a robot's.
    let robot1 = certs.join("robot-1").display().to_string();
    let agent: Vec<String> = ["--team", &team, "--id", "2", "--tls", &robot1, "--connect", "tls/127.0.0.1:9"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let (st, said) = run_to_end("agent", &bin("agent"), &agent, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("robot-1's certificate; this process runs as robot-2"), "{said}");
    let own = mission_file(&dir, "hexagon.toml", &team, "");
    let world: Vec<String> = [own.display().to_string(), "--out".into(), dir.join("w").display().to_string()]
        .into_iter()
        .chain(["--tls".to_string(), robot1.clone(), "--listen".into(), "tls/127.0.0.1:0".into()])
        .collect();
    let (st, said) = run_to_end("world", &bin("sim-world"), &world, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("this process runs as world"), "{said}");
}
