//! PNG plots of a reviewed flight ([`write_plots`]), drawn with `plotters` and an embedded
//! DejaVu Sans font (no system fonts needed; [`crate::plotting`]).
//!
//! | file | what |
//! |---|---|
//! | `track_plan.png` | plan view, east vs north, equal scale: desired path (setpoints, green), true (red dotted), estimated (black), GPS measured (blue dots), mission targets (after seed 1 Figs. 8-9) |
//! | `world_top.png` | top view of a world flight, east vs north, equal scale: the blocks' footprints (grey), every planned route (later over earlier), the reference flown through it (the position setpoint: the spline or blends the follower flies, green), true and estimated path |
//! | `world_side.png` | side view of a world flight: altitude vs distance along the true track; the blocks the track passes over or under (dark grey) and those beside it (light grey, within [`SIDE_CORRIDOR_M`]), the planned routes, the reference flown, true and estimated path |
//! | `estimation_error.png` | estimate - truth per N/E/D axis over time with the filter's ±1 sigma, and the GPS error for comparison (after seed 1 Figs. 10-11) |
//! | `altitude_velocity.png` | altitude and N/E/D velocity: setpoint (the velocity loop's, else the trajectory feed-forward), estimate, truth |
//! | `attitude.png` | roll, pitch, yaw: setpoint, estimate, truth |
//! | `tracking_error.png` | truth - position setpoint per axis, and the cross-track deviation |
//! | `motors.png` | motor commands with saturated intervals shaded |
//! | `innovations.png` | test ratio of each fusion per sensor, gate at 1, rejections in red |
//!
//! A plot whose data the log lacks is not written (the two world views only for a log with
//! blocks or planned routes). Long series are thinned to at most
//! [`MAX_POINTS`] points per line for drawing (statistics use every sample).

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use super::records::{EstimatorStateRecord, TruthStateRecord};
use super::review::{
    est_pos, gps_errors, paired_errors, sp_pos, truth_pos, FlightLog, ReportError,
};
use crate::plotting::{
    draw_legend, equal_aspect, extent, fonts, panel_chart, DESIRED, ESTIMATE, FONT, MEASURED, TRUE,
    X_LABEL_AREA_PX, Y_LABEL_AREA_PX,
};

/// Points drawn per line at most.
pub const MAX_POINTS: usize = 4000;

/// The side view shades the blocks whose footprint comes within this of the true track, m
/// (lighter than those the track passes over or under).
pub const SIDE_CORRIDOR_M: f64 = 0.5;

/// Fill of a block in the world views (opaque, so the block's pixels have exactly it).
pub const BLOCK: RGBColor = RGBColor(128, 128, 140);
/// Fill of a block beside the track in the side view.
pub const BLOCK_BESIDE: RGBColor = RGBColor(205, 205, 215);
/// Planned routes, the latest first (the latest is the 3D scene's orange).
pub const ROUTE_COLORS: [RGBColor; 5] = [
    RGBColor(255, 140, 0),
    RGBColor(148, 103, 189),
    RGBColor(23, 160, 180),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
];
/// Routes given their own legend entry at most (the earlier ones share one).
const ROUTES_LABELLED: usize = 4;

const WIDTH: u32 = 1400;
const ROW_HEIGHT: u32 = 300;

const SIGMA: RGBColor = RGBColor(150, 150, 150);
const MOTOR_COLORS: [RGBColor; 8] = crate::plotting::SERIES;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Style {
    Solid,
    Thin,
    Dashed,
    Dotted,
    Dots,
}

struct Line {
    label: String,
    color: RGBColor,
    style: Style,
    points: Vec<(f64, f64)>,
}

impl Line {
    fn new(label: &str, color: RGBColor, style: Style, points: Vec<(f64, f64)>) -> Self {
        Self {
            label: label.into(),
            color,
            style,
            points: thin(points),
        }
    }
}

fn thin(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let points: Vec<_> = points
        .into_iter()
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    if points.len() <= MAX_POINTS {
        return points;
    }
    let step = points.len().div_ceil(MAX_POINTS);
    points.into_iter().step_by(step).collect()
}

/// A shaded x interval (e.g. motor saturation).
struct Band {
    from: f64,
    to: f64,
}

/// Filled rectangles with one legend entry, drawn under the lines.
struct Rects {
    label: String,
    color: RGBColor,
    /// (x from, x to, y from, y to).
    rects: Vec<(f64, f64, f64, f64)>,
}

struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    lines: Vec<Line>,
    bands: Vec<Band>,
    rects: Vec<Rects>,
    /// Horizontal reference line (e.g. the gate at 1).
    hline: Option<(f64, String)>,
    equal_aspect: bool,
    y_min_span: f64,
    /// Fixed y range instead of the data's.
    y_range: Option<(f64, f64)>,
    /// Room above the data for the legend, a fraction of the y span (the world views, whose
    /// blocks fill every corner).
    legend_room: f64,
}

impl Panel {
    fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            lines: Vec::new(),
            bands: Vec::new(),
            rects: Vec::new(),
            hline: None,
            equal_aspect: false,
            y_min_span: 1e-3,
            y_range: None,
            legend_room: 0.0,
        }
    }

    fn line(mut self, l: Line) -> Self {
        if !l.points.is_empty() {
            self.lines.push(l);
        }
        self
    }

    /// The true (dotted) and the estimated (thin) value over time, as `truth` and `estimate`
    /// read it from the log's records.
    fn truth_and_estimate(
        self,
        log: &FlightLog,
        truth: impl Fn(&TruthStateRecord) -> f64,
        estimate: impl Fn(&EstimatorStateRecord) -> f64,
    ) -> Self {
        self.line(Line::new(
            "truth",
            TRUE,
            Style::Dotted,
            series(&log.truth, truth),
        ))
        .line(Line::new(
            "estimate",
            ESTIMATE,
            Style::Thin,
            series(&log.estimate, estimate),
        ))
    }

    /// The true (dotted) and the estimated (thin) track seen from above: east, north.
    fn true_and_estimated_tracks(self, log: &FlightLog) -> Self {
        let en = |v: Vector3<f64>| (v.y, v.x);
        self.line(Line::new(
            "true",
            TRUE,
            Style::Dotted,
            log.truth.iter().map(|(_, s)| en(truth_pos(s))).collect(),
        ))
        .line(Line::new(
            "estimated",
            ESTIMATE,
            Style::Thin,
            log.estimate.iter().map(|(_, s)| en(est_pos(s))).collect(),
        ))
    }

    fn has_data(&self) -> bool {
        !self.lines.is_empty() || self.rects.iter().any(|r| !r.rects.is_empty())
    }
}

fn padded(lo: f64, hi: f64, min_span: f64) -> (f64, f64) {
    let (lo, hi) = if hi - lo < min_span {
        let mid = 0.5 * (lo + hi);
        (mid - 0.5 * min_span, mid + 0.5 * min_span)
    } else {
        (lo, hi)
    };
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn ranges(p: &Panel, w_px: f64, h_px: f64) -> ((f64, f64), (f64, f64)) {
    let (mut xs, mut ys) = extent(p.lines.iter().map(|l| l.points.as_slice()));
    for &(x0, x1, y0, y1) in p.rects.iter().flat_map(|r| &r.rects) {
        xs = (xs.0.min(x0.min(x1)), xs.1.max(x0.max(x1)));
        ys = (ys.0.min(y0.min(y1)), ys.1.max(y0.max(y1)));
    }
    if let Some((y, _)) = p.hline {
        ys = (ys.0.min(y), ys.1.max(y));
    }
    let mut xr = padded(xs.0, xs.1, 1e-3);
    let mut yr = p
        .y_range
        .unwrap_or_else(|| padded(ys.0, ys.1, p.y_min_span));
    yr.1 += p.legend_room * (yr.1 - yr.0);
    if p.equal_aspect {
        // Same metres per pixel on both axes: widen the tighter one.
        equal_aspect(&mut xr, &mut yr, w_px, h_px);
    }
    (xr, yr)
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let (xr, yr) = ranges(
        p,
        (w.saturating_sub(Y_LABEL_AREA_PX + 30)) as f64,
        (h.saturating_sub(X_LABEL_AREA_PX + 50)) as f64,
    );
    let mut chart = panel_chart(area, &p.title, (&p.x_label, &p.y_label), xr, yr)?;
    for b in &p.bands {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(b.from, yr.0), (b.to.max(b.from + 1e-3), yr.1)],
                TRUE.mix(0.12).filled(),
            )))
            .map_err(|e| e.to_string())?;
    }
    for r in p.rects.iter().filter(|r| !r.rects.is_empty()) {
        let c = r.color;
        let anno = chart
            .draw_series(
                r.rects
                    .iter()
                    .map(move |&(x0, x1, y0, y1)| Rectangle::new([(x0, y0), (x1, y1)], c.filled())),
            )
            .map_err(|e| e.to_string())?;
        if !r.label.is_empty() {
            anno.label(r.label.as_str())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 24, y + 6)], c.filled()));
        }
    }
    if let Some((y, label)) = &p.hline {
        let c = RGBColor(120, 120, 120);
        chart
            .draw_series(DashedLineSeries::new(
                vec![(xr.0, *y), (xr.1, *y)],
                8,
                6,
                c.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
    }
    for l in &p.lines {
        let c = l.color;
        let pts = l.points.clone();
        let legend_style = match l.style {
            Style::Thin => c.stroke_width(1),
            _ => c.stroke_width(2),
        };
        let anno = match l.style {
            Style::Solid => chart.draw_series(LineSeries::new(pts, c.stroke_width(2))),
            Style::Thin => chart.draw_series(LineSeries::new(pts, c.stroke_width(1))),
            Style::Dashed => {
                chart.draw_series(DashedLineSeries::new(pts, 10, 6, c.stroke_width(2)))
            }
            Style::Dotted => chart.draw_series(DashedLineSeries::new(pts, 3, 4, c.stroke_width(3))),
            Style::Dots => {
                chart.draw_series(pts.into_iter().map(move |p| Circle::new(p, 2, c.filled())))
            }
        }
        .map_err(|e| e.to_string())?;
        if l.label.is_empty() {
            continue;
        }
        if l.style == Style::Dots {
            anno.label(l.label.as_str())
                .legend(move |(x, y)| Circle::new((x + 12, y), 4, c.filled()));
        } else {
            anno.label(l.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], legend_style));
        }
    }
    draw_legend(&mut chart, legend_corner(p, xr, yr))
}

/// The corner whose quarter of the plot holds the fewest data points, so the legend hides as
/// little as possible (upper right on a tie).
fn legend_corner(p: &Panel, xr: (f64, f64), yr: (f64, f64)) -> SeriesLabelPosition {
    let (w, h) = (xr.1 - xr.0, yr.1 - yr.0);
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    // Filled rectangles count by a grid of points over them (a block under the legend hides
    // as much as a line).
    let in_rects: Vec<(f64, f64)> = p
        .rects
        .iter()
        .flat_map(|r| &r.rects)
        .flat_map(|&(x0, x1, y0, y1)| {
            (0..=4).flat_map(move |i| {
                (0..=4).map(move |j| {
                    (
                        x0 + (x1 - x0) * f64::from(i) / 4.0,
                        y0 + (y1 - y0) * f64::from(j) / 4.0,
                    )
                })
            })
        })
        .collect();
    let count = |right: bool, upper: bool| {
        p.lines
            .iter()
            .flat_map(|l| l.points.iter())
            .chain(&in_rects)
            .filter(|(x, y)| {
                let fx = (x - xr.0) / w;
                let fy = (y - yr.0) / h;
                (if right { fx > 0.7 } else { fx < 0.3 })
                    && (if upper { fy > 0.6 } else { fy < 0.4 })
            })
            .count()
    };
    corners
        .into_iter()
        .min_by_key(|(_, right, upper)| count(*right, *upper))
        .map_or(SeriesLabelPosition::UpperRight, |(c, _, _)| c)
}

/// Draws `panels` stacked in one PNG at `path`.
fn write_figure(
    path: &Path,
    title: &str,
    panels: &[Panel],
    height: u32,
) -> Result<(), ReportError> {
    let err = |reason: String| ReportError::Plot {
        path: path.to_path_buf(),
        reason,
    };
    fonts().map_err(err)?;
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let body = root
        .titled(title, (FONT, 28).into_font().style(FontStyle::Bold))
        .map_err(|e| err(e.to_string()))?;
    let rows = body.split_evenly((panels.len(), 1));
    for (area, p) in rows.iter().zip(panels) {
        draw_panel(area, p).map_err(err)?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

fn series<T>(s: &[(f64, T)], f: impl Fn(&T) -> f64) -> Vec<(f64, f64)> {
    s.iter().map(|(t, v)| (*t, f(v))).collect()
}

fn title_of(log: &FlightLog, what: &str) -> String {
    let name = log
        .path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let m = &log.metadata;
    let tag: Vec<&str> = ["vehicle", "controller", "estimator", "scenario"]
        .iter()
        .filter_map(|k| m.get(*k).map(String::as_str))
        .filter(|v| !v.is_empty())
        .collect();
    if tag.is_empty() {
        format!("{what} - {name}")
    } else {
        format!("{what} - {name} ({})", tag.join(", "))
    }
}

/// Writes the plots of `log` into `dir` (created if needed); returns the files written.
pub fn write_plots(log: &FlightLog, dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let mut emit = |file: &str, what: &str, panels: Vec<Panel>, row_h: u32| {
        let panels: Vec<Panel> = panels.into_iter().filter(Panel::has_data).collect();
        if panels.is_empty() {
            return Ok(());
        }
        let path = dir.join(file);
        let h = 60 + row_h * panels.len() as u32;
        write_figure(&path, &title_of(log, what), &panels, h)?;
        written.push(path);
        Ok::<(), ReportError>(())
    };

    emit("track_plan.png", "Plan view", vec![plan_view(log)], 1000)?;
    if !log.blocks.is_empty() || !log.routes.is_empty() {
        emit("world_top.png", "Top view", vec![top_view(log)], 1000)?;
        emit("world_side.png", "Side view", vec![side_view(log)], 520)?;
    }
    emit(
        "estimation_error.png",
        "Estimation error (estimate - truth)",
        estimation_error(log),
        ROW_HEIGHT,
    )?;
    emit(
        "altitude_velocity.png",
        "Altitude and velocity",
        altitude_velocity(log),
        ROW_HEIGHT,
    )?;
    emit(
        "attitude.png",
        "Attitude tracking",
        attitude(log),
        ROW_HEIGHT,
    )?;
    emit(
        "tracking_error.png",
        "Tracking and cross-track error",
        tracking(log),
        ROW_HEIGHT,
    )?;
    emit("motors.png", "Motor outputs", vec![motors(log)], 420)?;
    emit(
        "innovations.png",
        "Innovation test ratios",
        innovations(log),
        260,
    )?;
    Ok(written)
}

fn plan_view(log: &FlightLog) -> Panel {
    let en = |v: Vector3<f64>| (v.y, v.x);
    let mut p = Panel::new("Track, plan view", "east (m)", "north (m)");
    p.equal_aspect = true;
    p.y_min_span = 1.0;
    let gps: Vec<(f64, f64)> = log
        .gps
        .iter()
        .filter_map(|(_, g)| g.pos_ned_m.map(|v| en(v.to_vector())))
        .collect();
    let targets: Vec<(f64, f64)> = log
        .mission_events
        .iter()
        .filter_map(|(_, e)| e.target_ned_m.map(|v| en(v.to_vector())))
        .chain(
            log.mission_progress
                .iter()
                .filter_map(|(_, e)| e.target_ned_m.map(|v| en(v.to_vector()))),
        )
        .collect();
    let mut targets_dedup: Vec<(f64, f64)> = Vec::new();
    for t in targets {
        if !targets_dedup
            .iter()
            .any(|u| (u.0 - t.0).abs() < 1e-3 && (u.1 - t.1).abs() < 1e-3)
        {
            targets_dedup.push(t);
        }
    }
    p.line(Line::new("GPS measured", MEASURED, Style::Dots, gps))
        .line(Line::new(
            "desired (position setpoint)",
            DESIRED,
            Style::Solid,
            log.position_setpoints
                .iter()
                .map(|(_, s)| en(sp_pos(s)))
                .collect(),
        ))
        .true_and_estimated_tracks(log)
        .line(Line::new(
            "mission targets",
            RGBColor(255, 140, 0),
            Style::Dots,
            targets_dedup,
        ))
}

/// The planned routes as lines (earlier first, so later ones are drawn over them), each point
/// mapped by `f`; the latest has the first colour of [`ROUTE_COLORS`].
fn route_lines(
    log: &FlightLog,
    f: impl Fn(usize, &[Vector3<f64>]) -> Vec<(f64, f64)>,
) -> Vec<Line> {
    let n = log.routes.len();
    log.routes
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let age = n - 1 - i;
            let label = if age < ROUTES_LABELLED {
                format!(
                    "planned route {} ({:.1} s, {}, {:.2} m)",
                    i + 1,
                    r.t_s,
                    r.to_seq
                        .map_or_else(|| "to a position".into(), |s| format!("to item {s}")),
                    r.length_m()
                )
            } else if age == ROUTES_LABELLED {
                format!("planned routes 1 to {} (earlier)", i + 1)
            } else {
                String::new()
            };
            let color = ROUTE_COLORS[age.min(ROUTE_COLORS.len() - 1)];
            Line::new(&label, color, Style::Solid, f(i, &r.points_ned_m))
        })
        .collect()
}

/// The world from above: blocks, planned routes, true and estimated path (east, north).
fn top_view(log: &FlightLog) -> Panel {
    let en = |v: Vector3<f64>| (v.y, v.x);
    let mut p = Panel::new(
        "Top view: blocks (footprint), planned route(s), flown path",
        "east (m)",
        "north (m)",
    );
    p.equal_aspect = true;
    p.y_min_span = 1.0;
    p.legend_room = 0.15;
    p.rects.push(Rects {
        label: format!("blocks ({})", log.blocks.len()),
        color: BLOCK,
        rects: log
            .blocks
            .iter()
            .map(|b| {
                let (lo, hi) = (b.min_ned_m(), b.max_ned_m());
                (lo.y, hi.y, lo.x, hi.x)
            })
            .collect(),
    });
    for l in route_lines(log, |_, pts| pts.iter().map(|v| en(*v)).collect()) {
        p = p.line(l);
    }
    p.line(Line::new(
        "reference flown (position setpoint: the trajectory through the route)",
        DESIRED,
        Style::Thin,
        log.position_setpoints
            .iter()
            .map(|(_, s)| en(sp_pos(s)))
            .collect(),
    ))
    .true_and_estimated_tracks(log)
}

/// Horizontal distance flown along the true track at each truth sample, m: (time, distance).
fn distance_along_track(log: &FlightLog) -> Vec<(f64, f64)> {
    let mut s = 0.0;
    let mut last: Option<Vector3<f64>> = None;
    log.truth
        .iter()
        .map(|(t, r)| {
            let p = truth_pos(r);
            if let Some(q) = last {
                s += (p - q).xy().norm();
            }
            last = Some(p);
            (*t, s)
        })
        .collect()
}

/// Linear interpolation of `(t, value)` pairs at `t` (clamped to the ends).
fn interpolate(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = series.partition_point(|(ti, _)| *ti <= t);
    match (i.checked_sub(1).map(|k| series[k]), series.get(i)) {
        (Some((t0, a)), Some(&(t1, b))) if t1 > t0 => Some(a + (b - a) * (t - t0) / (t1 - t0)),
        (Some((_, a)), _) => Some(a),
        (None, Some(&(_, b))) => Some(b),
        (None, None) => None,
    }
}

/// The stretches of the true track (distance from, to) over which `inside` holds.
fn stretches(
    log: &FlightLog,
    along: &[(f64, f64)],
    inside: impl Fn(&Vector3<f64>) -> bool,
) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut open: Option<(f64, f64)> = None;
    for ((_, r), (_, s)) in log.truth.iter().zip(along) {
        match (inside(&truth_pos(r)), open.as_mut()) {
            (true, Some(o)) => o.1 = *s,
            (true, None) => open = Some((*s, *s)),
            (false, Some(_)) => out.extend(open.take()),
            (false, None) => {}
        }
    }
    out.extend(open);
    // A stretch of one sample still shows.
    out.into_iter().map(|(a, b)| (a, b.max(a + 0.02))).collect()
}

/// The flight unrolled along its track: altitude vs horizontal distance along the true path.
/// A maze's walls all rise from the floor past the flight's height, so a north-up (or
/// east-up) projection would be one grey wall; along the track, the blocks shown are the ones
/// the vehicle flew over or under (dark) and the walls it flew beside (light), over the
/// stretch where it did.
fn side_view(log: &FlightLog) -> Panel {
    let along = distance_along_track(log);
    let mut p = Panel::new(
        &format!(
            "Side view along the true track: blocks passed over or under (dark) and within \
             {SIDE_CORRIDOR_M} m beside it (light)"
        ),
        "horizontal distance along the true track (m)",
        "altitude above the origin (m)",
    );
    p.y_min_span = 1.0;
    p.legend_room = 0.4;
    let up = |b: &super::review::LoggedBlock| (-b.max_ned_m().z, -b.min_ned_m().z);
    let (mut over_under, mut beside) = (Vec::new(), Vec::new());
    for b in &log.blocks {
        let (lo, hi) = up(b);
        for (a, c) in stretches(log, &along, |q| b.footprint_contains(q, 0.0)) {
            over_under.push((a, c, lo, hi));
        }
        for (a, c) in stretches(log, &along, |q| b.footprint_contains(q, SIDE_CORRIDOR_M)) {
            beside.push((a, c, lo, hi));
        }
    }
    let n_over = log
        .blocks
        .iter()
        .filter(|b| {
            log.truth
                .iter()
                .any(|(_, r)| b.footprint_contains(&truth_pos(r), 0.0))
        })
        .count();
    let n_beside = log
        .blocks
        .iter()
        .filter(|b| {
            log.truth
                .iter()
                .any(|(_, r)| b.footprint_contains(&truth_pos(r), SIDE_CORRIDOR_M))
        })
        .count();
    p.rects.push(Rects {
        label: format!("blocks within {SIDE_CORRIDOR_M} m of the track ({n_beside})"),
        color: BLOCK_BESIDE,
        rects: beside,
    });
    p.rects.push(Rects {
        label: format!("blocks passed over or under ({n_over})"),
        color: BLOCK,
        rects: over_under,
    });
    // A route starts where the vehicle was when it was planned and runs along its own length.
    let routes = route_lines(log, |i, pts| {
        let mut s = interpolate(&along, log.routes[i].t_s).unwrap_or(0.0);
        let mut out = Vec::with_capacity(pts.len());
        for (k, q) in pts.iter().enumerate() {
            if k > 0 {
                s += (q - pts[k - 1]).xy().norm();
            }
            out.push((s, -q.z));
        }
        out
    });
    for l in routes {
        p = p.line(l);
    }
    p.line(Line::new(
        "reference flown (position setpoint, at the true track's distance at its time)",
        DESIRED,
        Style::Thin,
        log.position_setpoints
            .iter()
            .filter_map(|(t, sp)| interpolate(&along, *t).map(|s| (s, -sp_pos(sp).z)))
            .collect(),
    ))
    .line(Line::new(
        "true",
        TRUE,
        Style::Dotted,
        log.truth
            .iter()
            .zip(&along)
            .map(|((_, r), (_, s))| (*s, -r.pos_ned_m.z))
            .collect(),
    ))
    .line(Line::new(
        "estimated (at the true track's distance at its time)",
        ESTIMATE,
        Style::Thin,
        log.estimate
            .iter()
            .filter_map(|(t, e)| interpolate(&along, *t).map(|s| (s, -e.pos_ned_m.z)))
            .collect(),
    ))
}

fn estimation_error(log: &FlightLog) -> Vec<Panel> {
    let est = log.valid_estimates();
    let err = paired_errors(&est, est_pos, &log.truth, truth_pos);
    let gps = gps_errors(log);
    let axes = ["north", "east", "down"];
    (0..3)
        .map(|k| {
            let pick = |v: &Vector3<f64>| v[k];
            let sigma: Vec<(f64, f64)> = est
                .iter()
                .filter_map(|(t, e)| e.sigma.map(|s| (*t, pick(&s.pos_ned_m.to_vector()))))
                .collect();
            Panel::new(
                &format!("{} position error", axes[k]),
                "time (s)",
                &format!("{} error (m)", axes[k]),
            )
            .line(Line::new(
                "GPS measurement - truth",
                MEASURED,
                Style::Thin,
                gps.iter().map(|(t, e)| (*t, pick(e))).collect(),
            ))
            .line(Line::new(
                "\u{b1}1 sigma (filter)",
                SIGMA,
                Style::Dashed,
                sigma.clone(),
            ))
            .line(Line::new(
                "",
                SIGMA,
                Style::Dashed,
                sigma.iter().map(|(t, s)| (*t, -s)).collect(),
            ))
            .line(Line::new(
                "estimate - truth",
                ESTIMATE,
                Style::Solid,
                err.iter().map(|(t, e)| (*t, pick(e))).collect(),
            ))
        })
        .collect()
}

fn altitude_velocity(log: &FlightLog) -> Vec<Panel> {
    let mut panels = vec![
        Panel::new("Altitude above home", "time (s)", "altitude (m)")
            .line(Line::new(
                "setpoint (not while descending at a set speed)",
                DESIRED,
                Style::Solid,
                log.position_setpoints
                    .iter()
                    .filter(|(_, s)| s.climb_override_mps.is_none())
                    .map(|(t, s)| (*t, -s.pos_ned_m.z))
                    .collect(),
            ))
            .truth_and_estimate(log, |s| -s.pos_ned_m.z, |s| -s.pos_ned_m.z),
    ];
    let axes = ["north", "east", "down"];
    for (k, axis) in axes.iter().enumerate() {
        let pick = move |v: &super::records::Vec3| [v.x, v.y, v.z][k];
        panels.push(
            Panel::new(
                &format!("{axis} velocity"),
                "time (s)",
                &format!("{axis} velocity (m/s)"),
            )
            .line(if log.velocity_setpoints.is_empty() {
                Line::new(
                    "setpoint feed-forward",
                    DESIRED,
                    Style::Solid,
                    series(&log.position_setpoints, |s| pick(&s.vel_ff_ned_mps)),
                )
            } else {
                Line::new(
                    "velocity setpoint",
                    DESIRED,
                    Style::Solid,
                    series(&log.velocity_setpoints, |s| pick(&s.vel_ned_mps)),
                )
            })
            .truth_and_estimate(
                log,
                |s| pick(&s.vel_ned_mps),
                |s| pick(&s.vel_ned_mps),
            ),
        );
    }
    panels
}

fn attitude(log: &FlightLog) -> Vec<Panel> {
    use super::records::EulerDeg;
    let names = ["roll", "pitch", "yaw"];
    (0..3)
        .map(|k| {
            let pick = move |e: &EulerDeg| [e.roll_deg, e.pitch_deg, e.yaw_deg][k];
            Panel::new(names[k], "time (s)", &format!("{} (deg)", names[k]))
                .line(Line::new(
                    "setpoint",
                    DESIRED,
                    Style::Solid,
                    series(&log.attitude_setpoints, |s| pick(&s.euler_deg)),
                ))
                .truth_and_estimate(log, |s| pick(&s.euler_deg), |s| pick(&s.euler_deg))
        })
        .collect()
}

fn tracking(log: &FlightLog) -> Vec<Panel> {
    let err = paired_errors(&log.truth, truth_pos, &log.position_setpoints, sp_pos);
    // No vertical error while the vertical axis tracks a speed (a landing).
    let speed_down: Vec<(f64, f64)> = log
        .position_setpoints
        .windows(2)
        .filter(|w| w[0].1.climb_override_mps.is_some())
        .map(|w| (w[0].0, w[1].0))
        .collect();
    let axis = |k: usize| {
        err.iter()
            .filter(|(t, _)| k < 2 || !speed_down.iter().any(|(a, b)| t >= a && t <= b))
            .map(|(t, e)| (*t, e[k]))
            .collect::<Vec<_>>()
    };
    let mut p = Panel::new(
        "Position tracking error (shaded: not scored - a step's settling, the landing)",
        "time (s)",
        "truth - setpoint (m)",
    )
    .line(Line::new("north", MOTOR_COLORS[0], Style::Thin, axis(0)))
    .line(Line::new("east", MOTOR_COLORS[1], Style::Thin, axis(1)))
    .line(Line::new("down", MOTOR_COLORS[2], Style::Thin, axis(2)));
    let mut from: Option<f64> = None;
    for (t, s) in &log.position_setpoints {
        match (s.is_scored(), from) {
            (false, None) => from = Some(*t),
            (true, Some(f)) => {
                p.bands.push(Band { from: f, to: *t });
                from = None;
            }
            _ => {}
        }
    }
    if let (Some(f), Some((t, _))) = (from, log.position_setpoints.last()) {
        p.bands.push(Band { from: f, to: *t });
    }
    if p.bands.is_empty() {
        p.title = "Position tracking error".into();
    }
    vec![
        p,
        Panel::new(
            "Deviation from the mission leg",
            "time (s)",
            "deviation (m)",
        )
        .line(Line::new(
            "cross-track (+ right)",
            MEASURED,
            Style::Solid,
            series(&log.cross_track, |c| c.cross_track_m),
        ))
        .line(Line::new(
            "vertical (+ below)",
            TRUE,
            Style::Thin,
            series(&log.cross_track, |c| c.vertical_m),
        )),
    ]
}

fn motors(log: &FlightLog) -> Panel {
    let n = log
        .motors
        .iter()
        .map(|(_, m)| m.motors.len())
        .max()
        .unwrap_or(0);
    let mut p = Panel::new("Motor commands", "time (s)", "command (normalised, 0 to 1)");
    p.y_range = Some((0.0, 1.05));
    let mut run: Option<f64> = None;
    let mut last_t = 0.0;
    for (t, m) in &log.motors {
        match (m.saturated, run) {
            (true, None) => run = Some(*t),
            (false, Some(s)) => {
                p.bands.push(Band { from: s, to: *t });
                run = None;
            }
            _ => {}
        }
        last_t = *t;
    }
    if let Some(s) = run {
        p.bands.push(Band {
            from: s,
            to: last_t,
        });
    }
    for k in 0..n {
        p = p.line(Line::new(
            &format!("motor {}", k + 1),
            MOTOR_COLORS[k % MOTOR_COLORS.len()],
            Style::Thin,
            series(&log.motors, |m| {
                m.motors.get(k).copied().unwrap_or(f64::NAN)
            }),
        ));
    }
    if !p.bands.is_empty() && p.has_data() {
        p.title = format!(
            "Motor commands (shaded: mixer saturated; {} saturated intervals)",
            p.bands.len()
        );
    }
    p
}

fn innovations(log: &FlightLog) -> Vec<Panel> {
    log.innovations
        .iter()
        .filter(|(_, s)| s.iter().any(|(_, r)| r.test_ratio.is_some()))
        .map(|(sensor, s)| {
            let mut p = Panel::new(&format!("{sensor} fusions"), "time (s)", "test ratio (-)")
                .line(Line::new(
                    "accepted",
                    ESTIMATE,
                    Style::Dots,
                    s.iter()
                        .filter(|(_, r)| r.accepted)
                        .filter_map(|(t, r)| r.test_ratio.map(|x| (*t, x)))
                        .collect(),
                ))
                .line(Line::new(
                    "rejected",
                    TRUE,
                    Style::Dots,
                    s.iter()
                        .filter(|(_, r)| !r.accepted)
                        .filter_map(|(t, r)| r.test_ratio.map(|x| (*t, x)))
                        .collect(),
                ));
            p.hline = Some((1.0, "gate (test ratio 1)".into()));
            p
        })
        .collect()
}
