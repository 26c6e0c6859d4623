//! Plots (PNG) and Markdown for reports a person reads without the JSON.

use std::path::Path;

use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
#[error("plot '{path}': {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

fn perr(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// A named line (or bar group) of values.
pub type Series = (String, Vec<f64>);
/// A titled panel of lines.
pub type Panel = (String, Vec<Series>);

/// Grouped bar chart: one group per category, one bar per series.
pub fn grouped_bars(
    path: &Path,
    title: &str,
    ylabel: &str,
    categories: &[String],
    series: &[Series],
) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (1100, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(path, e))?;
    let ymax = series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.15;
    let ng = categories.len().max(1);
    let ns = series.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..ng as f64, 0f64..ymax)
        .map_err(|e| perr(path, e))?;
    let cats = categories.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(2 * ng + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 0.26 {
                cats.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(ylabel)
        .draw()
        .map_err(|e| perr(path, e))?;
    let w = 0.8 / ns as f64;
    for (si, (name, vals)) in series.iter().enumerate() {
        let color = PALETTE[si % PALETTE.len()];
        chart
            .draw_series(
                vals.iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(g, v)| {
                        let x0 = g as f64 + 0.1 + si as f64 * w;
                        Rectangle::new([(x0, 0.0), (x0 + w * 0.95, *v)], color.filled())
                    }),
            )
            .map_err(|e| perr(path, e))?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| perr(path, e))?;
    root.present().map_err(|e| perr(path, e))
}

/// A grid of line plots (one panel per entry), each with several named series over `t`.
pub fn line_panels(
    path: &Path,
    title: &str,
    t: &[f64],
    panels: &[Panel],
    ylabel: &str,
) -> Result<(), PlotError> {
    line_panels_x(path, title, "t [s]", t, panels, ylabel)
}

/// `line_panels` with another x-axis label.
pub fn line_panels_x(
    path: &Path,
    title: &str,
    xlabel: &str,
    t: &[f64],
    panels: &[Panel],
    ylabel: &str,
) -> Result<(), PlotError> {
    let xy: Vec<XyPanel> = panels
        .iter()
        .map(|(name, series)| {
            let s = series
                .iter()
                .map(|(n, v)| {
                    (
                        n.clone(),
                        t.iter().copied().zip(v.iter().copied()).collect(),
                    )
                })
                .collect();
            (name.clone(), s)
        })
        .collect();
    xy_panels(path, title, xlabel, &xy, ylabel)
}

/// Series with at most this many points get a marker at each.
const MARKED_POINTS: usize = 3;

/// A named line of (x, y) points.
pub type XySeries = (String, Vec<(f64, f64)>);
/// A titled panel of (x, y) lines; each panel has its own x range.
pub type XyPanel = (String, Vec<XySeries>);

/// A grid of line plots (two columns), each panel with its own x range and several named lines.
/// Non-finite points are left out.
pub fn xy_panels(
    path: &Path,
    title: &str,
    xlabel: &str,
    panels: &[XyPanel],
    ylabel: &str,
) -> Result<(), PlotError> {
    let rows = panels.len().div_ceil(2).max(1);
    let root = BitMapBackend::new(path, (1400, 300 * rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 24))
        .map_err(|e| perr(path, e))?;
    let areas = root.split_evenly((rows, 2));
    // Panels that repeat the first one's series share its legend, drawn once; a panel with a
    // legend gets headroom above its data so the legend covers none of it.
    let names = |series: &[XySeries]| series.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    let first = panels.first().map(|(_, s)| names(s)).unwrap_or_default();
    for (pi, (area, (name, series))) in areas.iter().zip(panels).enumerate() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
        for (_, v) in series {
            for (x, y) in v.iter().filter(|(x, y)| x.is_finite() && y.is_finite()) {
                lo = lo.min(*y);
                hi = hi.max(*y);
                x0 = x0.min(*x);
                x1 = x1.max(*x);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            continue;
        }
        let x1 = x1.max(x0 + 1e-6);
        let legend = pi == 0 || names(series) != first;
        let pad = ((hi - lo) * 0.08).max(1e-6);
        let top = if legend {
            pad + (hi - lo).max(1e-6) * 0.16 * series.len() as f64
        } else {
            pad
        };
        let mut chart = ChartBuilder::on(area)
            .caption(name, ("sans-serif", 18))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, (lo - pad)..(hi + top))
            .map_err(|e| perr(path, e))?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .draw()
            .map_err(|e| perr(path, e))?;
        for (si, (sname, v)) in series.iter().enumerate() {
            let color = PALETTE[si % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    v.iter()
                        .copied()
                        .filter(|(x, y)| x.is_finite() && y.is_finite()),
                    color.stroke_width(if v.len() <= MARKED_POINTS {
                        3
                    } else if si == 0 {
                        2
                    } else {
                        1
                    }),
                ))
                .map_err(|e| perr(path, e))?
                .label(sname.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(3))
                });
            // A series of a few points (an evaluation at two iterations) is drawn with markers,
            // so a dense line under it cannot hide it.
            if v.len() <= MARKED_POINTS {
                chart
                    .draw_series(
                        v.iter()
                            .copied()
                            .filter(|(x, y)| x.is_finite() && y.is_finite())
                            .map(|p| Circle::new(p, 5, color.filled())),
                    )
                    .map_err(|e| perr(path, e))?;
            }
        }
        if legend {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .draw()
                .map_err(|e| perr(path, e))?;
        }
    }
    root.present().map_err(|e| perr(path, e))
}

/// One panel of a success map: a title and (x, y, success) points.
pub type MapPanel = (String, Vec<(f64, f64, bool)>);

/// Success maps side by side (one panel per group, e.g. per box): every point a start position,
/// green where the episode succeeded, red crosses where it failed, all panels on one x/y range.
pub fn success_maps(
    path: &Path,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    panels: &[MapPanel],
) -> Result<(), PlotError> {
    let n = panels.len().max(1);
    let root = BitMapBackend::new(path, (520 * n as u32, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| perr(path, e))?;
    let pts = || panels.iter().flat_map(|(_, v)| v.iter());
    let fin = |v: &&(f64, f64, bool)| v.0.is_finite() && v.1.is_finite();
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y, _) in pts().filter(fin) {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    if !x0.is_finite() {
        return root.present().map_err(|e| perr(path, e));
    }
    let px = ((x1 - x0) * 0.06).max(1e-3);
    let py = ((y1 - y0) * 0.06).max(1e-3);
    for (area, (name, v)) in root.split_evenly((1, n)).iter().zip(panels) {
        let ok = v.iter().filter(|p| p.2).count();
        let caption = format!("{name}: {ok}/{} succeeded", v.len());
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))
            .map_err(|e| perr(path, e))?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .draw()
            .map_err(|e| perr(path, e))?;
        let green = RGBColor(44, 160, 44);
        chart
            .draw_series(
                v.iter()
                    .filter(|p| p.2 && fin(p))
                    .map(|p| Circle::new((p.0, p.1), 3, green.mix(0.6).filled())),
            )
            .map_err(|e| perr(path, e))?;
        chart
            .draw_series(
                v.iter()
                    .filter(|p| !p.2 && fin(p))
                    .map(|p| Cross::new((p.0, p.1), 5, RGBColor(214, 39, 40).stroke_width(2))),
            )
            .map_err(|e| perr(path, e))?;
    }
    root.present().map_err(|e| perr(path, e))
}

/// Write text atomically (tmp + rename).
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

/// The `p` quantile (0..=1, nearest rank) of `sorted` (ascending); NaN when empty.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p.clamp(0.0, 1.0)).round() as usize]
}
