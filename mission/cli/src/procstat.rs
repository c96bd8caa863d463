//! What `mission bench` reads of the team's processes in /proc (issue 24: measure first): CPU
//! time, threads, resident memory, context switches (every thread's, voluntary and not) and
//! the read/write-family system calls (`/proc/PID/io`), sampled once a second; and, with
//! `--strace`, every system call of one agent counted by `strace -c -f` over the measured
//! window.

use std::path::Path;
use std::process::{Command, Stdio};

use serde::Serialize;

/// One look at a process of the team in /proc.
#[derive(Clone, Debug)]
pub struct ProcSample {
    pub pid: u32,
    pub role: &'static str,
    /// User + system CPU time so far, in clock ticks.
    pub cpu_ticks: u64,
    pub threads: u64,
    pub rss_kb: u64,
    /// Context switches so far, over all its threads (voluntary + involuntary).
    pub switches: u64,
    /// Read- and write-family system calls so far (`syscr + syscw`; 0 where /proc/PID/io is
    /// not readable).
    pub rw_syscalls: u64,
}

/// A `/proc` status-style file's numeric field (`Name:\tvalue`).
fn field(text: &str, name: &str) -> Option<u64> {
    text.lines().find(|l| l.starts_with(name)).and_then(|l| l.split_whitespace().nth(1)).and_then(|x| x.parse().ok())
}

/// What /proc says of one process: its command name, parent pid, and the sample's numbers.
fn read_proc(dir: &Path, pid: u32, role: &'static str) -> Option<(String, u64, ProcSample)> {
    // /proc/PID/stat: the command in parentheses, then the state (field 3), the parent (4),
    // … utime (14) and stime (15).
    let stat = std::fs::read_to_string(dir.join("stat")).ok()?;
    let (head, rest) = stat.rsplit_once(')')?;
    let comm = head.split_once('(')?.1.to_string();
    let f: Vec<u64> = rest.split_whitespace().map(|x| x.parse().unwrap_or(0)).collect();
    let status = std::fs::read_to_string(dir.join("status")).ok()?;
    // The process's own status counts its main thread's switches only: every task's are added.
    let mut switches = 0;
    if let Ok(tasks) = std::fs::read_dir(dir.join("task")) {
        for t in tasks.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("status")) {
                switches += field(&s, "voluntary_ctxt_switches:").unwrap_or(0)
                    + field(&s, "nonvoluntary_ctxt_switches:").unwrap_or(0);
            }
        }
    }
    let io = std::fs::read_to_string(dir.join("io")).unwrap_or_default();
    let rw_syscalls = field(&io, "syscr:").unwrap_or(0) + field(&io, "syscw:").unwrap_or(0);
    let sample = ProcSample {
        pid,
        role,
        cpu_ticks: f.get(11)? + f.get(12)?,
        threads: field(&status, "Threads:")?,
        rss_kb: field(&status, "VmRSS:")?,
        switches,
        rw_syscalls,
    };
    Some((comm, *f.get(1)?, sample))
}

/// The processes of one run: its world and agents (their command lines name the team) and the
/// router that `mission run` (pid `run_pid`) started.
pub fn sample_team(needle: &str, run_pid: u32) -> Vec<ProcSample> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return out };
    for e in dir.flatten() {
        let p = e.path();
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse().ok()) else { continue };
        let Some((comm, ppid, mut sample)) = read_proc(&p, pid, "") else { continue };
        let cmd = std::fs::read(p.join("cmdline"))
            .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
            .unwrap_or_default();
        sample.role = if comm == "deformo-router" && ppid == run_pid as u64 {
            "router"
        } else if !cmd.contains(needle) {
            continue;
        } else if cmd.contains("--team") {
            "agent"
        } else if cmd.contains("--status") {
            "world"
        } else {
            continue;
        };
        out.push(sample);
    }
    out
}

/// One process's costs per control tick between two samples `secs` apart at `rate_hz`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct PerTick {
    pub cpu_percent: f64,
    pub cpu_us: f64,
    pub switches: f64,
    pub rw_syscalls: f64,
}

/// Each process's [`PerTick`] between samples `a` and `b`.
pub fn per_tick(a: &[ProcSample], b: &[ProcSample], secs: f64, rate_hz: f64) -> Vec<(&'static str, PerTick)> {
    let tck = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK).ok().flatten().unwrap_or(100) as f64;
    let ticks = secs * rate_hz;
    b.iter()
        .filter_map(|y| {
            let x = a.iter().find(|x| x.pid == y.pid)?;
            let cpu_s = y.cpu_ticks.saturating_sub(x.cpu_ticks) as f64 / tck;
            Some((
                y.role,
                PerTick {
                    cpu_percent: cpu_s / secs * 100.0,
                    cpu_us: cpu_s * 1e6 / ticks,
                    switches: y.switches.saturating_sub(x.switches) as f64 / ticks,
                    rw_syscalls: y.rw_syscalls.saturating_sub(x.rw_syscalls) as f64 / ticks,
                },
            ))
        })
        .collect()
}

/// Every system call of process `pid` (all its threads) over `secs`, counted by `strace -c
/// -f`: (total calls, the largest five by count). `None` when strace is missing or refused
/// (it needs ptrace rights). strace slows what it traces: a profile, not a timing.
pub fn strace_counts(pid: u32, secs: f64, out: &Path) -> Option<(u64, Vec<(String, u64)>)> {
    let status = Command::new("timeout")
        .args(["-s", "INT", &format!("{secs:.1}")])
        .args(["strace", "-c", "-f", "-q", "-p", &pid.to_string(), "-o"])
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .ok()?;
    // timeout's 124 is the expected end: strace interrupted after `secs`, its table written.
    if !(status.success() || status.code() == Some(124)) {
        return None;
    }
    // strace writes its table as it detaches, before it exits: timeout has waited for that.
    parse_strace_c(&std::fs::read_to_string(out).ok()?)
}

/// `strace -c`'s table: `% time  seconds  usecs/call  calls  [errors]  syscall`, a dashed
/// rule, then `total`.
fn parse_strace_c(text: &str) -> Option<(u64, Vec<(String, u64)>)> {
    let mut rows = Vec::new();
    let mut total = None;
    for l in text.lines() {
        let w: Vec<&str> = l.split_whitespace().collect();
        if w.len() < 5 || w[0].parse::<f64>().is_err() {
            continue;
        }
        let name = w[w.len() - 1].to_string();
        let calls: u64 = w[3].parse().ok()?;
        if name == "total" {
            total = Some(calls);
        } else {
            rows.push((name, calls));
        }
    }
    rows.sort_by_key(|r| std::cmp::Reverse(r.1));
    rows.truncate(5);
    Some((total?, rows))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strace_c_tables_are_read_with_or_without_an_errors_column() {
        let text = "% time     seconds  usecs/call     calls    errors syscall\n\
                    ------ ----------- ----------- --------- --------- ----------------\n \
                    41.20    0.012000           3      4000       200 futex\n \
                    30.00    0.009000           4      2000           epoll_wait\n \
                    28.80    0.008000           8      1000           recvfrom\n\
                    ------ ----------- ----------- --------- --------- ----------------\n\
                    100.00    0.029000           4      7000       200 total\n";
        let (total, top) = parse_strace_c(text).unwrap();
        assert_eq!(total, 7000);
        assert_eq!(top[0], ("futex".to_string(), 4000));
        assert_eq!(top.len(), 3);
        assert!(parse_strace_c("nothing to see").is_none());
    }

    #[test]
    fn this_process_is_read_from_proc() {
        let pid = std::process::id();
        let (_, ppid, s) = read_proc(Path::new(&format!("/proc/{pid}")), pid, "test").expect("our own /proc entry");
        assert_eq!(ppid, std::os::unix::process::parent_id() as u64);
        assert!(s.threads >= 1 && s.rss_kb > 0 && s.switches > 0, "{s:?}");
    }
}
