//! The harness of the end-to-end tests: real binaries, one temporary directory, one team name
//! and one set of loopback ports per test, multicast scouting off, and a guard that kills every
//! process a test started — by its pid, even when the test fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ is inside the workspace").to_path_buf()
}

/// The directory holding the workspace's binaries, built once per test process.
///
/// A test cannot rely on another package's `CARGO_BIN_EXE_*`, so the harness asks cargo for
/// the workspace's binaries itself, with the cargo that runs the tests and into the same target
/// directory and profile. It asks with the README's own test command (`cargo test --workspace`,
/// `--no-run`): cargo resolves features per command line, and any other command (`cargo build
/// --workspace --bins` was used before) resolves them without the dev-dependencies and builds
/// zenoh and half the tree a second time. Under `cargo test --workspace` this is a no-op.
pub fn bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        // target/<profile>/deps/<test> → target/<profile>
        let profile_dir = exe.parent().and_then(Path::parent).expect("target/<profile>/deps").to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(workspace()).args(["test", "--workspace", "--no-run", "--quiet"]);
        if profile_dir.file_name().is_some_and(|n| n == "release") {
            cmd.arg("--release");
        }
        // Not the variables cargo sets for a test run (the package's CARGO_PKG_*, CARGO_MANIFEST_*,
        // its LD_LIBRARY_PATH …): the inner cargo must see the outer one's environment, or it
        // takes zenoh's fingerprint for stale and compiles it again (seen: four minutes).
        for (k, _) in std::env::vars_os() {
            let k = k.to_string_lossy();
            let cargo_set = ["CARGO_PKG_", "CARGO_MANIFEST_", "CARGO_BIN_", "CARGO_CRATE_", "CARGO_TARGET_TMPDIR"]
                .iter()
                .any(|p| k.starts_with(p));
            if cargo_set || k == "CARGO_PRIMARY_PACKAGE" || k == "OUT_DIR" || k == "LD_LIBRARY_PATH" {
                cmd.env_remove(k.as_ref());
            }
        }
        if let Some(target) = profile_dir.parent() {
            cmd.env("CARGO_TARGET_DIR", target);
        }
        // Its list of test executables is not ours to print.
        cmd.stdout(Stdio::null()).stderr(Stdio::piped());
        let out = cmd.output().expect("running cargo test --no-run for the binaries");
        assert!(
            out.status.success(),
            "cargo test --workspace --no-run failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        profile_dir
    })
}

/// Path of a workspace binary.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// A fresh directory for one test (left behind for inspection; it is under the system's
/// temporary directory).
pub fn test_dir(name: &str) -> PathBuf {
    static N: AtomicU32 = AtomicU32::new(0);
    let d = std::env::temp_dir().join(format!(
        "deformo-{name}-{}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed),
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_micros()).unwrap_or(0)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating the test directory");
    d
}

/// A team name no other test (or run) uses.
pub fn team(name: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("t-{name}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// `count` loopback ports the OS reports free right now.
pub fn ports(count: usize) -> Vec<u16> {
    let ls: Vec<std::net::TcpListener> =
        (0..count).map(|_| std::net::TcpListener::bind("127.0.0.1:0").expect("a free port")).collect();
    ls.iter().map(|l| l.local_addr().expect("bound").port()).collect()
}

/// A shipped mission (a file under `missions/`) named `team`, its `[world]` replaced by the
/// keys of `world` (the body of a `[world]` table), its `[[fault]]` list kept.
pub fn mission_for(base: &str, team: &str, world: &str) -> mission::Mission {
    let m = mission::Mission::load(&workspace().join("missions").join(base)).expect("shipped mission");
    m.with_name(team).and_then(|m| m.with_world_toml(world)).unwrap_or_else(|e| panic!("test mission: {e}"))
}

/// A mission file for a test: [`mission_for`] written into `dir`.
pub fn mission_file(dir: &Path, base: &str, team: &str, world: &str) -> PathBuf {
    write_mission(dir, &mission_for(base, team, world))
}

/// Writes `m` as `DIR/<name>.toml`.
pub fn write_mission(dir: &Path, m: &mission::Mission) -> PathBuf {
    let path = dir.join(format!("{}.toml", m.name));
    std::fs::write(&path, m.to_toml()).expect("writing the mission");
    path
}

/// A spawned process that is killed (SIGKILL, by its pid) when dropped.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
    pub cmdline: String,
}

impl Proc {
    /// Starts `program args…` with a scrubbed environment, output into `log`.
    pub fn spawn(name: &str, program: &Path, args: &[String], log: PathBuf) -> Proc {
        let file = std::fs::File::create(&log).expect("log file");
        let child = Command::new(program)
            .args(args)
            .env_clear()
            .env("PATH", std::env::var("PATH").unwrap_or_default())
            .env("RUST_LOG", "info,zenoh=warn")
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("log file"))
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", program.display()));
        Proc { name: name.into(), child, log, cmdline: format!("{} {}", program.display(), args.join(" ")) }
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Waits for the process to end, up to `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::park_timeout(Duration::from_millis(20));
        }
    }

    /// The process's output so far.
    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Sends a signal by pid (only to a process this test started and has not reaped).
    pub fn signal(&self, sig: &str) {
        let _ = Command::new("kill").args([&format!("-{sig}"), &self.pid().to_string()]).status();
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Every process of a test, for the failure message.
pub struct Procs(pub Vec<Proc>);

impl Procs {
    /// The command lines and the last lines of every process's output.
    pub fn report(&self) -> String {
        let mut s = String::new();
        for p in &self.0 {
            let out = p.output();
            let lines: Vec<&str> = out.lines().collect();
            let tail = lines[lines.len().saturating_sub(25)..].join("\n");
            s.push_str(&format!("\n----- {} (pid {}): {}\n{tail}\n", p.name, p.pid(), p.cmdline));
        }
        s
    }
}

/// Polls `cond` every 20 ms until it holds or `timeout` passes; returns whether it held.
pub fn wait_until(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if cond() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::park_timeout(Duration::from_millis(20));
    }
}

/// The Zenoh arguments of a process listening on `listen` and connecting to `connect`.
pub fn zenoh_args(listen: u16, connect: Option<u16>) -> Vec<String> {
    let mut a = vec!["--listen".into(), format!("tcp/127.0.0.1:{listen}"), "--no-multicast-scouting".into()];
    if let Some(c) = connect {
        a.push("--connect".into());
        a.push(format!("tcp/127.0.0.1:{c}"));
    }
    a
}

/// Reads a record CSV file (`trajectory.csv`, `metrics.csv`, `object.csv`, …) into its header
/// and rows of numbers, with the records' own reader (`sim_world::records::read`): a torn last line
/// is left out, anything else the writer would not write fails the test, naming file and line.
pub fn read_csv(path: &Path) -> (String, Vec<Vec<f64>>) {
    sim_world::records::read::Table::read_all(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// The arguments of `mission run FILE --out OUT` followed by `extra`.
pub fn run_args(file: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let head = ["run".to_string(), file.display().to_string(), "--out".into(), out.display().to_string()];
    head.into_iter().chain(extra.iter().map(|a| a.to_string())).collect()
}

/// Reads a JSON file.
pub fn read_json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// Runs a command to completion with a timeout (killing it past that), returning its status
/// and combined output.
pub fn run_to_end(name: &str, program: &Path, args: &[String], dir: &Path, timeout: Duration) -> (ExitStatus, String) {
    let mut p = Proc::spawn(name, program, args, dir.join(format!("{name}.log")));
    match p.wait_timeout(timeout) {
        Some(st) => (st, p.output()),
        None => panic!("{name} did not finish within {timeout:?}: {}\n{}", p.cmdline, p.output()),
    }
}

/// Starts a world and N agents by hand (so tests control order and arguments).
pub struct Team {
    pub procs: Procs,
    pub world_port: u16,
    pub agent_ports: Vec<u16>,
    pub file: std::path::PathBuf,
    pub out: std::path::PathBuf,
    pub dir: std::path::PathBuf,
    pub team: String,
}

impl Team {
    pub fn new(name: &str, base: &str, world: &str, n: usize) -> Team {
        let dir = test_dir(name);
        let team = team(name);
        let file = mission_file(&dir, base, &team, world);
        let p = ports(n + 1);
        Team {
            procs: Procs(Vec::new()),
            world_port: p[0],
            agent_ports: p[1..].to_vec(),
            out: dir.join("out"),
            file,
            dir,
            team,
        }
    }

    pub fn world(&mut self, extra: &[&str]) {
        let mut args = vec![self.file.display().to_string(), "--out".into(), self.out.display().to_string()];
        args.extend(extra.iter().map(|s| s.to_string()));
        args.extend(zenoh_args(self.world_port, None));
        let log = self.dir.join("world.log");
        self.procs.0.push(Proc::spawn("world", &bin("sim-world"), &args, log));
    }

    pub fn agent(&mut self, id: usize) {
        let port = self.agent_ports[id];
        self.agent_with(&format!("agent {id}"), &id.to_string(), port);
    }

    /// Starts an agent with `--id ID_ARG` (a number or `auto`) listening on `port`.
    pub fn agent_with(&mut self, name: &str, id_arg: &str, port: u16) {
        let mut args = vec!["--team".into(), self.team.clone(), "--id".into(), id_arg.into()];
        args.extend(zenoh_args(port, Some(self.world_port)));
        let log = self.dir.join(format!("{}.log", name.replace(' ', "-")));
        self.procs.0.push(Proc::spawn(name, &bin("agent"), &args, log));
    }

    /// The process named `name`.
    pub fn proc(&mut self, name: &str) -> &mut Proc {
        self.procs.0.iter_mut().find(|p| p.name == name).unwrap_or_else(|| panic!("no process {name}"))
    }

    /// Waits for the world (procs[0] must be it) to end and returns its summary.
    pub fn finish(&mut self, timeout: Duration) -> serde_json::Value {
        let w = self.proc("world");
        let st = w.wait_timeout(timeout);
        let report = self.procs.report();
        let st = st.unwrap_or_else(|| panic!("the world did not finish within {timeout:?}{report}"));
        assert!(st.code().is_some(), "the world crashed: {st}{report}");
        let s = read_json(&self.out.join("summary.json"));
        assert!(s["converged"].as_bool() == Some(true), "the team did not reach its targets: {s:#}{report}");
        s
    }
}

/// The peer's Python, from `tests/peer/setup.sh` (a venv under target/ with the pinned
/// package; installed from PyPI on first use). No Python or no PyPI is a failure, not a skip.
pub fn peer_python() -> PathBuf {
    let out = std::process::Command::new(workspace().join("tests/peer/setup.sh"))
        .output()
        .unwrap_or_else(|e| panic!("running tests/peer/setup.sh: {e}"));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "tests/peer/setup.sh failed: {}", String::from_utf8_lossy(&out.stderr));
    PathBuf::from(text.lines().last().expect("setup.sh prints the venv's python").trim())
}

/// `count` consecutive loopback ports that are free right now (`mission run --base-port`).
pub fn consecutive_ports(count: u16) -> u16 {
    for _ in 0..200 {
        let base = ports(1)[0];
        if base.checked_add(count).is_none() {
            continue;
        }
        let held: Vec<_> =
            (base..base + count).map_while(|p| std::net::TcpListener::bind(("127.0.0.1", p)).ok()).collect();
        if held.len() == count as usize {
            return base;
        }
    }
    panic!("no {count} consecutive free loopback ports");
}

/// A run's `events.jsonl` through the records reader (none if there is no file; a torn last
/// line is left out, as the reader leaves it).
pub fn events(out: &Path) -> Vec<mission::event::EventRecord> {
    let path = out.join(sim_world::records::write::EVENTS);
    let e = sim_world::records::read::Events::read(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    e.records().cloned().collect()
}

/// Membership as each agent saw it: agent id → the member lists it computed with, in order.
pub fn memberships(events: &[mission::event::EventRecord]) -> std::collections::BTreeMap<u32, Vec<Vec<u32>>> {
    let mut m: std::collections::BTreeMap<u32, Vec<Vec<u32>>> = Default::default();
    for e in events {
        if let (Some(id), mission::event::Event::Membership { members, .. }) = (e.id, &e.event) {
            m.entry(id).or_default().push(members.clone());
        }
    }
    m
}
