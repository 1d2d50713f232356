//! A UDP endpoint for the lockstep simulator link.
//!
//! A blocking `recv` costs a scheduler wake-up (~50 us round trip on loopback here), which caps a
//! 250 Hz lockstep at about 70x real time. [`LockstepSocket::recv`] first polls the
//! non-blocking socket for a short spin window (the peer usually answers within microseconds),
//! and only then blocks with a timeout, so an idle peer costs no CPU beyond the window.

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Largest datagram the link carries (several MAVLink frames).
pub const MAX_DATAGRAM: usize = 32768;

#[derive(Debug)]
pub struct LockstepSocket {
    socket: UdpSocket,
    /// How long to busy-poll before blocking.
    pub spin: Duration,
    blocking: bool,
}

impl LockstepSocket {
    pub fn bind(addr: SocketAddr, spin: Duration) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            spin,
            blocking: false,
        })
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    pub fn send_to(&self, buf: &[u8], to: SocketAddr) -> io::Result<()> {
        match self.socket.send_to(buf, to) {
            Ok(_) => Ok(()),
            // Nobody listening yet (ICMP port unreachable from an earlier send): the peer may
            // not have started; the caller retries on its own schedule.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// Receives one datagram, waiting at most `timeout`. `Ok(None)` on timeout.
    pub fn recv(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, SocketAddr)>> {
        let start = Instant::now();
        let spin = self.spin.min(timeout);
        loop {
            if self.blocking {
                self.socket.set_nonblocking(true)?;
                self.blocking = false;
            }
            match self.socket.recv_from(buf) {
                Ok(r) => return Ok(Some(r)),
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) if transient(&e) => {}
                Err(e) => return Err(e),
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout {
                return Ok(None);
            }
            if elapsed < spin {
                std::hint::spin_loop();
                continue;
            }
            // Slow path: block for the rest of the timeout.
            self.socket.set_nonblocking(false)?;
            self.blocking = true;
            let rest = (timeout - elapsed).max(Duration::from_micros(100));
            self.socket.set_read_timeout(Some(rest))?;
            match self.socket.recv_from(buf) {
                Ok(r) => return Ok(Some(r)),
                Err(e)
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
                        || transient(&e) =>
                {
                    if start.elapsed() >= timeout {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(e),
            }
        }
    }
}

fn transient(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        ErrorKind::ConnectionRefused | ErrorKind::ConnectionReset | ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn receives_and_times_out() {
        let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let mut a = LockstepSocket::bind(any, Duration::from_micros(50)).unwrap();
        let b = LockstepSocket::bind(any, Duration::ZERO).unwrap();
        let mut buf = [0u8; 64];
        let t = Instant::now();
        assert!(a
            .recv(&mut buf, Duration::from_millis(20))
            .unwrap()
            .is_none());
        assert!(t.elapsed() >= Duration::from_millis(20));
        b.send_to(b"hello", a.local_addr().unwrap()).unwrap();
        let (n, from) = a.recv(&mut buf, Duration::from_secs(2)).unwrap().unwrap();
        assert_eq!(&buf[..n], b"hello");
        assert_eq!(from, b.local_addr().unwrap());
    }
}
