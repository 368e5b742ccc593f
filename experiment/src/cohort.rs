//! A cohort: N simulated participants drawn reproducibly from the
//! population of the paper's participants. Each participant's seed fixes
//! their parameters (gain error, lane bias, reaction time, hand rate, drawn
//! by `ParticipantParams::draw`) and their moment-to-moment randomness, and
//! is the run seed of every arm they take part in: the same person, the
//! same spawns and the same initial networks under each method, the paper's
//! within-subject design.

use crate::ExperimentError;
use hugdrl_sim::human::{participant_seed, ParticipantParams, Proficiency, Qualification};
use hugdrl_sim::rng::Rng;
use serde::{Deserialize, Serialize};

/// One participant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Participant {
    /// Index in the cohort, from 0.
    pub index: u32,
    /// Run seed (the participant's own seed is derived from it).
    pub seed: u64,
    /// Proficiency.
    pub proficiency: Proficiency,
    /// Qualification.
    pub qualification: Qualification,
}

impl Participant {
    /// Their drawn parameters.
    #[must_use]
    pub fn params(&self) -> ParticipantParams {
        ParticipantParams::draw(self.proficiency, self.qualification, participant_seed(self.seed))
    }
}

/// A cohort.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cohort {
    /// `--cohort-seed`.
    pub seed: u64,
    /// The participants.
    pub participants: Vec<Participant>,
}

impl Cohort {
    /// `n` participants of one profile from `seed`.
    ///
    /// # Errors
    /// `n` = 0.
    pub fn draw(n: u32, seed: u64, profile: (Proficiency, Qualification)) -> Result<Self, ExperimentError> {
        if n == 0 {
            return Err(ExperimentError::EmptyCohort);
        }
        let participants = (0..n)
            .map(|index| Participant {
                index,
                seed: Rng::substream(seed, 0x434f_484f_0000 ^ u64::from(index)).next_u64(),
                proficiency: profile.0,
                qualification: profile.1,
            })
            .collect();
        Ok(Self { seed, participants })
    }
}
