//! Oriented rectangles in the road plane and their intersection.
//!
//! Road frame: x forward along the road (m), y to the left (m), heading ψ
//! counter-clockwise from +x (rad).

use crate::math as M;
/// An oriented rectangle: centre, heading, half extents.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Obb {
    /// Centre x, m.
    pub x_m: f64,
    /// Centre y, m.
    pub y_m: f64,
    /// Heading, rad.
    pub heading_rad: f64,
    /// Half length (along the heading), m.
    pub half_length_m: f64,
    /// Half width, m.
    pub half_width_m: f64,
}

impl Obb {
    /// The four corners, counter-clockwise from front-left.
    #[must_use]
    pub fn corners(&self) -> [(f64, f64); 4] {
        let (s, c) = M::sin_cos(self.heading_rad);
        let (l, w) = (self.half_length_m, self.half_width_m);
        let p = |a: f64, b: f64| (self.x_m + a * c - b * s, self.y_m + a * s + b * c);
        [p(l, w), p(-l, w), p(-l, -w), p(l, -w)]
    }

    /// Whether a point lies inside (or on the boundary).
    #[must_use]
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        let (s, c) = M::sin_cos(self.heading_rad);
        let (dx, dy) = (x_m - self.x_m, y_m - self.y_m);
        let a = dx * c + dy * s;
        let b = -dx * s + dy * c;
        a.abs() <= self.half_length_m && b.abs() <= self.half_width_m
    }

    /// Separating-axis test: whether two rectangles overlap (touching counts).
    #[must_use]
    pub fn intersects(&self, other: &Obb) -> bool {
        // Cheap reject on the bounding circles.
        // (`sqrt` is one instruction; `hypot` is a slow libm call.)
        let r1 = (self.half_length_m * self.half_length_m + self.half_width_m * self.half_width_m).sqrt();
        let r2 = (other.half_length_m * other.half_length_m + other.half_width_m * other.half_width_m).sqrt();
        let (dx, dy) = (other.x_m - self.x_m, other.y_m - self.y_m);
        if dx * dx + dy * dy > (r1 + r2) * (r1 + r2) {
            return false;
        }
        let a = self.corners();
        let b = other.corners();
        for heading in [self.heading_rad, other.heading_rad] {
            let (s, c) = M::sin_cos(heading);
            for (ax, ay) in [(c, s), (-s, c)] {
                let proj = |pts: &[(f64, f64); 4]| {
                    let mut lo = f64::INFINITY;
                    let mut hi = f64::NEG_INFINITY;
                    for &(x, y) in pts {
                        let d = x * ax + y * ay;
                        lo = lo.min(d);
                        hi = hi.max(d);
                    }
                    (lo, hi)
                };
                let (alo, ahi) = proj(&a);
                let (blo, bhi) = proj(&b);
                if ahi < blo || bhi < alo {
                    return false;
                }
            }
        }
        true
    }

    /// Smallest and largest x over the corners, m.
    #[must_use]
    pub fn x_extent(&self) -> (f64, f64) {
        let c = self.corners();
        c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(x, _)| (lo.min(x), hi.max(x)))
    }

    /// Smallest and largest y over the corners, m.
    #[must_use]
    pub fn y_extent(&self) -> (f64, f64) {
        let c = self.corners();
        c.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| (lo.min(y), hi.max(y)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn obb(x: f64, y: f64, h: f64, l: f64, w: f64) -> Obb {
        Obb { x_m: x, y_m: y, heading_rad: h, half_length_m: l, half_width_m: w }
    }

    #[test]
    fn axis_aligned_cases() {
        let a = obb(0.0, 0.0, 0.0, 2.0, 1.0);
        assert!(a.intersects(&obb(3.9, 0.0, 0.0, 2.0, 1.0)));
        assert!(!a.intersects(&obb(4.1, 0.0, 0.0, 2.0, 1.0)));
        assert!(!a.intersects(&obb(0.0, 2.1, 0.0, 2.0, 1.0)));
        // A rotated box whose corner pokes into a's side.
        assert!(a.intersects(&obb(0.0, 1.0 + 0.7, std::f64::consts::FRAC_PI_4, 1.0, 1.0)));
        assert!(!a.intersects(&obb(0.0, 1.0 + 1.5, std::f64::consts::FRAC_PI_4, 1.0, 1.0)));
    }

    proptest! {
        /// SAT agrees with a brute-force test on sampled points (any point of
        /// one inside the other implies intersection), it is symmetric, and it
        /// is invariant under a common rigid motion.
        #[test]
        fn sat_properties(x in -6.0..6.0_f64, y in -6.0..6.0_f64, h1 in -3.2..3.2_f64, h2 in -3.2..3.2_f64,
                          l1 in 0.2..3.0_f64, w1 in 0.2..1.5_f64, l2 in 0.2..3.0_f64, w2 in 0.2..1.5_f64,
                          tx in -50.0..50.0_f64, rot in -3.2..3.2_f64) {
            let a = obb(0.0, 0.0, h1, l1, w1);
            let b = obb(x, y, h2, l2, w2);
            let hit = a.intersects(&b);
            prop_assert_eq!(hit, b.intersects(&a));
            let mut sampled = false;
            for i in 0..=20 {
                for j in 0..=20 {
                    let (s, c) = M::sin_cos(b.heading_rad);
                    let u = (i as f64 / 10.0 - 1.0) * l2;
                    let v = (j as f64 / 10.0 - 1.0) * w2;
                    if a.contains(b.x_m + u * c - v * s, b.y_m + u * s + v * c) { sampled = true; }
                }
            }
            if sampled { prop_assert!(hit); }
            let (s, c) = M::sin_cos(rot);
            let m = |o: Obb| obb(o.x_m * c - o.y_m * s + tx, o.x_m * s + o.y_m * c, o.heading_rad + rot, o.half_length_m, o.half_width_m);
            prop_assert_eq!(m(a).intersects(&m(b)), hit);
        }
    }
}
