//! The statistics against scipy.stats on fixed data sets, to 1e-9
//! relative: scipy (from PyPI; the README test command installs it into
//! the test venv, whose Python `PYTHON` names) computes every case, this
//! crate the same, and each figure must agree.

use hugdrl_experiment::stats::{
    kruskal_wallis, mann_whitney_u, one_way_anova, paired_t_test, t_test, welch_t_test, MwuMethod,
};
use serde_json::{json, Value};
use std::io::Write as _;
use std::process::{Command, Stdio};

/// Relative agreement required.
const REL_TOL: f64 = 1e-9;

/// A seeded spread of values: `n` draws from a mean `m`, scale `s` bell
/// (sum of uniforms), rounded to `digits` decimals (rounding makes ties).
fn sample(seed: u64, n: usize, m: f64, s: f64, digits: i32) -> Vec<f64> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut uniform = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1_u64 << 53) as f64
    };
    let scale = 10f64.powi(digits);
    (0..n)
        .map(|_| {
            let z: f64 = (0..4).map(|_| uniform()).sum::<f64>() - 2.0;
            ((m + s * z) * scale).round() / scale
        })
        .collect()
}

fn close(what: &str, got: f64, want: f64) {
    let err = (got - want).abs() / want.abs().max(1e-300);
    assert!(
        err <= REL_TOL || (got - want).abs() < 1e-300,
        "{what}: {got:e} against scipy's {want:e} (relative {err:e})"
    );
}

fn scipy(cases: &Value) -> Vec<Value> {
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scipy_reference.py");
    let mut child = Command::new(&python)
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e} (the README test command installs python3 and scipy)"));
    child.stdin.take().expect("stdin").write_all(cases.to_string().as_bytes()).expect("write the cases");
    let out = child.wait_with_output().expect("scipy's output");
    assert!(
        out.status.success(),
        "scipy reference failed (is scipy installed? `{python} -m pip install scipy`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<Vec<Value>>(&out.stdout).expect("scipy's JSON")
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("no {k} in {v}"))
}

#[test]
fn every_test_agrees_with_scipy() {
    // Data sets: equal and unequal sizes, moderate and small p, ties.
    let a = sample(1, 12, -0.49, 0.05, 4);
    let b = sample(2, 10, -0.55, 0.07, 4);
    let c = sample(3, 9, -0.59, 0.06, 4);
    let d = sample(4, 11, -0.60, 0.08, 4);
    let tied_a = sample(5, 15, 3.0, 2.0, 0);
    let tied_b = sample(6, 13, 4.0, 2.0, 0);
    let small_a = sample(7, 6, 1.0, 1.0, 3);
    let small_b = sample(8, 7, 1.8, 1.0, 3);
    let paired_x = sample(9, 15, 0.8, 0.2, 4);
    let paired_y: Vec<f64> = paired_x.iter().zip(sample(10, 15, 0.1, 0.15, 4)).map(|(x, e)| x - e).collect();
    let cases = json!([
        {"kind": "ttest", "data": [a, b]},
        {"kind": "ttest", "data": [small_a, small_b]},
        {"kind": "welch", "data": [a, d]},
        {"kind": "welch", "data": [small_a, small_b]},
        {"kind": "paired", "data": [paired_x, paired_y]},
        {"kind": "anova", "data": [a, b, c, d]},
        {"kind": "anova", "data": [tied_a, tied_b]},
        {"kind": "mwu", "method": "asymptotic", "data": [tied_a, tied_b]},
        {"kind": "mwu", "method": "asymptotic", "data": [a, b]},
        {"kind": "mwu", "method": "exact", "data": [small_a, small_b]},
        {"kind": "mwu", "method": "auto", "data": [small_a, small_b]},
        {"kind": "kruskal", "data": [a, b, c, d]},
        {"kind": "kruskal", "data": [tied_a, tied_b, sample(11, 8, 3.5, 2.0, 0)]},
    ]);
    let want = scipy(&cases);
    let v =
        |x: &Value| -> Vec<f64> { x.as_array().expect("array").iter().map(|e| e.as_f64().expect("number")).collect() };
    for (i, (case, w)) in cases.as_array().expect("cases").iter().zip(&want).enumerate() {
        let kind = case["kind"].as_str().expect("kind");
        let data: Vec<Vec<f64>> = case["data"].as_array().expect("data").iter().map(v).collect();
        let groups: Vec<&[f64]> = data.iter().map(Vec::as_slice).collect();
        let what = |f: &str| format!("case {i} ({kind}) {f}");
        match kind {
            "ttest" | "welch" | "paired" => {
                let r = match kind {
                    "ttest" => t_test(&data[0], &data[1]),
                    "welch" => welch_t_test(&data[0], &data[1]),
                    _ => paired_t_test(&data[0], &data[1]),
                }
                .expect("valid data");
                close(&what("t"), r.statistic, num(w, "statistic"));
                close(&what("p"), r.p, num(w, "p"));
                close(&what("df"), r.df, num(w, "df"));
            }
            "anova" => {
                let r = one_way_anova(&groups).expect("valid data");
                close(&what("F"), r.f, num(w, "statistic"));
                close(&what("p"), r.p, num(w, "p"));
                for (k, (p, h)) in v(&w["pairs_p"]).into_iter().zip(v(&w["pairs_holm"])).enumerate() {
                    close(&what(&format!("pair {k} p")), r.pairs[k].p, p);
                    close(&what(&format!("pair {k} Holm p")), r.pairs[k].p_holm, h);
                }
            }
            "mwu" => {
                let method = match case["method"].as_str() {
                    Some("exact") => MwuMethod::Exact,
                    Some("asymptotic") => MwuMethod::Asymptotic,
                    _ => MwuMethod::Auto,
                };
                let r = mann_whitney_u(&data[0], &data[1], method).expect("valid data");
                close(&what("U"), r.statistic, num(w, "statistic"));
                close(&what("p"), r.p, num(w, "p"));
            }
            "kruskal" => {
                let r = kruskal_wallis(&groups).expect("valid data");
                close(&what("H"), r.statistic, num(w, "statistic"));
                close(&what("p"), r.p, num(w, "p"));
            }
            other => panic!("unknown case {other}"),
        }
    }
}
