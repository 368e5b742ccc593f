//! Pictures of an episode for people: a top-view SVG (road, obstacles, the
//! ego's path coloured by who steered, the steering trace below), the
//! agent's semantic image as PNG frames and as an animated GIF.

use super::geometry::Obb;
use super::observe::{IMAGE_COLS, IMAGE_LEN, IMAGE_ROWS};
use super::{Env, Outcome, PedPhase, ROAD_HALF_WIDTH_M};
use crate::guided::{GuidedEnv, GuidedError};
use crate::human::HumanInput;
use crate::io::write_atomic;
use std::fmt::Write as _;
use std::path::Path;

/// One recorded control step.
#[derive(Clone, Debug)]
pub struct FrameRecord {
    /// Time, s.
    pub time_s: f64,
    /// Ego footprint.
    pub ego: Obb,
    /// Applied α.
    pub alpha: f64,
    /// A human intervention was applied (I = 1).
    pub intervention: bool,
    /// Vehicles.
    pub vehicles: Vec<Obb>,
    /// Pedestrians on or at the road.
    pub pedestrians: Vec<Obb>,
}

/// A recorded episode.
#[derive(Clone, Debug, Default)]
pub struct EpisodeRecord {
    /// Scenario name.
    pub scenario: String,
    /// Steps.
    pub frames: Vec<FrameRecord>,
    /// Semantic image of each step (if recorded).
    pub images: Vec<Box<[f32; IMAGE_LEN]>>,
    /// How it ended.
    pub outcome: Option<Outcome>,
    /// Finish line x, m.
    pub finish_x_m: f64,
}

impl EpisodeRecord {
    /// Appends the environment's current state.
    pub fn push(&mut self, env: &Env, intervention: bool, with_image: bool) {
        let w = env.world();
        self.scenario.clone_from(&env.scenario().name);
        self.finish_x_m = env.scenario().episode.finish_x_m;
        self.frames.push(FrameRecord {
            time_s: w.time_s,
            ego: env.ego_body(),
            alpha: w.alpha,
            intervention,
            vehicles: w.vehicles.iter().map(|v| v.body).collect(),
            pedestrians: w.pedestrians.iter().filter(|p| p.phase != PedPhase::Gone).map(|p| p.body).collect(),
        });
        if with_image {
            let mut img = Box::new([0.0_f32; IMAGE_LEN]);
            env.render_image(&mut img);
            self.images.push(img);
        }
        self.outcome = w.done;
    }

    /// The top-view SVG.
    #[must_use]
    pub fn svg(&self) -> String {
        const S: f64 = 8.0; // px per m
        let x_min = -10.0;
        let x_max = self.finish_x_m + 15.0;
        let width = (x_max - x_min) * S;
        let road_h = 2.0 * (ROAD_HALF_WIDTH_M + 2.0) * S;
        let plot_h = 160.0;
        let height = road_h + plot_h + 60.0;
        let px = |x: f64| (x - x_min) * S;
        let py = |y: f64| (ROAD_HALF_WIDTH_M + 2.0 - y) * S + 30.0;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
        let outcome = self.outcome.map_or("running".to_string(), |o| format!("{o:?}"));
        let interventions = self.frames.iter().filter(|f| f.intervention).count();
        let _ = writeln!(
            s,
            r#"<text x="8" y="18">{} · {} steps · outcome: {} · human-steered steps: {}</text>"#,
            xml(&self.scenario),
            self.frames.len(),
            outcome,
            interventions
        );
        let _ = writeln!(
            s,
            r##"<rect x="0" y="{:.1}" width="{width:.0}" height="{:.1}" fill="#d9d9d9"/>"##,
            py(ROAD_HALF_WIDTH_M),
            2.0 * ROAD_HALF_WIDTH_M * S
        );
        for y in [ROAD_HALF_WIDTH_M, -ROAD_HALF_WIDTH_M] {
            let _ = writeln!(
                s,
                r##"<line x1="0" x2="{width:.0}" y1="{0:.1}" y2="{0:.1}" stroke="#555" stroke-width="2"/>"##,
                py(y)
            );
        }
        let _ = writeln!(
            s,
            r##"<line x1="0" x2="{width:.0}" y1="{0:.1}" y2="{0:.1}" stroke="#fff" stroke-width="1.5" stroke-dasharray="{1:.0},{1:.0}"/>"##,
            py(0.0),
            3.0 * S
        );
        let _ = writeln!(
            s,
            r##"<line x1="{0:.1}" x2="{0:.1}" y1="{1:.1}" y2="{2:.1}" stroke="#2a7" stroke-width="3"/><text x="{0:.1}" y="{3:.1}">finish</text>"##,
            px(self.finish_x_m),
            py(ROAD_HALF_WIDTH_M),
            py(-ROAD_HALF_WIDTH_M),
            py(-ROAD_HALF_WIDTH_M) + 14.0
        );
        let poly = |s: &mut String, b: &Obb, fill: &str, opacity: f64| {
            let pts: Vec<String> = b.corners().iter().map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y))).collect();
            let _ = writeln!(
                s,
                r#"<polygon points="{}" fill="{fill}" fill-opacity="{opacity}" stroke="{fill}"/>"#,
                pts.join(" ")
            );
        };
        if let (Some(first), Some(last)) = (self.frames.first(), self.frames.last()) {
            // Obstacles at the start (faint) and at the end.
            for b in &first.vehicles {
                poly(&mut s, b, "#1f4e9c", 0.25);
            }
            for b in &last.vehicles {
                poly(&mut s, b, "#1f4e9c", 0.9);
            }
            for f in self.frames.iter().step_by(10) {
                for b in &f.pedestrians {
                    poly(&mut s, b, "#d07a00", 0.6);
                }
            }
            // The path, coloured by authority.
            for w in self.frames.windows(2) {
                let colour = if w[1].intervention { "#d62728" } else { "#222" };
                let _ = writeln!(
                    s,
                    r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="2.5"/>"#,
                    px(w[0].ego.x_m),
                    py(w[0].ego.y_m),
                    px(w[1].ego.x_m),
                    py(w[1].ego.y_m)
                );
            }
            poly(&mut s, &first.ego, "#222", 0.3);
            poly(&mut s, &last.ego, "#222", 0.8);
        }
        // Steering trace: handwheel angle vs x.
        let top = road_h + 45.0;
        let mid = top + plot_h / 2.0;
        let ay =
            |alpha: f64| mid - firmware_core::units::angle_deg_from_alpha_f64(alpha) / 135.0 * (plot_h / 2.0 - 5.0);
        let _ = writeln!(
            s,
            r##"<line x1="0" x2="{width:.0}" y1="{mid:.1}" y2="{mid:.1}" stroke="#aaa"/><text x="4" y="{:.1}">handwheel angle (±135°), red: human intervention</text>"##,
            top - 4.0
        );
        for w in self.frames.windows(2) {
            let colour = if w[1].intervention { "#d62728" } else { "#222" };
            let _ = writeln!(
                s,
                r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{colour}" stroke-width="1.5"/>"#,
                px(w[0].ego.x_m),
                ay(w[0].alpha),
                px(w[1].ego.x_m),
                ay(w[1].alpha)
            );
        }
        s.push_str("</svg>\n");
        s
    }

    /// Drives one guided episode from spawn `seed` with `agent` steering,
    /// recording every step (the semantic frames included).
    ///
    /// # Errors
    /// A simulator or configuration error.
    pub fn drive<H: HumanInput>(
        g: &mut GuidedEnv<H>,
        agent: impl Fn(&crate::World) -> f64,
        seed: u64,
    ) -> Result<Self, GuidedError> {
        g.reset(0, seed)?;
        let mut rec = Self::default();
        rec.push(g.env(), false, true);
        loop {
            let s = g.step(agent(g.env().world()))?;
            rec.push(g.env(), s.intervention, true);
            if s.step.terminated || s.step.truncated {
                return Ok(rec);
            }
        }
    }

    /// Writes `topview.svg`, `view.gif` (the semantic frames, 4× scaled) and
    /// every `png_every`-th semantic frame as `frame_NNNN.png` (45×80, the
    /// values the agent sees, as grey levels) and `view_NNNN.png` (8×, in
    /// the GIF's colours, for a person to look at) into `dir`.
    ///
    /// # Errors
    /// I/O or encoding errors, naming the file.
    pub fn write(&self, dir: &Path, png_every: usize) -> Result<Vec<std::path::PathBuf>, WriteError> {
        let encoding = |path: &Path| {
            let path = path.to_path_buf();
            move |e: String| WriteError::Encode { path, message: e }
        };
        let mut written = Vec::new();
        let svg = dir.join("topview.svg");
        write_atomic(&svg, self.svg().as_bytes())?;
        written.push(svg);
        if self.images.is_empty() {
            return Ok(written);
        }
        let gif_path = dir.join("view.gif");
        let gif = gif_bytes(&self.images).map_err(|e| e.to_string()).map_err(encoding(&gif_path))?;
        write_atomic(&gif_path, &gif)?;
        written.push(gif_path);
        for (k, img) in self.images.iter().enumerate().step_by(png_every.max(1)) {
            let p = dir.join(format!("frame_{k:04}.png"));
            let png = png_bytes(img).map_err(|e| e.to_string()).map_err(encoding(&p))?;
            write_atomic(&p, &png)?;
            written.push(p);
            let p = dir.join(format!("view_{k:04}.png"));
            let png = view_png_bytes(img, VIEW_SCALE).map_err(|e| e.to_string()).map_err(encoding(&p))?;
            write_atomic(&p, &png)?;
            written.push(p);
        }
        Ok(written)
    }
}

/// Why an episode record could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// Writing a file (the message names it).
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Encoding an image.
    #[error("encoding {}: {message}", path.display())]
    Encode {
        /// The file being encoded.
        path: std::path::PathBuf,
        /// The encoder's message.
        message: String,
    },
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// A semantic image as an 8-bit grey PNG (value × 255).
///
/// # Errors
/// Encoding errors.
pub fn png_bytes(img: &[f32; IMAGE_LEN]) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, IMAGE_COLS as u32, IMAGE_ROWS as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        let data: Vec<u8> = img.iter().map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
        w.write_image_data(&data)?;
    }
    Ok(out)
}

/// The semantic image's six categories (value·5), as RGB: grey levels,
/// with colour for the objects.
const PALETTE: [u8; 18] = [30, 30, 30, 120, 120, 120, 240, 240, 240, 40, 40, 40, 31, 78, 156, 214, 39, 40];

/// The palette index of a semantic value.
fn category(v: f32) -> u8 {
    ((v * 5.0).round() as usize).min(5) as u8
}

/// How much `view_NNNN.png` enlarges the 45×80 image (to 360×640).
pub const VIEW_SCALE: usize = 8;

/// A semantic image `scale`× enlarged, in the palette's colours, as an RGB
/// PNG.
///
/// # Errors
/// Encoding errors.
pub fn view_png_bytes(img: &[f32; IMAGE_LEN], scale: usize) -> Result<Vec<u8>, png::EncodingError> {
    let (w, h) = (IMAGE_COLS * scale, IMAGE_ROWS * scale);
    let mut data = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        for c in 0..w {
            let k = usize::from(category(img[(r / scale) * IMAGE_COLS + c / scale]));
            data.extend_from_slice(&PALETTE[3 * k..3 * k + 3]);
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()?.write_image_data(&data)?;
    }
    Ok(out)
}

fn gif_bytes(images: &[Box<[f32; IMAGE_LEN]>]) -> Result<Vec<u8>, gif::EncodingError> {
    const SCALE: usize = 4;
    let (w, h) = (IMAGE_COLS * SCALE, IMAGE_ROWS * SCALE);
    let (palette, index) = (PALETTE, category);
    let mut out = Vec::new();
    {
        let mut enc = gif::Encoder::new(&mut out, w as u16, h as u16, &palette)?;
        enc.set_repeat(gif::Repeat::Infinite)?;
        for img in images {
            let mut buf = vec![0_u8; w * h];
            for r in 0..h {
                for c in 0..w {
                    buf[r * w + c] = index(img[(r / SCALE) * IMAGE_COLS + c / SCALE]);
                }
            }
            let mut frame = gif::Frame { width: w as u16, height: h as u16, delay: 5, ..gif::Frame::default() };
            frame.buffer = std::borrow::Cow::Owned(buf);
            enc.write_frame(&frame)?;
        }
    }
    Ok(out)
}
