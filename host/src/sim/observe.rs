//! Observations: the compact vector and the paper's 45×80 semantic image.
//!
//! ## Compact vector (layout id [`OBS_LAYOUT_ID`] = 2, [`OBS_DIM`] = 27)
//!
//! | index | feature | unit |
//! |---|---|---|
//! | 0 | lateral position y | m (left +) |
//! | 1 | heading ψ | rad |
//! | 2 | speed | m/s |
//! | 3 | yaw rate | rad/s |
//! | 4 | last applied α − 0.5 | 1 |
//! | 5 | distance to the left road edge | m |
//! | 6 | distance to the right road edge | m |
//! | 7 + 5k … 11 + 5k | obstacle k = 0‥3, nearest first by x: present (0/1), Δx, Δy (centre to centre, m), Δvx, Δvy (m/s) | |
//!
//! Obstacles are vehicles and pedestrians that are walking or waiting at a
//! kerb, within [`SENSOR_RANGE_M`] ahead and [`SENSOR_BEHIND_M`] behind.
//! A slot without an obstacle reads [`ABSENT_SLOT`]: present 0 and Δx at the
//! sensor range, i.e. "free as far as the sensor sees". (Layout 1 filled it
//! with zeros, Δx = Δy = 0, which reads as an obstacle on top of the ego:
//! policies trained on scenario 0, where some obstacle is almost always in
//! view, drove off the empty road of scenario 1.)
//! Every feature stays inside ±128, so the vector fits one OBSERVATION frame
//! (Q7.8) unchanged.
//!
//! ## Semantic image (45 × 80, row-major, values in [0, 1])
//!
//! A bird's-eye camera fixed to the ego and turning with it: row 0 is
//! 39.5 m ahead and row 44 is 4.5 m behind (1.0 m per row); column 0 is
//! 7.9 m to the left and column 79 7.9 m to the right (0.2 m per column).
//! Each pixel samples its centre; the category values are
//! off-road 0.0, road 0.2, lane marking 0.4 (dashed centre line, 3 m dash and
//! 3 m gap, 0.15 m wide; solid edge lines), ego 0.6, vehicle 0.8,
//! pedestrian 1.0.

use super::{Env, PedPhase, ROAD_HALF_WIDTH_M};
use crate::sim::geometry::Obb;

/// Compact vector length.
pub const OBS_DIM: usize = 27;
/// Feature-layout id carried in OBSERVATION frames.
pub const OBS_LAYOUT_ID: u8 = 2;
/// Obstacles in the vector.
pub const OBS_OBSTACLES: usize = 4;
/// Index of the first obstacle slot's first feature.
pub const OBS_SLOT_START: usize = 7;
/// Features per obstacle slot.
pub const OBS_SLOT_WIDTH: usize = 5;
/// Obstacles further ahead than this are not seen, m.
pub const SENSOR_RANGE_M: f64 = 60.0;
/// Obstacles further behind than this are not seen, m.
pub const SENSOR_BEHIND_M: f64 = 8.0;
/// The features of an empty obstacle slot: present 0, Δx = the sensor
/// range, Δy = Δvx = Δvy = 0.
pub const ABSENT_SLOT: [f32; 5] = [0.0, SENSOR_RANGE_M as f32, 0.0, 0.0, 0.0];

/// Image rows.
pub const IMAGE_ROWS: usize = 45;
/// Image columns.
pub const IMAGE_COLS: usize = 80;
/// Image pixels.
pub const IMAGE_LEN: usize = IMAGE_ROWS * IMAGE_COLS;
/// Metres per row.
pub const ROW_M: f64 = 1.0;
/// Metres per column.
pub const COL_M: f64 = 0.2;
/// Forward distance of row 0's top edge, m.
pub const VIEW_AHEAD_M: f64 = 40.0;

/// Semantic category values.
pub mod category {
    /// Off the road.
    pub const OFF_ROAD: f32 = 0.0;
    /// Road surface.
    pub const ROAD: f32 = 0.2;
    /// Lane marking.
    pub const MARKING: f32 = 0.4;
    /// The ego vehicle.
    pub const EGO: f32 = 0.6;
    /// Another vehicle.
    pub const VEHICLE: f32 = 0.8;
    /// A pedestrian.
    pub const PEDESTRIAN: f32 = 1.0;
}

const MARKING_HALF_M: f64 = 0.075;
const DASH_M: f64 = 3.0;

impl Env {
    /// Writes the compact vector into `out` (length [`OBS_DIM`]).
    pub fn observe_vector(&self, out: &mut [f32; OBS_DIM]) {
        let w = &self.world;
        let e = &w.ego;
        let body = self.ego_body();
        let (ylo, yhi) = body.y_extent();
        out[0] = e.y_m as f32;
        out[1] = e.heading_rad as f32;
        out[2] = e.speed_mps as f32;
        out[3] = e.yaw_rate_rps as f32;
        out[4] = (w.alpha - 0.5) as f32;
        out[5] = (ROAD_HALF_WIDTH_M - yhi) as f32;
        out[6] = (ylo + ROAD_HALF_WIDTH_M) as f32;
        // Nearest obstacles by Δx, insertion into a fixed array.
        let mut near: [(f64, [f32; 5]); OBS_OBSTACLES] = [(f64::INFINITY, ABSENT_SLOT); OBS_OBSTACLES];
        let mut consider = |b: &Obb, vx: f64, vy: f64| {
            let dx = b.x_m - e.x_m;
            if !(-SENSOR_BEHIND_M..=SENSOR_RANGE_M).contains(&dx) {
                return;
            }
            let f = [
                1.0,
                dx as f32,
                (b.y_m - e.y_m) as f32,
                (vx - e.speed_mps * e.heading_rad.cos()) as f32,
                (vy - e.speed_mps * e.heading_rad.sin()) as f32,
            ];
            let key = dx.abs();
            let mut item = (key, f);
            for slot in &mut near {
                if item.0 < slot.0 {
                    std::mem::swap(slot, &mut item);
                }
            }
        };
        for v in &w.vehicles {
            consider(&v.body, v.speed_mps, 0.0);
        }
        for p in &w.pedestrians {
            match p.phase {
                PedPhase::Walking => consider(&p.body, 0.0, p.vy_mps),
                PedPhase::Waiting => consider(&p.body, 0.0, 0.0),
                PedPhase::Gone => {}
            }
        }
        for (k, (_, f)) in near.iter().enumerate() {
            let at = OBS_SLOT_START + OBS_SLOT_WIDTH * k;
            out[at..at + OBS_SLOT_WIDTH].copy_from_slice(f);
        }
    }

    /// Renders the semantic image into `out` (length [`IMAGE_LEN`], row-major).
    pub fn render_image(&self, out: &mut [f32; IMAGE_LEN]) {
        let w = &self.world;
        let e = &w.ego;
        let (s, c) = e.heading_rad.sin_cos();
        // Pixel (r, col) centre in the camera frame: forward f, left l.
        let f0 = VIEW_AHEAD_M - 0.5 * ROW_M;
        let l0 = (IMAGE_COLS as f64 / 2.0 - 0.5) * COL_M;
        let half = ROAD_HALF_WIDTH_M;
        for r in 0..IMAGE_ROWS {
            let f = f0 - r as f64 * ROW_M;
            // World coordinates along the row are affine in the column.
            // x = x_e + f·cos ψ − l·sin ψ, y = y_e + f·sin ψ + l·cos ψ, l = l0 − col·COL_M.
            let x_row = e.x_m + f * c - l0 * s;
            let y_row = e.y_m + f * s + l0 * c;
            let (dx, dy) = (COL_M * s, -COL_M * c);
            let row = &mut out[r * IMAGE_COLS..(r + 1) * IMAGE_COLS];
            for (col, px) in row.iter_mut().enumerate() {
                let x = x_row + dx * col as f64;
                let y = y_row + dy * col as f64;
                *px = if y.abs() > half {
                    category::OFF_ROAD
                } else if half - y.abs() < 2.0 * MARKING_HALF_M
                    || (y.abs() < MARKING_HALF_M + 0.5 * COL_M && x.rem_euclid(2.0 * DASH_M) < DASH_M)
                {
                    category::MARKING
                } else {
                    category::ROAD
                };
            }
        }
        let ego = self.ego_body();
        self.paint(out, &ego, category::EGO);
        for v in &w.vehicles {
            self.paint(out, &v.body, category::VEHICLE);
        }
        for p in &w.pedestrians {
            if p.phase != PedPhase::Gone {
                // Inflate by half a column so a 0.5 m pedestrian is never missed.
                let mut b = p.body;
                b.half_length_m += 0.5 * COL_M;
                b.half_width_m += 0.5 * COL_M;
                self.paint(out, &b, category::PEDESTRIAN);
            }
        }
    }

    /// Fills the pixels whose centres lie in `b`.
    fn paint(&self, out: &mut [f32; IMAGE_LEN], b: &Obb, value: f32) {
        let e = &self.world.ego;
        let (s, c) = e.heading_rad.sin_cos();
        // Corners in the camera frame → row/column bounds.
        let (mut rmin, mut rmax, mut cmin, mut cmax) =
            (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in b.corners() {
            let (dx, dy) = (x - e.x_m, y - e.y_m);
            let f = dx * c + dy * s;
            let l = -dx * s + dy * c;
            let r = (VIEW_AHEAD_M - f) / ROW_M - 0.5;
            let col = (IMAGE_COLS as f64 / 2.0 * COL_M - l) / COL_M - 0.5;
            rmin = rmin.min(r);
            rmax = rmax.max(r);
            cmin = cmin.min(col);
            cmax = cmax.max(col);
        }
        let clampi = |v: f64, n: usize| v.clamp(0.0, n as f64 - 1.0) as usize;
        if rmax < 0.0 || rmin > IMAGE_ROWS as f64 - 1.0 || cmax < 0.0 || cmin > IMAGE_COLS as f64 - 1.0 {
            return;
        }
        let (r0, r1) = (clampi(rmin.ceil(), IMAGE_ROWS), clampi(rmax.floor(), IMAGE_ROWS));
        let (c0, c1) = (clampi(cmin.ceil(), IMAGE_COLS), clampi(cmax.floor(), IMAGE_COLS));
        for r in r0..=r1 {
            let f = VIEW_AHEAD_M - (r as f64 + 0.5) * ROW_M;
            for col in c0..=c1 {
                let l = (IMAGE_COLS as f64 / 2.0 - col as f64 - 0.5) * COL_M;
                let x = e.x_m + f * c - l * s;
                let y = e.y_m + f * s + l * c;
                if b.contains(x, y) {
                    out[r * IMAGE_COLS + col] = value;
                }
            }
        }
    }
}
