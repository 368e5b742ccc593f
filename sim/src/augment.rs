//! Spawn augmentation of a training scenario: the speeds, lanes, kinds and
//! positions of its vehicles and the walk of its pedestrians drawn per episode.

use crate::rng::Rng;
use crate::scenario::{Lane, Scenario, VehicleKind};
use crate::{oracle, Env, Pedestrian, SimError, World};
use serde::{Deserialize, Serialize};

/// Spawn augmentation of a training scenario: the paper trains on scenario 0
/// alone, whose vehicles are parked and whose ego always drives at 5 m/s, so
/// a policy on the compact vector (which carries the ego's speed and the
/// obstacles' relative speeds) never sees the speeds of scenarios 1–5.
/// All zero: the scenario as written (the paper's protocol).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SpawnAugment {
    /// Probability of removing each obstacle vehicle.
    pub obstacle_dropout: f64,
    /// The ego's speed is drawn uniformly within ± this of the scenario's, m/s,
    /// and raised to the slowest that can still finish (at least
    /// [`MIN_AUGMENTED_SPEED_MPS`]).
    pub ego_speed_jitter_mps: f64,
    /// Each vehicle's speed gets a uniform draw in [0, this) added, m/s, kept
    /// at least [`MIN_OVERTAKE_SPEED_MPS`] below the ego's.
    pub traffic_speed_mps: f64,
    /// Probability of moving each vehicle to the other lane.
    pub lane_flip: f64,
    /// Probability of turning each vehicle into a motorcycle or a bus (one
    /// of the two, evenly), keeping its centre.
    pub kind_swap: f64,
    /// Each pedestrian's walking speed uniform within ± this of the
    /// scenario's (at least [`MIN_PED_SPEED_MPS`]), m/s.
    pub ped_speed_jitter_mps: f64,
    /// Each pedestrian's trigger distance uniform within ± this of the
    /// scenario's (at least [`MIN_PED_TRIGGER_M`]), m.
    pub ped_trigger_jitter_m: f64,
    /// Each of the scenario's pedestrians appears with at least this
    /// probability (its own `probability` when higher), at a fresh draw of
    /// its departure point and side; 0: as the reset drew them.
    pub ped_presence: f64,
    /// Each vehicle's position along the road moves by a uniform draw
    /// within ± this, m, unless that would bring it within
    /// [`MIN_SPAWN_GAP_M`] of the ego's start or of another vehicle in its
    /// lane (then it stays where the scenario put it).
    pub position_jitter_m: f64,
    /// Keep only spawns the lane-choice oracle ([`crate::oracle`])
    /// solves: up to [`AUGMENT_DRAWS`] draws, then the scenario as written.
    pub solvable_only: bool,
}

/// The closest a jittered vehicle's centre comes to the ego's centre at the
/// start, or to another vehicle's centre in the same lane, m: two car
/// lengths and a gap, so that the first decision is not forced at once.
pub const MIN_SPAWN_GAP_M: f64 = 15.0;
/// Lowest ego speed an augmented spawn draws, m/s.
pub const MIN_AUGMENTED_SPEED_MPS: f64 = 3.0;
/// An augmented vehicle stays this much slower than the ego, m/s.
pub const MIN_OVERTAKE_SPEED_MPS: f64 = 2.0;
/// Share of the scenario's time limit within which an augmented spawn must
/// still let the ego reach the finish and pass every vehicle at its
/// constant speed (the rest is left for lane changes and slack).
pub const AUGMENT_TIME_SHARE: f64 = 0.75;
/// Slowest pedestrian an augmented spawn draws, m/s.
pub const MIN_PED_SPEED_MPS: f64 = 0.5;
/// Shortest pedestrian trigger distance an augmented spawn draws, m.
pub const MIN_PED_TRIGGER_M: f64 = 10.0;
/// Draws of an augmented spawn [`SpawnAugment::apply_env`] tries before it
/// falls back to the scenario as written (which the oracle test proves
/// solvable for every spawn). Measured on scenario 0 with the augmentation
/// of the defaults before pedestrian jitter (traffic + 4 m/s; seed 1, 300
/// spawns): the oracle solved 71 % of single draws, so 8 draws leave the
/// fallback about 10⁻⁴ of the episodes.
pub const AUGMENT_DRAWS: u32 = 8;
/// Oracle node budget per draw ([`crate::oracle::solve`]); a draw whose
/// search runs out of budget counts as unsolvable.
pub const AUGMENT_ORACLE_BUDGET: u32 = 5_000;
/// Length the ego must gain on a vehicle to pass it, beyond the start
/// distance of their centres: both bodies and a margin, m.
const PASS_MARGIN_M: f64 = 12.0;

impl SpawnAugment {
    /// Whether it changes anything.
    #[must_use]
    pub fn is_active(&self) -> bool {
        self.kind_swap > 0.0
            || self.ped_presence > 0.0
            || self.ped_speed_jitter_mps > 0.0
            || self.ped_trigger_jitter_m > 0.0
            || self.obstacle_dropout > 0.0
            || self.ego_speed_jitter_mps > 0.0
            || self.traffic_speed_mps > 0.0
            || self.lane_flip > 0.0
            || self.position_jitter_m > 0.0
    }

    /// Augments the episode `env` was just reset to (seed `seed`): draws
    /// [`Self::apply`] until the oracle solves the spawn if
    /// [`Self::solvable_only`] (an episode no steering can pass teaches the
    /// critic that crashing is unavoidable; with the augmentation of the
    /// defaults before pedestrian jitter, 29 % of the training spawns had no
    /// plan). Returns the draws used
    /// (0: the scenario as written was kept).
    ///
    /// # Errors
    /// A simulator error while the oracle steps its clones.
    pub fn apply_env(&self, env: &mut Env, seed: u64) -> Result<u32, SimError> {
        if !self.is_active() {
            return Ok(0);
        }
        let written = env.world().clone();
        let draws = if self.solvable_only { AUGMENT_DRAWS } else { 1 };
        for d in 0..draws {
            let mut w = written.clone();
            self.apply(&mut w, env.scenario(), seed ^ u64::from(d).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            env.set_world(w);
            if !self.solvable_only || oracle::solve(env, AUGMENT_ORACLE_BUDGET)?.is_solved() {
                return Ok(d + 1);
            }
        }
        env.set_world(written);
        Ok(0)
    }

    /// Applies the augmentation to the world of a freshly reset episode of
    /// `scenario` (deterministic in `seed`). The draws keep the episode
    /// passable: the ego stays fast enough to reach the finish, and each
    /// vehicle slow enough to be passed, within [`AUGMENT_TIME_SHARE`] of
    /// the time limit (an episode that cannot succeed teaches nothing about
    /// succeeding, and a time limit is a truncation, not a failure).
    pub fn apply(&self, w: &mut World, scenario: &Scenario, seed: u64) {
        if !self.is_active() {
            return;
        }
        let t_s = AUGMENT_TIME_SHARE * scenario.episode.time_limit_s;
        let mut rng = Rng::substream(seed, 0x4452_4f50);
        let p = self.obstacle_dropout.clamp(0.0, 1.0);
        if p > 0.0 {
            w.vehicles.retain(|_| !rng.chance(p));
        }
        if self.position_jitter_m > 0.0 {
            // A substream of its own, drawn before the speeds below (whose
            // passability cap depends on where each vehicle starts).
            let mut xrng = Rng::substream(seed, 0x504f_5358);
            let j = self.position_jitter_m;
            for i in 0..w.vehicles.len() {
                let x = w.vehicles[i].body.x_m + xrng.range(-j, j);
                let y = w.vehicles[i].body.y_m;
                let clear = (x - w.ego.x_m) >= MIN_SPAWN_GAP_M
                    && w.vehicles.iter().enumerate().all(|(k, o)| {
                        k == i
                            || Lane::nearest(o.body.y_m) != Lane::nearest(y)
                            || (o.body.x_m - x).abs() >= MIN_SPAWN_GAP_M
                    });
                if clear {
                    w.vehicles[i].body.x_m = x;
                }
            }
        }
        if self.ego_speed_jitter_mps > 0.0 {
            let j = self.ego_speed_jitter_mps;
            let to_finish_m = scenario.episode.finish_x_m - w.ego.x_m + PASS_MARGIN_M;
            let slowest = (to_finish_m / t_s).max(MIN_AUGMENTED_SPEED_MPS);
            w.ego.speed_mps = (w.ego.speed_mps + rng.range(-j, j)).max(slowest);
        }
        if self.kind_swap > 0.0 {
            // A substream of its own (the draws above and below unchanged).
            let mut krng = Rng::substream(seed, 0x4b49_4e44);
            for v in &mut w.vehicles {
                if krng.chance(self.kind_swap.clamp(0.0, 1.0)) {
                    v.kind = if krng.chance(0.5) { VehicleKind::Motorcycle } else { VehicleKind::Bus };
                    let (length_m, width_m) = v.kind.size_m();
                    v.body.half_length_m = length_m / 2.0;
                    v.body.half_width_m = width_m / 2.0;
                }
            }
        }
        if self.traffic_speed_mps > 0.0 {
            let v_ego = w.ego.speed_mps;
            let car_m = VehicleKind::Car.size_m().0;
            for v in &mut w.vehicles {
                // Passing it must take at most t_s: v ≤ v_ego − gain / t_s
                // (a bus is longer to pass than the car the margin assumes).
                let longer_m = (2.0 * v.body.half_length_m - car_m).max(0.0);
                let gain_m = (v.body.x_m - w.ego.x_m).max(0.0) + PASS_MARGIN_M + longer_m;
                let cap = (v_ego - MIN_OVERTAKE_SPEED_MPS).min(v_ego - gain_m / t_s).max(0.0);
                let drawn = v.speed_mps + rng.range(0.0, self.traffic_speed_mps);
                v.speed_mps = drawn.min(cap);
            }
        }
        if self.ped_presence > 0.0 {
            // A substream of its own, drawn before the jitter below so that
            // a redrawn pedestrian is jittered like any other.
            let mut arng = Rng::substream(seed, 0x5052_4553);
            let floor = self.ped_presence.clamp(0.0, 1.0);
            w.pedestrians.clear();
            for spec in &scenario.pedestrians {
                w.pedestrians.extend(Pedestrian::draw(spec, spec.probability.max(floor), true, &mut arng));
            }
        }
        if self.ped_speed_jitter_mps > 0.0 || self.ped_trigger_jitter_m > 0.0 {
            // A substream of its own: runs without pedestrian jitter draw the
            // same vehicles as before it existed.
            let mut prng = Rng::substream(seed, 0x5045_4453);
            let (j, t) = (self.ped_speed_jitter_mps, self.ped_trigger_jitter_m);
            for p in &mut w.pedestrians {
                let speed = (p.vy_mps.abs() + prng.range(-j, j)).max(MIN_PED_SPEED_MPS);
                p.vy_mps = speed.copysign(p.vy_mps);
                p.trigger_distance_m = (p.trigger_distance_m + prng.range(-t, t)).max(MIN_PED_TRIGGER_M);
            }
        }
        if self.lane_flip > 0.0 {
            for v in &mut w.vehicles {
                if rng.chance(self.lane_flip.clamp(0.0, 1.0)) {
                    v.body.y_m = -v.body.y_m;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spawn_augment_draws_speeds_within_bounds_deterministically() {
        let sc = crate::scenario::Scenario::built_in(0).unwrap();
        let mut env = Env::new(sc.clone(), crate::SimConfig::default()).unwrap();
        let aug = SpawnAugment { ego_speed_jitter_mps: 5.0, traffic_speed_mps: 8.0, ..SpawnAugment::default() };
        let mut speeds = Vec::new();
        for seed in 0..50 {
            env.reset(seed);
            let mut w = env.world().clone();
            aug.apply(&mut w, &sc, seed);
            // Fast enough to finish within 75 % of the 40 s limit:
            // (130 m + 12 m) / 30 s = 4.73 m/s.
            assert!((4.73..=10.0).contains(&w.ego.speed_mps), "{}", w.ego.speed_mps);
            for v in &w.vehicles {
                assert!(v.speed_mps >= 0.0 && v.speed_mps <= w.ego.speed_mps - MIN_OVERTAKE_SPEED_MPS + 1e-12);
                let pass_s = (v.body.x_m - w.ego.x_m + 12.0) / (w.ego.speed_mps - v.speed_mps);
                assert!(pass_s <= 30.0 + 1e-9, "passing the vehicle at {} m takes {pass_s} s", v.body.x_m);
            }
            env.reset(seed);
            let mut again = env.world().clone();
            aug.apply(&mut again, &sc, seed);
            assert_eq!(again, w, "same seed, same spawn");
            speeds.push(w.ego.speed_mps);
        }
        let (lo, hi) = speeds.iter().fold((f64::MAX, f64::MIN), |(a, b), &s| (a.min(s), b.max(s)));
        assert!(lo < 5.5 && hi > 9.0, "the draws cover the range: {lo}..{hi}");
        // A spawn as reset and as `aug` changes it.
        let mut spawn = |aug: &SpawnAugment, seed: u64| {
            env.reset(seed);
            let before = env.world().clone();
            let mut after = before.clone();
            aug.apply(&mut after, &sc, seed);
            (before, after)
        };
        // Lane flips move vehicles across the centre line, some and not all.
        let flip = SpawnAugment { lane_flip: 0.5, ..SpawnAugment::default() };
        let mut flipped = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&flip, seed);
            for (a, b) in before.vehicles.iter().zip(&after.vehicles) {
                assert!(b.body.y_m == a.body.y_m || b.body.y_m == -a.body.y_m);
                flipped += usize::from(b.body.y_m != a.body.y_m);
            }
        }
        assert!((10..50).contains(&flipped), "{flipped} of 60 vehicles flipped");
        // Kind swaps: motorcycles and buses of their own footprints, some
        // vehicles and not all; a bus stays passable.
        let swap = SpawnAugment {
            kind_swap: 0.5,
            ego_speed_jitter_mps: 5.0,
            traffic_speed_mps: 8.0,
            ..SpawnAugment::default()
        };
        let (mut motorcycles, mut buses) = (0, 0);
        for seed in 0..20 {
            let (_, w) = spawn(&swap, seed);
            for v in &w.vehicles {
                let (l, wd) = v.kind.size_m();
                assert_eq!((2.0 * v.body.half_length_m, 2.0 * v.body.half_width_m), (l, wd));
                motorcycles += usize::from(v.kind == VehicleKind::Motorcycle);
                buses += usize::from(v.kind == VehicleKind::Bus);
                let gain = v.body.x_m - w.ego.x_m + 12.0 + (l - 4.8).max(0.0);
                assert!(gain / (w.ego.speed_mps - v.speed_mps) <= 30.0 + 1e-9, "{:?} at {} m", v.kind, v.body.x_m);
            }
        }
        assert!(
            motorcycles > 5 && buses > 5 && motorcycles + buses < 50,
            "{motorcycles} motorcycles, {buses} buses of 60"
        );
        // Pedestrian jitter: speeds and triggers within their ranges, the
        // walking direction kept.
        let peds = SpawnAugment { ped_speed_jitter_mps: 1.2, ped_trigger_jitter_m: 7.0, ..SpawnAugment::default() };
        let mut seen = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&peds, seed);
            assert_eq!(after.vehicles, before.vehicles);
            for (a, b) in before.pedestrians.iter().zip(&after.pedestrians) {
                assert_eq!(a.vy_mps.signum(), b.vy_mps.signum());
                assert!((0.5..=2.5).contains(&b.vy_mps.abs()), "{}", b.vy_mps);
                assert!((15.0..=29.0).contains(&b.trigger_distance_m), "{}", b.trigger_distance_m);
                seen += usize::from(b.vy_mps != a.vy_mps);
            }
        }
        assert!(seen > 5, "{seen} pedestrians changed");
        // Position jitter: along the road only, within the range, most
        // vehicles moved, and none closer than the minimum gap to the ego's
        // start or to another vehicle in its lane.
        let shift = SpawnAugment { position_jitter_m: 10.0, ..SpawnAugment::default() };
        let mut moved = 0;
        for seed in 0..20 {
            let (before, after) = spawn(&shift, seed);
            assert_eq!(after.pedestrians, before.pedestrians);
            for (a, b) in before.vehicles.iter().zip(&after.vehicles) {
                assert_eq!((a.body.y_m, a.speed_mps), (b.body.y_m, b.speed_mps));
                assert!((b.body.x_m - a.body.x_m).abs() <= 10.0);
                assert!(b.body.x_m - after.ego.x_m >= MIN_SPAWN_GAP_M || b.body.x_m == a.body.x_m);
                moved += usize::from(b.body.x_m != a.body.x_m);
            }
            for (i, a) in after.vehicles.iter().enumerate() {
                for b in after.vehicles.iter().skip(i + 1) {
                    let same_lane = (a.body.y_m - b.body.y_m).abs() <= 1.0;
                    assert!(!same_lane || (a.body.x_m - b.body.x_m).abs() >= MIN_SPAWN_GAP_M, "seed {seed}");
                }
            }
        }
        assert!(moved > 40, "{moved} of 60 vehicles moved");
        // Pedestrian presence 1: both of scenario 0's pedestrians (each
        // present in half the spawns as written) in every spawn, inside
        // their departure areas, with the scenario's speed and trigger.
        let all = SpawnAugment { ped_presence: 1.0, ..SpawnAugment::default() };
        let (mut written, mut moved) = (0, 0);
        for seed in 0..20 {
            let (before, after) = spawn(&all, seed);
            written += before.pedestrians.len();
            assert_eq!(after.vehicles, before.vehicles);
            assert_eq!(after.pedestrians.len(), sc.pedestrians.len(), "seed {seed}");
            for (p, spec) in after.pedestrians.iter().zip(&sc.pedestrians) {
                assert!((spec.x_min_m..=spec.x_max_m).contains(&p.body.x_m), "{}", p.body.x_m);
                assert!((p.vy_mps.abs() - spec.speed_mps).abs() < 1e-12);
                assert_eq!(p.trigger_distance_m, spec.trigger_distance_m);
                assert_eq!(p.phase, crate::PedPhase::Waiting);
            }
            moved += usize::from(
                after.pedestrians.first().map(|p| p.body.x_m) != before.pedestrians.first().map(|p| p.body.x_m),
            );
        }
        assert!(written < 30 && moved > 10, "{written} pedestrians as written in 20 spawns, {moved} redrawn");
        // Nothing set: the scenario as written.
        let (before, after) = spawn(&SpawnAugment::default(), 7);
        assert_eq!(after, before);
    }

    #[test]
    fn solvable_only_keeps_spawns_the_oracle_solves() {
        let sc = Scenario::built_in(0).unwrap();
        let mut env = Env::new(sc, crate::SimConfig::default()).unwrap();
        let any = SpawnAugment {
            ego_speed_jitter_mps: 5.0,
            traffic_speed_mps: 4.0,
            lane_flip: 0.3,
            ..SpawnAugment::default()
        };
        let solvable = SpawnAugment { solvable_only: true, ..any };
        let (mut redrawn, mut unsolved_first) = (0, 0);
        for seed in 0..30 {
            env.reset(seed);
            assert_eq!(any.apply_env(&mut env, seed).unwrap(), 1, "without the filter one draw");
            let first = env.world().clone();
            if !oracle::solve(&env, AUGMENT_ORACLE_BUDGET).unwrap().is_solved() {
                unsolved_first += 1;
            }
            env.reset(seed);
            let draws = solvable.apply_env(&mut env, seed).unwrap();
            assert!(oracle::solve(&env, AUGMENT_ORACLE_BUDGET).unwrap().is_solved());
            if draws == 1 {
                assert_eq!(env.world(), &first, "a solvable first draw is kept as drawn");
            } else {
                redrawn += 1;
            }
            let kept = env.world().clone();
            env.reset(seed);
            solvable.apply_env(&mut env, seed).unwrap();
            assert_eq!(env.world(), &kept, "same seed, same spawn");
        }
        // The filter acts: some first draws are unsolvable and were redrawn.
        assert!(unsolved_first > 0 && redrawn == unsolved_first, "{unsolved_first} unsolved, {redrawn} redrawn");
    }
}
