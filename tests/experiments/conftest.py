"""Shared helpers for the experiment tests."""

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONFIG_DIR = __file__.rsplit("/tests/", 1)[0] + "/configs"


@pytest.fixture(scope="session")
def shipped_config():
    """``load(name)``: the shipped Hydra config ``configs/<name>.yaml`` composed (defaults
    resolved) into a plain dict, as the entry points receive it."""

    def load(name: str) -> dict:
        with initialize_config_dir(config_dir=CONFIG_DIR, version_base=None):
            return OmegaConf.to_container(compose(config_name=name), resolve=True)

    return load
