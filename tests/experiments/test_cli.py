"""Bad command lines: one line naming the key, exit status 2, nothing created.

The override tables run in-process through :func:`perceptjax.io.check_overrides` (what
each entry point runs before Hydra makes its folder); one subprocess per experiment checks
the exit status, the single stderr line and that no output folder appeared."""

import os
import subprocess
import sys
import types
import typing

import pytest

from perceptjax.control.pilqr_study import PILQRExperiment
from perceptjax.io import ConfigError, check_overrides
from perceptjax.io.config import _split_annotated, config_leaves
from perceptjax.learning.embedding_study import PointMassStudyConfig
from perceptjax.learning.imitation_study import ImitationStudyConfig
from perceptjax.planning.articulation_study import ArticulationStudyConfig
from perceptjax.planning.selfcal_study import SelfCalStudyConfig
from perceptjax.planning.tracking_study import TrackingStudyConfig

ROOT = __file__.rsplit("/tests/", 1)[0]
SCHEMAS = {
    "articulation": ArticulationStudyConfig,
    "tracking": TrackingStudyConfig,
    "selfcal": SelfCalStudyConfig,
    "pilqr": PILQRExperiment,
    "embedding": PointMassStudyConfig,
    "imitation": ImitationStudyConfig,
}

# (experiment, overrides, key named in the error, words of the message)
BAD = [
    # wrong type
    ("tracking", ["runs=abc"], "runs", "expected an integer"),
    ("articulation", ["sensor.gamma=abc"], "sensor.gamma", "expected a number > 0"),
    ("selfcal", ["limits.max_body_rate=fast"], "limits.max_body_rate", "expected a number"),
    ("pilqr", ["prior.pool=3"], "prior.pool", "expected a boolean"),
    # out of range, list elements included
    ("articulation", ["comparison.runs=-2"], "comparison.runs", "expected an integer >= 0"),
    ("articulation", ["sensor.gamma=-3"], "sensor.gamma", "> 0"),
    ("articulation", ["sensor.sigma_t=0"], "sensor.sigma_t", "> 0"),
    ("articulation", ["comparison.actions=0"], "comparison.actions", ">= 1"),
    ("articulation", ["scenarios.actions=[4,0,4,3]"], "scenarios.actions[1]", ">= 1"),
    ("tracking", ["steps=[0,150,150]"], "steps[0]", ">= 1"),
    ("tracking", ["team_sizes=[0]"], "team_sizes[0]", ">= 1"),
    ("tracking", ["+scene.half_angle_x=2.0"], "scene.half_angle_x", "in (0, 1.57"),
    ("tracking", ["scene.half_angle_x=0.4"], "scene.half_angle_x", "+scene.half_angle_x="),
    ("selfcal", ["init.pl_min_utilisation=1.5"], "init.pl_min_utilisation", "in [0, 1]"),
    ("pilqr", ["local.step_base=[0.4,-1]"], "local.step_base[1]", "> 0"),
    ("pilqr", ["mdgps=default", "mdgps.sgd_steps=0"], "mdgps.sgd_steps", ">= 1"),
    # misspelt keys: the closest valid keys are listed
    ("articulation", ["gama=3"], "gama", "sensor.gamma"),
    ("articulation", ["sensor.gama=3"], "sensor.gama", "sensor.gamma"),
    ("tracking", ["planner.kapa=5"], "planner.kapa", "planner.kappa"),
    ("selfcal", ["+trajectory.pices=3"], "trajectory.pices", "trajectory.pieces"),
    ("pilqr", ["sample=3"], "sample", "samples"),
    ("imitation", ["learner.lambda_i=-1"], "learner.lambda_i", ">= 0"),
    ("imitation", ["learner.lamda_i=1"], "learner.lamda_i", "learner.lambda_i"),
    # config groups and syntax
    ("pilqr", ["task=hockey"], "task", "gripper_pusher"),
    ("pilqr", ["mdgps=default", "mdgps=null"], "mdgps", "~mdgps to drop it"),
    ("tracking", ["planner.kappa=[1"], "planner.kappa", "cannot parse"),
    # a sweep: every value is checked
    ("articulation", ["sensor.gamma=1,2,-3"], "sensor.gamma", "got -3"),
    ("tracking", ["runs=1,2", "planner.kappa=5,0"], "planner.kappa", "> 0"),
]


@pytest.mark.parametrize("name, overrides, key, words", BAD)
def test_bad_override_names_the_key(name, overrides, key, words):
    with pytest.raises(ConfigError) as err:
        check_overrides(f"{ROOT}/configs/{name}", name, overrides, SCHEMAS[name])
    line = str(err.value)
    assert err.value.key == key and line.startswith(f"{key}: ")
    assert words in line and "\n" not in line


@pytest.mark.parametrize(
    "name, overrides",
    [
        ("articulation", ["-m", "sensor.gamma=1,2"]),
        ("tracking", ["planner.kappa=5", "hydra.run.dir=/tmp/x"]),
        ("pilqr", ["task=reacher", "mdgps=default"]),
        ("selfcal", ["--config-name", "selfcal_paper"]),
    ],
)
def test_good_overrides_pass(name, overrides):
    config_name = name
    if "--config-name" in overrides:
        config_name = overrides[overrides.index("--config-name") + 1]
        overrides = []
    overrides = [o for o in overrides if o != "-m"]
    cfgs = check_overrides(f"{ROOT}/configs/{name}", config_name, overrides, SCHEMAS[name])
    assert all(isinstance(c, SCHEMAS[name]) for c in cfgs)
    assert len(cfgs) == (2 if name == "articulation" else 1)  # one per sweep value


def _unranged(tp) -> bool:
    base, rng = _split_annotated(tp)
    if rng is not None:
        return False
    origin = typing.get_origin(base)
    if origin in (typing.Union, types.UnionType):
        return any(_unranged(a) for a in typing.get_args(base) if a is not type(None))
    if base in (int, float, tuple):
        return True
    if origin is tuple:
        return any(_unranged(a) for a in typing.get_args(base) if a is not Ellipsis)
    return False


@pytest.mark.parametrize("name", sorted(SCHEMAS))
def test_every_numeric_key_has_a_range(name):
    """Every int / float leaf (and list element) of an experiment's config states its
    valid range (``Count``, ``Positive``, ``Fraction`` … of ``perceptjax.core.checks``)."""
    missing = [k for k, tp in config_leaves(SCHEMAS[name]) if _unranged(tp)]
    assert missing == []


@pytest.mark.parametrize(
    "name, override, key",
    [
        ("articulation", "sensor.gamma=-3", "sensor.gamma"),
        ("tracking", "gama=3", "gama"),
        ("selfcal", "problem.horizon=abc", "problem.horizon"),
        ("pilqr", "samples=1", "samples"),
    ],
)
def test_cli_exits_2_with_one_line_and_creates_nothing(tmp_path, name, override, key):
    env = {k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"}
    proc = subprocess.run(
        [sys.executable, f"{ROOT}/experiments/{name}.py", override],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=env,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {key}: ")
    assert proc.stdout.strip() == ""  # no banner, no progress, no backend notices
    assert os.listdir(tmp_path) == []  # no outputs/ folder, no checkpoints


@pytest.mark.parametrize(
    "launcher, key, value",
    [("joblib", "n_jobs", 2), ("submitit_slurm", "max_num_timeout", 3)],
)
def test_shipped_launchers_compose_for_every_experiment(launcher, key, value):
    # configs/hydra/launcher/*.yaml, on the search path experiment_main adds
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    for name in ("articulation", "pilqr", "selfcal", "tracking"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(f"{ROOT}/configs/{name}", version_base="1.3"):
            cfg = compose(
                name,
                [f"hydra.searchpath=[file://{ROOT}/configs]", f"hydra/launcher={launcher}"],
                return_hydra_config=True,
            )
        GlobalHydra.instance().clear()
        assert cfg.hydra.launcher[key] == value
        assert cfg.hydra.launcher["_target_"].startswith(
            f"hydra_plugins.hydra_{launcher.split('_')[0]}"
        )
