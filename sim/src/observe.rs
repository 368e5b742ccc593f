//! Observations: the compact vector and the paper's 45×80 semantic image.
//!
//! ## Compact vector (layout id [`OBS_LAYOUT_ID`] = 4, [`OBS_DIM`] = 27)
//!
//! | index | feature | unit |
//! |---|---|---|
//! | 0 | lateral position y | m (left +) |
//! | 1 | heading ψ | rad |
//! | 2 | speed | m/s |
//! | 3 | lateral speed v·sin ψ | m/s (left +) |
//! | 4 | last applied α − 0.5 | 1 |
//! | 5 | distance to the left road edge | m |
//! | 6 | distance to the right road edge | m |
//! | 7 + 6ℓ … 12 + 6ℓ | lane ℓ = 0 (right), 1 (left): gap ahead, closing speed ahead, inverse time to contact ahead, gap to the second obstacle ahead, gap behind, closing speed from behind | m, m/s, 1/s, m, m, m/s |
//! | 19 + 4k … 22 + 4k | pedestrian k = 0, 1, nearest first by Δx: present (0/1), Δx, Δy, vy | m, m, m/s |
//!
//! Feature 3 was the yaw rate in layout 3. In the kinematic model the yaw
//! rate is v·tan δ / L of the speed (2) and the applied α (4), so it told
//! the policy nothing new, while the lateral speed, the product of two
//! features a small ReLU network approximates poorly where training rarely
//! goes (10 m/s), is what a counter-steer has to cancel. Measured
//! (docs/training.md, eight seeds of the main job): 77.2 % success on the
//! test scenarios against layout 3's 76.8 %, no gain beyond the noise.
//!
//! The lane features describe the road as lanes, not as a list of
//! obstacles: a parked car 30 m ahead in the right lane reads the same in
//! every scenario, whatever else is around, and a slot never changes
//! meaning when an obstacle is passed. (Layout 2 listed the four nearest
//! obstacles by Δx in slots; which slot a car landed in depended on the
//! others, and a policy trained on scenario 0 did not carry over to
//! scenarios 1–5: [docs/training.md](../../../docs/training.md).)
//!
//! - An obstacle is *in* a lane when its footprint's y-extent overlaps the
//!   lane's corridor: the band the ego's body would sweep driving in the
//!   lane's centre, widened by [`CORRIDOR_MARGIN_M`] on each side (right
//!   lane y ∈ [−3.0, −0.5] m, left lane [0.5, 3.0] m for the 1.9 m wide
//!   ego). A walking pedestrian is in every lane whose corridor the band it
//!   sweeps while the ego passes it (from the ego's front reaching it until
//!   the ego's rear has passed, at the current speeds, widened by
//!   [`PED_MARGIN_M`]) overlaps.
//! - *Ahead*: obstacles the ego has not yet passed (their front ahead of the
//!   ego's rear); the gap is from the ego's front to the obstacle's rear
//!   (negative while alongside: the lane is blocked until it is passed), at most
//!   [`SENSOR_RANGE_M`], which is also what an empty lane reads. Closing
//!   speed = the ego's speed along the road − the obstacle's (positive:
//!   closing), 0 when there is none. Inverse time to contact = closing speed
//!   / max(gap, [`TTC_MIN_GAP_M`]), clamped to [0, [`INV_TTC_MAX_PER_S`]].
//! - *Behind*: obstacles the ego has passed, up to [`SENSOR_BEHIND_M`]; the
//!   gap is from the obstacle's front to the ego's rear, closing speed = the
//!   obstacle's speed − the ego's.
//! - Pedestrian slots list walking and waiting pedestrians within the sensor
//!   range; an empty slot reads [`ABSENT_PED`] (present 0, Δx at the range).
//!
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

use super::scenario::Lane;
use super::{Env, PedPhase, ROAD_HALF_WIDTH_M};
use crate::geometry::Obb;
use crate::math as M;
use serde::{Deserialize, Serialize};

/// Compact vector length.
pub const OBS_DIM: usize = 27;
/// Feature-layout id carried in OBSERVATION frames.
pub const OBS_LAYOUT_ID: u8 = 4;
/// Lanes described in the vector (right, left).
pub const OBS_LANES: usize = 2;
/// Index of the first lane's first feature.
pub const OBS_LANE_START: usize = 7;
/// Features per lane.
pub const OBS_LANE_WIDTH: usize = 6;
/// Pedestrian slots in the vector.
pub const OBS_PEDS: usize = 2;
/// Index of the first pedestrian slot's first feature.
pub const OBS_PED_START: usize = OBS_LANE_START + OBS_LANES * OBS_LANE_WIDTH;
/// Features per pedestrian slot.
pub const OBS_PED_WIDTH: usize = 4;
/// Obstacles further ahead than this are not seen, m.
pub const SENSOR_RANGE_M: f64 = 60.0;
/// Obstacles further behind than this are not seen, m.
pub const SENSOR_BEHIND_M: f64 = 8.0;
/// The smallest gap the inverse time to contact divides by, m (keeps it
/// finite when a gap closes).
pub const TTC_MIN_GAP_M: f64 = 0.5;
/// The largest inverse time to contact reported, 1/s.
pub const INV_TTC_MAX_PER_S: f64 = 10.0;
/// Lateral safety margin added on each side of the band a walking
/// pedestrian sweeps while the ego passes, beyond its own 0.25 m half size, m.
pub const PED_MARGIN_M: f64 = 0.25;
/// Lateral margin on each side of the ego's body in a lane's corridor, m
/// (a car in the other lane's centre leaves 1.5 m; this is a fifth of it).
pub const CORRIDOR_MARGIN_M: f64 = 0.3;
/// The features of an empty pedestrian slot: present 0, Δx = the sensor
/// range, Δy = vy = 0.
pub const ABSENT_PED: [f32; OBS_PED_WIDTH] = [0.0, SENSOR_RANGE_M as f32, 0.0, 0.0];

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

/// Mirrors a compact vector left to right in place: the vector the same
/// world mirrored about the road's centre line ([`super::World::mirrored`])
/// would read. Lateral quantities change sign (y, ψ, the lateral speed,
/// α − 0.5, each pedestrian's Δy and vy), the edge distances and the two
/// lanes' features swap, and everything measured along the road stays.
/// The road, the lanes, the reward and the kinematics are symmetric about
/// y = 0, so a transition mirrored this way (and its action α ↦ 1 − α) is
/// one the simulator itself produces: the trainer's `--mirror` augmentation
/// (docs/training.md).
///
/// # Panics
/// If `v` is shorter than [`OBS_DIM`] (a caller bug).
pub fn mirror_vector(v: &mut [f32]) {
    for i in [0, 1, 3, 4] {
        v[i] = -v[i];
    }
    v.swap(5, 6);
    for j in 0..OBS_LANE_WIDTH {
        v.swap(OBS_LANE_START + j, OBS_LANE_START + OBS_LANE_WIDTH + j);
    }
    for k in 0..OBS_PEDS {
        let at = OBS_PED_START + OBS_PED_WIDTH * k;
        v[at + 2] = -v[at + 2];
        v[at + 3] = -v[at + 3];
    }
}

/// Mirrors a semantic image left to right in place (the camera is centred
/// on the ego: column c and column [`IMAGE_COLS`] − 1 − c sample points the
/// same distance to either side).
///
/// # Panics
/// If `img` is shorter than [`IMAGE_LEN`] (a caller bug).
pub fn mirror_image(img: &mut [f32]) {
    for row in img[..IMAGE_LEN].chunks_exact_mut(IMAGE_COLS) {
        row.reverse();
    }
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
        let (xr, xf) = body.x_extent();
        let v_ego = e.speed_mps * M::cos(e.heading_rad);
        out[0] = e.y_m as f32;
        out[1] = e.heading_rad as f32;
        out[2] = e.speed_mps as f32;
        out[3] = (e.speed_mps * M::sin(e.heading_rad)) as f32;
        out[4] = (w.alpha - 0.5) as f32;
        out[5] = (ROAD_HALF_WIDTH_M - yhi) as f32;
        out[6] = (ylo + ROAD_HALF_WIDTH_M) as f32;
        let mut lanes = [LaneView::EMPTY; OBS_LANES];
        // The corridor the ego's body sweeps when it drives in lane l's centre.
        let corridor_half = body.half_width_m + CORRIDOR_MARGIN_M;
        let lane_extent = |l: usize| {
            let c = if l == 0 { Lane::Right } else { Lane::Left }.centre_y_m();
            (c - corridor_half, c + corridor_half)
        };
        let mut add = |(olo, ohi): (f64, f64), b: &Obb, vx: f64| {
            let (or, of) = b.x_extent();
            for (l, lane) in lanes.iter_mut().enumerate() {
                let (llo, lhi) = lane_extent(l);
                if ohi <= llo || olo >= lhi {
                    continue;
                }
                // Not yet passed (its front ahead of the ego's rear): ahead,
                // with a negative gap while alongside.
                if of > xr {
                    lane.ahead(or - xf, v_ego - vx);
                } else {
                    lane.behind(xr - of, vx - v_ego);
                }
            }
        };
        for v in &w.vehicles {
            add(v.body.y_extent(), &v.body, v.speed_mps);
        }
        let mut peds = [(f64::INFINITY, ABSENT_PED); OBS_PEDS];
        for p in &w.pedestrians {
            let b = &p.body;
            let dx = b.x_m - e.x_m;
            if p.phase == PedPhase::Gone || !(-SENSOR_BEHIND_M..=SENSOR_RANGE_M).contains(&dx) {
                continue;
            }
            if p.phase == PedPhase::Walking {
                // The band it sweeps from the ego's front reaching it to the
                // ego's rear passing it.
                let (pr, pf) = b.x_extent();
                let v = v_ego.max(0.1);
                let t0 = ((pr - xf) / v).max(0.0);
                let t1 = ((pf - xr) / v).max(0.0);
                let (y0, y1) = (b.y_m + p.vy_mps * t0, b.y_m + p.vy_mps * t1);
                let half = b.half_width_m + PED_MARGIN_M;
                if t1 > 0.0 {
                    add((y0.min(y1) - half, y0.max(y1) + half), b, 0.0);
                }
            }
            let vy = if p.phase == PedPhase::Walking { p.vy_mps } else { 0.0 };
            let mut item = (dx.abs(), [1.0, dx as f32, (b.y_m - e.y_m) as f32, vy as f32]);
            for slot in &mut peds {
                if item.0 < slot.0 {
                    std::mem::swap(slot, &mut item);
                }
            }
        }
        for (l, lane) in lanes.iter().enumerate() {
            let at = OBS_LANE_START + OBS_LANE_WIDTH * l;
            out[at..at + OBS_LANE_WIDTH].copy_from_slice(&lane.features());
        }
        for (k, (_, f)) in peds.iter().enumerate() {
            let at = OBS_PED_START + OBS_PED_WIDTH * k;
            out[at..at + OBS_PED_WIDTH].copy_from_slice(f);
        }
    }

    /// Renders the semantic image into `out` (length [`IMAGE_LEN`], row-major).
    pub fn render_image(&self, out: &mut [f32; IMAGE_LEN]) {
        let w = &self.world;
        let e = &w.ego;
        let (s, c) = M::sin_cos(e.heading_rad);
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
        let (s, c) = M::sin_cos(e.heading_rad);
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

/// What the vector says about one lane (see the module docs).
#[derive(Clone, Copy, Debug)]
struct LaneView {
    /// Gap to the nearest obstacle ahead and its closing speed, m, m/s.
    ahead: (f64, f64),
    /// Gap to the second obstacle ahead, m.
    ahead2_m: f64,
    /// Gap to the nearest obstacle behind and its closing speed, m, m/s.
    behind: (f64, f64),
}

impl LaneView {
    const EMPTY: Self = Self { ahead: (SENSOR_RANGE_M, 0.0), ahead2_m: SENSOR_RANGE_M, behind: (SENSOR_BEHIND_M, 0.0) };

    fn ahead(&mut self, gap_m: f64, closing_mps: f64) {
        if gap_m >= SENSOR_RANGE_M {
            return;
        }
        if gap_m < self.ahead.0 {
            self.ahead2_m = self.ahead.0;
            self.ahead = (gap_m, closing_mps);
        } else if gap_m < self.ahead2_m {
            self.ahead2_m = gap_m;
        }
    }

    fn behind(&mut self, gap_m: f64, closing_mps: f64) {
        if gap_m <= SENSOR_BEHIND_M && gap_m < self.behind.0 {
            self.behind = (gap_m, closing_mps);
        }
    }

    fn features(&self) -> [f32; OBS_LANE_WIDTH] {
        let (gap, closing) = self.ahead;
        let inv_ttc = (closing.max(0.0) / gap.max(TTC_MIN_GAP_M)).min(INV_TTC_MAX_PER_S);
        [gap as f32, closing as f32, inv_ttc as f32, self.ahead2_m as f32, self.behind.0 as f32, self.behind.1 as f32]
    }
}

/// Per-feature affine normalisation x′ = (x − offset)·scale.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Normaliser {
    /// Offsets.
    pub offset: Vec<f32>,
    /// Scales.
    pub scale: Vec<f32>,
}

impl Normaliser {
    /// Min-max to [−1, 1] over `data` (the quantiser's choice: every feature
    /// gets the full int8 range); constant features keep scale 1.
    #[must_use]
    pub fn fit(data: &[Vec<f32>], n: usize) -> Self {
        let (lo, hi) = Self::ranges(data, n);
        Self::from_ranges(&lo, &hi)
    }

    /// [`Normaliser::fit`] for the compact vector: the two lanes share one
    /// range per feature, and so do the pedestrian slots (a gap is a gap
    /// whichever lane it is in), so a value that the calibration set showed
    /// only in one lane is not clipped when it turns up in the other (what
    /// int8 inputs would do).
    #[must_use]
    pub fn fit_compact(data: &[Vec<f32>]) -> Self {
        use crate::observe::{OBS_LANES, OBS_LANE_START, OBS_LANE_WIDTH, OBS_PEDS, OBS_PED_START, OBS_PED_WIDTH};
        let (mut lo, mut hi) = Self::ranges(data, OBS_DIM);
        let groups = [(OBS_LANE_START, OBS_LANE_WIDTH, OBS_LANES), (OBS_PED_START, OBS_PED_WIDTH, OBS_PEDS)];
        for (start, width, count) in groups {
            for j in 0..width {
                let idx = (0..count).map(|k| start + k * width + j);
                let l = idx.clone().map(|i| lo[i]).fold(f32::INFINITY, f32::min);
                let h = idx.clone().map(|i| hi[i]).fold(f32::NEG_INFINITY, f32::max);
                for i in idx {
                    lo[i] = l;
                    hi[i] = h;
                }
            }
        }
        Self::from_ranges(&lo, &hi)
    }

    fn ranges(data: &[Vec<f32>], n: usize) -> (Vec<f32>, Vec<f32>) {
        let mut lo = vec![f32::INFINITY; n];
        let mut hi = vec![f32::NEG_INFINITY; n];
        for x in data {
            for (i, &v) in x.iter().enumerate().take(n) {
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
        }
        (lo, hi)
    }

    fn from_ranges(lo: &[f32], hi: &[f32]) -> Self {
        Self {
            offset: lo.iter().zip(hi).map(|(l, h)| if l.is_finite() { 0.5 * (l + h) } else { 0.0 }).collect(),
            scale: lo.iter().zip(hi).map(|(l, h)| if h - l > 1e-6 { 2.0 / (h - l) } else { 1.0 }).collect(),
        }
    }

    /// Undoes [`Normaliser::apply`] in place (empty: identity).
    pub fn unapply(&self, x: &mut [f32]) {
        for ((v, o), s) in x.iter_mut().zip(&self.offset).zip(&self.scale) {
            *v = *v / s + o;
        }
    }

    /// Applies in place (empty: identity).
    pub fn apply(&self, x: &mut [f32]) {
        for ((v, o), s) in x.iter_mut().zip(&self.offset).zip(&self.scale) {
            *v = (*v - o) * s;
        }
    }
}

/// Which observation the driving networks see.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ObsKind {
    /// The compact 27-feature vector (MLP networks, the ECU's policy).
    Compact,
    /// The paper's 45×80 semantic image (CNN actor).
    Image,
}

impl ObsKind {
    /// Values per observation.
    #[must_use]
    pub fn len(self) -> usize {
        match self {
            Self::Compact => OBS_DIM,
            Self::Image => IMAGE_LEN,
        }
    }

    /// Never empty.
    #[must_use]
    pub fn is_empty(self) -> bool {
        false
    }

    /// The network family that reads it (and the blob's model kind).
    #[must_use]
    pub fn model_kind(self) -> firmware_core::policy::format::ModelKind {
        match self {
            Self::Compact => firmware_core::policy::format::ModelKind::Mlp,
            Self::Image => firmware_core::policy::format::ModelKind::Cnn,
        }
    }
}

/// The observation of `env` as the networks see it, into `out`.
pub fn observe_env(env: &Env, observation: ObsKind, norm: &Normaliser, out: &mut Vec<f32>) {
    out.clear();
    match observation {
        ObsKind::Compact => {
            let mut v = [0.0; OBS_DIM];
            env.observe_vector(&mut v);
            out.extend_from_slice(&v);
        }
        ObsKind::Image => {
            let mut img = Box::new([0.0; IMAGE_LEN]);
            env.render_image(&mut img);
            out.extend_from_slice(&img[..]);
        }
    }
    norm.apply(out);
}
