//! Online fine-tuning: each episode's weights are the ones learned after the
//! episode before and flashed into the ECU over UDS; the manifest names them,
//! every GUIDANCE's agent command is theirs, and the log rebuilds.

use can_log::candump::{parse_line, CanId, LogFrame};
use firmware_core::policy::{Policy, Scratch};
use firmware_core::wire::guidance::{Guidance, GuidanceRepr};
use firmware_core::wire::observation::{Observation, ObservationRepr};
use firmware_core::wire::{GUIDANCE, OBSERVATION};
use hugdrl_rl::config::{training_reward, TrainConfig};
use hugdrl_rl::td3::Method;
use hugdrl_rl::train::Trainer;
use hugdrl_session::finetune::{rebuild, LogInput};
use hugdrl_session::online::{finetune_online, EcuTarget, EpisodeWeights, OnlineConfig};
use hugdrl_session::{Manifest, SessionPlan};
use hugdrl_sim::human::{GuidanceMode, ParticipantParams, Proficiency, Qualification, SimulatedParticipant};
use hugdrl_sim::{ObsKind, SimConfig};

const SCRATCH: usize = 4096;

#[test]
fn an_online_fine_tune_flashes_each_new_policy_between_episodes_and_its_log_replays() {
    let dir = hugdrl_sim::io::scratch_dir("online").expect("scratch dir");
    let cfg = TrainConfig { max_steps: 300, episodes: 50, seed: 5, ..TrainConfig::default() };
    let mut t = Trainer::new(cfg, &candle_core::Device::Cpu).expect("trainer");
    t.set_checkpoint(dir.join("base/checkpoint.bin"));
    t.run(&mut |_| {}).expect("base run");
    let person = SimulatedParticipant::new(
        ParticipantParams::draw(Proficiency::Proficient, Qualification::Qualified, 3),
        GuidanceMode::Continuous,
        3,
    );
    let sim = SimConfig { reward: training_reward(), ..SimConfig::default() };
    let out = dir.join("online");
    let online = OnlineConfig {
        base: dir.join("base/checkpoint.bin"),
        out: out.clone(),
        plan: SessionPlan { scenario: 0, seed: 9, episodes: 3, sim, max_steps: 120 },
        method: Method::HugDrl,
        updates_per_transition: 1,
        key: [7; 32],
        secret: 0xC0FF_EE00,
    };
    let r =
        finetune_online(&online, person, &candle_core::Device::Cpu, EcuTarget::InProcess).expect("online fine-tune");
    let e = &r.episodes;
    assert_eq!(e.len(), 3);
    // Each episode's weights: the base's, then those learned after the
    // episode before, each new.
    assert_eq!(e[0].weights_id, r.base_id);
    assert_eq!((e[1].weights_id, e[2].weights_id), (e[0].next_id, e[1].next_id));
    assert!(e[0].next_id != r.base_id && e[1].next_id != e[0].next_id, "{e:?}");
    assert!(e.iter().all(|x| x.updates == x.steps as usize), "{e:?}");
    assert!(e[0].flash.is_some() && e[1].flash.is_some() && e[2].flash.is_none(), "{e:?}");
    let m = Manifest::load(&out.join("manifest.toml")).expect("manifest");
    assert_eq!(m.policy_id, r.base_id);
    let ids: Vec<u32> = m.episodes.iter().map(|x| x.weights_id(&m)).collect();
    assert_eq!(ids, [r.base_id, e[0].next_id, e[1].next_id]);
    assert_eq!(m.episodes[0].policy_id, None, "the session's own weights are not repeated");

    // Every GUIDANCE's agent command is the inference of the weights the
    // manifest names for its episode, on the logged OBSERVATION.
    let log = std::fs::read_to_string(out.join("session.log")).expect("log");
    let blobs: Vec<Vec<u8>> =
        ids.iter().map(|id| std::fs::read(out.join(format!("weights/{id:08x}.hgdl"))).expect("blob")).collect();
    let mut scratch = Box::new(Scratch::<SCRATCH>::new());
    // OBSERVATION k+1 shares GUIDANCE k's time and comes first: pair by step.
    let (mut checked, mut obs, mut downloads) = (0, std::collections::HashMap::new(), [0_usize; 2]);
    for line in log.lines() {
        let rec = parse_line(line).expect("a log line");
        let episode = usize::try_from(
            hugdrl_session::record_us(&rec).saturating_sub(hugdrl_session::EPOCH_US)
                / hugdrl_session::EPISODE_SPACING_US,
        )
        .expect("episode");
        match &rec.frame {
            LogFrame::Fd { id: CanId::Standard(id), data, .. } if *id == OBSERVATION.id => {
                let o = ObservationRepr::parse(&Observation::new_checked(&data[..]).expect("view")).expect("obs");
                obs.insert((episode, o.step), o);
            }
            LogFrame::Data { id: CanId::Standard(id), data, .. } if *id == GUIDANCE.id => {
                let g = GuidanceRepr::parse(&Guidance::new_checked(&data[..]).expect("view")).expect("guidance");
                let o = obs.get(&(episode, u32::from(g.step))).expect("the step's OBSERVATION before its GUIDANCE");
                let p = Policy::<SCRATCH>::from_bytes(&blobs[episode]).expect("blob");
                let alpha = p.infer(o.features(), &mut scratch).expect("infer").alpha;
                let want = firmware_core::units::angle_deg_from_alpha(hugdrl_session::wire_alpha(alpha).expect("wire"));
                assert_eq!(
                    (g.agent_angle_deg * 10.0).round(),
                    (want * 10.0).round(),
                    "episode {episode} step {}",
                    g.step
                );
                checked += 1;
            }
            LogFrame::Data { id: CanId::Standard(0x7E0), .. } => downloads[episode] += 1,
            _ => {}
        }
    }
    assert_eq!(checked, e.iter().map(|x| x.steps as usize).sum::<usize>());
    // The downloads are on the log between the episodes, frame for frame.
    let sent = [e[0].flash.unwrap().frames, e[1].flash.unwrap().frames];
    assert_eq!(downloads, sent);
    // The log rebuilds: every state as hashed, I as logged.
    let norm = hugdrl_rl::train::driving_normaliser(ObsKind::Compact, 1);
    let (_, eps, issues) = rebuild(&out, &LogInput::default(), sim, ObsKind::Compact, &norm).expect("rebuild");
    assert!(eps.iter().all(|x| x.complete) && eps.len() == 3, "{issues:?}");
    assert_eq!(issues.intervention_mismatches, vec![]);
    assert!(issues.foreign >= sent[0] + sent[1], "the download's frames are foreign to the session");
    // Re-driven with its logged wheel, each episode with the weights that
    // drove it, the session equals itself step for step.
    let weights = EpisodeWeights::open(&out).expect("manifest").expect("per-episode weights");
    let again = dir.join("again");
    let wheel = hugdrl_session::LoggedWheel::open(&out, hugdrl_session::FrameIds::default().steering, sim.control_hz)
        .expect("the session's wheel");
    let mut w = weights;
    let m2 = hugdrl_session::record_with(&again, &blobs[0], wheel, &online.plan, None, &mut w).expect("re-drive");
    for (a, b) in m.episodes.iter().zip(&m2.episodes) {
        assert_eq!((a.steps, &a.state_hashes, a.weights_id(&m)), (b.steps, &b.state_hashes, b.weights_id(&m2)));
    }
    assert_eq!(m2.episodes.len(), 3);
    // The last learned weights are the directory's policy.hgdl.
    let last = std::fs::read(out.join("policy.hgdl")).expect("policy");
    let last = Policy::<SCRATCH>::from_bytes(&last).expect("blob");
    assert_eq!(last.provenance().weights_id, e[2].next_id);
    assert!(out.join("checkpoint.bin").exists() && out.join("online.csv").exists());
}
