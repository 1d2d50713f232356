//! The ground-station surface (issue 18): what the links expose and to whom. Real `sitl`
//! serving ground stations, real UDP and TCP sockets, every wait bounded.

use std::io::Read;
use std::net::{TcpStream, UdpSocket};
use std::time::{Duration, Instant};

use link::codec::{encode, Decoder};
use link::common::*;
use link::mavlink::{MavHeader, MavlinkVersion};
use link::MavMessage;
use tests::clients::{free_tcp_port, free_udp_port, scratch, wait_until, ServingSitl};

fn serve(name: &str, links: &[String]) -> ServingSitl {
    let mut args: Vec<String> = vec!["--speed".into(), "1".into()];
    for l in links {
        args.extend(["--gcs".into(), l.clone()]);
    }
    ServingSitl::serve_in(env!("CARGO_BIN_EXE_sitl").as_ref(), &scratch(name), &args)
}

fn bytes(msg: &MavMessage, sys: u8) -> Vec<u8> {
    let mut out = Vec::new();
    let h = MavHeader {
        system_id: sys.into(),
        component_id: 190,
        sequence: 0,
    };
    encode(MavlinkVersion::V2, h, msg, &mut out);
    out
}

fn gcs_heartbeat(sys: u8) -> Vec<u8> {
    bytes(
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::default()
        }),
        sys,
    )
}

/// A UDP client of a `udpin` link on `port` (its own ephemeral port, loopback).
fn client(port: u16) -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    s
}

/// The vehicle's messages that reach `sock` within `d`.
fn received(sock: &UdpSocket, d: Duration) -> Vec<MavMessage> {
    let mut out = Vec::new();
    let mut dec = Decoder::new();
    let mut buf = [0u8; 2048];
    let end = Instant::now() + d;
    while Instant::now() < end {
        if let Ok(n) = sock.recv(&mut buf) {
            dec.decode(&buf[..n], |f| {
                if let Ok(m) = f.message {
                    out.push(m);
                }
            });
        }
    }
    out
}

fn heartbeats(msgs: &[MavMessage]) -> usize {
    msgs.iter()
        .filter(|m| matches!(m, MavMessage::HEARTBEAT(_)))
        .count()
}

/// Says hello until the vehicle answers (it learns a udpin peer when it writes).
fn connect(sock: &UdpSocket, sys: u8) {
    let end = Instant::now() + Duration::from_secs(20);
    while Instant::now() < end {
        let _ = sock.send(&gcs_heartbeat(sys));
        if heartbeats(&received(sock, Duration::from_millis(300))) > 0 {
            return;
        }
    }
    panic!("no HEARTBEAT from the vehicle within 20 s");
}

#[test]
fn udpout_links_to_this_machine_bind_loopback_only() {
    let port = free_udp_port();
    let sitl = serve("surface-udpout", &[format!("udpout:127.0.0.1:{port}")]);
    let listener = UdpSocket::bind(("127.0.0.1", port)).unwrap();
    listener
        .set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    wait_until(
        Duration::from_secs(20),
        Duration::from_millis(10),
        || heartbeats(&received(&listener, Duration::from_millis(100))) > 0,
        || format!("no HEARTBEAT on udpout:{port}:\n{}", sitl.log()),
    );
    // The vehicle's socket is the HEARTBEAT's source; the log says what it bound.
    let line = sitl
        .log()
        .lines()
        .find(|l| l.contains(&format!("ground-station link udpout:127.0.0.1:{port}")))
        .map(str::to_string)
        .unwrap_or_default();
    assert!(line.contains("(local 127.0.0.1:"), "{line}");
}

#[test]
fn one_peers_message_interval_leaves_the_other_peers_streams_alone() {
    let port = free_udp_port();
    let _sitl = serve("surface-interval", &[format!("udpin:127.0.0.1:{port}")]);
    let (a, b) = (client(port), client(port));
    connect(&a, 201);
    connect(&b, 202);
    // A stops the HEARTBEAT (interval -1) for itself.
    let stop = link::command_long(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        (1, 1),
    );
    a.send(&bytes(&stop, 201)).unwrap();
    let acked = received(&a, Duration::from_millis(500)).into_iter().any(|m| {
        matches!(m, MavMessage::COMMAND_ACK(k) if k.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
            && k.result == MavResult::MAV_RESULT_ACCEPTED)
    });
    assert!(acked, "SET_MESSAGE_INTERVAL not accepted");
    // Both keep talking (so neither is pruned); over 3 s A hears no HEARTBEAT, B one a second.
    let end = Instant::now() + Duration::from_secs(3);
    let (mut to_a, mut to_b) = (0, 0);
    while Instant::now() < end {
        a.send(&gcs_heartbeat(201)).unwrap();
        b.send(&gcs_heartbeat(202)).unwrap();
        to_a += heartbeats(&received(&a, Duration::from_millis(250)));
        to_b += heartbeats(&received(&b, Duration::from_millis(250)));
    }
    assert_eq!(to_a, 0, "A asked for no HEARTBEAT");
    assert!(to_b >= 2, "B's HEARTBEAT stream went on: {to_b}");
}

#[test]
fn udpin_serves_at_most_16_peers_and_forgets_silent_ones() {
    let port = free_udp_port();
    let sitl = serve("surface-udpin-cap", &[format!("udpin:127.0.0.1:{port}")]);
    let first = client(port);
    connect(&first, 200);
    // 24 one-datagram senders (as spoofed sources would be).
    let crowd: Vec<UdpSocket> = (0..24).map(|_| client(port)).collect();
    for (i, s) in crowd.iter().enumerate() {
        s.send(&gcs_heartbeat(100 + i as u8)).unwrap();
    }
    std::thread::sleep(Duration::from_millis(1500));
    let served = crowd
        .iter()
        .filter(|s| !received(s, Duration::from_millis(20)).is_empty())
        .count();
    assert_eq!(served, 15, "16 peers in all, the first included");
    assert!(sitl.log().contains("16 peers already"), "{}", sitl.log());
    // All silent for 10 s: forgotten, no more telemetry to them.
    let quiet_until = Instant::now() + Duration::from_secs(11);
    while Instant::now() < quiet_until {
        for s in &crowd {
            received(s, Duration::from_millis(1));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    for s in &crowd {
        received(s, Duration::from_millis(5)); // what was still under way
    }
    std::thread::sleep(Duration::from_millis(1500));
    let still = crowd
        .iter()
        .filter(|s| !received(s, Duration::from_millis(20)).is_empty())
        .count();
    assert_eq!(still, 0, "silent peers still streamed to");
    // And a new peer is served again.
    let late = client(port);
    connect(&late, 250);
}

#[test]
fn tcpin_serves_at_most_16_clients_and_closes_more_at_once() {
    let port = free_tcp_port();
    let sitl = serve("surface-tcp-cap", &[format!("tcpin:127.0.0.1:{port}")]);
    let connect = || {
        let end = Instant::now() + Duration::from_secs(20);
        loop {
            match TcpStream::connect(("127.0.0.1", port)) {
                Ok(s) => return s,
                Err(_) if Instant::now() < end => std::thread::sleep(Duration::from_millis(50)),
                Err(e) => panic!("cannot connect to tcpin:{port}: {e}"),
            }
        }
    };
    let mut kept: Vec<TcpStream> = (0..16).map(|_| connect()).collect();
    std::thread::sleep(Duration::from_millis(300));
    let mut extra: Vec<TcpStream> = (0..4).map(|_| connect()).collect();
    // The extra ones are closed by the vehicle: a read ends (0 bytes or an error) in time.
    for s in &mut extra {
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = [0u8; 512];
        let mut closed = false;
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => {
                    closed = true;
                    break;
                }
                Ok(_) => {} // telemetry: not closed
            }
        }
        assert!(closed, "a 17th+ client was served:\n{}", sitl.log());
    }
    // The 16 get telemetry.
    for s in &mut kept {
        s.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
        let mut buf = [0u8; 512];
        assert!(
            matches!(s.read(&mut buf), Ok(n) if n > 0),
            "a client within the cap got nothing"
        );
    }
    assert!(sitl.log().contains("16 clients already"), "{}", sitl.log());
}
