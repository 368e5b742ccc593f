//! `hugdrl finetune --online`: learn during a drive and flash each new
//! policy into the ECU between episodes (docs/finetune.md#online).

use anyhow::{Context, Result};
use hugdrl_session::online::{finetune_online, EcuTarget};
use hugdrl_sim::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use std::path::{Path, PathBuf};

/// The online fine-tune's flags.
#[derive(clap::Args, Debug)]
pub struct OnlineArgs {
    /// Learn during a drive instead of from a recorded session: a simulated
    /// participant drives, the policy learns after each episode, and each
    /// new version is signed and downloaded into the ECU over UDS before
    /// the next episode; the session and the fine-tune go to --out.
    #[arg(long, requires = "sign")]
    pub online: bool,
    /// With --online: the signing key (`hugdrl key new`'s secret file).
    #[arg(long)]
    pub sign: Option<PathBuf>,
    /// With --online: the ECU's SecurityAccess secret, hex.
    #[arg(long, default_value = "0")]
    pub secret: String,
    /// With --online: episodes of the drive (the paper's Experiment D: 10 guided).
    #[arg(long, default_value_t = 10)]
    pub episodes: u64,
    /// With --online: scenario.
    #[arg(long, default_value_t = 0)]
    pub scenario: usize,
    /// With --online: a non-proficient participant.
    #[arg(long)]
    pub non_proficient: bool,
    /// With --online: stop an episode after this many steps.
    #[arg(long, default_value_t = u32::MAX)]
    pub max_steps: u32,
    /// With --online: flash an ECU on a bus instead of the in-process one,
    /// as `hugdrl flash --interface` (a SocketCAN interface,
    /// `isotp:IFACE`, `slcan:SPEC`) [default: the in-process ECU].
    #[arg(long)]
    pub interface: Option<String>,
    /// With --interface: CAN FD frames of 64 bytes.
    #[arg(long, requires = "interface")]
    pub fd: bool,
}

/// Runs the online fine-tune from `checkpoint` into `out`.
pub fn run(
    a: &OnlineArgs,
    checkpoint: PathBuf,
    out: PathBuf,
    method: hugdrl_rl::td3::Method,
    updates_per_transition: usize,
    seed: u64,
) -> Result<()> {
    let key_path = a.sign.as_deref().context("--online needs --sign KEY")?;
    let key = crate::ecu_cli::load_key(key_path)?;
    let secret = can_bridge::diag::parse_secret(&a.secret)
        .with_context(|| format!("--secret {:?}: expected up to 8 hex digits", a.secret))?;
    let prof = if a.non_proficient { Proficiency::NonProficient } else { Proficiency::Proficient };
    let person_seed = hugdrl_sim::human::participant_seed(seed);
    let person = SimulatedParticipant::new(
        ParticipantParams::draw(prof, Qualification::Qualified, person_seed),
        GuidanceMode::Continuous,
        person_seed,
    );
    let plan = hugdrl_session::SessionPlan {
        scenario: a.scenario,
        seed,
        episodes: a.episodes,
        sim: hugdrl_sim::SimConfig::default(),
        max_steps: a.max_steps,
    };
    let cfg = hugdrl_session::online::OnlineConfig {
        base: checkpoint,
        out: out.clone(),
        plan,
        method,
        updates_per_transition,
        key,
        secret,
    };
    let cpu = candle_core::Device::Cpu;
    let r = match &a.interface {
        None => finetune_online(&cfg, person, &cpu, EcuTarget::InProcess)?,
        Some(interface) => {
            let mut tester = crate::ecu_cli::open_tester(interface, a.fd)?;
            finetune_online(&cfg, person, &cpu, EcuTarget::Remote(&mut tester))
                .with_context(|| format!("flashing the ECU on {interface}"))?
        }
    };
    for e in &r.episodes {
        let flashed = match e.flash {
            Some(f) => format!("; {:08x} flashed ({} bytes in {} frames)", e.next_id, f.bytes, f.frames),
            None => String::new(),
        };
        println!(
            "episode {}: weights {:08x}, reward {:.1} in {} steps, {} with the human, {} updates{flashed}",
            e.index, e.weights_id, e.reward, e.steps, e.human_steps, e.updates
        );
    }
    print_written(&out);
    Ok(())
}

fn print_written(out: &Path) {
    println!(
        "wrote {0}/session.log, manifest.toml (the weights id of each episode), online.csv, weights/, policy.hgdl, checkpoint.bin",
        out.display()
    );
}

/// Records a session re-driven by `wheel`; where `wheel_log` is an online
/// session, each episode with the weights that drove it there (`blob`
/// must be its first episode's).
pub fn redrive(
    wheel_log: &Path,
    out: &Path,
    blob: &[u8],
    wheel: hugdrl_session::LoggedWheel,
    plan: &hugdrl_session::SessionPlan,
) -> Result<hugdrl_session::Manifest> {
    use hugdrl_session::online::EpisodeWeights;
    let weights = if wheel_log.is_dir() { EpisodeWeights::open(wheel_log)? } else { None };
    let Some(mut w) = weights else { return Ok(hugdrl_session::record(out, blob, wheel, plan)?) };
    let given =
        firmware_core::policy::Policy::<'_, { hugdrl_session::SCRATCH }>::from_bytes(blob)?.provenance().weights_id;
    let first = w.id(0).unwrap_or(given);
    anyhow::ensure!(
        given == first,
        "--policy: weights id {given:08x}, but episode 0 of {} was driven by {first:08x} ({}/weights/{first:08x}.hgdl)",
        wheel_log.display(),
        wheel_log.display()
    );
    println!("{}: each episode driven by the weights that drove it there", wheel_log.display());
    Ok(hugdrl_session::record_with(out, blob, wheel, plan, None, &mut w)?)
}
