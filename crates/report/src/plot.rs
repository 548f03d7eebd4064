//! PNG figures with plotters: stacked panels sharing the time axis, with units in the
//! axis labels and limits drawn as dashed lines.

use std::path::Path;
use std::sync::OnceLock;

use image::codecs::png::PngEncoder;
use image::{ColorType, ImageEncoder};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Errors while plotting.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The font named by `MAGLEV_FONT` cannot be used.
    #[error("MAGLEV_FONT={path}: {message}")]
    BadFont {
        /// The path given.
        path: String,
        /// Why it cannot be used.
        message: String,
    },
    /// Drawing failed.
    #[error("drawing {path}: {message}")]
    Draw {
        /// The figure.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// One line of a panel.
#[derive(Debug, Clone)]
pub struct Line {
    /// Legend label.
    pub label: String,
    /// Points `(t, y)`.
    pub points: Vec<(f64, f64)>,
}

/// One panel: a y axis with lines and optional ±limit lines.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Y-axis label with unit, e.g. `x [m]`.
    pub y_label: String,
    /// The lines.
    pub lines: Vec<Line>,
    /// Draw dashed lines at ±limit (with this legend label).
    pub limit: Option<(f64, String)>,
    /// Scale the y axis to the limits even if the data is much smaller.
    pub show_limit_range: bool,
}

/// Registers the label font once: `MAGLEV_FONT` (a TrueType file) if set, else
/// DejaVu Sans compiled into the binary, so that figures need no system font.
fn ensure_font() -> Result<(), PlotError> {
    static FONT: OnceLock<Result<(), (String, String)>> = OnceLock::new();
    let res = FONT.get_or_init(|| {
        let bytes: &'static [u8] = match std::env::var("MAGLEV_FONT") {
            Ok(path) => match std::fs::read(&path) {
                // The font must live for the whole process: leak it once.
                Ok(b) => Box::leak(b.into_boxed_slice()),
                Err(e) => return Err((path, e.to_string())),
            },
            Err(_) => dejavu::sans::regular(),
        };
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| {
            (
                std::env::var("MAGLEV_FONT").unwrap_or_default(),
                "not a usable TrueType font".to_string(),
            )
        })
    });
    res.clone()
        .map_err(|(path, message)| PlotError::BadFont { path, message })
}

/// Draws into an RGB canvas of `size` pixels in memory, then saves it as a PNG
/// at `path` through [`maglev_runtime::files`] (a symbolic link there is
/// refused; plotters' own file backend would follow it).
fn png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<(), PlotError> {
    let (w, h) = size;
    let mut buf = vec![0u8; w as usize * h as usize * 3];
    draw(BitMapBackend::with_buffer(&mut buf, size).into_drawing_area())?;
    let save = |message: String| PlotError::Draw {
        path: path.display().to_string(),
        message,
    };
    let file = maglev_runtime::files::create(path).map_err(|e| save(e.to_string()))?;
    PngEncoder::new(std::io::BufWriter::new(file))
        .write_image(&buf, w, h, ColorType::Rgb8)
        .map_err(|e| save(e.to_string()))
}

/// A title font size that fits `title` into the 1100 px wide figures.
fn title_size(title: &str, max: u32) -> u32 {
    let chars = title.chars().count().max(1) as u32;
    (1900 / chars).clamp(11, max)
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// Draws `panels` stacked vertically, sharing the time axis, into a PNG at `path`.
pub fn time_plot(path: &Path, title: &str, panels: &[Panel]) -> Result<(), PlotError> {
    xy_plot(path, title, "time [s]", panels)
}

/// A chart's legend: framed on a veiled white ground, at `pos`.
fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    pos: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(pos)
        .draw()
}

/// [`time_plot`] with another quantity on the shared x axis (`x_label`).
pub fn xy_plot(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<(), PlotError> {
    ensure_font()?;
    let name = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: name.clone(),
        message: e.to_string(),
    };
    let height = 120 + 300 * panels.len() as u32;
    png(path, (1100, height), |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let root = root
            .titled(title, ("sans-serif", title_size(title, 26)))
            .map_err(|e| err(&e))?;
        let areas = root.split_evenly((panels.len().max(1), 1));
        let (t0, t1) = panels
            .iter()
            .flat_map(|p| p.lines.iter().flat_map(|l| l.points.iter().map(|q| q.0)))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), t| {
                (a.min(t), b.max(t))
            });
        let (t0, t1) = if t0.is_finite() && t1 > t0 {
            (t0, t1)
        } else {
            (0.0, 1.0)
        };
        for (area, panel) in areas.iter().zip(panels) {
            let (mut lo, mut hi) = panel
                .lines
                .iter()
                .flat_map(|l| l.points.iter().map(|q| q.1))
                .filter(|v| v.is_finite())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                    (a.min(v), b.max(v))
                });
            if let Some((lim, _)) = panel.limit
                && panel.show_limit_range
            {
                lo = lo.min(-lim);
                hi = hi.max(lim);
            }
            if !lo.is_finite() || !hi.is_finite() {
                (lo, hi) = (-1.0, 1.0);
            }
            if hi - lo <= f64::EPSILON * hi.abs().max(1e-30) {
                let pad = hi.abs().max(1e-12) * 0.1;
                (lo, hi) = (lo - pad, hi + pad);
            }
            let pad = 0.05 * (hi - lo);
            let zero_below = 1e-9 * (hi - lo);
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(45)
                .y_label_area_size(95)
                .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(panel.y_label.as_str())
                .y_label_formatter(&|v| {
                    if v.abs() < zero_below {
                        "0".to_string()
                    } else {
                        format!("{v:.3e}")
                    }
                })
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .draw()
                .map_err(|e| err(&e))?;
            for (i, line) in panel.lines.iter().enumerate() {
                let color = COLORS[i % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(
                        line.points.iter().copied(),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| err(&e))?
                    .label(line.label.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                    });
            }
            if let Some((lim, label)) = &panel.limit {
                let lim = *lim;
                if lim <= hi + pad && -lim >= lo - pad {
                    for sign in [1.0, -1.0] {
                        let dashes = DashedLineSeries::new(
                            [(t0, sign * lim), (t1, sign * lim)],
                            10,
                            6,
                            BLACK.stroke_width(1),
                        );
                        let s = chart.draw_series(dashes).map_err(|e| err(&e))?;
                        if sign > 0.0 {
                            s.label(label.as_str()).legend(|(x, y)| {
                                PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1))
                            });
                        }
                    }
                } else {
                    // Limits far outside the data: say so instead of squashing the data.
                    chart
                        .draw_series(std::iter::once(Text::new(
                            format!("{label}: ±{lim:e} (off scale)"),
                            (t0, hi + pad),
                            ("sans-serif", 14),
                        )))
                        .map_err(|e| err(&e))?;
                }
            }
            legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
        Ok(())
    })
}

/// A percentile distribution plot: x = 1/(1−q) on a log axis, labelled as
/// percentiles (50 %, 90 %, 99 %, …), y = value in µs on a log axis. `series` points
/// are `(1/(1−q), µs)`.
pub fn percentile_plot(path: &Path, title: &str, series: &[Line]) -> Result<(), PlotError> {
    ensure_font()?;
    let name = path.display().to_string();
    let err = |e: &dyn std::fmt::Display| PlotError::Draw {
        path: name.clone(),
        message: e.to_string(),
    };
    let (mut xmax, mut ymin, mut ymax) = (10.0f64, f64::INFINITY, 0.0f64);
    for l in series {
        for (x, y) in &l.points {
            xmax = xmax.max(*x);
            ymin = ymin.min(*y);
            ymax = ymax.max(*y);
        }
    }
    if !ymin.is_finite() || ymin <= 0.0 {
        ymin = 0.01;
    }
    let ymax = (ymax * 2.0).max(ymin * 10.0);
    let ymin = ymin / 2.0;
    let xmax = 10f64.powf(xmax.log10().ceil()).max(10.0);
    png(path, (1100, 700), |root| {
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let root = root
            .titled(title, ("sans-serif", title_size(title, 20)))
            .map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d((1f64..xmax).log_scale(), (ymin..ymax).log_scale())
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("percentile")
            .y_desc("latency [µs]")
            .x_label_formatter(&|v| {
                let p = 100.0 * (1.0 - 1.0 / v);
                if p < 99.0 {
                    format!("{p:.0}%")
                } else {
                    let digits = (-(1.0 - p / 100.0).log10() - 2.0).round().max(0.0) as usize;
                    format!("{p:.digits$}%")
                }
            })
            .y_label_formatter(&|v| format!("{v}"))
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(|e| err(&e))?;
        for (i, line) in series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(
                    line.points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(&e))?
                .label(line.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
        Ok(())
    })
}
