"""Throughput of the skill-embedding learner against brax's SAC, same env and batch.

Both learn on the PM-2 point mass (``perceptjax.envs.goal_point_mass``, pure-JAX backend)
with ``--num-envs`` actors and the same update-to-data ratio: ours collects
``--collect-steps`` steps per actor and then takes ``--updates`` gradient steps (one
iteration, jitted); brax SAC takes ``updates / collect-steps`` gradient steps per batched
env step. Both use ``--hidden`` × 2 networks. Reported, best of ``--repeats`` after
compilation: env steps/s and gradient steps/s, and ours / brax.

A gradient step is not the same work in both: ours regresses B snippets of N steps with
M-sample Retrace targets and also updates the embedding and the inference network (B·N
transitions per step), brax SAC a batch of ``--sac-batch`` single transitions (default
B·N, so both read as many transitions per step).

    python benchmarks/embedding.py [--num-envs 16] [--json benchmarks/results/cpu-2core.json]
"""

import argparse
import functools
import os
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(__file__))
from _report import best_of_interleaved, write_json  # noqa: E402


def ours(args):
    from perceptjax.core.learner import iteration
    from perceptjax.envs.goal_point_mass import GoalPointMass
    from perceptjax.learning.skill_embedding import EmbeddingConfig, skill_embedding_learner

    env = GoalPointMass("pm2", horizon=args.horizon)
    cfg = EmbeddingConfig(
        hidden=(args.hidden, args.hidden),
        num_envs=args.num_envs,
        collect_steps=args.collect_steps,
        updates=args.updates,
        capacity=max(200_000, args.num_envs * args.collect_steps),
    )
    learner = skill_embedding_learner(env, cfg)
    step = jax.jit(iteration(learner))
    state = learner.init(jax.random.key(0))
    for i in range(3):  # fill the replay a little, and compile
        state, _ = step(state, jax.random.key(i))
    keys = iter(range(10, 10_000))
    holder = {"s": state}

    def run():
        holder["s"], m = step(holder["s"], jax.random.key(next(keys)))
        return m

    (t,) = best_of_interleaved([run], repeats=args.repeats)
    env_steps = args.num_envs * args.collect_steps
    return {
        "learner": "perceptjax skill embedding (Gaussian, d=3)",
        "env steps/s": env_steps / t,
        "gradient steps/s": args.updates / t,
        "s per iteration": t,
        "transitions per gradient step": cfg.batch * cfg.snippet,
    }


def brax_sac(args):
    from brax.training.agents.sac import networks as sac_networks
    from brax.training.agents.sac import train as sac

    from perceptjax.envs.goal_point_mass import GoalPointMass
    from perceptjax.learning.baselines import ensure_brax_compat

    ensure_brax_compat()
    env = GoalPointMass("pm2", horizon=args.horizon)
    per_step = max(1, round(args.updates / args.collect_steps))
    sps = []

    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    timesteps = args.num_envs * args.collect_steps * args.sac_iterations
    sac.train(
        environment=env,
        num_timesteps=timesteps,
        episode_length=args.horizon,
        num_envs=args.num_envs,
        batch_size=args.sac_batch,
        grad_updates_per_step=per_step,
        min_replay_size=args.num_envs * args.collect_steps,
        max_replay_size=timesteps,
        num_evals=4,
        seed=0,
        progress_fn=progress,
        network_factory=functools.partial(
            sac_networks.make_sac_networks, hidden_layer_sizes=(args.hidden, args.hidden)
        ),
    )
    best = max(sps) if sps else float("nan")
    return {
        "learner": "brax SAC (flat policy)",
        "env steps/s": best,
        "gradient steps/s": best * per_step / args.num_envs,
        "s per iteration": args.num_envs * args.collect_steps / best,
        "transitions per gradient step": args.sac_batch,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--collect-steps", type=int, default=50)
    ap.add_argument("--updates", type=int, default=100)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--horizon", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sac-batch", type=int, default=320)
    ap.add_argument("--sac-iterations", type=int, default=12, help="collects of brax SAC")
    ap.add_argument("--json", metavar="PATH", help="merge into benchmarks/results/<kind>.json")
    args = ap.parse_args(argv)
    from perceptjax.io import format_table

    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    t0 = time.perf_counter()
    rows = [ours(args)]
    print(f"[bench] ours done ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows.append(brax_sac(args))
    print(f"[bench] brax SAC done ({time.perf_counter() - t0:.0f} s)", flush=True)
    for key in ("env steps/s", "gradient steps/s"):
        rows[0][f"{key} ours / brax SAC"] = rows[0][key] / rows[1][key]
    cols = list(rows[0])
    print(format_table(rows, cols, floatfmt=".4g"))
    if args.json:
        part = (
            f"skill-embedding learner vs brax SAC, PM-2, {args.num_envs} envs, "
            f"{args.updates} updates per {args.collect_steps} steps, {args.hidden}x2"
        )
        write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
