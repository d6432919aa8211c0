"""Tracking MPC throughput: one closed-loop MPC step (EKF + projected-Newton optimisation)
for 1 scenario, and many independent scenarios in one jitted batch: vectorised with
``vmap``, or one after another with ``lax.map`` on each of ``--cpu-devices`` host devices
(the study's ``batch=map``, split over the cores).

The dissertation reports 0.156 ± 0.002 s per optimisation step for 3 quadrotors (SQP with
a FORCES-generated QP solver). Printed here: seconds per step at batch 1, and
scenario-steps per second at each batch size, with the ratio to batch 1.

Usage::

    python benchmarks/tracking.py
    python benchmarks/tracking.py --robots 3 --batches 1 8 64 --steps 20
    python benchmarks/tracking.py --batches 8 --map-devices 1 2   # also lax.map on 1, 2 cores
"""

import argparse
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import OmegaConf

from perceptjax.io import format_table, parse_config
from perceptjax.planning import tracking as tr
from perceptjax.planning.tracking_study import PlannerSettings, run_batch
from perceptjax.systems import multirobot as mr

from _report import write_json  # isort: skip  (benchmarks/_report.py, beside this script)

# the planner settings default to the experiment's (one source: configs/tracking/planner/)
_CONFIG = os.path.join(os.path.dirname(__file__), "..", "configs", "tracking", "planner")
_DEFAULTS = parse_config(
    OmegaConf.to_container(OmegaConf.load(os.path.join(_CONFIG, "default.yaml"))),
    PlannerSettings,
)
ALTITUDE_FLOOR = _DEFAULTS.altitude_floor
CONTINUATION = _DEFAULTS.continuation


def measure(robots, horizon, kappa, z_min, continuation, batch, steps, use_vmap=True, mode="vmap"):
    """Median seconds for ``steps`` closed-loop steps of ``batch`` scenarios (compiled);
    ``mode`` ``"vmap"`` or ``"map"`` (lax.map split over every visible device)."""
    scene = mr.TrackingScene(num_robots=robots)
    planner = tr.mpc_planner(
        scene, horizon=horizon, kappa=kappa, z_min=z_min, continuation=continuation
    )
    traj = jnp.asarray(mr.target_trajectory("figure_eight", steps))
    r0 = jnp.asarray(mr.initial_robot_positions(robots))
    one = lambda k: tr.simulate(k, planner, scene, traj, r0).error_sq  # noqa: E731
    if use_vmap:
        sim = jax.jit(lambda keys: run_batch(one, keys, mode))
    else:
        sim = jax.jit(one)

    def keys(i):
        k = jax.random.PRNGKey(i)
        return jax.random.split(k, batch) if use_vmap else k

    jax.block_until_ready(sim(keys(0)))
    times = []
    for i in range(3):
        k = keys(i + 1)
        t0 = time.perf_counter()
        jax.block_until_ready(sim(k))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=2)
    ap.add_argument("--kappa", type=float, default=_DEFAULTS.kappa)
    ap.add_argument(
        "--altitude-floor", type=float, default=ALTITUDE_FLOOR, help="m; 0 = none (experiment key)"
    )
    ap.add_argument(
        "--continuation",
        action=argparse.BooleanOptionalAction,
        default=CONTINUATION,
        help="start also from the frustum-only solution (experiment key)",
    )
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 8, 64])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--timeout", type=float, default=600.0, help="per vmapped batch [s]")
    ap.add_argument("--map-devices", type=int, nargs="*", default=[],
                    help="also lax.map batches split over this many host CPU devices")  # fmt: skip
    ap.add_argument("--only-batch", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="vmap", help=argparse.SUPPRESS)
    ap.add_argument("--cpu-devices", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    if args.cpu_devices:
        jax.config.update("jax_num_cpu_devices", args.cpu_devices)
    jax.config.update("jax_enable_x64", True)
    z_min = args.altitude_floor if args.altitude_floor > 0 else None
    common = (args.robots, args.horizon, args.kappa, z_min, args.continuation)
    if args.only_batch is not None:  # child process: one vmapped batch
        t = measure(*common, args.only_batch, args.steps, mode=args.mode)
        print(f"SECONDS {t:.9g}")
        return
    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    t1 = measure(*common, 1, args.steps, use_vmap=False)
    print(
        f"[bench] one scenario, no vmap: {t1 / args.steps:.4g} s per MPC step "
        f"(filter + optimisation, {args.robots} robots, horizon {args.horizon}, "
        f"altitude floor {args.altitude_floor} m, continuation {args.continuation}); "
        f"dissertation 0.156 s -> {0.156 / (t1 / args.steps):.2f}x"
    )
    # vmapped batches run in child processes with a timeout: on XLA's CPU runtime
    # (jax 0.10.2) the vmapped closed loop has deadlocked (all threads idle); a timeout
    # alone does not tell a deadlock from a slow batch
    rows = []
    runs = [(b, "vmap", 0) for b in args.batches]
    runs += [(b, "map", k) for b in args.batches for k in args.map_devices]
    for b, mode, k in runs:
        cmd = [sys.executable, os.path.abspath(__file__), "--only-batch", str(b)]
        cmd += ["--robots", str(args.robots), "--horizon", str(args.horizon)]
        cmd += ["--kappa", str(args.kappa), "--steps", str(args.steps)]
        cmd += ["--altitude-floor", str(args.altitude_floor), "--mode", mode]
        cmd += ["--cpu-devices", str(k)]
        cmd += ["--continuation" if args.continuation else "--no-continuation"]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
            line = [x for x in out.stdout.splitlines() if x.startswith("SECONDS")]
            t = float(line[0].split()[1]) if line else float("nan")
            status = "ok" if line else f"failed: {out.stderr.strip()[-120:]}"
        except subprocess.TimeoutExpired:
            t, status = float("nan"), f"no result in {args.timeout:.0f} s"
        rate = b * args.steps / t
        rows.append(
            {
                "scenarios": b,
                "batch": "vmap" if mode == "vmap" else f"lax.map on {k} CPU device(s)",
                "s per step (batch)": t / args.steps,
                "scenario-steps/s": rate,
                "vs unbatched": rate / (args.steps / t1),
                "status": status,
            }
        )
        print(format_table(rows[-1:], list(rows[0]), floatfmt=".3g"), flush=True)
    print(format_table(rows, list(rows[0]), floatfmt=".3g"))
    if args.json:
        setting = (
            f"{args.robots} robots, horizon {args.horizon}, altitude floor "
            f"{args.altitude_floor} m, continuation {args.continuation}, {args.steps} steps"
        )
        one = {
            "part": f"one scenario, no vmap ({setting})",
            "s per MPC step": t1 / args.steps,
            "dissertation s per step": 0.156,
            "dissertation / ours": 0.156 / (t1 / args.steps),
        }
        batched = [{"part": f"batched scenarios ({setting})", **r} for r in rows]
        write_json(args.json, __file__, argv, [one, *batched])


if __name__ == "__main__":
    main()
