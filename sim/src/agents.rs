//! Scripted agents for demonstrations, tests and benchmarks (not learned).

use crate::scenario::Lane;
use crate::World;
use firmware_core::units::alpha_from_angle_deg_f64;

/// Keeps the nearest lane centre with a PD law and ignores every obstacle:
/// safe on an empty road, a crash waiting to happen in traffic, so a human
/// has something to correct.
#[must_use]
pub fn lane_keeper(w: &World) -> f64 {
    keep_lane(w, Lane::nearest(w.ego.y_m).centre_y_m())
}

/// Steers towards the line `y_ref` (m) with a PD law on the lateral offset
/// and the heading (12°/m, 6°/°), the wheel within ±135°.
#[must_use]
pub fn keep_lane(w: &World, y_ref: f64) -> f64 {
    let steer_deg = (-(w.ego.y_m - y_ref) * 12.0 - w.ego.heading_rad.to_degrees() * 6.0).clamp(-135.0, 135.0);
    alpha_from_angle_deg_f64(steer_deg)
}

/// Holds the wheel straight (α = 0.5).
#[must_use]
pub fn straight(_w: &World) -> f64 {
    0.5
}
