//! Every recipe in README.md, and every `Examples:` line of `sitl --help`, `autopilot --help`,
//! `autopilot review --help` and `simulator --help`, run as written (extracted from the file and
//! from the binaries' output, never copied here) and checked for what it promises: outcomes,
//! summary keys, files written, modes seen, missions flown. A recipe this file does not know how
//! to run fails the test, so none can be added untested (`tests::readme` says what counts as one).
//!
//! How they run: each in a network namespace of its own (`unshare -n`, as root; else a user
//! namespace, `unshare -rn`), so that the default ground-station ports 14550 and 14540 are free
//! and nothing reaches a ground station on the host; with the release binaries and the venv's
//! clients first on PATH; in a scratch directory holding `target/release` (a link to the
//! binaries) and `missions` (a link to the examples), with `XDG_STATE_HOME` there too (the
//! default data and log directories), so relative paths in a recipe resolve and nothing lands
//! in the user's state. `scripts/fly.sh` runs in the repository as written: it writes
//! `out/summary.json`, `out/data` and `out/logs` there, as the README says. A file a recipe
//! names as a placeholder (`FILE`, `FLIGHT.mcap`, `flight.mcap`, `./my-quad.toml`) is put where
//! it names it. Flights that load the CPU run one at a time; real-time ones run alongside.
//!
//! Two recipes are not run as written, and the README says so: `scripts/test.sh` (the suite
//! itself: its steps are checked instead) and QGroundControl (a GUI: a socket bound to 14550
//! must receive the HEARTBEAT). The benchmarks run in their cheapest form.
//!
//! `README_ONLY=TEXT cargo test --release --workspace --test readme` runs only the recipes whose
//! name (`README.md:LINE ...`, or `` `PROGRAM --help`: ... ``) contains TEXT.

use std::collections::{BTreeMap, HashSet};
use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Condvar, Mutex, OnceLock};
use std::time::{Duration, Instant};

use serde_json::Value;
use tests::clients::{bin_dir, repo_root, scratch, wait_with_deadline};
use tests::readme::{self, Found, Recipe};

// ---------------------------------------------------------------------------------------------
// Running a recipe

/// CPU-heavy runs (lockstep flights at full speed: both processes spin) take one of these slots,
/// across both tests: one per two cores, so that flights do not starve each other.
static HEAVY: Slots = Slots {
    used: Mutex::new(0),
    freed: Condvar::new(),
};

struct Slots {
    used: Mutex<usize>,
    freed: Condvar,
}

impl Slots {
    fn take(&self) -> SlotGuard<'_> {
        let n = std::thread::available_parallelism().map_or(1, |n| (n.get() / 2).max(1));
        let mut used = self.used.lock().unwrap_or_else(|e| e.into_inner());
        while *used >= n {
            used = self.freed.wait(used).unwrap_or_else(|e| e.into_inner());
        }
        *used += 1;
        SlotGuard(self)
    }
}

struct SlotGuard<'a>(&'a Slots);

impl Drop for SlotGuard<'_> {
    fn drop(&mut self) {
        *self.0.used.lock().unwrap_or_else(|e| e.into_inner()) -= 1;
        self.0.freed.notify_one();
    }
}

#[derive(Debug)]
struct Out {
    /// None: killed at the deadline.
    code: Option<i32>,
    stdout: String,
    stderr: String,
    wall_s: f64,
}

impl Out {
    fn show(&self) -> String {
        format!(
            "exit code {:?} after {:.1} s\n--- stdout (end) ---\n{}\n--- stderr (end) ---\n{}",
            self.code,
            self.wall_s,
            tail(&self.stdout, 40),
            tail(&self.stderr, 40)
        )
    }

    fn ok(&self) -> Result<(), String> {
        if self.code == Some(0) {
            Ok(())
        } else {
            Err(self.show())
        }
    }
}

fn tail(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs a short command to its end, with a deadline (killed and a panic after it).
fn output(cmd: &mut Command, limit: Duration) -> std::process::Output {
    let child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    wait_with_deadline(child, limit)
}

/// `unshare` arguments that give a process a network namespace of its own.
fn netns() -> &'static [&'static str] {
    static NS: OnceLock<&'static [&'static str]> = OnceLock::new();
    NS.get_or_init(|| {
        for args in [&["-n"][..], &["-rn"][..]] {
            let mut c = Command::new("unshare");
            c.args(args).args(["sh", "-c", "ip link set lo up"]);
            let ok = output(&mut c, Duration::from_secs(10)).status.success();
            if ok {
                return args;
            }
        }
        panic!(
            "the README recipes use the default ground-station ports, so each runs in a network \
             namespace of its own: `unshare -n` (root) or `unshare -rn` (user namespaces) and \
             `ip` (iproute2) are needed, and neither worked here"
        )
    })
}

/// One job's directories: `dir` (outputs, state) and `dir/work` (the recipe's cwd).
struct Place {
    dir: PathBuf,
    work: PathBuf,
}

impl Place {
    fn new(ctx: &Ctx, name: &str) -> Self {
        let slug: String = name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
            .collect();
        let mut n = ctx.jobs.lock().unwrap();
        *n += 1;
        let dir = ctx
            .root
            .join(format!("{:02}-{}", *n, &slug[..slug.len().min(60)]));
        let work = dir.join("work");
        fs::create_dir_all(work.join("target")).unwrap();
        std::os::unix::fs::symlink(&ctx.bin, work.join("target/release")).unwrap();
        std::os::unix::fs::symlink(ctx.repo.join("missions"), work.join("missions")).unwrap();
        Self { dir, work }
    }
}

/// Runs `script` with `sh -c` in a fresh network namespace, in `cwd`, with a deadline (then
/// the whole process group is killed).
fn sh(
    ctx: &Ctx,
    p: &Place,
    cwd: &Path,
    script: &str,
    limit: Duration,
    env: &[(&str, String)],
) -> Out {
    let path = format!(
        "{}:{}:{}",
        ctx.bin.display(),
        ctx.venv_bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let (so, se) = (p.dir.join("stdout"), p.dir.join("stderr"));
    fs::write(p.dir.join("script"), script).unwrap();
    let mut c = Command::new("unshare");
    c.args(netns())
        .args([
            "sh",
            "-c",
            "ip link set lo up || exit 97; exec sh -c \"$1\"",
            "readme-netns",
            script,
        ])
        .current_dir(cwd)
        .env("PATH", path)
        .env("XDG_STATE_HOME", p.dir.join("state"))
        .stdin(Stdio::null())
        .stdout(fs::File::create(&so).unwrap())
        .stderr(fs::File::create(&se).unwrap())
        .process_group(0);
    for (k, v) in env {
        c.env(k, v);
    }
    let start = Instant::now();
    let mut child = c.spawn().expect("spawn unshare");
    let code = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s.code();
        }
        if start.elapsed() > limit {
            let _ = Command::new("kill")
                .args(["-KILL", &format!("-{}", child.id())])
                .status();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let read = |f: &Path| String::from_utf8_lossy(&fs::read(f).unwrap_or_default()).into_owned();
    let mut out = Out {
        code,
        stdout: read(&so),
        stderr: read(&se),
        wall_s: start.elapsed().as_secs_f64(),
    };
    if code.is_none() {
        out.stderr.push_str(&format!("\n(killed after {limit:?})"));
    }
    out
}

/// A shell word, single-quoted.
fn q(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

// ---------------------------------------------------------------------------------------------
// Shared state

struct Ctx {
    repo: PathBuf,
    bin: PathBuf,
    venv_bin: PathBuf,
    root: PathBuf,
    /// `--help` of each binary (and of `autopilot review`).
    help: BTreeMap<String, String>,
    /// The README's command for a `sitl` serving ground stations (Ground stations section).
    serve: Option<String>,
    /// Summary keys the README promises for every flight, and for mission flights.
    summary_keys: Vec<String>,
    mission_keys: Vec<String>,
    /// The log of the README's `scripts/fly.sh` run.
    fly_log: Mutex<Option<PathBuf>>,
    jobs: Mutex<usize>,
}

const BINARIES: &[&str] = &[
    "sitl",
    "sitl-bench",
    "fuzz-soak",
    "fuzz-files",
    "autopilot",
    "simulator",
    "qball-paper",
];

fn ctx(name: &str) -> Arc<Ctx> {
    build_once();
    let repo = repo_root();
    let bin = bin_dir();
    let venv_bin = repo.join(".venv/bin");
    assert!(
        venv_bin.join("python").exists() && venv_bin.join("mavproxy.py").exists(),
        "{} lacks python or mavproxy.py: run scripts/test.sh (it installs tests/python/requirements.txt)",
        venv_bin.display()
    );
    let mut help = BTreeMap::new();
    for b in BINARIES {
        help.insert(b.to_string(), help_text(&bin, &[b, "--help"]));
    }
    help.insert(
        "autopilot review".into(),
        help_text(&bin, &["autopilot", "review", "--help"]),
    );
    help.insert(
        "sitl campaign".into(),
        help_text(&bin, &["sitl", "campaign", "--help"]),
    );
    let md = fs::read_to_string(repo.join("README.md")).unwrap();
    let keys = |a: &str, u: &str| readme::keys_after(&md, a, u).unwrap_or_else(|e| panic!("{e}"));
    Arc::new(Ctx {
        summary_keys: keys("holds at least", "plus both processes"),
        mission_keys: keys("the summary gains", "Consecutive waypoints"),
        root: scratch(name),
        repo,
        bin,
        venv_bin,
        help,
        serve: None,
        fly_log: Mutex::new(None),
        jobs: Mutex::new(0),
    })
}

fn help_text(bin: &Path, args: &[&str]) -> String {
    let out = output(
        Command::new(bin.join(args[0])).args(&args[1..]),
        Duration::from_secs(20),
    );
    assert!(out.status.success(), "{} failed", args.join(" "));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `cargo build --release --workspace` once per test process, before any recipe runs: then the
/// build inside `scripts/fly.sh` finds nothing to do and never relinks a binary in use.
fn build_once() {
    static BUILT: OnceLock<()> = OnceLock::new();
    BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let out = output(
            Command::new(cargo)
                .args(["build", "--release", "--workspace"])
                .current_dir(repo_root()),
            Duration::from_secs(1800),
        );
        assert!(
            out.status.success(),
            "cargo build --release --workspace failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    });
}

/// A flight log for the review recipes (`FLIGHT.mcap`, `flight.mcap`): a hover, flown once, by
/// the first heavy job that needs it (it holds a [`HEAVY`] slot already).
fn reference_log(ctx: &Ctx) -> Result<PathBuf, String> {
    static LOG: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    LOG.get_or_init(|| {
        let p = Place::new(ctx, "reference-log");
        let out = sh(
            ctx,
            &p,
            &p.work,
            "sitl --scenario hover --no-gcs --log-dir logs --summary-json s.json",
            Duration::from_secs(120),
            &[],
        );
        out.ok()?;
        let s = json(&p.work.join("s.json"))?;
        s["log_path"]
            .as_str()
            .map(|l| p.work.join(l))
            .filter(|l| l.exists())
            .ok_or_else(|| format!("the reference flight wrote no log: {s}"))
    })
    .clone()
}

fn json(path: &Path) -> Result<Value, String> {
    let t = fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&t).map_err(|e| format!("{}: {e}", path.display()))
}

// ---------------------------------------------------------------------------------------------
// Jobs

type Run = Box<dyn FnOnce(&Ctx, &Place) -> Result<String, String> + Send>;

struct Job {
    /// Where the recipe comes from, and the recipe.
    name: String,
    /// CPU-heavy: run in a [`HEAVY`] slot, in order.
    heavy: bool,
    run: Run,
}

fn job(
    name: String,
    heavy: bool,
    f: impl FnOnce(&Ctx, &Place) -> Result<String, String> + Send + 'static,
) -> Job {
    Job {
        name,
        heavy,
        run: Box::new(f),
    }
}

/// Runs the heavy jobs in order on this thread and the others alongside; panics listing every
/// failure.
fn run_all(ctx: Arc<Ctx>, mut jobs: Vec<Job>) {
    let start = Instant::now();
    // README_ONLY=TEXT runs only the recipes whose name contains TEXT (to work on one).
    if let Ok(only) = std::env::var("README_ONLY") {
        jobs.retain(|j| j.name.contains(&only));
        println!("README_ONLY={only}: {} recipes", jobs.len());
    }
    let (heavy, light): (Vec<Job>, Vec<Job>) = jobs.into_iter().partition(|j| j.heavy);
    let mut handles = Vec::new();
    for j in light {
        let ctx = ctx.clone();
        handles.push(std::thread::spawn(move || execute(&ctx, j)));
    }
    let mut results: Vec<(String, f64, Result<String, String>)> = Vec::new();
    for j in heavy {
        let _slot = HEAVY.take();
        results.push(execute(&ctx, j));
    }
    for h in handles {
        results.push(h.join().expect("a job panicked"));
    }
    let mut failed = Vec::new();
    for (name, secs, r) in &results {
        match r {
            Ok(note) => println!("ok    {secs:6.1} s  {name}  {note}"),
            Err(e) => {
                println!("FAIL  {secs:6.1} s  {name}");
                failed.push(format!("=== {name}\n{e}"));
            }
        }
    }
    println!(
        "{} recipes in {:.1} s",
        results.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(
        failed.is_empty(),
        "{} of {} recipes failed:\n{}",
        failed.len(),
        results.len(),
        failed.join("\n")
    );
}

fn execute(ctx: &Ctx, j: Job) -> (String, f64, Result<String, String>) {
    let t = Instant::now();
    let p = Place::new(ctx, &j.name);
    let r = (j.run)(ctx, &p);
    (j.name, t.elapsed().as_secs_f64(), r)
}

// ---------------------------------------------------------------------------------------------
// What a recipe is, and how it runs

fn words(cmd: &str) -> Vec<String> {
    cmd.split_whitespace().map(str::to_string).collect()
}

/// `target/release/sitl` -> `sitl`.
fn program(word: &str) -> &str {
    word.strip_prefix("target/release/").unwrap_or(word)
}

/// The value after `flag` in `args`.
/// Whether the JSON report `file` (`report`) holds, at each `(flag, key)`, the value `args`
/// gives the flag (flags not given are not checked); the error names the first that differs.
fn says_as_flagged(
    file: &str,
    report: &Value,
    args: &[String],
    flags: &[(&str, &str)],
) -> Result<(), String> {
    for &(flag, key) in flags {
        if let Some(v) = arg(args, flag) {
            if report[key] != v {
                return Err(format!("{file}: {key} {} for {flag} {v}", report[key]));
            }
        }
    }
    Ok(())
}

fn arg<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter()
        .position(|a| a == flag)
        .and_then(|i| args.get(i + 1))
        .map(String::as_str)
}

/// Whether `flag` is an option of `prog` (its `--help` lists it), and whether it takes a value.
fn option(ctx: &Ctx, prog: &str, flag: &str) -> Option<bool> {
    let help = ctx.help.get(prog)?;
    help.lines().find_map(|l| {
        let l = l.trim_start();
        // `-s, --long ...`: the long form (a description's own ", " is not a short flag's).
        let l = match l.as_bytes() {
            [b'-', c, b',', b' ', ..] if *c != b'-' => &l[4..],
            _ => l,
        };
        let rest = l.strip_prefix(flag)?;
        if rest.is_empty() {
            Some(false)
        } else if rest.starts_with(" <") {
            Some(true)
        } else if rest.starts_with(' ') {
            Some(false)
        } else {
            None
        }
    })
}

/// The jobs of one recipe; `Err` for a recipe this test does not know how to run.
fn plan(ctx: &Ctx, f: &Found) -> Result<Vec<Job>, String> {
    let at = |what: &str| format!("README.md:{} `{what}`", f.line);
    match &f.recipe {
        Recipe::Flag(span) => {
            let flag = span.split_whitespace().next().unwrap().to_string();
            let name = at(span);
            Ok(vec![job(name, false, move |ctx, _| {
                let owners: Vec<&String> = ctx
                    .help
                    .keys()
                    .filter(|p| option(ctx, p, &flag).is_some())
                    .collect();
                if owners.is_empty() {
                    Err(format!(
                        "no binary has the option {flag} (their --help lists none)"
                    ))
                } else {
                    Ok(format!("an option of {owners:?}"))
                }
            })])
        }
        Recipe::Shell(cmd) => shell(ctx, &at(cmd), cmd, &f.section),
        Recipe::Python(src) => {
            let kind = if src.contains("from pymavlink import") {
                "pymavlink"
            } else if src.contains("from mavsdk_grpc import") {
                "mavsdk-classic"
            } else if src.contains("from mavsdk import") {
                "mavsdk-native"
            } else {
                return Err(format!(
                    "README.md:{}: a python block this test does not know (it runs pymavlink, \
                     MAVSDK classic and native snippets against `sitl`):\n{src}",
                    f.line
                ));
            };
            let src = src.clone();
            Ok(vec![ground_station(
                ctx,
                format!("README.md:{} ```python ({kind})", f.line),
                kind,
                move |p| {
                    fs::write(p.work.join("snippet.py"), &src).unwrap();
                    vec!["snippet.py".into()]
                },
            )?])
        }
        Recipe::Client { name, spans } => match name.as_str() {
            "QGroundControl" => Ok(vec![ground_station(
                ctx,
                format!(
                    "README.md:{} QGroundControl (a UDP socket on 14550, as QGC's)",
                    f.line
                ),
                "qgc",
                |_| vec![],
            )?]),
            "MAVProxy" => {
                let (cmd, console) = spans
                    .split_first()
                    .filter(|(c, _)| c.starts_with("mavproxy.py "))
                    .ok_or_else(|| {
                        format!(
                            "README.md:{}: the MAVProxy bullet must start with the mavproxy.py \
                             command, then its console commands",
                            f.line
                        )
                    })?;
                let mut args = vec![cmd.clone()];
                args.extend(console.iter().cloned());
                let name = format!("README.md:{} MAVProxy `{}`", f.line, spans.join("`, `"));
                Ok(vec![ground_station(ctx, name, "mavproxy", move |p| {
                    fs::write(p.work.join("FILE"), MAVPROXY_FILE).unwrap();
                    args
                })?])
            }
            // Their recipes are the python blocks in their bullets.
            "pymavlink" | "MAVSDK-Python" => Ok(vec![]),
            other => Err(format!(
                "README.md:{}: a ground station `{other}` this test does not know how to run",
                f.line
            )),
        },
    }
}

/// A short mission with one leg between waypoints (the cross-track is measured on such legs):
/// take-off to 3 m, 10 m north, 10 m east, land; yaw unset (NaN).
const SMALL_MISSION: &str = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n\
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t3\t1\n\
2\t0\t3\t16\t0\t0\t0\tnan\t47.397832\t8.545594\t3\t1\n\
3\t0\t3\t16\t0\t0\t0\tnan\t47.397832\t8.545727\t3\t1\n\
4\t0\t3\t21\t0\t0\t0\tnan\t47.397832\t8.545727\t0\t1\n";

/// The mission `wp load FILE` loads: home, take-off to 3 m, a waypoint 5 m north, land.
const MAVPROXY_FILE: &str = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488\t1\n\
1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t3\t1\n\
2\t0\t3\t16\t0\t0\t0\t0\t47.397787\t8.545594\t3\t1\n\
3\t0\t3\t21\t0\t0\t0\t0\t47.397787\t8.545594\t0\t1\n";

fn unknown(name: &str) -> String {
    format!(
        "{name}: a recipe this test does not know how to run; teach tests/tests/readme.rs \
         (fn shell) to run it and check what it promises"
    )
}

fn shell(ctx: &Ctx, name: &str, cmd: &str, section: &str) -> Result<Vec<Job>, String> {
    let w = words(cmd);
    let first = w[0].as_str();
    let args: Vec<String> = w[1..].to_vec();
    let name = name.to_string();
    let cmd = cmd.to_string();
    let prog = program(first).to_string();
    match first {
        "scripts/fly.sh" => {
            return Ok(vec![job(name, true, move |c, p| fly_sh(c, p, &cmd, &args))])
        }
        "scripts/test.sh" => return Ok(vec![job(name, false, |c, _| suite(c))]),
        ".ci/run" => return Ok(vec![job(name, false, |c, _| ci(c))]),
        "cargo" if args.first().map(String::as_str) == Some("bench") => {
            return Ok(vec![job(name, true, move |c, p| cargo_bench(c, p, &cmd))])
        }
        _ => {}
    }
    if !BINARIES.contains(&prog.as_str()) {
        return Err(unknown(&name));
    }
    if readme::is_synopsis(&cmd) {
        return synopsis(ctx, &name, &cmd);
    }
    if args.last().map(String::as_str) == Some("--help") {
        return Ok(vec![job(name, false, move |c, p| help_recipe(c, p, &cmd))]);
    }
    if prog == "autopilot" && args.first().map(String::as_str) == Some("review") {
        if args.len() == 1 {
            return Ok(vec![job(name, false, move |c, p| {
                help_recipe(c, p, &format!("{cmd} --help")).map(|_| "a subcommand".into())
            })]);
        }
        return Ok(vec![job(name, true, move |c, p| review(c, p, &cmd))]);
    }
    // `autopilot params`: the parameter table, every row a parameter with a value.
    if prog == "autopilot" && args.first().map(String::as_str) == Some("params") {
        return Ok(vec![job(name, false, move |c, p| {
            let out = sh(c, p, &p.work, &cmd, Duration::from_secs(30), &[]);
            if out.code != Some(0) {
                return Err(format!("exit code {:?}\n{}", out.code, out.show()));
            }
            let rows: Vec<&str> = out.stdout.lines().collect();
            let named = |n: &str| rows.iter().any(|r| r.split_whitespace().next() == Some(n));
            for n in [
                "MPC_XY_CRUISE",
                "MPC_Z_VEL_MAX_UP",
                "EKF2_GPS_P_GATE",
                "PLN_RES",
            ] {
                if !named(n) {
                    return Err(format!("{n} is not listed\n{}", out.show()));
                }
            }
            Ok(format!("{} parameters listed", rows.len()))
        })]);
    }
    if args.is_empty() {
        return Ok(match (prog.as_str(), first.starts_with("target/")) {
            // Start `target/release/sitl`: the server the ground-station recipes run against.
            ("sitl", true) if section == "Ground stations" => vec![job(name, false, |c, _| {
                c.serve
                    .as_ref()
                    .map(|s| format!("the server of the ground-station recipes: {s}"))
                    .ok_or_else(|| "not found as the serving command".to_string())
            })],
            ("sitl-bench", true) => vec![job(name, true, move |c, p| bench(c, p, &cmd))],
            // A program named in the text.
            _ => vec![job(name, false, move |c, _| {
                if c.bin.join(&prog).exists() {
                    Ok("a binary of the build".into())
                } else {
                    Err(format!("{} is not built", c.bin.join(&prog).display()))
                }
            })],
        });
    }
    // `autopilot --hold-for-arm`: options named, no value given: a mention.
    let last = args.last().unwrap();
    if args.iter().all(|a| a.starts_with("--")) && option(ctx, &prog, last) == Some(true) {
        return Ok(vec![job(name, false, move |c, _| {
            for a in &args {
                option(c, &prog, a).ok_or_else(|| format!("{prog} has no option {a}"))?;
            }
            Ok(format!("options of {prog}"))
        })]);
    }
    if prog == "sitl" && args.first().map(String::as_str) == Some("campaign") {
        if args.len() == 1 {
            return Ok(vec![job(name, false, move |c, p| {
                help_recipe(c, p, &format!("{cmd} --help")).map(|_| "a subcommand".into())
            })]);
        }
        return Ok(vec![job(name, true, move |c, p| {
            campaign(c, p, &cmd, &args)
        })]);
    }
    Ok(vec![match prog.as_str() {
        "sitl" if arg(&args, "--scenario") == Some("qball-paper") => {
            job(name, true, move |c, p| {
                paper(c, p, &cmd, &args, &p.work.clone())
            })
        }
        "sitl" => {
            let realtime = arg(&args, "--speed") == Some("1");
            job(name, !realtime, move |c, p| {
                let out = sh(c, p, &p.work, &cmd, Duration::from_secs(240), &[]);
                flight_checks(c, &p.work, &args, &out, Expect::Landed)
            })
        }
        "autopilot" => job(name, true, move |c, p| autopilot_flight(c, p, &cmd, &args)),
        "simulator" => {
            let realtime = arg(&args, "--speed") != Some("max");
            job(name, !realtime, move |c, p| {
                simulator_run(c, p, &cmd, &args)
            })
        }
        "sitl-bench" => job(name, true, move |c, p| bench(c, p, &cmd)),
        // The fuzzer: the mission flown to its end under the frames, and it says so.
        "fuzz-soak" => job(name, true, move |c, p| {
            let out = sh(c, p, &p.work, &cmd, Duration::from_secs(240), &[]);
            out.ok()?;
            for want in [
                "frames sent",
                "the autopilot's decoder saw",
                "largest HEARTBEAT gap",
            ] {
                if !out.stdout.contains(want) {
                    return Err(format!("no {want:?} in its output\n{}", out.show()));
                }
            }
            if !out.stdout.lines().any(|l| l == "OK") {
                return Err(format!("no OK\n{}", out.show()));
            }
            Ok("the mission flown to its end under the fuzz".into())
        }),
        // The file fuzzer: every kind read, no panic, no silent refusal.
        "fuzz-files" => job(name, true, move |c, p| {
            let out = sh(c, p, &p.work, &cmd, Duration::from_secs(240), &[]);
            out.ok()?;
            for kind in ["plan", "wpl", "world", "vehicle"] {
                if !out.stdout.contains(&format!("fuzz-files: {kind} ")) {
                    return Err(format!("no {kind} line in its output\n{}", out.show()));
                }
            }
            if !out.stdout.contains(" 0 panics, 0 silent refusals") {
                return Err(format!("no clean total\n{}", out.show()));
            }
            Ok("every file kind fuzzed, no panic".into())
        }),
        "qball-paper" => job(name, true, move |c, p| {
            paper(c, p, &cmd, &args, &p.work.clone())
        }),
        _ => return Err(unknown(&name)),
    }])
}

// ---------------------------------------------------------------------------------------------
// Checks

/// `sitl campaign ...`: exit 0, every flight of the spec flown and recorded, the summary, the
/// table and the report written. `sitl campaign merge DIR` merges a small campaign flown into
/// DIR first (each recipe runs in a place of its own).
fn campaign(c: &Ctx, p: &Place, cmd: &str, args: &[String]) -> Result<String, String> {
    let out_dir = if args.get(1).map(String::as_str) == Some("merge") {
        let dir = args.get(2).ok_or("merge names no directory")?.clone();
        let first =
            format!("target/release/sitl campaign --scenario hover --seeds 1..2 --out {dir}");
        let o = sh(c, p, &p.work, &first, Duration::from_secs(120), &[]);
        if o.code != Some(0) {
            return Err(format!(
                "the campaign to merge: exit code {:?}\n{}",
                o.code,
                o.show()
            ));
        }
        dir
    } else {
        arg(args, "--out")
            .ok_or("a campaign without --out")?
            .to_string()
    };
    let o = sh(c, p, &p.work, cmd, Duration::from_secs(600), &[]);
    if o.code != Some(0) {
        return Err(format!("exit code {:?}\n{}", o.code, o.show()));
    }
    let dir = p.work.join(&out_dir);
    let s = json(&dir.join("summary.json"))?;
    let flights = s["flights"].as_u64().unwrap_or(0);
    if flights == 0 || s["finished"].as_u64() != Some(flights) {
        return Err(format!(
            "summary.json: {} of {} flights flown",
            s["finished"], s["flights"]
        ));
    }
    let lines = fs::read_to_string(dir.join("results.jsonl"))
        .map_err(|e| format!("results.jsonl: {e}"))?
        .lines()
        .count() as u64;
    if lines != flights {
        return Err(format!(
            "results.jsonl has {lines} lines for {flights} flights"
        ));
    }
    for f in ["results.csv", "report.html"] {
        if !dir.join(f).is_file() {
            return Err(format!("{f} not written in {}", dir.display()));
        }
    }
    Ok(format!(
        "{flights} flights, success rate {}, in {:.1} s",
        s["success_rate"], o.wall_s
    ))
}

/// The summary `sitl` prints on stderr.
#[derive(Debug, Default)]
struct Printed {
    outcome: String,
    message: String,
    /// `hover on x500, cascade control, eskf state, seed 1`
    flight: String,
    sim_s: f64,
    wall_s: f64,
    log: Option<String>,
}

fn printed(stderr: &str) -> Option<Printed> {
    let mut p = Printed::default();
    let mut seen = false;
    for l in stderr.lines() {
        let l = l.trim();
        if let Some(r) = l.strip_prefix("outcome ") {
            let r = r.trim();
            let (o, m) = r.split_once(' ').unwrap_or((r, ""));
            p.outcome = o.into();
            p.message = m
                .trim()
                .trim_start_matches('(')
                .trim_end_matches(')')
                .into();
            seen = true;
        } else if let Some(r) = l.strip_prefix("flight log ") {
            p.log = Some(r.trim().into());
        } else if let Some(r) = l.strip_prefix("flight ") {
            p.flight = r.trim().into();
        } else if let Some(r) = l.strip_prefix("time ") {
            // `28.4 s simulated in 4.93 s wall (6x real time)`
            let w: Vec<&str> = r.split_whitespace().collect();
            p.sim_s = w.first().and_then(|x| x.parse().ok()).unwrap_or(0.0);
            p.wall_s = w.get(4).and_then(|x| x.parse().ok()).unwrap_or(0.0);
        }
    }
    seen.then_some(p)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    /// Exit 0, landed and disarmed.
    Landed,
    /// Exit 2.
    Crashed,
    /// Exit 3.
    Timeout,
}

/// What a `sitl` flight promises, from its arguments: the outcome, and for each option its
/// effect (scenario, vehicle, controller, seed and mission in the printed summary; wind and home
/// in the flight log's metadata; real time for `--speed 1`; the files of `--summary-json`,
/// `--log-dir` and `--data-dir`).
fn flight_checks(
    ctx: &Ctx,
    cwd: &Path,
    args: &[String],
    out: &Out,
    want: Expect,
) -> Result<String, String> {
    let fail = |why: String| Err(format!("{why}\n{}", out.show()));
    let (code, outcome) = match want {
        Expect::Landed => (0, "landed"),
        Expect::Crashed => (2, "crashed"),
        Expect::Timeout => (3, "timeout"),
    };
    if out.code != Some(code) {
        return fail(format!("expected exit code {code} ({outcome})"));
    }
    let Some(p) = printed(&out.stderr) else {
        return fail("no summary printed".into());
    };
    if p.outcome != outcome {
        return fail(format!(
            "outcome {} ({}), expected {outcome}",
            p.outcome, p.message
        ));
    }
    let mut notes = vec![format!("{outcome}: {}", p.message)];
    let flight = &p.flight;
    if let Some(s) = arg(args, "--scenario") {
        if !flight.starts_with(&format!("{s} on ")) {
            return fail(format!("the summary names another flight: {flight}"));
        }
    }
    for (flag, shown) in [
        ("--vehicle", " on "),
        ("--controller", ", "),
        ("--seed", "seed "),
    ] {
        if let Some(v) = arg(args, flag) {
            let want = match flag {
                "--controller" => format!(", {v} control"),
                "--vehicle" => format!(" on {v},"),
                _ => format!("{shown}{v}"),
            };
            if !flight.contains(&want) {
                return fail(format!("{flag} {v}, but the summary says: {flight}"));
            }
        }
    }
    if let Some(m) = arg(args, "--mission") {
        let n: Vec<&str> = p.message.split_whitespace().collect();
        let ok =
            p.message.starts_with("mission flown:") && n.len() > 4 && n[2] == n[4] && n[2] != "0";
        // A recipe that injects a fault may land early: on the failsafe it then names.
        let after_failsafe = arg(args, "--fault").is_some()
            && p.message.starts_with("mission flown:")
            && p.message.contains("landed and disarmed after the ")
            && p.message.contains(" failsafe (");
        if want == Expect::Landed && !ok && !after_failsafe {
            return fail(format!(
                "{m}: not every navigation item reached: {}",
                p.message
            ));
        }
    }
    // Paced speeds are upper bounds (a loaded machine only ever makes a flight slower).
    let rtf = p.sim_s / p.wall_s.max(1e-9);
    match arg(args, "--speed") {
        Some("1") if rtf > 1.1 => {
            return fail(format!("--speed 1 flew at {rtf:.2}x real time"));
        }
        Some("1") => notes.push(format!("{rtf:.2}x real time")),
        Some(n) if n.parse::<f64>().is_ok_and(|n| rtf > n * 1.15) => {
            return fail(format!("--speed {n} flew at {rtf:.1}x real time"));
        }
        _ => {}
    }
    let log = p.log.as_ref().map(|l| cwd.join(l));
    if let Some(d) = arg(args, "--log-dir") {
        let Some(l) = p
            .log
            .as_ref()
            .filter(|l| l.starts_with(d) && cwd.join(l).exists())
        else {
            return fail(format!(
                "--log-dir {d}: no flight log there named in the summary"
            ));
        };
        if !out.stderr.contains(&format!("autopilot review {l}")) {
            return fail("the summary does not say how to review the log".into());
        }
        notes.push(format!("log {l}"));
    }
    let meta_flags: Vec<(&str, &str)> = [("--wind", "wind"), ("--home", "home")]
        .into_iter()
        .filter(|(f, _)| arg(args, f).is_some())
        .collect();
    if !meta_flags.is_empty() {
        let Some(log) = &log else {
            return fail("no flight log to read the wind and home from".into());
        };
        let meta = review_json(ctx, log)?["metadata"].clone();
        for (flag, key) in meta_flags {
            let v = arg(args, flag).unwrap();
            let got = meta[key].as_str().unwrap_or("");
            let same = |a: &str, b: &str| {
                let (a, b): (Vec<f64>, Vec<f64>) = (
                    a.split([',', ':']).filter_map(|x| x.parse().ok()).collect(),
                    b.split([',', ':']).filter_map(|x| x.parse().ok()).collect(),
                );
                a.len() == b.len() && a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
            };
            if !same(v, got) {
                return fail(format!("{flag} {v}, but the flight log says {key}={got}"));
            }
        }
    }
    if let Some(path) = arg(args, "--summary-json") {
        let s = json(&cwd.join(path))?;
        let mut keys = ctx.summary_keys.clone();
        if arg(args, "--mission").is_some() {
            keys.extend(ctx.mission_keys.iter().cloned());
        }
        let missing: Vec<&String> = keys
            .iter()
            .filter(|k| s.get(k.as_str()).is_none())
            .collect();
        if !missing.is_empty() {
            return fail(format!(
                "{path} lacks the keys the README promises: {missing:?}"
            ));
        }
        if arg(args, "--mission").is_some() {
            let null: Vec<&String> = ctx
                .mission_keys
                .iter()
                .filter(|k| s[k.as_str()].is_null())
                .collect();
            if want == Expect::Landed && !null.is_empty() {
                return fail(format!("{path}: mission keys without a value: {null:?}"));
            }
        }
        if s["outcome"] != outcome {
            return fail(format!("{path}: outcome {}", s["outcome"]));
        }
        let flags = [
            ("--vehicle", "vehicle"),
            ("--controller", "controller"),
            ("--wind", "wind"),
            ("--speed", "speed"),
        ];
        if let Err(why) = says_as_flagged(path, &s, args, &flags) {
            return fail(why);
        }
        notes.push(format!("{path} with the README's {} keys", keys.len()));
    }
    if let (Some(d), Some(_)) = (arg(args, "--data-dir"), arg(args, "--mission")) {
        if !cwd.join(d).join("plan.plan").exists() {
            return fail(format!("--data-dir {d}: no plan.plan kept there"));
        }
        notes.push(format!("{d}/plan.plan kept"));
    }
    Ok(notes.join("; "))
}

fn review_json(ctx: &Ctx, log: &Path) -> Result<Value, String> {
    let out = output(
        Command::new(ctx.bin.join("autopilot"))
            .args(["review", "--json"])
            .arg(log),
        Duration::from_secs(60),
    );
    if !out.status.success() {
        return Err(format!(
            "autopilot review --json {}: {}",
            log.display(),
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("review JSON: {e}"))
}

// ---------------------------------------------------------------------------------------------
// The recipes

fn fly_sh(ctx: &Ctx, p: &Place, cmd: &str, args: &[String]) -> Result<String, String> {
    let summary = ctx.repo.join("out/summary.json");
    let _ = fs::remove_file(&summary);
    let out = sh(ctx, p, &ctx.repo, cmd, Duration::from_secs(300), &[]);
    // fly.sh's own defaults when it is given no arguments.
    let defaults = words("--mission missions/examples/default.plan --data-dir out/data --log-dir out/logs --summary-json out/summary.json");
    let mut flown: Vec<String> = if args.is_empty() {
        defaults
    } else {
        args.to_vec()
    };
    flown.extend(words("--summary-json out/summary.json"));
    let note = flight_checks(ctx, &ctx.repo, &flown, &out, Expect::Landed)?;
    let s = json(&summary)?;
    if args.is_empty() {
        let log = s["log_path"].as_str().map(|l| ctx.repo.join(l));
        if !s["mission"]
            .as_str()
            .is_some_and(|m| m.ends_with("missions/examples/default.plan"))
        {
            return Err(format!("out/summary.json: mission {}", s["mission"]));
        }
        *ctx.fly_log.lock().unwrap() = log;
    }
    Ok(format!("out/summary.json: {note}"))
}

/// `scripts/test.sh` cannot run inside itself: it must be what `.ci/run` runs and have the
/// steps the README lists.
fn suite(ctx: &Ctx) -> Result<String, String> {
    let script = fs::read_to_string(ctx.repo.join("scripts/test.sh")).map_err(|e| e.to_string())?;
    let ok = output(
        Command::new("bash")
            .args(["-n", "scripts/test.sh"])
            .current_dir(&ctx.repo),
        Duration::from_secs(10),
    )
    .status
    .success();
    if !ok {
        return Err("bash -n scripts/test.sh: not a valid script".into());
    }
    let steps = [
        (
            "python venv with the real clients",
            "pip install -q --disable-pip-version-check -r tests/python/requirements.txt",
        ),
        ("format", "cargo fmt --all -- --check"),
        ("build", "cargo build --release --workspace"),
        ("clippy", "cargo clippy --release --workspace --all-targets"),
        (
            "the tests, this one among them",
            "cargo test --release --workspace",
        ),
    ];
    for (what, line) in steps {
        if !script
            .lines()
            .any(|l| !l.trim_start().starts_with('#') && l.contains(line))
        {
            return Err(format!("scripts/test.sh has no {what} step ({line:?})"));
        }
    }
    let req = fs::read_to_string(ctx.repo.join("tests/python/requirements.txt"))
        .map_err(|e| e.to_string())?;
    for pkg in [
        "pymavlink==",
        "mavsdk==",
        "mavsdk-grpc==",
        "MAVProxy==",
        "mcap==",
    ] {
        if !req.lines().any(|l| l.starts_with(pkg)) {
            return Err(format!("tests/python/requirements.txt pins no {pkg}"));
        }
    }
    ci(ctx)?;
    Ok("not run inside itself: its steps and pinned clients checked; .ci/run runs it".into())
}

fn ci(ctx: &Ctx) -> Result<String, String> {
    let ci = fs::read_to_string(ctx.repo.join(".ci/run")).map_err(|e| e.to_string())?;
    if ci.lines().any(|l| l.trim() == "exec ./scripts/test.sh") {
        Ok("runs scripts/test.sh".into())
    } else {
        Err(format!(".ci/run does not run scripts/test.sh:\n{ci}"))
    }
}

fn help_recipe(ctx: &Ctx, p: &Place, cmd: &str) -> Result<String, String> {
    let out = sh(ctx, p, &p.work, cmd, Duration::from_secs(20), &[]);
    out.ok()?;
    if !out.stdout.contains("Usage:") {
        return Err(format!("no usage:\n{}", out.show()));
    }
    let n = readme::help_examples(&out.stdout).len();
    Ok(format!(
        "usage, {n} examples (run by help_examples_run_as_written)"
    ))
}

fn review(ctx: &Ctx, p: &Place, cmd: &str) -> Result<String, String> {
    let w = words(cmd);
    let mut env = Vec::new();
    let mut expect_file = None;
    let cwd = if cmd.contains("out/logs/") {
        // The README's review of what scripts/fly.sh flew: in the repository, after it.
        let log = ctx.fly_log.lock().unwrap().clone();
        expect_file = Some(log.ok_or("scripts/fly.sh left no log (did it run and pass?)")?);
        ctx.repo.clone()
    } else {
        let log = reference_log(ctx)?;
        for a in w.iter().filter(|a| a.ends_with(".mcap")) {
            let dest = match a.strip_prefix("~/") {
                Some(rest) => {
                    env.push(("HOME", p.dir.join("home").display().to_string()));
                    p.dir.join("home").join(rest)
                }
                None => p.work.join(a),
            };
            fs::create_dir_all(dest.parent().unwrap()).unwrap();
            fs::copy(&log, &dest).unwrap();
        }
        p.work.clone()
    };
    let out = sh(ctx, p, &cwd, cmd, Duration::from_secs(60), &env);
    out.ok()?;
    let fail = |why: String| Err(format!("{why}\n{}", out.show()));
    let mut notes = Vec::new();
    if let Some(i) = cmd.find("| jq ") {
        let v = out.stdout.trim();
        if v.parse::<f64>().is_err() {
            return fail(format!("`{}` printed no number", &cmd[i + 2..]));
        }
        notes.push(format!("jq: {v}"));
    } else if w.iter().any(|a| a == "--json") {
        let v: Value = serde_json::from_str(&out.stdout)
            .map_err(|e| format!("not JSON: {e}\n{}", out.show()))?;
        for k in [
            "file",
            "metadata",
            "timeline",
            "mission_items",
            "tracking_error",
            "estimator_position_error",
        ] {
            if v.get(k).is_none() {
                return fail(format!("the JSON has no {k}"));
            }
        }
        notes.push("JSON".into());
    } else {
        let first = out.stdout.lines().next().unwrap_or("");
        if !first.starts_with("Flight log ")
            || !out.stdout.contains("Mode and arming:")
            || !out.stdout.contains("Errors:")
        {
            return fail("no text summary".into());
        }
        if let Some(f) = &expect_file {
            if !first.contains(&f.display().to_string())
                && !first.contains(f.file_name().unwrap().to_str().unwrap())
            {
                return fail(format!(
                    "reviewed another file than fly.sh's {}",
                    f.display()
                ));
            }
        }
        notes.push("text summary".into());
    }
    if let Some(d) = arg(&w, "--plots") {
        let n = fs::read_dir(cwd.join(d))
            .map(|r| {
                r.filter(|e| {
                    e.as_ref()
                        .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "png"))
                })
                .count()
            })
            .unwrap_or(0);
        if n < 3 {
            return fail(format!("--plots {d}: {n} PNG files"));
        }
        notes.push(format!("{n} plots in {d}"));
    }
    if let Some(h) = arg(&w, "--html") {
        let html = fs::read_to_string(cwd.join(h)).unwrap_or_default();
        if !html.contains("<html") || !html.contains("data:image/png;base64") {
            return fail(format!("--html {h}: no page with its plots"));
        }
        notes.push(format!("{h} with embedded plots"));
    }
    Ok(notes.join(", "))
}

/// The benchmarks in their cheapest form: one run per configuration, a 1-minute flight for the
/// review timing, the wind sweep on one vehicle, two winds and one seed, the mission sweep on one
/// mission (its four ways of flying); `--nav-compare` has no knob and runs as written.
fn bench(ctx: &Ctx, p: &Place, cmd: &str) -> Result<String, String> {
    let w = words(cmd);
    let has = |f: &str| w.iter().any(|a| a == f);
    let mut run = cmd.to_string();
    if has("--wind-sweep") {
        run.push_str(" --sweep-vehicles x500 --sweep-seeds 1 --sweep-winds 0,5:270:1");
    } else if has("--mission-sweep") {
        run.push_str(" --mission-seeds 1");
    } else if has("--throughput") {
        // Its cheapest form: two flights.
        run = run.replace(
            &format!("--throughput {}", arg(&w, "--throughput").unwrap_or("")),
            "--throughput 2",
        );
    } else if !has("--nav-compare") {
        run.push_str(" --runs 1");
    }
    if has("--log-compare") {
        run.push_str(" --review-minutes 1");
    }
    let out = sh(ctx, p, &p.work, &run, Duration::from_secs(240), &[]);
    out.ok()?;
    let o = &out.stdout;
    let want: Vec<&str> = if has("--log-compare") {
        vec![
            "real-time factor: log off median",
            "log size: median",
            "MB per flight minute",
            "review of the ",
        ]
    } else if has("--wind-sweep") {
        vec![
            "| vehicle | flight | wind | landed |",
            "| x500 | box | 0 | 1/1 |",
            "| x500 | box | 5:270:1 | 1/1 |",
            "| x500 | square-20m.plan | 5:270:1 | 1/1 |",
            "| x500 | survey-lawnmower.waypoints | 0 | 1/1 |",
            "0 flight(s) failed to run",
        ]
    } else if has("--mission-sweep") {
        vec![
            "| switch / trajectory | flown | landed, every item |",
            "| fly-by / constant velocity | 1 | 1 |",
            "| fly-over / constant velocity | 1 | 1 |",
            "| fly-by / minimum jerk | 1 | 1 |",
            "| fly-over / minimum jerk | 1 | 1 |",
        ]
    } else if has("--contention") {
        vec!["  quiet:", "busy process(es): median"]
    } else if has("--throughput") {
        vec![
            "local pool, 1 flight at a time:",
            "flights at a time:",
            "Slurm",
        ]
    } else if has("--nav-compare") {
        vec![
            "| fly-by, constant velocity |",
            "| fly-by, minimum jerk |",
            "| fly-over, constant velocity |",
            "| fly-over, minimum jerk |",
        ]
    } else {
        vec![
            "two-process lockstep over UDP (sitl --speed max): median",
            "one process, no sockets (batch):",
        ]
    };
    for s in want {
        if !o.contains(s) {
            return Err(format!("`{run}` did not print {s:?}\n{}", out.show()));
        }
    }
    if has("--nav-compare") {
        for row in o.lines().filter(|l| l.starts_with("| fly-")) {
            let reached = row
                .trim_end_matches('|')
                .rsplit('|')
                .next()
                .unwrap_or("")
                .trim();
            let (a, b) = reached.split_once('/').unwrap_or(("", "x"));
            if a != b {
                return Err(format!("not every item reached: {row}"));
            }
        }
    }
    Ok(format!(
        "`{run}`: {}",
        o.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("")
    ))
}

/// criterion's test mode: every benchmark once (a full run takes over a minute).
fn cargo_bench(ctx: &Ctx, p: &Place, cmd: &str) -> Result<String, String> {
    let run = format!("{cmd} -- --test");
    let out = sh(ctx, p, &ctx.repo, &run, Duration::from_secs(300), &[]);
    out.ok()?;
    let tested = out
        .stdout
        .lines()
        .filter(|l| l.starts_with("Testing "))
        .count();
    let ok = out.stdout.lines().filter(|l| l.trim() == "Success").count();
    if tested == 0 || ok != tested {
        return Err(format!(
            "`{run}`: {ok} of {tested} benchmarks succeeded\n{}",
            out.show()
        ));
    }
    Ok(format!("`{run}`: {tested} benchmarks ran once"))
}

/// `autopilot --scenario ...` flies against a simulator (at full speed) in the same namespace.
fn autopilot_flight(ctx: &Ctx, p: &Place, cmd: &str, args: &[String]) -> Result<String, String> {
    let vehicle = arg(args, "--vehicle").unwrap_or("x500");
    let script = format!(
        "simulator --speed max --vehicle {v} --exit-on-crash > ../partner.stdout 2> ../partner.stderr & P=$!\n\
         {cmd}\nrc=$?\nkill -INT $P; wait $P\nexit $rc",
        v = q(vehicle)
    );
    let out = sh(ctx, p, &p.work, &script, Duration::from_secs(240), &[]);
    out.ok()?;
    if !out.stderr.contains("autopilot: done (landed)") {
        return Err(format!("the autopilot did not land\n{}", out.show()));
    }
    let mut notes = vec!["landed".to_string()];
    if let Some(r) = arg(args, "--report") {
        let rep = json(&p.work.join(r))?;
        if rep["outcome"] != "landed" {
            return Err(format!("{r}: outcome {}", rep["outcome"]));
        }
        let flags = [
            ("--controller", "controller"),
            ("--scenario", "scenario"),
            ("--vehicle", "vehicle"),
        ];
        says_as_flagged(r, &rep, args, &flags)?;
        notes.push(format!("{r} says so"));
    }
    Ok(notes.join(", "))
}

/// `simulator ...` as written, flown by `autopilot --scenario hover` on the port it prints.
fn simulator_run(ctx: &Ctx, p: &Place, cmd: &str, args: &[String]) -> Result<String, String> {
    let vehicle = arg(args, "--vehicle").unwrap_or("x500");
    if vehicle.ends_with(".toml") || vehicle.ends_with(".json") {
        // A vehicle file the recipe names: the stock x500's.
        let src = ctx.repo.join("link/vehicles/x500.toml");
        let dest = p.work.join(vehicle);
        if !dest.exists() {
            fs::copy(src, dest).map_err(|e| e.to_string())?;
        }
    }
    let script = format!(
        "{cmd} > ../sim.stdout 2> ../sim.stderr & S=$!\n\
         i=0; until grep -q 'listening on udp://' ../sim.stdout 2>/dev/null; do i=$((i+1)); [ $i -gt 100 ] && exit 90; sleep 0.1; done\n\
         ADDR=$(sed -n 's#^simulator: listening on udp://##p' ../sim.stdout | head -n 1)\n\
         autopilot --scenario hover --vehicle {v} --sim \"$ADDR\" --no-log\nrc=$?\n\
         kill -INT $S; wait $S; echo \"simulator exit code $?\"; exit $rc",
        v = q(vehicle)
    );
    let out = sh(ctx, p, &p.work, &script, Duration::from_secs(120), &[]);
    let sim_err = fs::read_to_string(p.dir.join("sim.stderr")).unwrap_or_default();
    let show = || {
        format!(
            "{}\n--- simulator stderr ---\n{}",
            out.show(),
            tail(&sim_err, 20)
        )
    };
    if out.code != Some(0) || !out.stderr.contains("autopilot: done (landed)") {
        return Err(format!(
            "the hover flown against it did not land\n{}",
            show()
        ));
    }
    if !out.stdout.contains("simulator exit code 0") || !sim_err.contains("simulator: done:") {
        return Err(format!(
            "the simulator did not stop cleanly on Ctrl-C\n{}",
            show()
        ));
    }
    let mut notes = vec!["a hover flown against it landed".to_string()];
    if let Some(r) = arg(args, "--report") {
        let rep = json(&p.work.join(r))?;
        if rep["truth_hash"].as_str().is_none() {
            return Err(format!("{r}: no truth hash: {rep}"));
        }
        notes.push(format!("{r} written"));
    }
    Ok(notes.join(", "))
}

/// The seed 1 section IV replay: its table on stdout, Figs. 6-11 as PNG files.
fn paper(ctx: &Ctx, p: &Place, cmd: &str, args: &[String], cwd: &Path) -> Result<String, String> {
    let out = sh(ctx, p, cwd, cmd, Duration::from_secs(120), &[]);
    out.ok()?;
    let rows = out
        .stdout
        .lines()
        .filter(|l| l.contains(" fly-by ") || l.contains(" fly-over "))
        .count();
    if !out.stdout.contains("section IV replay") || rows < 8 {
        return Err(format!("no table of the 8 runs\n{}", out.show()));
    }
    let out_dir = arg(args, "--work-dir").or(arg(args, "--out"));
    let dir = cwd.join(out_dir.unwrap_or("out/qball-paper"));
    let names: Vec<String> = fs::read_dir(&dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    for fig in ["fig6_", "fig7_", "fig8_9_", "fig10_11_"] {
        if !names
            .iter()
            .any(|n| n.starts_with(fig) && n.ends_with(".png"))
        {
            return Err(format!("no {fig}*.png in {}: {names:?}", dir.display()));
        }
    }
    Ok(format!(
        "table of {rows} runs, {} figures in {}",
        names.len(),
        dir.strip_prefix(cwd).unwrap_or(&dir).display()
    ))
}

/// A ground-station recipe: `tests/python/readme/ground_station.py KIND ARGS --sitl SERVE`.
fn ground_station(
    ctx: &Ctx,
    name: String,
    kind: &'static str,
    prepare: impl FnOnce(&Place) -> Vec<String> + Send + 'static,
) -> Result<Job, String> {
    let serve = ctx.serve.clone().ok_or_else(|| {
        format!("{name}: the Ground stations section names no `sitl` command to start")
    })?;
    Ok(job(name, false, move |c, p| {
        let args = prepare(p);
        gs_run(c, p, kind, &args, &serve)
    }))
}

fn gs_run(ctx: &Ctx, p: &Place, kind: &str, args: &[String], sitl: &str) -> Result<String, String> {
    let script_py = ctx.repo.join("tests/python/readme/ground_station.py");
    let mut script = format!("python -u {} {kind}", q(&script_py.display().to_string()));
    for a in args {
        script.push(' ');
        script.push_str(&q(a));
    }
    script.push_str(&format!(" --sitl {}", q(sitl)));
    let out = sh(ctx, p, &p.work, &script, Duration::from_secs(200), &[]);
    if out.code != Some(0) || !out.stdout.trim_end().ends_with("OK") {
        return Err(format!(
            "{}\n--- full stdout ---\n{}",
            out.show(),
            out.stdout
        ));
    }
    let checked: Vec<&str> = out
        .stdout
        .lines()
        .filter_map(|l| l.strip_prefix("checked: "))
        .collect();
    Ok(checked.join("; "))
}

// ---------------------------------------------------------------------------------------------
// Synopses: every alternative flown by some case

struct Case {
    /// The synopsis alternatives this case exercises, spelled as the synopsis spells them.
    uses: &'static [&'static str],
    /// The arguments it runs with (after the synopsis' program and base arguments).
    args: &'static str,
    how: How,
}

#[derive(Clone, Copy)]
enum How {
    Flight(Expect),
    /// A `sitl` serving ground stations on these links: each must answer.
    Links,
    /// A flight during which nothing arrives on 14550 and 14540.
    Silent(Expect),
    Paper,
}

/// `target/release/sitl [--scenario ... | --mission FILE] [--vehicle V] ...`.
const SITL_CASES: &[Case] = &[
    Case {
        uses: &["--scenario hover", "--vehicle V", "--controller se3", "--seed N", "--home LAT,LON,ALT", "--wind SPEED[:FROM_DEG[:GUST]]", "--summary-json PATH"],
        args: "--scenario hover --vehicle crazyflie --controller se3 --seed 7 --home 47.3980,8.5460,500 --wind 3:90:0.5 --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--mission FILE", "--data-dir DIR", "--summary-json PATH"],
        // A short mission (SMALL_MISSION): the example missions are flown by scripts/fly.sh
        // and by `sitl --help`'s example already.
        args: "--mission small.waypoints --data-dir data --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--world FILE"],
        args: "--world missions/worlds/pillars.json --vehicle crazyflie --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--scenario step-z", "--speed N"],
        args: "--scenario step-z --speed 20 --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--scenario step-xy", "--controller cascade", "--speed max"],
        args: "--scenario step-xy --controller cascade --speed max --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--scenario box"],
        args: "--scenario box --summary-json s.json",
        how: How::Flight(Expect::Landed),
    },
    Case {
        uses: &["--speed 1", "--timeout S"],
        args: "--scenario hover --speed 1 --timeout 4 --summary-json s.json",
        how: How::Flight(Expect::Timeout),
    },
    Case {
        uses: &["--fault KIND@T", "--no-gcs"],
        args: "--scenario hover --fault motor1-off@15 --no-gcs --summary-json s.json",
        how: How::Silent(Expect::Crashed),
    },
    Case {
        uses: &["--gcs URL ..."],
        args: "--gcs udpout:127.0.0.1:14600 --gcs udpin:127.0.0.1:14601 --gcs tcpin:127.0.0.1:14602",
        how: How::Links,
    },
];

/// `sitl --scenario qball-paper [--seed N] [--work-dir DIR]`.
const PAPER_CASES: &[Case] = &[
    Case {
        uses: &[],
        args: "",
        how: How::Paper,
    },
    Case {
        uses: &["--seed N", "--work-dir DIR"],
        args: "--seed 2 --work-dir figs",
        how: How::Paper,
    },
];

fn synopsis(_ctx: &Ctx, name: &str, cmd: &str) -> Result<Vec<Job>, String> {
    let s = readme::parse_synopsis(cmd).map_err(|e| format!("{name}: {e}"))?;
    let cases = match (program(&s.program), s.base.join(" ").as_str()) {
        ("sitl", "") => SITL_CASES,
        ("sitl", "--scenario qball-paper") => PAPER_CASES,
        _ => {
            return Err(format!(
                "{name}: a synopsis this test has no cases for (fn synopsis)"
            ))
        }
    };
    let used: HashSet<&str> = cases.iter().flat_map(|c| c.uses.iter().copied()).collect();
    let uncovered: Vec<&String> = s
        .alternatives
        .iter()
        .filter(|a| !used.contains(a.as_str()))
        .collect();
    if !uncovered.is_empty() {
        return Err(format!(
            "{name}: no case in tests/tests/readme.rs flies {uncovered:?}: add one (SITL_CASES / PAPER_CASES)"
        ));
    }
    let stale: Vec<&&str> = used
        .iter()
        .filter(|u| !s.alternatives.iter().any(|a| a == *u))
        .collect();
    if !stale.is_empty() {
        return Err(format!(
            "{name}: cases use {stale:?}, which the synopsis no longer has"
        ));
    }
    let head = std::iter::once(s.program.clone())
        .chain(s.base.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    Ok(cases
        .iter()
        .map(|c| {
            let run = format!("{head} {}", c.args).trim().to_string();
            let args = words(&run)[1..].to_vec();
            let how = c.how;
            let realtime = matches!(how, How::Links) || arg(&args, "--speed") == Some("1");
            job(
                format!(
                    "{} synopsis as `{run}`",
                    name.split(' ').next().unwrap_or("")
                ),
                !realtime,
                move |ctx, p| match how {
                    How::Flight(e) => {
                        if run.contains("small.waypoints") {
                            fs::write(p.work.join("small.waypoints"), SMALL_MISSION).unwrap();
                        }
                        let out = sh(ctx, p, &p.work, &run, Duration::from_secs(240), &[]);
                        flight_checks(ctx, &p.work, &args, &out, e)
                    }
                    How::Links => gs_run(ctx, p, "links", &[], &run),
                    How::Silent(e) => {
                        let code = match e {
                            Expect::Landed => "0",
                            Expect::Crashed => "2",
                            Expect::Timeout => "3",
                        };
                        gs_run(ctx, p, "silent", &[code.into()], &run)?;
                        let s = json(&p.work.join("s.json"))?;
                        let outcome = format!("{e:?}").to_lowercase();
                        if s["outcome"] != outcome.as_str() {
                            return Err(format!(
                                "s.json: outcome {}, expected {outcome}",
                                s["outcome"]
                            ));
                        }
                        Ok(format!("{outcome}, and nothing sent to 14550 or 14540"))
                    }
                    How::Paper => paper(ctx, p, &run, &args, &p.work.clone()),
                },
            )
        })
        .collect())
}

// ---------------------------------------------------------------------------------------------
// The tests

#[test]
fn every_readme_recipe_runs_as_written() {
    let mut c = ctx("readme");
    let md = fs::read_to_string(c.repo.join("README.md")).unwrap();
    let found =
        readme::readme_recipes(&md).unwrap_or_else(|e| panic!("README.md:\n{}", e.join("\n")));
    // The command the ground-station recipes start.
    let serve = found.iter().find_map(|f| match &f.recipe {
        Recipe::Shell(s)
            if f.section == "Ground stations" && words(s).len() == 1 && program(s) == "sitl" =>
        {
            Some(s.clone())
        }
        _ => None,
    });
    Arc::get_mut(&mut c).unwrap().serve = serve;
    let mut seen = HashSet::new();
    let mut jobs = Vec::new();
    let mut unknown = Vec::new();
    for f in &found {
        if !seen.insert(format!("{:?}", f.recipe)) {
            continue;
        }
        match plan(&c, f) {
            Ok(j) => jobs.extend(j),
            Err(e) => unknown.push(e),
        }
    }
    assert!(
        unknown.is_empty(),
        "README.md has recipes this test cannot run:\n{}",
        unknown.join("\n")
    );
    run_all(c, jobs);
}

#[test]
fn help_examples_run_as_written() {
    let c = ctx("help");
    let mut jobs = Vec::new();
    let mut unknown = Vec::new();
    let mut n = 0;
    let mut seen = HashSet::new();
    for (prog, help) in &c.help {
        for ex in readme::help_examples(help) {
            n += 1;
            if !seen.insert(ex.clone()) {
                continue;
            }
            let f = Found {
                line: 0,
                section: format!("{prog} --help"),
                recipe: Recipe::Shell(ex.clone()),
            };
            match shell(&c, &format!("`{prog} --help`: `{ex}`"), &ex, &f.section) {
                Ok(j) => jobs.extend(j),
                Err(e) => unknown.push(e),
            }
        }
    }
    assert!(n >= 10, "only {n} --help examples found");
    assert!(
        unknown.is_empty(),
        "--help examples this test cannot run:\n{}",
        unknown.join("\n")
    );
    run_all(c, jobs);
}
