"""Throughput of the tactile-hand grasp trials (ch. 5): the MuJoCo C engine through
``mujoco.rollout`` (1 and N threads) against MJX (``jax.vmap`` over trials) on the same
MJCF with round objects as convex meshes (MJX's JAX backend has no cylinder–sphere
collisions), for the grasp phase of a batch of nominal grasps (approach, close, settle,
lift to the decision: 975 physics steps of 2 ms).

    python benchmarks/regrasping.py --batch 64 --json benchmarks/results/cpu-2core.json

Prints physics steps per second of each engine and the ratios, from one process.
"""

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _report import write_json  # noqa: E402  # isort: skip

from perceptjax.envs import tactile as env  # noqa: E402


def c_engine(obj: str, batch: int, threads: int, mesh: bool, repeats: int) -> dict:
    sim = env.GraspSimulator(obj, env.HandConfig(round_as_mesh=mesh), threads=threads, chunk=batch)
    p, r = env.nominal_grasp(obj)
    pos, rot = np.tile(p, (batch, 1)), np.tile(r, (batch, 1, 1))
    objp = np.zeros((batch, 3))
    state0 = sim.initial_states(objp, pos, rot)
    ctrl = sim.grasp_controls(pos, rot)
    best = float("inf")
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        sim._rollout(state0, ctrl)
        best = min(best, time.perf_counter() - t0)
    return {"seconds": best, "steps_per_s": batch * ctrl.shape[1] / best}


def mjx_engine(obj: str, batch: int, repeats: int) -> dict:
    from perceptjax.envs._quiet import import_mjx

    import_mjx()
    from mujoco import mjx

    sim = env.GraspSimulator(obj, env.HandConfig(round_as_mesh=True), threads=1)
    m = mjx.put_model(sim.model)
    p, r = env.nominal_grasp(obj)
    ctrl = jnp.asarray(sim.grasp_controls(p[None], r[None])[0])
    d0 = mjx.make_data(m)
    mj_d = sim.datas[0]
    import mujoco

    mujoco.mj_setState(
        sim.model,
        mj_d,
        sim.initial_states(np.zeros((1, 3)), p[None], r[None])[0],
        mujoco.mjtState.mjSTATE_FULLPHYSICS,
    )
    d0 = d0.replace(
        qpos=jnp.asarray(mj_d.qpos),
        mocap_pos=jnp.asarray(mj_d.mocap_pos),
        mocap_quat=jnp.asarray(mj_d.mocap_quat),
    )

    def rollout(d):
        def step(d, u):
            d = d.replace(ctrl=u[:3], mocap_pos=u[None, 3:6], mocap_quat=u[None, 6:])
            return mjx.step(m, d), None

        d, _ = jax.lax.scan(step, d, ctrl)
        return d.sensordata

    run = jax.jit(jax.vmap(rollout))
    batch_d = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), d0)
    t0 = time.perf_counter()
    jax.block_until_ready(run(batch_d))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(batch_d))
        best = min(best, time.perf_counter() - t0)
    return {"seconds": best, "steps_per_s": batch * ctrl.shape[0] / best, "compile_s": compile_s}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--object", default="cylinder", choices=sorted(env.OBJECTS))
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--skip-mjx", action="store_true")
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    from perceptjax.io import format_table

    rows = []
    base = c_engine(args.object, args.batch, 1, True, args.repeats)
    for name, res in [
        ("C engine, 1 thread, mesh objects", base),
        (
            f"C engine, {args.threads} threads, mesh objects",
            c_engine(args.object, args.batch, args.threads, True, args.repeats),
        ),
        (
            f"C engine, {args.threads} threads, primitive objects",
            c_engine(args.object, args.batch, args.threads, False, args.repeats),
        ),
    ] + (
        []
        if args.skip_mjx
        else [
            (
                f"MJX ({jax.default_backend()}), vmap, mesh objects",
                mjx_engine(args.object, args.batch, args.repeats),
            ),
        ]
    ):
        rows.append(
            {
                "engine": name,
                "batch": args.batch,
                **res,
                "vs C 1 thread": res["steps_per_s"] / base["steps_per_s"],
            }
        )
    print(format_table(rows, list(rows[0]), floatfmt=".3g"))
    if args.json:
        part = f"tactile grasp phase, {args.object}: C engine vs MJX"
        write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
