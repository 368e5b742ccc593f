//! Does a reward pay for succeeding? An audit of the objective itself.
//!
//! TD3 maximises the discounted return E[Σ γ^k r_{t+k}]; if failing soon
//! returns more than driving on to the goal, a learner that gets it right
//! learns to fail, whatever the method, the network or the human guidance.
//! The audit measures this without training: on randomised spawns it
//! replays the oracle's successful plan ([`crate::oracle`]) and, from every
//! state along that drive, compares the discounted return of driving on
//! with the best return among [`FAIL_STEER_LEVELS`] constant handwheel
//! positions held until the episode fails (a collision or leaving the
//! road, [`Outcome::is_failure`]; a constant steer that succeeds or runs
//! out of time is not one).
//!
//! The oracle's drive is one successful drive, not the reward-optimal one,
//! so "failing pays more" is measured against it: a lower bound on what
//! succeeding is worth. The other direction is not a bound either way: a
//! failure found by constant steering is one failure among many.
//! γ and the reward are what the audit depends on; n-step targets, the
//! network and the method only change how the same objective is estimated.

use crate::oracle::{replay, solve, Verdict};
use crate::scenario::Lane;
use crate::{Env, Outcome, SimError};

/// Constant handwheel positions tried from each state: α = 0, 1/20, …, 1
/// (the wheel hard right to hard left in 13.5° steps).
pub const FAIL_STEER_LEVELS: u32 = 21;

/// Σ γ^k r_k of `rewards`, first to last.
#[must_use]
pub fn discounted(rewards: &[f64], gamma: f64) -> f64 {
    rewards.iter().rev().fold(0.0, |acc, r| r + gamma * acc)
}

/// What the audit found on one spawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpawnAudit {
    /// The discounted return of the oracle's drive from the spawn.
    pub drive_return: f64,
    /// The best discounted return of a constant steer that fails, from the
    /// spawn.
    pub failure_return: f64,
    /// States along the drive (the spawn and every step before the goal).
    pub states: u32,
    /// Those of them from which a constant steer that fails returns more
    /// than driving on.
    pub failure_pays: u32,
}

/// The best discounted return of a constant steer held from `env` until the
/// episode fails; `None` if every level succeeds or runs out of time.
fn best_failure(env: &Env, gamma: f64) -> Result<Option<f64>, SimError> {
    let mut best: Option<f64> = None;
    let mut rewards = Vec::new();
    for level in 0..FAIL_STEER_LEVELS {
        let alpha = f64::from(level) / f64::from(FAIL_STEER_LEVELS - 1);
        let mut e = env.clone();
        rewards.clear();
        let outcome = loop {
            let s = e.step(alpha)?;
            rewards.push(s.reward);
            if s.terminated || s.truncated {
                break s.info.outcome;
            }
        };
        if outcome.is_some_and(Outcome::is_failure) {
            let g = discounted(&rewards, gamma);
            best = Some(best.map_or(g, |b| b.max(g)));
        }
    }
    Ok(best)
}

/// Audits the episode `env` is in along `plan` (a plan the oracle found for
/// it), under `env`'s reward and `gamma`. `None` if the plan does not
/// replay to success.
///
/// # Errors
/// A simulator error while stepping.
pub fn audit_plan(env: &Env, plan: &[Lane], gamma: f64) -> Result<Option<SpawnAudit>, SimError> {
    // The state before each step: the spawn, then every state the drive
    // goes on from.
    let mut states = vec![env.clone()];
    let mut rewards = Vec::new();
    let outcome = replay(&mut env.clone(), plan, |e, s| {
        rewards.push(s.reward);
        if !(s.terminated || s.truncated) {
            states.push(e.clone());
        }
    })?;
    if outcome != Some(Outcome::Success) {
        return Ok(None);
    }
    let mut a = SpawnAudit { drive_return: 0.0, failure_return: f64::NEG_INFINITY, states: 0, failure_pays: 0 };
    for (t, state) in states.iter().enumerate() {
        let drive = discounted(rewards.get(t..).unwrap_or_default(), gamma);
        let failure = best_failure(state, gamma)?;
        if t == 0 {
            a.drive_return = drive;
            a.failure_return = failure.unwrap_or(f64::NEG_INFINITY);
        }
        a.states += 1;
        if failure.is_some_and(|f| f > drive) {
            a.failure_pays += 1;
        }
    }
    Ok(Some(a))
}

/// The audit over randomised spawns of one scenario.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RewardAudit {
    /// Spawns tried.
    pub spawns: u32,
    /// Spawns the oracle solved (the others are not audited).
    pub audited: u32,
    /// Mean over audited spawns of the drive's return from the spawn.
    pub drive_return: f64,
    /// Mean over audited spawns of the best failing steer's return from the
    /// spawn.
    pub failure_return: f64,
    /// Spawns from which failing pays more than the drive.
    pub spawns_failure_pays: u32,
    /// States along the audited drives.
    pub states: u32,
    /// Those from which failing pays more than driving on.
    pub failure_pays: u32,
}

impl RewardAudit {
    /// The share of the states along the drives from which failing pays
    /// more (0 if none was audited).
    #[must_use]
    pub fn failure_pays_share(&self) -> f64 {
        if self.states == 0 {
            0.0
        } else {
            f64::from(self.failure_pays) / f64::from(self.states)
        }
    }
}

/// Audits `spawns` randomised spawns (seeds `seed0..`) of the scenario `env`
/// holds, under its reward and `gamma`, the oracle searching with `budget`.
///
/// # Errors
/// A simulator error.
pub fn audit(env: &mut Env, gamma: f64, seed0: u64, spawns: u32, budget: u32) -> Result<RewardAudit, SimError> {
    let mut r = RewardAudit { spawns, ..RewardAudit::default() };
    let (mut drive_sum, mut failure_sum) = (0.0, 0.0);
    for k in 0..u64::from(spawns) {
        env.reset(seed0.wrapping_add(k));
        let Verdict::Solved(plan) = solve(env, budget)? else { continue };
        let Some(a) = audit_plan(env, &plan, gamma)? else { continue };
        r.audited += 1;
        drive_sum += a.drive_return;
        failure_sum += a.failure_return;
        r.spawns_failure_pays += u32::from(a.failure_return > a.drive_return);
        r.states += a.states;
        r.failure_pays += a.failure_pays;
    }
    if r.audited > 0 {
        r.drive_return = drive_sum / f64::from(r.audited);
        r.failure_return = failure_sum / f64::from(r.audited);
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reward::RewardConfig;
    use crate::scenario::Scenario;
    use crate::SimConfig;

    #[test]
    fn discounting_weights_later_rewards_by_powers_of_gamma() {
        assert_eq!(discounted(&[1.0, 2.0, 4.0], 0.5), 1.0 + 0.5 * 2.0 + 0.25 * 4.0);
        assert_eq!(discounted(&[], 0.9), 0.0);
    }

    /// Eq. 14 with the authors' weights and no survival reward, under the
    /// paper's γ = 0.95: from most states of a successful drive through
    /// scenario 0 some failing steer returns more (every step costs ≥ 0.62
    /// in a lane, the failure only 10, discounted), from the spawn too.
    /// (`hugdrl_rl::config`'s tests audit the trainer's defaults.)
    #[test]
    fn the_printed_reward_pays_for_failing() {
        let printed = SimConfig { reward: RewardConfig::default(), ..SimConfig::default() };
        let mut env = Env::new(Scenario::built_in(0).unwrap(), printed).unwrap();
        let a = audit(&mut env, 0.95, 0, 3, crate::oracle::DEFAULT_BUDGET).unwrap();
        assert_eq!((a.spawns, a.audited, a.spawns_failure_pays), (3, 3, 3), "{a:?}");
        assert!(a.failure_pays_share() > 0.5, "{a:?}");
        assert!(a.failure_return > a.drive_return, "{a:?}");
    }
}
