"""``perceptjax.core.sharding``: sharded and unsharded runs agree, on 1 device in process and
on 8 forced CPU devices in a fresh process (XLA's device count is fixed at start-up)."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.sharding import batch_mesh, data_parallel, shard_batch, sharded_map

HERE = os.path.dirname(__file__)


@pytest.fixture(scope="module")
def eight_devices():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=8",
           "JAX_PLATFORMS": "cpu"}  # fmt: skip
    proc = subprocess.run([sys.executable, os.path.join(HERE, "_sharded_runs.py")],
                          capture_output=True, text=True, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_eight_devices_form_one_batch_mesh(eight_devices):
    assert eight_devices["devices"] == 8 and eight_devices["mesh"] == 8


@pytest.mark.parametrize("what", ["pf", "ekf", "mjx", "learner", "lax_map", "evaluate_global"])
def test_sharded_runs_equal_unsharded(eight_devices, what):
    # a bank of particle filters, a batch of filter runs, MJX rollouts, learner updates
    assert eight_devices[what] < 1e-9, eight_devices


def test_outputs_stay_split_and_the_runs_did_something(eight_devices):
    assert eight_devices["pf_sharding"] == [["batch"], 8]  # split over all 8 devices
    assert eight_devices["mjx_moved"] > 1e-3  # the pendulums moved
    assert eight_devices["learner_moved"] > 1e-2 and eight_devices["learner_replicated"]
    assert eight_devices["lax_map_shape"] == [13]
    assert eight_devices["evaluate_global_value"] > 0.0  # a real mean final distance


def test_a_batch_that_does_not_split_is_refused_by_name(eight_devices):
    assert "`zs` has a batch of 12" in eight_devices["error"]
    assert "multiple of 8" in eight_devices["error"]


def test_one_device_is_plain_jit_vmap():
    mesh = batch_mesh(1)
    x = jnp.arange(12.0).reshape(6, 2)
    np.testing.assert_array_equal(sharded_map(lambda v: v * 2.0, mesh)(x), 2.0 * x)
    upd = data_parallel(lambda s, b, k: (s + jnp.mean(b), {"m": jnp.mean(b)}), mesh)
    s, m = upd(jnp.zeros(()), x, jax.random.PRNGKey(0))
    assert float(s) == pytest.approx(5.5) and float(m["m"]) == pytest.approx(5.5)
    assert shard_batch(x, mesh).shape == (6, 2)


def test_bad_arguments_name_themselves():
    with pytest.raises(ValueError, match="`devices` must be between 1 and"):
        batch_mesh(len(jax.devices()) + 1)
    with pytest.raises(ValueError, match="leading batch axis"):
        shard_batch({"a": jnp.zeros((4, 2)), "b": jnp.zeros((3,))}, batch_mesh(1), name="a")
