//! A lane-choice oracle: does a spawn of a scenario have a solution at all?
//!
//! The ego drives at constant speed and may only steer, so whether a layout
//! of vehicles and pedestrians can be passed at all depends on where they
//! are. A scenario whose spawns cannot be solved measures nothing, so the
//! built-in scenarios are checked with this oracle (`hugdrl sim check`, and
//! a test that requires every randomised spawn of scenarios 0–5 to be
//! solvable).
//!
//! The oracle searches plans made of lane choices held for
//! [`DECISION_S`] each, driven by a pure-pursuit controller aimed at the
//! chosen lane's centre ([`lane_angle_deg`]), depth first and keeping the
//! current lane first, on clones of the environment, which is deterministic.
//! A plan it finds is a witness that the spawn is solvable; "not found" within
//! the node budget means no plan of this family exists or is too rare to find.

use super::scenario::Lane;
use super::{Env, Outcome, SimError, Step};

/// How long each lane choice of a plan is held, s.
pub const DECISION_S: f64 = 0.5;
/// Preview time of the oracle's pure-pursuit controller, s (the proficient
/// participant's 1.6 s is gentler; a shorter preview changes lanes faster).
pub const PREVIEW_S: f64 = 1.2;
/// Shortest preview distance, m.
pub const MIN_PREVIEW_M: f64 = 8.0;
/// Largest bearing of the preview point, degrees.
pub const MAX_BEARING_DEG: f64 = 25.0;
/// Default node budget (plan segments simulated) per spawn.
pub const DEFAULT_BUDGET: u32 = 20_000;

/// What the oracle found for one spawn.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// A plan that succeeds: the lane held in each decision period.
    Solved(Vec<Lane>),
    /// Every plan of the family fails.
    Unsolvable,
    /// The budget ran out before a plan was found.
    Unknown,
}

impl Verdict {
    /// Whether a plan was found.
    #[must_use]
    pub fn is_solved(&self) -> bool {
        matches!(self, Self::Solved(_))
    }
}

/// Handwheel angle (degrees, positive left) of the oracle's pure-pursuit
/// controller aimed at the centre of `lane`.
#[must_use]
pub fn lane_angle_deg(env: &Env, lane: Lane) -> f64 {
    let e = env.world().ego;
    let p = env.config().vehicle;
    let d = (e.speed_mps * PREVIEW_S).max(MIN_PREVIEW_M);
    let delta = p.pursuit_wheel_angle_rad(&e, lane.centre_y_m(), d, MAX_BEARING_DEG.to_radians());
    (delta.to_degrees() * p.steering_ratio).clamp(-135.0, 135.0)
}

/// Control steps each lane choice of a plan is held ([`DECISION_S`]).
#[must_use]
pub fn decision_steps(env: &Env) -> u32 {
    (DECISION_S / env.dt_s()).round().max(1.0) as u32
}

/// α of the oracle's controller aimed at the centre of `lane`, on the
/// wheel's int8 grid as the ECU commands it.
#[must_use]
pub fn lane_alpha(env: &Env, lane: Lane) -> f64 {
    f64::from(firmware_core::units::alpha_from_angle_deg(lane_angle_deg(env, lane) as f32))
}

/// Drives `plan` (from [`solve`]) in `env`, calling `each` with the state
/// after every step and the step; the outcome where the episode ends, or
/// `None` if the plan ends first.
///
/// # Errors
/// A simulator error while stepping.
pub fn replay(env: &mut Env, plan: &[Lane], mut each: impl FnMut(&Env, &Step)) -> Result<Option<Outcome>, SimError> {
    let steps = decision_steps(env);
    for &lane in plan {
        for _ in 0..steps {
            let s = env.step(lane_alpha(env, lane))?;
            each(env, &s);
            if s.terminated || s.truncated {
                return Ok(s.info.outcome);
            }
        }
    }
    Ok(None)
}

/// Searches a plan for the episode `env` is in (from its current state).
///
/// # Errors
/// A simulator error while stepping a clone.
pub fn solve(env: &Env, budget: u32) -> Result<Verdict, SimError> {
    let steps = decision_steps(env);
    let start = Lane::nearest(env.world().ego.y_m);
    let mut left = budget;
    let mut plan = Vec::new();
    if search(env, start, steps, &mut left, &mut plan)? {
        Ok(Verdict::Solved(plan))
    } else if left == 0 {
        Ok(Verdict::Unknown)
    } else {
        Ok(Verdict::Unsolvable)
    }
}

fn search(env: &Env, lane: Lane, steps: u32, budget: &mut u32, plan: &mut Vec<Lane>) -> Result<bool, SimError> {
    let other = match lane {
        Lane::Right => Lane::Left,
        Lane::Left => Lane::Right,
    };
    for choice in [lane, other] {
        if *budget == 0 {
            return Ok(false);
        }
        *budget -= 1;
        let mut e = env.clone();
        let mut outcome = None;
        for _ in 0..steps {
            let s = e.step(lane_alpha(&e, choice))?;
            if let Some(o) = s.info.outcome {
                outcome = Some(o);
                break;
            }
        }
        plan.push(choice);
        match outcome {
            Some(Outcome::Success) => return Ok(true),
            Some(_) => {}
            None => {
                if search(&e, choice, steps, budget, plan)? {
                    return Ok(true);
                }
            }
        }
        plan.pop();
    }
    Ok(false)
}

/// Oracle results over randomised spawns of one scenario.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Feasibility {
    /// Spawns checked.
    pub spawns: u32,
    /// Spawns with a plan found.
    pub solved: u32,
    /// Spawns proven unsolvable within the plan family.
    pub unsolvable: u32,
    /// Spawns where the budget ran out.
    pub unknown: u32,
}

/// Runs the oracle on `spawns` randomised spawns (seeds `seed0..`).
///
/// # Errors
/// A simulator error.
pub fn feasibility(env: &mut Env, seed0: u64, spawns: u32, budget: u32) -> Result<Feasibility, SimError> {
    let mut f = Feasibility { spawns, ..Feasibility::default() };
    for k in 0..u64::from(spawns) {
        env.reset(seed0.wrapping_add(k));
        match solve(env, budget)? {
            Verdict::Solved(_) => f.solved += 1,
            Verdict::Unsolvable => f.unsolvable += 1,
            Verdict::Unknown => f.unknown += 1,
        }
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::SimConfig;

    /// Every randomised spawn of every built-in scenario can be solved by
    /// steering alone: a test scenario that cannot be passed measures
    /// nothing (before this check, scenarios 2, 4 and 5 had 30–50 %
    /// unsolvable spawns).
    #[test]
    fn every_built_in_spawn_is_solvable() {
        for s in 0..6 {
            let mut env = Env::new(Scenario::built_in(s).unwrap(), SimConfig::default()).unwrap();
            let f = feasibility(&mut env, 1000, 24, DEFAULT_BUDGET).unwrap();
            assert_eq!(f.solved, f.spawns, "scenario {s}: {f:?}");
        }
    }

    /// The oracle does report an impossible layout: two parked cars side by
    /// side block both lanes.
    #[test]
    fn a_blocked_road_is_unsolvable() {
        let mut sc = Scenario::built_in(0).unwrap();
        sc.pedestrians.clear();
        let mut blocker = sc.vehicles[0].clone();
        blocker.lane = Lane::Left;
        blocker.x_jitter_m = 0.0;
        sc.vehicles[0].x_jitter_m = 0.0;
        sc.vehicles.push(blocker);
        let mut env = Env::new(sc, SimConfig::default()).unwrap();
        env.reset(3);
        assert_eq!(solve(&env, DEFAULT_BUDGET).unwrap(), Verdict::Unsolvable);
    }

    /// A witness plan replays to success.
    #[test]
    fn a_found_plan_replays_to_success() {
        let mut env = Env::new(Scenario::built_in(0).unwrap(), SimConfig::default()).unwrap();
        env.reset(5);
        let Verdict::Solved(plan) = solve(&env, DEFAULT_BUDGET).unwrap() else { panic!("scenario 0 unsolved") };
        assert!(plan.contains(&Lane::Left), "scenario 0 needs the left lane");
        assert_eq!(replay(&mut env, &plan, |_, _| {}).unwrap(), Some(Outcome::Success));
    }
}
