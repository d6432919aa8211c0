"""Chapter-6 control benchmarks, side by side in one process.

1. Rollout throughput (env steps per second) of the gripper pusher: ``perceptjax``'s MJX
   environment rolling out a TVLG policy, jitted and vmapped over a batch of episodes,
   against the classic MuJoCo C engine (``mujoco.mj_step``) stepping the same MJCF
   episode by episode with the same policy in NumPy. Printed as ratios per batch size.
2. Time per PILQR iteration (rollouts + GMM prior + dynamics fit + LQR-FLM dual + PI²),
   all conditions vmapped in one jitted call, for the pusher (and, with ``--reacher``,
   the reacher), after compilation; the LQR-FLM and PI² baselines alongside.

Usage::

    python benchmarks/control.py
    python benchmarks/control.py --batches 1 64 1024 --iterations 3 --reacher
"""

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from perceptjax.control import gps, pilqr, rollout, tvlg
from perceptjax.core import iteration
from perceptjax.envs import make

from _report import write_json  # isort: skip  (benchmarks/_report.py, beside this script)

jax.config.update("jax_enable_x64", True)


def _timed(fn, repeats):
    out = fn()
    jax.block_until_ready(out)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def rollout_throughput(batches, repeats, c_episodes):
    env = make("gripper_pusher")
    T = env.horizon
    rng = np.random.default_rng(0)
    policy = tvlg.make_policy(
        jnp.asarray(0.05 * rng.standard_normal((T, 4, env.state_size))),
        jnp.asarray(0.1 * rng.standard_normal((T, 4))),
        jnp.broadcast_to(0.25 * jnp.eye(4), (T, 4, 4)),
    )
    # Peer: the C engine, one episode at a time, same policy and state definition.
    m = env.mj_model
    d = mujoco.MjData(m)
    K, k, L = (np.asarray(a) for a in (policy.K, policy.k, policy.chol))
    grasp = env._grasp
    jacp = np.zeros((3, m.nv))
    cond = np.asarray(env._conds[2])

    def c_episode(eps):
        mujoco.mj_resetData(m, d)
        d.qpos[:4] = np.array([-0.6, 1.6, 0.9, 0.0])
        d.qpos[4:6] = cond[0]
        mujoco.mj_forward(m, d)
        for t in range(T):
            mujoco.mj_jacSite(m, d, jacp, None, grasp)
            x = np.concatenate(
                [
                    d.qpos[:4],
                    d.qvel[:4],
                    d.site_xpos[grasp],
                    jacp @ d.qvel,
                    d.qpos[4:7],
                    d.qvel[4:7],
                    cond[1],
                ]
            )
            d.ctrl[:] = np.clip(K[t] @ x + k[t] + L[t] @ eps[t], -1, 1)
            for _ in range(env.n_frames):
                mujoco.mj_step(m, d)
        return d.qpos[4:6].copy()

    eps = rng.standard_normal((c_episodes, T, 4))
    t0 = time.perf_counter()
    for e in eps:
        c_episode(e)
    c_rate = c_episodes * T / (time.perf_counter() - t0)
    print(
        f"MuJoCo C engine, sequential episodes: {c_rate:10.0f} env steps/s "
        f"({env.n_frames} physics substeps per env step)"
    )
    print(f"{'batch':>6} {'perceptjax MJX steps/s':>24} {'ratio vs C':>11}")
    rows = []
    for B in batches:
        fn = jax.jit(lambda key, B=B: rollout.rollout(env, policy, 2, key, B)[0].x)
        sec = _timed(lambda fn=fn: fn(jax.random.PRNGKey(1)), repeats)
        rate = B * T / sec
        rows.append((B, rate, rate / c_rate))
        print(f"{B:>6} {rate:>24.0f} {rate / c_rate:>10.2f}x", flush=True)
    return c_rate, rows


def iteration_time(task, iterations, samples, conditions):
    env = make(task)
    prior = gps.PriorConfig(max_clusters=20, em_iters=100)
    print(
        f"\n{task}: one iteration, {len(conditions)} conditions × {samples} samples, "
        f"T = {env.horizon}, GMM prior ≤ 20 clusters / 100 EM steps"
    )
    rows = []
    part = (
        f"{task}: one iteration, {len(conditions)} conditions × {samples} samples, "
        f"T = {env.horizon}"
    )
    for alg in ("pilqr", "lqr_flm", "pi2"):
        learner = gps.gps(env, pilqr.local_optimizer(alg), conditions, samples, prior=prior)
        iterate = jax.jit(iteration(learner))
        carry = learner.init(jax.random.PRNGKey(0))
        t0 = time.perf_counter()
        carry, met = iterate(carry, jax.random.PRNGKey(0))
        jax.block_until_ready(met)
        compile_s = time.perf_counter() - t0
        times = []
        for i in range(iterations):
            t0 = time.perf_counter()
            carry, met = iterate(carry, jax.random.PRNGKey(i + 1))
            jax.block_until_ready(met)
            times.append(time.perf_counter() - t0)
        print(
            f"  {alg:8s} first call (compile + run) {compile_s:6.1f} s, "
            f"then {np.median(times):6.2f} s per iteration (median of {iterations})",
            flush=True,
        )
        rows.append(
            {
                "part": part,
                "algorithm": alg,
                "first call (compile + run) [s]": compile_s,
                "s per iteration": float(np.median(times)),
                "iterations": iterations,
            }
        )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--c-episodes", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=2)
    ap.add_argument("--samples", type=int, default=20)
    ap.add_argument("--reacher", action="store_true")
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}; mujoco {mujoco.__version__}")
    c_rate, batched = rollout_throughput(args.batches, args.repeats, args.c_episodes)
    rows = [{"part": "rollout, gripper pusher", "engine": "MuJoCo C, sequential"}]
    rows[0] |= {"batch": 1, "env steps/s": c_rate, "vs C": 1.0}
    rows += [
        {"part": "rollout, gripper pusher", "engine": "perceptjax MJX, vmap"}
        | {"batch": b, "env steps/s": rate, "vs C": ratio}
        for b, rate, ratio in batched
    ]
    rows += iteration_time("gripper_pusher", args.iterations, args.samples, (0, 1, 2, 3))
    if args.reacher:
        rows += iteration_time("reacher", args.iterations, 3, tuple(range(16)))
    if args.json:
        write_json(args.json, __file__, argv, rows)


if __name__ == "__main__":
    main()
