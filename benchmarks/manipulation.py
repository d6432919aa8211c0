"""Throughput of the chapter-8 manipulation scene (7-DoF arm, free block, L-wall) on MJX.

In one process, for each ``--batches`` size B: our env step (``Manipulation.step``: 5
physics steps with the spring / rail forces, rewards and the observation) with the B
environments vmapped, and with them one after the other (``lax.map``, the CPU setting of
``EmbeddingConfig.actor_batching``), against the raw ``mjx.step`` calls it wraps (vmapped)
and the C engine (``mujoco.rollout`` on ``--threads`` host threads). Reported: env steps/s
(control steps at 20 Hz) and the ratios ours / raw MJX and ours / C engine.

    python benchmarks/manipulation.py [--batches 16 256] [--json benchmarks/results/<kind>.json]
"""

import argparse
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import best_of_interleaved, write_json  # noqa: E402


def _measure(env, b, args):
    """Rows of one batch size."""
    import mujoco
    from mujoco import mjx, rollout

    from perceptjax.io import format_table

    rows = []
    keys = jax.random.split(jax.random.key(0), b)
    tasks = jnp.arange(b) % env.num_tasks
    states = jax.jit(lambda k, t: jax.lax.map(lambda a: env.reset_task(*a), (k, t)))(keys, tasks)
    acts = 0.3 * jax.random.normal(jax.random.key(1), (args.steps, b, 7))

    def roll(step_all):
        @jax.jit
        def f(s):
            return jax.lax.scan(lambda s, a: (step_all(s, a), None), s, acts)[0].obs

        return f

    vm = roll(jax.vmap(env.step))
    mp = roll(lambda s, a: jax.lax.map(lambda x: env.step(*x), (s, a)))
    raw_step = jax.vmap(
        lambda d, a: jax.lax.fori_loop(
            0, env.n_frames, lambda i, d: mjx.step(env.sys, d), d.replace(ctrl=a)
        )
    )

    @jax.jit
    def raw(d):
        return jax.lax.scan(lambda d, a: (raw_step(d, a), None), d, acts)[0].qpos

    data = states.pipeline_state
    fns = {"ours, map": lambda: mp(states)} if b <= args.map_max else {}
    if not args.skip_vmap:
        fns["ours, vmap"] = lambda: vm(states)
        fns["raw mjx.step, vmap"] = lambda: raw(data)
    m = env.mj_model
    d0 = mujoco.MjData(m)
    q0 = np.asarray(jax.device_get(data.qpos), np.float64)
    qv0 = np.asarray(jax.device_get(data.qvel), np.float64)
    state0 = np.zeros((b, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    for i in range(b):
        d0.qpos[:], d0.qvel[:] = q0[i], qv0[i]
        d0.mocap_pos[:] = np.asarray(data.mocap_pos[i])
        mujoco.mj_getState(m, d0, state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.repeat(np.asarray(acts, np.float64).transpose(1, 0, 2), env.n_frames, axis=1)
    datas = [mujoco.MjData(m) for _ in range(args.threads)]
    with rollout.Rollout(nthread=args.threads) as r:
        fns["C engine"] = lambda: r.rollout(m, datas, state0, ctrl)
        times = best_of_interleaved(list(fns.values()), repeats=args.repeats)
    res = {k: b * args.steps / t for k, t in zip(fns, times, strict=True)}
    best = max((v for k, v in res.items() if k.startswith("ours")), default=float("nan"))
    for k, v in res.items():
        rows.append({"batch": b, "run": k, "env steps/s": v})
    rows.append({"batch": b, "run": "best ours / C engine", "env steps/s": best / res["C engine"]})
    if "raw mjx.step, vmap" in res:
        rows.append(
            {
                "batch": b,
                "run": "ours vmap / raw",
                "env steps/s": res["ours, vmap"] / res["raw mjx.step, vmap"],
            }
        )
    print(
        format_table(rows[-len(res) - 2 :], ["batch", "run", "env steps/s"], floatfmt=".4g"),
        flush=True,
    )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="lwall")
    ap.add_argument("--batches", type=int, nargs="+", default=[16])
    ap.add_argument("--steps", type=int, default=10, help="control steps per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--map-max", type=int, default=64, help="largest batch run sequentially")
    ap.add_argument("--skip-vmap", action="store_true", help="(CPU: vmapped MJX is slow)")
    ap.add_argument("--json", metavar="PATH", help="merge into benchmarks/results/<kind>.json")
    args = ap.parse_args(argv)

    from perceptjax.envs.manipulation import Manipulation

    env = Manipulation(args.scene, "pretrain")
    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    rows = [r for b in args.batches for r in _measure(env, b, args)]
    if args.json:
        part = (
            f"manipulation scene ({args.scene}) env step vs raw mjx.step vs C engine "
            f"({args.steps} steps)"
        )
        write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
