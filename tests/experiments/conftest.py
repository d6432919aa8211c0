"""Shared helpers for the experiment tests (they call the library and, end to end, the
entry points as subprocesses; no test imports ``experiments/``)."""

import os
import subprocess
import sys

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

ROOT = __file__.rsplit("/tests/", 1)[0]
CONFIG_DIR = ROOT + "/configs"


@pytest.fixture(scope="session")
def shipped_config():
    """``load("pilqr/pilqr_paper")``: the shipped Hydra config
    ``configs/<experiment>/<name>.yaml`` composed (defaults and groups resolved) into a plain
    dict, as the entry point receives it; ``overrides`` as on the command line."""

    def load(path: str, overrides=()) -> dict:
        folder, name = path.rsplit("/", 1)
        with initialize_config_dir(config_dir=os.path.join(CONFIG_DIR, folder), version_base=None):
            cfg = compose(config_name=name, overrides=list(overrides))
            return OmegaConf.to_container(cfg, resolve=True)

    return load


@pytest.fixture(scope="session")
def main_env(tmp_path_factory):
    """The entry points' environment: one fresh persistent compilation cache for the whole
    test session, so a resumed or repeated run of the same settings (the kill-and-resume
    checks) loads its compiled functions instead of compiling them again, and no test reads
    a cache left by earlier sessions."""
    from perceptjax.io.runtime import CACHE_ENV

    return {**os.environ, CACHE_ENV: str(tmp_path_factory.mktemp("jax_cache"))}


@pytest.fixture(scope="session")
def run_main(main_env):
    """``run_main("pilqr", outdir, *overrides)``: runs ``python experiments/<name>.py`` with
    ``hydra.run.dir=outdir`` in a subprocess; returns the ``CompletedProcess`` (text)."""

    def run(name: str, outdir, *overrides, check: bool = True):
        cmd = [sys.executable, f"{ROOT}/experiments/{name}.py", f"hydra.run.dir={outdir}"]
        cmd += [*overrides, "progress=false"] if "progress=true" not in overrides else [*overrides]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=main_env)
        if check and proc.returncode != 0:
            raise AssertionError(f"{cmd} failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
        return proc

    return run


@pytest.fixture(scope="session")
def kill_main(main_env):
    """``kill_main("pilqr", outdir, "iteration 2", *overrides)``: runs the entry point with
    progress lines on and SIGKILLs it as soon as a stdout line contains ``after`` (the work
    reported by that line is checkpointed by then); returns the lines read."""

    def run(name: str, outdir, after: str, *overrides) -> list[str]:
        cmd = [sys.executable, f"{ROOT}/experiments/{name}.py", f"hydra.run.dir={outdir}"]
        cmd += [*overrides, "progress=true"]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, cwd=ROOT, env=main_env)
        lines = []
        try:
            for line in proc.stdout:
                lines.append(line)
                if after in line:
                    proc.kill()
                    break
        finally:
            proc.kill()
            proc.wait()
            proc.stdout.close()
        assert any(after in line for line in lines), f"{cmd} ended before {after!r}"
        return lines

    return run
