"""Statistical tests shared by the experiments' claim checks."""

import numpy as np
from scipy import stats

__all__ = ["welch"]


def welch(a, b, alternative: str = "two-sided") -> float:
    """p-value of Welch's unequal-variance t-test of samples ``a`` [R] and ``b`` [R'];
    NaN when either has fewer than two values. ``alternative``: ``"two-sided"``,
    ``"greater"`` (mean of a > mean of b) or ``"less"``."""
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if a.size < 2 or b.size < 2:
        return float("nan")
    return float(stats.ttest_ind(a, b, equal_var=False, alternative=alternative).pvalue)
