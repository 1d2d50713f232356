//! A campaign's results: one record per flight (`results.jsonl`), the aggregate
//! (`summary.json`), the table of every summary key (`results.csv`), and which flights are the
//! worst.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use super::spec::{Flight, FlightInputs};

/// One flown flight: a line of `results.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlightResult {
    pub id: String,
    pub index: usize,
    pub label: String,
    pub inputs: FlightInputs,
    /// `sitl`'s outcome (`landed`, `crashed`, `timeout`, `aborted`, `mission_rejected`), or
    /// `error` when it wrote no summary.
    pub outcome: String,
    pub exit_code: i32,
    /// `sitl`'s summary (its `--summary-json`), `null` on `error`.
    pub summary: Value,
    /// The last lines `sitl` wrote to its standard error when it failed.
    pub error: Option<String>,
}

impl FlightResult {
    pub fn landed(&self) -> bool {
        self.outcome == "landed"
    }

    pub fn metric(&self, key: &str) -> Option<f64> {
        self.summary.get(key).and_then(Value::as_f64)
    }
}

/// Reads the records of `path` (a missing file is no records). A line that does not parse is
/// an error naming the line: a results file is not rewritten over what it cannot read.
pub fn read_jsonl(path: &Path) -> Result<Vec<FlightResult>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(vec![]),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut out = vec![];
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(line) {
            Ok(r) => out.push(r),
            // A last line cut by a killed run is dropped (its flight is flown again).
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                eprintln!(
                    "sitl campaign: {}: the last line is cut off (a run was stopped mid-write); its flight is flown again",
                    path.display()
                );
            }
            Err(e) => anyhow::bail!(
                "{} line {}: not a campaign result ({e}); move the file away to start over",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

/// Appends one record as a line and flushes it.
pub fn append_jsonl(path: &Path, r: &FlightResult) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .with_context(|| format!("opening {}", path.display()))?;
    let line = serde_json::to_string(r)? + "\n";
    f.write_all(line.as_bytes())
        .and_then(|()| f.sync_data())
        .with_context(|| format!("writing {}", path.display()))
}

/// The campaign's flights that have results, one per flight (the last record of an id wins), in
/// the spec's order; records of flights the spec no longer holds are left out.
pub fn of_campaign(flights: &[Flight], records: Vec<FlightResult>) -> Vec<FlightResult> {
    let mut by_id: BTreeMap<String, FlightResult> = BTreeMap::new();
    for r in records {
        by_id.insert(r.id.clone(), r);
    }
    flights
        .iter()
        .filter_map(|f| {
            by_id.remove(&f.id).map(|mut r| {
                r.index = f.index;
                r
            })
        })
        .collect()
}

/// Summary keys with a distribution in the aggregate (those the flights have).
pub const METRICS: &[&str] = &[
    "max_cross_track_m",
    "rms_cross_track_m",
    "max_tracking_error_m",
    "rms_tracking_error_m",
    "est_rms_horizontal_m",
    "est_rms_vertical_m",
    "est_attitude_rms_deg",
    "goal_error_m",
    "min_clearance_m",
    "time_to_goal_s",
    "mission_time_s",
    "max_touchdown_speed_mps",
    "sim_time_s",
    "real_time_factor",
];

/// Keys where a bigger value is the better flight.
const BIGGER_IS_BETTER: &[&str] = &["min_clearance_m", "real_time_factor"];

/// The distribution of one key over the flights that have it. Percentiles are nearest-rank
/// (the smallest value with at least p % of the values at or below it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub n: usize,
    pub min: f64,
    pub mean: f64,
    pub p50: f64,
    pub p90: f64,
    pub p95: f64,
    pub p99: f64,
    pub max: f64,
}

impl Stats {
    pub fn of(values: &[f64]) -> Option<Stats> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let rank = |p: f64| v[((p / 100.0 * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Some(Stats {
            n: v.len(),
            min: v[0],
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p50: rank(50.0),
            p90: rank(90.0),
            p95: rank(95.0),
            p99: rank(99.0),
            max: v[v.len() - 1],
        })
    }
}

/// The key that ranks landed flights: the spec's, else the first of these the flights have.
pub fn worst_key(results: &[FlightResult], asked: Option<&str>) -> Option<String> {
    if let Some(k) = asked {
        return Some(k.to_string());
    }
    ["max_cross_track_m", "goal_error_m", "max_tracking_error_m"]
        .into_iter()
        .find(|k| results.iter().any(|r| r.metric(k).is_some()))
        .map(str::to_string)
}

/// The flights from worst to best: failures first (in the spec's order), then landed flights by
/// `key` (worst first; a landed flight without the key after those with it).
pub fn ranked<'a>(results: &'a [FlightResult], key: Option<&str>) -> Vec<&'a FlightResult> {
    let bigger_better = key.is_some_and(|k| BIGGER_IS_BETTER.contains(&k));
    let badness = |r: &FlightResult| -> f64 {
        match key.and_then(|k| r.metric(k)) {
            Some(v) if bigger_better => -v,
            Some(v) => v,
            None => f64::NEG_INFINITY,
        }
    };
    let mut v: Vec<&FlightResult> = results.iter().collect();
    v.sort_by(|a, b| {
        a.landed()
            .cmp(&b.landed())
            .then_with(|| badness(b).total_cmp(&badness(a)))
            .then(a.index.cmp(&b.index))
    });
    v
}

/// The ids of the `keep` worst flights (whose logs are kept).
pub fn worst_ids(results: &[FlightResult], key: Option<&str>, keep: usize) -> BTreeSet<String> {
    ranked(results, key)
        .into_iter()
        .take(keep)
        .map(|r| r.id.clone())
        .collect()
}

fn outcome_counts<'a>(
    results: impl IntoIterator<Item = &'a FlightResult>,
) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for r in results {
        *m.entry(r.outcome.clone()).or_insert(0) += 1;
    }
    m
}

/// An input's name and how to read it off a flight's inputs.
type InputAxis = (&'static str, fn(&FlightInputs) -> String);

/// Inputs that vary across the campaign (the grid's and the draws' axes), for the breakdown.
fn varying_inputs(results: &[FlightResult]) -> Vec<InputAxis> {
    let all: Vec<InputAxis> = vec![
        ("vehicle", |i| i.vehicle.clone()),
        ("mission", |i| i.mission.clone().unwrap_or_default()),
        ("world", |i| i.world.clone().unwrap_or_default()),
        ("scenario", |i| i.scenario.clone().unwrap_or_default()),
        ("controller", |i| i.controller.clone().unwrap_or_default()),
        ("state_source", |i| {
            i.state_source.clone().unwrap_or_default()
        }),
        ("gps", |i| i.gps.clone()),
        ("home", |i| i.home.clone().unwrap_or_default()),
        ("wind", |i| i.wind.clone()),
        ("fault", |i| i.fault.join(",")),
    ];
    all.into_iter()
        .filter(|(_, f)| {
            let vals: BTreeSet<String> = results.iter().map(|r| f(&r.inputs)).collect();
            // Drawn winds differ on every flight: not a breakdown.
            vals.len() > 1 && vals.len() < results.len().max(2)
        })
        .collect()
}

/// `summary.json`: counts, success rate, the distributions, a breakdown per varying input, and
/// the worst flights with their kept logs.
pub fn aggregate(
    name: &str,
    flights: &[Flight],
    results: &[FlightResult],
    key: Option<&str>,
    kept_logs: &BTreeMap<String, String>,
    keep: usize,
) -> Value {
    let counts = outcome_counts(results);
    let count = |k: &str| counts.get(k).copied().unwrap_or(0);
    let landed = count("landed");
    let rate = |landed: usize, n: usize| {
        if n == 0 {
            Value::Null
        } else {
            json!(landed as f64 / n as f64)
        }
    };
    let metrics: BTreeMap<&str, Stats> = METRICS
        .iter()
        .filter_map(|k| {
            let v: Vec<f64> = results.iter().filter_map(|r| r.metric(k)).collect();
            Stats::of(&v).map(|s| (*k, s))
        })
        .collect();
    let mut by = serde_json::Map::new();
    for (axis, f) in varying_inputs(results) {
        let mut groups: BTreeMap<String, Vec<&FlightResult>> = BTreeMap::new();
        for r in results {
            groups.entry(f(&r.inputs)).or_default().push(r);
        }
        let g: serde_json::Map<String, Value> = groups
            .into_iter()
            .map(|(v, rs)| {
                let l = rs.iter().filter(|r| r.landed()).count();
                let k = key
                    .map(|k| Stats::of(&rs.iter().filter_map(|r| r.metric(k)).collect::<Vec<_>>()));
                (
                    v,
                    json!({
                        "flights": rs.len(),
                        "landed": l,
                        "success_rate": rate(l, rs.len()),
                        "worst_by": k.flatten(),
                    }),
                )
            })
            .collect();
        by.insert(axis.to_string(), Value::Object(g));
    }
    let worst: Vec<Value> = ranked(results, key)
        .into_iter()
        .take(keep)
        .map(|r| {
            json!({
                "id": r.id,
                "index": r.index,
                "label": r.label,
                "outcome": r.outcome,
                "message": r.summary.get("message").cloned().unwrap_or_else(|| json!(r.error)),
                "value": key.and_then(|k| r.metric(k)),
                "truth_hash": r.summary.get("truth_hash").cloned().unwrap_or(Value::Null),
                "log": kept_logs.get(&r.id),
                "sitl": format!("sitl {}", r.inputs.sitl_args().join(" ")),
            })
        })
        .collect();
    json!({
        "campaign": name,
        "flights": flights.len(),
        "finished": results.len(),
        "pending": flights.len() - results.len(),
        "landed": landed,
        "crashed": count("crashed"),
        "timeout": count("timeout"),
        "aborted": count("aborted"),
        "mission_rejected": count("mission_rejected"),
        "error": count("error"),
        "success_rate": rate(landed, results.len()),
        "outcomes": counts,
        "worst_by": key,
        "metrics": metrics,
        "by": by,
        "worst": worst,
    })
}

/// `results.csv`: one row per flight, its inputs and every summary key with a value that is a
/// number, a string or a bool (objects and arrays as their JSON text).
pub fn write_csv(path: &Path, results: &[FlightResult]) -> Result<()> {
    let mut keys: BTreeSet<String> = BTreeSet::new();
    for r in results {
        if let Some(o) = r.summary.as_object() {
            keys.extend(o.keys().cloned());
        }
    }
    let input_cols = [
        "scenario",
        "mission",
        "world",
        "explore",
        "vehicle",
        "controller",
        "state_source",
        "gps",
        "camera",
        "home",
        "wind",
        "seed",
        "fault",
        "timeout",
        "speed",
        "draw",
    ];
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("writing {}", path.display()))?;
    let mut header: Vec<String> = vec![
        "id".into(),
        "index".into(),
        "label".into(),
        "outcome".into(),
    ];
    header.extend(input_cols.iter().map(|c| format!("input.{c}")));
    header.extend(keys.iter().cloned());
    w.write_record(&header)?;
    let cell = |v: Option<&Value>| -> String {
        match v {
            None | Some(Value::Null) => String::new(),
            Some(Value::String(s)) => s.clone(),
            Some(v) => v.to_string(),
        }
    };
    for r in results {
        let inputs = serde_json::to_value(&r.inputs)?;
        let mut row = vec![
            r.id.clone(),
            r.index.to_string(),
            r.label.clone(),
            r.outcome.clone(),
        ];
        row.extend(input_cols.iter().map(|c| {
            match inputs.get(*c) {
                Some(Value::Array(a)) => a
                    .iter()
                    .map(|x| x.as_str().unwrap_or_default().to_string())
                    .collect::<Vec<_>>()
                    .join(","),
                v => cell(v),
            }
        }));
        row.extend(keys.iter().map(|k| cell(r.summary.get(k))));
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::spec::{expand, OneOrMany, Seeds, Spec};

    fn flights(n: u64) -> Vec<Flight> {
        expand(&Spec {
            scenario: Some(OneOrMany::One("hover".into())),
            seeds: Some(Seeds::Text(format!("1..{n}"))),
            ..Spec::default()
        })
        .unwrap()
    }

    fn result(f: &Flight, outcome: &str, xt: f64) -> FlightResult {
        FlightResult {
            id: f.id.clone(),
            index: f.index,
            label: f.label.clone(),
            inputs: f.inputs.clone(),
            outcome: outcome.into(),
            exit_code: if outcome == "landed" { 0 } else { 2 },
            summary: json!({"outcome": outcome, "max_cross_track_m": xt, "message": "m"}),
            error: None,
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        let s = Stats::of(&v).unwrap();
        assert_eq!(
            (s.p50, s.p90, s.p95, s.p99, s.max),
            (50.0, 90.0, 95.0, 99.0, 100.0)
        );
        let s = Stats::of(&[3.0, 1.0, f64::NAN]).unwrap();
        assert_eq!((s.n, s.min, s.p50, s.max), (2, 1.0, 1.0, 3.0));
        assert!(Stats::of(&[]).is_none());
    }

    #[test]
    fn failures_rank_worst_then_the_key_and_the_aggregate_counts_them() {
        let f = flights(4);
        let r = vec![
            result(&f[0], "landed", 0.5),
            result(&f[1], "landed", 2.0),
            result(&f[2], "crashed", 0.1),
            result(&f[3], "landed", 1.0),
        ];
        let order: Vec<usize> = ranked(&r, Some("max_cross_track_m"))
            .iter()
            .map(|r| r.index)
            .collect();
        assert_eq!(order, vec![2, 1, 3, 0]);
        let a = aggregate(
            "t",
            &f,
            &r[..3],
            Some("max_cross_track_m"),
            &BTreeMap::new(),
            2,
        );
        assert_eq!(a["flights"], 4);
        assert_eq!(a["finished"], 3);
        assert_eq!(a["pending"], 1);
        assert_eq!(a["crashed"], 1);
        assert!((a["success_rate"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(a["metrics"]["max_cross_track_m"]["max"], 2.0);
        assert_eq!(a["worst"].as_array().unwrap().len(), 2);
        assert_eq!(a["worst"][0]["outcome"], "crashed");
    }

    #[test]
    fn results_read_back_keep_the_last_record_and_drop_a_cut_line() {
        let f = flights(2);
        let dir = std::env::temp_dir().join(format!("campaign-res-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("results.jsonl");
        let _ = std::fs::remove_file(&p);
        append_jsonl(&p, &result(&f[0], "crashed", 0.0)).unwrap();
        append_jsonl(&p, &result(&f[0], "landed", 0.3)).unwrap();
        let mut text = std::fs::read_to_string(&p).unwrap();
        text.push_str("{\"id\":\"cut");
        std::fs::write(&p, &text).unwrap();
        let back = of_campaign(&f, read_jsonl(&p).unwrap());
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].outcome, "landed");
        std::fs::write(&p, "not json\n{}\n").unwrap();
        assert!(read_jsonl(&p).unwrap_err().to_string().contains("line 1"));
        let csv_path = dir.join("r.csv");
        write_csv(&csv_path, &back).unwrap();
        let csv = std::fs::read_to_string(&csv_path).unwrap();
        assert!(csv.lines().next().unwrap().contains("max_cross_track_m"));
        assert_eq!(csv.lines().count(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
