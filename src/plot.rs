//! PNG figures (plotters, with a font shipped in the repository so no system fonts are needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use crate::cli_error::CliError;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const SANS: &str = "sans-serif";

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font(SANS, FontStyle::Normal, FONT)
            .unwrap_or_else(|_| panic!("the shipped font parses"));
    });
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> CliError {
    CliError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// One named curve.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// The colour of a closed-loop configuration or a reconstructor, the same in every plot: a series
/// named `single`, `linear`, `nn`, `gs` or `gradient` (or beginning `name:`, a guard's note
/// after it) takes it. Other series take the palette's colour of their position.
fn named_colour(name: &str) -> Option<RGBColor> {
    match name.split(':').next()? {
        "single" => Some(BLACK),
        "linear" => Some(RGBColor(31, 119, 180)),
        "nn" => Some(RGBColor(255, 127, 14)),
        "gs" => Some(RGBColor(44, 160, 44)),
        "gradient" => Some(RGBColor(214, 39, 40)),
        _ => None,
    }
}

/// Axis labels and scale of a line plot.
pub struct LineAxes<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub log_y: bool,
}

fn padded_range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if log {
        (lo / 2.0, hi * 2.0)
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-12);
        (lo - pad, hi + pad)
    }
}

/// Lines, with markers on short series.
pub fn line_plot(path: &Path, axes: &LineAxes, series: &[Series]) -> Result<(), CliError> {
    register_font();
    let root = BitMapBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    draw_lines(&root, axes, series, None, path)?;
    root.present().map_err(|e| plot_error(path, e))
}

/// How the series of a panel grid are told apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PanelStyle {
    /// The first series bold and black, the others thin, a legend telling the two apart (the
    /// injected mode against the cross-talk of a linearity curve).
    HighlightFirst,
    /// Each series in the colour [`line_plot`] gives it, with a legend in every panel.
    Legend,
}

/// A grid of line plots, `columns` wide.
pub fn line_panels(
    path: &Path,
    title: &str,
    panels: &[(LineAxes, Vec<Series>)],
    columns: usize,
    style: PanelStyle,
) -> Result<(), CliError> {
    register_font();
    let rows = panels.len().div_ceil(columns);
    let root = BitMapBackend::new(path, ((columns * 420) as u32, (rows * 340 + 40) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let root = root.titled(title, (SANS, 22)).map_err(|e| plot_error(path, e))?;
    for ((axes, series), area) in panels.iter().zip(root.split_evenly((rows, columns)).iter()) {
        draw_lines(area, axes, series, Some(style), path)?;
    }
    root.present().map_err(|e| plot_error(path, e))
}

fn draw_lines(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    axes: &LineAxes,
    series: &[Series],
    panel: Option<PanelStyle>,
    path: &Path,
) -> Result<(), CliError> {
    let highlight_first = panel == Some(PanelStyle::HighlightFirst);
    let (x0, x1) = padded_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)), false);
    let (y0, y1) = padded_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)), axes.log_y);
    let (caption, labels) = if panel.is_some() { (16, 13) } else { (24, 16) };
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(axes.title, (SANS, caption))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    macro_rules! draw {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(axes.x_label)
                .y_desc(axes.y_label)
                .y_label_formatter(&|v| {
                    if axes.log_y {
                        format!("{v:.1e}")
                    } else {
                        format!("{v:.3}")
                    }
                })
                .label_style((SANS, labels))
                .draw()
                .map_err(|e| plot_error(path, e))?;
            for (i, s) in series.iter().enumerate() {
                let (color, width) = match (highlight_first, i) {
                    (true, 0) => (BLACK.to_rgba(), 3),
                    (true, _) => (Palette99::pick(i).mix(0.6), 1),
                    (false, _) => (
                        named_colour(&s.name).map_or(Palette99::pick(i).to_rgba(), |c| c.to_rgba()),
                        2,
                    ),
                };
                let drawn = chart
                    .draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(width)))
                    .map_err(|e| plot_error(path, e))?;
                // A highlighted panel's legend tells the bold series from the rest.
                let label = match (highlight_first, i) {
                    (false, _) => Some(s.name.clone()),
                    (true, 0) => Some("injected mode".to_string()),
                    (true, 1) => Some("other modes".to_string()),
                    (true, _) => None,
                };
                if let Some(label) = label {
                    drawn.label(label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width.max(2)))
                    });
                }
                if s.points.len() <= 60 && !highlight_first {
                    chart
                        .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, color.filled())))
                        .map_err(|e| plot_error(path, e))?;
                }
            }
            if series.len() > 1 {
                chart
                    .configure_series_labels()
                    .position(if highlight_first {
                        SeriesLabelPosition::UpperLeft
                    } else {
                        SeriesLabelPosition::MiddleRight
                    })
                    .label_font((SANS, labels))
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| plot_error(path, e))?;
            }
        }};
    }
    if axes.log_y {
        draw!(
            builder
                .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
                .map_err(|e| plot_error(path, e))?
        );
    } else {
        draw!(
            builder
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| plot_error(path, e))?
        );
    }
    Ok(())
}

/// Vertical bars, one a label, with an optional dashed horizontal line (a threshold) at `line`.
pub fn bar_plot(
    path: &Path,
    title: &str,
    y_label: &str,
    labels: &[String],
    values: &[f64],
    line: Option<f64>,
) -> Result<(), CliError> {
    register_font();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let top = values.iter().copied().chain(line).fold(0.0, f64::max) * 1.1;
    let n = values.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (SANS, 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..top.max(1e-12))
        .map_err(|e| plot_error(path, e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y_label)
        .label_style((SANS, 15))
        .draw()
        .map_err(|e| plot_error(path, e))?;
    let color = RGBColor(52, 101, 164);
    chart
        .draw_series(
            values
                .iter()
                .enumerate()
                .map(|(i, &v)| Rectangle::new([(i as f64 - 0.38, 0.0), (i as f64 + 0.38, v)], color.filled())),
        )
        .map_err(|e| plot_error(path, e))?;
    if let Some(y) = line {
        chart
            .draw_series(DashedLineSeries::new(
                [(-0.5, y), (n as f64 - 0.5, y)],
                8,
                5,
                RGBColor(204, 0, 0).stroke_width(2),
            ))
            .map_err(|e| plot_error(path, e))?;
    }
    root.present().map_err(|e| plot_error(path, e))
}

/// A row-major `[ny][nx]` image, `extent = (x0, x1, y0, y1)` in the axes' unit, optionally in
/// decades below its peak, with circles `(cx, cy, r)` drawn over it.
pub struct Image<'a> {
    pub data: &'a [f64],
    pub nx: usize,
    pub ny: usize,
    pub extent: (f64, f64, f64, f64),
    pub title: String,
    pub log_decades: Option<f64>,
    pub circles: Vec<(f64, f64, f64)>,
}

fn draw_image(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    image: &Image,
    axis_unit: &str,
    path: &Path,
) -> Result<(), CliError> {
    let (x0, x1, y0, y1) = image.extent;
    let mut chart = ChartBuilder::on(area)
        .caption(&image.title, (SANS, 16))
        .margin(6)
        .x_label_area_size(if axis_unit.is_empty() { 0 } else { 30 })
        .y_label_area_size(if axis_unit.is_empty() { 0 } else { 45 })
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| plot_error(path, e))?;
    if !axis_unit.is_empty() {
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(axis_unit)
            .y_desc(axis_unit)
            .label_style((SANS, 13))
            .draw()
            .map_err(|e| plot_error(path, e))?;
    }
    let peak = image.data.iter().copied().fold(0.0, f64::max).max(1e-300);
    let value = |v: f64| -> f64 {
        match image.log_decades {
            Some(d) => ((v / peak).max(10f64.powf(-d)).log10() + d) / d,
            None => v / peak,
        }
    };
    let (dx, dy) = ((x1 - x0) / image.nx as f64, (y1 - y0) / image.ny as f64);
    chart
        .draw_series((0..image.ny).flat_map(|iy| {
            (0..image.nx).map(move |ix| {
                let c = ViridisRGB::get_color(value(image.data[iy * image.nx + ix]) as f32);
                let (xa, ya) = (x0 + ix as f64 * dx, y0 + iy as f64 * dy);
                Rectangle::new([(xa, ya), (xa + dx, ya + dy)], c.filled())
            })
        }))
        .map_err(|e| plot_error(path, e))?;
    for &(cx, cy, r) in &image.circles {
        let ring: Vec<(f64, f64)> = (0..=180)
            .map(|i| {
                let t = i as f64 * std::f64::consts::TAU / 180.0;
                (cx + r * t.cos(), cy + r * t.sin())
            })
            .collect();
        chart
            .draw_series(std::iter::once(PathElement::new(ring, WHITE.stroke_width(1))))
            .map_err(|e| plot_error(path, e))?;
    }
    Ok(())
}

/// One image with axes.
pub fn image_plot(path: &Path, image: &Image, axis_unit: &str) -> Result<(), CliError> {
    register_font();
    let root = BitMapBackend::new(path, (700, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    draw_image(&root, image, axis_unit, path)?;
    root.present().map_err(|e| plot_error(path, e))
}

/// A grid of small images without axes, `columns` wide.
pub fn image_grid(path: &Path, title: &str, images: &[Image], columns: usize) -> Result<(), CliError> {
    register_font();
    let rows = images.len().div_ceil(columns);
    // Square images: each cell is one caption line taller than wide.
    let (cell_w, cell_h) = (180, 206);
    let root = BitMapBackend::new(path, ((columns * cell_w) as u32, (rows * cell_h + 40) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let root = root.titled(title, (SANS, 22)).map_err(|e| plot_error(path, e))?;
    let areas = root.split_evenly((rows, columns));
    for (image, area) in images.iter().zip(areas.iter()) {
        draw_image(area, image, "", path)?;
    }
    root.present().map_err(|e| plot_error(path, e))
}

/// One panel of a heat map: `values` row-major `[rows][columns]` (the first row drawn at the
/// top), a label per cell drawn over it.
pub struct HeatPanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub columns: Vec<String>,
    pub rows: Vec<String>,
    pub values: Vec<f64>,
    pub cell_labels: Vec<String>,
}

/// Heat maps of signed values on a diverging scale (red below 0, white at 0, blue above; the
/// scale's end the largest `|value|` over every panel, at least `min_scale`), `columns` panels wide.
pub fn heat_panels(
    path: &Path,
    title: &str,
    panels: &[HeatPanel],
    columns: usize,
    min_scale: f64,
) -> Result<(), CliError> {
    register_font();
    let columns = columns.clamp(1, panels.len().max(1));
    let grid_rows = panels.len().div_ceil(columns).max(1);
    let root = BitMapBackend::new(path, ((columns * 460) as u32, (grid_rows * 340 + 40) as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
    let root = root.titled(title, (SANS, 20)).map_err(|e| plot_error(path, e))?;
    let scale = panels
        .iter()
        .flat_map(|p| p.values.iter())
        .filter(|v| v.is_finite())
        .fold(min_scale, |m, v| m.max(v.abs()));
    let colour = |v: f64| {
        if !v.is_finite() {
            return RGBColor(200, 200, 200);
        }
        let t = (v / scale).clamp(-1.0, 1.0);
        let fade = |c: u8| (255.0 - (255.0 - c as f64) * t.abs()).round() as u8;
        if t < 0.0 {
            RGBColor(fade(202), fade(0), fade(32))
        } else {
            RGBColor(fade(5), fade(113), fade(176))
        }
    };
    for (panel, area) in panels.iter().zip(root.split_evenly((grid_rows, columns)).iter()) {
        let (nx, ny) = (panel.columns.len(), panel.rows.len());
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (SANS, 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..(nx as f64 - 0.5), -0.5..(ny as f64 - 0.5))
            .map_err(|e| plot_error(path, e))?;
        let label = |labels: &[String], v: f64| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nx)
            .y_labels(ny)
            .x_label_formatter(&|v| label(&panel.columns, *v))
            .y_label_formatter(&|v| label(&panel.rows, ny as f64 - 1.0 - *v))
            .x_desc(panel.x_label.as_str())
            .y_desc(panel.y_label.as_str())
            .label_style((SANS, 13))
            .draw()
            .map_err(|e| plot_error(path, e))?;
        let cell = |k: usize| ((k % nx) as f64, (ny - 1 - k / nx) as f64);
        chart
            .draw_series(panel.values.iter().enumerate().map(|(k, &v)| {
                let (x, y) = cell(k);
                Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], colour(v).filled())
            }))
            .map_err(|e| plot_error(path, e))?;
        let text = TextStyle::from((SANS, 13).into_font()).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
        chart
            .draw_series(panel.cell_labels.iter().enumerate().map(|(k, s)| {
                let (x, y) = cell(k);
                Text::new(s.clone(), (x, y), text.clone())
            }))
            .map_err(|e| plot_error(path, e))?;
    }
    root.present().map_err(|e| plot_error(path, e))
}
