//! The per-episode log: one row of `episodes.csv` per training episode.

use crate::env::EpisodeMetrics;
use serde::{Deserialize, Serialize};

/// One row of `episodes.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Episode index k.
    pub episode: u64,
    /// Environment steps so far (all episodes).
    pub total_steps: u64,
    /// Episode metrics.
    pub metrics: EpisodeMetrics,
    /// A human took part in this episode.
    pub human_available: bool,
    /// Mean ω_I over the episode's actor updates.
    pub omega_mean: f32,
    /// Largest ω_I.
    pub omega_max: f32,
    /// Mean critic loss.
    pub critic_loss: f32,
    /// Mean actor loss.
    pub actor_loss: f32,
    /// Exploration σ at the episode's end.
    pub explore_sd: f32,
}

impl EpisodeLog {
    /// The CSV header.
    pub const HEADER: &'static str = "episode,total_steps,reward,length,success,outcome,human_available,human_steps,\
takeovers,intervention_rate,omega_mean,omega_max,critic_loss,actor_loss,explore_sd,mean_abs_yaw_rate_rps,mean_abs_lat_acc_mps2";

    /// One CSV line.
    #[must_use]
    pub fn csv(&self) -> String {
        let m = &self.metrics;
        let outcome = m.outcome.map_or("none".to_string(), |o| format!("{o:?}"));
        format!(
            "{},{},{:.5},{},{},{},{},{},{},{:.4},{:.5},{:.5},{:.6},{:.6},{:.5},{:.5},{:.5}",
            self.episode,
            self.total_steps,
            m.reward,
            m.length,
            u8::from(m.success),
            outcome,
            u8::from(self.human_available),
            m.human_steps,
            m.takeovers,
            f64::from(m.human_steps) / f64::from(m.length.max(1)),
            self.omega_mean,
            self.omega_max,
            self.critic_loss,
            self.actor_loss,
            self.explore_sd,
            m.mean_abs_yaw_rate_rps,
            m.mean_abs_lat_acc_mps2,
        )
    }
}
