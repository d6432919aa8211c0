"""Scaling over devices: throughput on 1, 2, 4, 8 … devices, each count in a fresh process
that sees only that many devices (``CUDA_VISIBLE_DEVICES`` on GPUs; forced host devices on
CPU, which shows the mechanism, not a speed-up).

(a) Weak scaling: gripper-pusher MJX rollouts (our env step, a fixed open-loop control
    sequence) at a fixed batch per device, split over the devices with
    ``perceptjax.core.sharding.sharded_map``; efficiency = throughput / (k · throughput on 1).
(b) Strong scaling: brax's PPO on our reacher at a fixed global number of environments
    (brax splits them over the local devices itself); env steps/s as brax reports it
    (``training/sps``, compile excluded); efficiency = sps / (k · sps on 1).

Usage::

    python benchmarks/scaling.py --devices 1 2 4 8
    python benchmarks/scaling.py --devices 1 2 --per-device-batch 8 --steps 5 --skip-ppo
"""

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def child(args):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from perceptjax.core.sharding import batch_mesh, sharded_map
    from perceptjax.envs import make

    k = len(jax.devices())
    out = {"devices": k, "device": jax.devices()[0].device_kind}
    env = make("gripper_pusher")
    b = args.per_device_batch * k
    acts = jnp.asarray(
        np.random.default_rng(0).uniform(-1, 1, (b, args.steps, env.action_size)), jnp.float32
    )
    keys = jax.random.split(jax.random.PRNGKey(0), b)

    def episode(key, a):
        s0 = env.reset(key)
        s, _ = jax.lax.scan(lambda s, u: (env.step(s, u), None), s0, a)
        return s.obs

    run = sharded_map(episode, batch_mesh())
    jax.block_until_ready(run(keys, acts))
    best = np.inf
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(run(keys, acts))
        best = min(best, time.perf_counter() - t0)
    out["rollout env steps/s"] = b * args.steps / best
    out["global batch"] = b
    if not args.skip_ppo:
        from brax.training.agents.ppo import train as ppo

        from perceptjax.learning.baselines import ensure_brax_compat

        ensure_brax_compat()
        sps = []
        ppo.train(
            environment=make("reacher"), num_timesteps=args.ppo_steps, episode_length=50,
            num_envs=args.ppo_envs, batch_size=max(args.ppo_envs // 8, 8), unroll_length=10,
            num_minibatches=8, num_updates_per_batch=4, num_evals=4, seed=0,
            progress_fn=lambda step, m: sps.append(float(m["training/sps"]))
            if "training/sps" in m else None,
        )  # fmt: skip
        out["ppo env steps/s"] = sps[-1] if sps else None
    print("RESULT " + json.dumps(out), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--per-device-batch", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ppo-envs", type=int, default=2048)
    ap.add_argument("--ppo-steps", type=int, default=1_000_000)
    ap.add_argument("--skip-ppo", action="store_true")
    ap.add_argument("--timeout", type=float, default=900.0, help="per device count (s)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    import jax

    gpu = jax.default_backend() == "gpu"
    available = len(jax.devices()) if gpu else max(args.devices)
    rows, base = [], {}
    passthrough = [
        f"--per-device-batch={args.per_device_batch}", f"--steps={args.steps}",
        f"--repeats={args.repeats}", f"--ppo-envs={args.ppo_envs}",
        f"--ppo-steps={args.ppo_steps}", *(["--skip-ppo"] if args.skip_ppo else []),
    ]  # fmt: skip
    for k in args.devices:
        if k > available:
            print(f"[bench] {k} devices: only {available} visible, skipped", flush=True)
            continue
        env = dict(os.environ)
        if gpu:
            env["CUDA_VISIBLE_DEVICES"] = ",".join(map(str, range(k)))
        else:
            env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={k}"
            env["JAX_PLATFORMS"] = "cpu"
        cmd = [sys.executable, os.path.abspath(__file__), "--child", *passthrough]
        try:
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True,
                                  timeout=args.timeout)  # fmt: skip
        except subprocess.TimeoutExpired:
            print(f"[bench] {k} devices: no result within {args.timeout:.0f} s", flush=True)
            continue
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
        if not lines:
            print(f"[bench] {k} devices failed:\n{proc.stderr[-2000:]}", flush=True)
            continue
        r = json.loads(lines[-1][len("RESULT ") :])
        for key in ("rollout env steps/s", "ppo env steps/s"):
            if r.get(key) and k == min(args.devices):
                base[key] = r[key] / k
        row = {"devices": k, "device": r["device"], "rollout global batch": r["global batch"],
               "rollout env steps/s": r["rollout env steps/s"]}  # fmt: skip
        row["rollout efficiency (weak)"] = r["rollout env steps/s"] / (
            k * base["rollout env steps/s"]
        )
        if r.get("ppo env steps/s"):
            row["ppo env steps/s"] = r["ppo env steps/s"]
            row["ppo efficiency (strong)"] = r["ppo env steps/s"] / (k * base["ppo env steps/s"])
        rows.append(row)
        print(f"[bench] {k} devices: {row}", flush=True)
    from perceptjax.io import format_table

    if rows:
        print(format_table(rows, list(rows[0]), floatfmt=".3g"))
    if args.json and rows:
        sys.path.insert(0, HERE)
        from _report import write_json

        part = (f"scaling: pusher rollouts {args.per_device_batch} per device × {args.steps} "
                f"steps; PPO on our reacher, {args.ppo_envs} envs")  # fmt: skip
        write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
