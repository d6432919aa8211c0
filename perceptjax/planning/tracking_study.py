"""The occlusion-aware tracking study of dissertation ch. 3 (Table 3.1, Figs. 3.4, 3.6).

What ``experiments/tracking.py`` wires together: the study's config (:class:`TrackingStudyConfig`,
whose nested objects are the library's :class:`~perceptjax.systems.multirobot.TrackingScene`,
:class:`~perceptjax.planning.tracking.TrackingCost`, :class:`PlannerSettings` and
:class:`EvaluationSettings`), the planner of each method, one unit of the protocol (a batch
of ``runs`` closed-loop episodes of one method on one target, :func:`episode_batch`) and its
settings-keyed checkpoint key, the sampling budget matched to ours' optimisation time, the
per-step timing, and the summaries and claim checks of Table 3.1.

Methods: ``ours`` (occlusion-aware 3-D optimisation, :func:`tracking.mpc_planner`),
``no_occ`` (the same optimiser, frustum-only), ``random`` / ``lattice`` (sampling with
``N_s`` candidates, :func:`tracking.sampling_planner`) and ``level`` (the level-based 2-D
method, :func:`tracking.level_planner`).
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, NonNegative, NonNegInt, Positive
from perceptjax.core.optimize import projected_newton
from perceptjax.core.sharding import batch_mesh, sharded_lax_map, sharded_map
from perceptjax.core.stats import (
    geometric_mean_ratio_bootstrap,
    holm,
    paired_interval,
    tost_paired_log_ratio,
    welch,
    wilcoxon_signed_rank,
)
from perceptjax.io.config import to_dict
from perceptjax.io.experiment import unit_key
from perceptjax.io.results import format_table
from perceptjax.planning import tracking as tr
from perceptjax.systems import multirobot as mr

__all__ = [
    "LABELS",
    "METHODS",
    "EpisodeUnit",
    "EvaluationSettings",
    "PlannerSettings",
    "TrackingStudyConfig",
    "calibrate_samples",
    "availability_calibration",
    "columns_comparison",
    "static_oracle",
    "equivalence",
    "run_batch",
    "choices",
    "episode_batch",
    "episode_key",
    "episode_units",
    "make_planner",
    "method_comparison",
    "mpc_step_timing",
    "plan_time",
    "step_time",
    "study_checks",
    "summarize",
    "timing_check",
]

METHODS = ("level", "lattice", "random", "no_occ", "ours")
LABELS = {
    "level": "level-based 2D opt.",
    "lattice": "lattice",
    "random": "sampling",
    "no_occ": "3D opt. no occ.",
    "ours": "ours (3D opt.)",
}
SAMPLERS = ("random", "lattice")
BATCH_MODES = ("map", "vmap")
EQUIVALENCE_MARGIN = 0.10  # ±10 % on the per-run ratio no-occ / ours (TOST)
DISSERTATION_STEP_S = 0.156  # s per MPC step reported for 3 quadrotors


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """Settings shared by the planners of every method (config group ``planner``).

    kappa: sigmoid slope of the availability (1/m, Eq. 3.7); margin: plan with the sigmoid
    shifted this far inside the visible region (m); near_plane_margin: plan with the near
    plane raised this far (m; the world and the filter keep ``scene.s_min``);
    altitude_floor: keep the quadrotors above it (m, a box on ``u_z``; 0 = none);
    continuation: ours also starts from the frustum-only solution; max_iter, ftol: the
    projected-Newton iterations per MPC step and its relative stopping gain; samples: N_s
    of the sampling baselines (0 = match ours' time per optimisation).
    """

    kappa: Positive = 20.0
    margin: NonNegative = 0.0
    near_plane_margin: NonNegative = 0.0
    altitude_floor: NonNegative = 0.5
    continuation: bool = True
    max_iter: Count = 20
    ftol: Positive = 1e-5
    samples: NonNegInt = 0  # 0 = calibrate

    @property
    def z_min(self) -> float | None:
        """The planners' altitude floor (m), None when off."""
        return self.altitude_floor if self.altitude_floor > 0 else None


@dataclasses.dataclass(frozen=True)
class EvaluationSettings:
    """What is measured besides the episodes (config group ``evaluation``).

    timing_steps: closed-loop steps per timed episode; low_altitude: count the steps with a
    quadrotor below this altitude (m); oracle_points: run :func:`static_oracle` on this
    many evenly spaced figure-eight points first (0: skip); calibration_teams: team sizes
    whose planner calibration (:func:`availability_calibration`, ours and no-occ) is
    measured on the figure eight.
    """

    timing_steps: Count = 30
    low_altitude: NonNegative = 0.3
    oracle_points: NonNegInt = 0
    calibration_teams: tuple[Count, ...] = ()


@dataclasses.dataclass(frozen=True)
class TrackingStudyConfig:
    """The whole study: protocol keys at the top, one nested library object per concern.

    ``scene.num_robots`` and ``horizon`` are the team and horizon of Table 3.1; ``horizons``
    (Fig. 3.4) and ``team_sizes`` (Fig. 3.6) are run with ours on the figure eight.
    ``steps`` gives one episode length per entry of ``targets``.
    """

    seed: NonNegInt = 0
    runs: Count = 2
    targets: tuple[str, ...] = mr.TARGETS
    steps: tuple[Count, ...] = (150, 150, 150)
    methods: tuple[str, ...] = METHODS
    horizon: Count = 2
    horizons: tuple[Count, ...] = (2,)
    team_sizes: tuple[Count, ...] = (1, 3, 5)
    scene: mr.TrackingScene = mr.TrackingScene()
    cost: tr.TrackingCost = tr.TrackingCost()
    planner: PlannerSettings = PlannerSettings()
    evaluation: EvaluationSettings = EvaluationSettings()
    # devices the episodes of a unit are split over (0: every visible device); each one
    # runs its share one after another (batch=map) or as one vmapped batch (batch=vmap)
    devices: NonNegInt = 0
    batch: str = "map"
    # split the host CPU into this many JAX devices before anything runs (0: JAX's default,
    # one CPU device); with devices=0 the runs of a unit are then spread over the cores
    cpu_devices: NonNegInt = 0
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> TrackingStudyConfig:
        if len(self.steps) != len(self.targets):
            raise ValueError(
                f"`steps` must give one episode length per target {self.targets}; got {self.steps}"
            )
        for t in self.targets:
            if t not in mr.TARGETS:
                raise ValueError(f"`targets` entries must be in {mr.TARGETS}; got {t!r}")
        for m in self.methods:
            if m not in METHODS:
                raise ValueError(f"`methods` entries must be in {METHODS}; got {m!r}")
        if self.batch not in BATCH_MODES:
            raise ValueError(f"`batch` must be one of {BATCH_MODES}; got {self.batch!r}")
        return self

    @property
    def num_robots(self) -> int:
        return self.scene.num_robots

    @property
    def figure_eight(self) -> str:
        """The target of the horizon and team-size studies (the first one if absent)."""
        return "figure_eight" if "figure_eight" in self.targets else self.targets[0]


class EpisodeUnit(NamedTuple):
    """One unit of the protocol: ``runs`` episodes of ``method`` on ``target``."""

    target: str
    method: str
    num_robots: int
    horizon: int
    steps: int
    samples: int  # N_s (samplers), 0 otherwise

    @property
    def name(self) -> str:
        """``target/method/n<robots>/h<horizon>``: the unit's key in the summaries."""
        return f"{self.target}/{self.method}/n{self.num_robots}/h{self.horizon}"


def episode_units(cfg: TrackingStudyConfig, samples: int) -> list[EpisodeUnit]:
    """Table 3.1's units (every method on every target), then ours on the figure eight at
    the other horizons and team sizes."""
    steps = dict(zip(cfg.targets, cfg.steps, strict=True))
    n, h = cfg.num_robots, cfg.horizon
    units = [
        EpisodeUnit(t, m, n, h, steps[t], samples if m in SAMPLERS else 0)
        for t in cfg.targets
        for m in cfg.methods
    ]
    fig8 = cfg.figure_eight
    units += [EpisodeUnit(fig8, "ours", n, v, steps[fig8], 0) for v in cfg.horizons if v != h]
    units += [EpisodeUnit(fig8, "ours", v, h, steps[fig8], 0) for v in cfg.team_sizes if v != n]
    return units


def episode_key(cfg: TrackingStudyConfig, unit: EpisodeUnit) -> str:
    """Checkpoint key of one unit: its own settings plus a hash of every other setting an
    episode depends on (scene, cost, planner, runs, seed), so a re-run in the same folder
    with other planner or scene settings recomputes instead of restoring stale units, and
    a run that only adds targets, methods, horizons or team sizes resumes the others. The
    sampling budget is part of the samplers' keys only; evaluation settings of none."""
    ns = f"/Ns{unit.samples}" if unit.method in SAMPLERS else ""
    name = f"{unit.name}/T{unit.steps}{ns}"
    scene = to_dict(cfg.scene._replace(num_robots=unit.num_robots))
    if not cfg.scene.columns:  # a scene without columns keeps the keys it had before them
        del scene["columns"], scene["column_spacing"]
    planner = dataclasses.replace(cfg.planner, samples=0)
    return unit_key(name, scene, cfg.cost, planner, {"runs": cfg.runs, "seed": cfg.seed})


def make_planner(
    settings: PlannerSettings,
    cost: tr.TrackingCost,
    method: str,
    scene: mr.TrackingScene,
    horizon: int,
    samples: int,
) -> tr.Planner:
    """The planner of ``method`` for ``scene`` (its model of the sensor has the near plane
    raised by ``settings.near_plane_margin``; the simulated world and the filter keep
    ``scene``)."""
    scene = scene._replace(s_min=scene.s_min + settings.near_plane_margin)
    common = dict(horizon=horizon, cost=cost, kappa=settings.kappa)
    z_min = settings.z_min
    opt = dict(max_iter=settings.max_iter, ftol=settings.ftol, margin=settings.margin, z_min=z_min)
    if method == "ours":
        return tr.mpc_planner(scene, continuation=settings.continuation, **opt, **common)
    if method == "no_occ":
        return tr.mpc_planner(scene, occlusions=False, **opt, **common)
    if method in SAMPLERS:
        return tr.sampling_planner(
            scene, samples, kind=method, margin=settings.margin, z_min=z_min, **common
        )
    if method == "level":
        return tr.level_planner(scene, max_iter=settings.max_iter, margin=settings.margin, **common)
    raise ValueError(f"`method` must be one of {METHODS}; got {method!r}")


def episode_batch(cfg: TrackingStudyConfig, unit: EpisodeUnit) -> dict:
    """``cfg.runs`` closed-loop episodes of one unit (keys split from ``cfg.seed``; the
    random walk is drawn with ``cfg.seed``): per-step records [runs, T] and run 0's
    trajectories, as NumPy."""
    scene = cfg.scene._replace(num_robots=unit.num_robots)
    planner = make_planner(cfg.planner, cfg.cost, unit.method, scene, unit.horizon, unit.samples)
    traj = jnp.asarray(mr.target_trajectory(unit.target, unit.steps, scene.dt, seed=cfg.seed))
    r0 = jnp.asarray(mr.initial_robot_positions(unit.num_robots))
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.runs)
    report = None
    if cfg.progress:
        t0, seen = time.perf_counter(), {"run": 0, "last": 0}

        lanes = batch_mesh(cfg.devices).size if cfg.batch == "map" else cfg.runs

        def report(steps):  # each device runs its episodes one after another (batch=map)
            steps = int(steps)
            if lanes == 1:
                if steps <= seen["last"]:
                    seen["run"] += 1
                seen["last"] = steps
                where = f"run {seen['run'] + 1}/{cfg.runs}"
            else:  # several episodes at once: no run index
                where = f"{cfg.runs} runs, {lanes} at a time"
            print(
                f"[tracking] {unit.name}: {where}, MPC step {steps}/{unit.steps}, "
                f"{time.perf_counter() - t0:.0f}s",
                flush=True,
            )

    every = max(unit.steps // 4, 1)

    def episode(k):
        return tr.simulate(k, planner, scene, traj, r0, report=report, report_every=every)

    h = jax.block_until_ready(run_batch(episode, keys, cfg.batch, cfg.devices))
    return {
        "error_sq": np.asarray(h.error_sq),
        "trace": np.asarray(h.trace),
        "target_occluded": np.asarray(h.target_occluded),
        "target_seen": np.asarray(h.target_seen),
        "min_altitude": np.asarray(h.min_altitude),
        "iterations": np.asarray(h.iterations),
        "robots0": np.asarray(h.robots[0]),
        "target0": np.asarray(h.target[0]),
        "estimate0": np.asarray(h.estimate[0]),
    }


def run_batch(episode, keys: jax.Array, batch: str = "map", devices: int = 0):
    """Runs ``episode(key)`` for every key of ``keys`` [R, 2] in one jitted call, split over
    ``devices`` (0: every visible device): ``batch="map"`` runs each device's share one
    episode after another (``lax.map``), ``"vmap"`` as one vectorised batch (``vmap``).

    On the CPU the map is the faster form (``benchmarks/tracking.py``): an episode's work
    is the projected-Newton Hessians, which vectorise poorly across episodes on CPU cores,
    and a vmapped ``while_loop`` runs every episode to the slowest one's iteration count.
    The vmap is for accelerators. Both give the same episodes (tested). A vmapped batch
    that does not divide over the devices is refused by name (see
    :func:`perceptjax.core.sharding.sharded_map`)."""
    if batch not in BATCH_MODES:
        raise ValueError(f"`batch` must be one of {BATCH_MODES}; got {batch!r}")
    mesh = batch_mesh(devices)
    sim = sharded_map(episode, mesh) if batch == "vmap" else sharded_lax_map(episode, mesh)
    return sim(keys)


def step_time(
    cfg: TrackingStudyConfig, method: str, num_robots: int, horizon: int, samples: int
) -> tuple[float, float]:
    """Mean and std of the wall-clock seconds per closed-loop MPC step (filter +
    optimisation, after compilation) over three episodes of ``evaluation.timing_steps``
    steps on the figure eight."""
    steps = cfg.evaluation.timing_steps
    scene = cfg.scene._replace(num_robots=num_robots)
    planner = make_planner(cfg.planner, cfg.cost, method, scene, horizon, samples)
    traj = jnp.asarray(mr.target_trajectory("figure_eight", steps, scene.dt))
    r0 = jnp.asarray(mr.initial_robot_positions(num_robots))
    sim = jax.jit(lambda k: tr.simulate(k, planner, scene, traj, r0).error_sq)
    jax.block_until_ready(sim(jax.random.PRNGKey(0)))
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(sim(jax.random.PRNGKey(i + 1)))
        times.append((time.perf_counter() - t0) / steps)
    return float(np.mean(times)), float(np.std(times))


def mpc_step_timing(cfg: TrackingStudyConfig) -> dict:
    """``{"ours_n<n>": {"mean_s", "std_s"}}``: ours' time per MPC step for each team size."""
    out = {}
    for n in cfg.team_sizes:
        mean, std = step_time(cfg, "ours", n, cfg.horizon, 0)
        out[f"ours_n{n}"] = {"mean_s": mean, "std_s": std}
    return out


def plan_time(planner: tr.Planner, belief, repeats: int = 20) -> float:
    """Seconds per ``planner.plan`` call (compiled) from its initial state."""
    plan = jax.jit(planner.plan)
    state = planner.init()
    key = jax.random.PRNGKey(0)
    jax.block_until_ready(plan(state, belief, key))
    t0 = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(plan(state, belief, key))
    return (time.perf_counter() - t0) / repeats


def calibrate_samples(cfg: TrackingStudyConfig) -> tuple[int, float]:
    """``(N_s, t_ours)``: the largest power-of-two N_s (16 … 65536) whose sampling step is no
    slower than ours' optimisation, and ours' seconds per optimisation."""
    scene = cfg.scene
    r0 = jnp.asarray(mr.initial_robot_positions(scene.num_robots))
    belief = tr.initial_belief(r0, jnp.asarray(mr.target_trajectory("figure_eight", 1)[0]))

    def planner(method, n):
        return make_planner(cfg.planner, cfg.cost, method, scene, cfg.horizon, n)

    t_ours = plan_time(planner("ours", 0), belief)
    best, n = 16, 16
    while n <= 65536:
        t = plan_time(planner("random", n), belief)
        if t > t_ours:
            break
        best, n = n, 2 * n
    return best, t_ours


def summarize(batch: dict, low_altitude: float) -> dict:
    """Errors (squared planar, m², and Euclidean, m), covariance trace, occlusion fraction,
    low-altitude steps and iterations of one unit, plus its per-run averages and maxima."""
    e = np.asarray(batch["error_sq"])
    run_mean, run_max = e.mean(1), e.max(1)
    eu = np.sqrt(e)
    return {
        "avg_error_m2": float(run_mean.mean()),
        "avg_error_m2_std": float(e.std()),
        "avg_max_error_m2": float(run_max.mean()),
        "avg_max_error_m2_std": float(run_max.std()),
        "avg_error_m": float(eu.mean()),
        "avg_max_error_m": float(eu.max(1).mean()),
        "mean_trace_m2": float(np.mean(batch["trace"])),
        "occluded_fraction": float(np.mean(batch["target_occluded"])),
        "low_altitude_steps": int(np.sum(np.asarray(batch["min_altitude"]) < low_altitude)),
        "mean_iterations": float(np.mean(batch["iterations"])),
        "target_lost_steps": int(np.sum(np.asarray(batch["target_seen"]) == 0)),
        "per_run_target_lost_steps": np.sum(np.asarray(batch["target_seen"]) == 0, 1).tolist(),
        "per_run_avg_error_m2": run_mean.tolist(),
        "per_run_max_error_m2": run_max.tolist(),
    }


def method_comparison(cfg: TrackingStudyConfig, summary: dict) -> tuple[str, dict]:
    """Table 3.1 (avg. max and avg. error per target, and each relative to the worst) and,
    per target, whether ours has the lowest errors, Welch p of ours against each baseline
    (NaN with fewer than two runs) and the next best method's error relative to ours'."""
    base = f"n{cfg.num_robots}/h{cfg.horizon}"
    rows, checks = [], {}
    for t in cfg.targets:
        s = {m: summary[f"{t}/{m}/{base}"] for m in cfg.methods}
        for metric, name in (("avg_max_error_m2", "avg. max"), ("avg_error_m2", "avg.")):
            worst = max(v[metric] for v in s.values())
            rows.append(
                {"metric": f"{name} tracking error ({t}) [m²]"}
                | {LABELS[m]: f"{s[m][metric]:.3g} ± {s[m][metric + '_std']:.2g}" for m in s}
            )
            rows.append(
                {"metric": f"{name} rel. ({t})"}
                | {LABELS[m]: f"{worst / s[m][metric]:.1f}x" for m in s}
            )
        if "ours" in s:
            ours = s["ours"]
            others = {m: v for m, v in s.items() if m != "ours"}
            checks[t] = {
                "ours_lowest_avg_error": all(
                    ours["avg_error_m2"] < v["avg_error_m2"] for v in others.values()
                ),
                "ours_lowest_avg_max_error": all(
                    ours["avg_max_error_m2"] < v["avg_max_error_m2"] for v in others.values()
                ),
                "welch_p_avg_error_vs": {
                    m: welch(ours["per_run_avg_error_m2"], v["per_run_avg_error_m2"])
                    for m, v in others.items()
                },
                "next_best_ratio_avg_error": min(v["avg_error_m2"] for v in others.values())
                / ours["avg_error_m2"]
                if others
                else None,
            }
            if "no_occ" in s:
                checks[t]["equivalence_vs_no_occ"] = equivalence(
                    s["no_occ"]["per_run_avg_error_m2"], ours["per_run_avg_error_m2"]
                )
    table = format_table(rows, ["metric"] + [LABELS[m] for m in cfg.methods])
    return table, checks


def equivalence(no_occ, ours, margin: float = EQUIVALENCE_MARGIN) -> dict:
    """Paired comparison of per-run average errors [R] of the frustum-only optimiser and
    ours (same seeds): the TOST equivalence test on the per-run log ratio no-occ / ours
    with bounds ``±log(1 + margin)`` (:func:`perceptjax.core.stats.tost_paired_log_ratio`),
    plus the paired 95 % interval of the per-run difference no-occ − ours (m²) and how
    many runs ours has the lower error."""
    a, b = np.asarray(no_occ, float), np.asarray(ours, float)
    diff, lo, hi = paired_interval(a, b)
    return {
        "tost": tost_paired_log_ratio(a, b, margin=margin),
        "paired_diff_m2": diff,
        "paired_diff_ci95_m2": [lo, hi],
        "runs_ours_lower": int(np.sum(b < a)),
        "runs": int(a.size),
    }


def static_oracle(
    scene: mr.TrackingScene,
    cost: tr.TrackingCost,
    kappa: float,
    target_xy: np.ndarray,
    steps: int = 5,
    max_iter: int = 30,
    spread: float = 0.5,
    margin: float = 0.0,
) -> dict:
    """The positive control's pre-check: does occlusion reasoning have anything to win?

    For every target position ``target_xy`` [P, 2] (target at rest), the team's static
    configuration (3n positions) is optimised twice for the target's position-covariance
    trace after ``steps`` filter steps from the initial belief (zero controls): once with
    the occlusion-aware sigmoid availability and once with the frustum-only one, each by
    projected Newton from eight starts (the initial formation centred over the target and
    shifted by ±``spread`` m in x and y; the robots on the line from the global camera to
    the target at the formation's altitudes, and offset ±``spread`` m across it; for the
    occlusion-aware model also the frustum-only optimum, as in the MPC's continuation), plus
    both models' collision terms. Both optima are then judged under the true, binary
    visibility (shadows of robots and columns).

    ``margin`` (m) shifts both models' sigmoid this far inside the visible region (the
    planners' ``planner.margin``).

    Returns ``trace_frustum_only`` and ``trace_occlusion_aware`` [P] (m², true
    visibility), ``gap`` [P] (their ratio), ``fraction_gap_ge_2`` and the optimised
    configurations [P, n, 3] of both.
    """
    n = scene.num_robots
    formation = jnp.asarray(mr.initial_robot_positions(n))
    shifts = jnp.asarray([[0, 0], [spread, 0], [-spread, 0], [0, spread], [0, -spread]])
    zeros = jnp.zeros((steps, 3 * n))
    lower_z, upper_z = 0.5, scene.global_camera[2] - 0.2

    def belief_at(pos, txy):
        b = tr.initial_belief(pos.reshape(n, 3), jnp.concatenate([txy, jnp.zeros(2)]))
        return b

    def trace_after(pos, txy, availability_fn):
        _, ps = tr.belief_rollout(belief_at(pos, txy), zeros, scene, kappa, True, availability_fn)
        ts = mr.target_slice(n)
        return jnp.trace(ps[-1][ts, ts])

    def objective(pos, txy, occ):
        x = jnp.concatenate([pos, txy, jnp.zeros(2)])
        coll = cost.beta * tr.collision_cost(x, n, cost.d_max)
        if scene.columns:
            coll = coll + cost.beta * mr.column_collision_cost(x, scene, scene.occluder_radius)

        def avail(xx):
            return mr.availability(xx, scene, kappa, occlusions=occ, margin=margin)

        return cost.alpha * trace_after(pos, txy, avail) + coll

    def true_avail(xx):
        return mr.true_visibility(xx, scene).astype(xx.dtype)

    def solve_point(txy, occ, extra=None):
        lo = jnp.concatenate([txy - 3.0, jnp.full((1,), lower_z)])
        hi = jnp.concatenate([txy + 3.0, jnp.full((1,), upper_z)])
        lo, hi = jnp.tile(lo, n), jnp.tile(hi, n)

        # relay-line starts: the robots on the line from the global camera to the target at
        # the formation's altitudes, and offset ±spread across it
        cam = jnp.asarray(scene.global_camera)
        frac = 1.0 - formation[:, 2:3] / cam[2]  # [n, 1], 0 at the camera, 1 on the ground
        along = cam[None, :2] + frac * (txy - cam[:2])[None]
        d = txy - cam[:2]
        across = jnp.asarray([-1.0, 1.0]) * d[::-1] / jnp.maximum(jnp.linalg.norm(d), 1e-9)
        base = jnp.concatenate([along, formation[:, 2:3]], 1)  # [n, 3]
        offsets = jnp.asarray([0.0, -spread, spread])
        line = jax.vmap(lambda o: base.at[:, :2].add(o * across).reshape(-1))(offsets)
        above = jax.vmap(lambda s: formation.at[:, :2].add(txy + s).reshape(-1))(shifts)
        starts = jnp.concatenate([above, line] + ([] if extra is None else [extra[None]]))

        def from_start(start):
            res = projected_newton(
                lambda p, t: objective(p, t, occ), start, lo, hi, txy, max_iter=max_iter
            )
            return res.x, res.value

        xs, vals = jax.vmap(from_start)(starts)
        best = xs[jnp.argmin(jnp.where(jnp.isfinite(vals), vals, jnp.inf))]
        return best, trace_after(best, txy, true_avail)

    @jax.jit
    def run(txy):
        p_f, tr_f = jax.vmap(lambda t: solve_point(t, False))(txy)
        # occlusion-aware: also from the frustum-only optimum (as the MPC's continuation),
        # so it is never worse than that configuration under its own model
        p_o, tr_o = jax.vmap(lambda t, e: solve_point(t, True, e))(txy, p_f)
        return p_f, tr_f, p_o, tr_o

    p_f, tr_f, p_o, tr_o = (np.asarray(a) for a in run(jnp.asarray(target_xy)))
    gap = tr_f / tr_o
    return {
        "trace_frustum_only": tr_f.tolist(),
        "trace_occlusion_aware": tr_o.tolist(),
        "gap": gap.tolist(),
        "fraction_gap_ge_2": float(np.mean(gap >= 2.0)),
        "median_gap": float(np.median(gap)),
        "config_frustum_only": p_f.reshape(-1, n, 3).tolist(),
        "config_occlusion_aware": p_o.reshape(-1, n, 3).tolist(),
    }


def availability_calibration(
    cfg: TrackingStudyConfig, num_robots: int, method: str = "ours", bins: int = 10
) -> dict:
    """How well the planner's sigmoid availability predicts what the world delivers.

    ``cfg.runs`` episodes of ``method`` on the figure eight (``cfg.steps`` of it) with
    ``num_robots`` quadrotors. After each plan, the planner's model (``planner.kappa``,
    ``planner.margin``, occlusion-aware for ours) is evaluated at the state the plan
    predicts for the next step; the world's binary visibility at that step is recorded
    next to it, per link (block). Returns, over every step and link whose prediction
    lies in each of ``bins`` equal bins of [0, 1]: ``predicted`` (mean), ``delivered``
    (fraction received) and ``count``; per link kind (``global→robot``,
    ``robot→robot``, ``robot→target``) the mean predicted δ̃, the mean δ̃² (the weight
    Eq. 3.5 gives a link in the planner) and the fraction delivered; and the episodes'
    average squared error (m²).
    """
    scene = cfg.scene._replace(num_robots=num_robots)
    steps = dict(zip(cfg.targets, cfg.steps, strict=True)).get("figure_eight", cfg.steps[0])
    s = cfg.planner
    planner = make_planner(s, cfg.cost, method, scene, cfg.horizon, 0)
    plan_scene = scene._replace(s_min=scene.s_min + s.near_plane_margin)

    def predict(x):
        return mr.availability(x, plan_scene, s.kappa, method != "no_occ", s.margin)

    traj = jnp.asarray(mr.target_trajectory("figure_eight", steps, scene.dt))
    r0 = jnp.asarray(mr.initial_robot_positions(num_robots))
    keys = jax.random.split(jax.random.PRNGKey(cfg.seed), cfg.runs)

    def episode(k):
        return tr.simulate(k, planner, scene, traj, r0, predict=predict)

    h = jax.block_until_ready(run_batch(episode, keys, cfg.batch, cfg.devices))
    pred, got = np.asarray(h.predicted)[:, 1:], np.asarray(h.visible)[:, 1:].astype(float)
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(pred, edges) - 1, 0, bins - 1)
    table = [
        {
            "bin": [float(edges[b]), float(edges[b + 1])],
            "predicted": float(pred[idx == b].mean()) if np.any(idx == b) else None,
            "delivered": float(got[idx == b].mean()) if np.any(idx == b) else None,
            "count": int(np.sum(idx == b)),
        }
        for b in range(bins)
    ]
    blocks = mr.measurement_blocks(num_robots)
    kinds = np.where(
        blocks.observer == mr.GLOBAL,
        "global→robot",
        np.where(blocks.observed == num_robots, "robot→target", "robot→robot"),
    )
    per_kind = {}
    for kind in ("global→robot", "robot→robot", "robot→target"):
        sel = kinds == kind
        if not np.any(sel):
            continue
        p, g = pred[..., sel], got[..., sel]
        per_kind[kind] = {
            "mean_predicted": float(p.mean()),
            "mean_predicted_sq": float((p**2).mean()),
            "delivered": float(g.mean()),
            "partly_visible_fraction": float(np.mean((p > 0.1) & (p < 0.9))),
        }
    return {
        "num_robots": num_robots,
        "method": method,
        "bins": table,
        "per_link_kind": per_kind,
        "avg_error_m2": float(np.asarray(h.error_sq).mean()),
    }


def columns_comparison(cfg: TrackingStudyConfig, summary: dict) -> dict:
    """The positive-control comparison (issue gates), per target, of the frustum-only
    optimiser against ours on the same seeds: the geometric mean over runs of the ratio of
    per-run average squared errors no-occ / ours with its 95 % percentile-bootstrap
    interval, the one-sided Wilcoxon signed-rank p (no-occ > ours) Holm-corrected over
    the targets, target-lost steps (no target measurement received) of both, and the
    TOST equivalence (±10 %) for the no-harm case. ``gate`` says, per target, whether
    ratio ≥ 1.5, interval lower bound > 1.2, Holm p < 0.05 and fewer lost steps hold."""
    base = f"n{cfg.num_robots}/h{cfg.horizon}"
    out, pvals = {}, {}
    for t in cfg.targets:
        ours = summary.get(f"{t}/ours/{base}")
        no_occ = summary.get(f"{t}/no_occ/{base}")
        if ours is None or no_occ is None:
            continue
        a, b = no_occ["per_run_avg_error_m2"], ours["per_run_avg_error_m2"]
        boot = geometric_mean_ratio_bootstrap(a, b, seed=cfg.seed)
        pvals[t] = wilcoxon_signed_rank(a, b, alternative="greater")
        out[t] = {
            "ratio_no_occ_over_ours": boot["ratio"],
            "ratio_ci95": boot["ci"],
            "wilcoxon_p": pvals[t],
            "lost_steps_no_occ": no_occ["target_lost_steps"],
            "lost_steps_ours": ours["target_lost_steps"],
            "equivalence": tost_paired_log_ratio(a, b, margin=EQUIVALENCE_MARGIN),
        }
    for t, p in holm(pvals).items():
        o = out[t]
        o["wilcoxon_p_holm"] = p
        o["gate"] = bool(
            o["ratio_no_occ_over_ours"] >= 1.5
            and o["ratio_ci95"][0] > 1.2
            and p < 0.05
            and o["lost_steps_ours"] < o["lost_steps_no_occ"]
        )
    return out


def study_checks(cfg: TrackingStudyConfig, summary: dict) -> tuple[dict, dict]:
    """``(team, checks)``: ours' average error per team size (Fig. 3.6) and the claims of
    Figs. 3.6 and 3.4 — error falls with the team size with diminishing returns (with three
    team sizes), and Welch p between each pair of horizons."""
    fig8, n, h = cfg.figure_eight, cfg.num_robots, cfg.horizon
    team = {k: summary[f"{fig8}/ours/n{k}/h{h}"]["avg_error_m2"] for k in cfg.team_sizes}
    hor = {k: summary[f"{fig8}/ours/n{n}/h{k}"] for k in cfg.horizons}
    checks = {}
    if len(cfg.team_sizes) == 3:
        a, b, c = (team[k] for k in sorted(cfg.team_sizes))
        checks["team_size_monotone"] = bool(a > b >= c)
        checks["team_size_diminishing"] = bool(a - b > b - c)
    checks["horizon_welch_p"] = {
        f"{h1}-{h2}": welch(hor[h1]["per_run_avg_error_m2"], hor[h2]["per_run_avg_error_m2"])
        for i, h1 in enumerate(cfg.horizons)
        for h2 in cfg.horizons[i + 1 :]
    }
    return team, checks


def timing_check(cfg: TrackingStudyConfig, timing: dict) -> dict:
    """Whether ours' MPC step for Table 3.1's team is faster than the dissertation's."""
    mean = timing.get(f"ours_n{cfg.num_robots}", {}).get("mean_s", np.inf)
    return {f"mpc_step_faster_than_{DISSERTATION_STEP_S}s": mean < DISSERTATION_STEP_S}


def choices(cfg: TrackingStudyConfig) -> dict:
    """The modelling choices the results rest on, for ``results.json``."""
    scene, cost, p = cfg.scene, cfg.cost, cfg.planner
    return {
        "fov_deg": [57.0, 43.0],
        "s_min_m": scene.s_min,
        "s_max_m": scene.s_max,
        "occluder_radius_m": scene.occluder_radius,
        "kappa": p.kappa,
        "weights": {"alpha": cost.alpha, "beta": cost.beta, "gamma": cost.gamma},
        "d_max_m": cost.d_max,
        "ground_clearance_m": cost.ground,
        "visibility_margin_m": p.margin,
        "planning_near_plane_margin_m": p.near_plane_margin,
        "altitude_floor_m": p.altitude_floor,
        "continuation_from_frustum_only_solution": p.continuation,
        "noise": "std 0.02 (d/1 m)^2 m; filter at the estimate, simulator at the truth",
        "motion_noise": "velocity noise 0.1 m/s over 0.1 s",
        "target_process_noise": "white acceleration 1 m/s^2",
        "solver": f"projected Newton, exact Hessian, <= {p.max_iter} it, ftol {p.ftol}",
        "lattice": "26 normalised 3x3x3 directions at 1 m/s",
        "level_based": "levels 2.8/1.95/1.1 m, 3-step switches, no shadows",
        "error": "squared planar error (m^2) primary, Euclidean (m) also",
        "initial_belief": "mean = truth; std 0.05 m, 0.05 m, 0.1 m/s",
    }
