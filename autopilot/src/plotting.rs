//! What every PNG figure of the crate shares (the flight review's plots in [`crate::log::plots`]
//! and the seed-1 paper replay's figures in `navigation::paper::figures`): the embedded font and
//! the colours of desired / true / estimated / measured values, a panel's axes and its legend.
//! Neither drawing module depends on the other.

use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// The font family every figure is drawn in: the embedded DejaVu Sans ([`fonts`]).
pub const FONT: &str = "sans-serif";

/// Height of the x axis' labels under a panel's plotting area, px.
pub const X_LABEL_AREA_PX: u32 = 50;
/// Width of the y axis' labels left of a panel's plotting area, px.
pub const Y_LABEL_AREA_PX: u32 = 80;

/// A panel's chart: x and y in data units.
pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// What was commanded (setpoints, the planned path).
pub const DESIRED: RGBColor = RGBColor(0, 150, 60);
/// Ground truth.
pub const TRUE: RGBColor = RGBColor(215, 25, 28);
/// The estimate (ES-EKF, Kalman filter).
pub const ESTIMATE: RGBColor = BLACK;
/// Raw measurements (GPS fixes, noisy positions).
pub const MEASURED: RGBColor = RGBColor(30, 90, 200);

/// Colours of several series of one kind (motors, axes, flights), in order.
pub const SERIES: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

/// Registers the embedded DejaVu Sans (regular and bold) as [`FONT`], once per process.
/// The extent of some lines' points: ((x min, x max), (y min, y max)); (inf, -inf) on an axis
/// without points.
pub fn extent<'a>(lines: impl IntoIterator<Item = &'a [(f64, f64)]>) -> ((f64, f64), (f64, f64)) {
    let mut xs = (f64::INFINITY, f64::NEG_INFINITY);
    let mut ys = xs;
    for &(x, y) in lines.into_iter().flatten() {
        xs = (xs.0.min(x), xs.1.max(x));
        ys = (ys.0.min(y), ys.1.max(y));
    }
    (xs, ys)
}

/// Same units per pixel on both axes of a `w_px` x `h_px` plot: widens the tighter range about
/// its middle.
pub fn equal_aspect(xr: &mut (f64, f64), yr: &mut (f64, f64), w_px: f64, h_px: f64) {
    let sx = (xr.1 - xr.0) / w_px;
    let sy = (yr.1 - yr.0) / h_px;
    if sx > sy {
        let mid = 0.5 * (yr.0 + yr.1);
        let half = 0.5 * sx * h_px;
        *yr = (mid - half, mid + half);
    } else {
        let mid = 0.5 * (xr.0 + xr.1);
        let half = 0.5 * sy * w_px;
        *xr = (mid - half, mid + half);
    }
}

pub fn fonts() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .and_then(|()| {
                    plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold())
                })
                .map_err(|_| "the embedded DejaVu Sans font did not load".to_string())
        })
        .clone()
}

/// A panel's chart in the house style: the title, the data ranges `xr` x `yr`, a light grid
/// and the axis labels (the plotting area is what is left of `area` after
/// [`X_LABEL_AREA_PX`] below and [`Y_LABEL_AREA_PX`] to the left).
pub fn panel_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    title: &str,
    (x_label, y_label): (&str, &str),
    xr: (f64, f64),
    yr: (f64, f64),
) -> Result<Chart<'a, DB>, String>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 22).into_font().style(FontStyle::Bold))
        .margin(12)
        .x_label_area_size(X_LABEL_AREA_PX)
        .y_label_area_size(Y_LABEL_AREA_PX)
        .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(chart)
}

/// The legend of the labelled series drawn so far, in the house style, at `position`.
pub fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    position: SeriesLabelPosition,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}
