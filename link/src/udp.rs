//! A UDP endpoint for the lockstep simulator link.
//!
//! A blocking `recv` costs a scheduler wake-up (~50 us round trip on loopback here), which caps a
//! 250 Hz lockstep at about 70x real time. [`LockstepSocket::recv`] first polls the
//! non-blocking socket for a short spin window (the peer usually answers within microseconds),
//! and only then blocks with a timeout, so an idle peer costs no CPU beyond the window.
//!
//! On a busy machine a bare spin starves the very peer it waits for (measured: 22x beside one
//! process burning a core, 2x beside two, against ~300x quiet). So the spin adapts: it polls
//! without yielding for [`PURE_SPIN`] while answers come that fast, yields between polls
//! after that (`sched_yield` hands a runnable peer the core at once), and polls without
//! yielding again for a while once a yield comes back only after another process's whole
//! slice (every core busy: each yield would give a slice away). `sitl-bench --contention N`
//! measures it (BENCHMARKS.md, "Speed on a busy machine").

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// Largest datagram the link carries (several MAVLink frames).
pub const MAX_DATAGRAM: usize = 32768;

/// Longest a receive polls without yielding. On a quiet machine the peer answers within this
/// (its step takes a few microseconds), and a poll loop with no system call between the reads
/// answers soonest. On a busy one the peer may be waiting for this very core: every
/// microsecond spun is one it does not run, so the window adapts ([`LockstepSocket::recv`]).
pub const PURE_SPIN: Duration = Duration::from_micros(12);
/// What an answer within the window adds back to it.
const PURE_SPIN_STEP: Duration = Duration::from_micros(1);

#[derive(Debug)]
pub struct LockstepSocket {
    socket: UdpSocket,
    /// How long to busy-poll before blocking.
    pub spin: Duration,
    /// The current no-yield window: [`PURE_SPIN`] while answers come within it, none after
    /// one that did not, growing back by [`PURE_SPIN_STEP`] per answer within it.
    pure_spin: Duration,
    /// Receives left that poll without yielding for the whole spin window: after a yield that
    /// handed the core away for a whole slice (every core busy), a yield gives the core to
    /// another process for its slice each time, while a poll keeps it for as long as the
    /// scheduler lets this process run, which is when its peer's answer can be taken.
    spin_next: u32,
    blocking: bool,
}

/// Receives that poll without yielding after a yield that gave the core away for a whole
/// slice, before yielding is tried again.
const SPIN_RUN: u32 = 64;
/// A yield that returns after this handed the core to another process for its slice.
const SATURATED_YIELD: Duration = Duration::from_micros(500);

impl LockstepSocket {
    pub fn bind(addr: SocketAddr, spin: Duration) -> io::Result<Self> {
        let socket = UdpSocket::bind(addr)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            spin,
            pure_spin: PURE_SPIN,
            spin_next: 0,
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
        let no_yield = self.spin_next > 0;
        self.spin_next = self.spin_next.saturating_sub(1);
        loop {
            if self.blocking {
                self.socket.set_nonblocking(true)?;
                self.blocking = false;
            }
            match self.socket.recv_from(buf) {
                Ok(r) => {
                    self.adapt(start.elapsed());
                    return Ok(Some(r));
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                Err(e) if transient(&e) => {}
                Err(e) => return Err(e),
            }
            let elapsed = start.elapsed();
            if elapsed >= timeout {
                return Ok(None);
            }
            if elapsed < spin {
                if no_yield || elapsed < self.pure_spin {
                    std::hint::spin_loop();
                } else {
                    // Then yield, not spin: on a busy machine the peer we wait for may be
                    // runnable on this very core, and sched_yield hands it the core at once (on
                    // an idle core it returns at once).
                    let t = Instant::now();
                    std::thread::yield_now();
                    if t.elapsed() >= SATURATED_YIELD {
                        // Another process had the core for a whole slice: every core is busy.
                        self.spin_next = SPIN_RUN;
                    }
                }
                continue;
            }
            // Slow path: block for the rest of the timeout.
            self.socket.set_nonblocking(false)?;
            self.blocking = true;
            let rest = (timeout - elapsed).max(Duration::from_micros(100));
            self.socket.set_read_timeout(Some(rest))?;
            match self.socket.recv_from(buf) {
                Ok(r) => {
                    self.adapt(start.elapsed());
                    return Ok(Some(r));
                }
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

impl LockstepSocket {
    /// An answer after `waited`: one within [`PURE_SPIN`] grows the no-yield window back
    /// towards it; a later one means the peer did not run meanwhile (a busy machine), so the
    /// next receives yield at once.
    fn adapt(&mut self, waited: Duration) {
        self.pure_spin = if waited <= PURE_SPIN {
            (self.pure_spin + PURE_SPIN_STEP).min(PURE_SPIN)
        } else {
            Duration::ZERO
        };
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

    #[test]
    fn a_late_answer_drops_the_no_yield_window_and_prompt_ones_grow_it_back() {
        let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let mut a = LockstepSocket::bind(any, Duration::from_micros(300)).unwrap();
        assert_eq!(a.pure_spin, PURE_SPIN);
        a.adapt(PURE_SPIN + Duration::from_micros(1));
        assert_eq!(a.pure_spin, Duration::ZERO);
        for k in 1..=3u32 {
            a.adapt(Duration::from_micros(2));
            assert_eq!(a.pure_spin, PURE_SPIN_STEP * k);
        }
        for _ in 0..100 {
            a.adapt(Duration::ZERO);
        }
        assert_eq!(a.pure_spin, PURE_SPIN);
    }

    #[test]
    fn a_receive_in_a_no_yield_run_still_gets_its_datagram_and_the_run_ends() {
        let any: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let mut a = LockstepSocket::bind(any, Duration::from_micros(300)).unwrap();
        let b = LockstepSocket::bind(any, Duration::ZERO).unwrap();
        a.spin_next = 2;
        let mut buf = [0u8; 64];
        for i in 0..3u8 {
            b.send_to(&[i], a.local_addr().unwrap()).unwrap();
            let (n, _) = a.recv(&mut buf, Duration::from_secs(2)).unwrap().unwrap();
            assert_eq!(&buf[..n], &[i]);
        }
        assert_eq!(a.spin_next, 0);
    }
}
