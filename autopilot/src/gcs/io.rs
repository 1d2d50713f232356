//! Ground-station links, the I/O shell of [`super::GcsServer`].
//!
//! * `udpout:HOST:PORT` (or plain `HOST:PORT`): send to a fixed address from an ephemeral
//!   port, and read replies there (PX4 SITL's 14550 and 14540 links). The socket binds
//!   127.0.0.1 when the target is a loopback address (nothing off the machine can reach it),
//!   else 0.0.0.0 (the user asked for a ground station elsewhere).
//! * `udpin:HOST:PORT`: listen; answer every peer that has written to it, at most
//!   [`MAX_UDP_PEERS`] at a time, each dropped after [`PEER_TIMEOUT`] of silence (so spoofed
//!   one-datagram senders do not each get a telemetry stream); each peer's telemetry
//!   streams are held to [`super::STREAM_BYTES_PER_S`] (one spoofed SET_MESSAGE_INTERVAL
//!   for every stream does not turn into megabytes a second at a third party).
//! * `tcpin:HOST:PORT`: listen for TCP clients (MAVLink byte stream), at most
//!   [`MAX_TCP_CLIENTS`] at a time (more are closed at once).
//!
//! Each peer is a **channel** of its own ([`ChannelId`]: a udpout link's target, a udpin
//! sender, a TCP connection), which the server serves as a link of its own: message rates,
//! uploads and answers are per peer. Channel ids of departed peers are reused, announced with
//! [`Incoming::Opened`] / [`Incoming::Closed`] before any data.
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
use std::time::{Duration, Instant};

use super::LinkId;

/// One peer of one link: what the server serves as a link ([`super::GcsServer`]'s `LinkId`).
pub type ChannelId = usize;

/// Most peers a `udpin` link serves at once; datagrams from more are dropped.
pub const MAX_UDP_PEERS: usize = 16;
/// Most clients a `tcpin` link serves at once; more connections are closed at once.
pub const MAX_TCP_CLIENTS: usize = 16;
/// A `udpin` peer silent this long is forgotten (no more telemetry to it). Ground stations
/// send a HEARTBEAT every second.
pub const PEER_TIMEOUT: Duration = Duration::from_secs(10);

/// What the receive threads report, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Incoming {
    /// A new peer: the channel id (maybe a reused one) and a name for logs.
    Opened(ChannelId, String),
    /// A peer left (silent too long, or its connection closed).
    Closed(ChannelId),
    Data(ChannelId, Vec<u8>),
}

/// Where a channel's bytes go.
#[derive(Debug)]
enum Peer {
    Udp(SocketAddr),
    /// A TCP client, by connection number, and its address.
    Tcp(u64, SocketAddr),
}

#[derive(Debug)]
struct Channel {
    link: LinkId,
    peer: Peer,
    last_heard: Instant,
}

/// Every link's peers; slots of departed ones are reused.
#[derive(Debug, Default)]
struct Channels {
    slots: Vec<Option<Channel>>,
}

impl Channels {
    fn open(&mut self, link: LinkId, peer: Peer) -> ChannelId {
        let c = Channel {
            link,
            peer,
            last_heard: Instant::now(),
        };
        match self.slots.iter().position(Option::is_none) {
            Some(i) => {
                self.slots[i] = Some(c);
                i
            }
            None => {
                self.slots.push(Some(c));
                self.slots.len() - 1
            }
        }
    }

    fn count(&self, link: LinkId) -> usize {
        self.slots
            .iter()
            .flatten()
            .filter(|c| c.link == link)
            .count()
    }

    fn find_udp(&self, link: LinkId, addr: SocketAddr) -> Option<ChannelId> {
        self.slots.iter().position(|c| {
            c.as_ref()
                .is_some_and(|c| c.link == link && matches!(c.peer, Peer::Udp(a) if a == addr))
        })
    }

    fn find_tcp(&self, link: LinkId, conn: u64) -> Option<ChannelId> {
        self.slots.iter().position(|c| {
            c.as_ref()
                .is_some_and(|c| c.link == link && matches!(c.peer, Peer::Tcp(n, _) if n == conn))
        })
    }
}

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
    },
    Tcp {
        /// Connection number and write half.
        clients: Arc<Mutex<Vec<(u64, TcpStream)>>>,
    },
}

/// The open links: send side for the node, receive threads in the background.
pub struct Links {
    specs: Vec<LinkSpec>,
    sinks: Vec<Sink>,
    channels: Arc<Mutex<Channels>>,
    rx: Receiver<Incoming>,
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
        let channels = Arc::new(Mutex::new(Channels::default()));
        let mut links = Self {
            specs: specs.to_vec(),
            sinks: Vec::new(),
            channels: channels.clone(),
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
            let notify = move |tx: &Sender<Incoming>, event: Incoming| {
                let ok = tx.send(event).is_ok();
                if let Some(w) = wake_to {
                    let _ = waker.send_to(&[], w);
                }
                ok
            };
            let name = spec.to_string();
            match spec {
                LinkSpec::UdpOut(_) | LinkSpec::UdpIn(_) => {
                    let socket = match spec {
                        LinkSpec::UdpOut(to) => {
                            let socket = UdpSocket::bind(udpout_bind(to))?;
                            // The target is this link's one channel, from the start (PX4
                            // SITL streams to 14550 before anyone answers).
                            let ch = channels.lock().expect("channels").open(id, Peer::Udp(*to));
                            let _ = tx.send(Incoming::Opened(ch, name.clone()));
                            socket
                        }
                        LinkSpec::UdpIn(at) => UdpSocket::bind(at).map_err(|e| {
                            std::io::Error::new(e.kind(), format!("cannot listen on {spec}: {e}"))
                        })?,
                        LinkSpec::TcpIn(_) => unreachable!(),
                    };
                    links.bound.push(socket.local_addr()?);
                    let fixed = matches!(spec, LinkSpec::UdpOut(_));
                    let recv = socket.try_clone()?;
                    recv.set_read_timeout(Some(RECV_POLL))?;
                    let channels = channels.clone();
                    links.threads.push(std::thread::spawn(move || {
                        let mut buf = vec![0u8; 65_536];
                        let mut refused = 0u64;
                        let mut last_prune = Instant::now();
                        while !stop.load(Ordering::Relaxed) {
                            if !fixed && last_prune.elapsed() >= RECV_POLL {
                                last_prune = Instant::now();
                                let gone = {
                                    let mut c = channels.lock().expect("channels");
                                    let gone: Vec<ChannelId> = (0..c.slots.len())
                                        .filter(|&i| {
                                            c.slots[i].as_ref().is_some_and(|ch| {
                                                ch.link == id
                                                    && ch.last_heard.elapsed() >= PEER_TIMEOUT
                                            })
                                        })
                                        .collect();
                                    // Announced before the slot can be reused.
                                    for &i in &gone {
                                        let _ = tx.send(Incoming::Closed(i));
                                        c.slots[i] = None;
                                    }
                                    gone
                                };
                                drop(gone);
                            }
                            match recv.recv_from(&mut buf) {
                                Ok((n, from)) => {
                                    let ch = {
                                        let mut c = channels.lock().expect("channels");
                                        if fixed {
                                            // Replies from anyone reach the link's one channel.
                                            c.slots.iter().position(|s| {
                                                s.as_ref().is_some_and(|s| s.link == id)
                                            })
                                        } else if let Some(ch) = c.find_udp(id, from) {
                                            Some(ch)
                                        } else if c.count(id) < MAX_UDP_PEERS {
                                            let ch = c.open(id, Peer::Udp(from));
                                            let _ = tx.send(Incoming::Opened(
                                                ch,
                                                format!("{name} from {from}"),
                                            ));
                                            Some(ch)
                                        } else {
                                            None
                                        }
                                        .inspect(|&ch| {
                                            if let Some(s) = c.slots[ch].as_mut() {
                                                s.last_heard = Instant::now();
                                            }
                                        })
                                    };
                                    let Some(ch) = ch else {
                                        refused += 1;
                                        if refused == 1 {
                                            eprintln!(
                                                "autopilot: {name}: {MAX_UDP_PEERS} peers already; datagrams from {from} and other new peers are dropped until one has been silent for {} s",
                                                PEER_TIMEOUT.as_secs()
                                            );
                                        }
                                        continue;
                                    };
                                    if !notify(&tx, Incoming::Data(ch, buf[..n].to_vec())) {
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
                    links.sinks.push(Sink::Udp { socket });
                }
                LinkSpec::TcpIn(at) => {
                    let listener = TcpListener::bind(at).map_err(|e| {
                        std::io::Error::new(e.kind(), format!("cannot listen on {spec}: {e}"))
                    })?;
                    links.bound.push(listener.local_addr()?);
                    listener.set_nonblocking(true)?;
                    let clients = Arc::new(Mutex::new(Vec::<(u64, TcpStream)>::new()));
                    let accept_clients = clients.clone();
                    let channels = channels.clone();
                    links.threads.push(std::thread::spawn(move || {
                        // (connection, channel, stream, bytes not yet a whole frame)
                        let mut readers: Vec<(u64, ChannelId, TcpStream, Vec<u8>)> = Vec::new();
                        let mut buf = vec![0u8; 65_536];
                        let mut next_conn = 0u64;
                        let mut refused = 0u64;
                        while !stop.load(Ordering::Relaxed) {
                            let mut idle = true;
                            if let Ok((s, from)) = listener.accept() {
                                idle = false;
                                if readers.len() >= MAX_TCP_CLIENTS {
                                    // Closed at once (dropped): the cap holds descriptors too.
                                    refused += 1;
                                    if refused == 1 {
                                        eprintln!(
                                            "autopilot: {name}: {MAX_TCP_CLIENTS} clients already; closing the connection from {from} and further ones while full"
                                        );
                                    }
                                    drop(s);
                                } else {
                                    let _ = s.set_nodelay(true);
                                    let _ = s.set_nonblocking(true);
                                    if let Ok(w) = s.try_clone() {
                                        let conn = next_conn;
                                        next_conn += 1;
                                        let ch = channels
                                            .lock()
                                            .expect("channels")
                                            .open(id, Peer::Tcp(conn, from));
                                        accept_clients.lock().expect("clients lock").push((conn, w));
                                        if !notify(&tx, Incoming::Opened(ch, format!("{name} from {from}"))) {
                                            return;
                                        }
                                        readers.push((conn, ch, s, Vec::new()));
                                    }
                                }
                            }
                            let mut closed = Vec::new();
                            for (i, (_, ch, s, pending)) in readers.iter_mut().enumerate() {
                                match s.read(&mut buf) {
                                    Ok(0) => closed.push(i),
                                    Ok(n) => {
                                        idle = false;
                                        pending.extend_from_slice(&buf[..n]);
                                        for frame in split_frames(pending) {
                                            if !notify(&tx, Incoming::Data(*ch, frame)) {
                                                return;
                                            }
                                        }
                                    }
                                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
                                    Err(_) => closed.push(i),
                                }
                            }
                            for i in closed.into_iter().rev() {
                                let (conn, _, _, _) = readers.remove(i);
                                accept_clients
                                    .lock()
                                    .expect("clients lock")
                                    .retain(|(c, _)| *c != conn);
                                let mut c = channels.lock().expect("channels");
                                if let Some(ch) = c.find_tcp(id, conn) {
                                    let _ = tx.send(Incoming::Closed(ch));
                                    c.slots[ch] = None;
                                }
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

    /// What arrived (and which peers came and went) so far, in order.
    pub fn try_recv(&self) -> Option<Incoming> {
        self.rx.try_recv().ok()
    }

    /// The channels open now (every peer of every link).
    pub fn open_channels(&self) -> Vec<ChannelId> {
        let c = self.channels.lock().expect("channels");
        (0..c.slots.len())
            .filter(|&i| c.slots[i].is_some())
            .collect()
    }

    /// Sends bytes to one peer. Errors are not fatal: a ground station that is not running is
    /// normal; a channel that has closed meanwhile sends nothing.
    /// The channel's peer address: the UDP sender (or udpout target), the TCP client.
    pub fn peer_addr(&self, channel: ChannelId) -> Option<SocketAddr> {
        let c = self.channels.lock().expect("channels");
        c.slots
            .get(channel)
            .and_then(Option::as_ref)
            .map(|ch| match ch.peer {
                Peer::Udp(a) | Peer::Tcp(_, a) => a,
            })
    }

    pub fn send(&self, channel: ChannelId, bytes: &[u8]) {
        let target = {
            let c = self.channels.lock().expect("channels");
            match c.slots.get(channel).and_then(Option::as_ref) {
                Some(Channel {
                    link,
                    peer: Peer::Udp(a),
                    ..
                }) => Some((*link, Some(*a), 0)),
                Some(Channel {
                    link,
                    peer: Peer::Tcp(n, _),
                    ..
                }) => Some((*link, None, *n)),
                None => None,
            }
        };
        let Some((link, addr, conn)) = target else {
            return;
        };
        match (&self.sinks[link], addr) {
            (Sink::Udp { socket }, Some(a)) => {
                let _ = socket.send_to(bytes, a);
            }
            (Sink::Tcp { clients }, None) => {
                let mut c = clients.lock().expect("clients lock");
                c.retain_mut(|(n, s)| {
                    if *n != conn {
                        return true;
                    }
                    // Non-blocking: a client that cannot keep up is dropped, not waited for
                    // (its reader sees the closed stream and closes the channel).
                    match s.write_all(bytes) {
                        Ok(()) => true,
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => true,
                        Err(_) => {
                            let _ = s.shutdown(std::net::Shutdown::Both);
                            false
                        }
                    }
                });
            }
            _ => {}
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

/// Where a udpout socket binds: loopback for a loopback target (reachable from this machine
/// only), every interface otherwise (a ground station elsewhere must be routable).
fn udpout_bind(to: &SocketAddr) -> SocketAddr {
    if to.ip().is_loopback() {
        SocketAddr::from(([127, 0, 0, 1], 0))
    } else {
        SocketAddr::from(([0, 0, 0, 0], 0))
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
