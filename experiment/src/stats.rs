//! The tests the paper's experiments report: one-way ANOVA with a post-hoc
//! multiple comparison, Student's, Welch's and the paired t-test, the
//! Mann-Whitney U test and the Kruskal-Wallis H test, each as scipy.stats
//! computes it (checked to 1e-9 relative against scipy in
//! `experiment/tests/scipy.rs`). The distributions' tails come from
//! statrs's regularised incomplete beta and gamma functions and its erfc.
//!
//! The post-hoc comparison after an ANOVA is Holm's step-down correction of
//! the pairwise Student t-tests, not Tukey's HSD: the studentised range
//! distribution Tukey's test needs is in neither statrs nor another
//! maintained Rust crate, and Holm's method controls the family-wise error
//! rate at the same level for any number of groups.

use statrs::function::beta::beta_reg;
use statrs::function::erf::erfc;
use statrs::function::gamma::gamma_ur;

/// Why a test could not be computed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StatsError {
    /// Fewer observations than the test needs.
    #[error("{test}: {needed} observations needed in {what}, got {got}")]
    TooFew {
        /// The test.
        test: &'static str,
        /// Which sample or group.
        what: String,
        /// How many it needs.
        needed: usize,
        /// How many it has.
        got: usize,
    },
    /// A value that is not finite.
    #[error("{test}: value {index} of {what} is not finite")]
    NotFinite {
        /// The test.
        test: &'static str,
        /// Which sample or group.
        what: String,
        /// Its index.
        index: usize,
    },
    /// Paired samples of different lengths.
    #[error("paired t-test: {0} and {1} observations; pairs need equal counts")]
    Unpaired(usize, usize),
    /// No variation at all: the statistic is undefined.
    #[error("{0}: every observation is equal, the statistic is undefined")]
    NoVariance(&'static str),
}

/// A test statistic and its two-sided p-value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestResult {
    /// The statistic (t, U, H or F).
    pub statistic: f64,
    /// Degrees of freedom (t, F: the first; H: k − 1; U: none).
    pub df: f64,
    /// Two-sided p-value.
    pub p: f64,
}

/// One-way ANOVA.
#[derive(Clone, Debug, PartialEq)]
pub struct Anova {
    /// F = MS_between / MS_within.
    pub f: f64,
    /// k − 1.
    pub df_between: f64,
    /// N − k.
    pub df_within: f64,
    /// P(F′ ≥ F).
    pub p: f64,
    /// Holm-adjusted pairwise Student t-tests, (i, j, t, adjusted p) with i < j.
    pub pairs: Vec<Pair>,
}

/// One pair of a post-hoc comparison.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pair {
    /// First group's index.
    pub i: usize,
    /// Second group's index.
    pub j: usize,
    /// Mean of i minus mean of j.
    pub diff: f64,
    /// Student's t of the pair.
    pub t: f64,
    /// The unadjusted two-sided p.
    pub p: f64,
    /// Holm's adjusted p.
    pub p_holm: f64,
}

fn check(test: &'static str, what: impl Fn() -> String, x: &[f64], needed: usize) -> Result<(), StatsError> {
    if x.len() < needed {
        return Err(StatsError::TooFew { test, what: what(), needed, got: x.len() });
    }
    if let Some(index) = x.iter().position(|v| !v.is_finite()) {
        return Err(StatsError::NotFinite { test, what: what(), index });
    }
    Ok(())
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// The mean and the sample SD (n − 1 in the denominator) of `x`; the SD is
/// NaN below two values and both are NaN for none.
#[must_use]
pub fn mean_sd(x: &[f64]) -> (f64, f64) {
    let sd = if x.len() > 1 { (sum_sq_dev(x) / (x.len() - 1) as f64).sqrt() } else { f64::NAN };
    (mean(x), sd)
}

/// Σ (x − mean)².
fn sum_sq_dev(x: &[f64]) -> f64 {
    let m = mean(x);
    x.iter().map(|v| (v - m) * (v - m)).sum()
}

/// P(|T| ≥ |t|) for Student's t with `df` degrees of freedom.
fn t_two_sided(t: f64, df: f64) -> f64 {
    if t.is_nan() {
        return f64::NAN;
    }
    beta_reg(0.5 * df, 0.5, df / (df + t * t)).min(1.0)
}

/// P(F′ ≥ f) for Fisher's F(d1, d2).
fn f_sf(f: f64, d1: f64, d2: f64) -> f64 {
    if f <= 0.0 {
        return 1.0;
    }
    beta_reg(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f))
}

/// P(χ²_k ≥ x).
fn chi2_sf(x: f64, k: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    gamma_ur(0.5 * k, 0.5 * x)
}

/// P(Z ≥ z) for the standard normal.
fn norm_sf(z: f64) -> f64 {
    0.5 * erfc(z / std::f64::consts::SQRT_2)
}

/// Student's t-test of two independent samples with equal variances
/// (`scipy.stats.ttest_ind(x, y)`).
///
/// # Errors
/// Fewer than 2 observations in a sample, a value that is not finite, or
/// no variance at all.
pub fn t_test(x: &[f64], y: &[f64]) -> Result<TestResult, StatsError> {
    check("t-test", || "the first sample".into(), x, 2)?;
    check("t-test", || "the second sample".into(), y, 2)?;
    let (n1, n2) = (x.len() as f64, y.len() as f64);
    let df = n1 + n2 - 2.0;
    let pooled = (sum_sq_dev(x) + sum_sq_dev(y)) / df;
    if pooled == 0.0 {
        return Err(StatsError::NoVariance("t-test"));
    }
    let t = (mean(x) - mean(y)) / (pooled * (1.0 / n1 + 1.0 / n2)).sqrt();
    Ok(TestResult { statistic: t, df, p: t_two_sided(t, df) })
}

/// Welch's t-test of two independent samples
/// (`scipy.stats.ttest_ind(x, y, equal_var=False)`).
///
/// # Errors
/// As [`t_test`].
pub fn welch_t_test(x: &[f64], y: &[f64]) -> Result<TestResult, StatsError> {
    check("Welch's t-test", || "the first sample".into(), x, 2)?;
    check("Welch's t-test", || "the second sample".into(), y, 2)?;
    let (n1, n2) = (x.len() as f64, y.len() as f64);
    let (v1, v2) = (sum_sq_dev(x) / (n1 - 1.0) / n1, sum_sq_dev(y) / (n2 - 1.0) / n2);
    if v1 + v2 == 0.0 {
        return Err(StatsError::NoVariance("Welch's t-test"));
    }
    let t = (mean(x) - mean(y)) / (v1 + v2).sqrt();
    let df = (v1 + v2).powi(2) / (v1 * v1 / (n1 - 1.0) + v2 * v2 / (n2 - 1.0));
    Ok(TestResult { statistic: t, df, p: t_two_sided(t, df) })
}

/// The paired t-test (`scipy.stats.ttest_rel(x, y)`): a one-sample t-test of
/// x − y against 0.
///
/// # Errors
/// Samples of different lengths, fewer than 2 pairs, a value that is not
/// finite, or differences that are all equal.
pub fn paired_t_test(x: &[f64], y: &[f64]) -> Result<TestResult, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::Unpaired(x.len(), y.len()));
    }
    let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    check("paired t-test", || "the differences".into(), &d, 2)?;
    let n = d.len() as f64;
    let var = sum_sq_dev(&d) / (n - 1.0);
    if var == 0.0 {
        return Err(StatsError::NoVariance("paired t-test"));
    }
    let t = mean(&d) / (var / n).sqrt();
    Ok(TestResult { statistic: t, df: n - 1.0, p: t_two_sided(t, n - 1.0) })
}

/// One-way ANOVA of `groups` (`scipy.stats.f_oneway`) with Holm-adjusted
/// pairwise Student t-tests.
///
/// # Errors
/// Fewer than 2 groups, a group of fewer than 2, a value that is not
/// finite, or no variance within the groups.
pub fn one_way_anova(groups: &[&[f64]]) -> Result<Anova, StatsError> {
    if groups.len() < 2 {
        return Err(StatsError::TooFew { test: "ANOVA", what: "groups".into(), needed: 2, got: groups.len() });
    }
    for (g, x) in groups.iter().enumerate() {
        check("ANOVA", || format!("group {g}"), x, 2)?;
    }
    let all: Vec<f64> = groups.iter().flat_map(|g| g.iter().copied()).collect();
    let grand = mean(&all);
    let ss_between: f64 = groups.iter().map(|g| g.len() as f64 * (mean(g) - grand).powi(2)).sum();
    let ss_within: f64 = groups.iter().map(|g| sum_sq_dev(g)).sum();
    let (k, n) = (groups.len() as f64, all.len() as f64);
    let (df_between, df_within) = (k - 1.0, n - k);
    if ss_within == 0.0 {
        return Err(StatsError::NoVariance("ANOVA"));
    }
    let f = (ss_between / df_between) / (ss_within / df_within);
    let mut pairs = Vec::new();
    for i in 0..groups.len() {
        for j in i + 1..groups.len() {
            // Two groups without spread have no t (scipy: nan): no row.
            let Ok(r) = t_test(groups[i], groups[j]) else { continue };
            pairs.push(Pair { i, j, diff: mean(groups[i]) - mean(groups[j]), t: r.statistic, p: r.p, p_holm: r.p });
        }
    }
    holm(&mut pairs);
    Ok(Anova { f, df_between, df_within, p: f_sf(f, df_between, df_within), pairs })
}

/// Paired t-tests between every two groups (value k of one against value k
/// of the other: the same participant), Holm-adjusted; a pair that cannot be
/// tested (unequal lengths, no spread in the differences) is left out.
#[must_use]
pub fn paired_comparisons(groups: &[&[f64]]) -> Vec<Pair> {
    let mut pairs = Vec::new();
    for i in 0..groups.len() {
        for j in i + 1..groups.len() {
            if let Ok(r) = paired_t_test(groups[i], groups[j]) {
                pairs.push(Pair { i, j, diff: mean(groups[i]) - mean(groups[j]), t: r.statistic, p: r.p, p_holm: r.p });
            }
        }
    }
    holm(&mut pairs);
    pairs
}

/// Holm's step-down adjustment: the i-th smallest of m p-values times
/// (m − i), made monotone, capped at 1.
fn holm(pairs: &mut [Pair]) {
    let m = pairs.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| pairs[a].p.total_cmp(&pairs[b].p));
    let mut running = 0.0_f64;
    for (rank, &i) in order.iter().enumerate() {
        running = running.max(((m - rank) as f64 * pairs[i].p).min(1.0));
        pairs[i].p_holm = running;
    }
}

/// Average ranks (1-based) of `x` and the sizes of its groups of ties.
fn ranks(x: &[f64]) -> (Vec<f64>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut ties = Vec::new();
    let mut i = 0;
    while i < idx.len() {
        let mut j = i + 1;
        while j < idx.len() && x[idx[j]] == x[idx[i]] {
            j += 1;
        }
        let avg = (i + j + 1) as f64 / 2.0;
        for &k in &idx[i..j] {
            r[k] = avg;
        }
        ties.push(j - i);
        i = j;
    }
    (r, ties)
}

/// Σ (t³ − t) over groups of ties.
fn tie_sum(ties: &[usize]) -> f64 {
    ties.iter().map(|&t| (t as f64).powi(3) - t as f64).sum()
}

/// How the Mann-Whitney p-value is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MwuMethod {
    /// The exact null distribution of U (no ties allowed).
    Exact,
    /// The normal approximation with the tie correction of the variance and
    /// a continuity correction of 0.5.
    Asymptotic,
    /// scipy's default: exact when both samples have at most 8 observations
    /// and there is no tie, asymptotic otherwise.
    Auto,
}

/// Samples at most this large (both) and free of ties get the exact test
/// under [`MwuMethod::Auto`] (scipy's threshold).
pub const MWU_EXACT_MAX_N: usize = 8;

/// The Mann-Whitney U test, two-sided (`scipy.stats.mannwhitneyu(x, y,
/// method=…)`): the statistic is U of `x`.
///
/// # Errors
/// An empty sample, or a value that is not finite.
pub fn mann_whitney_u(x: &[f64], y: &[f64], method: MwuMethod) -> Result<TestResult, StatsError> {
    check("Mann-Whitney U", || "the first sample".into(), x, 1)?;
    check("Mann-Whitney U", || "the second sample".into(), y, 1)?;
    let (n1, n2) = (x.len(), y.len());
    let all: Vec<f64> = x.iter().chain(y).copied().collect();
    let (r, ties) = ranks(&all);
    let r1: f64 = r[..n1].iter().sum();
    let u1 = r1 - (n1 * (n1 + 1)) as f64 / 2.0;
    let u2 = (n1 * n2) as f64 - u1;
    let u = u1.max(u2);
    let tied = ties.iter().any(|&t| t > 1);
    let exact = match method {
        MwuMethod::Exact => true,
        MwuMethod::Asymptotic => false,
        MwuMethod::Auto => n1 <= MWU_EXACT_MAX_N && n2 <= MWU_EXACT_MAX_N && !tied,
    };
    let p = if exact {
        2.0 * mwu_exact_sf(u.round() as usize, n1.min(n2), n1.max(n2))
    } else {
        let (a, b, n) = (n1 as f64, n2 as f64, (n1 + n2) as f64);
        let s = (a * b / 12.0 * ((n + 1.0) - tie_sum(&ties) / (n * (n - 1.0)))).sqrt();
        2.0 * norm_sf((u - a * b / 2.0 - 0.5) / s)
    };
    Ok(TestResult { statistic: u1, df: f64::NAN, p: p.clamp(0.0, 1.0) })
}

/// P(U ≥ u) under the null for samples of m and n: the arrangements of the
/// m + n ranks counted by U, built from c(i, j) = c(i − 1, j) shifted by j
/// (the largest value is an x, above all j y's) + c(i, j − 1).
fn mwu_exact_sf(u: usize, m: usize, n: usize) -> f64 {
    if u > m * n {
        return 0.0;
    }
    let mut c: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); n + 1]; m + 1];
    for i in 0..=m {
        for j in 0..=n {
            let mut counts = vec![0.0; i * j + 1];
            if i == 0 || j == 0 {
                counts[0] = 1.0;
            } else {
                for (v, &w) in c[i - 1][j].iter().enumerate() {
                    counts[v + j] += w;
                }
                for (v, &w) in c[i][j - 1].iter().enumerate() {
                    counts[v] += w;
                }
            }
            c[i][j] = counts;
        }
    }
    let counts = &c[m][n];
    counts[u..].iter().sum::<f64>() / counts.iter().sum::<f64>()
}

/// The Kruskal-Wallis H test with the tie correction
/// (`scipy.stats.kruskal(*groups)`).
///
/// # Errors
/// Fewer than 2 groups, an empty group, a value that is not finite, or all
/// values equal.
pub fn kruskal_wallis(groups: &[&[f64]]) -> Result<TestResult, StatsError> {
    if groups.len() < 2 {
        return Err(StatsError::TooFew { test: "Kruskal-Wallis", what: "groups".into(), needed: 2, got: groups.len() });
    }
    for (g, x) in groups.iter().enumerate() {
        check("Kruskal-Wallis", || format!("group {g}"), x, 1)?;
    }
    let all: Vec<f64> = groups.iter().flat_map(|g| g.iter().copied()).collect();
    let n = all.len() as f64;
    let (r, ties) = ranks(&all);
    let mut at = 0;
    let mut h = 0.0;
    for g in groups {
        let sum: f64 = r[at..at + g.len()].iter().sum();
        h += sum * sum / g.len() as f64;
        at += g.len();
    }
    h = 12.0 / (n * (n + 1.0)) * h - 3.0 * (n + 1.0);
    let correction = 1.0 - tie_sum(&ties) / (n * n * n - n);
    if correction == 0.0 {
        return Err(StatsError::NoVariance("Kruskal-Wallis"));
    }
    h /= correction;
    let df = groups.len() as f64 - 1.0;
    Ok(TestResult { statistic: h, df, p: chi2_sf(h, df) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_sd_is_the_sample_sd() {
        let (m, sd) = mean_sd(&[1.0, 2.0, 3.0, 4.0]);
        // SD² = (2.25 + 0.25 + 0.25 + 2.25) / 3 = 5 / 3.
        assert_eq!((m, sd), (2.5, (5.0_f64 / 3.0).sqrt()));
        let (m, sd) = mean_sd(&[7.0]);
        assert!(m == 7.0 && sd.is_nan());
        assert!(mean_sd(&[]).0.is_nan());
    }

    #[test]
    fn ranks_average_ties() {
        let (r, ties) = ranks(&[3.0, 1.0, 3.0, 2.0]);
        assert_eq!(r, vec![3.5, 1.0, 3.5, 2.0]);
        assert_eq!(tie_sum(&ties), 6.0);
    }

    #[test]
    fn exact_mann_whitney_counts_every_arrangement() {
        // m = n = 2: U ∈ {0,1,2,2,3,4} over the 6 arrangements.
        assert!((mwu_exact_sf(4, 2, 2) - 1.0 / 6.0).abs() < 1e-15);
        assert!((mwu_exact_sf(3, 2, 2) - 2.0 / 6.0).abs() < 1e-15);
        assert!((mwu_exact_sf(2, 2, 2) - 4.0 / 6.0).abs() < 1e-15);
        assert!((mwu_exact_sf(0, 2, 2) - 1.0).abs() < 1e-15);
    }

    #[test]
    fn holm_is_monotone_and_capped() {
        let mk = |p| Pair { i: 0, j: 1, diff: 0.0, t: 0.0, p, p_holm: p };
        let mut v = vec![mk(0.01), mk(0.04), mk(0.03)];
        holm(&mut v);
        let adj: Vec<f64> = v.iter().map(|p| p.p_holm).collect();
        assert_eq!(adj, vec![0.03, 0.06, 0.06]);
        let mut v = vec![mk(0.6), mk(0.9)];
        holm(&mut v);
        assert_eq!((v[0].p_holm, v[1].p_holm), (1.0, 1.0));
    }

    #[test]
    fn bad_input_names_the_place() {
        assert_eq!(
            t_test(&[1.0], &[1.0, 2.0]),
            Err(StatsError::TooFew { test: "t-test", what: "the first sample".into(), needed: 2, got: 1 })
        );
        assert!(matches!(one_way_anova(&[&[1.0, 2.0], &[1.0, f64::NAN]]), Err(StatsError::NotFinite { index: 1, .. })));
        assert_eq!(paired_t_test(&[1.0, 2.0], &[1.0]), Err(StatsError::Unpaired(2, 1)));
        assert_eq!(kruskal_wallis(&[&[1.0, 1.0], &[1.0]]), Err(StatsError::NoVariance("Kruskal-Wallis")));
    }
}
