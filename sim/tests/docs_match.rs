//! `docs/simulator.md` states the scenarios and the participant defaults;
//! these tests keep the document and the code in agreement.

use hugdrl_sim::human::{ParticipantParams, Proficiency, Qualification};
use hugdrl_sim::scenario::Scenario;

fn doc() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/simulator.md")).expect("docs/simulator.md")
}

/// The row the scenario table must contain for scenario `k`.
fn scenario_row(k: usize) -> String {
    let s = Scenario::built_in(k).unwrap();
    let vehicles: Vec<String> = s
        .vehicles
        .iter()
        .map(|v| format!("{:?} {} m {:?} {} m/s", v.kind, v.x_m, v.lane, v.speed_mps).to_lowercase())
        .collect();
    let vehicles = if vehicles.is_empty() { "—".to_string() } else { vehicles.join(", ") };
    format!(
        "| {k} | {} | {vehicles} | {} | {} | {} |",
        s.ego.speed_mps,
        s.pedestrians.len(),
        s.episode.finish_x_m,
        s.episode.time_limit_s
    )
}

/// A number as the document writes it: at most three decimals, no trailing zeros.
fn num(x: f64) -> String {
    let s = format!("{x:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn participant_row(name: &str, p: &ParticipantParams) -> String {
    let cols = [
        p.reaction_delay_s,
        p.reaction_sd_s,
        p.horizon_s,
        p.preview_s,
        p.noise_deg,
        p.hand_rate_dps,
        p.deadband_deg,
        p.settle_s,
        p.clearance_m,
        p.max_bearing_deg,
    ];
    let cols: Vec<String> = cols.iter().map(|&x| num(x)).collect();
    format!("| {name} | {} |", cols.join(" | "))
}

#[test]
fn scenario_table_matches_the_files() {
    let d = doc();
    let missing: Vec<String> = (0..6).map(scenario_row).filter(|r| !d.contains(r.as_str())).collect();
    assert!(missing.is_empty(), "docs/simulator.md lacks the rows\n{}", missing.join("\n"));
}

#[test]
fn participant_defaults_match_the_code() {
    let d = doc();
    let mut missing = Vec::new();
    for (name, p, q) in [
        ("proficient, qualified", Proficiency::Proficient, Qualification::Qualified),
        ("proficient, unqualified", Proficiency::Proficient, Qualification::Unqualified),
        ("non-proficient, qualified", Proficiency::NonProficient, Qualification::Qualified),
        ("non-proficient, unqualified", Proficiency::NonProficient, Qualification::Unqualified),
    ] {
        let row = participant_row(name, &ParticipantParams::profile(p, q));
        if !d.contains(&row) {
            missing.push(row);
        }
    }
    assert!(missing.is_empty(), "docs/simulator.md lacks the rows\n{}", missing.join("\n"));
}
