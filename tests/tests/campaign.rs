//! `sitl campaign` end to end: the real `sitl` binary flying real two-process flights in
//! parallel, its results read back from the files it wrote.
//!
//! They need the release binaries: `cargo build --release --workspace` (the README's test
//! command does it first).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;
use tests::clients::{bin_dir, run_campaign, run_sitl, scratch};

fn sitl_bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_sitl"))
}

/// Runs `sitl campaign ARGS`: (exit code, stderr).
fn campaign(args: &[&str]) -> (i32, String) {
    run_campaign(&sitl_bin(), args, &[], Duration::from_secs(300))
}

fn lines(p: &Path) -> Vec<Value> {
    std::fs::read_to_string(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("file")).expect("JSON")
}

/// The truth hash of each flight, by id.
fn hashes(results: &[Value]) -> BTreeMap<String, String> {
    results
        .iter()
        .map(|r| {
            (
                r["id"].as_str().unwrap().to_string(),
                r["summary"]["truth_hash"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

#[test]
fn a_campaign_flies_its_grid_in_parallel_each_flight_as_sitl_flies_it() {
    bin_dir();
    let dir = scratch("campaign-grid").join("c");
    let d = dir.to_str().unwrap();
    let (code, err) = campaign(&[
        "--scenario",
        "hover",
        "--vehicle",
        "x500",
        "--vehicle",
        "crazyflie",
        "--seeds",
        "1..3",
        "--jobs",
        "2",
        "--keep-logs",
        "2",
        "--out",
        d,
    ]);
    assert_eq!(code, 0, "{err}");
    let results = lines(&dir.join("results.jsonl"));
    assert_eq!(results.len(), 6, "{err}");
    assert!(results.iter().all(|r| r["outcome"] == "landed"));
    assert_eq!(hashes(&results).len(), 6, "six different flights");
    let s = json(&dir.join("summary.json"));
    assert_eq!(s["flights"], 6);
    assert_eq!(s["landed"], 6);
    assert_eq!(s["crashed"], 0);
    assert_eq!(s["pending"], 0);
    assert_eq!(s["success_rate"], 1.0);
    let xt = &s["metrics"]["max_tracking_error_m"];
    assert_eq!(xt["n"], 6);
    assert!(xt["p50"].as_f64().unwrap() <= xt["p95"].as_f64().unwrap());
    assert!(xt["max"].as_f64().unwrap() < 1.0, "{xt}");
    // The vehicle axis is broken down.
    assert_eq!(s["by"]["vehicle"]["crazyflie"]["flights"], 3);
    // The two worst flights keep their logs and reviews; the others' scratch is gone.
    let worst = s["worst"].as_array().unwrap();
    assert_eq!(worst.len(), 2);
    let kept: Vec<PathBuf> = std::fs::read_dir(dir.join("flights"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(kept.len(), 2, "{kept:?}");
    for w in worst {
        let log = Path::new(w["log"].as_str().expect("a kept log"));
        assert!(log.is_file() && log.extension().unwrap() == "mcap");
        let id = w["id"].as_str().unwrap();
        assert!(dir.join("flights").join(id).join("review.html").is_file());
    }
    let csv = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7);
    assert!(csv.lines().next().unwrap().contains("truth_hash"));
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("data:image/png;base64,"));
    assert!(html.contains("max_tracking_error_m"));
    // A campaign flight is the flight `sitl` flies with the same flags.
    let one = results
        .iter()
        .find(|r| r["inputs"]["vehicle"] == "crazyflie" && r["inputs"]["seed"] == 2)
        .expect("crazyflie seed 2");
    let by_hand = run_sitl(
        &sitl_bin(),
        &scratch("campaign-by-hand"),
        &[
            "--scenario",
            "hover",
            "--vehicle",
            "crazyflie",
            "--seed",
            "2",
            "--no-gcs",
            "--no-log",
        ],
        Duration::from_secs(120),
    );
    assert_eq!(by_hand.code, 0, "{}", by_hand.stderr);
    assert_eq!(
        by_hand.summary()["truth_hash"],
        one["summary"]["truth_hash"]
    );
}

#[test]
fn a_campaign_resumes_what_it_has_not_flown_and_fails_below_its_success_rate() {
    bin_dir();
    let dir = scratch("campaign-resume").join("c");
    let d = dir.to_str().unwrap();
    let args = [
        "--scenario",
        "box",
        "--seeds",
        "1..2",
        "--faults",
        "none",
        "--faults",
        "motor1-off@12",
        "--keep-logs",
        "1",
        "--out",
        d,
    ];
    let (code, err) = campaign(&args);
    assert_eq!(code, 6, "two of four flights crash: below 100 %\n{err}");
    let first = lines(&dir.join("results.jsonl"));
    assert_eq!(first.len(), 4);
    let s = json(&dir.join("summary.json"));
    assert_eq!(
        (s["landed"].clone(), s["crashed"].clone()),
        (2.into(), 2.into())
    );
    assert_eq!(s["worst"][0]["outcome"], "crashed");
    // A crash is the worst flight: its log is the one kept.
    assert!(Path::new(s["worst"][0]["log"].as_str().unwrap()).is_file());
    // Lose the record of one flight: the same command flies that flight alone, bit for bit
    // the same, and leaves the others as they were.
    let text = std::fs::read_to_string(dir.join("results.jsonl")).unwrap();
    let kept: Vec<&str> = text.lines().collect();
    std::fs::write(dir.join("results.jsonl"), kept[..3].join("\n") + "\n").unwrap();
    let (code, err) = campaign(&[&args[..], &["--min-success-rate", "0.5"]].concat());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("3 flown before, 1 to fly"), "{err}");
    let second = lines(&dir.join("results.jsonl"));
    assert_eq!(hashes(&first), hashes(&second));
    // Without a spec or flight flags, the directory's own spec is resumed: nothing to fly.
    let (code, err) = campaign(&["--out", d, "--min-success-rate", "0.5"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("all 4 flights"), "{err}");
}

#[test]
fn a_bad_spec_or_results_file_is_named_and_nothing_is_lost() {
    bin_dir();
    let root = scratch("campaign-bad");
    let spec = root.join("spec.toml");
    std::fs::write(
        &spec,
        "name = \"bad\"\nscenario = \"hover\"\nvehicle = [\"x500\", \"x600\"]\nseeds = \"1..2\"\n",
    )
    .unwrap();
    let out = root.join("c");
    let (code, err) = campaign(&[spec.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("x600"), "{err}");
    assert!(!out.join("results.jsonl").exists(), "nothing flew");
    // An unknown key is named.
    std::fs::write(&spec, "scenario = \"hover\"\nseed = 3\n").unwrap();
    let (code, err) = campaign(&[spec.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("seed"), "{err}");
    // A results file that is not one is not flown over, nor rewritten.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("results.jsonl"), "not a result\n").unwrap();
    let (code, err) = campaign(&["--scenario", "hover", "--out", out.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("line 1"), "{err}");
    assert_eq!(
        std::fs::read_to_string(out.join("results.jsonl")).unwrap(),
        "not a result\n"
    );
}
