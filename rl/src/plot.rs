//! Plots of training curves and evaluation heat maps, as PNG (a small raster
//! renderer with a built-in 3×5 pixel font, no system fonts needed) and SVG.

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

const COLOURS: [[u8; 3]; 6] =
    [[31, 119, 180], [214, 39, 40], [44, 160, 44], [255, 127, 14], [148, 103, 189], [140, 86, 75]];

/// 3×5 glyphs, rows top to bottom, 3 bits per row (MSB left).
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        '-' => [0, 0, 7, 0, 0],
        '+' => [0, 2, 7, 2, 0],
        ':' => [0, 2, 0, 2, 0],
        '%' => [5, 1, 2, 4, 5],
        '/' => [1, 1, 2, 4, 4],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '=' => [0, 7, 0, 7, 0],
        '_' => [0, 0, 0, 0, 7],
        '|' => [2, 2, 2, 2, 2],
        _ => [0, 0, 0, 0, 0],
    }
}

/// An RGB canvas.
#[derive(Clone, Debug)]
pub struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    /// White `w × h`.
    #[must_use]
    pub fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![255; w * h * 3] }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h {
            return;
        }
        let i = (y as usize * self.w + x as usize) * 3;
        for (p, &ck) in self.px[i..i + 3].iter_mut().zip(&c) {
            let old = f32::from(*p);
            *p = (old + (f32::from(ck) - old) * alpha).round() as u8;
        }
    }

    /// Filled rectangle.
    pub fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3], alpha: f32) {
        for y in y0.min(y1)..=y0.max(y1) {
            for x in x0.min(x1)..=x0.max(x1) {
                self.set(x, y, c, alpha);
            }
        }
    }

    /// A 2-pixel line.
    pub fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            self.rect(x.round() as i64, y.round() as i64, x.round() as i64 + 1, y.round() as i64 + 1, c, 1.0);
        }
    }

    /// Text at scale `s` (glyphs 3s × 5s, advance 4s).
    pub fn text(&mut self, x: i64, y: i64, s: i64, t: &str, c: [u8; 3]) {
        for (k, ch) in t.chars().enumerate() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        let (px, py) = (x + (k as i64 * 4 + col) * s, y + row as i64 * s);
                        self.rect(px, py, px + s - 1, py + s - 1, c, 1.0);
                    }
                }
            }
        }
    }

    /// PNG bytes.
    ///
    /// # Errors
    /// Encoding failures.
    pub fn png(&self) -> Result<Vec<u8>, png::EncodingError> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut w = enc.write_header()?;
            w.write_image_data(&self.px)?;
        }
        Ok(out)
    }
}

fn nice_range(lo: f64, hi: f64) -> (f64, f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return (0.0, 1.0);
    }
    if (hi - lo).abs() < 1e-12 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn fmt_tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// A line chart with ±SD bands as a PNG.
///
/// # Errors
/// Encoding failures.
pub fn line_chart_png(
    title: &str,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
) -> Result<Vec<u8>, png::EncodingError> {
    let (w, h) = (900_usize, 520_usize);
    let (l, r, t, b) = (90.0, 20.0, 50.0, 60.0);
    let mut c = Canvas::new(w, h);
    let (mut xlo, mut xhi, mut ylo, mut yhi) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for s in series {
        for (i, (&x, &m)) in s.x.iter().zip(&s.mean).enumerate() {
            let d = s.sd.get(i).copied().unwrap_or(0.0);
            xlo = xlo.min(x);
            xhi = xhi.max(x);
            ylo = ylo.min(m - d);
            yhi = yhi.max(m + d);
        }
    }
    let (xlo, xhi) = nice_range(xlo, xhi);
    let (ylo, yhi) = nice_range(ylo, yhi);
    let pw = w as f64 - l - r;
    let ph = h as f64 - t - b;
    let px = |x: f64| l + (x - xlo) / (xhi - xlo) * pw;
    let py = |y: f64| t + (1.0 - (y - ylo) / (yhi - ylo)) * ph;
    // Axes, grid and ticks.
    for k in 0..=5 {
        let fy = ylo + (yhi - ylo) * f64::from(k) / 5.0;
        let y = py(fy);
        c.rect(l as i64, y as i64, (l + pw) as i64, y as i64, [225, 225, 225], 1.0);
        c.text(4, y as i64 - 5, 2, &fmt_tick(fy), [60, 60, 60]);
        let fx = xlo + (xhi - xlo) * f64::from(k) / 5.0;
        let x = px(fx);
        c.rect(x as i64, t as i64, x as i64, (t + ph) as i64, [235, 235, 235], 1.0);
        c.text(x as i64 - 12, (t + ph) as i64 + 8, 2, &fmt_tick(fx), [60, 60, 60]);
    }
    c.rect(l as i64, (t + ph) as i64, (l + pw) as i64, (t + ph) as i64 + 1, [0, 0, 0], 1.0);
    c.rect(l as i64, t as i64, l as i64 + 1, (t + ph) as i64, [0, 0, 0], 1.0);
    for (k, s) in series.iter().enumerate() {
        let col = COLOURS[k % COLOURS.len()];
        if !s.sd.is_empty() {
            for i in 0..s.x.len().saturating_sub(1) {
                let (x0, x1) = (px(s.x[i]), px(s.x[i + 1]));
                for x in x0.round() as i64..=x1.round() as i64 {
                    let f = if x1 > x0 { (x as f64 - x0) / (x1 - x0) } else { 0.0 };
                    let m = s.mean[i] + (s.mean[i + 1] - s.mean[i]) * f;
                    let d = s.sd[i] + (s.sd[i + 1] - s.sd[i]) * f;
                    for y in py(m + d).round() as i64..=py(m - d).round() as i64 {
                        c.set(x, y, col, 0.12);
                    }
                }
            }
        }
        for i in 0..s.x.len().saturating_sub(1) {
            c.line((px(s.x[i]), py(s.mean[i])), (px(s.x[i + 1]), py(s.mean[i + 1])), col);
        }
        let ly = t as i64 + 8 + 16 * k as i64;
        c.rect((l + pw) as i64 - 190, ly + 3, (l + pw) as i64 - 176, ly + 5, col, 1.0);
        c.text((l + pw) as i64 - 170, ly, 2, &s.label, [30, 30, 30]);
    }
    c.text(l as i64, 14, 3, title, [0, 0, 0]);
    c.text((l + pw / 2.0) as i64 - 4 * xlabel.len() as i64, h as i64 - 24, 2, xlabel, [0, 0, 0]);
    c.text(4, t as i64 - 20, 2, ylabel, [0, 0, 0]);
    c.png()
}

/// A line chart as SVG (same content as [`line_chart_png`]).
#[must_use]
pub fn line_chart_svg(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> String {
    let (w, h, l, r, t, b) = (900.0, 520.0, 80.0, 20.0, 40.0, 50.0);
    let all = series.iter().flat_map(|s| s.x.iter().copied());
    let (xlo, xhi) = nice_range(all.clone().fold(f64::INFINITY, f64::min), all.fold(f64::NEG_INFINITY, f64::max));
    let ys = series.iter().flat_map(|s| {
        s.mean.iter().enumerate().flat_map(move |(i, m)| {
            let d = s.sd.get(i).copied().unwrap_or(0.0);
            [m - d, m + d]
        })
    });
    let (ylo, yhi) = nice_range(ys.clone().fold(f64::INFINITY, f64::min), ys.fold(f64::NEG_INFINITY, f64::max));
    let (pw, ph) = (w - l - r, h - t - b);
    let px = |x: f64| l + (x - xlo) / (xhi - xlo) * pw;
    let py = |y: f64| t + (1.0 - (y - ylo) / (yhi - ylo)) * ph;
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12"><rect width="100%" height="100%" fill="white"/><text x="{l}" y="22" font-size="16">{title}</text><text x="{}" y="{}" text-anchor="middle">{xlabel}</text><text x="14" y="{}" transform="rotate(-90 14 {})" text-anchor="middle">{ylabel}</text>"#,
        l + pw / 2.0,
        h - 10.0,
        t + ph / 2.0,
        t + ph / 2.0
    );
    for k in 0..=5 {
        let fy = ylo + (yhi - ylo) * f64::from(k) / 5.0;
        let fx = xlo + (xhi - xlo) * f64::from(k) / 5.0;
        s.push_str(&format!(
            r##"<line x1="{l}" x2="{}" y1="{y:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text><text x="{x:.1}" y="{}" text-anchor="middle">{}</text>"##,
            l + pw,
            l - 6.0,
            py(fy) + 4.0,
            fmt_tick(fy),
            t + ph + 16.0,
            fmt_tick(fx),
            y = py(fy),
            x = px(fx),
        ));
    }
    for (k, se) in series.iter().enumerate() {
        let [cr, cg, cb] = COLOURS[k % COLOURS.len()];
        if !se.sd.is_empty() {
            let up: Vec<String> =
                se.x.iter()
                    .zip(&se.mean)
                    .zip(&se.sd)
                    .map(|((x, m), d)| format!("{:.1},{:.1}", px(*x), py(m + d)))
                    .collect();
            let down: Vec<String> =
                se.x.iter()
                    .zip(&se.mean)
                    .zip(&se.sd)
                    .rev()
                    .map(|((x, m), d)| format!("{:.1},{:.1}", px(*x), py(m - d)))
                    .collect();
            s.push_str(&format!(
                r#"<polygon points="{} {}" fill="rgb({cr},{cg},{cb})" fill-opacity="0.15"/>"#,
                up.join(" "),
                down.join(" ")
            ));
        }
        let pts: Vec<String> = se.x.iter().zip(&se.mean).map(|(x, m)| format!("{:.1},{:.1}", px(*x), py(*m))).collect();
        s.push_str(&format!(
            r#"<polyline points="{}" fill="none" stroke="rgb({cr},{cg},{cb})" stroke-width="1.5"/><text x="{}" y="{}" fill="rgb({cr},{cg},{cb})">{}</text>"#,
            pts.join(" "),
            l + pw - 160.0,
            t + 14.0 + 16.0 * k as f64,
            se.label
        ));
    }
    s.push_str("</svg>\n");
    s
}

/// A heat map (rows × columns of values in [0, 1], e.g. success rates)
/// with the value printed in each cell, as PNG.
///
/// # Errors
/// Encoding failures.
pub fn heatmap_png(
    title: &str,
    rows: &[String],
    cols: &[String],
    values: &[Vec<f64>],
) -> Result<Vec<u8>, png::EncodingError> {
    let (cw, ch, l, t) = (110_i64, 50_i64, 150_i64, 60_i64);
    let w = (l + cw * cols.len() as i64 + 20) as usize;
    let h = (t + ch * rows.len() as i64 + 20) as usize;
    let mut c = Canvas::new(w, h);
    c.text(10, 12, 3, title, [0, 0, 0]);
    for (j, name) in cols.iter().enumerate() {
        c.text(l + cw * j as i64 + 8, t - 18, 2, name, [0, 0, 0]);
    }
    for (i, name) in rows.iter().enumerate() {
        c.text(8, t + ch * i as i64 + ch / 2 - 5, 2, name, [0, 0, 0]);
        for (j, v) in values.get(i).into_iter().flatten().enumerate() {
            let v = v.clamp(0.0, 1.0);
            // White (0) to dark green (1).
            let col = [(255.0 - 220.0 * v) as u8, (255.0 - 110.0 * v) as u8, (255.0 - 200.0 * v) as u8];
            let (x0, y0) = (l + cw * j as i64, t + ch * i as i64);
            c.rect(x0 + 1, y0 + 1, x0 + cw - 1, y0 + ch - 1, col, 1.0);
            let label = format!("{:.0}%", 100.0 * v);
            let fg = if v > 0.6 { [255, 255, 255] } else { [0, 0, 0] };
            c.text(x0 + cw / 2 - 4 * label.len() as i64, y0 + ch / 2 - 5, 2, &label, fg);
        }
    }
    c.png()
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
    fn charts_encode() {
        let s = Series {
            label: "Hug-DRL".into(),
            x: vec![0.0, 1.0, 2.0],
            mean: vec![0.0, 1.0, 0.5],
            sd: vec![0.1, 0.2, 0.1],
        };
        let png = line_chart_png("REWARD", "EPISODE", "REWARD", std::slice::from_ref(&s)).expect("png");
        assert!(png.starts_with(b"\x89PNG"));
        assert!(line_chart_svg("r", "e", "r", &[s]).contains("<polyline"));
        let hm = heatmap_png("SUCCESS", &["FLOAT".into()], &["S1".into()], &[vec![0.9]]).expect("png");
        assert!(hm.starts_with(b"\x89PNG"));
    }
}
