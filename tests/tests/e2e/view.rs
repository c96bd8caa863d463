//! The web view (issue 13) in a real browser: `mission run --view` and `mission view DIR` are
//! opened in headless Chromium (Debian's `chromium`; `tests/browser/setup.sh` installs it
//! where it is missing and we are root), and what the page says it draws — its `#state` — is
//! checked against the run's own records: the true positions of the tick it shows, the ghost
//! of the target computed independently, who is live and who the watchdog stopped. The event
//! stream is read as a browser's EventSource reads it, across a world that is killed and
//! resumed. Screenshots are kept under `target/test-artefacts/view/`.
//!
//! Headless Chromium writes the DOM and the screenshot once the page has loaded, and never
//! waits for an event stream (one open stream stops its virtual clock): the page is sent with
//! the state it opens with and draws it at once; what follows arrives as server-sent events,
//! which the tests here read over TCP.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use deformo_tests::*;
use serde_json::Value;

/// One team at a time in this file: each is eight processes on a 2-core machine, and the
/// pages are checked against timings of theirs.
static TEAM: Mutex<()> = Mutex::new(());

fn one_team() -> std::sync::MutexGuard<'static, ()> {
    TEAM.lock().unwrap_or_else(|p| p.into_inner())
}

/// Headless Chromium, found or installed by `tests/browser/setup.sh`; `None` when there is
/// none and none can be installed.
fn chromium() -> Option<&'static Path> {
    static B: OnceLock<Option<PathBuf>> = OnceLock::new();
    B.get_or_init(|| {
        let out = Command::new(workspace().join("tests/browser/setup.sh")).stdin(Stdio::null()).output().ok()?;
        if !out.status.success() {
            eprintln!("tests/browser/setup.sh: {}", String::from_utf8_lossy(&out.stderr).trim());
            return None;
        }
        let path = PathBuf::from(String::from_utf8_lossy(&out.stdout).lines().last()?.trim());
        path.is_file().then_some(path)
    })
    .as_deref()
}

/// Where the screenshots are kept: `target/test-artefacts/view/`.
fn artefacts() -> PathBuf {
    let d = bin_dir().parent().expect("target/").join("test-artefacts").join("view");
    std::fs::create_dir_all(&d).expect("creating the artefacts directory");
    d
}

/// Runs headless Chromium on `url` with `what` (`--dump-dom` or `--screenshot=FILE`), in a
/// profile of its own, killed (by pid, with the harness's guard) past a deadline; returns its
/// standard output.
fn browse(browser: &Path, dir: &Path, url: &str, what: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let k = N.fetch_add(1, Ordering::Relaxed);
    let (out_path, log) = (dir.join(format!("chromium-{k}.out")), dir.join(format!("chromium-{k}.log")));
    let args: Vec<String> = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--hide-scrollbars",
        "--window-size=1400,900",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([
        format!("--user-data-dir={}", dir.join(format!("chromium-profile-{k}")).display()),
        what.into(),
        url.into(),
    ])
    .collect();
    let child = Command::new(browser)
        .args(&args)
        .env_clear()
        .env("PATH", std::env::var("PATH").unwrap_or_default())
        .env("HOME", dir)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out_path).expect("chromium output file"))
        .stderr(std::fs::File::create(&log).expect("chromium log file"))
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", browser.display()));
    let mut p =
        Proc { name: "chromium".into(), child, log, cmdline: format!("{} {}", browser.display(), args.join(" ")) };
    let st = p.wait_timeout(Duration::from_secs(90));
    let st = st.unwrap_or_else(|| panic!("chromium did not finish within 90 s: {}\n{}", p.cmdline, p.output()));
    assert!(st.success(), "chromium failed ({st}): {}\n{}", p.cmdline, p.output());
    std::fs::read_to_string(&out_path).unwrap_or_default()
}

/// The page's `#state`: what it says it draws.
fn page_state(dom: &str) -> Value {
    let open = "<script id=\"state\" type=\"application/json\">";
    let start = dom.find(open).unwrap_or_else(|| panic!("no #state in the page:\n{dom}")) + open.len();
    let len = dom[start..].find("</script>").expect("#state closes");
    serde_json::from_str(&dom[start..start + len]).unwrap_or_else(|e| panic!("#state is not JSON: {e}\n{dom}"))
}

/// A screenshot of `url`, kept as `target/test-artefacts/view/NAME`.
fn screenshot(browser: &Path, dir: &Path, url: &str, name: &str) -> PathBuf {
    let shot = artefacts().join(name);
    let _ = std::fs::remove_file(&shot);
    browse(browser, dir, url, &format!("--screenshot={}", shot.display()));
    let size = std::fs::metadata(&shot).map(|m| m.len()).unwrap_or(0);
    // A blank 1400×900 PNG is a few kB; the scene, plots and timeline make it far larger.
    assert!(size > 30_000, "{} is {size} bytes: did the page draw?", shot.display());
    println!("screenshot: {}", shot.display());
    shot
}

/// `GET path` on `addr`; the body of a 200 answer.
fn http_get(addr: &str, path: &str) -> Option<String> {
    let mut s = TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").ok()?;
    let mut text = String::new();
    s.read_to_string(&mut text).ok()?;
    let (head, body) = text.split_once("\r\n\r\n")?;
    head.starts_with("HTTP/1.1 200").then(|| body.to_string())
}

/// The live view's state (`/state.json`), once it answers.
fn live_state(addr: &str) -> Option<Value> {
    serde_json::from_str(&http_get(addr, "/state.json")?).ok()
}

/// Reads the event stream `/events` as EventSource does, until `done` says so of the frames
/// so far or `timeout` passes; returns the frames (`event: frame`).
fn follow_frames(addr: &str, timeout: Duration, mut done: impl FnMut(&[Value]) -> bool) -> Vec<Value> {
    let mut s = TcpStream::connect(addr).expect("connecting to the view");
    s.set_read_timeout(Some(Duration::from_millis(500))).unwrap();
    write!(s, "GET /events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n").unwrap();
    let mut r = BufReader::new(s);
    let (mut frames, mut event, mut line) = (Vec::new(), String::new(), String::new());
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline && !done(&frames) {
        line.clear();
        match r.read_line(&mut line) {
            Ok(0) => break,
            Ok(_) => {}
            Err(_) => continue, // the read timeout: look at the deadline
        }
        if let Some(e) = line.strip_prefix("event: ") {
            event = e.trim().to_string();
        } else if let Some(d) = line.strip_prefix("data: ") {
            if event == "frame" {
                frames.push(serde_json::from_str(d).expect("a frame is JSON"));
            }
        }
    }
    frames
}

/// trajectory.csv's sample `tick`: (t, [x, y, z] per robot).
fn sample(rows: &[Vec<f64>], n: usize, tick: u64) -> (f64, Vec<[f64; 3]>) {
    let group = rows
        .get(tick as usize * n..(tick as usize + 1) * n)
        .unwrap_or_else(|| panic!("trajectory.csv has {} samples, the page showed tick {tick}", rows.len() / n));
    let q = group
        .iter()
        .enumerate()
        .map(|(i, r)| {
            assert_eq!(r[1] as usize, i, "trajectory.csv: robots out of order at tick {tick}");
            [r[2], r[3], r.get(4).copied().unwrap_or(0.0)]
        })
        .collect();
    (group[0][0], q)
}

fn points(v: &Value) -> Vec<[f64; 3]> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list of points: {v}"))
        .iter()
        .map(|p| {
            let c: Vec<f64> = p.as_array().expect("a point").iter().map(|x| x.as_f64().expect("a number")).collect();
            [c[0], c[1], c[2]]
        })
        .collect()
}

/// The positions a page or frame shows for `tick` are trajectory.csv's for that tick: the
/// world's true positions, to full precision (JSON carries an f64 exactly).
fn assert_true_positions(shown: &Value, rows: &[Vec<f64>], n: usize, what: &str) {
    let tick = shown["tick"].as_u64().unwrap_or_else(|| panic!("{what}: no tick in {shown}"));
    let (t, q) = sample(rows, n, tick);
    let st = shown["t"].as_f64().expect("t");
    assert!((st - t).abs() <= 1e-9, "{what}: tick {tick} shown at t = {st}, recorded at t = {t}");
    let p = points(&shown["positions"]);
    assert_eq!(p.len(), n, "{what}: {} positions for {n} robots", p.len());
    for (i, (a, b)) in p.iter().zip(&q).enumerate() {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-9, "{what}: robot {i} at tick {tick}: shown {a:?}, recorded {b:?}");
        }
    }
}

/// The ghost is c + s R(θ) (C_i − c̄), computed here by hand for a 2D mission's target.
fn assert_ghost(shown: &Value, m: &mission::Mission, target: usize) {
    let tg = &m.targets[target].target;
    let n = m.n() as f64;
    let (cx, cy) = (m.shape.iter().map(|p| p.x).sum::<f64>() / n, m.shape.iter().map(|p| p.y).sum::<f64>() / n);
    let (c, s) = (tg.theta.cos(), tg.theta.sin());
    let g = points(&shown["ghost"]);
    assert_eq!(g.len(), m.n());
    for (i, (p, want)) in g.iter().zip(&m.shape).enumerate() {
        let (dx, dy) = (want.x - cx, want.y - cy);
        let x = tg.centroid.x + tg.scale * (c * dx - s * dy);
        let y = tg.centroid.y + tg.scale * (s * dx + c * dy);
        assert!(
            (p[0] - x).abs() < 1e-9 && (p[1] - y).abs() < 1e-9 && p[2] == 0.0,
            "ghost {i}: {p:?}, want ({x}, {y}, 0)"
        );
    }
}

fn ids(v: &Value) -> Vec<u64> {
    v.as_array().map(|a| a.iter().filter_map(Value::as_u64).collect()).unwrap_or_default()
}

/// Who was live and whom the watchdog had stopped at simulated time `t`, read here from
/// events.jsonl (the world's `live-set`, `watchdog-stop` and `watchdog-resume` lines); `None`
/// when such a line is within 50 ms of `t`, where a frame and a line of the same moment may
/// fall either side.
fn membership_at(out: &Path, n: usize, t: f64) -> Option<(Vec<u64>, Vec<u64>)> {
    let text = std::fs::read_to_string(out.join("events.jsonl")).expect("events.jsonl");
    let (mut live, mut stopped): (Vec<u64>, Vec<u64>) = ((0..n as u64).collect(), Vec::new());
    for e in text.lines().filter_map(|l| serde_json::from_str::<Value>(l).ok()) {
        let (Some(te), Some(kind)) = (e["t"].as_f64(), e["kind"].as_str()) else { continue };
        if !matches!(kind, "live-set" | "watchdog-stop" | "watchdog-resume") || e["source"] != "world" {
            continue;
        }
        if (te - t).abs() < 0.05 {
            return None;
        }
        if te > t {
            continue;
        }
        match (kind, e["id"].as_u64()) {
            ("live-set", _) => live = ids(&e["detail"]["live"]),
            ("watchdog-stop", Some(i)) if !stopped.contains(&i) => stopped.push(i),
            ("watchdog-resume", Some(i)) => stopped.retain(|&s| s != i),
            _ => {}
        }
    }
    stopped.sort_unstable();
    Some((live, stopped))
}

/// The live and stopped robots shown are the records' at the time shown.
fn assert_membership(shown: &Value, out: &Path, n: usize, what: &str) {
    let t = shown["t"].as_f64().expect("t");
    match membership_at(out, n, t) {
        Some((live, stopped)) => {
            assert_eq!(ids(&shown["live"]), live, "{what}: live robots at t = {t}");
            assert_eq!(ids(&shown["stopped"]), stopped, "{what}: stopped robots at t = {t}");
        }
        None => println!("{what}: a membership change within 50 ms of t = {t}; live and stopped not compared"),
    }
}

/// `mission run --view`: while the run goes on, the page shows the true positions of a tick
/// past the start (the robots have moved), the target's ghost, every robot live; the event
/// stream brings frames of later ticks, each the true positions of its tick.
#[test]
fn the_live_page_shows_the_true_positions_of_the_tick_it_shows() {
    let Some(browser) = chromium() else {
        println!("skipped: no chromium");
        return;
    };
    let _one = one_team();
    let dir = test_dir("view-live");
    let team = team("view-live");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 12.0");
    let m = mission::Mission::load(&file).unwrap();
    let out = dir.join("run");
    let addr = format!("127.0.0.1:{}", ports(1)[0]);
    let args = run_args(&file, &out, &["--full-duration", "--quiet", "--view", &addr]);
    let mut procs = Procs(vec![Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"))]);
    let moved = wait_until(Duration::from_secs(60), || {
        live_state(&addr).is_some_and(|s| s["latest"]["t"].as_f64().is_some_and(|t| t > 1.5))
    });
    assert!(moved, "the view showed no frame past t = 1.5 s within 60 s{}", procs.report());
    let url = format!("http://{addr}/");
    let shown = page_state(&browse(browser, &dir, &url, "--dump-dom"));
    let streamed = follow_frames(&addr, Duration::from_secs(20), |f| f.len() >= 3);
    screenshot(browser, &dir, &url, "live.png");
    let st = procs.0[0].wait_timeout(Duration::from_secs(90));
    let report = procs.report();
    let st = st.unwrap_or_else(|| panic!("mission run did not end{report}"));
    assert_eq!(st.code(), Some(0), "mission run failed{report}");
    assert!(procs.0[0].output().contains(&format!("view: {url}")), "the URL was not printed{report}");

    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    assert_eq!(shown["mode"], "live");
    assert!(shown["t"].as_f64().unwrap() > 1.5, "{shown}");
    assert_true_positions(&shown, &rows, m.n(), "the page");
    assert_ghost(&shown, &m, 0);
    assert_eq!(shown["target"], 0);
    assert_membership(&shown, &out, m.n(), "the page");
    assert!(streamed.len() >= 3, "the event stream brought {} frames in 20 s{report}", streamed.len());
    for f in &streamed {
        assert_true_positions(f, &rows, m.n(), "a streamed frame");
    }
    assert!(streamed.windows(2).all(|w| w[1]["tick"].as_u64() > w[0]["tick"].as_u64()), "ticks go forward");
    assert!(streamed[0]["tick"].as_u64() >= shown["tick"].as_u64(), "the stream starts from the page's state");
}

/// A world killed and resumed during `mission run --view`: one event stream, opened before,
/// brings the frames of both worlds (the view keeps its subscription; the resumed world is a
/// new epoch), the resumed one's being the true positions of their ticks; a page opened after
/// shows the new epoch with its world up.
#[test]
fn the_view_follows_a_world_that_is_killed_and_resumed() {
    let Some(browser) = chromium() else {
        println!("skipped: no chromium");
        return;
    };
    let _one = one_team();
    let dir = test_dir("view-resume");
    let team = team("view-resume");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 12.0");
    let n = mission::Mission::load(&file).unwrap().n();
    let out = dir.join("run");
    let addr = format!("127.0.0.1:{}", ports(1)[0]);
    let faults = ["--fault", "kill-world@2s", "--fault", "resume-world@4s"];
    let mut args = run_args(&file, &out, &["--full-duration", "--quiet", "--view", &addr]);
    args.extend(faults.iter().map(|s| s.to_string()));
    let mut procs = Procs(vec![Proc::spawn("mission run", &bin("mission"), &args, dir.join("run.log"))]);
    let up = wait_until(Duration::from_secs(60), || live_state(&addr).is_some_and(|s| !s["latest"].is_null()));
    assert!(up, "the view showed no frame within 60 s{}", procs.report());
    let epochs = |f: &[Value]| {
        let mut e: Vec<u64> = f.iter().filter_map(|x| x["epoch"].as_u64()).collect();
        e.dedup();
        e
    };
    // Until five frames of the resumed world have come.
    let frames = follow_frames(&addr, Duration::from_secs(60), |f| {
        let e = epochs(f);
        e.len() >= 2 && f.iter().filter(|x| x["epoch"].as_u64() == e.last().copied()).count() >= 5
    });
    let shown = page_state(&browse(browser, &dir, &format!("http://{addr}/"), "--dump-dom"));
    let st = procs.0[0].wait_timeout(Duration::from_secs(90));
    let report = procs.report();
    assert!(st.is_some_and(|s| s.code().is_some()), "mission run did not end{report}");
    let seen = epochs(&frames);
    assert_eq!(seen.len(), 2, "epochs seen on one stream: {seen:?}{report}");
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    let resumed: Vec<&Value> = frames.iter().filter(|f| f["epoch"].as_u64() == Some(seen[1])).collect();
    assert!(resumed.len() >= 3, "{} frames of the resumed world{report}", resumed.len());
    for f in resumed {
        assert_true_positions(f, &rows, n, "a frame of the resumed world");
    }
    assert_eq!(shown["epoch"].as_u64(), Some(seen[1]), "{shown}");
    assert_true_positions(&shown, &rows, n, "the page after the resume");
}

/// `mission view --team` joins a running team from outside (here through the run's router):
/// it fetches the mission from the world and follows the frames, the true positions of their
/// ticks; it needs no browser.
#[test]
fn a_standalone_observer_fetches_the_mission_and_follows_the_team() {
    let _one = one_team();
    let dir = test_dir("view-observer");
    let team = team("view-observer");
    let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 8.0");
    let n = mission::Mission::load(&file).unwrap().n();
    let out = dir.join("run");
    let base = consecutive_ports(n as u16 + 1);
    let addr = format!("127.0.0.1:{}", ports(1)[0]);
    let run = run_args(&file, &out, &["--full-duration", "--quiet", "--base-port", &base.to_string()]);
    let view = ["view", "--team", &team, "-e", &format!("tcp/127.0.0.1:{base}"), "--addr", &addr].map(String::from);
    let mut procs = Procs(vec![
        Proc::spawn("mission run", &bin("mission"), &run, dir.join("run.log")),
        Proc::spawn("mission view", &bin("mission"), &view, dir.join("view.log")),
    ]);
    let mut shown = Value::Null;
    let followed = wait_until(Duration::from_secs(60), || {
        shown = live_state(&addr).unwrap_or_default();
        shown["latest"]["t"].as_f64().is_some_and(|t| t > 2.0)
    });
    assert!(followed, "the observer showed no frame past t = 2 s within 60 s: {shown}{}", procs.report());
    assert_eq!(shown["scene"]["n"].as_u64(), Some(n as u64), "the fetched mission: {}", shown["scene"]);
    let st = procs.0[0].wait_timeout(Duration::from_secs(90));
    assert!(st.is_some_and(|s| s.code().is_some()), "mission run did not end{}", procs.report());
    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    assert_true_positions(&shown["latest"], &rows, n, "the observer's latest frame");
    for f in shown["frames"].as_array().expect("a history") {
        assert_true_positions(f, &rows, n, "a frame of the observer's history");
    }
    procs.0[1].signal("TERM");
    let st = procs.0[1].wait_timeout(Duration::from_secs(10));
    assert_eq!(st.and_then(|s| s.code()), Some(0), "mission view on SIGTERM{}", procs.report());
}

/// `mission view OUT` serving, and its address.
fn serve_replay(dir: &Path, out: &Path) -> (Proc, String) {
    let addr = format!("127.0.0.1:{}", ports(1)[0]);
    let args = vec!["view".to_string(), out.display().to_string(), "--addr".into(), addr.clone()];
    let view = Proc::spawn("mission view", &bin("mission"), &args, dir.join("view.log"));
    let served = wait_until(Duration::from_secs(30), || http_get(&addr, "/").is_some());
    assert!(served, "mission view did not serve its page within 30 s: {}", view.output());
    (view, addr)
}

/// `mission view DIR` of a run where robot 2 was killed: at `?t=4`, two seconds after the
/// kill, the page shows the true positions of the sample it stands on (the last at or before
/// t = 4 s), robot 2 out of the live sub-team and stopped by the watchdog, and the fault on
/// its timeline; Ctrl-C ends it with status 0.
#[test]
fn a_replay_opens_at_the_chosen_time_with_who_was_live_and_stopped() {
    let Some(browser) = chromium() else {
        println!("skipped: no chromium");
        return;
    };
    let dir = test_dir("view-replay");
    let out = dir.join("run");
    {
        let _one = one_team();
        let team = team("view-replay");
        let file = mission_file(&dir, "hexagon.toml", &team, "duration_s = 6.0");
        let args = run_args(&file, &out, &["--full-duration", "--quiet", "--fault", "kill:2@2s"]);
        let (st, said) = run_to_end("run", &bin("mission"), &args, &dir, Duration::from_secs(90));
        assert!(st.code().is_some(), "mission run crashed: {said}");
    }
    let m = mission::Mission::load(&out.join("mission.toml")).unwrap();
    let (mut view, addr) = serve_replay(&dir, &out);
    let url = format!("http://{addr}/?t=4");
    let shown = page_state(&browse(browser, &dir, &url, "--dump-dom"));
    screenshot(browser, &dir, &url, "replay.png");
    view.signal("INT");
    let st = view.wait_timeout(Duration::from_secs(10));
    assert_eq!(st.and_then(|s| s.code()), Some(0), "mission view on SIGINT: {}", view.output());

    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    assert_eq!(shown["mode"], "replay");
    let t = shown["t"].as_f64().unwrap();
    assert!(t <= 4.0 + 1e-9 && t > 4.0 - 2.0 / m.rate_hz, "opened at t = {t} for ?t=4");
    assert_true_positions(&shown, &rows, m.n(), "the replay");
    assert_ghost(&shown, &m, 0);
    assert!(!ids(&shown["live"]).contains(&2), "robot 2 was killed at 2 s, still live at 4 s: {shown}");
    assert!(ids(&shown["stopped"]).contains(&2), "robot 2 was killed at 2 s, not stopped at 4 s: {shown}");
    assert_membership(&shown, &out, m.n(), "the replay");
    assert!(shown["events"].as_u64().unwrap() >= 2, "the timeline is empty: {shown}");
}

/// Robots with bodies (issue 31), the filter off: `mission view` of a run that made contact
/// shows, at a time two bodies overlap, each body around its robot, the pair in contact (as the
/// world's `contact` events say) and the smallest gap `metrics.csv` has for that tick; later,
/// when they have parted, none.
#[test]
fn a_replay_shows_the_bodies_the_pairs_in_contact_and_the_smallest_gap() {
    let Some(browser) = chromium() else {
        println!("skipped: no chromium");
        return;
    };
    let dir = test_dir("view-contact");
    let out = dir.join("run");
    let text = std::fs::read_to_string(workspace().join("missions/hexagon-lineup.toml")).unwrap();
    let file = dir.join("lineup-off.toml");
    std::fs::write(&file, text.replace("radius_m = 0.2\n", "radius_m = 0.2\nenabled = false\n")).unwrap();
    let args: Vec<String> =
        ["simulate", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--free-running"].map(String::from).into();
    let (st, said) = run_to_end("simulate", &bin("mission"), &args, &dir, Duration::from_secs(120));
    assert_eq!(st.code(), Some(1), "a run with contact fails: {said}");
    assert!(said.contains("CONTACT"), "{said}");
    assert!(said.contains("safety filter OFF (enabled = false)"), "{said}");
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["safety"], "off", "the records say the robots were unprotected: {summary:#}");
    let events: Vec<Value> = std::fs::read_to_string(out.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // The pairs touching at time t, from the events.
    let touching_at = |t: f64| {
        let mut pairs: Vec<[u64; 2]> = Vec::new();
        for e in events.iter().filter(|e| e["t"].as_f64().is_some_and(|et| et <= t + 1e-9)) {
            let pair = [e["detail"]["a"].as_u64().unwrap_or(0), e["detail"]["b"].as_u64().unwrap_or(0)];
            match e["kind"].as_str() {
                Some("contact") => pairs.push(pair),
                Some("parted") => pairs.retain(|p| *p != pair),
                _ => {}
            }
        }
        pairs.sort();
        pairs
    };
    // Midway through the first contact (a long replay keeps every stride-th sample only).
    let first = events.iter().find(|e| e["kind"] == "contact").expect("a contact event");
    let parted = events.iter().find(|e| {
        e["kind"] == "parted" && e["detail"]["a"] == first["detail"]["a"] && e["detail"]["b"] == first["detail"]["b"]
    });
    let (t0, t1) = (first["t"].as_f64().unwrap(), parted.expect("the pair parted")["t"].as_f64().unwrap());
    assert!(t1 - t0 > 0.025, "a contact over several samples: {t0} to {t1}");
    let t_contact = (t0 + t1) / 2.0;
    assert!(!touching_at(t_contact).is_empty());
    let m = mission::Mission::load(&out.join("mission.toml")).unwrap();
    let (mut view, addr) = serve_replay(&dir, &out);
    let url = format!("http://{addr}/?t={t_contact}");
    let shown = page_state(&browse(browser, &dir, &url, "--dump-dom"));
    screenshot(browser, &dir, &url, "contact.png");
    // Half a second after the last pair parted.
    let t_late =
        events.iter().filter(|e| e["kind"] == "parted").filter_map(|e| e["t"].as_f64()).fold(0.0, f64::max) + 0.5;
    let late = page_state(&browse(browser, &dir, &format!("http://{addr}/?t={t_late}"), "--dump-dom"));
    view.signal("INT");
    let _ = view.wait_timeout(Duration::from_secs(10));

    let (_, rows) = read_csv(&out.join("trajectory.csv"));
    let (_, metrics) = read_csv(&out.join("metrics.csv"));
    for (page, what) in [(&shown, "at the contact"), (&late, "after the last parting")] {
        let t = page["t"].as_f64().unwrap();
        let tick = page["tick"].as_u64().unwrap() as usize;
        assert_true_positions(page, &rows, m.n(), what);
        // Holonomic bodies are around the positions, of the mission's radius.
        assert_eq!(points(&page["bodies"]), points(&page["positions"]), "{what}");
        assert_eq!(page["body_radius"], 0.2, "{what}");
        let pairs: Vec<[u64; 2]> = page["touching"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_u64().unwrap(), p[1].as_u64().unwrap()])
            .collect();
        assert_eq!(pairs, touching_at(t), "{what}: the pairs in contact at t = {t}");
        let row = &metrics[tick];
        assert!((row[0] - t).abs() < 1e-9, "{what}: metrics row {tick} is t = {}", row[0]);
        // A long replay keeps every stride-th sample, each with the smallest gap of the
        // metrics.csv rows since the previous one kept.
        let frames = page["frames"].as_u64().unwrap() as usize;
        assert_eq!(page["gap_plotted"].as_u64(), Some(frames as u64), "{what}: every kept sample's gap plotted");
        let stride = metrics.len().div_ceil(frames);
        let gap = page["min_gap"].as_f64().unwrap();
        let window = |j: usize| metrics[tick + 1 - j..=tick].iter().map(|r| r[6]).fold(f64::INFINITY, f64::min);
        assert!(
            (1..=stride.min(tick + 1)).any(|j| window(j) == gap),
            "{what}: the page's gap {gap} is no window's of metrics.csv before tick {tick} (row {})",
            row[6]
        );
    }
    assert!(shown["min_gap"].as_f64().unwrap() < 0.0, "overlapping at the contact: {shown}");
    assert!(late["min_gap"].as_f64().unwrap() > 0.0 && late["touching"] == serde_json::json!([]), "{late}");
}

/// Bad input is named and refused with status 2, before anything starts: a directory without
/// records, a malformed address, a taken port (for `mission view` and `mission run --view`).
#[test]
fn bad_input_is_refused_with_status_2_naming_it() {
    let dir = test_dir("view-bad");
    let mission = bin("mission");
    let view = |args: &[&str], name: &str| {
        let a: Vec<String> = std::iter::once("view").chain(args.iter().copied()).map(String::from).collect();
        run_to_end(name, &mission, &a, &dir, Duration::from_secs(30))
    };
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = empty.display().to_string();
    let (st, said) = view(&[&e], "no-mission");
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains(&format!("{e}/mission.toml: no such file")), "{said}");
    std::fs::copy(workspace().join("missions/hexagon.toml"), empty.join("mission.toml")).unwrap();
    let (st, said) = view(&[&e], "no-records");
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains(&format!("{e}/trajectory.csv: no such file")), "{said}");

    // Records of a simulated run, the mission given beside them.
    let file = mission_file(&dir, "hexagon.toml", &team("view-bad"), "duration_s = 1.0");
    let sim = dir.join("sim");
    let args = ["simulate".to_string(), file.display().to_string(), "--out".into(), sim.display().to_string()];
    let (st, said) = run_to_end("simulate", &mission, &args, &dir, Duration::from_secs(30));
    // One second does not reach the target (exit 1): only the records are wanted.
    assert!(st.code().is_some() && sim.join("trajectory.csv").is_file(), "{said}");
    let (s, f) = (sim.display().to_string(), file.display().to_string());
    let (st, said) = view(&[&s, "--mission", &f, "--addr", "nowhere"], "bad-addr");
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains("--addr \"nowhere\": not an address HOST:PORT"), "{said}");
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let taken = held.local_addr().unwrap().to_string();
    let (st, said) = view(&[&s, "--mission", &f, "--addr", &taken], "taken");
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains(&format!("--addr {taken}: the port is taken")), "{said}");
    assert!(!said.contains("panicked"), "{said}");

    let out = dir.join("run");
    let args = run_args(&file, &out, &["--quiet", "--view", &taken]);
    let (st, said) = run_to_end("run-taken", &mission, &args, &dir, Duration::from_secs(30));
    assert_eq!(st.code(), Some(2), "{said}");
    assert!(said.contains(&format!("--view {taken}: the port is taken")), "{said}");
    assert!(!out.join("logs/world.log").exists() && !out.join("logs/router.log").exists(), "a process was started");
    drop(held);
}

/// Issue 33: a recorder's robot that never published a pose has no position in the records
/// (NaN in `trajectory.csv`, as `sim-world --real-robots` writes it). A replay in a real
/// browser draws the other five, says robot 5 has no pose, and draws it nowhere — where the
/// page used to take a missing position for a robot at its start.
#[test]
fn a_replay_says_which_robot_has_no_pose_and_draws_it_nowhere() {
    let Some(browser) = chromium() else {
        println!("skipped: no chromium");
        return;
    };
    let dir = test_dir("view-no-pose");
    let out = dir.join("run");
    let file = mission_file(&dir, "hexagon.toml", &team("view-no-pose"), "duration_s = 3.0");
    let args = vec!["simulate".to_string(), file.display().to_string(), "--out".into(), out.display().to_string()];
    let (st, said) = run_to_end("simulate", &bin("mission"), &args, &dir, Duration::from_secs(60));
    assert!(st.code().is_some(), "mission simulate crashed: {said}");
    // Robot 5's rows as a recorder writes a robot it never heard from.
    let traj = out.join("trajectory.csv");
    let text: String = std::fs::read_to_string(&traj)
        .unwrap()
        .lines()
        .map(|l| match l.split(',').collect::<Vec<_>>()[..] {
            [t, "5", _, _] => format!("{t},5,NaN,NaN\n"),
            _ => format!("{l}\n"),
        })
        .collect();
    std::fs::write(&traj, text).unwrap();
    let (mut view, addr) = serve_replay(&dir, &out);
    let dom = browse(browser, &dir, &format!("http://{addr}/?t=2"), "--dump-dom");
    let shown = page_state(&dom);
    screenshot(browser, &dir, &format!("http://{addr}/?t=2"), "replay-no-pose.png");
    view.signal("INT");
    assert_eq!(view.wait_timeout(Duration::from_secs(10)).and_then(|s| s.code()), Some(0), "{}", view.output());
    assert_eq!(shown["mode"], "replay", "{shown}");
    assert_eq!(shown["no_pose"], serde_json::json!([5]), "{shown}");
    assert_eq!(shown["positions"][5], serde_json::json!([null, null, null]), "{shown}");
    for i in 0..5 {
        assert!(
            shown["positions"][i].as_array().is_some_and(|p| p.iter().all(|x| x.as_f64().is_some())),
            "robot {i}: {shown}"
        );
    }
    // The page's panel says it in words (the scene drew without an error: #state is written
    // after the scene).
    assert!(
        dom.contains("no pose") && dom.contains("never reported"),
        "the panel does not say it:
{dom}"
    );
}
