//! `sitl campaign --slurm` against a real Slurm: a single-node cluster (slurmctld and slurmd on
//! this machine, `tests/slurm/cluster.sh`, which installs Debian's slurm-wlm and munge when
//! they are missing) runs a campaign as a job array and its afterok merge job, and the merged
//! result is the one a local run of the same spec gives.
//!
//! Skipped, saying why, where the cluster cannot be had (not root, or no apt-get).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use tests::clients::{bin_dir, repo_root, run_campaign, scratch, wait_with_deadline};

struct Cluster {
    dir: PathBuf,
}

impl Cluster {
    /// Starts the cluster, or says why it cannot.
    fn start(dir: &Path) -> Result<Cluster, String> {
        let script = repo_root().join("tests/slurm/cluster.sh");
        let child = Command::new(&script)
            .arg("start")
            .arg(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run cluster.sh");
        let out = wait_with_deadline(child, Duration::from_secs(600));
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        match out.status.code() {
            Some(0) => Ok(Cluster {
                dir: dir.to_path_buf(),
            }),
            Some(3) => Err(err),
            c => panic!("cluster.sh start failed ({c:?}):\n{err}"),
        }
    }

    fn conf(&self) -> PathBuf {
        self.dir.join("slurm.conf")
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new(repo_root().join("tests/slurm/cluster.sh"))
            .arg("stop")
            .arg(&self.dir)
            .status();
    }
}

fn campaign(args: &[&str], slurm_conf: Option<&Path>) -> (i32, String) {
    let env: Vec<(&str, &Path)> = slurm_conf.map(|c| ("SLURM_CONF", c)).into_iter().collect();
    run_campaign(
        Path::new(env!("CARGO_BIN_EXE_sitl")),
        args,
        &env,
        Duration::from_secs(600),
    )
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("file")).expect("JSON")
}

/// What two runs of one spec must agree on: per flight its id, outcome and truth hash; the
/// counts; every metric but the wall-clock ones; the worst flights in order.
fn comparable(dir: &Path) -> Value {
    let mut s = json(&dir.join("summary.json"));
    let o = s.as_object_mut().unwrap();
    o.remove("campaign");
    if let Some(m) = o.get_mut("metrics").and_then(Value::as_object_mut) {
        m.remove("real_time_factor");
    }
    let worst: Vec<Value> = o["worst"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| serde_json::json!([w["id"], w["outcome"], w["value"], w["truth_hash"]]))
        .collect();
    o.insert("worst".into(), worst.into());
    let flights: Vec<Value> = std::fs::read_to_string(dir.join("results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let r: Value = serde_json::from_str(l).unwrap();
            serde_json::json!([r["id"], r["outcome"], r["summary"]["truth_hash"]])
        })
        .collect();
    o.insert("flights_flown".into(), flights.into());
    s
}

#[test]
fn a_slurm_array_campaign_merges_to_what_the_local_run_gives() {
    bin_dir();
    let root = scratch("campaign-slurm");
    let cluster = match Cluster::start(&root.join("cluster")) {
        Ok(c) => c,
        Err(why) => {
            eprintln!("SKIPPED: no single-node Slurm here: {}", why.trim());
            return;
        }
    };
    let spec = [
        "--scenario",
        "hover",
        "--vehicle",
        "x500",
        "--vehicle",
        "crazyflie",
        "--seeds",
        "1..3",
        "--wind",
        "0",
        "--wind",
        "4:90:0.5",
        "--keep-logs",
        "3",
    ];
    let local = root.join("local");
    let (code, err) = campaign(
        &[
            &spec[..],
            &["--out", local.to_str().unwrap(), "--jobs", "2"],
        ]
        .concat(),
        None,
    );
    assert_eq!(code, 0, "{err}");
    let on_slurm = root.join("slurm");
    let (code, err) = campaign(
        &[
            &spec[..],
            &[
                "--out",
                on_slurm.to_str().unwrap(),
                "--slurm",
                "--slurm-tasks",
                "4",
                "--jobs",
                "1",
                "--slurm-wait",
            ],
        ]
        .concat(),
        Some(&cluster.conf()),
    );
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("as Slurm array job"), "{err}");
    // Every task ran as an array element and wrote its log; the merge consumed the parts.
    for k in 0..4 {
        let log = on_slurm.join(format!("slurm/task-{k}.log"));
        let text =
            std::fs::read_to_string(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        assert!(text.contains(&format!("chunk {k} of 4")), "{text}");
    }
    assert!(!on_slurm.join("parts").exists());
    let (a, b) = (comparable(&local), comparable(&on_slurm));
    assert_eq!(a["flights"], 12);
    assert_eq!(a["landed"], 12);
    assert_eq!(a, b, "the merged Slurm result differs from the local one");
    assert!(on_slurm.join("report.html").is_file());
}
