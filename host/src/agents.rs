//! Scripted agents for demonstrations, tests and benchmarks (not learned).

use crate::sim::scenario::Lane;
use crate::sim::World;

/// Keeps the nearest lane centre with a PD law and ignores every obstacle:
/// safe on an empty road, a crash waiting to happen in traffic, so a human
/// has something to correct.
#[must_use]
pub fn lane_keeper(w: &World) -> f64 {
    let y_ref = Lane::nearest(w.ego.y_m).centre_y_m();
    let steer_deg = (-(w.ego.y_m - y_ref) * 12.0 - w.ego.heading_rad.to_degrees() * 6.0).clamp(-135.0, 135.0);
    0.5 - steer_deg / 270.0
}

/// Holds the wheel straight (α = 0.5).
#[must_use]
pub fn straight(_w: &World) -> f64 {
    0.5
}
