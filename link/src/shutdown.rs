//! Orderly shutdown for the binaries: SIGINT and SIGTERM set a flag the main loop polls, and
//! optionally so does the end of standard input. The `sitl` launcher gives each child a pipe on
//! stdin and closes it to stop the child; if the launcher itself is killed, the pipe closes too,
//! so no child outlives it.
//!
//! A loop that waits in a socket's receive registers the socket with [`wake_on_stop`]: when the
//! flag is set, an empty datagram is sent to it, so the loop sees the flag at once rather than
//! when its receive times out (without the wake every `sitl` run ended ~50 ms after the
//! autopilot had exited, the simulator's answer timeout then).

use std::io::Read;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::iterator::Signals;

/// Where to send the wake-up datagram when the flag is set.
static WAKE: Mutex<Vec<SocketAddr>> = Mutex::new(Vec::new());

/// Installs the handlers and returns the flag.
pub fn install(watch_stdin: bool) -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    // The flag at once (as the signal arrives), the wake-up from a thread.
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))?;
    }
    let mut signals = Signals::new([SIGINT, SIGTERM])?;
    let flag = Arc::clone(&stop);
    std::thread::Builder::new()
        .name("signal-watch".into())
        .spawn(move || {
            for _ in signals.forever() {
                stop_now(&flag);
            }
        })?;
    if watch_stdin {
        let flag = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("stdin-watch".into())
            .spawn(move || {
                let mut buf = [0u8; 64];
                let mut stdin = std::io::stdin();
                while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
                stop_now(&flag);
            })?;
    }
    Ok(stop)
}

/// How a binary ends on an error: `NAME: error: ...` with its causes on stderr, exit status 1.
/// `result` is what the binary's main work returned; its value on success is handed back.
pub fn or_exit<T, E: std::fmt::Display>(name: &str, result: Result<T, E>) -> T {
    result.unwrap_or_else(|e| {
        eprintln!("{name}: error: {e:#}");
        std::process::exit(1)
    })
}

/// Sends an empty datagram to `addr` (a socket of this process; an unspecified address means
/// the loopback) when the stop flag is set. Empty datagrams decode as nothing.
pub fn wake_on_stop(addr: SocketAddr) {
    WAKE.lock().unwrap_or_else(|e| e.into_inner()).push(addr);
}

/// Sends an empty datagram to `addr` now (a socket of this process bound there, blocked in a
/// receive, returns at once; an unspecified address means the loopback).
pub fn wake(addr: SocketAddr) {
    let target = local(addr);
    let any: IpAddr = match target {
        SocketAddr::V4(_) => Ipv4Addr::UNSPECIFIED.into(),
        SocketAddr::V6(_) => Ipv6Addr::UNSPECIFIED.into(),
    };
    if let Ok(socket) = UdpSocket::bind(SocketAddr::new(any, 0)) {
        let _ = socket.send_to(&[], target);
    }
}

fn local(addr: SocketAddr) -> SocketAddr {
    let ip = match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(ip) if ip.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        ip => ip,
    };
    SocketAddr::new(ip, addr.port())
}

fn stop_now(flag: &AtomicBool) {
    flag.store(true, Ordering::Relaxed);
    let targets = WAKE.lock().unwrap_or_else(|e| e.into_inner()).clone();
    for target in targets {
        wake(target);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    #[test]
    fn stopping_wakes_a_registered_socket_at_once() {
        let socket = UdpSocket::bind("0.0.0.0:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        wake_on_stop(socket.local_addr().unwrap());
        let flag = AtomicBool::new(false);
        let started = Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| stop_now(&flag));
            let mut buf = [0u8; 8];
            let (n, _) = socket
                .recv_from(&mut buf)
                .expect("woken before the timeout");
            assert_eq!(n, 0);
        });
        assert!(flag.load(Ordering::Relaxed));
        assert!(started.elapsed() < Duration::from_secs(5));
    }
}
