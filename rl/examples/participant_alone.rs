//! The simulated participant driving alone (its demonstration mode, what
//! Vanilla-IL and the pre-initialisation learn from) on scenarios 0–5.
//!
//! `cargo run --release -p hugdrl-rl --example participant_alone -- [EPISODES]`

use hugdrl_rl::config::TrainConfig;
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::participant;
use hugdrl_sim::episode_seed;
use hugdrl_sim::human::Human;
use hugdrl_sim::scenario::Scenario;
use hugdrl_sim::{Env, SimConfig};
use std::collections::BTreeMap;

fn main() -> anyhow::Result<()> {
    let episodes: u64 = std::env::args().nth(1).map(|s| s.parse()).transpose()?.unwrap_or(40);
    let config = TrainConfig { method: Method::VanillaIl, ..TrainConfig::default() };
    println!("| scenario | episodes | success | outcomes |");
    println!("|---|---|---|---|");
    for s in 0..6 {
        let mut env = Env::new(Scenario::built_in(s)?, SimConfig::default())?;
        let Human::Simulated(person) = participant(&config) else { anyhow::bail!("no participant") };
        let mut person = *person;
        let mut outcomes = BTreeMap::new();
        for k in 0..episodes {
            let seed = episode_seed(99, k);
            env.reset(seed);
            hugdrl_sim::human::HumanInput::begin_episode(&mut person, k, seed);
            loop {
                let alpha = firmware_core::units::alpha_from_angle_deg(person.demonstrate_deg(&env) as f32);
                if let Some(o) = env.step(f64::from(alpha))?.info.outcome {
                    *outcomes.entry(format!("{o:?}")).or_insert(0u32) += 1;
                    break;
                }
            }
        }
        let ok = outcomes.get("Success").copied().unwrap_or(0);
        println!("| {s} | {episodes} | {:.0} % | {outcomes:?} |", 100.0 * f64::from(ok) / episodes as f64);
    }
    Ok(())
}
