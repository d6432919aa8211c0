"""Throughput of the chapter-7 locomotion envs (brax ``walker2d`` / ``humanoid`` on MJX).

In one process, for each ``--batches`` size B (vmapped, ``--steps`` control steps per timed
call): our env step (``Locomotion.step``: brax's step plus every skill's reward), brax's
own env step that it wraps, the raw ``mjx.step`` calls inside it, and the C engine
(``mujoco.rollout`` on ``--threads`` host threads). With ``--solver I L`` the constraint
solver's iterations and line-search iterations are set to I and L for MJX and the C engine
alike. Reported: env steps/s and the ratios ours / brax and ours / C engine.

    python benchmarks/locomotion.py [--robot walker2d] [--batches 128 2048] [--solver 4 8]
        [--json benchmarks/results/<kind>.json]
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
    import mujoco
    from mujoco import mjx, rollout

    from perceptjax.io import format_table

    brax_env = env.env
    sys_ = brax_env.sys
    keys = jax.random.split(jax.random.key(0), b)
    states = jax.jit(jax.vmap(env.reset))(keys)
    acts = jnp.clip(
        0.5 * jax.random.normal(jax.random.key(1), (args.steps, b, env.action_size)), -1, 1
    )

    def roll(step_all):
        @jax.jit
        def f(s):
            return jax.lax.scan(lambda s, a: (step_all(s, a), None), s, acts)[0].obs

        return f

    with jax.numpy_rank_promotion("allow"):
        ours = roll(jax.vmap(env.step))
        theirs = roll(jax.vmap(brax_env.step))
        frames = int(brax_env._n_frames)

        @jax.jit
        def raw(d):
            step = jax.vmap(
                lambda d, a: jax.lax.fori_loop(
                    0, frames, lambda i, d: mjx.step(sys_, d), d.replace(ctrl=a)
                )
            )
            return jax.lax.scan(lambda d, a: (step(d, a), None), d, acts)[0].qpos

        data = states.pipeline_state
        fns = {
            "ours": lambda: ours(states),
            "brax env": lambda: theirs(states),
            "raw mjx.step": lambda: raw(data),
        }
        m = sys_.mj_model
        d0 = mujoco.MjData(m)
        q0 = np.asarray(jax.device_get(data.qpos), np.float64)
        qv0 = np.asarray(jax.device_get(data.qvel), np.float64)
        state0 = np.zeros((b, mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        for i in range(b):
            d0.qpos[:], d0.qvel[:] = q0[i], qv0[i]
            mujoco.mj_getState(m, d0, state0[i], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        ctrl = np.asarray(acts, np.float64).transpose(1, 0, 2)
        if env.robot == "humanoid":  # brax scales [-1, 1] to the actuator range
            ctrl = (ctrl + 1) * (hi - lo) * 0.5 + lo
        ctrl = np.repeat(ctrl, frames, axis=1)
        datas = [mujoco.MjData(m) for _ in range(args.threads)]
        with rollout.Rollout(nthread=args.threads) as r:
            fns["C engine"] = lambda: r.rollout(m, datas, state0, ctrl)
            times = best_of_interleaved(list(fns.values()), repeats=args.repeats)
    res = {k: b * args.steps / t for k, t in zip(fns, times, strict=True)}
    rows = [{"batch": b, "run": k, "env steps/s": v} for k, v in res.items()]
    rows.append(
        {"batch": b, "run": "ours / brax env", "env steps/s": res["ours"] / res["brax env"]}
    )
    rows.append(
        {"batch": b, "run": "ours / C engine", "env steps/s": res["ours"] / res["C engine"]}
    )
    print(format_table(rows, ["batch", "run", "env steps/s"], floatfmt=".4g"), flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robot", default="walker2d", choices=["walker2d", "humanoid"])
    ap.add_argument("--batches", type=int, nargs="+", default=[16])
    ap.add_argument("--steps", type=int, default=20, help="control steps per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--solver", type=int, nargs=2, metavar=("ITERATIONS", "LS_ITERATIONS"))
    ap.add_argument("--json", metavar="PATH", help="merge into benchmarks/results/<kind>.json")
    args = ap.parse_args(argv)

    from perceptjax.envs.locomotion import Locomotion

    env = Locomotion(args.robot, "forward", terminate=False)
    solver = "model's"
    if args.solver:
        it, ls = args.solver
        sys_ = env.env.sys
        env.env.sys = sys_.replace(opt=sys_.opt.replace(iterations=it, ls_iterations=ls))
        env.env.sys.mj_model.opt.iterations, env.env.sys.mj_model.opt.ls_iterations = it, ls
        solver = f"{it} / {ls}"
    m = env.env.sys.mj_model
    print(
        f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()}); {args.robot},"
        f" solver iterations / line search {m.opt.iterations} / {m.opt.ls_iterations}"
    )
    part = (
        f"locomotion env ({args.robot}) step vs brax's env vs raw mjx.step vs C engine "
        f"({args.steps} steps, solver {solver})"
    )
    rows = []
    for b in args.batches:  # written after each batch, so a cut-off run keeps what it measured
        rows += _measure(env, b, args)
        if args.json:
            write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
