//! `hil-sim`: the simulator side of the vcan HIL suite.
//!
//! * `prepare DIR`: the policy blob, the in-process reference episode
//!   (`expected.csv`) and the human's steering as a candump log
//!   (`steering.log`, replayed by canplayer in the VM); it also replays that
//!   log in-process and requires the same rows.
//! * `run DIR`: the closed loop over iceoryx2 (`closed_loop.csv`).
//! * `compare A B`: step-for-step equality of two row files.

use anyhow::Context as _;
use clap::{Parser, Subcommand};
use hugdrl_tests::hil::{self, read_rows, StepRow};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "hil-sim", about = "simulator side of hugdrl's vcan HIL suite")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

/// The episode both sides drive (they must agree).
#[derive(clap::Args, Debug, Clone, Copy)]
struct Episode {
    /// Spawn and participant seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Built-in scenario.
    #[arg(long, default_value_t = 0)]
    scenario: usize,
    /// Steps at most.
    #[arg(long, default_value_t = 200)]
    max_steps: u32,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Write policy.hgdl, expected.csv and steering.log into DIR.
    Prepare {
        dir: PathBuf,
        #[command(flatten)]
        episode: Episode,
        #[arg(long, default_value = "vcan0")]
        interface: String,
    },
    /// Run the closed loop; writes DIR/closed_loop.csv.
    Run {
        dir: PathBuf,
        #[command(flatten)]
        episode: Episode,
        #[arg(long, default_value = "hugdrl")]
        prefix: String,
        /// Re-send an observation after this long without a usable GUIDANCE, ms.
        #[arg(long, default_value_t = 150)]
        retry_ms: u64,
        /// Give up on a step after this long, ms.
        #[arg(long, default_value_t = 10_000)]
        timeout_ms: u64,
    },
    /// Write the weights-over-CAN inputs into DIR: ecu.key.pub, good.img (a
    /// second policy signed with that key), forged.img (the same blob signed
    /// with another key) and good.id (the new blob's weights id, hex).
    FlashImages { dir: PathBuf },
    /// Compare two row files (the second may be an ECU trace with --ecu-trace).
    Compare {
        expected: PathBuf,
        got: PathBuf,
        #[arg(long)]
        ecu_trace: bool,
    },
}

fn write_rows(path: &std::path::Path, rows: &[StepRow]) -> anyhow::Result<()> {
    let mut s = String::from(StepRow::HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Prepare { dir, episode: Episode { seed, scenario, max_steps }, interface } => {
            std::fs::create_dir_all(&dir)?;
            let blob = hil::make_policy(seed);
            std::fs::write(dir.join("policy.hgdl"), &blob)?;
            let (rows, log, hashes) = hil::reference_episode(&blob, hil::participant(seed), scenario, seed, max_steps)?;
            let (again, _, _) = hil::reference_episode(
                &blob,
                hil::Replayed { log: log.clone(), present: true },
                scenario,
                seed,
                max_steps,
            )?;
            anyhow::ensure!(again == rows, "replaying the logged steering in-process changed the episode");
            write_rows(&dir.join("expected.csv"), &rows)?;
            let manifest = hil::manifest(&blob, scenario, seed, &rows, hashes);
            std::fs::write(dir.join("manifest.toml"), toml::to_string(&manifest)?)?;
            std::fs::write(dir.join("steering.log"), hil::steering_log(&log, &interface)?)?;
            let human = rows.iter().filter(|r| r.intervention).count();
            println!("hil-sim: {} steps, {human} with I = 1, {} steering samples", rows.len(), log.len());
            Ok(())
        }
        Cmd::Run { dir, episode: Episode { seed, scenario, max_steps }, prefix, retry_ms, timeout_ms } => {
            let (rows, resent) = hil::closed_loop_episode(
                &prefix,
                scenario,
                seed,
                max_steps,
                Duration::from_millis(retry_ms),
                Duration::from_millis(timeout_ms),
            )?;
            write_rows(&dir.join("closed_loop.csv"), &rows)?;
            println!("hil-sim: closed loop {} steps, {resent} observations re-sent", rows.len());
            Ok(())
        }
        Cmd::FlashImages { dir } => {
            use can_bridge::diag::{key_hex, public_key, sign_image};
            std::fs::create_dir_all(&dir)?;
            // Test keys, fixed so that a run reproduces byte for byte.
            let (key, other) = ([0x5A_u8; 32], [0xA5_u8; 32]);
            let blob = hil::make_policy(hil::SECOND_POLICY_SEED);
            let id = firmware_core::policy::Policy::<'_, { can_bridge::ecu::SCRATCH }>::from_bytes(&blob)
                .map_err(|e| anyhow::anyhow!("the second policy: {e}"))?
                .provenance()
                .weights_id;
            std::fs::write(dir.join("ecu.key.pub"), format!("{}\n", key_hex(&public_key(&key))))?;
            std::fs::write(dir.join("good.img"), sign_image(&blob, &key))?;
            std::fs::write(dir.join("forged.img"), sign_image(&blob, &other))?;
            std::fs::write(dir.join("good.id"), format!("{id:08x}\n"))?;
            println!("hil-sim: flash images for weights id {id:08x}");
            Ok(())
        }
        Cmd::Compare { expected, got, ecu_trace } => {
            let a = read_rows(&expected, false)?;
            let b = read_rows(&got, ecu_trace)?;
            for (x, y) in a.iter().zip(&b) {
                anyhow::ensure!(x == y, "step {}: expected {:?}, got {:?}", x.step, x, y);
            }
            anyhow::ensure!(a.len() == b.len(), "{} steps expected, {} got", a.len(), b.len());
            println!("hil-sim: {} steps equal", a.len());
            Ok(())
        }
    }
}
