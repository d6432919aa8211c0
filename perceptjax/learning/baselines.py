"""brax.training's PPO and SAC on our environments, as the model-free baselines of ch. 6.

They stand in for the dissertation's TRPO (→ PPO) and DDPG (→ SAC); results say so. The
policies are evaluated deterministically (their mean action), like the MDGPS network. The
environment must report a ``final_distance`` metric that is non-zero only on the last step
of an episode (see :mod:`perceptjax.envs.reacher`), so brax's per-episode metric sums give
the final distance d(T) at every evaluation.

brax 0.14's trainers call ``jax.device_put_replicated``, which current jax no longer
provides; :func:`ensure_brax_compat` installs the one-device equivalent (stack along a new
leading axis) when it is missing.
"""

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, Positive, check_at_least

ALGORITHMS = ("ppo", "sac")
SUBSTITUTES = {"ppo": "TRPO", "sac": "DDPG"}  # the dissertation's algorithm each stands in for


def ensure_brax_compat() -> None:
    """Provides ``jax.device_put_replicated`` for brax.training if jax lacks it."""
    try:
        jax.device_put_replicated  # noqa: B018
    except AttributeError:

        def device_put_replicated(x, devices):
            n = len(devices)
            return jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * n), x)

        jax.device_put_replicated = device_put_replicated


@dataclass(frozen=True)
class BaselineConfig:
    """One baseline run. ``episodes`` is the training budget in episodes of ``horizon``."""

    algorithm: str = "ppo"
    episodes: int = 2000
    horizon: int = 50
    learning_rate: float = 3e-4
    batch_size: int = 64
    num_envs: int = 64
    hidden: tuple = (32, 32)
    num_evals: int = 8
    discounting: float = 0.97
    # SAC: gradient steps per environment step of the ``num_envs`` batch. None = num_envs,
    # one gradient step per collected transition (the SAC paper's ratio); brax's default
    # of 1 would give 1/num_envs and leaves SAC far under-trained at these budgets.
    grad_updates_per_step: int | None = None
    seed: int = 0

    def validate(self) -> "BaselineConfig":
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"`algorithm` must be one of {ALGORITHMS}; got {self.algorithm!r}.")
        if self.episodes < 1 or self.num_evals < 1:
            raise ValueError(
                f"`episodes` and `num_evals` must be >= 1; got {self.episodes}, {self.num_evals}."
            )
        if self.grad_updates_per_step is not None and self.grad_updates_per_step < 1:
            raise ValueError(
                f"`grad_updates_per_step` must be None or >= 1; got {self.grad_updates_per_step}."
            )
        return self

    @property
    def sac_updates_per_step(self) -> int:
        g = self.grad_updates_per_step
        return int(self.num_envs if g is None else g)


def train_baseline(env, cfg: BaselineConfig, log=None) -> dict:
    """Trains PPO or SAC on ``env`` and returns its learning curve.

    Returns:
      dict with ``episodes`` [E] (training episodes at each evaluation), ``final_distance``
      [E] (mean d(T) over brax's evaluation episodes), ``seconds``.
    """
    cfg = cfg.validate()
    ensure_brax_compat()
    steps = int(cfg.episodes) * int(cfg.horizon)
    curve_ep, curve_d = [], []
    t0 = time.perf_counter()

    def progress(step, metrics):
        if "eval/episode_final_distance" in metrics:
            curve_ep.append(int(step) / cfg.horizon)
            curve_d.append(float(metrics["eval/episode_final_distance"]))
            if log:
                d = curve_d[-1]
                log(f"{cfg.algorithm}: {curve_ep[-1]:.0f} episodes, final distance {d:.4f}")

    if cfg.algorithm == "ppo":
        from brax.training.agents.ppo import networks as ppo_networks
        from brax.training.agents.ppo import train as ppo

        ppo.train(
            environment=env,
            num_timesteps=steps,
            episode_length=cfg.horizon,
            num_envs=cfg.num_envs,
            batch_size=cfg.batch_size,
            num_minibatches=4,
            unroll_length=10,
            num_updates_per_batch=4,
            learning_rate=cfg.learning_rate,
            entropy_cost=1e-3,
            discounting=cfg.discounting,
            num_evals=cfg.num_evals,
            normalize_observations=True,
            deterministic_eval=True,
            seed=cfg.seed,
            progress_fn=progress,
            network_factory=functools.partial(
                ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=tuple(cfg.hidden)
            ),
        )
    else:
        from brax.training.agents.sac import networks as sac_networks
        from brax.training.agents.sac import train as sac

        sac.train(
            environment=env,
            num_timesteps=steps,
            episode_length=cfg.horizon,
            num_envs=cfg.num_envs,
            batch_size=cfg.batch_size,
            learning_rate=cfg.learning_rate,
            discounting=cfg.discounting,
            num_evals=cfg.num_evals,
            normalize_observations=True,
            min_replay_size=min(10 * cfg.horizon * cfg.num_envs, steps // 4),
            max_replay_size=max(steps, 1000),
            grad_updates_per_step=cfg.sac_updates_per_step,
            deterministic_eval=True,
            seed=cfg.seed,
            progress_fn=progress,
            network_factory=functools.partial(
                sac_networks.make_sac_networks, hidden_layer_sizes=tuple(cfg.hidden)
            ),
        )
    return {
        "episodes": np.asarray(curve_ep),
        "final_distance": np.asarray(curve_d),
        "seconds": time.perf_counter() - t0,
    }


def episodes_to_reach(curve: dict, level: float) -> float:
    """First evaluated episode count whose final distance is ≤ ``level`` (inf if never)."""
    ok = np.nonzero(np.asarray(curve["final_distance"]) <= level)[0]
    return float(curve["episodes"][ok[0]]) if ok.size else float("inf")


@dataclass(frozen=True)
class BaselineSweep:
    """PPO / SAC over a learning-rate × batch-size grid and seeds (spec §4, §6).

    Attributes:
      algorithms: which baselines to run (``ppo``, ``sac``; empty: none).
      ppo_episodes, sac_episodes: training budgets in episodes (the dissertation's TRPO /
        DDPG budgets are 72 000 and 12 000).
      learning_rates, batch_sizes: the grid.
      seeds: seeds per grid point.
      evals: evaluations along each learning curve.
      sac_grad_updates: SAC gradient steps per step of its 64 environments (None: 64, one
        per collected transition).
    """

    algorithms: tuple[Literal["ppo", "sac"], ...] = ()
    ppo_episodes: Count = 72_000
    sac_episodes: Count = 12_000
    learning_rates: tuple[Positive, ...] = (3e-4,)
    batch_sizes: tuple[Count, ...] = (64,)
    seeds: Count = 1
    evals: Count = 8
    sac_grad_updates: Count | None = None

    def validate(self) -> "BaselineSweep":
        for a in self.algorithms:
            if a not in ALGORITHMS:
                raise ValueError(f"`algorithms` holds {a!r}; expected values in {ALGORITHMS}.")
        check_at_least(self, ("ppo_episodes", "sac_episodes", "seeds", "evals"), 1)
        if not self.learning_rates or min(self.learning_rates) <= 0:
            raise ValueError(f"`learning_rates` must be positive; got {self.learning_rates}.")
        if not self.batch_sizes or min(self.batch_sizes) < 1:
            raise ValueError(f"`batch_sizes` must be >= 1; got {self.batch_sizes}.")
        if self.sac_grad_updates is not None and self.sac_grad_updates < 1:
            raise ValueError(
                f"`sac_grad_updates` must be null or >= 1; got {self.sac_grad_updates}."
            )
        return self

    @property
    def num_runs(self) -> int:
        """Training runs of the whole sweep (algorithms × grid points × seeds)."""
        grid = len(self.learning_rates) * len(self.batch_sizes)
        return len(self.algorithms) * grid * self.seeds


def sweep(
    env,
    name: str,
    grid: BaselineSweep,
    hidden: tuple,
    seed: int,
    run: Callable[[str, BaselineConfig, Callable[[], dict]], dict] | None = None,
    log=None,
) -> dict:
    """Trains baseline ``name`` at every grid point and seed; keeps every curve and the best
    setting (lowest final distance at the end, averaged over seeds).

    Arguments:
      env: the environment; hidden: policy network widths; seed: first seed.
      run: ``run(label, config, fn) -> curve``; the default calls ``fn()``. An experiment
        passes its checkpointed unit runner, so an interrupted sweep resumes (the config
        carries every setting, for the checkpoint key).
      log: progress messages.

    Returns:
      ``{"grid": {setting: curve}, "best_setting": setting, "best": curve}``, a curve being
      ``{"episodes", "final_distance", "seconds"}`` (means over seeds).
    """
    run = run or (lambda label, cfg, fn: fn())
    episodes = grid.ppo_episodes if name == "ppo" else grid.sac_episodes
    curves = {}
    for lr in grid.learning_rates:
        for bs in grid.batch_sizes:
            runs = []
            for s in range(grid.seeds):
                cfg = BaselineConfig(
                    algorithm=name,
                    episodes=int(episodes),
                    horizon=env.horizon,
                    learning_rate=float(lr),
                    batch_size=int(bs),
                    hidden=tuple(hidden),
                    grad_updates_per_step=grid.sac_grad_updates,
                    num_evals=int(grid.evals),
                    seed=seed + s,
                ).validate()
                label = f"{name}_lr{lr}_bs{bs}_s{seed + s}"
                runs.append(run(label, cfg, lambda cfg=cfg: train_baseline(env, cfg, log=log)))
            curves[f"lr={lr},batch={bs}"] = {
                "episodes": np.asarray(runs[0]["episodes"]),
                "final_distance": np.mean([r["final_distance"] for r in runs], axis=0),
                "seconds": float(np.sum([r["seconds"] for r in runs])),
            }
    best = min(curves, key=lambda k: curves[k]["final_distance"][-1])
    return {"grid": curves, "best_setting": best, "best": curves[best]}
