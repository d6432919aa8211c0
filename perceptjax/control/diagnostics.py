"""Diagnostics of GPS runs: non-finite reports and PILQR's step rule around contact (E5)."""

import numpy as np

__all__ = ["check_finite", "step_rule_at_contact"]


def check_finite(metrics, iteration: int, condition: int) -> None:
    """Raises ``FloatingPointError`` naming the iteration and condition if an update produced
    NaN/inf dynamics, costs or policy (instead of propagating them)."""
    for key, what in (
        ("finite_cost", "costs"),
        ("finite_dynamics", "fitted dynamics"),
        ("finite_replay", "model replay (residual costs-to-go)"),
        ("finite_lqr", "LQR-FLM policy"),
        ("finite_policy", "updated policy"),
    ):
        if not bool(metrics[key]):
            raise FloatingPointError(
                f"non-finite {what} at iteration {iteration}, condition {condition}."
            )


def step_rule_at_contact(rho, mult, contact, window=3, gap=5):
    """Spec E5: does ρ_t peak, and the step multiplier μ_t dip, around first contact?

    ``rho``, ``mult`` [S, I, M, T] (seeds, iterations, conditions, time) and ``contact``
    [S, I, M] (median first-contact step of each iteration's samples, NaN where the object
    never moved). For every (seed, iteration, condition) whose contact step c satisfies
    ``gap + 1 <= c <= T - window - 1``, the contact window is t in [c − window, c + window],
    the free-space segment t < c − gap and the later segment t > c + gap. Returns the number
    of such cases, the fraction in which the window's mean ρ exceeds the free segment's (and
    μ is below it), the fraction in which it is a peak (above both the free and the later
    segment; a ρ_t that merely grows with t passes the first test, not this one), the means,
    and the median offset of argmax_t ρ_t from c.
    """
    rho, mult, contact = np.asarray(rho), np.asarray(mult), np.asarray(contact)
    if rho.ndim != 4 or mult.shape != rho.shape or contact.shape != rho.shape[:3]:
        raise ValueError(
            f"rho and mult must be [S, I, M, T] and contact [S, I, M]; got rho {rho.shape}, "
            f"mult {mult.shape}, contact {contact.shape}"
        )
    T = rho.shape[-1]
    r_win, r_free, m_win, m_free, offsets, peak = [], [], [], [], [], []
    for idx in np.ndindex(contact.shape):
        c = contact[idx]
        if not np.isfinite(c) or c < gap + 1 or c > T - window - 1:
            continue
        c = int(round(c))
        win = slice(c - window, c + window + 1)
        free = slice(0, c - gap)
        r, m = rho[idx], mult[idx]
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(m))):
            continue
        r_win.append(r[win].mean())
        r_free.append(r[free].mean())
        m_win.append(m[win].mean())
        m_free.append(m[free].mean())
        offsets.append(int(np.argmax(r)) - c)
        later = r[c + gap + 1 :]
        peak.append(r_win[-1] > r_free[-1] and (later.size == 0 or r_win[-1] > later.mean()))
    n = len(r_win)
    if n == 0:
        return {"cases": 0}
    r_win, r_free, m_win, m_free = map(np.asarray, (r_win, r_free, m_win, m_free))
    return {
        "cases": n,
        "rho_higher_at_contact": float(np.mean(r_win > r_free)),
        "rho_peak_at_contact": float(np.mean(peak)),
        "mult_lower_at_contact": float(np.mean(m_win < m_free)),
        "rho_contact_mean": float(r_win.mean()),
        "rho_free_mean": float(r_free.mean()),
        "mult_contact_mean": float(m_win.mean()),
        "mult_free_mean": float(m_free.mean()),
        "rho_argmax_offset_median": float(np.median(offsets)),
        "median_contact_step": float(np.nanmedian(contact)),
    }
