//! `sitl campaign`: many seeded flights from one spec, in parallel on the local cores or as a
//! Slurm job array, with one results table, an aggregate and a report.
//!
//! The shape of a campaign directory `DIR`:
//! * `campaign.json`: the spec as run and every flight's id and inputs (the chunks of a Slurm
//!   array and `sitl campaign merge` read the flights from it).
//! * `results.jsonl`: one flown flight per line ([`results::FlightResult`]); a re-run skips the
//!   flights it holds. `parts/chunk-K.jsonl`: a Slurm task's lines, until the merge.
//! * `summary.json`, `results.csv`, `report.html` (+ `report/*.png`): written at the end.
//! * `flights/ID/`: a flight's `sitl` scratch; only the worst flights' (their flight logs, the
//!   `sitl` output, a review page) are kept.
//!
//! Each flight is one `sitl` child process (the simulator and the autopilot over UDP on ports
//! of their own, in lockstep), so a campaign's flight is bit for bit the flight `sitl` flies by
//! hand with the same flags, whatever runs beside it.

pub mod report;
pub mod results;
pub mod spec;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use serde_json::Value;

use results::FlightResult;
use spec::{Flight, Spec};

/// Exit code when flights did not land (fewer than `--min-success-rate`).
pub const EXIT_FLIGHTS_FAILED: i32 = 6;

/// What `sitl campaign` is asked to do, beside the spec.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out: PathBuf,
    /// Flights in parallel.
    pub jobs: usize,
    /// The `sitl` binary each flight runs.
    pub sitl: PathBuf,
    /// Exit non-zero below this fraction of landed flights.
    pub min_success_rate: f64,
    /// Fly only the flights with `index % n == k` and write them to `parts/` (a Slurm task).
    pub chunk: Option<(usize, usize)>,
}

/// The campaign's file, `DIR/campaign.json`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct CampaignFile {
    pub name: String,
    pub spec: Spec,
    pub flights: Vec<Flight>,
}

impl CampaignFile {
    pub fn load(dir: &Path) -> Result<Self> {
        let p = dir.join("campaign.json");
        let text = std::fs::read_to_string(&p).with_context(|| {
            format!(
                "reading {} (is {} a campaign directory?)",
                p.display(),
                dir.display()
            )
        })?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a campaign file", p.display()))
    }

    fn keep(&self) -> usize {
        self.spec.keep_logs.unwrap_or(10)
    }
}

/// Expands the spec and writes `DIR/campaign.json`.
pub fn prepare(spec: Spec, out: &Path) -> Result<CampaignFile> {
    let flights = spec::expand(&spec)?;
    let name = spec.name.clone().unwrap_or_else(|| {
        out.file_name()
            .map_or("campaign".into(), |n| n.to_string_lossy().into_owned())
    });
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let c = CampaignFile {
        name,
        spec,
        flights,
    };
    let tmp = out.join("campaign.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&c)?)
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, out.join("campaign.json"))?;
    Ok(c)
}

/// Every record in `DIR` (results.jsonl and the Slurm tasks' parts).
fn all_records(dir: &Path) -> Result<Vec<FlightResult>> {
    let mut r = results::read_jsonl(&dir.join("results.jsonl"))?;
    let parts = dir.join("parts");
    if let Ok(entries) = std::fs::read_dir(&parts) {
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "jsonl"))
            .collect();
        files.sort();
        for f in files {
            r.extend(results::read_jsonl(&f)?);
        }
    }
    Ok(r)
}

fn flight_dir(out: &Path, id: &str) -> PathBuf {
    out.join("flights").join(id)
}

/// The last `n` lines of a file, for a failed flight's record.
fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Flies one flight as a `sitl` child; its record.
async fn fly(sitl: &Path, out: &Path, f: &Flight) -> Result<FlightResult> {
    let dir = flight_dir(out, &f.id);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let summary_path = dir.join("summary.json");
    let log = std::fs::File::create(dir.join("sitl.log"))?;
    let mut cmd = tokio::process::Command::new(sitl);
    cmd.args(f.inputs.sitl_args())
        .arg("--no-gcs")
        .arg("--summary-json")
        .arg(&summary_path)
        .arg("--work-dir")
        .arg(dir.join("work"))
        .arg("--log-dir")
        .arg(dir.join("logs"))
        .arg("--data-dir")
        .arg(dir.join("data"))
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        // Its own process group: a Ctrl-C at the terminal reaches the campaign only, which
        // stops the flights it has not recorded (their `sitl` killed, whose simulator and
        // autopilot leave when its pipes close) and keeps what was recorded.
        .process_group(0)
        .kill_on_drop(true);
    let status = cmd
        .status()
        .await
        .with_context(|| format!("starting {}", sitl.display()))?;
    let code = status.code().unwrap_or(-1);
    let summary: Option<Value> = std::fs::read_to_string(&summary_path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let _ = std::fs::remove_dir_all(dir.join("work"));
    let _ = std::fs::remove_dir_all(dir.join("data"));
    Ok(match summary {
        Some(s) => FlightResult {
            id: f.id.clone(),
            index: f.index,
            label: f.label.clone(),
            inputs: f.inputs.clone(),
            outcome: s["outcome"].as_str().unwrap_or("error").to_string(),
            exit_code: code,
            error: (code != 0).then(|| tail(&dir.join("sitl.log"), 3)),
            summary: s,
        },
        None => FlightResult {
            id: f.id.clone(),
            index: f.index,
            label: f.label.clone(),
            inputs: f.inputs.clone(),
            outcome: "error".into(),
            exit_code: code,
            summary: Value::Null,
            error: Some(tail(&dir.join("sitl.log"), 5)),
        },
    })
}

/// The kept flight logs: id -> the flight's last MCAP log in its directory.
fn kept_logs(out: &Path, results: &[FlightResult]) -> BTreeMap<String, String> {
    results
        .iter()
        .filter_map(|r| {
            let logs = flight_dir(out, &r.id).join("logs");
            let mut files: Vec<PathBuf> = std::fs::read_dir(&logs)
                .ok()?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
                .collect();
            files.sort();
            files.pop().map(|p| (r.id.clone(), p.display().to_string()))
        })
        .collect()
}

/// Removes the scratch of every flight that is not among the `keep` worst. A flight that is
/// not among the worst of the flights flown so far never is later, so this runs after each one.
fn prune(out: &Path, results: &[FlightResult], key: Option<&str>, keep: usize) {
    let worst = results::worst_ids(results, key, keep);
    for r in results {
        if !worst.contains(&r.id) {
            let d = flight_dir(out, &r.id);
            if d.exists() {
                let _ = std::fs::remove_dir_all(d);
            }
        }
    }
}

fn progress_style() -> indicatif::ProgressStyle {
    indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {bar:30.cyan/blue} {pos}/{len} flights  {msg}  ETA {eta}",
    )
    .expect("template")
}

/// One line about a finished flight.
fn flight_line(r: &FlightResult, key: Option<&str>) -> String {
    let v = key
        .and_then(|k| r.metric(k).map(|v| format!(", {k} {v:.3}")))
        .unwrap_or_default();
    let why = if r.landed() {
        String::new()
    } else {
        format!(
            ": {}",
            r.summary["message"]
                .as_str()
                .map(str::to_string)
                .or_else(|| r.error.clone())
                .unwrap_or_default()
                .lines()
                .last()
                .unwrap_or_default()
        )
    };
    format!(
        "flight {} ({}): {}{v}{why}",
        r.index + 1,
        r.label,
        r.outcome
    )
}

/// Flies the flights of `c` that `DIR` has no result for (or a chunk of them), `jobs` at a
/// time, appending each record as it lands. Returns whether it was interrupted.
pub async fn fly_all(c: &CampaignFile, opts: &RunOptions) -> Result<bool> {
    let out = &opts.out;
    let mut done = results::of_campaign(&c.flights, all_records(out)?);
    let have: std::collections::BTreeSet<String> = done.iter().map(|r| r.id.clone()).collect();
    let todo: Vec<Flight> = c
        .flights
        .iter()
        .filter(|f| !have.contains(&f.id))
        .filter(|f| opts.chunk.is_none_or(|(k, n)| f.index % n == k))
        .cloned()
        .collect();
    let sink = match opts.chunk {
        Some((k, _)) => {
            let parts = out.join("parts");
            std::fs::create_dir_all(&parts)?;
            parts.join(format!("chunk-{k:04}.jsonl"))
        }
        None => out.join("results.jsonl"),
    };
    let chunk_note = opts
        .chunk
        .map(|(k, n)| format!(" (chunk {k} of {n})"))
        .unwrap_or_default();
    if todo.is_empty() {
        eprintln!(
            "sitl campaign: {}: all {} flights{chunk_note} are flown ({})",
            c.name,
            c.flights.len(),
            sink.display()
        );
        return Ok(false);
    }
    eprintln!(
        "sitl campaign: {}: {} flights, {} flown before, {} to fly{chunk_note}, {} at a time; results in {}",
        c.name,
        c.flights.len(),
        done.len(),
        todo.len(),
        opts.jobs.min(todo.len()),
        sink.display()
    );
    let pb = indicatif::ProgressBar::new(todo.len() as u64);
    pb.set_style(progress_style());
    let lines = pb.is_hidden();
    let started = Instant::now();
    let sem = Arc::new(tokio::sync::Semaphore::new(opts.jobs.max(1)));
    let mut set = tokio::task::JoinSet::new();
    for f in todo.clone() {
        let sem = sem.clone();
        let sitl = opts.sitl.clone();
        let out = out.clone();
        set.spawn(async move {
            let _permit = sem.acquire_owned().await.expect("semaphore");
            fly(&sitl, &out, &f).await
        });
    }
    let keep = c.keep();
    let asked = c.spec.worst_by.clone();
    let mut failed = 0usize;
    let mut flown = 0usize;
    use tokio::signal::unix::{signal, SignalKind};
    let mut int = signal(SignalKind::interrupt())?;
    // Slurm's scancel and a CI runner's cancel send SIGTERM.
    let mut term = signal(SignalKind::terminate())?;
    let interrupted = loop {
        let next = tokio::select! {
            n = set.join_next() => n,
            _ = int.recv() => break true,
            _ = term.recv() => break true,
        };
        let Some(joined) = next else { break false };
        let r = joined.map_err(|e| anyhow!("a flight's task failed: {e}"))??;
        results::append_jsonl(&sink, &r)?;
        flown += 1;
        if !r.landed() {
            failed += 1;
        }
        done.push(r.clone());
        let key = results::worst_key(&done, asked.as_deref());
        prune(out, &done, key.as_deref(), keep);
        pb.set_message(format!("{failed} not landed"));
        pb.inc(1);
        if lines {
            let left = todo.len() - flown;
            let eta = started.elapsed().as_secs_f64() / flown as f64 * left as f64;
            eprintln!(
                "sitl campaign: [{flown}/{}] {} (ETA {eta:.0} s)",
                todo.len(),
                flight_line(&r, key.as_deref())
            );
        } else if !r.landed() {
            pb.println(flight_line(&r, key.as_deref()));
        }
    };
    pb.finish_and_clear();
    if interrupted {
        set.abort_all();
        while set.join_next().await.is_some() {}
        eprintln!(
            "sitl campaign: interrupted after {flown} of {} flights; run the same command again to fly the rest",
            todo.len()
        );
    }
    eprintln!(
        "sitl campaign: flew {flown} flights in {:.1} s ({:.1} flights per minute), {failed} did not land",
        started.elapsed().as_secs_f64(),
        flown as f64 / started.elapsed().as_secs_f64().max(1e-9) * 60.0
    );
    Ok(interrupted)
}

/// Consolidates `DIR`'s records into `results.jsonl` and writes `summary.json`, `results.csv`,
/// the report and the worst flights' reviews. The aggregate.
pub fn finish(c: &CampaignFile, out: &Path) -> Result<Value> {
    let records = all_records(out)?;
    // results.jsonl keeps every record it had (also of flights the spec no longer has), one per
    // id, the campaign's flights first in the spec's order.
    let mine = results::of_campaign(&c.flights, records.clone());
    let ids: std::collections::BTreeSet<&str> = mine.iter().map(|r| r.id.as_str()).collect();
    let mut others: BTreeMap<String, FlightResult> = BTreeMap::new();
    for r in records.into_iter().filter(|r| !ids.contains(r.id.as_str())) {
        others.insert(r.id.clone(), r);
    }
    let tmp = out.join("results.jsonl.tmp");
    let _ = std::fs::remove_file(&tmp);
    for r in mine.iter().chain(others.values()) {
        results::append_jsonl(&tmp, r)?;
    }
    if tmp.exists() {
        std::fs::rename(&tmp, out.join("results.jsonl"))?;
    }
    let _ = std::fs::remove_dir_all(out.join("parts"));
    let key = results::worst_key(&mine, c.spec.worst_by.as_deref());
    let keep = c.keep();
    prune(out, &mine, key.as_deref(), keep);
    let logs = kept_logs(out, &mine);
    let summary = results::aggregate(&c.name, &c.flights, &mine, key.as_deref(), &logs, keep);
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    results::write_csv(&out.join("results.csv"), &mine)?;
    // The worst flights' own reviews and tracks.
    let mut reviews = BTreeMap::new();
    let mut tracks = vec![];
    for w in summary["worst"].as_array().into_iter().flatten() {
        let (Some(id), Some(log)) = (w["id"].as_str(), w["log"].as_str()) else {
            continue;
        };
        let dir = flight_dir(out, id);
        let html = dir.join("review.html");
        let review = || -> Result<()> {
            let l = autopilot::log::review::load(Path::new(log))?;
            let rep = autopilot::log::ReviewReport::from_log(&l);
            let plots = autopilot::log::write_plots(&l, &dir.join("plots"))?;
            autopilot::log::write_html(&rep, &plots, &html)?;
            Ok(())
        };
        if !html.exists() {
            if let Err(e) = review() {
                eprintln!("sitl campaign: no review of flight {id}: {e:#}");
                continue;
            }
        }
        reviews.insert(id.to_string(), html);
        if tracks.len() < 6 {
            let label = format!(
                "#{} {}",
                w["index"].as_u64().map_or(0, |i| i + 1),
                w["outcome"].as_str().unwrap_or_default()
            );
            match report::track_of(Path::new(log), &label) {
                Ok(t) => tracks.push(t),
                Err(e) => eprintln!("sitl campaign: no track of flight {id}: {e:#}"),
            }
        }
    }
    let page = report::write(out, &summary, &mine, &tracks, &reviews)?;
    print_summary(&summary, out, &page);
    Ok(summary)
}

fn print_summary(s: &Value, out: &Path, page: &Path) {
    let pct = |v: &Value| {
        v.as_f64()
            .map_or("-".into(), |r| format!("{:.1} %", r * 100.0))
    };
    eprintln!();
    eprintln!(
        "  campaign           {}: {} flights, {} flown, {} pending",
        s["campaign"].as_str().unwrap_or_default(),
        s["flights"],
        s["finished"],
        s["pending"]
    );
    let outcomes = s["outcomes"]
        .as_object()
        .map(|o| {
            o.iter()
                .map(|(k, v)| format!("{v} {k}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .unwrap_or_default();
    eprintln!(
        "  outcomes           {outcomes} (success rate {})",
        pct(&s["success_rate"])
    );
    for k in [
        "max_cross_track_m",
        "goal_error_m",
        "time_to_goal_s",
        "mission_time_s",
        "est_rms_horizontal_m",
        "max_tracking_error_m",
        "real_time_factor",
    ] {
        let m = &s["metrics"][k];
        if m.is_object() {
            eprintln!(
                "  {k:<20} p50 {:.3}, p95 {:.3}, max {:.3}",
                m["p50"].as_f64().unwrap_or(f64::NAN),
                m["p95"].as_f64().unwrap_or(f64::NAN),
                m["max"].as_f64().unwrap_or(f64::NAN)
            );
        }
    }
    if let Some(w) = s["worst"].as_array().and_then(|w| w.first()) {
        eprintln!(
            "  worst              flight {} ({}): {}",
            w["index"].as_u64().map_or(0, |i| i + 1),
            w["label"].as_str().unwrap_or_default(),
            w["outcome"].as_str().unwrap_or_default()
        );
    }
    eprintln!(
        "  results            {}",
        out.join("results.jsonl").display()
    );
    eprintln!(
        "  summary            {}",
        out.join("summary.json").display()
    );
    eprintln!("  report             {}", page.display());
    eprintln!();
}

/// The exit code for a finished campaign.
pub fn exit_code(summary: &Value, min_success_rate: f64) -> i32 {
    let rate = summary["success_rate"].as_f64().unwrap_or(0.0);
    if summary["pending"].as_u64().unwrap_or(0) > 0 {
        4
    } else if rate + 1e-12 < min_success_rate {
        eprintln!(
            "sitl campaign: success rate {:.1} % is below --min-success-rate {:.1} %",
            rate * 100.0,
            min_success_rate * 100.0
        );
        EXIT_FLIGHTS_FAILED
    } else {
        0
    }
}

/// Runs a campaign on this machine: prepare, fly, finish.
pub async fn run_local(spec: Spec, opts: &RunOptions) -> Result<i32> {
    let c = prepare(spec, &opts.out)?;
    let interrupted = fly_all(&c, opts).await?;
    let summary = finish(&c, &opts.out)?;
    if interrupted {
        return Ok(4);
    }
    Ok(exit_code(&summary, opts.min_success_rate))
}

/// Flies chunk `k` of `n` of the campaign in `dir` (a Slurm array task).
pub async fn run_chunk(dir: &Path, k: usize, n: usize, jobs: usize, sitl: PathBuf) -> Result<i32> {
    if n == 0 || k >= n {
        bail!("chunk {k} of {n}: expected 0 <= K < N");
    }
    let c = CampaignFile::load(dir)?;
    let opts = RunOptions {
        out: dir.to_path_buf(),
        jobs,
        sitl,
        min_success_rate: 0.0,
        chunk: Some((k, n)),
    };
    let interrupted = fly_all(&c, &opts).await?;
    Ok(if interrupted { 4 } else { 0 })
}

/// `sitl campaign merge DIR`: the aggregate of what `DIR` holds.
pub fn merge(dir: &Path, min_success_rate: f64) -> Result<i32> {
    let c = CampaignFile::load(dir)?;
    let summary = finish(&c, dir)?;
    Ok(exit_code(&summary, min_success_rate))
}

/// How to submit to Slurm.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// Array tasks (chunks of flights).
    pub tasks: usize,
    /// Extra `sbatch` arguments for every job (partition, time, account).
    pub sbatch_args: Vec<String>,
    /// Wait for the merge job to end (`sbatch --wait`).
    pub wait: bool,
}

fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=,@+".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Writes the array and merge scripts under `DIR/slurm/` and submits them; the job ids.
pub fn submit_slurm(spec: Spec, opts: &RunOptions, slurm: &SlurmOptions) -> Result<i32> {
    let out = std::path::absolute(&opts.out)?;
    let c = prepare(spec, &out)?;
    let tasks = slurm.tasks.clamp(1, c.flights.len().max(1));
    let dir = out.join("slurm");
    std::fs::create_dir_all(&dir)?;
    let sitl = std::path::absolute(&opts.sitl)?.display().to_string();
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let array = format!(
        "#!/bin/bash\n# Written by `sitl campaign --slurm`: task K flies the flights with index % {tasks} == K.\n\
         #SBATCH --job-name=sitl-{name}\n#SBATCH --array=0-{last}\n#SBATCH --cpus-per-task={jobs}\n\
         #SBATCH --output={log}/task-%a.log\nset -eu\n\
         exec {sitl} campaign chunk {out} \"$SLURM_ARRAY_TASK_ID\" {tasks} --jobs {jobs}\n",
        name = shell_quote(&c.name),
        last = tasks - 1,
        jobs = opts.jobs.max(1),
        log = q(&dir),
        sitl = shell_quote(&sitl),
        out = q(&out),
    );
    let merge = format!(
        "#!/bin/bash\n# Written by `sitl campaign --slurm`: merges the array's results once every task succeeded.\n\
         #SBATCH --job-name=sitl-{name}-merge\n#SBATCH --output={log}/merge.log\nset -eu\n\
         exec {sitl} campaign merge {out} --min-success-rate {rate}\n",
        name = shell_quote(&c.name),
        log = q(&dir),
        sitl = shell_quote(&sitl),
        out = q(&out),
        rate = opts.min_success_rate,
    );
    let array_path = dir.join("array.sbatch");
    let merge_path = dir.join("merge.sbatch");
    std::fs::write(&array_path, array)?;
    std::fs::write(&merge_path, merge)?;
    let sbatch = |args: &[String]| -> Result<String> {
        let o = std::process::Command::new("sbatch")
            .args(&slurm.sbatch_args)
            .args(args)
            .output()
            .context(
                "running sbatch (is Slurm installed and is its controller up? `sinfo` tells)",
            )?;
        if !o.status.success() {
            bail!(
                "sbatch {}: {}",
                args.join(" "),
                String::from_utf8_lossy(&o.stderr).trim()
            );
        }
        let id = String::from_utf8_lossy(&o.stdout).trim().to_string();
        Ok(id.split(';').next().unwrap_or_default().to_string())
    };
    let array_id = sbatch(&["--parsable".into(), array_path.display().to_string()])?;
    eprintln!(
        "sitl campaign: {} flights as Slurm array job {array_id} ({tasks} tasks, {} flights in parallel in each); scripts in {}",
        c.flights.len(),
        opts.jobs.max(1),
        dir.display()
    );
    let mut margs = vec![
        "--parsable".to_string(),
        format!("--dependency=afterok:{array_id}"),
    ];
    if slurm.wait {
        margs.push("--wait".into());
    }
    margs.push(merge_path.display().to_string());
    let merge_id = sbatch(&margs);
    let merge_id = match merge_id {
        Ok(id) => id,
        Err(e) if slurm.wait => {
            eprintln!(
                "sitl campaign: the merge job failed: {e:#}; see {}",
                dir.join("merge.log").display()
            );
            return Ok(1);
        }
        Err(e) => return Err(e),
    };
    if slurm.wait {
        eprintln!(
            "sitl campaign: merge job {merge_id} done: {}",
            out.join("summary.json").display()
        );
        let s: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json"))?)?;
        return Ok(exit_code(&s, opts.min_success_rate));
    }
    eprintln!(
        "sitl campaign: merge job {merge_id} runs after it (afterok); watch with `squeue`, results in {} (or `sitl campaign merge {}` by hand)",
        out.join("summary.json").display(),
        out.display()
    );
    Ok(0)
}
