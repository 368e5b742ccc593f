//! Plots of training curves, histograms and evaluation heat maps, drawn
//! with `plotters` as PNG (its bitmap backend, encoded with `png`) and SVG,
//! text in DejaVu Sans built into the binary (`rl/assets`, the Bitstream
//! Vera licence): the same pictures on every machine, with or without
//! system fonts.

use plotters::coord::Shift;
use plotters::prelude::*;

/// A line series: x, mean, and an optional ±SD band.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// x values.
    pub x: Vec<f64>,
    /// Mean y.
    pub mean: Vec<f64>,
    /// SD of y (empty: no band).
    pub sd: Vec<f64>,
}

/// Mean and SD across runs of per-episode values, smoothed with a moving
/// average of `window` episodes; runs may differ in length (the shortest
/// sets the length).
#[must_use]
pub fn mean_sd(runs: &[Vec<f64>], window: usize) -> (Vec<f64>, Vec<f64>) {
    let smooth = |v: &Vec<f64>| -> Vec<f64> {
        (0..v.len())
            .map(|i| {
                let lo = i.saturating_sub(window.max(1) - 1);
                let s = &v[lo..=i];
                s.iter().sum::<f64>() / s.len() as f64
            })
            .collect()
    };
    let sm: Vec<Vec<f64>> = runs.iter().map(smooth).collect();
    let n = sm.iter().map(Vec::len).min().unwrap_or(0);
    let mut mean = Vec::with_capacity(n);
    let mut sd = Vec::with_capacity(n);
    for i in 0..n {
        let m = sm.iter().map(|r| r[i]).sum::<f64>() / sm.len() as f64;
        let var = sm.iter().map(|r| (r[i] - m).powi(2)).sum::<f64>() / sm.len() as f64;
        mean.push(m);
        sd.push(var.sqrt());
    }
    (mean, sd)
}

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The drawing backend refused.
    #[error("drawing: {0}")]
    Draw(String),
    /// PNG encoding.
    #[error(transparent)]
    Encode(#[from] png::EncodingError),
    /// Nothing to draw.
    #[error("no data to draw")]
    Empty,
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        Self::Draw(e.to_string())
    }
}

/// The series' colours (matplotlib's first six).
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// The family every text uses; [`font`] registers the built-in face for it.
const FAMILY: &str = "sans-serif";
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the built-in font once.
fn font() -> Result<(), PlotError> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if ok {
        Ok(())
    } else {
        Err(PlotError::Draw("the built-in font does not load".into()))
    }
}

/// Pixel size of the line charts.
const CHART: (u32, u32) = (960, 540);

/// A white RGB canvas of `size` drawn by `draw`, as PNG.
fn png_of(
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), PlotError>,
) -> Result<Vec<u8>, PlotError> {
    font()?;
    let (w, h) = size;
    let mut rgb = vec![255_u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root)?;
        root.present()?;
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(&rgb)?;
    }
    Ok(out)
}

/// A tick label: its value with no more digits than it has (`20`, not
/// `20.0`; `0.25`).
fn tick(v: f64) -> String {
    let s = format!("{:.6}", v);
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// The x and y extent of the series, bands included, widened where flat.
fn extent(series: &[Series]) -> Result<(std::ops::Range<f64>, std::ops::Range<f64>), PlotError> {
    let (mut xlo, mut xhi, mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for (i, (&x, &m)) in s.x.iter().zip(&s.mean).enumerate() {
            let d = s.sd.get(i).copied().unwrap_or(0.0);
            if x.is_finite() && m.is_finite() && d.is_finite() {
                (xlo, xhi, ylo, yhi) = (xlo.min(x), xhi.max(x), ylo.min(m - d), yhi.max(m + d));
            }
        }
    }
    if !(xlo.is_finite() && ylo.is_finite()) {
        return Err(PlotError::Empty);
    }
    let widen = |lo: f64, hi: f64| {
        let pad = if hi > lo { 0.04 * (hi - lo) } else { lo.abs().max(1.0) * 0.5 };
        (lo - pad)..(hi + pad)
    };
    Ok((if xhi > xlo { xlo..xhi } else { widen(xlo, xhi) }, widen(ylo, yhi)))
}

/// Lines with ±SD bands, a legend with each series' label.
fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> Result<(), PlotError>
where
    DB::ErrorType: 'static,
{
    let (xr, yr) = extent(series)?;
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(xr, yr)?;
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .y_desc(ylabel)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 16))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .max_light_lines(2)
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .draw()?;
    for (k, s) in series.iter().enumerate() {
        let col = COLOURS[k % COLOURS.len()];
        if !s.sd.is_empty() {
            let up = s.x.iter().zip(&s.mean).zip(&s.sd).map(|((&x, &m), &d)| (x, m + d));
            let down = s.x.iter().zip(&s.mean).zip(&s.sd).rev().map(|((&x, &m), &d)| (x, m - d));
            chart.draw_series(std::iter::once(Polygon::new(up.chain(down).collect::<Vec<_>>(), col.mix(0.18))))?;
        }
        chart
            .draw_series(LineSeries::new(s.x.iter().copied().zip(s.mean.iter().copied()), col.stroke_width(2)))?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], col.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .label_font((FAMILY, 14))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    Ok(())
}

/// A line chart with ±SD bands as a PNG.
///
/// # Errors
/// No finite point to draw, a drawing or an encoding failure.
pub fn line_chart_png(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> Result<Vec<u8>, PlotError> {
    png_of(CHART, |root| draw_lines(root, title, xlabel, ylabel, series))
}

/// A line chart as SVG (the same drawing as [`line_chart_png`]).
///
/// # Errors
/// No finite point to draw, or a drawing failure.
pub fn line_chart_svg(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> Result<String, PlotError> {
    font()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, CHART).into_drawing_area();
        draw_lines(&root, title, xlabel, ylabel, series)?;
        root.present()?;
    }
    Ok(svg)
}

/// A histogram as a PNG: one bar per bin `[lo, hi)` of height `count`.
///
/// # Errors
/// No bins, a drawing or an encoding failure.
pub fn histogram_png(title: &str, xlabel: &str, ylabel: &str, bins: &[(f64, f64, f64)]) -> Result<Vec<u8>, PlotError> {
    let (lo, hi) = (bins.first().ok_or(PlotError::Empty)?.0, bins.last().ok_or(PlotError::Empty)?.1);
    let top = bins.iter().map(|b| b.2).fold(0.0, f64::max).max(1.0) * 1.08;
    png_of(CHART, |root| {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 22))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(lo..hi, 0.0..top)?;
        chart
            .configure_mesh()
            .x_desc(xlabel)
            .y_desc(ylabel)
            .label_style((FAMILY, 14))
            .axis_desc_style((FAMILY, 16))
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .max_light_lines(2)
            .light_line_style(RGBColor(240, 240, 240))
            .draw()?;
        chart.draw_series(
            bins.iter().map(|&(a, b, n)| Rectangle::new([(a, 0.0), (b, n)], COLOURS[0].mix(0.8).filled())),
        )?;
        chart.draw_series(bins.iter().map(|&(a, b, n)| Rectangle::new([(a, 0.0), (b, n)], WHITE.stroke_width(1))))?;
        Ok(())
    })
}

/// A heat map (rows × columns of values in [0, 1], e.g. success rates)
/// with the value printed in each cell, as PNG.
///
/// # Errors
/// A drawing or an encoding failure.
pub fn heatmap_png(title: &str, rows: &[String], cols: &[String], values: &[Vec<f64>]) -> Result<Vec<u8>, PlotError> {
    let (cw, ch, left, top) = (104_i32, 48_i32, 190_i32, 78_i32);
    let w = u32::try_from(left + cw * cols.len() as i32 + 24).unwrap_or(640);
    let h = u32::try_from(top + ch * rows.len() as i32 + 24).unwrap_or(480);
    png_of((w, h), |root| {
        root.fill(&WHITE)?;
        use plotters::style::text_anchor::{HPos, Pos, VPos};
        fn text(size: u32, colour: RGBColor) -> TextStyle<'static> {
            TextStyle { font: (FAMILY, size).into_font(), color: colour.to_backend_color(), pos: Pos::default() }
        }
        fn centred(size: u32, colour: RGBColor) -> TextStyle<'static> {
            TextStyle { pos: Pos::new(HPos::Center, VPos::Center), ..text(size, colour) }
        }
        root.draw(&Text::new(title.to_string(), (12, 14), text(22, BLACK)))?;
        for (j, name) in cols.iter().enumerate() {
            root.draw(&Text::new(name.clone(), (left + cw * j as i32 + cw / 2, top - 16), centred(16, BLACK)))?;
        }
        for (i, name) in rows.iter().enumerate() {
            let y = top + ch * i as i32;
            root.draw(&Text::new(name.clone(), (12, y + ch / 2 - 9), text(16, BLACK)))?;
            for (j, v) in values.get(i).into_iter().flatten().enumerate() {
                let v = v.clamp(0.0, 1.0);
                // White (0 %) to dark green (100 %).
                let fill = RGBColor((255.0 - 220.0 * v) as u8, (255.0 - 110.0 * v) as u8, (255.0 - 200.0 * v) as u8);
                let x = left + cw * j as i32;
                root.draw(&Rectangle::new([(x + 1, y + 1), (x + cw - 1, y + ch - 1)], fill.filled()))?;
                let fg = if v > 0.6 { WHITE } else { BLACK };
                root.draw(&Text::new(format!("{:.0} %", 100.0 * v), (x + cw / 2, y + ch / 2), centred(16, fg)))?;
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_sd_across_runs() {
        let (m, s) = mean_sd(&[vec![1.0, 3.0], vec![3.0, 5.0, 9.0]], 1);
        assert_eq!(m, vec![2.0, 4.0]);
        assert_eq!(s, vec![1.0, 1.0]);
        // Window 2: [1, 2], [3, 4].
        let (m, _) = mean_sd(&[vec![1.0, 3.0], vec![3.0, 5.0]], 2);
        assert_eq!(m, vec![2.0, 3.0]);
    }

    #[test]
    fn ticks_have_the_digits_they_need() {
        assert_eq!(
            (tick(20.0), tick(-2.5), tick(0.25), tick(-0.0), tick(1e-7)),
            ("20".into(), "-2.5".into(), "0.25".into(), "0".into(), "0".into())
        );
    }

    #[test]
    fn charts_encode() {
        let s = Series {
            label: "Hug-DRL".into(),
            x: vec![0.0, 1.0, 2.0],
            mean: vec![0.0, 1.0, 0.5],
            sd: vec![0.1, 0.2, 0.1],
        };
        let png = line_chart_png("Reward", "episode", "reward per episode", std::slice::from_ref(&s)).expect("png");
        assert!(png.starts_with(b"\x89PNG"));
        let svg = line_chart_svg("Reward", "episode", "reward per episode", std::slice::from_ref(&s)).expect("svg");
        assert!(svg.contains("<polyline") && svg.contains("Hug-DRL") && svg.contains("reward per episode"), "{svg}");
        let hm = heatmap_png("Success", &["float".into()], &["S1".into()], &[vec![0.9]]).expect("png");
        assert!(hm.starts_with(b"\x89PNG"));
        let hist = histogram_png("Lengths", "steps", "episodes", &[(0.0, 10.0, 3.0), (10.0, 20.0, 1.0)]).expect("png");
        assert!(hist.starts_with(b"\x89PNG"));
        // Nothing finite to draw is an error, not an empty picture.
        let empty = Series { label: "x".into(), x: vec![], mean: vec![], sd: vec![] };
        assert!(matches!(line_chart_png("t", "x", "y", &[empty]), Err(PlotError::Empty)));
    }
}
