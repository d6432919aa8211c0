"""MJX environment throughput, side by side in one process.

1. Env overhead (gripper pusher): ``perceptjax``'s ``GripperPusher.step`` (10 ``mjx.step``
   substeps plus the TVLG state with the grasp-site velocity, the cost, the metrics and the
   observation), jitted, vmapped over the batch and scanned over the episode, against the
   raw ``mjx.step`` calls it wraps (same model, same substeps, same controls, nothing
   else), and against the MuJoCo C engine on all host cores (``mujoco.rollout``, one
   ``MjData`` per thread) stepping the same MJCF open loop with the same controls.
   Printed: env steps/s (one env step = 10 physics steps), our overhead over raw, ours/C.
2. brax's own trainers (``brax.training.agents.ppo`` / ``sac``) on our ``reacher`` and on
   brax's ``reacher`` (MJX backend) with the same settings: env steps/s as brax reports it
   (``training/sps`` of the last evaluation, compile excluded). Skipped with ``--skip-rl``.

The dtype is jax's default: float32 unless ``--float64`` (``jax_enable_x64``).

Usage::

    python benchmarks/envs.py --batches 1024 8192
    python benchmarks/envs.py --batches 16 64 --steps 20 --rl-batch 64 --rl-steps 20000
"""

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from _report import best_of_interleaved, write_json  # isort: skip  (benchmarks/_report.py, beside this script)


def env_overhead(batches, steps, repeats, c_threads, solver=None):
    """``solver = (iterations, ls_iterations)`` overrides the model's constraint-solver
    settings for MJX and the C engine alike (None: the model's own, 100 and 50)."""
    import mujoco
    from mujoco import mjx
    from mujoco import rollout as mj_rollout

    from perceptjax.envs import make

    env = make("gripper_pusher")
    if solver is not None:
        env.mj_model.opt.iterations, env.mj_model.opt.ls_iterations = solver
        env.sys = mjx.put_model(env.mj_model)
    nu = env.action_size
    rows = []
    for b in batches:
        rng = np.random.default_rng(0)
        acts = jnp.asarray(rng.uniform(-1, 1, (steps, b, nu)), env.sys.opt.timestep.dtype)
        states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), b))

        @jax.jit
        def ours(s0, acts):
            def body(s, a):
                s = jax.vmap(env.step)(s, a)
                return s, None

            s, _ = jax.lax.scan(body, s0, acts)
            return s.obs

        @jax.jit
        def raw(d0, acts):
            def substeps(d, a):
                d = d.replace(ctrl=a)

                def one(d, _):
                    return mjx.step(env.sys, d), None

                return jax.lax.scan(one, d, None, length=env.n_frames)[0]

            def body(d, a):
                return jax.vmap(substeps)(d, a), None

            d, _ = jax.lax.scan(body, d0, acts)
            return d.qpos

        t_ours, t_raw = best_of_interleaved(
            [
                lambda s=states, a=acts: ours(s, a),
                lambda s=states, a=acts: raw(s.pipeline_state, a),
            ],
            repeats,
        )
        # the C engine: same initial states and controls (each repeated over the substeps)
        m = env.mj_model
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        d = mujoco.MjData(m)
        ps = states.pipeline_state
        init = np.empty((b, mujoco.mj_stateSize(m, spec)))
        qpos, qvel = np.asarray(ps.qpos, np.float64), np.asarray(ps.qvel, np.float64)
        mocap = np.asarray(ps.mocap_pos, np.float64)
        for i in range(b):
            d.qpos[:], d.qvel[:], d.mocap_pos[:] = qpos[i], qvel[i], mocap[i]
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, init[i], spec)
        ctrl = np.repeat(np.asarray(acts, np.float64).transpose(1, 0, 2), env.n_frames, axis=1)
        datas = [mujoco.MjData(m) for _ in range(c_threads)]
        kw = dict(initial_state=init, control=ctrl, persistent_pool=True)
        mj_rollout.rollout(m, datas, **kw)  # pool start-up
        t0 = time.perf_counter()
        mj_rollout.rollout(m, datas, **kw)
        t_c = time.perf_counter() - t0
        es = b * steps
        rows.append(
            {
                "batch": b,
                "dtype": str(ps.qpos.dtype),
                "ours env steps/s": es / t_ours,
                "raw mjx.step env steps/s": es / t_raw,
                f"C engine ({c_threads} threads) env steps/s": es / t_c,
                "overhead ours/raw − 1": t_ours / t_raw - 1.0,
                "ours/C": t_c / t_ours,
            }
        )
        print(f"[bench] pusher batch {b} done", flush=True)
    return rows


def rl_throughput(algorithms, batch, timesteps, episode_length):
    import functools

    from brax import envs as brax_envs
    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import train as sac

    from perceptjax.envs import make
    from perceptjax.learning.baselines import ensure_brax_compat

    ensure_brax_compat()
    rows = []
    for algo in algorithms:
        for name, env in (
            ("ours (perceptjax reacher)", make("reacher")),
            ("brax reacher (mjx)", brax_envs.get_environment("reacher", backend="mjx")),
        ):
            sps = []

            def progress(step, metrics, sps=sps):
                if "training/sps" in metrics:
                    sps.append(float(metrics["training/sps"]))

            common = dict(
                environment=env,
                num_timesteps=timesteps,
                episode_length=episode_length,
                num_envs=batch,
                num_evals=4,
                seed=0,
                progress_fn=progress,
            )
            if algo == "ppo":
                fn = functools.partial(
                    ppo.train, unroll_length=10, num_minibatches=8, num_updates_per_batch=4,
                    batch_size=max(batch // 8, 8), **common,
                )  # fmt: skip
            else:
                fn = functools.partial(
                    sac.train, batch_size=256, grad_updates_per_step=1,
                    min_replay_size=1024, max_replay_size=timesteps, **common,
                )  # fmt: skip
            t0 = time.perf_counter()
            fn()
            wall = time.perf_counter() - t0
            rows.append(
                {
                    "algorithm": algo,
                    "env": name,
                    "num_envs": batch,
                    "env steps/s (brax training/sps, last)": sps[-1] if sps else None,
                    "wall s (incl. compile)": wall,
                }
            )
            print(f"[bench] {algo} on {name} done", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1024, 8192])
    ap.add_argument("--steps", type=int, default=50, help="env steps per timed rollout")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--c-threads", type=int, default=os.cpu_count())
    ap.add_argument("--skip-rl", action="store_true")
    ap.add_argument("--skip-step", action="store_true", help="only the brax trainers")
    ap.add_argument("--rl", nargs="+", default=["ppo", "sac"], choices=["ppo", "sac"])
    ap.add_argument("--rl-batch", type=int, default=2048)
    ap.add_argument("--rl-steps", type=int, default=2_000_000)
    ap.add_argument("--rl-episode-length", type=int, default=50)
    ap.add_argument("--float64", action="store_true")
    ap.add_argument("--solver", type=int, nargs=2, metavar=("ITERATIONS", "LS_ITERATIONS"),
                    help="constraint-solver iterations for MJX and the C engine alike "
                         "(default: the model's own)")  # fmt: skip
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    from perceptjax.io import format_table

    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    rows = []
    if not args.skip_step:
        over = env_overhead(args.batches, args.steps, args.repeats, args.c_threads, args.solver)
        print(format_table(over, list(over[0]), floatfmt=".3g"))
        part = f"pusher env step vs raw mjx.step vs C engine ({args.steps} steps)"
        if args.solver:
            part += f", solver iterations {args.solver[0]} / line search {args.solver[1]}"
        rows += [{"part": part, **r} for r in over]
    if not args.skip_rl:
        rl = rl_throughput(args.rl, args.rl_batch, args.rl_steps, args.rl_episode_length)
        print(format_table(rl, list(rl[0]), floatfmt=".3g"))
        rows += [{"part": "brax trainers on our reacher vs brax's reacher", **r} for r in rl]
    if args.json:
        write_json(args.json, __file__, argv, rows)


if __name__ == "__main__":
    main()
