//! Ground-station links, the I/O shell of [`super::GcsServer`].
//!
//! * `udpout:HOST:PORT` (or plain `HOST:PORT`): send to a fixed address from an ephemeral
//!   port, and read replies there (PX4 SITL's 14550 and 14540 links).
//! * `udpin:HOST:PORT`: listen; answer every peer that has written to it.
//! * `tcpin:HOST:PORT`: listen for TCP clients (MAVLink byte stream).
//!
//! One receive thread per link forwards whole datagrams (for TCP: whole frames) over a
//! channel and wakes the node's simulator socket with an empty datagram, so that the single
//! stepping thread serves ground stations promptly even while it waits for the simulator.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use super::LinkId;

/// PX4 SITL's default ground-station links: QGC/MAVProxy/pymavlink and MAVSDK.
pub const DEFAULT_GCS_LINKS: [&str; 2] = ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"];

/// A configured link.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkSpec {
    UdpOut(SocketAddr),
    UdpIn(SocketAddr),
    TcpIn(SocketAddr),
}

impl std::fmt::Display for LinkSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::UdpOut(a) => write!(f, "udpout:{a}"),
            Self::UdpIn(a) => write!(f, "udpin:{a}"),
            Self::TcpIn(a) => write!(f, "tcpin:{a}"),
        }
    }
}

/// Parses `udpout:HOST:PORT`, `udpin:HOST:PORT`, `tcpin:HOST:PORT` (also with `://`) or a
/// bare `HOST:PORT` (udpout).
pub fn parse_link(s: &str) -> Result<LinkSpec, String> {
    let (kind, rest) = match s.split_once(':') {
        Some((k @ ("udpout" | "udpin" | "tcpin"), r)) => (k, r.trim_start_matches("//")),
        _ => ("udpout", s),
    };
    let addr = rest
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.find(|a| a.is_ipv4()))
        .ok_or_else(|| {
            format!("expected udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT (e.g. udpout:127.0.0.1:14550), got {s:?}")
        })?;
    Ok(match kind {
        "udpin" => LinkSpec::UdpIn(addr),
        "tcpin" => LinkSpec::TcpIn(addr),
        _ => LinkSpec::UdpOut(addr),
    })
}

enum Sink {
    Udp {
        socket: UdpSocket,
        peers: Arc<Mutex<Vec<SocketAddr>>>,
    },
    Tcp {
        clients: Arc<Mutex<Vec<TcpStream>>>,
    },
}

/// The open links: send side for the node, receive threads in the background.
pub struct Links {
    specs: Vec<LinkSpec>,
    sinks: Vec<Sink>,
    rx: Receiver<(LinkId, Vec<u8>)>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    /// Local addresses actually bound (for udpin/tcpin with port 0, and logs).
    pub bound: Vec<SocketAddr>,
    waker_addr: Option<SocketAddr>,
}

impl std::fmt::Debug for Links {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Links").field("specs", &self.specs).finish()
    }
}

const RECV_POLL: Duration = Duration::from_millis(100);

impl Links {
    /// Opens every link. `wake` is the node's simulator socket address: each arrival sends it
    /// an empty datagram.
    pub fn open(specs: &[LinkSpec], wake: Option<SocketAddr>) -> std::io::Result<Self> {
        let (tx, rx) = std::sync::mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let waker = UdpSocket::bind("127.0.0.1:0")?;
        let waker_addr = waker.local_addr().ok();
        let mut links = Self {
            specs: specs.to_vec(),
            sinks: Vec::new(),
            rx,
            stop: stop.clone(),
            threads: Vec::new(),
            bound: Vec::new(),
            waker_addr,
        };
        for (id, spec) in specs.iter().enumerate() {
            let tx = tx.clone();
            let stop = stop.clone();
            let waker = waker.try_clone()?;
            let wake_to = wake.map(|w| {
                if w.ip().is_unspecified() {
                    SocketAddr::from(([127, 0, 0, 1], w.port()))
                } else {
                    w
                }
            });
            let notify = move |tx: &Sender<(LinkId, Vec<u8>)>, data: Vec<u8>| {
                let ok = tx.send((id, data)).is_ok();
                if let Some(w) = wake_to {
                    let _ = waker.send_to(&[], w);
                }
                ok
            };
            match spec {
                LinkSpec::UdpOut(_) | LinkSpec::UdpIn(_) => {
                    let (socket, peers) = match spec {
                        LinkSpec::UdpOut(to) => (UdpSocket::bind("0.0.0.0:0")?, vec![*to]),
                        LinkSpec::UdpIn(at) => (
                            UdpSocket::bind(at).map_err(|e| {
                                std::io::Error::new(
                                    e.kind(),
                                    format!("cannot listen on {spec}: {e}"),
                                )
                            })?,
                            Vec::new(),
                        ),
                        LinkSpec::TcpIn(_) => unreachable!(),
                    };
                    links.bound.push(socket.local_addr()?);
                    let fixed = matches!(spec, LinkSpec::UdpOut(_));
                    let peers = Arc::new(Mutex::new(peers));
                    let recv = socket.try_clone()?;
                    recv.set_read_timeout(Some(RECV_POLL))?;
                    let thread_peers = peers.clone();
                    links.threads.push(std::thread::spawn(move || {
                        let mut buf = vec![0u8; 65_536];
                        while !stop.load(Ordering::Relaxed) {
                            match recv.recv_from(&mut buf) {
                                Ok((n, from)) => {
                                    if !fixed {
                                        let mut p = thread_peers.lock().expect("peers lock");
                                        if !p.contains(&from) {
                                            p.push(from);
                                        }
                                    }
                                    if !notify(&tx, buf[..n].to_vec()) {
                                        return;
                                    }
                                }
                                Err(e)
                                    if matches!(
                                        e.kind(),
                                        std::io::ErrorKind::WouldBlock
                                            | std::io::ErrorKind::TimedOut
                                            | std::io::ErrorKind::ConnectionRefused
                                    ) => {}
                                Err(_) => std::thread::sleep(RECV_POLL),
                            }
                        }
                    }));
                    links.sinks.push(Sink::Udp { socket, peers });
                }
                LinkSpec::TcpIn(at) => {
                    let listener = TcpListener::bind(at).map_err(|e| {
                        std::io::Error::new(e.kind(), format!("cannot listen on {spec}: {e}"))
                    })?;
                    links.bound.push(listener.local_addr()?);
                    listener.set_nonblocking(true)?;
                    let clients = Arc::new(Mutex::new(Vec::<TcpStream>::new()));
                    let accept_clients = clients.clone();
                    links.threads.push(std::thread::spawn(move || {
                        let mut readers: Vec<(TcpStream, Vec<u8>)> = Vec::new();
                        let mut buf = vec![0u8; 65_536];
                        while !stop.load(Ordering::Relaxed) {
                            let mut idle = true;
                            if let Ok((s, _)) = listener.accept() {
                                let _ = s.set_nodelay(true);
                                let _ = s.set_nonblocking(true);
                                if let Ok(w) = s.try_clone() {
                                    accept_clients.lock().expect("clients lock").push(w);
                                }
                                readers.push((s, Vec::new()));
                                idle = false;
                            }
                            let mut closed = Vec::new();
                            for (i, (s, pending)) in readers.iter_mut().enumerate() {
                                match s.read(&mut buf) {
                                    Ok(0) => closed.push(i),
                                    Ok(n) => {
                                        idle = false;
                                        pending.extend_from_slice(&buf[..n]);
                                        for frame in split_frames(pending) {
                                            if !notify(&tx, frame) {
                                                return;
                                            }
                                        }
                                    }
                                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                                    Err(_) => closed.push(i),
                                }
                            }
                            for i in closed.into_iter().rev() {
                                readers.remove(i);
                            }
                            if idle {
                                std::thread::sleep(Duration::from_millis(2));
                            }
                        }
                    }));
                    links.sinks.push(Sink::Tcp { clients });
                }
            }
        }
        Ok(links)
    }

    pub fn specs(&self) -> &[LinkSpec] {
        &self.specs
    }

    pub fn len(&self) -> usize {
        self.specs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.specs.is_empty()
    }

    /// The source address of wake-up datagrams (to tell them from simulator frames).
    pub fn waker_addr(&self) -> Option<SocketAddr> {
        self.waker_addr
    }

    /// Everything received so far.
    pub fn try_recv(&self) -> Option<(LinkId, Vec<u8>)> {
        self.rx.try_recv().ok()
    }

    /// Sends bytes on one link (to every peer it has). Errors are not fatal: a ground station
    /// that is not running is normal.
    pub fn send(&self, link: LinkId, bytes: &[u8]) {
        match &self.sinks[link] {
            Sink::Udp { socket, peers } => {
                for p in peers.lock().expect("peers lock").iter() {
                    let _ = socket.send_to(bytes, p);
                }
            }
            Sink::Tcp { clients } => {
                let mut c = clients.lock().expect("clients lock");
                c.retain_mut(|s| {
                    // Non-blocking: a client that cannot keep up is dropped, not waited for.
                    match s.write_all(bytes) {
                        Ok(()) => true,
                        Err(e) => e.kind() == std::io::ErrorKind::WouldBlock,
                    }
                });
            }
        }
    }
}

impl Drop for Links {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // The UDP receive threads wait up to RECV_POLL in a receive: wake them (a datagram to
        // a TCP listener's port is simply refused), or every exit takes ~100 ms.
        for addr in &self.bound {
            link::shutdown::wake(*addr);
        }
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Cuts complete MAVLink frames off the front of a TCP byte stream; skips bytes that cannot
/// start a frame. The decoder checks CRCs afterwards.
pub fn split_frames(pending: &mut Vec<u8>) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < pending.len() {
        let need = match pending[i] {
            0xFE if i + 1 < pending.len() => 8 + usize::from(pending[i + 1]),
            0xFD if i + 2 < pending.len() => {
                12 + usize::from(pending[i + 1]) + if pending[i + 2] & 1 != 0 { 13 } else { 0 }
            }
            0xFE | 0xFD => break,
            _ => {
                i += 1;
                continue;
            }
        };
        if pending.len() - i < need {
            break;
        }
        out.push(pending[i..i + need].to_vec());
        i += need;
    }
    pending.drain(..i);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn link_urls_parse() {
        let addr = |s: &str| -> SocketAddr { s.parse().unwrap() };
        for (url, link) in [
            (
                "udpout:127.0.0.1:14550",
                LinkSpec::UdpOut(addr("127.0.0.1:14550")),
            ),
            ("127.0.0.1:14540", LinkSpec::UdpOut(addr("127.0.0.1:14540"))),
            (
                "udpin://0.0.0.0:14560",
                LinkSpec::UdpIn(addr("0.0.0.0:14560")),
            ),
            (
                "tcpin:127.0.0.1:5760",
                LinkSpec::TcpIn(addr("127.0.0.1:5760")),
            ),
        ] {
            assert_eq!(parse_link(url), Ok(link), "{url}");
        }
        assert!(parse_link("serial:/dev/ttyUSB0")
            .unwrap_err()
            .contains("udpout:HOST:PORT"));
    }

    #[test]
    fn a_tcp_stream_is_cut_into_frames_across_reads() {
        let mut frame = Vec::new();
        link::codec::encode(
            link::mavlink::MavlinkVersion::V2,
            link::mavlink::MavHeader::default(),
            &link::MavMessage::HEARTBEAT(Default::default()),
            &mut frame,
        );
        let mut stream = vec![0x00, 0x13];
        stream.extend_from_slice(&frame);
        stream.extend_from_slice(&frame);
        let mut pending = stream[..frame.len()].to_vec();
        assert!(split_frames(&mut pending).is_empty());
        pending.extend_from_slice(&stream[frame.len()..]);
        let got = split_frames(&mut pending);
        assert_eq!(got, vec![frame.clone(), frame]);
        assert!(pending.is_empty());
    }
}
