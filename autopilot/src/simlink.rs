//! The simulator link's transport (I/O shell): UDP, or TCP either way round.
//!
//! * `udp` (`--sim HOST:PORT` or `udp:HOST:PORT`, the default): the autopilot sends to the
//!   simulator's address (HEARTBEATs until frames come) and answers whoever sent the frame:
//!   our simulator, jMAVSim's `-udp PORT` (which answers its first peer only). A simulator
//!   that sends first to a fixed autopilot port (Gazebo Classic's plugin over UDP, to PX4's
//!   14560) is served with `--bind 127.0.0.1:14560`.
//! * `tcp` (`--sim tcp:HOST:PORT`): the autopilot connects, retrying every 500 ms, as PX4's
//!   simulator_mavlink does to 4560, where jMAVSim's `-tcp` and Gazebo Classic's plugin
//!   listen; a dropped connection is made again.
//! * `tcpin` (`--sim tcpin:HOST:PORT`): the autopilot listens there and takes one simulator
//!   connection at a time, for a simulator that connects; a dropped one is waited for again.
//!
//! Over TCP the byte stream is cut into whole MAVLink frames ([`link::codec::complete_prefix`])
//! and each receive hands back what is whole, like a datagram (any grouping of a frame's
//! messages is accepted, see the node).

use std::io::{self, ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::Duration;

use link::udp::LockstepSocket;

/// Where and how the simulator is reached.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimLinkSpec {
    /// Send to the simulator at this address.
    Udp(SocketAddr),
    /// Connect to the simulator's TCP port here (PX4's way).
    Tcp(SocketAddr),
    /// Listen here for the simulator's TCP connection.
    TcpIn(SocketAddr),
}

impl SimLinkSpec {
    /// `HOST:PORT` or `udp:HOST:PORT` (UDP to the simulator), `tcp:HOST:PORT` (TCP to the
    /// simulator), `tcpin:HOST:PORT` (TCP, the autopilot listening).
    pub fn parse(s: &str) -> Result<Self, String> {
        let (kind, addr) = match s.split_once(':') {
            Some((k @ ("udp" | "tcp" | "tcpin"), rest)) => (k, rest),
            Some(("udpin" | "udpout" | "tcpout", _)) => {
                return Err(format!(
                    "{s:?}: the simulator link is udp:HOST:PORT (the simulator's address, the \
                     default form), tcp:HOST:PORT (connect to it, as PX4 to 4560) or \
                     tcpin:HOST:PORT (listen for it)"
                ))
            }
            _ => ("udp", s),
        };
        let addr: SocketAddr = addr.parse().map_err(|_| {
            format!(
                "{s:?} is not a simulator link: use HOST:PORT with a numeric IP, e.g. \
                 127.0.0.1:4560, or tcpin:0.0.0.0:4560"
            )
        })?;
        Ok(match kind {
            "tcp" => Self::Tcp(addr),
            "tcpin" => Self::TcpIn(addr),
            _ => Self::Udp(addr),
        })
    }

    pub fn addr(&self) -> SocketAddr {
        match self {
            Self::Udp(a) | Self::Tcp(a) | Self::TcpIn(a) => *a,
        }
    }
}

impl std::fmt::Display for SimLinkSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Udp(a) => write!(f, "udp://{a}"),
            Self::Tcp(a) => write!(f, "tcp://{a}"),
            Self::TcpIn(a) => write!(f, "tcpin://{a}"),
        }
    }
}

/// An open simulator link.
#[derive(Debug)]
pub enum SimLink {
    Udp(LockstepSocket),
    Tcp(TcpLink),
}

#[derive(Debug)]
pub struct TcpLink {
    /// Listening (`tcpin`), or `None`: connecting to `remote` (`tcp`).
    listener: Option<TcpListener>,
    remote: SocketAddr,
    /// The last connection attempt (`tcp`), retried every [`TCP_RETRY`].
    tried_at: Option<std::time::Instant>,
    stream: Option<(TcpStream, SocketAddr)>,
    buf: Vec<u8>,
}

/// How often a `tcp` link tries to connect again (PX4: 500 us; a simulator starting takes
/// seconds, and a refused attempt costs a system call).
const TCP_RETRY: Duration = Duration::from_millis(200);

/// Longest wait for a connection or bytes per call in TCP mode when the caller allows more (the
/// ground-station waker is UDP only, so the loop comes round this often).
const TCP_POLL: Duration = Duration::from_millis(5);

impl SimLink {
    /// Opens the link: UDP binds `bind`; TCP listens on the spec's address.
    pub fn open(spec: SimLinkSpec, bind: SocketAddr, spin: Duration) -> io::Result<Self> {
        match spec {
            SimLinkSpec::Udp(_) => Ok(Self::Udp(LockstepSocket::bind(bind, spin)?)),
            SimLinkSpec::TcpIn(addr) => {
                let listener = TcpListener::bind(addr)?;
                listener.set_nonblocking(true)?;
                Ok(Self::Tcp(TcpLink {
                    listener: Some(listener),
                    remote: addr,
                    tried_at: None,
                    stream: None,
                    buf: Vec::with_capacity(4096),
                }))
            }
            SimLinkSpec::Tcp(addr) => Ok(Self::Tcp(TcpLink {
                listener: None,
                remote: addr,
                tried_at: None,
                stream: None,
                buf: Vec::with_capacity(4096),
            })),
        }
    }

    /// The local address (the UDP socket's, where TCP listens, or the connection's end).
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        match self {
            Self::Udp(s) => s.local_addr(),
            Self::Tcp(t) => match (&t.listener, &t.stream) {
                (Some(l), _) => l.local_addr(),
                (None, Some((s, _))) => s.local_addr(),
                (None, None) => Err(io::Error::new(ErrorKind::NotConnected, "not connected")),
            },
        }
    }

    /// The UDP socket's address, which the ground-station links wake on an arrival.
    pub fn wake_addr(&self) -> Option<SocketAddr> {
        match self {
            Self::Udp(s) => s.local_addr().ok(),
            Self::Tcp(_) => None,
        }
    }

    /// Whether a simulator is there to send to (UDP: always; TCP: connected).
    pub fn has_peer(&self) -> bool {
        match self {
            Self::Udp(_) => true,
            Self::Tcp(t) => t.stream.is_some(),
        }
    }

    /// Sends `buf` to `to` (UDP) or down the connection (TCP; `to` is its peer).
    pub fn send_to(&mut self, buf: &[u8], to: SocketAddr) -> io::Result<()> {
        match self {
            Self::Udp(s) => s.send_to(buf, to),
            Self::Tcp(t) => t.send(buf),
        }
    }

    /// One datagram (UDP), or the whole MAVLink frames that have come (TCP), into `buf`.
    pub fn recv(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, SocketAddr)>> {
        match self {
            Self::Udp(s) => s.recv(buf, timeout),
            Self::Tcp(t) => t.recv(buf, timeout.min(TCP_POLL)),
        }
    }
}

impl TcpLink {
    fn send(&mut self, buf: &[u8]) -> io::Result<()> {
        let Some((stream, _)) = self.stream.as_mut() else {
            return Ok(());
        };
        match stream.write_all(buf) {
            Ok(()) => Ok(()),
            Err(e) if lost(&e) => {
                let why = format!("closed the connection ({e})");
                self.drop_connection(&why);
                Ok(())
            }
            Err(e) => Err(e),
        }
    }

    /// The simulator went away: says so, forgets the connection (and what it half sent); the
    /// next receive waits for (or makes) a new one.
    fn drop_connection(&mut self, why: &str) {
        if let Some((_, peer)) = self.stream.take() {
            eprintln!("autopilot: simulator at tcp://{peer} {why}");
        }
        self.buf.clear();
    }

    fn recv(
        &mut self,
        out: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, SocketAddr)>> {
        if self.stream.is_none() {
            let (stream, peer) = match &self.listener {
                Some(listener) => match listener.accept() {
                    Ok(s) => s,
                    Err(e) if e.kind() == ErrorKind::WouldBlock => {
                        std::thread::sleep(timeout);
                        return Ok(None);
                    }
                    Err(e) => return Err(e),
                },
                None => {
                    if self.tried_at.is_some_and(|t| t.elapsed() < TCP_RETRY) {
                        std::thread::sleep(timeout);
                        return Ok(None);
                    }
                    self.tried_at = Some(std::time::Instant::now());
                    match TcpStream::connect_timeout(&self.remote, Duration::from_millis(200)) {
                        Ok(s) => (s, self.remote),
                        // Not listening yet: try again later.
                        Err(_) => return Ok(None),
                    }
                }
            };
            stream.set_nonblocking(false)?;
            // Small frames both ways, one per lockstep step: never wait to coalesce.
            stream.set_nodelay(true)?;
            eprintln!("autopilot: simulator connected over tcp://{peer}");
            self.stream = Some((stream, peer));
            self.buf.clear();
        }
        let Some(peer) = self.stream.as_ref().map(|s| s.1) else {
            return Ok(None);
        };
        loop {
            if let Some(n) = self.take_frames(out) {
                return Ok(Some((n, peer)));
            }
            let Some((stream, _)) = self.stream.as_mut() else {
                return Ok(None);
            };
            stream.set_read_timeout(Some(timeout.max(Duration::from_micros(100))))?;
            let mut chunk = [0u8; 4096];
            match stream.read(&mut chunk) {
                Ok(0) => {
                    self.drop_connection("closed the connection");
                    return Ok(None);
                }
                Ok(n) => self.buf.extend_from_slice(&chunk[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                    return Ok(None)
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if lost(&e) => {
                    self.drop_connection(&format!("dropped the connection ({e})"));
                    return Ok(None);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Moves the whole frames at the front of the buffer into `out` (at most its length).
    fn take_frames(&mut self, out: &mut [u8]) -> Option<usize> {
        let whole = link::codec::complete_prefix(&self.buf[..self.buf.len().min(out.len())]);
        if whole == 0 {
            if self.buf.len() > out.len() {
                // Nothing whole in a full buffer: not MAVLink; drop it rather than stall.
                self.buf.clear();
            }
            return None;
        }
        out[..whole].copy_from_slice(&self.buf[..whole]);
        self.buf.drain(..whole);
        Some(whole)
    }
}

fn lost(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionReset
            | ErrorKind::ConnectionAborted
            | ErrorKind::BrokenPipe
            | ErrorKind::UnexpectedEof
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_with_a_clear_error() {
        let a: SocketAddr = "127.0.0.1:4560".parse().unwrap();
        assert_eq!(
            SimLinkSpec::parse("127.0.0.1:4560"),
            Ok(SimLinkSpec::Udp(a))
        );
        assert_eq!(
            SimLinkSpec::parse("udp:127.0.0.1:4560"),
            Ok(SimLinkSpec::Udp(a))
        );
        assert_eq!(
            SimLinkSpec::parse("tcpin:127.0.0.1:4560"),
            Ok(SimLinkSpec::TcpIn(a))
        );
        assert_eq!(
            SimLinkSpec::parse("tcp:127.0.0.1:4560"),
            Ok(SimLinkSpec::Tcp(a))
        );
        let e = SimLinkSpec::parse("udpin:127.0.0.1:4560").unwrap_err();
        assert!(e.contains("tcpin:HOST:PORT"), "{e}");
        let e = SimLinkSpec::parse("localhost:4560").unwrap_err();
        assert!(e.contains("numeric IP"), "{e}");
        assert_eq!(SimLinkSpec::TcpIn(a).to_string(), "tcpin://127.0.0.1:4560");
    }

    /// A TCP simulator's bytes come back as whole frames, however the stream cut them.
    #[test]
    fn tcp_frames_are_reassembled_across_reads() {
        use link::codec::{encode, Decoder};
        use link::mavlink::{MavHeader, MavlinkVersion};
        let spec = SimLinkSpec::TcpIn("127.0.0.1:0".parse().unwrap());
        let mut link = SimLink::open(spec, "127.0.0.1:0".parse().unwrap(), Duration::ZERO).unwrap();
        let addr = link.local_addr().unwrap();
        let mut bytes = Vec::new();
        for i in 0..3u8 {
            let hb = link::MavMessage::HEARTBEAT(link::common::HEARTBEAT_DATA {
                custom_mode: u32::from(i),
                ..Default::default()
            });
            encode(MavlinkVersion::V2, MavHeader::default(), &hb, &mut bytes);
        }
        let sender = std::thread::spawn(move || {
            let mut s = TcpStream::connect(addr).unwrap();
            // Cut mid-frame: 7 bytes, then the rest in two pieces.
            s.write_all(&bytes[..7]).unwrap();
            std::thread::sleep(Duration::from_millis(30));
            s.write_all(&bytes[7..20]).unwrap();
            std::thread::sleep(Duration::from_millis(30));
            s.write_all(&bytes[20..]).unwrap();
            std::thread::sleep(Duration::from_millis(200));
        });
        let mut got = Vec::new();
        let mut buf = [0u8; 1024];
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        while got.len() < 3 && std::time::Instant::now() < deadline {
            if let Some((n, _)) = link.recv(&mut buf, Duration::from_millis(20)).unwrap() {
                Decoder::new().decode(&buf[..n], |f| {
                    if let Ok(link::MavMessage::HEARTBEAT(h)) = f.message {
                        got.push(h.custom_mode)
                    }
                });
            }
        }
        sender.join().unwrap();
        assert_eq!(got, vec![0, 1, 2]);
    }
}
