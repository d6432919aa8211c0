"""Throughput of one imitation iteration against brax's own PPO, same env and batch.

Both run on the 2-target reacher (``perceptjax.envs.multi_reacher``, pure-JAX backend;
K = 2 intentions) or, with ``--env walker2d``, on brax's MJX Walker-2D
(``perceptjax.envs.locomotion``, fixed horizon; K = 3), with ``--num-envs`` episodes of
``--horizon`` steps per iteration, (100, 100) tanh networks, ``--epochs`` PPO epochs over
``--minibatches`` minibatches. Ours: collect (with the intention drawn per episode) →
discriminator and predictor steps → rewards recomputed → PPO epochs, each of collect and
update jitted once; brax PPO: its trainer unchanged (``training/sps``), with
``unroll_length = horizon`` and ``batch_size × num_minibatches = num_envs`` unrolls per
update, so both collect and learn from the same number of steps. Reported, best of
``--repeats`` after compilation: env steps per second of training, and ours / brax (the
GAN machinery's cost is the ratio's distance from 1).

    python benchmarks/imitation.py [--num-envs 128] [--env walker2d --horizon 250]
        [--json benchmarks/results/cpu-2core.json]
"""

import argparse
import functools
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import best_of_interleaved, write_json  # noqa: E402


def make_env(args):
    """The task's env (brax ``Env``) and its number of intentions K."""
    if args.env == "walker2d":
        from perceptjax.envs.locomotion import Locomotion

        return Locomotion("walker2d", "forward", terminate=False), 3
    from perceptjax.envs.multi_reacher import MultiReacher

    return MultiReacher(num_targets=2, horizon=args.horizon), 2


def ours(args):
    from perceptjax.envs.intention import IntentionWrapper
    from perceptjax.learning.gail import Demonstrations, GailConfig, gail_learner

    base, k = make_env(args)
    env = IntentionWrapper(base, "categorical", k)
    r = np.random.default_rng(0)
    n = 10_000
    demos = Demonstrations(
        r.normal(size=(n, base.observation_size)),
        np.tanh(r.normal(size=(n, base.action_size))),
        np.zeros(n, np.int32),
    )
    cfg = GailConfig(
        num_intentions=k,
        num_envs=args.num_envs,
        epochs=args.epochs,
        minibatches=args.minibatches,
        disc_steps=args.disc_steps,
        predictor_steps=args.disc_steps,
    )
    learner, _ = gail_learner(env, cfg, demos, args.horizon)
    collect, update = jax.jit(learner.collect), jax.jit(learner.update)
    holder = {"s": learner.init(jax.random.key(0))}
    keys = iter(range(10, 10_000))

    def run():
        k = jax.random.key(next(keys))
        holder["s"], m = update(holder["s"], collect(holder["s"], k), k)
        return m

    run()  # compile
    (t,) = best_of_interleaved([run], repeats=args.repeats)
    steps = args.num_envs * args.horizon
    return {
        "learner": f"perceptjax GAIL + intention (K={k})",
        "env steps/s": steps / t,
        "s per iteration": t,
    }


def brax_ppo(args):
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo
    from flax import linen

    from perceptjax.learning.baselines import ensure_brax_compat

    ensure_brax_compat()
    env, _ = make_env(args)
    sps = []

    def progress(step, metrics):
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    per_update = args.num_envs * args.horizon
    ppo.train(
        environment=env,
        num_timesteps=per_update * args.ppo_iterations,
        episode_length=args.horizon,
        num_envs=args.num_envs,
        batch_size=args.num_envs // args.minibatches,
        num_minibatches=args.minibatches,
        unroll_length=args.horizon,
        num_updates_per_batch=args.epochs,
        num_evals=args.ppo_evals,
        normalize_observations=True,
        seed=0,
        progress_fn=progress,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks,
            policy_hidden_layer_sizes=(100, 100),
            value_hidden_layer_sizes=(100, 100),
            activation=linen.tanh,
        ),
    )
    best = max(sps) if sps else float("nan")
    return {
        "learner": "brax PPO (env reward)",
        "env steps/s": best,
        "s per iteration": per_update / best,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="reacher", choices=["reacher", "walker2d"])
    ap.add_argument("--num-envs", type=int, default=128)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--minibatches", type=int, default=32)
    ap.add_argument("--disc-steps", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ppo-iterations", type=int, default=24, help="updates of brax PPO")
    ap.add_argument("--ppo-evals", type=int, default=4)
    ap.add_argument("--json", metavar="PATH", help="merge into benchmarks/results/<kind>.json")
    args = ap.parse_args(argv)
    from perceptjax.io import format_table

    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()})")
    t0 = time.perf_counter()
    rows = [ours(args)]
    print(f"[bench] ours done ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows.append(brax_ppo(args))
    print(f"[bench] brax PPO done ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows[0]["ours / brax PPO"] = rows[0]["env steps/s"] / rows[1]["env steps/s"]
    cols = list(rows[0])
    print(format_table(rows, cols, floatfmt=".4g"))
    if args.json:
        part = (
            f"imitation iteration vs brax PPO, "
            f"{'Walker-2D' if args.env == 'walker2d' else '2-target reacher'}, "
            f"{args.num_envs} envs x "
            f"{args.horizon} steps, {args.epochs} epochs x {args.minibatches} minibatches"
        )
        write_json(args.json, __file__, argv, [{"part": part, **r} for r in rows])


if __name__ == "__main__":
    main()
