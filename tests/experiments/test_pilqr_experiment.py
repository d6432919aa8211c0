"""Chapter-6 experiment: shipped configs parse, bad keys are named, a tiny point-mass run
writes its results and resumes from its per-iteration checkpoint."""

import json
import os

import numpy as np
import pytest

from experiments.pilqr import (
    PILQRExperimentConfig,
    check_config,
    run,
    run_fingerprint,
    step_rule_at_contact,
)
from experiments.selfcal import parse_config


@pytest.mark.parametrize(
    "name",
    [
        "pilqr",
        "pilqr_paper",
        "pilqr_reacher",
        "pilqr_reacher_paper",
        "pilqr_door",
        "pilqr_door_paper",
    ],
)
def test_shipped_configs_parse(name, shipped_config):
    raw = shipped_config(name)
    cfg = check_config(parse_config(raw, PILQRExperimentConfig))
    assert cfg.task in ("gripper_pusher", "reacher", "door_opening")


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"sample": 3}, "sample"),
        ({"task": "hockey"}, "task"),
        ({"algorithms": ["trpo"]}, "algorithms"),
        ({"samples": 1}, "samples"),
        ({"sigma0": 0.0}, "sigma0"),
        ({"samples": 3, "pi2_epsilon": 1.2}, "pi2_epsilon"),
        ({"replay": "twice"}, "replay"),
        ({"sac_grad_updates": 0}, "sac_grad_updates"),
        ({"goal_ramp": "cubic"}, "goal_ramp"),
        ({"step_base": [0.4]}, "step_base"),
        ({"step_base": [0.4, 0.0]}, "step_base"),
        ({"covariance_damping": -1.0}, "covariance_damping"),
        ({"baseline_evals": 0}, "baseline_evals"),
    ],
)
def test_bad_config_is_named(raw, match):
    with pytest.raises(ValueError, match=match):
        check_config(parse_config(raw, PILQRExperimentConfig))


def test_goal_ramp_outside_the_pusher_warns():
    with pytest.warns(UserWarning, match="goal_ramp"):
        check_config(
            parse_config({"task": "reacher", "goal_ramp": "quadratic"}, PILQRExperimentConfig)
        )


def test_tiny_run_writes_results_and_resumes(tmp_path, capsys):
    base = dict(
        task="point_mass",
        algorithms=("pilqr",),
        conditions=(0, 1),
        samples=6,
        prior_max_clusters=2,
        prior_em_iters=5,
        progress=True,
        compilation_cache=False,
    )
    cfg = check_config(PILQRExperimentConfig(iterations=2, **base))
    out1 = run(cfg, str(tmp_path))
    with open(os.path.join(tmp_path, "results.json")) as fh:
        saved = json.load(fh)
    assert saved["summary"]["pilqr"]["episodes_per_condition"] == 12
    assert os.path.exists(os.path.join(tmp_path, "learning_curves.png"))
    assert os.path.exists(os.path.join(tmp_path, "step_rule.png"))
    # Extending the run resumes after iteration 2 and keeps the first two iterations.
    cfg3 = check_config(PILQRExperimentConfig(iterations=3, **base))
    assert run_fingerprint(cfg3) == run_fingerprint(cfg)
    capsys.readouterr()
    out2 = run(cfg3, str(tmp_path))
    assert "resuming after iteration 2" in capsys.readouterr().out
    h1, h2 = out1["history"]["pilqr"][0], out2["history"]["pilqr"][0]
    np.testing.assert_allclose(h2["final_distance"][:2], h1["final_distance"])
    assert h2["final_distance"].shape == (3, 2)


def test_mdgps_network_learns_point_mass_from_random_starts(tmp_path):
    """MDGPS-PILQR: the network, trained only on the four corner conditions, reaches the goal
    from random starts in the square (a learning threshold on a small real problem)."""
    cfg = check_config(
        PILQRExperimentConfig(
            task="point_mass",
            algorithms=("pilqr",),
            conditions=None,
            samples=8,
            iterations=7,
            mdgps=True,
            sgd_steps=1000,
            test_episodes=20,
            prior_max_clusters=2,
            prior_em_iters=5,
            progress=False,
            compilation_cache=False,
        )
    )
    out = run(cfg, str(tmp_path))
    g = out["history"]["pilqr"][0]["global_final_distance"]
    assert g[0] > 0.2
    assert g[-1] < 0.06
    gs = out["history"]["pilqr"][0]["global_success"]
    assert gs[0] == 0.0 and gs[-1] > 0.5
    assert out["checks"]["mdgps_pilqr_network_success"] == gs[-1]
    assert out["history"]["pilqr"][0]["success"].shape == (7, 4)
    assert out["summary"]["pilqr"]["total_episodes"] == 4 * 8 * 7
    assert os.path.exists(os.path.join(tmp_path, "network_policies.png"))


def test_baselines_need_mdgps():
    with pytest.raises(ValueError, match="mdgps"):
        check_config(PILQRExperimentConfig(task="reacher", baselines=("ppo",)))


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
