//! The view's HTTP server: `tiny_http` (blocking, no async runtime; each request handled on a
//! thread of its own, an event stream holding its thread while it is open), one page, and
//! server-sent events for the live view.
//!
//! Routes: `/` the page with its opening state; `/events` (live) the event stream;
//! `/state.json` the opening state alone (for scripts and `curl`). The event stream is written
//! on the raw connection (`Request::into_writer`): `tiny_http`'s own responses buffer a body
//! of unknown length in 8 KiB chunks, which would hold back a few small events for seconds.

use std::io::Write;
use std::net::{SocketAddr, TcpListener, ToSocketAddrs};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use anyhow::Context;
use mission::exit::BadInput;
use tiny_http::{Header, Request, Response, Server};

use super::hub::Hub;

/// At most this many event streams at once (each holds a thread): a page is one; more than a
/// few dozen watchers of one team is a mistake or an attack, answered 503.
const MAX_STREAMS: usize = 32;

/// A bound listener and the URL it serves.
pub struct Bound {
    listener: TcpListener,
    pub url: String,
}

/// Binds `addr` (HOST:PORT; port 0 picks a free one). A malformed address, a taken port or an
/// address this host does not have is the user's to fix, named with `flag` (exit status 2).
pub fn bind(addr: &str, flag: &str) -> Result<Bound, BadInput> {
    let addrs: Vec<SocketAddr> = addr
        .to_socket_addrs()
        .map_err(|e| BadInput(format!("{flag} {addr:?}: not an address HOST:PORT (e.g. 127.0.0.1:8080): {e}")))?
        .collect();
    let first = *addrs.first().ok_or_else(|| BadInput(format!("{flag} {addr:?}: names no address")))?;
    let listener = TcpListener::bind(first).map_err(|e| {
        BadInput(match e.kind() {
            std::io::ErrorKind::AddrInUse => {
                format!("{flag} {addr}: the port is taken (address already in use); choose another port")
            }
            _ => format!("{flag} {addr}: cannot listen there: {e}"),
        })
    })?;
    let local = listener.local_addr().map_err(|e| BadInput(format!("{flag} {addr}: {e}")))?;
    Ok(Bound { listener, url: format!("http://{local}/") })
}

/// What the server serves.
pub enum Content {
    /// A replay: the whole page, built once.
    Replay(Arc<String>),
    /// A live team: the page is built from the hub's state on each request.
    Live(Arc<Hub>),
}

/// A running server; [`Served::stop`] ends it.
pub struct Served {
    server: Arc<Server>,
}

impl Served {
    /// Stops accepting requests (streams end when their hub closes).
    pub fn stop(&self) {
        self.server.unblock();
    }
}

/// Serves `content` on `bound` from a thread of its own.
pub fn serve(bound: Bound, content: Content) -> anyhow::Result<Served> {
    let server = Arc::new(
        Server::from_listener(bound.listener, None)
            .map_err(|e| anyhow::anyhow!("{e}"))
            .with_context(|| format!("serving {}", bound.url))?,
    );
    let s = server.clone();
    let content = Arc::new(content);
    let streams = Arc::new(AtomicUsize::new(0));
    std::thread::Builder::new()
        .name("view-http".into())
        .spawn(move || {
            for req in s.incoming_requests() {
                // A thread per request: a slow client of a large replay page, or an event
                // stream, holds only its own.
                let (content, streams) = (content.clone(), streams.clone());
                let _ =
                    std::thread::Builder::new().name("view-req".into()).spawn(move || handle(req, &content, &streams));
            }
        })
        .context("starting the view's server thread")?;
    Ok(Served { server })
}

fn header(name: &str, value: &str) -> Header {
    Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("ASCII header")
}

fn respond(req: Request, status: u16, kind: &str, body: String) {
    let r = Response::from_string(body)
        .with_status_code(status)
        .with_header(header("Content-Type", kind))
        .with_header(header("Cache-Control", "no-store"));
    // A client that went away is no error of ours.
    let _ = req.respond(r);
}

/// Decodes `%XX` escapes of a query value (the page sends the event id it has).
fn unescape(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        match (b[i], b.get(i + 1..i + 3).and_then(|h| std::str::from_utf8(h).ok())) {
            (b'%', Some(h)) if u8::from_str_radix(h, 16).is_ok() => {
                out.push(u8::from_str_radix(h, 16).unwrap_or(b'?'));
                i += 3;
            }
            (c, _) => {
                out.push(c);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

fn handle(req: Request, content: &Arc<Content>, streams: &Arc<AtomicUsize>) {
    let url = req.url().to_string();
    let (path, query) = url.split_once('?').unwrap_or((&url, ""));
    let html = "text/html; charset=utf-8";
    let json = "application/json";
    match (path, content.as_ref()) {
        ("/" | "/index.html", Content::Replay(page)) => respond(req, 200, html, page.as_ref().clone()),
        ("/" | "/index.html", Content::Live(hub)) => respond(req, 200, html, super::page(&hub.snapshot())),
        ("/state.json", Content::Live(hub)) => respond(req, 200, json, hub.snapshot().to_string()),
        ("/state.json", Content::Replay(_)) => {
            respond(req, 404, json, r#"{"error":"a replay's state is in its page"}"#.into())
        }
        ("/events", Content::Live(hub)) => {
            // The browser resends the id of the last event it had when it reconnects; the page
            // gives the id of the state it opened with on its first connection.
            let last = req
                .headers()
                .iter()
                .find(|h| h.field.equiv("Last-Event-ID"))
                .map(|h| h.value.as_str().to_string())
                .or_else(|| query.split('&').find_map(|kv| kv.strip_prefix("since=")).map(unescape));
            if streams.fetch_add(1, Ordering::SeqCst) >= MAX_STREAMS {
                streams.fetch_sub(1, Ordering::SeqCst);
                return respond(req, 503, "text/plain", format!("more than {MAX_STREAMS} event streams\n"));
            }
            let mut w = req.into_writer();
            let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: close\r\nX-Accel-Buffering: no\r\n\r\n";
            if w.write_all(head.as_bytes()).and_then(|()| w.flush()).is_ok() {
                // Ends when the client goes away or the hub closes.
                let _ = hub.follow(last.as_deref(), &mut w);
            }
            streams.fetch_sub(1, Ordering::SeqCst);
        }
        ("/events", Content::Replay(_)) => respond(req, 404, "text/plain", "a replay has no event stream\n".into()),
        ("/favicon.ico", _) => {
            let _ = req.respond(Response::empty(204));
        }
        _ => respond(req, 404, "text/plain", format!("no page {path}\n")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_addresses_and_taken_ports_are_the_users_to_fix() {
        let e = bind("nonsense", "--view").err().unwrap();
        assert!(e.0.contains("--view \"nonsense\": not an address HOST:PORT"), "{e}");
        let held = bind("127.0.0.1:0", "--addr").unwrap();
        let addr = held.url.trim_start_matches("http://").trim_end_matches('/').to_string();
        let e = bind(&addr, "--addr").err().unwrap();
        assert!(e.0.contains(&format!("--addr {addr}: the port is taken")), "{e}");
    }

    #[test]
    fn query_values_are_unescaped() {
        assert_eq!(unescape("abc-12%2D3"), "abc-12-3");
        assert_eq!(unescape("%zz%4"), "%zz%4");
    }
}
