//! The campaign's HTML report (`report.html`): outcomes, each metric's distribution as a
//! histogram and a CDF, the breakdown per varying input, and the worst flights with their true
//! tracks (top view, from their kept flight logs) and links to their own reviews. One
//! self-contained page: the PNGs (also written beside it, under `report/`) embedded as `data:`
//! URIs.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context, Result};
use autopilot::plotting;
use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine as _;
use plotters::prelude::*;
use serde_json::Value;

use super::results::{FlightResult, Stats, METRICS};

const W: u32 = 1100;
const H: u32 = 380;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Histogram (left) and empirical CDF (right) of `values`.
fn distribution_png(path: &Path, key: &str, values: &[f64]) -> Result<()> {
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (left, right) = root.split_horizontally(W / 2);
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let (lo, hi) = (v[0], v[v.len() - 1]);
    let span = if hi > lo {
        hi - lo
    } else {
        lo.abs().max(1.0) * 0.1
    };
    let (x0, x1) = (lo - 0.05 * span, hi + 0.05 * span);
    let bins = ((v.len() as f64).sqrt().ceil() as usize).clamp(5, 40);
    let width = (x1 - x0) / bins as f64;
    let mut counts = vec![0usize; bins];
    for x in &v {
        counts[(((x - x0) / width) as usize).min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64 * 1.1;
    let mut c = plotting::panel_chart(
        &left,
        &format!("{key}: histogram"),
        (key, "flights"),
        (x0, x1),
        (0.0, top),
    )
    .map_err(|e| anyhow!(e))?;
    c.draw_series(counts.iter().enumerate().map(|(i, &n)| {
        let a = x0 + i as f64 * width;
        Rectangle::new(
            [(a, 0.0), (a + width, n as f64)],
            plotting::MEASURED.mix(0.6).filled(),
        )
    }))
    .map_err(|e| anyhow!("{e}"))?;
    let mut c = plotting::panel_chart(
        &right,
        &format!("{key}: CDF"),
        (key, "fraction of flights"),
        (x0, x1),
        (0.0, 1.02),
    )
    .map_err(|e| anyhow!(e))?;
    let n = v.len() as f64;
    let mut steps = vec![(x0, 0.0)];
    for (i, x) in v.iter().enumerate() {
        steps.push((*x, i as f64 / n));
        steps.push((*x, (i + 1) as f64 / n));
    }
    steps.push((x1, 1.0));
    c.draw_series(LineSeries::new(steps, plotting::ESTIMATE.stroke_width(2)))
        .map_err(|e| anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// One flight's true track, east and north from the local origin, m.
#[derive(Debug, Clone)]
pub struct Track {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Reads the true track of a flight log.
pub fn track_of(log: &Path, label: &str) -> Result<Track> {
    let l = autopilot::log::review::load(log)?;
    Ok(Track {
        label: label.to_string(),
        points: l
            .truth
            .iter()
            .map(|(_, s)| (s.pos_ned_m.y, s.pos_ned_m.x))
            .collect(),
    })
}

const TRACK_COLOURS: [RGBColor; 8] = plotting::SERIES;

/// The worst flights' true tracks over each other, top view.
fn tracks_png(path: &Path, tracks: &[Track]) -> Result<()> {
    let (w, h) = (W, 700);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let ((mut xr, mut yr), _) = (
        plotting::extent(tracks.iter().map(|t| t.points.as_slice())),
        (),
    );
    if !(xr.0.is_finite() && yr.0.is_finite()) {
        xr = (-1.0, 1.0);
        yr = (-1.0, 1.0);
    }
    let pad = |r: (f64, f64)| {
        let s = (r.1 - r.0).max(1.0) * 0.08;
        (r.0 - s, r.1 + s)
    };
    let (mut xr, mut yr) = (pad(xr), pad(yr));
    plotting::equal_aspect(&mut xr, &mut yr, f64::from(w) - 100.0, f64::from(h) - 110.0);
    let mut c = plotting::panel_chart(
        &root,
        "The worst flights' true tracks (top view)",
        ("east, m", "north, m"),
        xr,
        yr,
    )
    .map_err(|e| anyhow!(e))?;
    for (i, t) in tracks.iter().enumerate() {
        let colour = TRACK_COLOURS[i % TRACK_COLOURS.len()];
        c.draw_series(LineSeries::new(
            t.points.iter().copied(),
            colour.stroke_width(2),
        ))
        .map_err(|e| anyhow!("{e}"))?
        .label(t.label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3)));
    }
    if !tracks.is_empty() {
        plotting::draw_legend(&mut c, SeriesLabelPosition::UpperRight).map_err(|e| anyhow!(e))?;
    }
    root.present().map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn embed(h: &mut String, p: &Path, alt: &str) -> Result<()> {
    let data = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
    let _ = writeln!(
        h,
        "<figure><img alt=\"{0}\" src=\"data:image/png;base64,{1}\"><figcaption>{0}</figcaption></figure>",
        esc(alt),
        BASE64.encode(&data)
    );
    Ok(())
}

fn num(v: &Value) -> String {
    match v.as_f64() {
        Some(x) if x.fract() == 0.0 && x.abs() < 1e9 => format!("{x:.0}"),
        Some(x) => format!("{x:.3}"),
        None => "-".into(),
    }
}

/// Writes `dir/report.html` (and its PNGs under `dir/report/`); its path.
pub fn write(
    dir: &Path,
    summary: &Value,
    results: &[FlightResult],
    worst_tracks: &[Track],
    reviews: &BTreeMap<String, PathBuf>,
) -> Result<PathBuf> {
    plotting::fonts().map_err(|e| anyhow!(e))?;
    let img = dir.join("report");
    std::fs::create_dir_all(&img).with_context(|| format!("creating {}", img.display()))?;
    let name = summary["campaign"].as_str().unwrap_or("campaign");
    let mut h = String::new();
    let _ = writeln!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>Campaign {0}</title>\n<style>\
         body{{font-family:sans-serif;margin:2em;max-width:1500px;color:#222}}\
         table{{border-collapse:collapse;margin:0.5em 0 1.5em}}\
         td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}\
         th{{background:#f3f3f3}} td.l,th.l{{text-align:left}} .bad{{color:#b00;font-weight:bold}}\
         img{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}} code{{font-size:90%}}\
         </style></head><body><h1>Campaign {0}</h1>",
        esc(name)
    );
    let _ = writeln!(
        h,
        "<p>{} flights in the spec, {} flown, {} pending. Success rate (landed of flown): <b>{}</b>.</p>",
        summary["flights"], summary["finished"], summary["pending"],
        summary["success_rate"].as_f64().map_or("-".into(), |r| format!("{:.1} %", r * 100.0))
    );
    h.push_str("<h2>Outcomes</h2><table><tr><th class=\"l\">outcome</th><th>flights</th></tr>");
    if let Some(o) = summary["outcomes"].as_object() {
        for (k, v) in o {
            let class = if k == "landed" { "l" } else { "l bad" };
            let _ = write!(
                h,
                "<tr><td class=\"{class}\">{}</td><td>{v}</td></tr>",
                esc(k)
            );
        }
    }
    h.push_str("</table>\n<h2>Distributions</h2>\n<p>Percentiles are nearest-rank over the flights that have the key.</p>\
        <table><tr><th class=\"l\">summary key</th><th>flights</th><th>min</th><th>mean</th><th>p50</th><th>p90</th><th>p95</th><th>p99</th><th>max</th></tr>");
    if let Some(m) = summary["metrics"].as_object() {
        for (k, s) in m {
            let _ = write!(h, "<tr><td class=\"l\">{}</td>", esc(k));
            for f in ["n", "min", "mean", "p50", "p90", "p95", "p99", "max"] {
                let _ = write!(h, "<td>{}</td>", num(&s[f]));
            }
            h.push_str("</tr>");
        }
    }
    h.push_str("</table>\n");
    for key in METRICS {
        let v: Vec<f64> = results.iter().filter_map(|r| r.metric(key)).collect();
        if Stats::of(&v).is_none_or(|s| s.n < 2) {
            continue;
        }
        let p = img.join(format!("{key}.png"));
        distribution_png(&p, key, &v)?;
        embed(&mut h, &p, key)?;
    }
    if let Some(by) = summary["by"].as_object().filter(|b| !b.is_empty()) {
        h.push_str("<h2>By input</h2>");
        let key = summary["worst_by"].as_str().unwrap_or("-");
        for (axis, groups) in by {
            let _ = write!(
                h,
                "<h3>{0}</h3><table><tr><th class=\"l\">{0}</th><th>flights</th><th>landed</th><th>success</th><th>{1} p50</th><th>{1} p95</th><th>{1} max</th></tr>",
                esc(axis),
                esc(key)
            );
            for (v, g) in groups.as_object().into_iter().flatten() {
                let w = &g["worst_by"];
                let _ = write!(
                    h,
                    "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                    esc(v),
                    g["flights"],
                    g["landed"],
                    g["success_rate"].as_f64().map_or("-".into(), |r| format!("{:.1} %", r * 100.0)),
                    num(&w["p50"]),
                    num(&w["p95"]),
                    num(&w["max"])
                );
            }
            h.push_str("</table>");
        }
    }
    let _ = writeln!(
        h,
        "<h2>The worst flights</h2><p>Failed flights first, then by <code>{}</code>. Each line re-flies with its <code>sitl</code> command.</p>\
         <table><tr><th>#</th><th class=\"l\">flight</th><th class=\"l\">outcome</th><th>value</th><th class=\"l\">log, review</th><th class=\"l\">message</th></tr>",
        esc(summary["worst_by"].as_str().unwrap_or("-"))
    );
    for w in summary["worst"].as_array().into_iter().flatten() {
        let id = w["id"].as_str().unwrap_or_default();
        let links = match (w["log"].as_str(), reviews.get(id)) {
            (Some(l), Some(r)) => {
                let rel = r.strip_prefix(dir).unwrap_or(r).display().to_string();
                format!("{}<br><a href=\"{}\">review</a>", esc(l), esc(&rel))
            }
            (Some(l), None) => esc(l),
            _ => "(no log kept)".into(),
        };
        let class = if w["outcome"] == "landed" {
            "l"
        } else {
            "l bad"
        };
        let _ = write!(
            h,
            "<tr><td>{}</td><td class=\"l\">{}<br><code>{}</code></td><td class=\"{class}\">{}</td><td>{}</td><td class=\"l\">{links}</td><td class=\"l\">{}</td></tr>",
            w["index"].as_u64().map_or(0, |i| i + 1),
            esc(w["label"].as_str().unwrap_or_default()),
            esc(w["sitl"].as_str().unwrap_or_default()),
            esc(w["outcome"].as_str().unwrap_or_default()),
            num(&w["value"]),
            esc(w["message"].as_str().unwrap_or_default())
        );
    }
    h.push_str("</table>\n");
    if !worst_tracks.is_empty() {
        let p = img.join("worst_tracks.png");
        tracks_png(&p, worst_tracks)?;
        embed(&mut h, &p, "worst_tracks")?;
    }
    h.push_str("</body></html>\n");
    let file = dir.join("report.html");
    std::fs::write(&file, h).with_context(|| format!("writing {}", file.display()))?;
    Ok(file)
}
