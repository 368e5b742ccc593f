//! `hugdrl drive`: a person at the wheel, with the road in the browser.

use anyhow::{Context, Result};
use hugdrl_drive::input::{WheelMapping, DEFAULT_DEAD_ZONE, DEFAULT_WHEEL_RANGE_DEG};
use hugdrl_drive::{DriveConfig, DriveInput};
use hugdrl_sim::human::GuidanceMode;
use hugdrl_sim::SimConfig;
use std::path::PathBuf;

/// Drive the policy yourself: the simulator in real time, the road in a
/// local web page, your steering from a USB wheel or gamepad (the browser's
/// Gamepad API), the keyboard, or a wheel on CAN. The session is recorded
/// as `hugdrl session` records it, for `hugdrl finetune` (docs/drive.md).
///
/// Example: hugdrl drive --policy out/train/policy.hgdl --out out/drive     # then open the printed address
#[derive(Debug, clap::Args)]
#[command(verbatim_doc_comment)]
pub struct DriveArgs {
    /// The deployed policy (int8 blob).
    #[arg(long)]
    pub policy: PathBuf,
    /// Session directory to write (session.log, manifest.toml, latency.toml).
    #[arg(long, default_value = "out/drive")]
    pub out: PathBuf,
    /// Port of the page on 127.0.0.1 (0: any free one, printed).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Episodes.
    #[arg(long, default_value_t = 10)]
    pub episodes: u64,
    /// Scenario.
    #[arg(long, default_value_t = 0)]
    pub scenario: usize,
    /// Seed of the spawns (and of intermittent mode's guided episodes).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Guidance mode: continuous (guide every episode) or intermittent
    /// (30 of every 100, the page says which).
    #[arg(long, value_enum, default_value_t = GuidanceMode::Continuous)]
    pub mode: GuidanceMode,
    /// Steering input: `browser` (a wheel or gamepad through the page, else
    /// the keys) or `can` (STEERING samples from can-bridge on PREFIX/steering).
    #[arg(long, default_value = "browser")]
    pub input: String,
    /// iceoryx2 service prefix of the bridge (`--input can`).
    #[arg(long, default_value = "hugdrl")]
    pub prefix: String,
    /// Handwheel angle at full axis travel, ° (a G29: 450; a gamepad stick
    /// over the action's whole range: 135).
    #[arg(long, default_value_t = DEFAULT_WHEEL_RANGE_DEG)]
    pub wheel_range_deg: f32,
    /// Axis values this close to centre read as centre.
    #[arg(long, default_value_t = DEFAULT_DEAD_ZONE)]
    pub dead_zone: f32,
    /// Reverse the axis (one whose positive side is left).
    #[arg(long)]
    pub invert: bool,
    /// Countdown before each episode, s.
    #[arg(long, default_value_t = 3)]
    pub countdown_s: u32,
    /// Stop an episode after this many steps.
    #[arg(long, default_value_t = u32::MAX)]
    pub max_steps: u32,
}

/// `hugdrl drive`.
///
/// # Errors
/// An unreadable policy, a port in use, a bad flag, recording failures.
pub fn drive(a: &DriveArgs) -> Result<()> {
    let blob = std::fs::read(&a.policy).with_context(|| format!("--policy: reading {}", a.policy.display()))?;
    let sim = SimConfig { reward: hugdrl_rl::config::training_reward(), ..SimConfig::default() };
    let input = match a.input.as_str() {
        "browser" => DriveInput::Browser,
        "can" => DriveInput::Can { prefix: a.prefix.clone() },
        other => anyhow::bail!("--input {other:?}: expected browser or can"),
    };
    let cfg = DriveConfig {
        out: a.out.clone(),
        addr: std::net::SocketAddr::from(([127, 0, 0, 1], a.port)),
        plan: hugdrl_session::SessionPlan {
            scenario: a.scenario,
            seed: a.seed,
            episodes: a.episodes,
            sim,
            max_steps: a.max_steps,
        },
        mode: a.mode,
        input,
        mapping: WheelMapping { range_deg: a.wheel_range_deg, dead_zone: a.dead_zone, invert: a.invert },
        countdown_s: a.countdown_s,
    };
    let r = hugdrl_drive::drive(&cfg, &blob, |addr| {
        println!("drive: open http://{addr}/ and press Start ({} episodes, scenario {})", a.episodes, a.scenario);
    })?;
    for e in &r.manifest.episodes {
        println!("episode {}: {} after {} steps, reward {:.1}", e.index, e.outcome, e.steps, e.reward);
    }
    let l = &r.latency;
    if let (Some(p50), Some(p99)) = (l.sample_p50_ms, l.sample_p99_ms) {
        println!(
            "input → STEERING sample: median {p50:.1} ms, p99 {p99:.1} ms over {} changes (one control period: {:.0} ms)",
            l.changes, l.control_period_ms
        );
    }
    println!("session written to {} (session.log, manifest.toml, latency.toml)", a.out.display());
    Ok(())
}
