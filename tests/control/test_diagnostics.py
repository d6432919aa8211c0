"""GPS diagnostics: E5's step-rule-at-contact summary on synthetic profiles."""

import numpy as np
import pytest

from perceptjax.control.diagnostics import step_rule_at_contact


def test_step_rule_at_contact_finds_a_peak_and_a_dip():
    """E5's summary: ρ peaks and μ dips in a window around the contact step (synthetic
    profiles with a known answer); cases without contact or too early are skipped."""
    S, I, M, T = 2, 3, 2, 40
    rho = np.full((S, I, M, T), 0.1)
    mult = np.ones((S, I, M, T))
    contact = np.full((S, I, M), 20.0)
    rho[..., 19:23] = 0.9
    mult[..., 18:24] = 0.2
    contact[0, 0, 0] = np.nan  # never touched
    contact[0, 0, 1] = 3.0  # too early for a free-space segment
    rho[1, 2, 1] = 0.1  # one case without a peak or a dip
    mult[1, 2, 1] = 1.0
    out = step_rule_at_contact(rho, mult, contact)
    assert out["cases"] == S * I * M - 2
    np.testing.assert_allclose(out["rho_higher_at_contact"], 9 / 10)
    np.testing.assert_allclose(out["mult_lower_at_contact"], 9 / 10)
    np.testing.assert_allclose(out["rho_peak_at_contact"], 9 / 10)
    assert out["rho_contact_mean"] > out["rho_free_mean"]
    assert out["rho_argmax_offset_median"] == -1.0
    assert step_rule_at_contact(rho, mult, np.full((S, I, M), np.nan)) == {"cases": 0}
    # A ρ_t that only grows with t is higher at contact than before it, but not a peak.
    ramp = np.broadcast_to(np.linspace(0.0, 1.0, T), rho.shape)
    grow = step_rule_at_contact(ramp, mult, np.full((S, I, M), 20.0))
    assert grow["rho_higher_at_contact"] == 1.0 and grow["rho_peak_at_contact"] == 0.0
    with pytest.raises(ValueError, match="contact"):
        step_rule_at_contact(rho, mult, contact[0])
