"""A new GPS experiment in one page: PILQR against LQR-FLM on the point mass, through the
shared harness (resumable, checkpointed, results.json + table + plot).

    python examples/gps_point_mass.py [outdir] [iterations]
"""

import sys

import jax
import numpy as np

from perceptjax import envs
from perceptjax.control import gps, pilqr, plots
from perceptjax.core import iteration
from perceptjax.io import Experiment, configure_jax, format_table, unit_key


def main(outdir: str = "outputs/gps_point_mass", iterations: int = 6) -> dict:
    configure_jax(compilation_cache=False)
    env = envs.make("point_mass")  # any perceptjax.envs.ControlEnv
    conditions = tuple(range(env.num_conditions))
    prior = gps.PriorConfig(max_clusters=2, em_iters=5)
    exp = Experiment(outdir, "gps_point_mass", total=2 * iterations)
    key = jax.random.PRNGKey(0)
    results, rows = {}, []
    for alg in ("pilqr", "lqr_flm"):
        local = pilqr.local_optimizer(alg, pilqr.PILQRConfig())
        learner = gps.gps(env, local, conditions, samples=8, sigma0=0.5, prior=prior)
        _, history = exp.train(
            unit_key(alg, local, prior),  # checkpoint key carries the settings
            jax.jit(iteration(learner)),
            learner.init(key),
            key,
            iterations,
            record=lambda m: {"final_distance": m["final_distance"]},
        )
        history["episodes_per_condition"] = 8 * np.arange(1, iterations + 1)
        results[alg] = [history]
        final = history["final_distance"][-1]
        rows += [
            {"algorithm": alg, "condition": c, "final distance": d} for c, d in enumerate(final)
        ]
    png = plots.learning_curves(outdir, "point_mass", conditions, results, env.goal_radius)
    out = {"history": results, "plots": [png]}
    exp.finish(out, format_table(rows, ["algorithm", "condition", "final distance"]))
    return out


if __name__ == "__main__":
    main(*sys.argv[1:2], *map(int, sys.argv[2:3]))
