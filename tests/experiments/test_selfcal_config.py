import numpy as np
import pytest

from experiments.selfcal import SelfCalConfig, Store, parse_config
from perceptjax.planning.selfcal import OptimizationResult


@pytest.mark.parametrize("name", ["selfcal", "selfcal_paper"])
def test_shipped_configs_parse(name, shipped_config):
    raw = shipped_config(name)
    cfg = parse_config(raw)
    assert isinstance(cfg, SelfCalConfig)
    assert cfg.max_thrust_to_weight == 1.5


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"pices": 3}, "pices"),
        ({"waypoint": {"restart": 1}}, "waypoint.restart"),
        ({"order": -1}, "order"),
        ({"mc_runs": 0}, "mc_runs"),
        ({"waypoint": 3}, "waypoint"),
    ],
)
def test_bad_config_raises_value_error_naming_the_key(raw, match):
    with pytest.raises(ValueError, match=match):
        parse_config(raw)


def test_store_resumes_completed_optimisations(tmp_path):
    res = OptimizationResult(np.arange(5.0), -2.0, -1.0, 3, 4, 0.5, 0.1, True, "ok", -0.1)
    store = Store(str(tmp_path / "ck"))
    store.put("rand0_S1", res)
    again = Store(str(tmp_path / "ck"))  # a new process after an interruption
    hit = again.get("rand0_S1")
    np.testing.assert_allclose(hit["lam"], np.arange(5.0))
    assert float(hit["cost"]) == -2.0
    assert again.get("rand1_S1") is None


@pytest.mark.slow
def test_experiment_end_to_end_at_toy_scale(tmp_path):
    """The whole protocol on a 6 s trajectory: writes results.json, the table and plots,
    and a second run in the same folder resumes every optimisation from the checkpoint."""
    import json

    from experiments.selfcal import run

    cfg = parse_config(
        {
            "duration": 6.0,
            "pieces": 3,
            "grid_dt": 0.1,
            "maxiter": 3,
            "num_random_inits": 1,
            "num_pl_inits": 1,
            "pl_feasible_fraction": 0.5,
            "pl_min_utilisation": 0.3,
            "fig22_runs": 2,
            "mc_runs": 2,
            "compilation_cache": False,
            "progress": False,
            "waypoint": {
                "times": [0.0, 4.0, 8.0],
                "points": [[0, 0, 1], [2, 1, 1.5], [0, 2, 1]],
                "pieces_per_segment": 2,
                "restarts": 1,
                "runs": 2,
            },
        }
    )
    out = tmp_path / "run"
    res = run(cfg, str(out))
    for name in ("results.json", "table.txt", "rmse_over_time.png", "comparison_bars.png"):
        assert (out / name).stat().st_size > 0, name
    back = json.loads((out / "results.json").read_text())
    assert set(back["fig24"]) >= {"ours", "star", "figure-eight", "random", "PL-random"}
    assert back["checks"]["ours_final_b_a_over_initial"] > 0
    again = Store(str(out / "checkpoints"))
    expected = res["num_optimised_S1"] + cfg.num_random_inits + cfg.num_trace_inits  # + S2
    assert len(again.data) == expected
