//! One self-contained HTML page for a reviewed flight: the report's tables and the plots
//! embedded as base64 `data:` URIs (no files beside it, no scripts, no network).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine as _;

use super::review::{AxisErrors, ReportError, ReviewReport};

/// A key/value row of a two-column table.
fn kv_row(h: &mut String, k: &str, v: &str) {
    let _ = writeln!(
        h,
        "<tr><th class=\"l\">{}</th><td class=\"l\">{}</td></tr>",
        esc(k),
        esc(v)
    );
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn opt(t: Option<f64>, unit: &str) -> String {
    t.map_or_else(|| "-".into(), |t| format!("{t:.2} {unit}"))
}

fn axis_rows(h: &mut String, name: &str, unit: &str, e: &Option<AxisErrors>) {
    let Some(e) = e else { return };
    let _ = write!(h, "<tr><th>{}</th>", esc(name));
    for s in [&e.north, &e.east, &e.down, &e.horizontal] {
        let _ = write!(h, "<td>{:.3}</td><td>{:.3}</td>", s.rms, s.max_abs);
    }
    let _ = writeln!(h, "<td>{unit}</td><td>{}</td></tr>", e.north.samples);
}

/// The top and side views of a world flight ([`super::plots`]'s `world_*.png`).
fn is_world_view(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with("world_"))
}

/// Embeds the PNG `p` as a figure.
fn figure(h: &mut String, p: &Path) -> Result<(), ReportError> {
    let data = std::fs::read(p).map_err(|source| ReportError::Write {
        path: p.to_path_buf(),
        source,
    })?;
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let _ = writeln!(
        h,
        "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>",
        esc(&name),
        BASE64.encode(&data)
    );
    Ok(())
}

/// Writes `file`: the report's tables with `plots` (PNG files) embedded (a world flight's top
/// and side views in its World section, the others under Plots).
pub fn write_html(
    report: &ReviewReport,
    plots: &[PathBuf],
    file: &Path,
) -> Result<(), ReportError> {
    let mut h = String::new();
    let title = format!("Flight review: {}", report.file);
    let _ = writeln!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;max-width:1500px;color:#222}}\
         table{{border-collapse:collapse;margin:0.5em 0 1.5em}}\
         td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}\
         th{{background:#f3f3f3}} td.l,th.l{{text-align:left}}\
         .warn{{color:#b00;font-weight:bold}} img{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}}\
         </style></head><body>",
        esc(&title)
    );
    let _ = writeln!(h, "<h1>{}</h1>", esc(&title));
    if let Some(why) = &report.cut_off {
        let _ = writeln!(h, "<p class=\"warn\">Cut off: {}</p>", esc(why));
    }
    let _ = writeln!(h, "<h2>Flight</h2><table>");
    let mut kv = |k: &str, v: String| kv_row(&mut h, k, &v);
    for (k, v) in &report.metadata {
        kv(k, v.clone());
    }
    kv(
        "simulated time",
        format!(
            "{:.2} .. {:.2} s ({:.1} s)",
            report.start_s, report.end_s, report.duration_s
        ),
    );
    kv("armed time", format!("{:.1} s", report.armed_time_s));
    kv("distance flown (truth)", opt(report.distance_flown_m, "m"));
    kv("max altitude (truth)", opt(report.max_altitude_m, "m"));
    kv(
        "file size",
        format!("{:.1} kB", report.file_bytes as f64 / 1000.0),
    );
    kv(
        "size per flight minute",
        report
            .bytes_per_flight_minute
            .map_or("-".into(), |b| format!("{:.0} kB", b / 1000.0)),
    );
    let _ = writeln!(h, "</table>");

    if let Some(w) = &report.world {
        let _ = writeln!(h, "<h2>World</h2><table>");
        let mut kv = |k: &str, v: String| kv_row(&mut h, k, &v);
        kv("blocks", w.blocks.to_string());
        kv("routes planned", w.routes_planned.to_string());
        kv(
            "planned length (all routes)",
            format!("{:.2} m", w.planned_length_m),
        );
        kv(
            "closest to a block (true position, vehicle centre)",
            match (w.closest_block_distance_m, w.closest_block_at_s) {
                (Some(d), Some(t)) => format!("{d:.3} m at {t:.1} s"),
                _ => "-".into(),
            },
        );
        let _ = writeln!(h, "</table>");
        if !w.routes.is_empty() {
            let _ = writeln!(h, "<table><tr><th>planned at</th><th class=\"l\">to</th><th>vertices</th><th>length</th><th>from (N, E, D)</th><th>to (N, E, D)</th></tr>");
            let ned = |p: &[f64; 3]| format!("{:.2}, {:.2}, {:.2} m", p[0], p[1], p[2]);
            for r in &w.routes {
                let _ = writeln!(
                    h,
                    "<tr><td>{:.2} s</td><td class=\"l\">{}</td><td>{}</td><td>{:.2} m</td><td>{}</td><td>{}</td></tr>",
                    r.t_s,
                    r.to_seq.map_or_else(|| "a position".into(), |s| format!("item {s}")),
                    r.vertices,
                    r.length_m,
                    ned(&r.from_ned_m),
                    ned(&r.to_ned_m)
                );
            }
            let _ = writeln!(h, "</table>");
        }
        for p in plots.iter().filter(|p| is_world_view(p)) {
            figure(&mut h, p)?;
        }
    }

    if !report.anomalies.is_empty() {
        let _ = writeln!(h, "<h2>Anomalies</h2><table><tr><th class=\"l\">kind</th><th>time</th><th class=\"l\">detail</th></tr>");
        for a in &report.anomalies {
            let _ = writeln!(
                h,
                "<tr><td class=\"l warn\">{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
                esc(&a.kind),
                opt(a.t_s, "s"),
                esc(&a.detail)
            );
        }
        let _ = writeln!(h, "</table>");
    }

    let _ = writeln!(
        h,
        "<h2>Errors</h2><table><tr><th class=\"l\" rowspan=2>signal</th><th colspan=2>north</th>\
         <th colspan=2>east</th><th colspan=2>down</th><th colspan=2>horizontal</th>\
         <th rowspan=2>unit</th><th rowspan=2>samples</th></tr><tr>{}</tr>",
        "<th>RMS</th><th>max</th>".repeat(4)
    );
    axis_rows(
        &mut h,
        "tracking (truth - setpoint)",
        "m",
        &report.tracking_error,
    );
    axis_rows(
        &mut h,
        "estimator position",
        "m",
        &report.estimator_position_error,
    );
    axis_rows(
        &mut h,
        "estimator velocity",
        "m/s",
        &report.estimator_velocity_error,
    );
    axis_rows(
        &mut h,
        "GPS fix (measured)",
        "m",
        &report.gps_position_error,
    );
    let _ = writeln!(h, "</table>");
    if let Some(e) = &report.estimator_attitude_error_deg {
        let _ = writeln!(
            h,
            "<p>Estimator attitude (angle between estimate and truth): RMS {:.3} deg, max {:.3} deg (at {:.1} s).</p>",
            e.rms, e.max_abs, e.max_at_s
        );
    }
    if let Some(c) = &report.cross_track {
        let _ = writeln!(
            h,
            "<p>Cross-track: max {:.3} m, RMS {:.3} m (at {:.1} s); vertical max {:.3} m, RMS {:.3} m.</p>",
            c.horizontal.max_abs, c.horizontal.rms, c.horizontal.max_at_s, c.vertical.max_abs, c.vertical.rms
        );
        if let Some(p) = &c.path_deviation {
            let _ = writeln!(
                h,
                "<p>True position's distance from the planned path: max {:.3} m, RMS {:.3} m (at {:.1} s).</p>",
                p.max_abs, p.rms, p.max_at_s
            );
        }
    }

    if !report.innovations.is_empty() {
        let _ = writeln!(h, "<h2>Innovations</h2><table><tr><th class=\"l\">sensor</th><th>fusions</th><th>accepted</th><th>rejected</th><th>failed</th><th>test ratio &lt; 1</th><th>max test ratio</th><th>at</th><th>RMS innovation</th></tr>");
        for (s, i) in &report.innovations {
            let rms: Vec<String> = i.rms_innovation.iter().map(|x| format!("{x:.3}")).collect();
            let _ = writeln!(
                h,
                "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{:.2} %</td><td>{:.3}</td><td>{:.1} s</td><td>{}</td></tr>",
                esc(s), i.fusions, i.accepted, i.rejected, i.failed, 100.0 * i.fraction_below_1,
                i.max_test_ratio, i.max_test_ratio_at_s, rms.join(", ")
            );
        }
        let _ = writeln!(h, "</table>");
    }
    if let Some(m) = &report.motors {
        let mean: Vec<String> = m.mean_command.iter().map(|u| format!("{u:.3}")).collect();
        let _ = writeln!(
            h,
            "<p>Motors: mean [{}], max {:.3}, saturated {:.1} % of the armed time (longest {:.2} s).</p>",
            mean.join(", "),
            m.max_command,
            100.0 * m.saturated_fraction,
            m.longest_saturation_s
        );
    }

    if !report.timeline.is_empty() {
        let _ = writeln!(h, "<h2>Mode and arming</h2><table><tr><th>time</th><th class=\"l\">mode</th><th class=\"l\">armed</th><th class=\"l\">status</th></tr>");
        for c in &report.timeline {
            let _ = writeln!(
                h,
                "<tr><td>{:.2} s</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td></tr>",
                c.t_s, esc(&c.mode), if c.armed { "armed" } else { "disarmed" }, esc(&c.flight_status)
            );
        }
        let _ = writeln!(h, "</table>");
    }
    if !report.mission_items.is_empty() {
        let _ = writeln!(h, "<h2>Mission items</h2><table><tr><th>seq</th><th class=\"l\">item</th><th>started</th><th>reached</th><th class=\"l\">note</th></tr>");
        for it in &report.mission_items {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td class=\"l\">{}</td></tr>",
                it.seq,
                esc(&it.item),
                opt(it.started_s, "s"),
                opt(it.reached_s, "s"),
                if it.skipped { "skipped" } else if it.reached_s.is_none() { "not reached" } else { "" }
            );
        }
        let _ = writeln!(h, "</table>");
    }
    for (name, events) in [
        ("Failsafes", &report.failsafes),
        ("Ground-station commands", &report.gcs_commands),
        ("Warnings", &report.warnings),
        ("Parameter changes", &report.parameter_changes),
    ] {
        if events.is_empty() {
            continue;
        }
        let _ = writeln!(h, "<h2>{name}</h2><table>");
        for e in events {
            let _ = writeln!(
                h,
                "<tr><td>{:.2} s</td><td class=\"l\">{}</td></tr>",
                e.t_s,
                esc(&e.text)
            );
        }
        let _ = writeln!(h, "</table>");
    }

    let _ = writeln!(h, "<h2>Plots</h2>");
    // The world views are in the World section (when the report has one).
    for p in plots
        .iter()
        .filter(|p| report.world.is_none() || !is_world_view(p))
    {
        figure(&mut h, p)?;
    }

    let _ = writeln!(h, "<h2>Topics</h2><table><tr><th class=\"l\">topic</th><th class=\"l\">schema</th><th>messages</th><th>rate</th><th>longest gap</th></tr>");
    for (name, t) in &report.topics {
        let _ = writeln!(
            h,
            "<tr><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{:.3} s</td></tr>",
            esc(name),
            esc(&t.schema),
            t.messages,
            t.rate_hz().map_or("-".into(), |r| format!("{r:.1} Hz")),
            t.max_gap_s
        );
    }
    let _ = writeln!(h, "</table></body></html>");
    std::fs::write(file, h).map_err(|source| ReportError::Write {
        path: file.to_path_buf(),
        source,
    })
}
