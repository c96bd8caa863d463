//! Closing a link must never freeze the process (issue 11).
//!
//! Zenoh 1.10 sets `SO_LINGER` to 10 s on every TCP and TLS link it opens or accepts
//! (`zenoh-link-tcp`'s and `zenoh-link-tls`'s `*_LINGER_TIMEOUT`, not configurable). On Linux,
//! the `close()` of such a socket while data is still unsent — always the case for a link to
//! a peer that vanished: what was queued for it never got acknowledged — blocks the calling
//! thread until the data is delivered or the 10 s are over, non-blocking socket or not
//! (eclipse-zenoh/zenoh#1101, open). The thread is one of Zenoh's runtime threads, in our
//! processes the only one (`process::LEAN_ZENOH_RUNTIME`). Measured in the compose
//! deployment: when two agents were cut off the team network, every agent's Zenoh stood still
//! for 10 s as their links closed at the lease — no sensing, no poses, no keep-alives, so the
//! world's links to the *connected* agents closed as well — and each close of a dead link
//! started another 10 s. That, not the re-dial, was most of the 5–50 s a cut took to heal.
//!
//! The fix is the socket option itself: [`Unlinger`] watches the process's sockets and turns
//! lingering off on every TCP socket that has it. Without `SO_LINGER`, `close()` returns at
//! once and the kernel still delivers what it can in the background (the default for every
//! socket); nothing Zenoh relies on changes, since it waits for its own close message anyway.
//! A link is at most [`PERIOD`] old when it is first seen: a dead peer's link closes only at
//! the lease (at least 500 ms, `--lease-ms`), later.
//!
//! The scan only reads and sets a socket option; it never closes, reads or writes a
//! descriptor. A descriptor closed between the listing and the option call either fails the
//! call (harmless) or was reused by another socket, which then loses its linger too — the
//! point of the exercise.

use std::os::fd::BorrowedFd;
use std::sync::OnceLock;
use std::time::Duration;

use nix::sys::socket::{
    getsockname, getsockopt, setsockopt, sockopt, AddressFamily, SockType, SockaddrLike, SockaddrStorage,
};

/// How often the process's sockets are looked at: well under the shortest lease (500 ms), the
/// earliest a dead peer's link is closed. A pass over ~20 descriptors cost 0.2 ms of CPU in a
/// debug build (BENCHMARKS.md, "Healing").
pub const PERIOD: Duration = Duration::from_millis(250);

/// Turns `SO_LINGER` off on every IPv4/IPv6 stream socket of this process that has it on;
/// how many it changed. Linux only (`/proc/self/fd`); elsewhere nothing is done.
pub fn unlinger_all() -> std::io::Result<usize> {
    let mut changed = 0;
    for entry in std::fs::read_dir("/proc/self/fd")? {
        let Ok(entry) = entry else { continue };
        let Some(fd) = entry.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else { continue };
        // Only sockets: the link's target reads `socket:[inode]`.
        if !std::fs::read_link(entry.path()).is_ok_and(|t| t.to_string_lossy().starts_with("socket:")) {
            continue;
        }
        // SAFETY: the descriptor is only borrowed for three option calls and never closed
        // here; see the module's comment for a descriptor closed or reused meanwhile.
        let fd = unsafe { BorrowedFd::borrow_raw(fd) };
        if unlinger(&fd) {
            changed += 1;
        }
    }
    Ok(changed)
}

/// Turns lingering off on `fd` if it is a TCP socket lingering; whether it did.
fn unlinger(fd: &BorrowedFd) -> bool {
    if getsockopt(fd, sockopt::SockType).ok() != Some(SockType::Stream) {
        return false;
    }
    let inet = getsockname::<SockaddrStorage>(std::os::fd::AsRawFd::as_raw_fd(fd))
        .ok()
        .and_then(|a| a.family())
        .is_some_and(|f| matches!(f, AddressFamily::Inet | AddressFamily::Inet6));
    if !inet {
        return false;
    }
    match getsockopt(fd, sockopt::Linger) {
        Ok(l) if l.l_onoff != 0 => {
            setsockopt(fd, sockopt::Linger, &nix::libc::linger { l_onoff: 0, l_linger: 0 }).is_ok()
        }
        _ => false,
    }
}

/// The watcher: a chore on the process's chores thread ([`crate::chores`]: not Zenoh's, which
/// may be the one a close would have blocked), started once per process by the first session
/// opened ([`crate::ZenohArgs::open`]).
pub struct Unlinger;

impl Unlinger {
    /// Starts the watcher if it is not running yet.
    pub fn ensure() {
        static STARTED: OnceLock<()> = OnceLock::new();
        STARTED.get_or_init(|| {
            if !std::path::Path::new("/proc/self/fd").is_dir() {
                tracing::warn!("no /proc/self/fd: closing a link to a vanished peer may block for up to 10 s (zenoh#1101)");
                return;
            }
            let started = crate::chores::every(PERIOD, || {
                if let Ok(n) = unlinger_all() {
                    if n > 0 {
                        tracing::trace!(sockets = n, "SO_LINGER turned off");
                    }
                }
            });
            if let Err(e) = started {
                tracing::warn!(error = %e, "cannot start the SO_LINGER watcher: closing a dead link may block for 10 s");
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::os::fd::AsFd;
    use std::sync::Mutex;
    use std::time::Instant;

    /// The tests change every socket of the test process: one at a time.
    static ONE: Mutex<()> = Mutex::new(());

    /// A connected pair whose receiving end never reads, and a sender with data stuck in its
    /// send buffer: what a link to a vanished peer looks like at its close.
    fn stuck_sender(linger: Option<Duration>) -> (std::net::TcpStream, std::net::TcpStream) {
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let tx = std::net::TcpStream::connect(listener.local_addr().unwrap()).unwrap();
        let (rx, _) = listener.accept().unwrap();
        // Zenoh's setting, as zenoh-link-tcp makes it.
        socket_linger(&tx, linger);
        tx.set_nonblocking(true).unwrap();
        let chunk = vec![0u8; 1 << 16];
        let mut tx_ref = &tx;
        // Fill both buffers: the kernel takes no more.
        while tx_ref.write(&chunk).is_ok() {}
        (tx, rx)
    }

    fn socket_linger(s: &std::net::TcpStream, linger: Option<Duration>) {
        let l = match linger {
            Some(d) => nix::libc::linger { l_onoff: 1, l_linger: d.as_secs() as i32 },
            None => nix::libc::linger { l_onoff: 0, l_linger: 0 },
        };
        setsockopt(&s.as_fd(), sockopt::Linger, &l).unwrap();
    }

    fn lingers(s: &std::net::TcpStream) -> bool {
        getsockopt(&s.as_fd(), sockopt::Linger).unwrap().l_onoff != 0
    }

    #[test]
    fn a_lingering_tcp_socket_loses_its_linger_and_others_are_left_alone() {
        let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
        let (tx, _rx) = stuck_sender(Some(Duration::from_secs(10)));
        assert!(lingers(&tx));
        let (plain, _rx2) = stuck_sender(None);
        let changed = unlinger_all().unwrap();
        assert!(changed >= 1, "changed {changed}");
        assert!(!lingers(&tx), "the lingering socket still lingers");
        assert!(!lingers(&plain));
        // A second pass finds nothing left to change on these two.
        unlinger_all().unwrap();
        assert!(!lingers(&tx));
    }

    /// What the watcher prevents, shown on the kernel itself: with Zenoh's 10 s linger the
    /// close of a socket whose data cannot be delivered blocks (we let it block for 2 s), and
    /// without it the close returns at once.
    #[test]
    fn closing_a_stuck_socket_blocks_while_it_lingers_and_not_after() {
        let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
        let (tx, _rx) = stuck_sender(Some(Duration::from_secs(2)));
        let t = Instant::now();
        drop(tx);
        let lingering = t.elapsed();
        assert!(lingering >= Duration::from_millis(1500), "a lingering close returned after {lingering:?}");

        let (tx, _rx) = stuck_sender(Some(Duration::from_secs(10)));
        assert!(unlinger_all().unwrap() >= 1);
        let t = Instant::now();
        drop(tx);
        let unlingered = t.elapsed();
        assert!(unlingered < Duration::from_millis(1000), "an unlingered close took {unlingered:?}");
    }
}
