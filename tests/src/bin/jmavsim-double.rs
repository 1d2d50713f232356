//! `jmavsim-double`: a second lockstep simulator for the test suite that behaves on the wire
//! and physically like PX4's jMAVSim (`tests::jmavsim_double` has the model and lists where it
//! differs). This file is its I/O: the UDP or TCP link, the start, the lockstep loop, the
//! stops and the truth CSV.

use std::io::{BufWriter, ErrorKind, Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpStream, ToSocketAddrs, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Context, Result};
use clap::Parser;
use link::codec::Decoder;
use link::geo::Geodetic;
use link::mavlink::MavlinkVersion;
use link::MavMessage;
use nalgebra::Vector3;
use tests::jmavsim_double::{
    datagrams, encode_one, heartbeat, take_frames, Config, Double, Frame, Handled, PeerFilter,
    PeerVerdict, TruthRow, FRAME_MS,
};

const NAME: &str = "jmavsim-double";

/// A lockstep quadrotor simulator that behaves like PX4's jMAVSim (its default quad, its
/// sensors, its MAVLink HIL link), to fly our autopilot against a simulator that is not ours.
///
/// It listens on UDP (or connects over TCP), talks only to the first peer, waits for its
/// HEARTBEAT, then 500 ms, and starts the 250 Hz lockstep: it sends a frame (HIL_SENSOR; the
/// truth HIL_STATE_QUATERNION once asked for with SET_MESSAGE_INTERVAL 115; HIL_GPS at 5 Hz,
/// stamped when sent with a fix 200 ms old; a HEARTBEAT every simulated second and a
/// SYSTEM_TIME every 1000 frames), each message in a datagram of its own, stamped with the
/// Unix time in microseconds, and waits for a HIL_ACTUATOR_CONTROLS (motors 0..1 in
/// controls[0..4], PX4's order: front right, rear left, front left, rear right); each one
/// received steps the physics 4 ms and sends the next frame. A frame is never sent twice: if
/// it or its answer is lost, the double waits. A HEARTBEAT without the armed bit stops the
/// motors.
#[derive(Debug, Parser)]
#[command(
    version,
    after_help = "Examples:\n  \
    jmavsim-double --udp 0 --seed 1 &    (prints `jmavsim-double: listening on udp://127.0.0.1:PORT`)\n  \
    autopilot --vehicle jmavsim-quad --sim 127.0.0.1:PORT --scenario hover --no-gcs --no-log\n  \
    jmavsim-double --tcp 127.0.0.1:4560 --max-sim-time 60 --truth-csv truth.csv\n  \
    jmavsim-double --udp 0 --drop-datagram-at 12.5 --drop-answer-at 20\n\n\
    At exit it prints `jmavsim-double: frames N, sim time T s, answers N, ignored peers N, \
    dropped N` on stderr. Exit status 0 after any stop (signal, stdin, --max-sim-time, \
    --idle-timeout, the TCP peer closing), 1 on an error.\n\n\
    The vehicle is jMAVSim's default quad (link/vehicles/jmavsim-quad.toml: `--vehicle \
    jmavsim-quad` for the autopilot). An autopilot flying it needs a GPS delay of 200 ms \
    (PX4's EKF2_GPS_DELAY), the magnetic field's declination (2.72 deg) and inclination \
    (63.4 deg), epoch timestamps, jMAVSim's truth meanings (alt = 1000 x NED z, xacc..zacc = \
    NED acceleration x 1000), to resend its answer when a frame is lost, and an \
    accelerometer process noise that covers a ground stopping the vehicle with no \
    accelerometer impulse. Ours: autopilot --truth-alt local-down --param EKF2_GPS_DELAY=200 \
    --param EKF2_MAG_DECL=2.72 --param EKF2_ACC_NOISE=0.03 (README, \"Against another \
    simulator\")."
)]
struct Args {
    /// UDP port to listen on at 127.0.0.1 (jMAVSim's -udp; 0 = any free port). The bound
    /// address is printed on stderr as `jmavsim-double: listening on udp://127.0.0.1:PORT`.
    /// The first datagram names the peer (its content is discarded, as jMAVSim's setupHost
    /// does); later datagrams from other addresses are ignored and counted.
    #[arg(
        long,
        value_name = "PORT",
        default_value_t = 14560,
        conflicts_with_all = ["tcp", "tcp_connect"]
    )]
    udp: u16,
    /// Listen for the autopilot's TCP connection here instead, as jMAVSim's -tcp does (PX4
    /// connects to 4560; port 0 = any, printed as `jmavsim-double: listening on
    /// tcp://HOST:PORT`); the MAVLink messages then go as a byte stream.
    #[arg(long, value_name = "HOST:PORT", conflicts_with = "tcp_connect")]
    tcp: Option<String>,
    /// Connect to an autopilot listening on TCP here instead (`autopilot --sim tcpin:`),
    /// retrying every 100 ms for up to 10 s.
    #[arg(long, value_name = "HOST:PORT")]
    tcp_connect: Option<String>,
    /// Seed of all the noise (sensors, the GPS random walk, gusts): the same seed, epoch and
    /// answers give the same frames bit for bit.
    #[arg(long, value_name = "N", default_value_t = 1)]
    seed: u64,
    /// time_usec of the first frame, microseconds since the Unix epoch; the frames add the
    /// simulated time (4000 us per frame). Default: the wall clock at the start, rounded down
    /// to the millisecond (jMAVSim's clock has millisecond resolution).
    #[arg(long, value_name = "N")]
    epoch_us: Option<u64>,
    /// The origin LAT,LON,ALT (degrees, degrees, metres AMSL): where the vehicle starts, on the
    /// ground (jMAVSim's DEFAULT_ORIGIN_POS, or PX4_HOME_LAT/LON/ALT).
    #[arg(long, value_name = "LAT,LON,ALT", default_value = "47.397742,8.545594,488", value_parser = Geodetic::parse, allow_hyphen_values = true)]
    home: Geodetic,
    /// Wind N,E,D in m/s (the air's velocity, NED): the air relaxes to it with jMAVSim's 2 s
    /// time constant from calm at the start.
    #[arg(long, value_name = "N,E,D", default_value = "0,0,0", value_parser = parse_ned, allow_hyphen_values = true)]
    wind: Vector3<f64>,
    /// Gusts N,E,D in m/s: jMAVSim's wind deviation (its GUI build uses 6,8,0), one normal
    /// draw per frame scaling this vector. Default none.
    #[arg(long, value_name = "N,E,D", default_value = "0,0,0", value_parser = parse_ned, allow_hyphen_values = true)]
    wind_deviation: Vector3<f64>,
    /// Interval of the GPS fixes, ms (jMAVSim's default quad uses 50).
    #[arg(long, value_name = "MS", default_value_t = 200, value_parser = clap::value_parser!(u64).range(4..=10_000))]
    gps_interval_ms: u64,
    /// Age of a fix when it is sent (and stamped), ms: jMAVSim's gpsDelay.
    #[arg(long, value_name = "MS", default_value_t = 200, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    gps_delay_ms: u64,
    /// Wall-clock wait between the peer's first HEARTBEAT and the first frame, ms.
    #[arg(long, value_name = "MS", default_value_t = 500)]
    init_delay_ms: u64,
    /// Do not send the first HIL_SENSOR datagram at or after this simulated time (a lost
    /// frame: the double then waits for an answer, which comes only if the autopilot resends
    /// its last one). Repeatable.
    #[arg(long = "drop-datagram-at", value_name = "SECONDS", value_parser = parse_seconds, allow_hyphen_values = true)]
    drop_datagram_at: Vec<f64>,
    /// Ignore the first HIL_ACTUATOR_CONTROLS received at or after this simulated time (a
    /// lost answer). Repeatable.
    #[arg(long = "drop-answer-at", value_name = "SECONDS", value_parser = parse_seconds, allow_hyphen_values = true)]
    drop_answer_at: Vec<f64>,
    /// Stop once this much simulated time has been flown (the last frame is the one at or
    /// before it, its answer received).
    #[arg(long, value_name = "SECONDS", value_parser = parse_seconds, allow_hyphen_values = true)]
    max_sim_time: Option<f64>,
    /// Stop after this many wall-clock seconds without a datagram (or TCP bytes) from the
    /// peer, before the first one too.
    #[arg(long, value_name = "SECONDS", default_value = "30", value_parser = parse_positive_seconds)]
    idle_timeout: f64,
    /// Stop when standard input closes (as the `sitl` launcher stops its children), as well
    /// as on SIGINT or SIGTERM.
    #[arg(long)]
    watch_stdin: bool,
    /// Write the truth after every physics step here as CSV: t_s (simulated s since the
    /// start), n, e, d (m from the origin, NED), vn, ve, vd (m/s), roll, pitch, yaw (rad).
    /// A frame carries the state of the step before it (t_s 4 ms earlier), as jMAVSim's do.
    #[arg(long, value_name = "FILE")]
    truth_csv: Option<PathBuf>,
}

fn parse_ned(s: &str) -> Result<Vector3<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("{p:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [n, e, d] if v.iter().all(|x| x.is_finite() && x.abs() <= 100.0) => {
            Ok(Vector3::new(n, e, d))
        }
        [_, _, _] => Err(format!(
            "{s:?}: each component must be finite and within +-100 m/s"
        )),
        _ => Err(format!("expected N,E,D (three numbers, m/s), got {s:?}")),
    }
}

fn parse_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        Ok(v) => Err(format!(
            "{v} is not a time: seconds must be finite and >= 0"
        )),
        Err(e) => Err(format!("{s:?} is not a number of seconds: {e}")),
    }
}

fn parse_positive_seconds(s: &str) -> Result<f64, String> {
    match parse_seconds(s)? {
        v if v > 0.0 => Ok(v),
        v => Err(format!("{v}: must be more than 0 s")),
    }
}

/// Messages read from the link, with their sender's system id and MAVLink version.
type Incoming = Vec<(MavMessage, u8, MavlinkVersion)>;

enum Link {
    Udp {
        socket: UdpSocket,
        filter: PeerFilter,
    },
    Tcp {
        stream: TcpStream,
        rx: Vec<u8>,
    },
}

/// What one receive brought.
#[derive(Default)]
struct Received {
    messages: Incoming,
    /// Something came from the peer (for the idle timeout).
    from_peer: bool,
    /// The TCP peer closed the connection.
    closed: bool,
}

impl Link {
    fn udp(port: u16) -> Result<Self> {
        let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, port))
            .with_context(|| format!("--udp {port}: cannot bind 127.0.0.1:{port}"))?;
        let addr = socket.local_addr()?;
        eprintln!("{NAME}: listening on udp://{addr}");
        link::shutdown::wake_on_stop(addr);
        Ok(Link::Udp {
            socket,
            filter: PeerFilter::default(),
        })
    }

    /// Listens at `spec` and takes the first connection (jMAVSim's TCPMavLinkPort).
    fn tcp_listen(spec: &str, stop: &std::sync::atomic::AtomicBool) -> Result<Self> {
        let addrs: Vec<SocketAddr> = spec
            .to_socket_addrs()
            .with_context(|| format!("--tcp {spec}: expected HOST:PORT"))?
            .collect();
        let Some(&addr) = addrs.first() else {
            bail!("--tcp {spec}: the host has no address");
        };
        let listener = std::net::TcpListener::bind(addr)
            .with_context(|| format!("--tcp {spec}: cannot listen there"))?;
        eprintln!("{NAME}: listening on tcp://{}", listener.local_addr()?);
        listener.set_nonblocking(true)?;
        loop {
            match listener.accept() {
                Ok((stream, peer)) => {
                    stream.set_nonblocking(false)?;
                    stream.set_nodelay(true)?;
                    eprintln!("{NAME}: connection from tcp://{peer}");
                    return Ok(Link::Tcp {
                        stream,
                        rx: Vec::new(),
                    });
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    if stop.load(Ordering::Relaxed) {
                        bail!("stopped while waiting for a connection");
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                Err(e) => return Err(e.into()),
            }
        }
    }

    fn tcp(spec: &str, stop: &std::sync::atomic::AtomicBool) -> Result<Self> {
        let addrs: Vec<SocketAddr> = spec
            .to_socket_addrs()
            .with_context(|| format!("--tcp-connect {spec}: expected HOST:PORT"))?
            .collect();
        let Some(&addr) = addrs.first() else {
            bail!("--tcp-connect {spec}: the host has no address");
        };
        let started = Instant::now();
        loop {
            match TcpStream::connect_timeout(&addr, Duration::from_millis(100)) {
                Ok(stream) => {
                    stream.set_nodelay(true)?;
                    eprintln!("{NAME}: connected to tcp://{addr}");
                    return Ok(Link::Tcp {
                        stream,
                        rx: Vec::new(),
                    });
                }
                Err(e) if started.elapsed() >= Duration::from_secs(10) => {
                    bail!("--tcp-connect {spec}: could not connect within 10 s: {e}")
                }
                Err(_) if stop.load(Ordering::Relaxed) => bail!("stopped while connecting"),
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    }

    fn has_peer(&self) -> bool {
        match self {
            Link::Udp { filter, .. } => filter.peer.is_some(),
            Link::Tcp { .. } => true,
        }
    }

    fn ignored_peers(&self) -> u64 {
        match self {
            Link::Udp { filter, .. } => filter.ignored,
            Link::Tcp { .. } => 0,
        }
    }

    /// One datagram (or what the stream has), waiting at most `timeout`.
    fn recv(&mut self, timeout: Duration, decoder: &mut Decoder) -> Result<Received> {
        let timeout = timeout.max(Duration::from_millis(1));
        let mut out = Received::default();
        let mut buf = [0u8; 65_536];
        match self {
            Link::Udp { socket, filter } => {
                socket.set_read_timeout(Some(timeout))?;
                let (n, from) = match socket.recv_from(&mut buf) {
                    Ok(r) => r,
                    // A timeout, a signal (the stop flag is read next), or the ICMP error of an
                    // earlier send to a closed port.
                    Err(e)
                        if is_timeout(&e)
                            || matches!(
                                e.kind(),
                                ErrorKind::Interrupted | ErrorKind::ConnectionRefused
                            ) =>
                    {
                        return Ok(out)
                    }
                    Err(e) => return Err(e.into()),
                };
                // An empty datagram is the stop's wake-up (or nothing at all).
                if n == 0 {
                    return Ok(out);
                }
                match filter.classify(from) {
                    PeerVerdict::First => {
                        eprintln!(
                            "{NAME}: first datagram from udp://{from}: talking only to it from \
                             now on (its {n} bytes are discarded, as jMAVSim's setupHost does)"
                        );
                        out.from_peer = true;
                    }
                    PeerVerdict::Peer => {
                        out.from_peer = true;
                        decode(decoder, &buf[..n], &mut out.messages);
                    }
                    PeerVerdict::Other => {
                        if filter.ignored == 1 {
                            eprintln!(
                                "{NAME}: ignoring datagrams from udp://{from} (and any other \
                                 address but the first peer's)"
                            );
                        }
                    }
                }
            }
            Link::Tcp { stream, rx } => {
                stream.set_read_timeout(Some(timeout))?;
                match stream.read(&mut buf) {
                    Ok(0) => out.closed = true,
                    Ok(n) => {
                        out.from_peer = true;
                        rx.extend_from_slice(&buf[..n]);
                        for frame in take_frames(rx) {
                            decode(decoder, &frame, &mut out.messages);
                        }
                    }
                    Err(e) if is_timeout(&e) || e.kind() == ErrorKind::Interrupted => {}
                    Err(e) if e.kind() == ErrorKind::ConnectionReset => out.closed = true,
                    Err(e) => return Err(e.into()),
                }
            }
        }
        Ok(out)
    }

    fn send(&mut self, bytes: &[u8]) -> Result<()> {
        match self {
            Link::Udp { socket, filter } => {
                let Some(peer) = filter.peer else {
                    return Ok(());
                };
                loop {
                    return match socket.send_to(bytes, peer) {
                        Ok(_) => Ok(()),
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        // The peer's port is closed (it exited): the idle timeout ends the run.
                        Err(e) if e.kind() == ErrorKind::ConnectionRefused => Ok(()),
                        Err(e) => Err(e.into()),
                    };
                }
            }
            Link::Tcp { stream, .. } => match stream.write_all(bytes) {
                Ok(()) => Ok(()),
                Err(e)
                    if matches!(e.kind(), ErrorKind::BrokenPipe | ErrorKind::ConnectionReset) =>
                {
                    Ok(())
                }
                Err(e) => Err(e.into()),
            },
        }
    }
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut)
}

fn decode(decoder: &mut Decoder, bytes: &[u8], out: &mut Incoming) {
    decoder.decode(bytes, |f| {
        if let Ok(m) = f.message {
            out.push((m, f.header.system_id as u8, f.version));
        }
    });
}

/// The run's output: the truth CSV, if asked for.
struct TruthLog(Option<BufWriter<std::fs::File>>);

impl TruthLog {
    fn open(path: Option<&PathBuf>) -> Result<Self> {
        let Some(p) = path else {
            return Ok(Self(None));
        };
        let f = std::fs::File::create(p)
            .with_context(|| format!("--truth-csv {}: cannot create it", p.display()))?;
        let mut w = BufWriter::new(f);
        writeln!(w, "{}", TruthRow::CSV_HEADER)?;
        Ok(Self(Some(w)))
    }

    fn row(&mut self, r: &TruthRow) -> Result<()> {
        if let Some(w) = &mut self.0 {
            writeln!(w, "{}", r.csv())?;
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        if let Some(w) = &mut self.0 {
            w.flush()?;
        }
        Ok(())
    }
}

/// Sends a frame (each message alone) and logs its truth row.
fn send_frame(
    link: &mut Link,
    dbl: &Double,
    frame: &Frame,
    version: MavlinkVersion,
    seq: &mut u8,
) -> Result<()> {
    if frame.messages.iter().any(|m| m.dropped) {
        eprintln!(
            "{NAME}: t = {:.3} s: HIL_SENSOR not sent (--drop-datagram-at); waiting for an answer",
            frame.time_ms as f64 / 1000.0
        );
    }
    for dg in datagrams(frame, dbl.sending_system_id(), version, seq) {
        link.send(&dg)?;
    }
    Ok(())
}

fn run(args: Args) -> Result<()> {
    let stop = link::shutdown::install(args.watch_stdin)?;
    let epoch_us = args.epoch_us.unwrap_or_else(|| {
        let ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        ms * 1000
    });
    let cfg = Config {
        home: args.home,
        wind_ned_mps: args.wind,
        wind_deviation_mps: args.wind_deviation,
        gps_interval_ms: args.gps_interval_ms,
        gps_delay_ms: args.gps_delay_ms,
        drop_datagram_at_s: args.drop_datagram_at.clone(),
        drop_answer_at_s: args.drop_answer_at.clone(),
        ..Config::jmavsim(epoch_us, args.seed)
    };
    let mut truth = TruthLog::open(args.truth_csv.as_ref())?;
    let mut link = match (&args.tcp, &args.tcp_connect) {
        (Some(spec), _) => Link::tcp_listen(spec, &stop)?,
        (None, Some(spec)) => Link::tcp(spec, &stop)?,
        (None, None) => Link::udp(args.udp)?,
    };
    let max_ms = args
        .max_sim_time
        .map(|s| (s * 1000.0 + 1e-6).floor() as u64);
    let idle = Duration::from_secs_f64(args.idle_timeout);
    let init_delay = Duration::from_millis(args.init_delay_ms);
    let mut dbl = Double::new(cfg);
    let mut decoder = Decoder::new();
    let mut seq = 0u8;
    let mut version = MavlinkVersion::V2;
    let mut last_heard = Instant::now();
    let mut heartbeat_at: Option<Instant> = None;
    let mut announced: Option<Instant> = None;
    let mut early_answers = 0u64;
    let mut truth_asked = false;
    let reason = 'run: loop {
        if stop.load(Ordering::Relaxed) {
            break "stopped (signal or standard input closed)".to_string();
        }
        if last_heard.elapsed() >= idle {
            break format!(
                "nothing from the peer for {} s (--idle-timeout)",
                args.idle_timeout
            );
        }
        let mut timeout = Duration::from_millis(100);
        if !dbl.started() {
            if let Some(t) = heartbeat_at {
                let waited = t.elapsed();
                if waited >= init_delay {
                    eprintln!(
                        "{NAME}: starting the lockstep (time_usec {epoch_us} at the first frame, \
                         {FRAME_MS} ms frames){}",
                        if early_answers > 0 {
                            format!("; {early_answers} HIL_ACTUATOR_CONTROLS before it ignored")
                        } else {
                            String::new()
                        }
                    );
                    let (frame, row) = dbl.next_frame();
                    truth.row(&row)?;
                    send_frame(&mut link, &dbl, &frame, version, &mut seq)?;
                    continue;
                }
                timeout = timeout.min(init_delay - waited);
            }
            // jMAVSim's HEARTBEAT every second before its lockstep (its system id -1 until it
            // has heard the autopilot's).
            if link.has_peer() && announced.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
                let hb = encode_one(&heartbeat(), dbl.sending_system_id(), version, &mut seq);
                link.send(&hb)?;
                announced = Some(Instant::now());
            }
        }
        let rx = link.recv(timeout, &mut decoder)?;
        if rx.from_peer {
            last_heard = Instant::now();
        }
        if rx.closed {
            break "the TCP peer closed the connection".to_string();
        }
        for (msg, system, v) in rx.messages {
            version = v;
            match dbl.handle(&msg, system) {
                Handled::Answer => {
                    let next = dbl.next_time_ms();
                    if max_ms.is_some_and(|m| next > m) {
                        break 'run format!(
                            "--max-sim-time {} s reached",
                            args.max_sim_time.unwrap_or_default()
                        );
                    }
                    let (frame, row) = dbl.next_frame();
                    truth.row(&row)?;
                    send_frame(&mut link, &dbl, &frame, version, &mut seq)?;
                }
                Handled::AnswerDropped => eprintln!(
                    "{NAME}: t = {:.3} s: HIL_ACTUATOR_CONTROLS ignored (--drop-answer-at); \
                     waiting for another",
                    dbl.time_ms() as f64 / 1000.0
                ),
                Handled::EarlyAnswer => early_answers += 1,
                Handled::Heartbeat { first: true } => {
                    eprintln!(
                        "{NAME}: HEARTBEAT from system {system}; the first frame in {} ms",
                        args.init_delay_ms
                    );
                    heartbeat_at = Some(Instant::now());
                }
                Handled::TruthInterval if !truth_asked => {
                    truth_asked = true;
                    eprintln!("{NAME}: HIL_STATE_QUATERNION asked for (SET_MESSAGE_INTERVAL 115)");
                }
                _ => {}
            }
        }
    };
    truth.finish()?;
    let s = dbl.stats;
    eprintln!("{NAME}: stopping: {reason}");
    eprintln!(
        "{NAME}: frames {}, sim time {:.3} s, answers {}, ignored peers {}, dropped {}",
        s.frames,
        if dbl.started() {
            dbl.time_ms() as f64 / 1000.0
        } else {
            0.0
        },
        s.answers,
        link.ignored_peers(),
        s.dropped_datagrams + s.dropped_answers
    );
    Ok(())
}

fn main() {
    let args = Args::parse();
    link::shutdown::or_exit(NAME, run(args));
}
