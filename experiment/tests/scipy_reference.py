"""scipy.stats on the data sets experiment/tests/scipy.rs sends (JSON on
stdin), one JSON object of results per case on stdout."""
import json
import sys

from scipy import stats


def holm(ps):
    m = len(ps)
    order = sorted(range(m), key=lambda i: ps[i])
    out, running = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * ps[i]))
        out[i] = running
    return out


def run(case):
    kind, d = case["kind"], case["data"]
    if kind == "ttest":
        r = stats.ttest_ind(d[0], d[1])
        return {"statistic": r.statistic, "p": r.pvalue, "df": r.df}
    if kind == "welch":
        r = stats.ttest_ind(d[0], d[1], equal_var=False)
        return {"statistic": r.statistic, "p": r.pvalue, "df": r.df}
    if kind == "paired":
        r = stats.ttest_rel(d[0], d[1])
        return {"statistic": r.statistic, "p": r.pvalue, "df": r.df}
    if kind == "anova":
        r = stats.f_oneway(*d)
        pairs = [(i, j) for i in range(len(d)) for j in range(i + 1, len(d))]
        ps = [stats.ttest_ind(d[i], d[j]).pvalue for i, j in pairs]
        return {"statistic": r.statistic, "p": r.pvalue, "pairs_p": ps, "pairs_holm": holm(ps)}
    if kind == "mwu":
        r = stats.mannwhitneyu(d[0], d[1], alternative="two-sided", method=case["method"])
        return {"statistic": r.statistic, "p": r.pvalue}
    if kind == "kruskal":
        r = stats.kruskal(*d)
        return {"statistic": r.statistic, "p": r.pvalue}
    raise ValueError(kind)


cases = json.load(sys.stdin)
json.dump([{k: float(v) if not isinstance(v, list) else [float(x) for x in v] for k, v in run(c).items()} for c in cases], sys.stdout)
