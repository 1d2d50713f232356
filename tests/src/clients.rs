//! Helpers for the end-to-end tests: the release binaries, scratch directories, waiting for a
//! process with a deadline, a `sitl` serving ground stations (no scenario) on per-test ports and
//! data directory, and the project venv's Python running a client script against it. Every
//! wait has a deadline.

use std::io::{BufRead, BufReader, Read};
use std::net::{TcpListener, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The directory of the release binaries, checked to hold the simulator and the autopilot.
pub fn bin_dir() -> PathBuf {
    let dir = crate::sibling_binary_dir().expect("binary directory");
    for b in ["simulator", "autopilot"] {
        assert!(
            dir.join(b).exists(),
            "{} is missing: run `cargo build --release --workspace` before the tests",
            dir.join(b).display()
        );
    }
    dir
}

/// The first line of a child's `output` that `wanted` accepts, within `limit`. A thread reads
/// the output to its end, so that the child never blocks on a full pipe.
pub fn first_line(
    output: impl Read + Send + 'static,
    limit: Duration,
    wanted: impl Fn(&str) -> bool + Send + 'static,
) -> Option<String> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(output).lines().map_while(Result::ok) {
            if wanted(&line) {
                let _ = tx.send(line);
            }
        }
    });
    rx.recv_timeout(limit).ok()
}

/// The release `simulator` on a port the OS picks, with `args`, its stdin piped (closing it
/// stops the simulator) and its stderr to `stderr`; with the address it listens on, the first
/// line it prints.
pub fn start_simulator(args: &[&str], stderr: Stdio) -> (Child, String) {
    let mut child = Command::new(bin_dir().join("simulator"))
        .args(["--port", "0"])
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .expect("spawn simulator");
    let line = first_line(
        child.stdout.take().unwrap(),
        Duration::from_secs(10),
        |_| true,
    )
    .expect("the simulator did not report its port within 10 s");
    let addr = line
        .trim()
        .strip_prefix("simulator: listening on udp://")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    (child, addr)
}

/// Waits for a child with a deadline, killing it on expiry (the panic shows its stderr).
pub fn wait_with_deadline(mut child: Child, limit: Duration) -> Output {
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "process did not finish within {limit:?}; stderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls `done` every `every` until it holds, failing with `what()` once `limit` has passed.
pub fn wait_until(
    limit: Duration,
    every: Duration,
    mut done: impl FnMut() -> bool,
    what: impl Fn() -> String,
) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "{}", what());
        std::thread::sleep(every);
    }
}

/// Waits for `child` to exit, failing with `what` after `limit`.
pub fn wait_for_exit(child: &mut Child, limit: Duration, what: &str) {
    let every = Duration::from_millis(20);
    wait_until(
        limit,
        every,
        || child.try_wait().unwrap().is_some(),
        || what.into(),
    );
}

/// Runs `cmd` to its end (no input): its exit code and its stderr.
pub fn exit_and_stderr(cmd: &mut Command) -> (Option<i32>, String) {
    let out = cmd.stdin(Stdio::null()).output().expect("spawn");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.code(), err)
}

/// `sitl ARGS --work-dir DIR/work --summary-json DIR/summary.json` with no input or output
/// (the caller says where stderr goes), and the summary's path.
fn sitl_in<S: AsRef<std::ffi::OsStr>>(
    sitl_bin: &Path,
    dir: &Path,
    args: &[S],
) -> (Command, PathBuf) {
    let summary = dir.join("summary.json");
    let mut cmd = Command::new(sitl_bin);
    cmd.args(args)
        .arg("--work-dir")
        .arg(dir.join("work"))
        .arg("--summary-json")
        .arg(&summary)
        .stdin(Stdio::null())
        .stdout(Stdio::null());
    (cmd, summary)
}

/// A finished `sitl` run ([`run_sitl`]).
#[derive(Debug)]
pub struct SitlRun {
    /// The exit code (-1 when killed by a signal).
    pub code: i32,
    /// The summary it wrote, if any.
    pub summary: Option<serde_json::Value>,
    pub stderr: String,
}

impl SitlRun {
    /// The summary, which the run must have written.
    pub fn summary(&self) -> serde_json::Value {
        self.summary
            .clone()
            .unwrap_or_else(|| panic!("no summary; stderr:\n{}", self.stderr))
    }
}

/// `sitl ARGS --data-dir DIR/data --summary-json DIR/summary.json --work-dir DIR/work` (binary
/// `sitl_bin`), run to its end within `limit` (stdout dropped, stderr kept in `DIR/sitl.err`).
pub fn run_sitl(sitl_bin: &Path, dir: &Path, args: &[&str], limit: Duration) -> SitlRun {
    let err_log = dir.join("sitl.err");
    let (mut cmd, summary) = sitl_in(sitl_bin, dir, args);
    let child = cmd
        .arg("--data-dir")
        .arg(dir.join("data"))
        .stderr(std::fs::File::create(&err_log).expect("stderr file"))
        .spawn()
        .expect("spawn sitl");
    let out = wait_with_deadline(child, limit);
    SitlRun {
        code: out.status.code().unwrap_or(-1),
        summary: std::fs::read_to_string(&summary)
            .ok()
            .map(|t| serde_json::from_str(&t).expect("summary JSON")),
        stderr: std::fs::read_to_string(&err_log).unwrap_or_default(),
    }
}

/// `autopilot review ARGS...` with a 60 s deadline.
pub fn autopilot_review(args: &[&str]) -> Output {
    let child = Command::new(bin_dir().join("autopilot"))
        .arg("review")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn autopilot review");
    wait_with_deadline(child, Duration::from_secs(60))
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// The project venv's Python with the pinned clients (scripts/test.sh installs it).
pub fn python() -> PathBuf {
    let p = crate::venv::python_path();
    assert!(
        p.exists(),
        "{} is missing: run scripts/test.sh (it installs tests/python/requirements.txt into .venv)",
        p.display()
    );
    p
}

/// Runs tests/python/check_flight_log.py (the reference `mcap` reader) with `py` on `log`
/// against `spec` (its JSON keys: expected topics, rates, texts, ...): (passed, its JSON output).
pub fn check_flight_log(
    py: &Path,
    log: &Path,
    spec: &serde_json::Value,
) -> (bool, serde_json::Value) {
    let child = Command::new(py)
        .arg(repo_root().join("tests/python/check_flight_log.py"))
        .arg(log)
        .arg(spec.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python");
    let out = wait_with_deadline(child, Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&out.stdout);
    eprint!("{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("check_flight_log.py printed no JSON ({e}): {stdout}"));
    (out.status.success(), v)
}

/// Set in the environment of a test re-run inside its own network namespace.
const IN_OWN_NETNS: &str = "SITL_TEST_IN_OWN_NETNS";

/// Brings the namespace's loopback up (a new one starts down; `ip` may not be installed, so
/// through Python's ioctl), then runs the test binary given as `$0` with `$@`.
const LOOPBACK_UP_THEN_EXEC: &str = r#"python3 -c '
import fcntl, socket, struct
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
ifr = struct.pack("16sh14s", b"lo", 0, b"")
flags = struct.unpack("16sh14s", fcntl.ioctl(s, 0x8913, ifr))[1]
fcntl.ioctl(s, 0x8914, struct.pack("16sh14s", b"lo", flags | 1, b""))
' && exec "$0" "$@""#;

/// For a test that must use the ground stations' well-known ports (14550, 14540), which any
/// other `sitl` on the machine also sends to: runs the calling test (`test_name`, as libtest
/// names it) again in a network namespace of its own (`unshare -n`, as root), where those
/// ports are its alone. Returns whether the caller should run the test's body itself: true
/// inside that namespace, or where none can be made (not root, no `unshare`: said on stderr,
/// and the host's loopback is used); false once the run inside has passed (it panics with the
/// run's output when that failed).
pub fn in_own_network_namespace(test_name: &str) -> bool {
    if std::env::var_os(IN_OWN_NETNS).is_some() {
        return true;
    }
    let can = Command::new("unshare")
        .args(["-n", "true"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !can {
        eprintln!(
            "{test_name}: no network namespace here (needs root and unshare); on the host's \
             loopback, where another sitl sending to the same ports would disturb it"
        );
        return true;
    }
    let exe = std::env::current_exe().expect("the test binary's path");
    let out = Command::new("unshare")
        .args(["-n", "sh", "-c", LOOPBACK_UP_THEN_EXEC])
        .arg(&exe)
        .args([test_name, "--exact", "--nocapture", "--test-threads=1"])
        .env(IN_OWN_NETNS, "1")
        .output()
        .expect("unshare runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success() && text.contains("test result: ok. 1 passed"),
        "{test_name} in its own network namespace failed ({}):\n{text}",
        out.status
    );
    false
}

/// A UDP port that was free a moment ago (the OS picks it).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("bind")
        .port()
}

pub fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .expect("bind")
        .port()
}

/// Runs `sitl campaign ARGS` (binary `sitl_bin`) with `env` added, at most `limit`: (exit code,
/// standard error). Its output goes to a file, so a long campaign cannot fill a pipe.
pub fn run_campaign(
    sitl_bin: &Path,
    args: &[&str],
    env: &[(&str, &Path)],
    limit: Duration,
) -> (i32, String) {
    let log = std::env::temp_dir().join(format!(
        "sitl-campaign-{}-{}.err",
        std::process::id(),
        CAMPAIGN_RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    let mut cmd = Command::new(sitl_bin);
    cmd.arg("campaign")
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).expect("stderr file"));
    for (k, v) in env {
        cmd.env(k, v);
    }
    let out = wait_with_deadline(cmd.spawn().expect("spawn sitl campaign"), limit);
    let err = std::fs::read_to_string(&log).unwrap_or_default();
    let _ = std::fs::remove_file(&log);
    (out.status.code().unwrap_or(-1), err)
}

static CAMPAIGN_RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

/// A fresh scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sitl-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// `sitl` serving ground stations until stopped.
#[derive(Debug)]
pub struct ServingSitl {
    child: Option<Child>,
    pub dir: PathBuf,
    pub summary: PathBuf,
}

impl ServingSitl {
    /// Starts `sitl` (binary `sitl_bin`) with `args` plus a work dir, data dir and summary in
    /// `dir`. Its stderr goes to `dir/sitl.log`.
    pub fn start(sitl_bin: &Path, dir: &Path, args: &[String]) -> Self {
        let log = std::fs::File::create(dir.join("sitl.log")).expect("log");
        let (mut cmd, summary) = sitl_in(sitl_bin, dir, args);
        let child = cmd.stderr(log).spawn().expect("spawn sitl");
        Self {
            child: Some(child),
            dir: dir.to_path_buf(),
            summary,
        }
    }

    /// The plan the autopilot saved in its data directory (`dir/data/plan.plan`).
    pub fn saved_plan(&self) -> String {
        std::fs::read_to_string(self.dir.join("data/plan.plan")).expect("plan saved")
    }

    /// Asserts that the plan the autopilot saved holds the uploaded mission's waypoints.
    pub fn assert_saved_mission(&self) {
        let plan = self.saved_plan();
        assert!(plan.contains("\"command\": 16"), "{plan}");
    }

    /// Starts `sitl` in `dir` with its data directory `dir/data` and `extra` arguments.
    pub fn serve_in(sitl_bin: &Path, dir: &Path, extra: &[String]) -> Self {
        let mut args: Vec<String> =
            vec!["--data-dir".into(), dir.join("data").display().to_string()];
        args.extend(extra.iter().cloned());
        Self::start(sitl_bin, dir, &args)
    }

    pub fn log(&self) -> String {
        std::fs::read_to_string(self.dir.join("sitl.log")).unwrap_or_default()
    }

    /// Stops it after a client ran: the client (`what`, its success and output) must have
    /// succeeded and the vehicle must not have crashed. Returns the summary JSON.
    pub fn finish(&mut self, what: &str, ok: bool, out: &str) -> serde_json::Value {
        let summary = self.stop(Duration::from_secs(10));
        assert!(ok, "{what} failed:\n{out}\n--- sitl ---\n{}", self.log());
        assert_ne!(
            summary["outcome"],
            "crashed",
            "the vehicle crashed:\n{}",
            self.log()
        );
        summary
    }

    /// Runs the client `script` with `args` against it ([`run_client`]), then [`Self::finish`]es
    /// with what the client said. Returns the client's output and the summary JSON.
    pub fn run_and_finish(
        &mut self,
        script: &str,
        args: &[String],
        limit: Duration,
    ) -> (String, serde_json::Value) {
        let (ok, out) = run_client(script, args, limit);
        let summary = self.finish(&format!("{script} {}", args.join(" ")), ok, &out);
        (out, summary)
    }

    /// Ctrl-C, then waits (killing after `limit`); returns the summary JSON.
    pub fn stop(&mut self, limit: Duration) -> serde_json::Value {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .args(["-INT", &c.id().to_string()])
                .status();
            let start = Instant::now();
            while c.try_wait().ok().flatten().is_none() {
                if start.elapsed() > limit {
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        std::fs::read_to_string(&self.summary)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null)
    }
}

impl Drop for ServingSitl {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Runs `tests/python/gcs/SCRIPT ARGS...` with the venv Python; returns (success, output).
pub fn run_client(script: &str, args: &[String], limit: Duration) -> (bool, String) {
    let dir = repo_root().join("tests/python/gcs");
    let mut child = Command::new(python())
        .arg("-u")
        .arg(dir.join(script))
        .args(args)
        .current_dir(&dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn python");
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break Some(s);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut out = String::new();
    if let Some(mut o) = child.stdout.take() {
        let _ = o.read_to_string(&mut out);
    }
    if let Some(mut e) = child.stderr.take() {
        let mut err = String::new();
        let _ = e.read_to_string(&mut err);
        if !err.is_empty() {
            out.push_str("\n--- stderr ---\n");
            out.push_str(&err);
        }
    }
    match status {
        Some(s) => (s.success() && out.contains("\nOK"), out),
        None => (false, format!("{out}\n(killed after {limit:?})")),
    }
}
