"""Chapter-4 experiment: shipped configs parse, bad keys are named, a tiny run writes its
results and resumes from its checkpoint."""

import dataclasses
import json
import os

import pytest

from experiments.articulation import ArticulationConfig, check_config, passive_fit, run
from experiments.selfcal import parse_config
from perceptjax.io import ResultStore


@pytest.mark.parametrize("name", ["articulation", "articulation_paper"])
def test_shipped_configs_parse(name, shipped_config):
    raw = shipped_config(name)
    cfg = check_config(parse_config(raw, ArticulationConfig))
    assert cfg.particles == 500 and cfg.comparison_actions == 7


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"particle": 100}, "particle"),
        ({"scenarios": ["fridge"], "scenario_actions": [1]}, "fridge"),
        ({"scenario_actions": [1]}, "scenario_actions"),
        ({"comparison_strategies": ["greedy"]}, "strategy"),
        ({"particles": 30}, "particles"),
        ({"scenario_mode": "magic"}, "scenario_mode"),
        ({"visual_poses": "some"}, "visual_poses"),
        ({"gamma_calibration": ["eraser"]}, "gamma_calibration"),
        ({"gamma_calibration_step_deg": 0.0}, "gamma_calibration_step_deg"),
    ],
)
def test_bad_config_is_named(raw, match):
    with pytest.raises(ValueError, match=match):
        check_config(parse_config(raw, ArticulationConfig))


def test_tiny_run_writes_results_and_resumes(tmp_path, capsys):
    cfg = ArticulationConfig(
        particles=40,
        comparison_strategies=("kl",),
        comparison_runs=1,
        comparison_actions=1,
        scenarios=("door",),
        scenario_actions=(1,),
        scenario_runs=1,
        scenario_mode="threshold",
        passive_iterations=0,
        gamma_calibration=("drawer",),
        gamma_calibration_step_deg=15.0,
        compilation_cache=False,
        progress=False,
    )
    out = str(tmp_path)
    res = run(cfg, out)
    with open(os.path.join(out, "results.json")) as fh:
        saved = json.load(fh)
    assert set(saved["checks"]) >= {"E2", "E6_gamma_calibration"}
    cal = saved["gamma_calibration"]
    assert cal["angles_deg"] == [0, 15, 30, 45, 60, 75, 90]
    assert len(cal["drawer"]["curves"]) == 2  # the slide axis itself is skipped
    assert cal["drawer"]["curves"][0]["outcomes"][0] == 1
    f = saved["scenarios"]["door"]["fractions"]
    assert len(f) == 1 and len(f[0]) == 2  # 1 run, before + after one action
    assert abs(sum(f[0][1]) - 1.0) < 1e-9
    assert os.path.exists(os.path.join(out, "types_door.png"))
    assert res["scenarios"]["door"]["outcomes"].shape == (1, 1)
    capsys.readouterr()
    run(cfg, out)  # same folder: restored from the orbax checkpoint, not recomputed
    assert "resuming: 2 completed units restored" in capsys.readouterr().out
    # other settings in the same folder: recomputed, never restored from the stale runs
    run(dataclasses.replace(cfg, gamma=2.0), out)
    capsys.readouterr()
    store = ResultStore(os.path.join(out, "checkpoints"), "check")
    assert len(store.data) == 4  # two units per setting, none shared
    store.close()


def test_passive_bic_fits_prismatic_to_the_erasers_line():
    """R4: a passive fit-based selector explains the erasers' straight-line demonstration
    with a prismatic joint (the free body, not a fit, is reported but not a candidate)."""
    cfg = ArticulationConfig(passive_iterations=50)
    choice, bic = passive_fit(cfg, "eraser", 0)
    assert choice == "prismatic"
    assert set(bic) == {"rigid", "prismatic", "rotational", "free"}
    assert bic["prismatic"] < min(bic["rigid"], bic["rotational"])
    assert bic["free"] < bic["prismatic"]  # why the free body is kept out of the selector
