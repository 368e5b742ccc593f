use super::observe::category;
use super::*;

fn env(k: usize, config: SimConfig) -> Env {
    Env::new(Scenario::built_in(k).unwrap(), config).unwrap()
}

fn run(env: &mut Env, seed: u64, policy: impl Fn(&World) -> f64) -> (Vec<(f64, f64, f64)>, Option<Outcome>, f64) {
    env.reset(seed);
    let mut path = Vec::new();
    let mut ret = 0.0;
    loop {
        let a = policy(env.world());
        let s = env.step(a).unwrap();
        ret += s.reward;
        let e = env.world().ego;
        path.push((e.x_m, e.y_m, e.heading_rad));
        if s.terminated || s.truncated {
            return (path, s.info.outcome, ret);
        }
    }
}

use crate::agents::keep_lane;

#[test]
fn straight_road_straight_action_succeeds() {
    let mut e = env(1, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    let (path, outcome, _) = run(&mut e, 0, |_| 0.5);
    assert_eq!(outcome, Some(Outcome::Success));
    assert!(path.iter().all(|&(_, y, h)| y == -1.75 && h == 0.0), "straight stays straight");
    let st = e.episode_stats();
    assert!(st.success && st.mean_abs_yaw_rate_rps == 0.0 && st.mean_abs_lat_acc_mps2 == 0.0);
}

#[test]
fn same_seed_same_episode_different_seed_different_spawn() {
    let mut a = env(0, SimConfig::default());
    let mut b = env(0, SimConfig::default());
    let p = |w: &World| keep_lane(w, -1.75) + 0.01 * (w.step % 7) as f64;
    let ra = run(&mut a, 42, p);
    let rb = run(&mut b, 42, p);
    assert_eq!(ra.0, rb.0);
    assert_eq!(ra.2.to_bits(), rb.2.to_bits());
    let mut ia = Box::new([0.0; IMAGE_LEN]);
    let mut ib = Box::new([0.0; IMAGE_LEN]);
    a.render_image(&mut ia);
    b.render_image(&mut ib);
    assert_eq!(ia, ib, "identical images");
    a.reset(43);
    b.reset(42);
    assert_ne!(a.world().ego.y_m, b.world().ego.y_m);
}

#[test]
fn driving_straight_into_a_parked_car_is_a_collision() {
    let mut e = env(0, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    let (path, outcome, ret) = run(&mut e, 0, |w| keep_lane(w, -1.75));
    assert_eq!(outcome, Some(Outcome::CollisionVehicle));
    let x = path.last().unwrap().0;
    // Car 0 at 30 m (4.8 m long), ego 4.7 m long: contact at x ≈ 30 − 2.4 − 2.35.
    assert!((x - 25.25).abs() < 0.3, "contact at {x}");
    assert!(ret < -10.0, "failure cost τ4 = 10");
}

#[test]
fn leaving_the_road_and_time_limit() {
    let mut e = env(1, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    let (_, outcome, _) = run(&mut e, 0, |_| 0.0);
    assert_eq!(outcome, Some(Outcome::OffRoad));
    // Scenario 3 has a 1 m/s car in the right lane... use a custom scenario:
    // the ego weaving forever in an empty road until the time limit.
    let text = Scenario::built_in_text(1).unwrap().replace("finish_x_m = 150.0", "finish_x_m = 1000.0");
    let s = Scenario::from_toml(&text, "long").unwrap();
    let mut e = Env::new(s, SimConfig { randomise_spawn: false, ..SimConfig::default() }).unwrap();
    e.reset(0);
    let mut last = None;
    for _ in 0..e.max_steps() {
        let st = e.step(0.5).unwrap();
        last = Some(st);
        if st.terminated || st.truncated {
            break;
        }
    }
    let st = last.unwrap();
    assert!(st.truncated && !st.terminated, "time limit is truncation, not termination");
    assert_eq!(st.info.outcome, Some(Outcome::TimeLimit));
    assert_eq!(st.info.step, e.max_steps());
}

#[test]
fn control_rate_does_not_change_the_physics() {
    let cfg20 = SimConfig { randomise_spawn: false, ..SimConfig::default() };
    let cfg50 = SimConfig { control_hz: TEST_HZ, ..cfg20 };
    let mut a = env(1, cfg20);
    let mut b = env(1, cfg50);
    assert_eq!((a.substeps(), b.substeps()), (5, 2));
    // The same α for 1 s: 20 steps at 20 Hz, 50 at 50 Hz.
    for _ in 0..20 {
        a.step(0.45).unwrap();
    }
    for _ in 0..50 {
        b.step(0.45).unwrap();
    }
    let (ea, eb) = (a.world().ego, b.world().ego);
    assert!((ea.x_m - eb.x_m).abs() < 1e-9 && (ea.y_m - eb.y_m).abs() < 1e-9);
    assert!(SimConfig { control_hz: 30.0, ..cfg20 }.substeps().is_err());
    assert!(a.step(1.5).is_err() && a.step(f64::NAN).is_err());
}

#[test]
fn pedestrians_cross_when_the_ego_approaches() {
    let mut e = env(5, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    e.reset(3);
    let p0 = e.world().pedestrians[0];
    assert_eq!(p0.phase, PedPhase::Waiting);
    let mut walked = false;
    for _ in 0..200 {
        if e.step(keep_lane(e.world(), -1.75)).unwrap().terminated {
            break;
        }
        let p = e.world().pedestrians[0];
        if p.phase == PedPhase::Walking {
            walked = true;
            assert!(p.body.x_m - e.world().ego.x_m <= 25.0 + 1.0);
        }
    }
    assert!(walked);
}

#[test]
fn vector_observation_describes_the_lanes() {
    use super::observe::{ABSENT_PED, OBS_PED_START};
    let mut e = env(0, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    e.reset(0);
    let mut v = [0.0_f32; OBS_DIM];
    e.observe_vector(&mut v);
    assert!((v[0] + 1.75).abs() < 1e-6 && v[2] == 5.0);
    assert!((v[6] - 0.8).abs() < 1e-5, "right edge distance");
    // Right lane: car 0 at 30 m (front of the ego at 2.35 m, its rear at
    // 27.6 m), closing at 5 m/s; car 2 at 110 m is out of range.
    let near = |a: f32, b: f64| (f64::from(a) - b).abs() < 1e-4;
    assert!(near(v[7], 25.25) && near(v[8], 5.0) && near(v[9], 5.0 / 25.25), "{:?}", &v[7..13]);
    assert!(near(v[10], 60.0) && near(v[11], 8.0) && near(v[12], 0.0), "{:?}", &v[7..13]);
    // Left lane: car 1 at 70 m is beyond the 60 m range at the start.
    assert!(near(v[13], 60.0) && near(v[14], 0.0) && near(v[15], 0.0), "{:?}", &v[13..19]);
    for _ in 0..60 {
        e.step(0.5).unwrap();
    } // x = 15 m
    e.observe_vector(&mut v);
    assert!(near(v[7], 10.25) && near(v[13], 50.25) && near(v[14], 5.0), "{v:?}");
    for slot in v[OBS_PED_START..].chunks(4) {
        assert!(slot == ABSENT_PED || (slot[0] == 1.0 && slot[1] <= 60.0), "{slot:?}");
    }
    assert!(v.iter().all(|x| x.abs() < 128.0), "fits Q7.8");
}

#[test]
fn a_walking_pedestrian_blocks_the_lanes_it_will_cross() {
    use super::observe::OBS_PED_START;
    let mut e = env(5, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    e.reset(3);
    let mut v = [0.0_f32; OBS_DIM];
    let mut seen = false;
    for _ in 0..400 {
        if e.step(keep_lane(e.world(), -1.75)).unwrap().terminated {
            break;
        }
        let w = e.world();
        let Some(p) = w.pedestrians.iter().find(|p| p.phase == PedPhase::Walking && p.body.x_m > w.ego.x_m + 3.0)
        else {
            continue;
        };
        e.observe_vector(&mut v);
        // Where it will be while the ego passes it, at the current speeds.
        let t = (p.body.x_m - w.ego.x_m) / w.ego.speed_mps;
        let y = p.body.y_m + p.vy_mps * t;
        let lane = usize::from(y > 0.0);
        let gap = f64::from(v[7 + 6 * lane]);
        let expect = p.body.x_m - PED_HALF_M - w.ego.x_m - 2.35;
        if (y.abs() - 1.75).abs() < 1.0 && gap < 59.0 {
            assert!(gap <= expect + 0.2, "lane {lane} gap {gap} for a pedestrian {expect} m ahead: {v:?}");
            seen = true;
        }
        assert_eq!(v[OBS_PED_START], 1.0, "listed in a pedestrian slot");
    }
    assert!(seen, "no walking pedestrian ahead seen");
}

#[test]
fn semantic_image_shows_road_ego_and_vehicles() {
    let mut e = env(0, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    e.reset(0);
    for _ in 0..40 {
        e.step(0.5).unwrap();
    } // x = 10 m: car 0 is 20 m ahead.
    let mut img = Box::new([0.0_f32; IMAGE_LEN]);
    e.render_image(&mut img);
    assert!(img.iter().all(|v| (0.0..=1.0).contains(v)));
    let px = |r: usize, c: usize| img[r * IMAGE_COLS + c];
    // Ego at rows 38..43 (4.5 m behind to 0), centre column 39/40.
    assert_eq!(px(40, 40), category::EGO);
    // Car 0: 20 m ahead (rows ≈ 17.6‥22.4), straight ahead.
    assert_eq!(px(20, 40), category::VEHICLE);
    // Road edge on the right: 1.75 m right of the ego → column ≈ 40 + 8.75.
    assert_eq!(px(30, 52), category::OFF_ROAD);
    assert_eq!(px(30, 45), category::ROAD);
    // Left edge at 5.25 m left → column ≈ 40 − 26.
    assert_eq!(px(30, 10), category::OFF_ROAD);
    let count = |v: f32| img.iter().filter(|&&x| x == v).count();
    assert!(count(category::VEHICLE) > 20 && count(category::MARKING) > 10);
}

#[test]
fn reward_is_eq_14_to_18() {
    let mut e = env(1, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    let s = e.step(0.5).unwrap();
    // Centred in the right lane: d_right = 0.8 m, no front obstacle, α = 0.5.
    let c = RewardConfig::default();
    let side = -(1.0 - reward::f_sig(0.8, 2.0));
    assert!((s.reward - c.tau_side * side).abs() < 1e-9, "{}", s.reward);
    let pot = Env::new(
        Scenario::built_in(1).unwrap(),
        SimConfig {
            randomise_spawn: false,
            reward: RewardConfig { shaping: Shaping::Potential, ..c },
            ..SimConfig::default()
        },
    );
    let mut pot = pot.unwrap();
    let s = pot.step(0.5).unwrap();
    // Progress 0 → 0.4 m: F = 0.95·0.1·0.4 − 0.
    assert!((s.info.terms.shaping - 0.95 * 0.1 * 0.4).abs() < 1e-9);
    let mut ngu = Env::new(
        Scenario::built_in(1).unwrap(),
        SimConfig { reward: RewardConfig { shaping: Shaping::Ngu, ..c }, ..SimConfig::default() },
    )
    .unwrap();
    assert!(ngu.step(0.5).unwrap().info.terms.shaping > 0.0);
}

#[test]
fn batch_env_steps_and_resets() {
    let template = env(1, SimConfig::default());
    let mut b = batch::BatchEnv::new(&template, 4, 100);
    let mut obs = vec![[0.0_f32; OBS_DIM]; 4];
    let mut steps = Vec::new();
    let mut ended = 0;
    for _ in 0..300 {
        b.step(&[0.5, 0.5, 0.0, 0.5], &mut obs, &mut steps).unwrap();
        ended += steps.iter().filter(|s| s.terminated || s.truncated).count();
    }
    assert!(ended >= 4, "episodes ended and were reset: {ended}");
    assert!(b.seeds().iter().any(|&s| s >= 104));
    assert!(b.step(&[0.5, 2.0, 0.5, 0.5], &mut obs, &mut steps).is_err());
}

/// The compact vector travels in one OBSERVATION frame unchanged (to the
/// frame's 1/256 resolution), through firmware-core's codec.
#[test]
fn vector_observation_fits_one_observation_frame() {
    use firmware_core::e2e::{Protector, Receiver};
    use firmware_core::wire::{FdFrame, FdFrameBuf, ObservationRepr, OBSERVATION};
    let mut e = env(5, SimConfig::default());
    let mut tx = Protector::new(OBSERVATION.data_ids);
    let mut rx = Receiver::new(OBSERVATION.receiver_config());
    for seed in 0..5 {
        e.reset(seed);
        loop {
            let mut v = [0.0_f32; OBS_DIM];
            e.observe_vector(&mut v);
            let repr = ObservationRepr::new(OBS_LAYOUT_ID, e.world().step, &v).unwrap();
            let frame: FdFrameBuf = repr.to_frame(&mut tx).unwrap();
            let _ = rx.check(Some(frame.data()));
            let back = ObservationRepr::from_frame(&frame).unwrap();
            for (a, b) in back.features().iter().zip(&v) {
                assert!((a - b).abs() <= 0.5 / 256.0 + 1e-6, "{a} vs {b}");
            }
            let s = e.step(keep_lane(e.world(), -1.75)).unwrap();
            if s.terminated || s.truncated {
                break;
            }
        }
    }
    assert!(rx.stats().ok > 100);
}

#[test]
fn astride_the_centre_line_the_car_ahead_in_either_lane_counts() {
    let mut e = env(0, SimConfig { randomise_spawn: false, ..SimConfig::default() });
    e.reset(0);
    // In the right lane only car 0 (30 m, right lane) is ahead in the lane.
    let d0 = e.front_distance().unwrap();
    assert!((d0 - (30.0 - 2.4 - 2.35)).abs() < 1e-6, "{d0}");
    for _ in 0..100 {
        if e.world().ego.y_m > 0.05 {
            break;
        }
        e.step(keep_lane(e.world(), 1.75)).unwrap();
    }
    let w = e.world();
    assert!(w.ego.y_m > 0.0 && w.ego.y_m < 0.5, "astride: y = {}", w.ego.y_m);
    // The nearest lane is now the left one, but the ego's body still
    // overlaps the right lane and car 0 in it.
    let d = e.front_distance().unwrap();
    assert!((d - (30.0 - 2.4 - w.ego.x_m - 2.35)).abs() < 1e-6, "{d} at x {}", w.ego.x_m);
}

/// The mirror image of an episode is an episode: stepping the mirrored world
/// with 1 − α gives the mirrored world, the same reward and outcome, and the
/// mirrored observations (what the trainer's `--mirror` augmentation relies
/// on). Lane changes, both lanes' traffic and crossing pedestrians included.
#[test]
fn mirrored_world_steps_and_observes_as_the_mirror() {
    use super::observe::{mirror_image, mirror_vector, IMAGE_LEN, OBS_DIM};
    let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
    let mut checked_peds = 0;
    for (k, seed) in [(0, 3), (0, 4), (2, 1), (5, 2), (5, 7)] {
        let mut a = env(k, SimConfig::default());
        let mut b = env(k, SimConfig::default());
        a.reset(seed);
        b.reset(seed);
        b.set_world(a.world().mirrored());
        for i in 0..400 {
            // Weave between the lanes so both directions and both lanes occur.
            let y_ref = if (i / 60) % 2 == 0 { 1.75 } else { -1.75 };
            let alpha = keep_lane(a.world(), y_ref);
            let sa = a.step(alpha).unwrap();
            let sb = b.step(1.0 - alpha).unwrap();
            assert!(close(sa.reward, sb.reward), "scenario {k} step {i}: reward {} vs {}", sa.reward, sb.reward);
            assert_eq!(sa.info.outcome, sb.info.outcome, "scenario {k} step {i}");
            let (wa, wb) = (a.world().mirrored(), b.world());
            assert!(close(wa.ego.y_m, wb.ego.y_m) && close(wa.ego.heading_rad, wb.ego.heading_rad), "step {i}");
            assert!(close(wa.ego.x_m, wb.ego.x_m) && close(wa.alpha, wb.alpha), "step {i}");
            for (p, q) in wa.pedestrians.iter().zip(&wb.pedestrians) {
                assert!(close(p.body.y_m, q.body.y_m) && p.phase == q.phase, "step {i}: pedestrian");
                checked_peds += usize::from(p.phase == PedPhase::Walking);
            }
            let (mut va, mut vb) = ([0.0; OBS_DIM], [0.0; OBS_DIM]);
            a.observe_vector(&mut va);
            b.observe_vector(&mut vb);
            mirror_vector(&mut va);
            for (j, (x, y)) in va.iter().zip(&vb).enumerate() {
                assert!((x - y).abs() < 1e-4, "scenario {k} step {i} feature {j}: {x} vs {y}");
            }
            let (mut ia, mut ib) = (Box::new([0.0; IMAGE_LEN]), Box::new([0.0; IMAGE_LEN]));
            a.render_image(&mut ia);
            b.render_image(&mut ib);
            mirror_image(&mut ia[..]);
            let differ = ia.iter().zip(ib.iter()).filter(|(x, y)| x != y).count();
            // A pixel centre exactly on a boundary may round either way.
            assert!(differ <= 8, "scenario {k} step {i}: {differ} pixels differ");
            if sa.terminated || sa.truncated {
                break;
            }
        }
    }
    assert!(checked_peds > 0, "no walking pedestrian was compared");
}
