"""Run by ``test_sharding.py`` in a fresh process with 8 forced CPU devices: each batched
computation sharded over the 8 devices and unsharded on one, printed as a JSON of the
largest differences (and the sharding of the outputs)."""

import json
import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from mujoco import mjx  # noqa: E402

from perceptjax.control import mdgps  # noqa: E402
from perceptjax.control.gps import evaluate_global  # noqa: E402
from perceptjax.core import Learner  # noqa: E402
from perceptjax.core.belief import GaussianBelief  # noqa: E402
from perceptjax.core.sharding import (  # noqa: E402
    batch_mesh,
    data_parallel,
    shard_batch,
    sharded_lax_map,
    sharded_map,
)
from perceptjax.envs import make  # noqa: E402
from perceptjax.estimation import (  # noqa: E402
    extended_kalman_filter,
    particle_filter,
    run_filter,
    run_particle_filter,
)

out = {"devices": len(jax.devices())}
mesh = batch_mesh()
out["mesh"] = mesh.size
rng = np.random.default_rng(0)


def diff(a, b):
    return max(float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))  # fmt: skip


# a bank of 16 particle filters (linear-Gaussian model, 256 particles, 10 steps)
def pf_one(key, zs):
    pf = particle_filter(
        lambda k, x, u: 0.9 * x + 0.4 * jax.random.normal(k, x.shape, x.dtype),
        lambda x, z: -0.5 * jnp.sum((z - x) ** 2, axis=-1) / 0.5,
        vectorized=True,
    )
    k0, k1 = jax.random.split(key)
    b0 = pf.init(jax.random.normal(k0, (256, 1)))
    return run_particle_filter(pf, b0, jnp.zeros((10, 1)), zs, k1)[1]


keys = jax.random.split(jax.random.PRNGKey(0), 16)
zs = jnp.asarray(rng.normal(size=(16, 10, 1)))
sharded = sharded_map(pf_one, mesh)(keys, zs)
out["pf"] = diff(sharded, jax.jit(jax.vmap(pf_one))(keys, zs))
out["pf_sharding"] = [list(sharded.sharding.spec), len(sharded.sharding.device_set)]

# a batch of 32 EKF runs (range-bearing-like nonlinear measurement), different data
kf = extended_kalman_filter(
    lambda x, u: 0.9 * x + u,
    lambda x: jnp.stack([jnp.sqrt(1.0 + x @ x), jnp.sin(x[0]) + x[1]]),
    0.1 * jnp.eye(2),
    0.3 * jnp.eye(2),
)


def kf_one(zs):
    b0 = GaussianBelief(jnp.zeros(2), jnp.eye(2))
    return run_filter(kf, b0, jnp.zeros((12, 2)), zs).means


zs = jnp.asarray(rng.normal(size=(32, 12, 2)))
out["ekf"] = diff(sharded_map(kf_one, mesh)(zs), jax.jit(jax.vmap(kf_one))(zs))

# MJX rollouts of a batch of 8 actuated pendulums, 20 steps each
model = mujoco.MjModel.from_xml_string(
    """<mujoco><option timestep="0.01"/><worldbody><body><joint name="h" type="hinge"
    axis="0 1 0" damping="0.1"/><geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05"/>
    </body></worldbody><actuator><motor joint="h" gear="2"/></actuator></mujoco>"""
)
sys_ = mjx.put_model(model)


def rollout(q0, ctrl):
    d = mjx.make_data(sys_).replace(qpos=q0)

    def step(d, u):
        d = mjx.step(sys_, d.replace(ctrl=u))
        return d, d.qpos

    return jax.lax.scan(step, d, ctrl)[1]


q0 = jnp.asarray(rng.uniform(-1, 1, (8, 1)))
ctrl = jnp.asarray(rng.uniform(-1, 1, (8, 20, 1)))
unsharded = jax.jit(jax.vmap(rollout))(q0, ctrl)
out["mjx"] = diff(sharded_map(rollout, mesh)(q0, ctrl), unsharded)
# (from the batch: one more rollout, eagerly, would cost about 4 s of op-by-op compiles)
out["mjx_moved"] = float(jnp.max(jnp.abs(unsharded[0] - q0[0])))

# three updates of a least-squares learner on a batch of 64, data parallel vs one device
opt = optax.adam(0.05)


def init(key):
    w = 0.1 * jax.random.normal(key, (3,))
    return w, opt.init(w)


def update(state, batch, key):
    w, o = state
    x, y = batch
    loss, g = jax.value_and_grad(lambda w: jnp.mean((x @ w - y) ** 2))(w)
    upd, o = opt.update(g, o, w)
    return (optax.apply_updates(w, upd), o), {"loss": loss}


learner = Learner(init, update)
x = jnp.asarray(rng.normal(size=(64, 3)))
batch = (x, x @ jnp.asarray([1.0, -2.0, 0.5]) + 0.01 * jnp.asarray(rng.normal(size=64)))
s_dp = s_one = learner.init(jax.random.PRNGKey(1))
dp, one = data_parallel(learner.update, mesh), jax.jit(learner.update)
for i in range(3):
    s_dp, m_dp = dp(s_dp, batch, jax.random.PRNGKey(i))
    s_one, m_one = one(s_one, batch, jax.random.PRNGKey(i))
out["learner"] = diff((s_dp, m_dp), (s_one, m_one))
out["learner_moved"] = float(jnp.max(jnp.abs(s_dp[0] - learner.init(jax.random.PRNGKey(1))[0])))
out["learner_replicated"] = bool(s_dp[0].sharding.is_fully_replicated)

# one element after another on each device, 13 elements (padded to 16, trimmed back)
xs = jnp.asarray(rng.normal(size=(13, 3)))
f = lambda v: jnp.sin(v) @ jnp.arange(3.0) + jnp.cumsum(v)[-1]  # noqa: E731
lm = sharded_lax_map(f, mesh)(xs)
out["lax_map"] = diff(lm, jax.vmap(f)(xs))
out["lax_map_shape"] = list(lm.shape)

# the network's test episodes of an MDGPS iteration (point mass, 20 starts, split unevenly)
env = make("point_mass")
cfg = mdgps.MDGPSConfig()


@jax.jit  # one compile (eagerly, the network init and the noise per leaf take about 5 s)
def acting_policy(key):
    _, gp = mdgps.make_global_policy(key, env.observation_size, env.action_size, cfg)
    leaves, tdef = jax.tree.flatten(gp.params)  # a policy that acts: random weights
    return gp._replace(params=jax.tree.unflatten(tdef, [
        a + 0.3 * jax.random.normal(jax.random.PRNGKey(i), a.shape) for i, a in enumerate(leaves)
    ]))  # fmt: skip


gp = acting_policy(jax.random.PRNGKey(3))
keys = jax.random.split(jax.random.PRNGKey(4), 20)
ev = [jax.jit(lambda p, k, m=m: evaluate_global(env, cfg, p, k, m))(gp, keys) for m in (mesh, None)]
out["evaluate_global"] = diff(*ev)
out["evaluate_global_value"] = float(ev[0][0])

# a batch that does not split over the devices is refused, naming it
try:
    shard_batch(jnp.zeros((12, 2)), mesh, name="zs")
    out["error"] = None
except ValueError as e:
    out["error"] = str(e)

json.dump(out, sys.stdout)
