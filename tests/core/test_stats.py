import json
import math

import numpy as np
import pytest
from scipy import stats

from perceptjax.core.stats import (
    geometric_mean_ratio_bootstrap,
    holm,
    paired_interval,
    tost_paired_log_ratio,
    wilcoxon_signed_rank,
)


def _pairs(seed, n=20, shift=0.3, noise=1.0):
    rng = np.random.default_rng(seed)
    b = rng.normal(size=n)
    return b + shift + noise * rng.normal(size=n), b


def _ratio_pairs(seed, n=30, ratio=1.0, noise=0.01):
    rng = np.random.default_rng(seed)
    b = rng.uniform(1.0, 5.0, size=n)
    return b * ratio * np.exp(noise * rng.normal(size=n)), b


# ----------------------------------------------------------------------------- paired_interval


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
def test_paired_interval_matches_scipy_ttest_rel(confidence):
    a, b = _pairs(1)
    mean, lo, hi = paired_interval(a, b, confidence)
    ci = stats.ttest_rel(a, b).confidence_interval(confidence)
    np.testing.assert_allclose([lo, hi], [ci.low, ci.high], rtol=1e-12)
    np.testing.assert_allclose(mean, np.mean(a - b), rtol=1e-12)
    assert lo < mean < hi


def test_paired_interval_contains_true_mean_and_degenerates_for_constant_shift():
    a, b = _pairs(2, n=50, shift=0.3, noise=0.5)
    _, lo, hi = paired_interval(a, b)
    assert lo < 0.3 < hi
    b = np.random.default_rng(3).normal(size=10)
    mean, lo, hi = paired_interval(b + 2.5, b)
    np.testing.assert_allclose([mean, lo, hi], [2.5, 2.5, 2.5], rtol=1e-12)
    assert all(isinstance(x, float) for x in (mean, lo, hi))


def test_paired_interval_fewer_than_two_pairs_is_nan():
    mean, lo, hi = paired_interval([2.0], [1.0])
    assert mean == 1.0 and math.isnan(lo) and math.isnan(hi)
    assert all(math.isnan(x) for x in paired_interval([], []))


# ----------------------------------------------------------------------------- TOST


@pytest.mark.parametrize("seed, ratio", [(0, 1.0), (1, 1.05), (2, 1.12)])
def test_tost_p_values_match_independent_one_sample_t_tests(seed, ratio):
    a, b = _ratio_pairs(seed, ratio=ratio, noise=0.1)
    out = tost_paired_log_ratio(a, b, margin=0.10)
    d = np.log(a / b)
    bound = np.log(1.10)
    p_lower = stats.ttest_1samp(d, -bound, alternative="greater").pvalue
    p_upper = stats.ttest_1samp(d, bound, alternative="less").pvalue
    np.testing.assert_allclose([out["p_lower"], out["p_upper"]], [p_lower, p_upper], rtol=1e-10)
    assert out["p_tost"] == max(out["p_lower"], out["p_upper"])
    np.testing.assert_allclose(out["mean_log_ratio"], d.mean(), rtol=1e-12)
    np.testing.assert_allclose(out["geometric_mean_ratio"], np.exp(d.mean()), rtol=1e-12)
    ci95 = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
    np.testing.assert_allclose(out["ratio_ci95"], np.exp([ci95.low, ci95.high]), rtol=1e-12)
    assert out["n"] == 30 and out["margin"] == 0.10
    json.dumps(out)  # plain Python values only


def test_tost_equivalent_for_ratio_one_not_for_ratio_one_point_five():
    out = tost_paired_log_ratio(*_ratio_pairs(4, ratio=1.0, noise=0.01))
    assert out["equivalent"] is True and out["p_tost"] < 1e-6
    assert 0.99 < out["ratio_ci90"][0] <= out["geometric_mean_ratio"] <= out["ratio_ci90"][1]
    out = tost_paired_log_ratio(*_ratio_pairs(5, ratio=1.5, noise=0.01))
    assert out["equivalent"] is False and out["p_upper"] > 0.99
    np.testing.assert_allclose(out["geometric_mean_ratio"], 1.5, rtol=0.01)


@pytest.mark.parametrize("seed", range(6))
def test_tost_ci90_inside_bounds_iff_equivalent(seed):
    # noise and true ratios around the margin so that both verdicts occur
    ratio = [1.0, 1.08, 1.12, 0.93, 1.03, 0.9][seed]
    a, b = _ratio_pairs(seed, n=12, ratio=ratio, noise=0.08)
    out = tost_paired_log_ratio(a, b, margin=0.10)
    lo, hi = out["ratio_ci90"]
    inside = 1 / 1.10 < lo and hi < 1.10
    assert inside == out["equivalent"]
    assert out["bounds_ratio"] == pytest.approx([1 / 1.10, 1.10])


def test_tost_duality_covers_both_verdicts():
    verdicts = {
        tost_paired_log_ratio(*_ratio_pairs(s, n=12, ratio=r, noise=0.08))["equivalent"]
        for s, r in enumerate([1.0, 1.08, 1.12, 0.93, 1.03, 0.9])
    }
    assert verdicts == {True, False}


def test_tost_constant_ratio_and_small_n():
    b = np.linspace(1.0, 2.0, 5)
    assert tost_paired_log_ratio(1.02 * b, b)["equivalent"] is True
    assert tost_paired_log_ratio(1.2 * b, b)["equivalent"] is False
    out = tost_paired_log_ratio([1.0], [1.0])
    assert out["n"] == 1 and math.isnan(out["p_tost"]) and out["equivalent"] is False
    assert all(math.isnan(x) for x in out["ratio_ci90"])


# ----------------------------------------------------------------------------- bootstrap


def test_bootstrap_constant_ratio_is_exact():
    b = np.random.default_rng(6).uniform(0.5, 3.0, size=15)
    out = geometric_mean_ratio_bootstrap(1.7 * b, b, num_resamples=500)
    np.testing.assert_allclose(out["ratio"], 1.7, rtol=1e-12)
    np.testing.assert_allclose(out["ci"], [1.7, 1.7], rtol=1e-12)
    assert out["n"] == 15


def test_bootstrap_ci_contains_estimate_widens_and_is_reproducible():
    a, b = _ratio_pairs(7, n=25, ratio=1.3, noise=0.2)
    gm = float(np.exp(np.mean(np.log(a / b))))
    widths = []
    for conf in (0.5, 0.8, 0.95, 0.99):
        out = geometric_mean_ratio_bootstrap(a, b, confidence=conf, num_resamples=2000, seed=3)
        lo, hi = out["ci"]
        np.testing.assert_allclose(out["ratio"], gm, rtol=1e-12)
        assert lo < gm < hi
        widths.append(hi - lo)
    assert all(w0 < w1 for w0, w1 in zip(widths, widths[1:], strict=False))
    first = geometric_mean_ratio_bootstrap(a, b, num_resamples=2000, seed=11)
    assert first == geometric_mean_ratio_bootstrap(a, b, num_resamples=2000, seed=11)
    assert first["ci"] != geometric_mean_ratio_bootstrap(a, b, num_resamples=2000, seed=12)["ci"]
    json.dumps(first)


def test_bootstrap_fewer_than_two_pairs():
    out = geometric_mean_ratio_bootstrap([3.0], [2.0])
    assert out["ratio"] == pytest.approx(1.5) and out["n"] == 1
    assert all(math.isnan(x) for x in out["ci"])


# ----------------------------------------------------------------------------- wilcoxon


@pytest.mark.parametrize("alternative", ["two-sided", "greater", "less"])
def test_wilcoxon_matches_scipy(alternative):
    a, b = _pairs(8, n=15, shift=0.2)
    expected = stats.wilcoxon(a - b, alternative=alternative).pvalue
    assert wilcoxon_signed_rank(a, b, alternative) == pytest.approx(expected, rel=1e-12)


def test_wilcoxon_direction_and_edge_cases():
    a, b = _pairs(9, n=20, shift=2.0, noise=0.5)
    assert wilcoxon_signed_rank(a, b, "greater") < 0.01
    assert wilcoxon_signed_rank(a, b, "less") > 0.9
    assert wilcoxon_signed_rank(b, b, "greater") == 1.0
    assert math.isnan(wilcoxon_signed_rank([1.0], [0.0]))
    with pytest.raises(ValueError, match="alternative"):
        wilcoxon_signed_rank(a, b, "bigger")


# ----------------------------------------------------------------------------- holm


def test_holm_hand_computed():
    np.testing.assert_allclose(holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06], rtol=1e-12)
    # cap at 1 and ties
    np.testing.assert_allclose(holm([0.5, 0.5, 0.001]), [1.0, 1.0, 0.003], rtol=1e-12)
    assert holm([]) == []


def test_holm_monotone_and_not_below_raw():
    p = np.random.default_rng(10).uniform(size=40) ** 3
    adj = np.asarray(holm(list(p)))
    order = np.argsort(p)
    assert np.all(np.diff(adj[order]) >= 0)
    assert np.all(adj >= p) and np.all(adj <= 1.0)
    assert all(isinstance(x, float) for x in holm(list(p)))


def test_holm_dict_and_nan_passthrough():
    out = holm({"x": 0.01, "y": float("nan"), "z": 0.04, "w": 0.03})
    assert list(out) == ["x", "y", "z", "w"]
    assert math.isnan(out["y"])
    # NaN does not count toward m: same as the three-value example
    assert [out["x"], out["z"], out["w"]] == pytest.approx([0.03, 0.06, 0.06])
    assert all(math.isnan(x) for x in holm([float("nan")] * 2))
    with pytest.raises(ValueError, match="pvalues"):
        holm([0.1, 1.5])


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "fn",
    [
        paired_interval,
        tost_paired_log_ratio,
        geometric_mean_ratio_bootstrap,
        wilcoxon_signed_rank,
    ],
)
def test_mismatched_lengths_raise(fn):
    with pytest.raises(ValueError, match=r"a and b .*same shape"):
        fn([1.0, 2.0, 3.0], [1.0, 2.0])


@pytest.mark.parametrize("fn", [tost_paired_log_ratio, geometric_mean_ratio_bootstrap])
def test_non_positive_values_raise(fn):
    with pytest.raises(ValueError, match=r"^a must be strictly positive"):
        fn([1.0, 0.0, 2.0], [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match=r"^b must be strictly positive"):
        fn([1.0, 1.0, 2.0], [1.0, -1.0, 1.0])


def test_bad_parameters_raise():
    a, b = [1.0, 2.0, 3.0], [1.1, 2.1, 2.9]
    for margin in (0.0, -0.1):
        with pytest.raises(ValueError, match="margin"):
            tost_paired_log_ratio(a, b, margin=margin)
    with pytest.raises(ValueError, match="alpha"):
        tost_paired_log_ratio(a, b, alpha=0.5)
    with pytest.raises(ValueError, match="confidence"):
        paired_interval(a, b, confidence=1.0)
    with pytest.raises(ValueError, match="confidence"):
        geometric_mean_ratio_bootstrap(a, b, confidence=0.0)
    with pytest.raises(ValueError, match="num_resamples"):
        geometric_mean_ratio_bootstrap(a, b, num_resamples=0)
    with pytest.raises(ValueError, match=r"^b must be finite"):
        paired_interval(a, [1.0, float("nan"), 2.0])
