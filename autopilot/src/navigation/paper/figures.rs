//! PNG figures of the replay, in the style of the flight review's plots (plotters, and from
//! [`crate::plotting`] the embedded DejaVu Sans font and the colours for desired / true /
//! measured / estimated).

use std::path::Path;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::PaperError;

use crate::plotting::{draw_legend, equal_aspect, extent, fonts, panel_chart, FONT};
pub use crate::plotting::{DESIRED, ESTIMATE, MEASURED, TRUE};
pub const OTHER: RGBColor = RGBColor(255, 127, 14);
pub const WAYPOINT: RGBColor = RGBColor(255, 140, 0);

/// Points drawn per line at most.
const MAX_POINTS: usize = 5000;

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    Solid,
    Thin,
    Dashed,
    Dotted,
    Dots,
    /// Large markers (waypoints).
    Markers,
}

#[derive(Debug, Clone)]
pub struct Line {
    pub label: String,
    pub color: RGBColor,
    pub style: Style,
    pub points: Vec<(f64, f64)>,
}

impl Line {
    pub fn new(label: &str, color: RGBColor, style: Style, points: Vec<(f64, f64)>) -> Self {
        let step = points.len().div_ceil(MAX_POINTS).max(1);
        Self {
            label: label.into(),
            color,
            style,
            points: points
                .into_iter()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .step_by(step)
                .collect(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    pub equal_aspect: bool,
    /// Fixed x and y ranges instead of the data's (a zoom).
    pub window: Option<((f64, f64), (f64, f64))>,
}

impl Panel {
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            lines: Vec::new(),
            equal_aspect: false,
            window: None,
        }
    }

    pub fn line(mut self, l: Line) -> Self {
        if !l.points.is_empty() {
            self.lines.push(l);
        }
        self
    }
}

fn ranges(p: &Panel, w_px: f64, h_px: f64) -> ((f64, f64), (f64, f64)) {
    let (mut xr, mut yr) = match p.window {
        Some(w) => w,
        None => {
            let (xs, ys) = extent(p.lines.iter().map(|l| l.points.as_slice()));
            let pad = |(lo, hi): (f64, f64)| {
                let span = (hi - lo).max(1e-3);
                (lo - 0.05 * span, hi + 0.05 * span)
            };
            (pad(xs), pad(ys))
        }
    };
    if p.equal_aspect {
        equal_aspect(&mut xr, &mut yr, w_px, h_px);
    }
    (xr, yr)
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let (xr, yr) = ranges(
        p,
        f64::from(w.saturating_sub(120)),
        f64::from(h.saturating_sub(110)),
    );
    let mut chart = panel_chart(area, &p.title, (&p.x_label, &p.y_label), xr, yr)?;
    let inside = |&(x, y): &(f64, f64)| x >= xr.0 && x <= xr.1 && y >= yr.0 && y <= yr.1;
    for l in &p.lines {
        let c = l.color;
        // In a zoom, lines are cut where they leave the window (plotters would draw them along
        // the border) and markers outside it dropped.
        let runs: Vec<Vec<(f64, f64)>> = if p.window.is_some() {
            let mut runs = vec![Vec::new()];
            for q in &l.points {
                if inside(q) {
                    runs.last_mut().unwrap().push(*q);
                } else if !runs.last().unwrap().is_empty() {
                    runs.push(Vec::new());
                }
            }
            runs
        } else {
            vec![l.points.clone()]
        };
        for (k, pts) in runs.into_iter().enumerate() {
            if k > 0 && pts.is_empty() {
                continue;
            }
            let anno =
                match l.style {
                    Style::Solid => chart.draw_series(LineSeries::new(pts, c.stroke_width(2))),
                    Style::Thin => chart.draw_series(LineSeries::new(pts, c.stroke_width(1))),
                    Style::Dashed => {
                        chart.draw_series(DashedLineSeries::new(pts, 10, 6, c.stroke_width(2)))
                    }
                    Style::Dotted => {
                        chart.draw_series(DashedLineSeries::new(pts, 3, 4, c.stroke_width(3)))
                    }
                    Style::Dots => chart
                        .draw_series(pts.into_iter().map(move |q| Circle::new(q, 1, c.filled()))),
                    Style::Markers => chart
                        .draw_series(pts.into_iter().map(move |q| Circle::new(q, 7, c.filled()))),
                }
                .map_err(|e| e.to_string())?;
            if l.label.is_empty() || k > 0 {
                continue;
            }
            let width = if l.style == Style::Thin { 1 } else { 2 };
            match l.style {
                Style::Dots | Style::Markers => {
                    anno.label(l.label.as_str())
                        .legend(move |(x, y)| Circle::new((x + 12, y), 4, c.filled()));
                }
                _ => {
                    anno.label(l.label.as_str()).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(width))
                    });
                }
            }
        }
    }
    draw_legend(&mut chart, SeriesLabelPosition::UpperRight)
}

/// Draws `panels` side by side (`columns`) in rows into one PNG.
pub fn write_figure(
    path: &Path,
    title: &str,
    panels: &[Panel],
    columns: usize,
    size: (u32, u32),
) -> Result<(), PaperError> {
    let err = |reason: String| PaperError::Figure {
        path: path.to_path_buf(),
        reason,
    };
    fonts().map_err(err)?;
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let body = root
        .titled(title, (FONT, 26).into_font().style(FontStyle::Bold))
        .map_err(|e| err(e.to_string()))?;
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns);
    let areas = body.split_evenly((rows, columns));
    for (area, p) in areas.iter().zip(panels) {
        draw_panel(area, p).map_err(err)?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
