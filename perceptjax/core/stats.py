"""Statistical tests shared by the experiments' claim checks.

Pure host-side NumPy/SciPy. Paired functions take two samples ``a`` [R] and ``b`` [R] of the
same shape, one value per run (pair ``i`` is ``(a[i], b[i])``); with fewer than two pairs they
return NaN p-values and intervals rather than raising, like :func:`welch`.
"""

from collections.abc import Mapping

import numpy as np
from scipy import stats

__all__ = [
    "welch",
    "paired_interval",
    "tost_paired_log_ratio",
    "geometric_mean_ratio_bootstrap",
    "wilcoxon_signed_rank",
    "holm",
]

_ALTERNATIVES = ("two-sided", "greater", "less")
_NAN = float("nan")


def welch(a, b, alternative: str = "two-sided") -> float:
    """p-value of Welch's unequal-variance t-test of samples ``a`` [R] and ``b`` [R'];
    NaN when either has fewer than two values. ``alternative``: ``"two-sided"``,
    ``"greater"`` (mean of a > mean of b) or ``"less"``."""
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if a.size < 2 or b.size < 2:
        return float("nan")
    return float(stats.ttest_ind(a, b, equal_var=False, alternative=alternative).pvalue)


# ----------------------------------------------------------------------------- validation


def _paired(a, b, positive: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``a``, ``b`` as flat float arrays of one pair per run, after checking them."""
    arrays = []
    for name, x in (("a", a), ("b", b)):
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{name} must be an array of numbers; got {x!r}") from err
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} must be finite; got {int(np.sum(~np.isfinite(x)))} NaN/inf")
        if positive and x.size and not np.all(x > 0):
            raise ValueError(
                f"{name} must be strictly positive (its log is taken); got min {x.min():g}"
            )
        arrays.append(x)
    a, b = arrays
    if a.shape != b.shape:
        raise ValueError(
            f"a and b are paired samples and must have the same shape; got a.shape={a.shape}, "
            f"b.shape={b.shape}"
        )
    return a.ravel(), b.ravel()


def _check_level(name: str, value: float, upper: float = 1.0) -> float:
    value = float(value)
    if not 0.0 < value < upper:
        raise ValueError(f"{name} must lie in (0, {upper:g}); got {value!r}")
    return value


def _mean_se(d: np.ndarray) -> tuple[float, float, int]:
    """Mean, standard error of the mean and degrees of freedom of ``d`` [n], n >= 2."""
    n = d.size
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(n)), n - 1


def _t_interval(mean: float, se: float, df: int, confidence: float) -> tuple[float, float]:
    """Two-sided Student-t interval ``mean ± t_{(1+confidence)/2, df} * se``."""
    half = float(stats.t.ppf(0.5 * (1.0 + confidence), df)) * se if se > 0 else 0.0
    return mean - half, mean + half


# ----------------------------------------------------------------------------- paired tests


def paired_interval(a, b, confidence: float = 0.95) -> tuple[float, float, float]:
    """Paired-t confidence interval of the mean difference ``mean(a - b)``.

    Args:
      a, b: paired samples [R] (same shape; pair ``i`` is ``(a[i], b[i])``), finite.
      confidence: two-sided confidence level in (0, 1).

    Returns:
      ``(mean_diff, lo, hi)`` as Python floats: the sample mean of ``d = a - b`` and the
      interval ``mean_diff ± t_{(1+confidence)/2, R-1} * sd(d) / sqrt(R)`` (the same as
      ``scipy.stats.ttest_rel(a, b).confidence_interval(confidence)``). When every difference
      is equal the interval is degenerate, ``lo == hi == mean_diff``. With fewer than two
      pairs ``lo`` and ``hi`` are NaN (``mean_diff`` is the single difference, or NaN if empty).

    Raises:
      ValueError: shapes of ``a`` and ``b`` differ, non-finite values, or ``confidence``
        outside (0, 1).
    """
    a, b = _paired(a, b)
    confidence = _check_level("confidence", confidence)
    d = a - b
    if d.size < 2:
        return (float(d[0]) if d.size else _NAN), _NAN, _NAN
    mean, se, df = _mean_se(d)
    lo, hi = _t_interval(mean, se, df, confidence)
    return mean, float(lo), float(hi)


def tost_paired_log_ratio(a, b, margin: float = 0.10, alpha: float = 0.05) -> dict:
    """Equivalence of ``a`` and ``b`` on the ratio scale: Schuirmann's two one-sided paired
    t-tests (TOST) on the per-run log ratios ``d = log(a / b)``.

    The equivalence bounds on the log scale are ``(-log(1 + margin), +log(1 + margin))``, i.e.
    on the ratio ``a / b`` the interval ``(1 / (1 + margin), 1 + margin)`` — for the default
    ±10 % margin, ``(0.9091, 1.10)``; symmetric in log space so that swapping ``a`` and ``b``
    gives the same verdict. The two null hypotheses are

      * lower: ``mean(d) <= -log(1 + margin)``, tested with ``t = (mean(d) + log(1 + margin)) /
        se`` against the upper tail of Student t with ``R - 1`` degrees of freedom;
      * upper: ``mean(d) >= +log(1 + margin)``, tested against the lower tail,

    (the p-values of ``scipy.stats.ttest_1samp(d, ∓log(1 + margin), alternative="greater" /
    "less")``). Equivalence is declared when both are rejected at level ``alpha``:
    ``p_tost = max(p_lower, p_upper) < alpha``, which holds exactly when the ``1 - 2 alpha``
    interval of the geometric-mean ratio (``ratio_ci90``) lies strictly inside the bounds.

    Args:
      a, b: paired positive samples [R] (same shape), e.g. a metric of two methods per run.
      margin: relative equivalence margin on the ratio, > 0 (0.10 is ±10 %).
      alpha: level of each one-sided test, in (0, 0.5).

    Returns:
      dict of plain Python ``int``/``float``/``bool``/``list`` (JSON serialisable):
        ``n``: number of pairs R;
        ``mean_log_ratio``: ``mean(d)``;
        ``geometric_mean_ratio``: ``exp(mean(d))``;
        ``ratio_ci90``: ``[lo, hi]``, the ``1 - 2 alpha`` Student-t interval of ``mean(d)``
          mapped through ``exp`` (90 % at the default alpha; the TOST-consistent interval);
        ``ratio_ci95``: ``[lo, hi]``, the ``1 - alpha`` interval likewise (95 % by default);
        ``p_lower``, ``p_upper``, ``p_tost``: the one-sided p-values and their maximum;
        ``equivalent``: ``p_tost < alpha``;
        ``margin``, ``alpha``: the arguments;
        ``bounds_ratio``: ``[1 / (1 + margin), 1 + margin]``.
      With fewer than two pairs the p-values and intervals are NaN and ``equivalent`` is False.

    Raises:
      ValueError: shapes differ, non-finite or non-positive values in ``a`` or ``b``,
        ``margin <= 0`` or ``alpha`` outside (0, 0.5).
    """
    a, b = _paired(a, b, positive=True)
    margin = float(margin)
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin must be > 0 (relative margin on the ratio); got {margin!r}")
    alpha = _check_level("alpha", alpha, upper=0.5)
    bound = float(np.log1p(margin))
    d = np.log(a) - np.log(b)
    n = int(d.size)
    out = {
        "n": n,
        "mean_log_ratio": _NAN,
        "geometric_mean_ratio": _NAN,
        "ratio_ci90": [_NAN, _NAN],
        "ratio_ci95": [_NAN, _NAN],
        "p_lower": _NAN,
        "p_upper": _NAN,
        "p_tost": _NAN,
        "equivalent": False,
        "margin": margin,
        "alpha": alpha,
        "bounds_ratio": [float(np.exp(-bound)), 1.0 + margin],
    }
    if n >= 1:
        out["mean_log_ratio"] = float(d.mean())
        out["geometric_mean_ratio"] = float(np.exp(d.mean()))
    if n < 2:
        return out
    mean, se, df = _mean_se(d)
    if se > 0:
        p_lower = float(stats.t.sf((mean + bound) / se, df))
        p_upper = float(stats.t.cdf((mean - bound) / se, df))
    else:  # every log ratio equal: the one-sided tests are decided without error
        p_lower = 0.0 if mean > -bound else 1.0
        p_upper = 0.0 if mean < bound else 1.0
    p_tost = max(p_lower, p_upper)
    for key, conf in (("ratio_ci90", 1.0 - 2.0 * alpha), ("ratio_ci95", 1.0 - alpha)):
        lo, hi = _t_interval(mean, se, df, conf)
        out[key] = [float(np.exp(lo)), float(np.exp(hi))]
    out.update(p_lower=p_lower, p_upper=p_upper, p_tost=p_tost, equivalent=bool(p_tost < alpha))
    return out


def geometric_mean_ratio_bootstrap(
    a, b, confidence: float = 0.95, num_resamples: int = 10000, seed: int = 0
) -> dict:
    """Geometric mean of the per-run ratios ``a / b`` with a percentile bootstrap interval.

    The estimate is ``exp(mean(log(a) - log(b)))``. The interval resamples the R run indices
    with replacement ``num_resamples`` times (pairs stay together), recomputes the geometric
    mean of each resample and takes the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2``
    quantiles. Vectorised: memory is ``O(num_resamples * R)``.

    Args:
      a, b: paired positive samples [R] (same shape).
      confidence: two-sided confidence level in (0, 1).
      num_resamples: number of bootstrap resamples, >= 1.
      seed: seed of ``np.random.default_rng``; the same seed gives the same interval.

    Returns:
      dict of plain Python values: ``ratio`` (float), ``ci`` ([lo, hi] floats), ``n`` (int, R).
      With fewer than two pairs ``ci`` is ``[nan, nan]`` (``ratio`` is the single ratio, or NaN).

    Raises:
      ValueError: shapes differ, non-finite or non-positive values in ``a`` or ``b``,
        ``confidence`` outside (0, 1) or ``num_resamples < 1``.
    """
    a, b = _paired(a, b, positive=True)
    confidence = _check_level("confidence", confidence)
    if int(num_resamples) != num_resamples or num_resamples < 1:
        raise ValueError(f"num_resamples must be an integer >= 1; got {num_resamples!r}")
    log_ratio = np.log(a) - np.log(b)
    n = int(log_ratio.size)
    ratio = float(np.exp(log_ratio.mean())) if n else _NAN
    if n < 2:
        return {"ratio": ratio, "ci": [_NAN, _NAN], "n": n}
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(int(num_resamples), n))
    means = log_ratio[idx].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 * (1.0 - confidence), 0.5 * (1.0 + confidence)])
    return {"ratio": ratio, "ci": [float(np.exp(lo)), float(np.exp(hi))], "n": n}


def wilcoxon_signed_rank(a, b, alternative: str = "greater") -> float:
    """p-value of the Wilcoxon signed-rank test of the paired differences ``d = a - b``.

    ``scipy.stats.wilcoxon(d, alternative=alternative)`` with its defaults (zero differences
    dropped, exact distribution for small samples without ties, normal approximation else).

    Args:
      a, b: paired samples [R] (same shape), finite.
      alternative: ``"greater"`` (d tends to be positive, a > b), ``"less"`` or
        ``"two-sided"``.

    Returns:
      The p-value as a Python float; 1.0 when every difference is zero (no evidence either
      way); NaN with fewer than two pairs.

    Raises:
      ValueError: shapes differ, non-finite values, or an unknown ``alternative``.
    """
    if alternative not in _ALTERNATIVES:
        raise ValueError(f"alternative must be one of {_ALTERNATIVES}; got {alternative!r}")
    a, b = _paired(a, b)
    d = a - b
    if d.size < 2:
        return _NAN
    if not np.any(d != 0):
        return 1.0
    return float(stats.wilcoxon(d, alternative=alternative).pvalue)


def holm(pvalues):
    """Holm–Bonferroni step-down adjusted p-values, in the input order.

    With the m non-NaN p-values sorted ascending, ``p_(1) <= ... <= p_(m)``, the adjusted
    value of ``p_(k)`` is ``min(1, max_{j <= k} (m - j + 1) * p_(j))``: monotone in the raw
    p-values, never below the raw value, capped at 1. Rejecting the hypotheses whose adjusted
    p-value is below alpha controls the family-wise error rate at alpha. NaN entries stay NaN
    and do not count toward m.

    Args:
      pvalues: a sequence of p-values [m'] in [0, 1] (or NaN), or a mapping name -> p-value.

    Returns:
      ``list[float]`` in the input order, or, for a mapping, a ``dict`` with the same keys
      (same order) mapping to the adjusted p-values.

    Raises:
      ValueError: ``pvalues`` is not one-dimensional or has values outside [0, 1].
    """
    keys = list(pvalues.keys()) if isinstance(pvalues, Mapping) else None
    values = list(pvalues.values()) if keys is not None else pvalues
    try:
        p = np.asarray(values, dtype=float)
    except (TypeError, ValueError) as err:
        raise ValueError(f"pvalues must be numbers; got {pvalues!r}") from err
    if p.ndim != 1:
        raise ValueError(f"pvalues must be one-dimensional; got shape {p.shape}")
    valid = ~np.isnan(p)
    if np.any((p[valid] < 0) | (p[valid] > 1)):
        raise ValueError(f"pvalues must lie in [0, 1] (or be NaN); got {values!r}")
    adjusted = np.full(p.shape, np.nan)
    where = np.flatnonzero(valid)
    m = where.size
    if m:
        order = where[np.argsort(p[where], kind="stable")]
        scaled = (m - np.arange(m)) * p[order]
        adjusted[order] = np.minimum(np.maximum.accumulate(scaled), 1.0)
    out = [float(x) for x in adjusted]
    return dict(zip(keys, out, strict=True)) if keys is not None else out
