import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from experiments.selfcal import SelfCalConfig, Store, parse_config
from perceptjax.planning.selfcal import OptimizationResult

CONFIG_DIR = __file__.rsplit("/tests/", 1)[0] + "/configs"


@pytest.mark.parametrize("name", ["selfcal", "selfcal_paper"])
def test_shipped_configs_parse(name):
    with initialize_config_dir(config_dir=CONFIG_DIR, version_base=None):
        raw = OmegaConf.to_container(compose(config_name=name), resolve=True)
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
