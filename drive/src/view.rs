//! What the page is sent: one frame per control step (the world, the
//! authority, the angles, the agent's semantic image) and the run's status
//! (waiting, countdown, driving, paused, done), and the observer that sends
//! them and holds each episode for the driver's Start and a countdown.

use crate::shared::{percentile, Shared};
use firmware_core::authority::{Authority, Faults};
use firmware_core::units::angle_deg_from_alpha;
use hugdrl_session::{EpisodeManifest, Observer, StepView};
use hugdrl_sim::human::GuidanceMode;
use hugdrl_sim::{Env, PedPhase, IMAGE_COLS, IMAGE_LEN, IMAGE_ROWS, ROAD_HALF_WIDTH_M};
use serde_json::{json, Value};
use std::sync::Arc;
use std::time::Duration;

/// The world as the page draws it: metres along and across the road.
#[must_use]
pub fn world_json(env: &Env) -> Value {
    let w = env.world();
    let e = &w.ego;
    let ego = env.ego_body();
    let vehicles: Vec<Value> = w
        .vehicles
        .iter()
        .map(|v| {
            let b = &v.body;
            json!([b.x_m, b.y_m, b.heading_rad, b.half_length_m, b.half_width_m])
        })
        .collect();
    let peds: Vec<Value> = w
        .pedestrians
        .iter()
        .filter(|p| p.phase != PedPhase::Gone)
        .map(|p| json!([p.body.x_m, p.body.y_m, p.phase == PedPhase::Walking]))
        .collect();
    json!({
        "ego": [e.x_m, e.y_m, e.heading_rad, ego.half_length_m, ego.half_width_m],
        "speed_mps": e.speed_mps,
        "vehicles": vehicles,
        "peds": peds,
        "road_half_width_m": ROAD_HALF_WIDTH_M,
        "finish_x_m": env.scenario().episode.finish_x_m,
        "time_s": w.time_s,
    })
}

/// The agent's 45×80 semantic image, row-major, 0–255.
#[must_use]
pub fn image_json(env: &Env) -> Value {
    let mut img = Box::new([0.0_f32; IMAGE_LEN]);
    env.render_image(&mut img);
    let px: Vec<u8> = img.iter().map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8).collect();
    json!({ "rows": IMAGE_ROWS, "cols": IMAGE_COLS, "px": px })
}

fn authority_name(a: Authority) -> &'static str {
    match a {
        Authority::Agent => "agent",
        Authority::Human => "human",
        Authority::Hold => "hold",
    }
}

fn fault_names(f: Faults) -> Vec<&'static str> {
    let mut v = Vec::new();
    if f.contains(Faults::STEERING_TIMEOUT) {
        v.push("steering-timeout");
    }
    if f.contains(Faults::STEERING_INVALID) {
        v.push("steering-invalid");
    }
    if f.contains(Faults::AGENT_STALE) {
        v.push("agent-stale");
    }
    v
}

/// What the observer needs to know of the session.
#[derive(Clone, Copy, Debug)]
pub struct ViewPlan {
    /// Episodes in the session.
    pub episodes: u64,
    /// Countdown before each episode, s.
    pub countdown_s: u32,
}

/// The observer of a live drive: sends every frame to the pages, holds each
/// episode until the driver is there and has pressed Start, counts down,
/// and marks take-overs and releases.
#[derive(Debug)]
pub struct LiveView {
    shared: Arc<Shared>,
    plan: ViewPlan,
    last_intervention: bool,
    guided: bool,
    page_input: bool,
    /// Episodes finished, with their outcome.
    pub finished: Vec<(u64, String)>,
}

impl LiveView {
    /// A view of `shared`'s session; with `page_input` the driver's page
    /// is also the input, and an episode waits for it to be sending.
    #[must_use]
    pub fn new(shared: Arc<Shared>, plan: ViewPlan, page_input: bool) -> Self {
        Self { shared, plan, last_intervention: false, guided: true, page_input, finished: Vec::new() }
    }

    fn status(&self, state: &str, episode: u64, extra: Value) {
        let mode = match self.shared.mode() {
            GuidanceMode::Continuous => "continuous",
            GuidanceMode::Intermittent => "intermittent",
            GuidanceMode::FineTuning => "fine-tuning",
        };
        let mut v = json!({
            "t": "status", "state": state, "episode": episode, "episodes": self.plan.episodes,
            "mode": mode, "guided": self.guided,
        });
        if let (Some(o), Some(e)) = (v.as_object_mut(), extra.as_object()) {
            o.extend(e.clone());
        }
        self.shared.broadcast(&v);
    }
}

impl Observer for LiveView {
    fn episode_start(&mut self, episode: u64, env: &Env) -> bool {
        self.guided = self.shared.guided(episode);
        self.last_intervention = false;
        let spawn = || {
            let mut f = world_json(env);
            if let Some(o) = f.as_object_mut() {
                o.insert("t".into(), "frame".into());
                o.insert("image".into(), image_json(env));
            }
            f
        };
        // Until a driver is there and has pressed Start (and not paused).
        loop {
            let run = self.shared.run();
            if run.stop {
                self.status("done", episode, json!({ "why": "stopped by the driver" }));
                return false;
            }
            let driver = self.shared.driver.lock().is_ok_and(|d| d.is_some());
            if run.started && run.paused_at.is_none() && driver && (!self.page_input || self.shared.input().connected) {
                break;
            }
            let why = if driver { "press Start" } else { "waiting for a driver: open the page" };
            self.status("waiting", episode, json!({ "why": why }));
            self.shared.broadcast(&spawn());
            self.shared.wait_run(Duration::from_millis(500), |r| r.started || r.stop);
        }
        for n in (1..=self.plan.countdown_s).rev() {
            self.status("countdown", episode, json!({ "countdown": n }));
            self.shared.broadcast(&spawn());
            std::thread::sleep(Duration::from_secs(1));
        }
        self.status("driving", episode, json!({}));
        self.shared.restart_clock();
        true
    }

    fn step(&mut self, v: &StepView<'_>) {
        self.shared.latency_applied();
        let out = v.output;
        let event = match (self.last_intervention, out.intervention) {
            (false, true) => Some("take-over"),
            (true, false) => Some("release"),
            _ => None,
        };
        self.last_intervention = out.intervention;
        let mut f = world_json(v.env);
        let lat = self.shared.latency();
        if let Some(o) = f.as_object_mut() {
            o.insert("t".into(), "frame".into());
            o.insert("episode".into(), v.episode.into());
            o.insert("step".into(), v.step.into());
            o.insert("authority".into(), authority_name(out.authority).into());
            o.insert("intervention".into(), out.intervention.into());
            o.insert("transferring".into(), out.transferring.into());
            o.insert("faults".into(), json!(fault_names(out.faults)));
            o.insert("applied_deg".into(), v.guidance.applied_angle_deg.into());
            o.insert("agent_deg".into(), json!(out.agent_alpha.map(angle_deg_from_alpha)));
            o.insert("wheel_deg".into(), json!(self.shared.wheel()));
            o.insert("event".into(), json!(event));
            o.insert("reward".into(), v.reward.into());
            o.insert(
                "latency_ms".into(),
                json!({
                    "sample_p99": percentile(&lat.sample_ms, 99.0),
                    "applied_p99": percentile(&lat.applied_ms, 99.0),
                }),
            );
            o.insert("image".into(), image_json(v.env));
        }
        self.shared.broadcast(&f);
    }

    fn episode_end(&mut self, e: &EpisodeManifest) {
        self.finished.push((e.index, e.outcome.clone()));
        self.status(
            "episode-end",
            e.index,
            json!({ "outcome": e.outcome, "reward": e.reward, "steps": e.steps, "human": e.human }),
        );
    }
}
