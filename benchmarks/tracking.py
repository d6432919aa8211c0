"""Tracking MPC throughput: one closed-loop MPC step (EKF + projected-Newton optimisation)
for 1 scenario, and many independent scenarios batched with ``vmap``.

The dissertation reports 0.156 ± 0.002 s per optimisation step for 3 quadrotors (SQP with
a FORCES-generated QP solver). Printed here: seconds per step at batch 1, and
scenario-steps per second at each batch size, with the ratio to batch 1.

Usage::

    python benchmarks/tracking.py
    python benchmarks/tracking.py --robots 3 --batches 1 8 64 --steps 20
"""

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from perceptjax.io import format_table  # noqa: E402
from perceptjax.planning import tracking as tr  # noqa: E402
from perceptjax.systems import multirobot as mr  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=2)
    ap.add_argument("--kappa", type=float, default=20.0)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    scene = mr.TrackingScene(num_robots=args.robots)
    planner = tr.mpc_planner(scene, horizon=args.horizon, kappa=args.kappa)
    traj = jnp.asarray(mr.target_trajectory("figure_eight", args.steps))
    r0 = jnp.asarray(mr.initial_robot_positions(args.robots))
    sim = jax.jit(jax.vmap(lambda k: tr.simulate(k, planner, scene, traj, r0).error_sq))
    rows, base = [], None
    for b in args.batches:
        keys = jax.random.split(jax.random.PRNGKey(0), b)
        jax.block_until_ready(sim(keys))
        times = []
        for i in range(3):
            keys = jax.random.split(jax.random.PRNGKey(i + 1), b)
            t0 = time.perf_counter()
            jax.block_until_ready(sim(keys))
            times.append(time.perf_counter() - t0)
        t = float(np.median(times))
        rate = b * args.steps / t
        base = base or rate
        rows.append(
            {
                "scenarios": b,
                "s per step (batch)": t / args.steps,
                "scenario-steps/s": rate,
                "throughput vs batch 1": rate / base,
            }
        )
    print(format_table(rows, list(rows[0]), floatfmt=".3g"))
    print(f"[bench] dissertation: 0.156 s per optimisation step ({args.robots} robots here)")


if __name__ == "__main__":
    main()
