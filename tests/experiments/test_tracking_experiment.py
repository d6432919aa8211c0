"""The tracking experiment's configuration: shipped configs parse, bad keys are named, and
checkpoint keys separate settings (a re-run with other settings never restores stale
episodes, one that only adds targets or methods resumes the rest)."""

import dataclasses

import pytest

from experiments.selfcal import parse_config
from experiments.tracking import TrackingConfig, check_config, unit_key


@pytest.mark.parametrize("name", ["tracking", "tracking_paper"])
def test_shipped_configs_parse(name, shipped_config):
    raw = shipped_config(name)
    cfg = check_config(parse_config(raw, TrackingConfig))
    assert len(cfg.steps) == len(cfg.targets) and cfg.num_robots == 3


@pytest.mark.parametrize(
    "raw, match",
    [
        ({"run": 3}, "run"),
        ({"targets": ["circle"], "steps": [10]}, "targets"),
        ({"steps": [10]}, "steps"),
        ({"methods": ["greedy"]}, "methods"),
        ({"runs": 0}, "runs"),
        ({"altitude_floor": -1.0}, "altitude_floor"),
        ({"information": "mutual"}, "information"),
        ({"kappa": 0.0}, "kappa"),
    ],
)
def test_bad_config_is_named(raw, match):
    with pytest.raises(ValueError, match=match):
        check_config(parse_config(raw, TrackingConfig))


def test_unit_keys_follow_the_settings_an_episode_depends_on():
    cfg = TrackingConfig()
    key = unit_key(cfg, "spiral", "ours", 3, 2, 150, 0)
    assert key == unit_key(TrackingConfig(), "spiral", "ours", 3, 2, 150, 0)
    # other planner or scene settings: another key
    for change in ({"kappa": 10.0}, {"continuation": False}, {"runs": 4}, {"seed": 1}):
        other = dataclasses.replace(cfg, **change)
        assert unit_key(other, "spiral", "ours", 3, 2, 150, 0) != key, change
    # adding targets, methods, horizons or team sizes leaves the existing units' keys alone
    more = dataclasses.replace(
        cfg, targets=("spiral",), steps=(150,), methods=("ours",), horizons=(2, 5)
    )
    assert unit_key(more, "spiral", "ours", 3, 2, 150, 0) == key
    assert unit_key(cfg, "spiral", "ours", 3, 2, 200, 0) != key  # episode length
    # the sampling budget matters for the samplers only
    assert unit_key(cfg, "spiral", "random", 3, 2, 150, 512) != unit_key(
        cfg, "spiral", "random", 3, 2, 150, 1024
    )
    assert unit_key(cfg, "spiral", "ours", 3, 2, 150, 512) == key
