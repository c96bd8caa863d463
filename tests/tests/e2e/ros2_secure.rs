//! Secure mode on the ROS 2 side (issue 34, item 5): `mission certs --mission` makes the team's
//! certificates and the robots' router's configuration; `deformo-router --tls --mission`
//! stands in for `rmw_zenohd` with those rules; the independent Python fleet connects over
//! TLS as `fleet`, and `mission run --real-robots --tls` drives it to the target. A stolen
//! `robot-3` certificate (the intruder, on `eclipse-zenoh`) can command robot 3 but not robot
//! 4: the router refuses and counts it, and robot 4 never hears it. A client without a
//! certificate gets no session and no sample.

use std::time::Duration;

use deformo_tests::*;

use crate::ros2::{final_points, fleet, fleet_log, in_target_of, python, s, shipped};
use crate::secure::{intruder, role_args};

#[test]
fn a_secure_ros2_team_reaches_its_target_and_a_stolen_robot_certificate_moves_only_its_robot() {
    let dir = test_dir("ros2-secure");
    let domain = 42;
    let (file, m) = shipped(&dir, "turtlebots", "ros2-secure", domain, "");
    let robots = m.robots.clone().expect("ROS 2 robots");
    let certs = dir.join("certs");
    let (st, said) = run_to_end(
        "certs",
        &bin("mission"),
        &["certs".into(), "--mission".into(), s(&file), "--out".into(), s(&certs)],
        &dir,
        Duration::from_secs(30),
    );
    assert!(st.success(), "mission certs --mission: {said}");
    let zenohd = std::fs::read_to_string(certs.join("rmw_zenohd.json5")).expect("the router's configuration");
    assert!(zenohd.contains(&robots.cmd_key(4)) && zenohd.contains("\"enable_mtls\": true"), "{zenohd}");

    // The stand-in for rmw_zenohd: mutual TLS, the team's rules with the mission's ROS 2 topics.
    let ep = format!("tls/127.0.0.1:{}", ports(1)[0]);
    let router_args: Vec<String> = vec![
        "--tls".into(),
        s(&certs.join("router")),
        "--mission".into(),
        s(&file),
        "--listen".into(),
        ep.clone(),
        "--no-multicast-scouting".into(),
    ];
    let router = Proc::spawn("router", &bin("deformo-router"), &router_args, dir.join("router.log"));
    assert!(wait_until(Duration::from_secs(10), || router.output().contains("ready")), "{}", router.output());
    let fleet_tls = s(&certs.join("fleet"));
    let (mut fleet, log) = fleet(&dir, "fleet", &m, &ep, domain, &["--tls", &fleet_tls]);

    // Robot 3's certificate, stolen: a twist marked 0.0123 rad/s on its own robot's cmd_vel and
    // on robot 4's, twenty a second for two seconds.
    let python = python();
    let (own, other) = (robots.cmd_key(3), robots.cmd_key(4));
    let extra = ["--seconds", "2", "--cmd-key", &own, "--cmd-key", &other];
    let stolen = intruder(
        python,
        &dir,
        "stolen-robot-3",
        &role_args(&ep, &m.name, "ros2-robot", Some(&certs.join("robot-3")), &extra),
    );
    assert!(stolen.opened && stolen.sent.get(&other).is_some_and(|&n| n >= 20), "{}", stolen.said);
    let refused = || {
        router
            .output()
            .lines()
            .filter_map(|l| l.split("acl_refused=").nth(1))
            .filter_map(|n| n.split_whitespace().next()?.parse::<u64>().ok())
            .max()
            .unwrap_or(0)
    };
    assert!(
        wait_until(Duration::from_secs(5), || refused() >= 20),
        "the router counted no refusal:\n{}",
        router.output()
    );
    // An outsider with only the CA, and one on plain TCP: no session, no sample.
    let bare = dir.join("bare");
    std::fs::create_dir_all(&bare).expect("dir");
    std::fs::copy(certs.join("ca/ca.pem"), bare.join("ca.pem")).expect("ca.pem");
    let tcp = ep.replacen("tls/", "tcp/", 1);
    for (name, ep, certs) in [("no-certificate", ep.as_str(), Some(bare.as_path())), ("plain-tcp", &tcp, None)] {
        let v = intruder(
            python,
            &dir,
            name,
            &role_args(ep, &m.name, "outsider", certs, &["--seconds", "2", "--listen", "**"]),
        );
        assert!(!v.opened && v.received == 0, "{name}: an outsider got in:\n{}", v.said);
    }

    let before = refused();
    let out = dir.join("run");
    let certs_s = s(&certs);
    let args = run_args(&file, &out, &["--real-robots", "--tls", &certs_s, "--ros2-router", &ep, "-q"]);
    let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(200));
    assert!(st.success(), "mission run --real-robots --tls exited {st}:\n{said}\n{}", fleet.output());
    let summary = read_json(&out.join("summary.json"));
    assert_eq!(summary["converged"], true, "{summary:#}");
    assert_eq!(summary["contacts"], 0, "{summary:#}");
    // The router refused none of the team's own messages: the count the intruder left is the
    // count after the run (it logs the total each second it grows).
    assert_eq!(refused(), before, "the router refused some of the team's own:\n{}", router.output());
    fleet.signal("TERM");
    assert!(fleet.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", fleet.output());

    let lines = fleet_log(&log);
    let marked =
        |robot: u64| lines.iter().filter(|l| l["kind"] == "cmd" && l["robot"] == robot && l["w"] == 0.0123).count();
    // The forgery on its own robot arrived (so the refusal below is the router's, not a
    // forgery that could not reach anyone), and the one on robot 4 never did.
    assert!(marked(3) >= 10, "robot 3 heard {} of the stolen certificate's twists", marked(3));
    assert_eq!(marked(4), 0, "robot 4 heard the stolen robot-3 certificate");
    // The agents drove every robot over TLS, and the fleet's own final positions are in target.
    for i in 0..m.n() as u64 {
        assert!(
            lines.iter().any(|l| l["kind"] == "cmd" && l["robot"] == i && l["w"] != 0.0123),
            "robot {i}: no command"
        );
    }
    let fin = lines.iter().rfind(|l| l["kind"] == "final").expect("the fleet's final line");
    let q = final_points(fin, &m);
    assert!(in_target_of(&m, &q, &m.targets[0]), "the fleet's own final positions are not in the target: {q:?}");
}

#[test]
fn secure_ros2_command_lines_that_cannot_work_exit_2_naming_what_to_do() {
    let dir = test_dir("ros2-secure-bad");
    let (file, _) = shipped(&dir, "turtlebots", "ros2-secure-bad", 43, "");
    let certs = dir.join("certs");
    let made = run_to_end(
        "certs",
        &bin("mission"),
        &["certs".into(), "--mission".into(), s(&file), "--out".into(), s(&certs)],
        &dir,
        Duration::from_secs(30),
    );
    assert!(made.0.success(), "{}", made.1);
    let out = s(&dir.join("run"));
    let (f, c) = (s(&file), s(&certs));
    let cases: [(&str, Vec<&str>, &str); 3] = [
        ("throw-away", vec!["--real-robots", "--secure"], "mission certs --mission"),
        ("tcp-router", vec!["--real-robots", "--tls", &c, "--ros2-router", "tcp/127.0.0.1:7447"], "tls/HOST:PORT"),
        ("no-certs", vec!["--real-robots", "--ros2-router", "tls/127.0.0.1:7447"], "--tls DIR"),
    ];
    for (name, extra, says) in cases {
        let mut args: Vec<String> = ["run", &f, "--out", &out].iter().map(|a| a.to_string()).collect();
        args.extend(extra.iter().map(|a| a.to_string()));
        let (st, said) = run_to_end(name, &bin("mission"), &args, &dir, Duration::from_secs(30));
        assert_eq!(st.code(), Some(2), "{name}: {said}");
        assert!(said.contains(says) && !said.contains("panicked"), "{name}: {said}");
    }
    // A router given a mission without ROS 2 robots has no topics to guard.
    let hexagon = s(&workspace().join("missions/hexagon.toml"));
    let args: Vec<String> = ["--tls", &s(&certs.join("router")), "--mission", &hexagon, "--listen", "tls/127.0.0.1:0"]
        .iter()
        .map(|a| a.to_string())
        .collect();
    let (st, said) = run_to_end("router", &bin("deformo-router"), &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("drives no ROS 2 robots"), "{said}");
}
