//! `hugdrl sim audit`: does a configuration's reward, under its γ, pay for
//! succeeding ([`hugdrl_sim::audit`])?

use anyhow::Result;
use clap::Args;
use hugdrl_experiment::protocol::Preset;
use hugdrl_rl::config::TrainConfig;
use hugdrl_sim::{audit, oracle, Env, SimConfig};
use std::path::PathBuf;

/// Spawns audited per scenario by default: a few seconds per scenario.
const DEFAULT_SPAWNS: u32 = 20;

#[derive(Args)]
pub struct AuditArgs {
    /// TOML file with a `TrainConfig` (a run's config.toml): its `reward`
    /// and `td3.gamma` are audited [default: the trainer's defaults]
    #[arg(long, conflicts_with = "preset")]
    config: Option<PathBuf>,
    /// An experiment preset's reward and γ instead
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// A scenario file instead of the built-in scenarios 0–5
    #[arg(long)]
    scenario_file: Option<PathBuf>,
    /// Randomised spawns per scenario
    #[arg(long, default_value_t = DEFAULT_SPAWNS)]
    spawns: u32,
    /// First spawn seed
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Plan segments the oracle may simulate per spawn
    #[arg(long, default_value_t = oracle::DEFAULT_BUDGET)]
    budget: u32,
}

impl AuditArgs {
    /// The configuration audited and where it came from.
    fn config(&self) -> Result<(TrainConfig, String)> {
        if let Some(p) = &self.config {
            return Ok((crate::train_cli::read_config(p)?, p.display().to_string()));
        }
        Ok(match self.preset {
            Some(p) => (p.base(), format!("--preset {}", p.name())),
            None => (TrainConfig::default(), "the trainer's defaults".to_owned()),
        })
    }
}

/// Runs the audit and prints its table.
pub fn run(a: &AuditArgs) -> Result<()> {
    let (c, source) = a.config()?;
    crate::train_cli::check(&c)?;
    let r = c.reward;
    let gamma = f64::from(c.td3.gamma);
    println!(
        "{source}: γ {}; τ side {}, front {}, smooth {}, fail {}, lane {}; survival {}/step, success {}; \
         θ_side {} /m, θ_front {} /m; shaping {:?}",
        c.td3.gamma,
        r.tau_side,
        r.tau_front,
        r.tau_smooth,
        r.tau_fail,
        r.tau_lane,
        r.alive_per_step,
        r.tau_success,
        r.theta_side_per_m,
        r.theta_front_per_m,
        r.shaping,
    );
    println!();
    let scenarios = crate::scenarios(a.scenario_file.as_deref())?;
    println!("| scenario | spawns audited | drive's return from the spawn | best failure's | spawns where failing pays | states where failing pays |");
    println!("|---|---|---|---|---|---|");
    let (mut states, mut pays) = (0_u64, 0_u64);
    for sc in scenarios {
        let name = sc.name.clone();
        let mut env = Env::new(sc, SimConfig { reward: r, ..SimConfig::default() })?;
        let x = audit::audit(&mut env, gamma, a.seed, a.spawns, a.budget)?;
        println!(
            "| {name} | {} of {} | {:.2} | {:.2} | {} | {} ({} of {}) |",
            x.audited,
            x.spawns,
            x.drive_return,
            x.failure_return,
            x.spawns_failure_pays,
            percent(u64::from(x.failure_pays), u64::from(x.states)),
            x.failure_pays,
            x.states
        );
        (states, pays) = (states + u64::from(x.states), pays + u64::from(x.failure_pays));
    }
    println!();
    if pays == 0 {
        println!("failing returns less than the oracle's drive from every one of its {states} states");
    } else {
        println!(
            "failing returns more than the oracle's drive from {pays} of its {states} states ({}): a learner \
             that maximises this return learns to fail from there",
            percent(pays, states)
        );
    }
    Ok(())
}

/// `part` of `whole` as a percentage with one decimal, "< 0.1 %" where a
/// few would round to zero.
fn percent(part: u64, whole: u64) -> String {
    let p = 100.0 * part as f64 / whole.max(1) as f64;
    if part > 0 && p < 0.05 {
        "< 0.1 %".to_owned()
    } else {
        format!("{p:.1} %")
    }
}
