//! The team as containers: the image `docker/build.sh` builds, the services of
//! `docker/compose.yml`, and what happens when containers are killed, cut off the team network,
//! or when the world's container is stopped and started again.
//!
//! Every test needs a Docker engine and Compose (`docker compose` or `docker-compose`). When no
//! engine answers, each test prints `skipped: no Docker engine` and returns: libtest has no
//! "skipped" status, so the test names say `docker` and the line says what did not run.
//!
//! Each test runs its own compose project (unique name, its own private subnets, its own records
//! directory) and a guard takes the project down — containers, networks, volumes — even when the
//! test fails. The tests take turns (one lock): seven containers each already share two cores.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use deformo_tests::*;
use serde_json::Value;

/// The team's robots (the hexagon).
const N: usize = 6;

/// Runs `program args…` to its end, up to `timeout`; `Ok(stdout)` on success, `Err(what
/// happened)` otherwise.
fn run(program: &str, args: &[&str], env: &[(String, String)], timeout: Duration) -> Result<String, String> {
    run_both(program, args, env, timeout).map(|(o, _)| o)
}

/// [`run`], returning stdout and stderr apart.
fn run_both(
    program: &str,
    args: &[&str],
    env: &[(String, String)],
    timeout: Duration,
) -> Result<(String, String), String> {
    let dir = std::env::temp_dir();
    static N: AtomicU32 = AtomicU32::new(0);
    let base = dir.join(format!("deformo-docker-cmd-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
    let (out, err) = (base.with_extension("out"), base.with_extension("err"));
    let mut cmd = Command::new(program);
    cmd.args(args).stdin(Stdio::null());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let spawned = cmd
        .stdout(std::fs::File::create(&out).map_err(|e| e.to_string())?)
        .stderr(std::fs::File::create(&err).map_err(|e| e.to_string())?)
        .spawn();
    let mut child = spawned.map_err(|e| format!("{program}: {e}"))?;
    let deadline = Instant::now() + timeout;
    let status = loop {
        if let Ok(Some(st)) = child.try_wait() {
            break Some(st);
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::park_timeout(Duration::from_millis(10));
    };
    let (o, e) = (std::fs::read_to_string(&out).unwrap_or_default(), std::fs::read_to_string(&err).unwrap_or_default());
    let _ = (std::fs::remove_file(&out), std::fs::remove_file(&err));
    let line = format!("{program} {}", args.join(" "));
    match status {
        Some(st) if st.success() => Ok((o, e)),
        Some(st) => Err(format!("`{line}` failed ({st}):\n{o}{e}")),
        None => Err(format!("`{line}` did not finish within {timeout:?}:\n{o}{e}")),
    }
}

fn docker(args: &[&str]) -> Result<String, String> {
    run("docker", args, &[], Duration::from_secs(60))
}

/// How to call Compose on this machine: `docker compose` (the plugin) or `docker-compose`.
fn compose_program() -> Option<(&'static str, &'static [&'static str])> {
    if run("docker", &["compose", "version"], &[], Duration::from_secs(20)).is_ok() {
        Some(("docker", &["compose"]))
    } else if run("docker-compose", &["version"], &[], Duration::from_secs(20)).is_ok() {
        Some(("docker-compose", &[]))
    } else {
        None
    }
}

/// The image built for this test process, or `None` (and the skip line) without an engine.
fn image() -> Option<&'static str> {
    static IMAGE: OnceLock<Option<String>> = OnceLock::new();
    IMAGE
        .get_or_init(|| {
            if run("docker", &["info"], &[], Duration::from_secs(20)).is_err() {
                return None;
            }
            compose_program()?;
            // The binaries `cargo test` builds anyway (dependencies at opt-level 2), not a second
            // release build: the image is the same but for the optimisation of our own crates.
            let tag = "deformo-test:latest";
            let old = docker(&["image", "inspect", "--format", "{{.Id}}", tag]).ok();
            let script = workspace().join("docker/build.sh");
            let bins = bin_dir().display().to_string();
            let out = run(script.to_str().unwrap(), &["--tag", tag, "--bin-dir", &bins], &[], Duration::from_secs(300))
                .unwrap_or_else(|e| panic!("building the image: {e}"));
            eprintln!("{}", out.trim());
            let new = docker(&["image", "inspect", "--format", "{{.Id}}", tag]).ok();
            if let Some(old) = old.filter(|o| Some(o) != new.as_ref()) {
                // The previous build of this tag, now untagged.
                let _ = docker(&["image", "rm", old.trim()]);
            }
            Some(tag.to_string())
        })
        .as_deref()
}

/// The image, or the skip line when there is no engine (or no Compose).
macro_rules! image_or_skip {
    () => {
        match image() {
            Some(i) => i,
            None => {
                if compose_program().is_none() && run("docker", &["info"], &[], Duration::from_secs(20)).is_ok() {
                    println!("skipped: no Docker Compose (docker compose or docker-compose)");
                } else {
                    println!("skipped: no Docker engine");
                }
                return;
            }
        }
    };
}

/// One test at a time: each brings up seven containers on two cores.
static SERIAL: Mutex<()> = Mutex::new(());

/// The mission of these tests: the hexagon of Fig. 4, then a second target (so that the team
/// is on its way when a test strikes, right after the first one is reached), and a duration
/// long enough for every scenario.
fn mission_text(team: &str) -> String {
    let mut m = mission_for("hexagon.toml", team, "duration_s = 600.0");
    let second =
        mission::Target::new(mission::Vec3::new(1.0, -1.0, 0.0), (-30f64).to_radians(), mission::Vec3::z(), 1.2);
    m.targets.push(mission::TargetSpec { target: second, hold_s: 0.0 });
    let text = m.to_toml();
    mission::Mission::parse("docker test mission", &text).expect("the test mission is valid");
    text
}

/// A running compose project: one world and its agents.
struct Deployment {
    project: String,
    dir: PathBuf,
    records: PathBuf,
    env: Vec<(String, String)>,
    started: Instant,
    started_ms: u64,
    /// The compose file, under docker/.
    file: &'static str,
}

impl Deployment {
    /// `compose up` of a world and `n` agents, each test with its own project, subnets and
    /// records.
    fn up(name: &str, image: &str, n: usize) -> Deployment {
        let d = Deployment::prepare(name, image, "compose.yml");
        d.compose(&["up", "-d", "--scale", &format!("agent={n}")]);
        d
    }

    /// `compose up` of the secure variant (`docker/compose.secure.yml`: a world and six
    /// agents), with certificates made by `mission certs` as the README says.
    fn up_secure(name: &str, image: &str) -> Deployment {
        let mut d = Deployment::prepare(name, image, "compose.secure.yml");
        let certs = d.dir.join("certs");
        let team = d.env.iter().find(|(k, _)| k == "DEFORMO_TEAM").map(|(_, v)| v.clone()).expect("team");
        let args: Vec<String> = ["certs", "--team", &team, "--robots", "6", "--out"]
            .iter()
            .map(|s| s.to_string())
            .chain([certs.display().to_string()])
            .collect();
        let (st, said) = run_to_end("certs", &bin("mission"), &args, &d.dir, Duration::from_secs(30));
        assert!(st.success(), "mission certs failed:\n{said}");
        d.env.push(("DEFORMO_CERTS".into(), certs.display().to_string()));
        d.compose(&["up", "-d"]);
        d
    }

    fn prepare(name: &str, image: &str, file: &'static str) -> Deployment {
        static K: AtomicU32 = AtomicU32::new(0);
        let k = K.fetch_add(1, Ordering::Relaxed);
        let project =
            format!("deformo-{name}-{}-{k}", std::process::id()).replace(|c: char| !c.is_ascii_alphanumeric(), "");
        let team = team(name);
        let dir = test_dir(&format!("docker-{name}"));
        let missions = dir.join("missions");
        let records = dir.join("records");
        std::fs::create_dir_all(&missions).unwrap();
        std::fs::create_dir_all(&records).unwrap();
        std::fs::write(missions.join("mission.toml"), mission_text(&team)).unwrap();
        // Private subnets of 10.213.0.0/16, two per project, chosen from the pid and a counter so
        // that concurrent test processes rarely meet; Docker refuses an overlap outright.
        let third = ((std::process::id() * 8 + k * 2) % 254) as u8;
        let env = vec![
            ("DEFORMO_IMAGE".into(), image.into()),
            ("DEFORMO_MISSIONS".into(), missions.display().to_string()),
            ("DEFORMO_MISSION".into(), "mission.toml".into()),
            ("DEFORMO_TEAM".into(), team),
            ("DEFORMO_RECORDS".into(), records.display().to_string()),
            ("DEFORMO_PHYSICS_SUBNET".into(), format!("10.213.{third}.0/24")),
            ("DEFORMO_TEAM_SUBNET".into(), format!("10.213.{}.0/24", third + 1)),
        ];
        Deployment { project, dir, records, env, started: Instant::now(), started_ms: now_ms(), file }
    }

    /// Runs a compose command of this project; panics (with the logs) when it fails.
    fn compose(&self, args: &[&str]) -> String {
        self.try_compose(args, Duration::from_secs(120)).unwrap_or_else(|e| self.fail(&e))
    }

    fn try_compose(&self, args: &[&str], timeout: Duration) -> Result<String, String> {
        let (program, pre) = compose_program().expect("compose");
        let file = workspace().join("docker").join(self.file);
        let file = file.to_str().unwrap();
        let mut all: Vec<&str> = pre.to_vec();
        all.extend(["-p", &self.project, "-f", file]);
        all.extend(args);
        run(program, &all, &self.env, timeout)
    }

    /// The containers of a service.
    fn containers(&self, service: &str) -> Vec<String> {
        self.compose(&["ps", "-q", service]).lines().map(|l| l.trim().to_string()).filter(|l| !l.is_empty()).collect()
    }

    /// The robot id an agent container took (from its log), if it took one yet.
    fn robot_id(&self, container: &str) -> Option<u32> {
        let log = container_log(container, None);
        let line = log.lines().find(|l| l.contains("agent up"))?;
        line.split_whitespace().find_map(|w| w.strip_prefix("id=")).and_then(|v| v.parse().ok())
    }

    /// The running agent containers by robot id, once every one of them has an id.
    fn agents_by_id(&self) -> Vec<(u32, String)> {
        let mut out: Vec<(u32, String)> = Vec::new();
        for c in self.containers("agent") {
            if let Some(id) = self.robot_id(&c) {
                out.push((id, c));
            }
        }
        out.sort();
        out
    }

    /// The world's events so far (a torn last line is skipped).
    fn events(&self) -> Vec<Value> {
        let text = std::fs::read_to_string(self.records.join("events.jsonl")).unwrap_or_default();
        text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
    }

    /// Polls the events until one satisfies `pred`, up to `timeout`; returns it.
    fn wait_event(&self, what: &str, timeout: Duration, pred: impl Fn(&Value) -> bool) -> Value {
        let mut found = None;
        let ok = wait_until(timeout, || {
            found = self.events().into_iter().find(&pred);
            found.is_some()
        });
        if !ok {
            self.fail(&format!("no event {what} within {timeout:?}"));
        }
        found.unwrap()
    }

    /// Waits until every agent in `ids` has most recently reported membership `members`;
    /// returns the latest of those reports' times (unix ms).
    fn wait_membership(&self, what: &str, ids: &[u32], members: &[u32], after_ms: u64, timeout: Duration) -> u64 {
        let mut at = 0;
        let ok = wait_until(timeout, || {
            let ev = self.events();
            let mut latest = 0;
            for &i in ids {
                let last = ev.iter().rev().find(|e| {
                    e["source"] == "agent" && e["kind"] == "membership" && e["id"].as_u64() == Some(i as u64)
                });
                match last {
                    Some(e)
                        if e["unix_ms"].as_u64().unwrap_or(0) >= after_ms && same(&e["detail"]["members"], members) =>
                    {
                        latest = latest.max(e["unix_ms"].as_u64().unwrap_or(0));
                    }
                    _ => return false,
                }
            }
            at = latest;
            true
        });
        if !ok {
            self.fail(&format!("{what}: agents {ids:?} did not all see members {members:?} within {timeout:?}"));
        }
        at
    }

    /// Waits for the world to count the target `target` as reached, or the live sub-team
    /// `live` as inside tolerance of it ("formation-in"); returns the event's time.
    fn wait_formed(&self, what: &str, live: &[u32], target: u64, after_ms: u64, timeout: Duration) -> u64 {
        let e = self.wait_event(what, timeout, |e| {
            e["source"] == "world"
                && e["unix_ms"].as_u64().unwrap_or(0) >= after_ms
                && ((e["kind"] == "formation-in"
                    && same(&e["detail"]["live"], live)
                    && e["detail"]["target"].as_u64() == Some(target))
                    || (live.len() == N
                        && e["kind"] == "target-reached"
                        && e["detail"]["target"].as_u64() == Some(target)))
        });
        e["unix_ms"].as_u64().unwrap()
    }

    /// The first membership report at or after `after_ms` by one of `observers` that leaves out
    /// a robot of `gone`; its time.
    fn first_dropping(&self, observers: &[u32], gone: &[u32], after_ms: u64) -> Option<u64> {
        self.events()
            .iter()
            .filter(|e| e["source"] == "agent" && e["kind"] == "membership")
            .filter(|e| e["id"].as_u64().is_some_and(|i| observers.contains(&(i as u32))))
            .filter(|e| e["unix_ms"].as_u64().unwrap_or(0) >= after_ms)
            .find(|e| {
                let m = ids(&e["detail"]["members"]);
                gone.iter().any(|g| !m.contains(g))
            })
            .and_then(|e| e["unix_ms"].as_u64())
    }

    /// The first target-reached event of target 0; its time.
    fn wait_first_target(&self) -> u64 {
        let e = self.wait_event("target-reached 0", Duration::from_secs(90), |e| {
            e["source"] == "world" && e["kind"] == "target-reached" && e["detail"]["target"] == 0
        });
        e["unix_ms"].as_u64().unwrap()
    }

    fn network(&self, name: &str) -> String {
        format!("{}_{name}", self.project)
    }

    /// The container's address on the project's network `name`.
    fn ip(&self, container: &str, name: &str) -> String {
        let f = format!("{{{{(index .NetworkSettings.Networks \"{}\").IPAddress}}}}", self.network(name));
        docker(&["inspect", "--format", &f, container]).unwrap_or_else(|e| self.fail(&e)).trim().to_string()
    }

    /// Panics with `msg`, the tail of every container's log and of the world's events.
    fn fail(&self, msg: &str) -> ! {
        let logs =
            self.try_compose(&["logs", "--no-color", "--tail", "40"], Duration::from_secs(30)).unwrap_or_else(|e| e);
        let logs: Vec<&str> = logs.lines().filter(|l| !l.contains("STATUS")).collect();
        let ev = std::fs::read_to_string(self.records.join("events.jsonl")).unwrap_or_default();
        let ev: Vec<&str> = ev.lines().collect();
        panic!(
            "{msg}\n(project {}, records {})\n----- logs\n{}\n----- last events\n{}",
            self.project,
            self.records.display(),
            logs.join("\n"),
            ev[ev.len().saturating_sub(40)..].join("\n")
        );
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        // The containers' logs outlive the project (the records directory stays too): what
        // a failed or measured run said is still there to read.
        let logs = self.dir.join("logs");
        if let Ok(ids) = self.try_compose(&["ps", "-a", "-q"], Duration::from_secs(30)) {
            let _ = std::fs::create_dir_all(&logs);
            for c in ids.lines().map(str::trim).filter(|c| !c.is_empty()) {
                let log = run_both("docker", &["logs", "-t", c], &[], Duration::from_secs(20))
                    .map(|(o, e)| o + &e)
                    .unwrap_or_default();
                let name = docker(&["inspect", "-f", "{{.Name}}", c]).unwrap_or_else(|_| c.to_string());
                let _ = std::fs::write(logs.join(format!("{}.log", name.trim().trim_start_matches('/'))), log);
            }
        }
        let _ = self.try_compose(&["down", "-v", "--remove-orphans", "-t", "1"], Duration::from_secs(120));
        // A network a failed `down` left behind (containers disconnected by a test, say).
        for n in ["physics", "team"] {
            let _ = docker(&["network", "rm", &self.network(n)]);
        }
        let _ = &self.dir;
    }
}

fn now_ms() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis() as u64).unwrap_or(0)
}

fn ids(v: &Value) -> Vec<u32> {
    v.as_array().map(|a| a.iter().filter_map(|x| x.as_u64()).map(|x| x as u32).collect()).unwrap_or_default()
}

fn same(v: &Value, want: &[u32]) -> bool {
    ids(v) == want
}

/// `2026-12-12T07:47:34.302147123Z` (what Docker writes) → unix ms.
fn rfc3339_ms(s: &str) -> Option<u64> {
    let (date, time) = s.strip_suffix('Z')?.split_once('T')?;
    let mut d = date.split('-').map(|x| x.parse::<i64>().ok());
    let (y, m, day) = (d.next()??, d.next()??, d.next()??);
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let mut t = hms.split(':').map(|x| x.parse::<i64>().ok());
    let (hh, mm, ss) = (t.next()??, t.next()??, t.next()??);
    let ms: i64 = format!("{frac:0<3}")[..3].parse().ok()?;
    // Days from the civil date (Howard Hinnant's algorithm).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146097 + doe - 719468;
    Some((((days * 24 + hh) * 60 + mm) * 60 + ss) as u64 * 1000 + ms as u64)
}

/// Starts the team and waits until every agent has an id and the team has reached the
/// hexagon; returns the deployment and the agents by id.
fn formed(name: &str, image: &str) -> (Deployment, Vec<(u32, String)>, u64) {
    let d = Deployment::up(name, image, N);
    let reached = d.wait_first_target();
    let mut agents = Vec::new();
    if !wait_until(Duration::from_secs(20), || {
        agents = d.agents_by_id();
        agents.len() == N
    }) {
        d.fail(&format!("agents by id: {agents:?}"));
    }
    let got: Vec<u32> = agents.iter().map(|a| a.0).collect();
    assert_eq!(got, (0..N as u32).collect::<Vec<_>>(), "--id auto gave duplicate or missing ids");
    (d, agents, reached)
}

#[test]
fn docker_world_and_six_agents_reach_the_hexagon() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (d, _agents, reached) = formed("up", image);
    let up_to_target = reached.saturating_sub(d.started_ms);
    eprintln!(
        "measured: compose up → target reached {:.2} s (test saw it after {:.2} s)",
        up_to_target as f64 / 1e3,
        d.started.elapsed().as_secs_f64()
    );
    // Issue 13: retarget the running deployment from a one-off operator container, as the
    // compose file says; the team must reach the new target (index 2: after the test
    // mission's two).
    let team = d.env.iter().find(|(k, _)| k == "DEFORMO_TEAM").map(|(_, v)| v.clone()).expect("team");
    let said = d.compose(&[
        "run",
        "--rm",
        "operator",
        "mission",
        "target",
        "--team",
        &team,
        "-e",
        "tcp/world:7447",
        "--no-multicast-scouting",
        "--centroid",
        "-2,1",
        "--rotation-deg",
        "45",
        "--scale",
        "0.9",
    ]);
    assert!(said.contains("target 2 active from tick"), "mission target in the operator container said: {said}");
    d.wait_event("retarget 2 by the operator", Duration::from_secs(30), |e| {
        e["kind"] == "retarget" && e["detail"]["target"] == 2 && e["detail"]["by"] == "operator"
    });
    d.wait_event("target-reached 2", Duration::from_secs(60), |e| {
        e["kind"] == "target-reached" && e["detail"]["target"] == 2
    });
}

#[test]
fn docker_secure_variant_reaches_the_hexagon() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let d = Deployment::up_secure("secure", image);
    let reached = d.wait_first_target();
    let world = d.containers("world");
    let log = container_log(&world[0], None);
    if !(log.contains("secure mode") && log.contains("identity=world")) {
        d.fail("the world is not in secure mode");
    }
    // Every robot took part: each agent's log says it is up as its certificate's robot.
    for i in 0..N {
        let c = d.containers(&format!("agent-{i}"));
        let log = c.first().map(|c| container_log(c, None)).unwrap_or_default();
        if !(log.contains("agent up") && log.contains(&format!("identity=robot-{i}"))) {
            d.fail(&format!("agent-{i} is not up as robot-{i}"));
        }
    }
    eprintln!(
        "measured: secure compose up → target reached {:.2} s",
        reached.saturating_sub(d.started_ms) as f64 / 1e3
    );
}

#[test]
fn docker_killed_agents_are_replaced_and_the_team_reforms() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (d, agents, _) = formed("kill", image);
    let victims: Vec<(u32, String)> = vec![agents[1].clone(), agents[4].clone()];
    let gone: Vec<u32> = victims.iter().map(|v| v.0).collect();
    let survivors: Vec<u32> = (0..N as u32).filter(|i| !gone.contains(i)).collect();
    // One `docker kill` for both. The engine's FinishedAt comes after the process is gone (it
    // is when the engine learns of the exit), so times are measured from the command's start:
    // an upper bound that includes the CLI's own latency, reported beside them.
    let killed = now_ms();
    docker(&["kill", &victims[0].1, &victims[1].1]).unwrap_or_else(|e| d.fail(&e));
    let kill_cmd = now_ms() - killed;
    // Survivors: the new membership, then their sub-team in tolerance of the second target.
    let agreed = d.wait_membership("after the kill", &survivors, &survivors, killed, Duration::from_secs(20));
    let detected = d.first_dropping(&survivors, &gone, killed).unwrap_or(agreed);
    let reformed = d.wait_formed("survivors formed", &survivors, 1, killed, Duration::from_secs(60));
    // Two new agents: they must take exactly the free ids, and the full team re-forms.
    let restarted = now_ms();
    d.compose(&["up", "-d", "--no-recreate", "--scale", &format!("agent={N}")]);
    let all: Vec<u32> = (0..N as u32).collect();
    let rejoined = d.wait_membership("after the replacement", &all, &all, restarted, Duration::from_secs(30));
    let mut now_agents = Vec::new();
    wait_until(Duration::from_secs(20), || {
        now_agents = d.agents_by_id();
        now_agents.len() == N
    });
    assert_eq!(now_agents.iter().map(|a| a.0).collect::<Vec<_>>(), all, "the new agents did not take the free ids");
    let full = d.wait_formed("full team at the second target", &all, 1, restarted, Duration::from_secs(60));
    eprintln!(
        "measured: kill of 2 agents (docker kill took {kill_cmd} ms) → first survivor drops one {} ms, all survivors agree {} ms, \
         survivors' sub-team in tolerance {:.2} s; compose up of 2 new agents → all 6 agree {:.2} s, \
         full team at target {:.2} s",
        detected.saturating_sub(killed),
        agreed.saturating_sub(killed),
        reformed.saturating_sub(killed) as f64 / 1e3,
        rejoined.saturating_sub(restarted) as f64 / 1e3,
        full.saturating_sub(restarted) as f64 / 1e3
    );
}

#[test]
fn docker_team_network_partition_splits_the_team_and_heals() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (d, agents, _) = formed("part", image);
    let cut: Vec<(u32, String)> = vec![agents[0].clone(), agents[3].clone()];
    let cut_ids: Vec<u32> = cut.iter().map(|c| c.0).collect();
    let rest: Vec<u32> = (0..N as u32).filter(|i| !cut_ids.contains(i)).collect();
    let team_net = d.network("team");
    let ips: Vec<String> = cut.iter().map(|(_, c)| d.ip(c, "team")).collect();
    let before = now_ms();
    for (_, c) in &cut {
        docker(&["network", "disconnect", &team_net, c]).unwrap_or_else(|e| d.fail(&e));
    }
    let cut_done = now_ms();
    // A cut is a cut: each side sees only itself, although the world still has all six (their
    // physics links are intact), and the world keeps every robot live.
    let rest_agree = d.wait_membership("connected side", &rest, &rest, before, Duration::from_secs(30));
    // Both cut agents are off the team network, so each is alone: it sees only itself and
    // holds still (fewer than 2 live).
    let mut cut_agree = 0;
    for &i in &cut_ids {
        cut_agree = cut_agree.max(d.wait_membership("cut agent", &[i], &[i], before, Duration::from_secs(30)));
        d.wait_event("a cut agent holding still", Duration::from_secs(10), |e| {
            e["source"] == "agent"
                && e["id"].as_u64() == Some(i as u64)
                && e["kind"] == "hold-too-few-live"
                && e["unix_ms"].as_u64().unwrap_or(0) >= before
        });
    }
    let detected = d.first_dropping(&rest, &cut_ids, before).unwrap_or(rest_agree);
    let live_all = d.events().iter().rev().find(|e| e["kind"] == "live-set").map(|e| ids(&e["detail"]["live"]));
    assert_eq!(live_all, Some((0..N as u32).collect()), "the partition cut a physics link");
    // The connected side forms what it can: its sub-team heads for its places in the second
    // target (the world still counts all six live, so this is judged from the agents' reports).
    // Heal: same addresses back (a cable plugged in again), the full team re-forms.
    // The partition is healed as soon as both sides have re-formed.
    let healed_at = now_ms();
    for ((_, c), ip) in cut.iter().zip(&ips) {
        docker(&["network", "connect", "--ip", ip, &team_net, c]).unwrap_or_else(|e| d.fail(&e));
    }
    let all: Vec<u32> = (0..N as u32).collect();
    let healed = d.wait_membership("after the heal", &all, &all, healed_at, Duration::from_secs(60));
    let full = d.wait_formed("full team at the second target", &all, 1, before, Duration::from_secs(60));
    eprintln!(
        "measured: team-network cut of 2 agents (docker network disconnect took {} ms) → first \
         connected agent drops them {} ms, connected side agrees {} ms, each cut agent alone {} ms; \
         reconnect → all 6 agree {:.2} s; full team at target {:.2} s after the reconnect",
        cut_done - before,
        detected.saturating_sub(before),
        rest_agree.saturating_sub(before),
        cut_agree.saturating_sub(before),
        healed.saturating_sub(healed_at) as f64 / 1e3,
        full.saturating_sub(healed_at) as f64 / 1e3,
    );
}

/// The cuts of [`docker_cuts_longer_than_the_lease_heal`], `seconds:old|new` (the address
/// the cut agents come back with). The test's own are one cut longer than the lease of each
/// kind; `DEFORMO_HEAL_CASES=5:old,20:old,20:new,60:old,60:new` is the measurement set of
/// BENCHMARKS.md ("Healing"), kept out of the test for its 165 s of cuts.
fn heal_cases() -> Vec<(u64, bool)> {
    let spec = std::env::var("DEFORMO_HEAL_CASES").unwrap_or_else(|_| "20:old,20:new".into());
    spec.split(',').filter_map(|c| c.split_once(':')).filter_map(|(s, a)| Some((s.parse().ok()?, a == "new"))).collect()
}

/// Issue 11: a cut longer than Zenoh's lease closes the links, and Zenoh 1.10 never dials a
/// peer it learned by gossip again: a 20 s cut did not heal in 30 s. The agents re-dial the
/// peers they lost (`mission_net::redial`), each dial bounded by `--dial-timeout-ms`, and no
/// link's close blocks the process (`mission_net::linger`). A 20 s cut healed with the
/// agents' old addresses (a cable plugged in again), and one healed with new ones (a radio
/// back on another address: the agent opens a new session there): the whole team must agree
/// again within 10 s of the reconnect, measured from before the first `docker network
/// connect` (the goal, 5 s, and the medians are in BENCHMARKS.md, "Healing"); the times are
/// printed.
#[test]
fn docker_cuts_longer_than_the_lease_heal() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (d, agents, _) = formed("heal", image);
    let cut: Vec<(u32, String)> = vec![agents[1].clone(), agents[4].clone()];
    let cut_ids: Vec<u32> = cut.iter().map(|c| c.0).collect();
    let all: Vec<u32> = (0..N as u32).collect();
    let team_net = d.network("team");
    let mut fresh_ip = 200;
    let mut report = Vec::new();
    for (cut_s, new_address) in heal_cases() {
        let ips: Vec<String> = cut.iter().map(|(_, c)| d.ip(c, "team")).collect();
        let before = now_ms();
        for (_, c) in &cut {
            docker(&["network", "disconnect", &team_net, c]).unwrap_or_else(|e| d.fail(&e));
        }
        for &i in &cut_ids {
            d.wait_membership("cut agent alone", &[i], &[i], before, Duration::from_secs(30));
        }
        // The cut's length is the experiment: wait it out.
        std::thread::sleep(Duration::from_millis((before + cut_s * 1000).saturating_sub(now_ms())));
        let reconnect = now_ms();
        let connect_started = Instant::now();
        for ((_, c), ip) in cut.iter().zip(&ips) {
            let ip = if new_address {
                fresh_ip += 1;
                let prefix = ip.rsplit_once('.').map(|(p, _)| p.to_string()).unwrap_or_else(|| d.fail(ip));
                format!("{prefix}.{fresh_ip}")
            } else {
                ip.clone()
            };
            docker(&["network", "connect", "--ip", &ip, &team_net, c]).unwrap_or_else(|e| d.fail(&e));
        }
        let connect_s = connect_started.elapsed().as_secs_f64();
        let healed = d.wait_membership("after the reconnect", &all, &all, reconnect, Duration::from_secs(60));
        let heal_s = healed.saturating_sub(reconnect) as f64 / 1e3;
        let which = if new_address { "new" } else { "old" };
        eprintln!("measured: {cut_s} s team-network cut of 2 agents, {which} addresses → all 6 agree {heal_s:.2} s after the reconnect began (the two `docker network connect`s took {connect_s:.2} s)");
        report.push(format!("{cut_s}s/{which}: {heal_s:.2}s"));
        // With cases of its own (a measurement), every case is measured to its end.
        if heal_s > 10.0 && std::env::var_os("DEFORMO_HEAL_CASES").is_none() {
            d.fail(&format!("the team took {heal_s} s to re-form after a {cut_s} s cut ({which} addresses)"));
        }
    }
    eprintln!("measured heal times: {}", report.join(", "));
}

#[test]
fn docker_world_restart_keeps_its_records_and_agents_hold_then_resume() {
    let image = image_or_skip!();
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let (d, agents, reached) = formed("restart", image);
    let since = since_now();
    let stop_start = now_ms();
    d.compose(&["stop", "-t", "2", "world"]);
    // Every agent says it holds still: its own sensing stopped. Its log's timestamps tell when
    // it saw the world go (the world is not there to record it).
    let mut held = Vec::new();
    let ok = wait_until(Duration::from_secs(20), || {
        held = agents
            .iter()
            .filter(|(_, c)| container_log(c, Some(&since)).contains("hold-no-sensing"))
            .map(|a| a.0)
            .collect();
        held.len() == N
    });
    if !ok {
        d.fail(&format!("only agents {held:?} reported hold-no-sensing after the world stopped"));
    }
    let seen_down = |kind: &str| -> Vec<u64> {
        agents
            .iter()
            .filter_map(|(_, c)| {
                let log = container_log(c, Some(&since));
                let line = log.lines().find(|l| l.contains(&format!("kind=\"{kind}\"")))?.to_string();
                rfc3339_ms(line.split_whitespace().next()?)
            })
            .collect()
    };
    let down = seen_down("world-down");
    let held_at = seen_down("hold-no-sensing");
    let started = now_ms();
    d.compose(&["start", "world"]);
    let resumed = d.wait_event("world-resumed", Duration::from_secs(30), |e| e["kind"] == "world-resumed");
    let resumed_ms = resumed["unix_ms"].as_u64().unwrap();
    // The records before the stop are still there, and the team goes on to the second target.
    let first = d.events().into_iter().find(|e| e["kind"] == "target-reached").map(|e| e["unix_ms"].as_u64());
    assert_eq!(first, Some(Some(reached)), "the records of the first run were not kept");
    let all: Vec<u32> = (0..N as u32).collect();
    let full = d.wait_formed("second target after the restart", &all, 1, started, Duration::from_secs(60));
    eprintln!(
        "measured: `compose stop world` → every agent saw world-down within {} ms, held still within {} ms \
         ; `compose start world` → world resumed {:.2} s, team at the second target {:.2} s",
        down.iter().max().map_or(0, |t| t.saturating_sub(stop_start)),
        held_at.iter().max().map_or(0, |t| t.saturating_sub(stop_start)),
        resumed_ms.saturating_sub(started) as f64 / 1e3,
        full.saturating_sub(started) as f64 / 1e3,
    );
}

/// A `docker logs --since` value for "from now on".
fn since_now() -> String {
    let ms = now_ms();
    format!("{}.{:03}", ms / 1000, ms % 1000)
}

/// A container's log, stdout and stderr (the binaries log to stderr), since `since` if given.
fn container_log(container: &str, since: Option<&str>) -> String {
    let mut args = vec!["logs"];
    if let Some(s) = since {
        args.extend(["--since", s]);
    }
    args.push(container);
    run_both("docker", &args, &[], Duration::from_secs(20)).map(|(o, e)| o + &e).unwrap_or_default()
}
