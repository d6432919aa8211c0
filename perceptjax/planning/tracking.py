"""Occlusion-aware belief-space MPC for multi-robot target tracking (dissertation ch. 3).

The planner predicts the joint belief under maximum-likelihood observations (§3.5): means
follow ``f(x, u, 0)`` and covariances the EKF of Eq. 3.5 with the binary availability
replaced by the sigmoid of the signed distance to the occlusion-aware field of view
(Eq. 3.7). The cost (Eq. 3.6) is ``α tr(Σ_targ) + β c_coll(x) + γ ‖u‖²`` per step plus a
terminal term. Controls are the only decision variables (single shooting, the states
are a deterministic function of them), bounded by ``|u| <= u_max`` per axis, and solved by
a projected Newton method with exact autodiff gradients and Hessians, warm-started from
the previous solution shifted by one step.

Planners share one interface, ``Planner(init, plan)``:

* ``init() -> state``
* ``plan(state, belief, key) -> (u [3n], state, info)`` where ``info`` is a dict of
  scalars (``iterations``, ``cost``).

Provided: :func:`mpc_planner` (ours; ``occlusions=False`` gives the ablation),
:func:`sampling_planner` (random or lattice), :func:`level_planner` (the level-based
2-D predecessor). :func:`simulate` closes the loop: true motion with noise, truly
visible noisy measurements, the availability EKF with binary δ, then planning.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.belief import GaussianBelief
from perceptjax.core.checks import NonNegative, Real, check_positive, check_shape
from perceptjax.core.linalg import spd_inverse, vmap_safe_psd_solve
from perceptjax.core.optimize import projected_newton
from perceptjax.estimation.ekf import availability_update
from perceptjax.systems import multirobot as mr

INFORMATION_FORMS = ("gain", "expected")


class TrackingCost(NamedTuple):
    """Weights of Eq. 3.6 ([C] values of the spec): ``alpha`` on the trace of the target's
    2×2 position covariance, ``beta`` on the collision term
    ``Σ_{i<j} max(d_max² − ‖x_j − x_i‖², 0)``, ``gamma`` on ``‖u‖²``.

    ``ground`` (m, default 0 = off, as in the dissertation, which has no altitude bounds)
    adds the ground as one more obstacle under the same weight ``beta``:
    ``Σ_i max(ground − z_i, 0)²``.

    ``information`` is how the planner's belief update uses the availability δ̃:
    ``"gain"`` (Eq. 3.5, the spec) scales the rows, ``Δ H`` with ``R``, so a measurement
    contributes ``δ̃² Hᵀ R⁻¹ H``; ``"expected"`` reads δ̃ as the probability that the
    binary measurement arrives and contributes the expected information
    ``δ̃ Hᵀ R⁻¹ H`` (equal for δ̃ ∈ {0, 1}; at δ̃ = 0.5 twice the gain form's)."""

    alpha: NonNegative = 1e3
    beta: NonNegative = 10.0
    gamma: NonNegative = 1e-2
    d_max: NonNegative = 0.5
    ground: Real = 0.0
    information: str = "gain"

    def validate(self) -> TrackingCost:
        """Checks ``information`` (run where a config builds the cost)."""
        if self.information not in INFORMATION_FORMS:
            raise ValueError(
                f"`information` must be one of {INFORMATION_FORMS}; got {self.information!r}"
            )
        return self


class Planner(NamedTuple):
    init: Callable
    plan: Callable


def collision_cost(x: jax.Array, num_robots: int, d_max: float) -> jax.Array:
    """``Σ_{i<j} max(d_max² − ‖x_j − x_i‖², 0)`` over quadrotor pairs."""
    p = mr.robot_positions(x, num_robots)
    if num_robots < 2:
        return jnp.zeros((), x.dtype)
    i, j = np.triu_indices(num_robots, 1)
    d2 = jnp.sum((p[j] - p[i]) ** 2, axis=1)
    return jnp.sum(jnp.maximum(d_max**2 - d2, 0.0))


def ground_cost(x: jax.Array, num_robots: int, clearance: float) -> jax.Array:
    """``Σ_i max(clearance − z_i, 0)²`` over the quadrotors' altitudes."""
    z = mr.robot_positions(x, num_robots)[:, 2]
    return jnp.sum(jnp.maximum(clearance - z, 0.0) ** 2)


def covariance_update(
    cov: jax.Array, h: jax.Array, delta: jax.Array, std: jax.Array, information: str = "gain"
):
    """Zero-innovation availability update of Eq. 3.5 in information form: [d, d] -> [d, d].

    With diagonal noise ``R = diag(std²)`` the availability update (standard update with
    ``Δ H`` and ``R``) is ``Σ⁺ = (Σ⁻⁻¹ + Hᵀ diag(δ²/std²) H)⁻¹``: two d × d Cholesky
    inversions instead of one m × m solve (m = 3B = 39 rows against d = 13 for three
    robots), and positive definite by construction. The inversions are plain XLA
    operations when vmapped (:func:`perceptjax.core.linalg.spd_inverse`), so a vmapped
    batch of planners makes no batched LAPACK call. Equal to
    :func:`perceptjax.estimation.availability_update`'s covariance (tested).

    Arguments:
      cov: [d, d] prior covariance.
      h: [m, d] measurement matrix.
      delta: [m] row availabilities in [0, 1].
      std: [m] row noise standard deviations.
      information: ``"gain"`` weighs row i by ``δ_i²`` (the above), ``"expected"`` by
        ``δ_i`` (see :class:`TrackingCost`).
    """
    weight = (delta / std) ** 2 if information == "gain" else delta / std**2
    info = spd_inverse(cov) + h.T @ (weight[:, None] * h)
    return spd_inverse(info)


def belief_rollout(
    belief: GaussianBelief,
    controls: jax.Array,
    scene: mr.TrackingScene,
    kappa: float = 10.0,
    occlusions: bool = True,
    availability_fn: Callable | None = None,
    margin: float = 0.0,
    information: str = "gain",
):
    """Maximum-likelihood belief rollout over ``controls`` [h, 3n].

    ``information``: ``"gain"`` (Eq. 3.5) or ``"expected"``, see :class:`TrackingCost`.

    Returns ``(means [h + 1, d], covs [h + 1, d, d])`` including the initial belief.
    ``availability_fn(x) -> [B]`` overrides the sigmoid availability (used by the
    level-based baseline)."""
    if information not in INFORMATION_FORMS:
        raise ValueError(f"`information` must be one of {INFORMATION_FORMS}; got {information!r}.")
    n = scene.num_robots
    d = mr.state_dim(n)
    check_shape("controls", controls, (None, 3 * n))
    check_shape("belief.mean", belief.mean, (d,))
    check_shape("belief.cov", belief.cov, (d, d))
    a = jnp.asarray(mr.transition_matrix(scene), belief.cov.dtype)
    h = jnp.asarray(mr.measurement_matrix(scene), belief.cov.dtype)
    q = mr.process_noise(scene, belief.cov.dtype)
    if availability_fn is None:

        def availability_fn(x):
            return mr.availability(x, scene, kappa, occlusions, margin)

    def step(carry, u):
        x, p = carry
        x = mr.motion(x, u, scene)
        p = a @ p @ a.T + q
        delta = jnp.repeat(availability_fn(x), 3)
        std = jnp.repeat(mr.block_noise_std(x, scene), 3)
        p = covariance_update(p, h, delta, std, information)
        return (x, p), (x, p)

    # a Python loop over the (short) horizon, not lax.scan: a Hessian through a scan keeps
    # only the primal function of spd_inverse's custom derivative, and differentiating
    # that function vmapped is a batched LAPACK call (core.linalg.small_spd_solve)
    carry, xs, ps = (belief.mean, belief.cov), [belief.mean], [belief.cov]
    for t in range(controls.shape[0]):
        carry, (x, p) = step(carry, controls[t])
        xs.append(x)
        ps.append(p)
    return jnp.stack(xs), jnp.stack(ps)


def planning_cost(
    controls: jax.Array,
    belief: GaussianBelief,
    scene: mr.TrackingScene,
    cost: TrackingCost = TrackingCost(),
    kappa: float = 10.0,
    occlusions: bool = True,
    availability_fn: Callable | None = None,
    margin: float = 0.0,
) -> jax.Array:
    """Eq. 3.6 under maximum-likelihood observations: scalar cost of ``controls`` [h, 3n].

    With static columns in ``scene`` the collision term also keeps every quadrotor's
    disc (radius ``scene.occluder_radius``) off the columns
    (:func:`perceptjax.systems.multirobot.column_collision_cost`, same weight ``beta``)."""
    n = scene.num_robots
    xs, ps = belief_rollout(
        belief, controls, scene, kappa, occlusions, availability_fn, margin, cost.information
    )
    ts = mr.target_slice(n)
    tr = jnp.trace(ps[:, ts, ts], axis1=1, axis2=2)
    coll = jax.vmap(lambda x: collision_cost(x, n, cost.d_max))(xs)
    if scene.columns:  # the columns as obstacles: a quadrotor's disc keeps off them
        clearance = scene.occluder_radius
        coll = coll + jax.vmap(lambda x: mr.column_collision_cost(x, scene, clearance))(xs)
    if cost.ground > 0:
        coll = coll + jax.vmap(lambda x: ground_cost(x, n, cost.ground))(xs)
    return cost.alpha * jnp.sum(tr) + cost.beta * jnp.sum(coll) + cost.gamma * jnp.sum(controls**2)


def shift_controls(controls: jax.Array) -> jax.Array:
    """Warm start: drop the first control and repeat the last one ([h, m] -> [h, m])."""
    return jnp.concatenate([controls[1:], controls[-1:]])


def _check_common(horizon, u_max, z_min=None):
    if not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"`horizon` must be an integer >= 1; got {horizon!r}.")
    check_positive("u_max", u_max)
    if z_min is not None and not (np.isfinite(z_min) and z_min >= 0):
        raise ValueError(f"`z_min` must be None or a finite altitude >= 0 (m); got {z_min!r}.")


def control_bounds(
    mean: jax.Array, scene: mr.TrackingScene, horizon: int, u_max: float, z_min=None
) -> tuple[jax.Array, jax.Array]:
    """Per-entry bounds ``(lower, upper)`` [h, 3n] on a control sequence.

    ``|u| <= u_max`` per axis and, with ``z_min`` (m), an altitude floor for the planned
    quadrotors: every vertical control is at least ``(z_min − ẑ) / (h Δt)`` with ``ẑ``
    the estimated altitude in ``mean`` [d], which keeps all ``h`` predicted altitudes
    ``≥ z_min`` (and climbs back at up to ``u_max`` from below it). A box, so the
    projected Newton solver and the samplers keep it exactly.
    """
    n = scene.num_robots
    lower = jnp.full((horizon, n, 3), -u_max, mean.dtype)
    upper = jnp.full((horizon, n, 3), u_max, mean.dtype)
    if z_min is not None:
        z = mr.robot_positions(mean, n)[:, 2]
        floor = jnp.clip((z_min - z) / (horizon * scene.dt), -u_max, u_max)
        lower = lower.at[:, :, 2].set(jnp.broadcast_to(floor, (horizon, n)))
    return lower.reshape(horizon, 3 * n), upper.reshape(horizon, 3 * n)


class MPCState(NamedTuple):
    """Warm starts of :func:`mpc_planner`: ``controls`` [h, 3n], the last solution, and
    ``smooth`` [h, 3n], the last solution of the frustum-only problem (continuation)."""

    controls: jax.Array
    smooth: jax.Array


def mpc_planner(
    scene: mr.TrackingScene,
    horizon: int = 2,
    cost: TrackingCost = TrackingCost(),
    kappa: float = 10.0,
    occlusions: bool = True,
    u_max: float = 1.0,
    max_iter: int = 20,
    tol: float = 1e-6,
    ftol: float = 1e-5,
    margin: float = 0.0,
    z_min: float | None = None,
    continuation: bool = False,
) -> Planner:
    """Ours: receding-horizon projected Newton over ``horizon`` × 3n bounded velocities.

    ``occlusions=False`` plans with the frustum-only signed distance (the ablation);
    the simulated world keeps its occlusions either way. ``z_min`` adds an altitude
    floor to the control box (:func:`control_bounds`).

    ``continuation`` (occlusion-aware only): the shadows make the objective much more
    multi-modal than the frustum-only one, so besides the shifted warm start the solver
    also starts from the solution of the frustum-only problem (itself warm-started from
    its previous solution) and keeps whichever ends cheaper under the full objective.
    The result is never worse under the occlusion-aware cost than either start; one
    MPC step costs three solves instead of one. ``info["continuation"]`` is 1 where the
    frustum-only start won.
    """
    _check_common(horizon, u_max, z_min)
    check_positive("kappa", kappa)
    n = scene.num_robots
    m = 3 * n
    continuation = bool(continuation and occlusions)

    def make_objective(occ):
        def objective(flat, belief):
            return planning_cost(
                flat.reshape(horizon, m), belief, scene, cost, kappa, occ, None, margin
            )

        return objective

    objective = make_objective(occlusions)

    def init():
        zeros = jnp.zeros((horizon, m), jnp.float64)
        return MPCState(zeros, zeros)

    def plan(state, belief, key=None):
        del key
        lower, upper = control_bounds(belief.mean, scene, horizon, u_max, z_min)
        lower, upper = lower.reshape(-1), upper.reshape(-1)

        def solve(fun, x0):  # x0: [h · 3n]
            return projected_newton(
                fun,
                x0,
                lower,
                upper,
                belief,
                max_iter=max_iter,
                tol=tol,
                ftol=ftol,
            )

        res = solve(objective, shift_controls(state.controls).reshape(-1))
        smooth, extra = state.smooth, {}
        if continuation:
            res_s = solve(make_objective(False), shift_controls(state.smooth).reshape(-1))
            res_c = solve(objective, res_s.x)
            won = res_c.value < res.value
            res = jax.tree.map(lambda a, b: jnp.where(won, a, b), res_c, res)
            smooth, extra = res_s.x.reshape(horizon, m), {"continuation": won.astype(jnp.int32)}
        us = res.x.reshape(horizon, m)
        info = {"iterations": res.iterations, "cost": res.value, **extra}
        return us[0], MPCState(us, smooth), info

    return Planner(init, plan)


LATTICE_DIRECTIONS = np.array(
    [d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], dtype=np.float64
)
LATTICE_DIRECTIONS /= np.linalg.norm(LATTICE_DIRECTIONS, axis=1, keepdims=True)


def sampling_planner(
    scene: mr.TrackingScene,
    num_samples: int,
    horizon: int = 2,
    kind: str = "random",
    cost: TrackingCost = TrackingCost(),
    kappa: float = 10.0,
    u_max: float = 1.0,
    margin: float = 0.0,
    z_min: float | None = None,
) -> Planner:
    """Sampling baselines with the same occlusion-aware cost (and the same ``margin`` and
    altitude floor ``z_min`` as :func:`mpc_planner`; samples are clipped into the box of
    :func:`control_bounds`).

    ``kind="random"``: ``num_samples`` control sequences with i.i.d. ``U[−u_max, u_max]``
    entries (Charrow et al. 2014). ``kind="lattice"``: per quadrotor and step one of the
    26 normalised 3×3×3 grid directions at speed ``u_max`` (a sphere of maximal effort;
    Likhachev & Ferguson 2009). The cheapest sequence's first control is executed.
    """
    _check_common(horizon, u_max, z_min)
    if kind not in ("random", "lattice"):
        raise ValueError(f"`kind` must be 'random' or 'lattice'; got {kind!r}.")
    if not isinstance(num_samples, int) or num_samples < 1:
        raise ValueError(f"`num_samples` must be an integer >= 1; got {num_samples!r}.")
    n = scene.num_robots
    m = 3 * n
    dirs = jnp.asarray(LATTICE_DIRECTIONS)

    def sample(key):
        if kind == "random":
            return jax.random.uniform(key, (num_samples, horizon, m), minval=-u_max, maxval=u_max)
        idx = jax.random.randint(key, (num_samples, horizon, n), 0, dirs.shape[0])
        return (u_max * dirs[idx]).reshape(num_samples, horizon, m)

    def init():
        return jnp.zeros((), jnp.int32)

    def plan(state, belief, key):
        cands = sample(key)
        if z_min is not None:
            lower, upper = control_bounds(belief.mean, scene, horizon, u_max, z_min)
            cands = jnp.clip(cands, lower[None], upper[None])
        costs = jax.vmap(
            lambda c: planning_cost(c, belief, scene, cost, kappa, True, None, margin)
        )(cands)
        costs = jnp.where(jnp.isfinite(costs), costs, jnp.inf)
        best = jnp.argmin(costs)
        info = {"iterations": jnp.asarray(num_samples, jnp.int32), "cost": costs[best]}
        return cands[best, 0], state, info

    return Planner(init, plan)


class LevelState(NamedTuple):
    """Level-based planner state: ``levels`` [n] int (0 = top), planar warm start
    [h, 2n], the robot being switched (``-1`` none), steps left and its vertical speed."""

    levels: jax.Array
    planar: jax.Array
    switching: jax.Array
    steps_left: jax.Array
    vz: jax.Array


def level_rule(levels: jax.Array, num_robots: int) -> jax.Array:
    """[B] bool: which blocks the level topology allows. The global camera senses level 0
    only, level ℓ senses level ℓ + 1 only, the target is sensed by the lowest occupied
    level; the global camera never senses the target."""
    blocks = mr.measurement_blocks(num_robots)
    n = num_robots
    obs = jnp.asarray(np.maximum(blocks.observer, 0))
    tgt = jnp.asarray(np.minimum(blocks.observed, n - 1))
    is_global = jnp.asarray(blocks.observer == mr.GLOBAL)
    is_target = jnp.asarray(blocks.observed == n)
    lo, lt = levels[obs], levels[tgt]
    lowest = jnp.max(levels)
    global_ok = ~is_target & (lt == 0)
    target_ok = lo == lowest
    relative_ok = lt == lo + 1
    return jnp.where(
        is_global, global_ok, jnp.where(is_target, target_ok & ~is_global, relative_ok)
    )


def level_planner(
    scene: mr.TrackingScene,
    horizon: int = 2,
    altitudes: tuple = (2.8, 1.95, 1.1),
    cost: TrackingCost = TrackingCost(),
    kappa: float = 10.0,
    u_max: float = 1.0,
    switch_steps: int = 3,
    max_iter: int = 20,
    initial_levels: tuple | None = None,
    margin: float = 0.0,
) -> Planner:
    """Level-based 2-D optimisation (Hausman et al. 2014/2015; spec §7 item 18).

    Quadrotors sit on discrete altitude levels; availability is the level rule times the
    frustum sigmoid (no shadows). Planar controls [2n], held constant over the horizon,
    are optimised for the current topology and each neighbouring one (one quadrotor one
    level up or down), with the planned altitudes set to the topology's levels; the
    cheapest is taken. A switch moves the quadrotor vertically at constant speed over
    ``switch_steps`` steps (possibly faster than ``u_max``, as in the dissertation); no new
    switch starts while one is in progress. Outside switches a proportional altitude hold
    keeps each quadrotor on its level.
    """
    _check_common(horizon, u_max)
    n = scene.num_robots
    alts = jnp.asarray(altitudes, jnp.float64)
    num_levels = len(altitudes)
    if initial_levels is None:
        z0 = mr.initial_robot_positions(n)[:, 2]
        initial_levels = tuple(int(np.argmin(np.abs(np.asarray(altitudes) - z))) for z in z0)
    if len(initial_levels) != n:
        raise ValueError(
            f"`initial_levels` must have one level per robot ({n}); got {initial_levels!r}."
        )
    # candidate topologies: current, then robot r moved by s in {-1, +1}
    moves = [(-1, 0)] + [(r, s) for r in range(n) for s in (-1, 1)]
    move_robot = jnp.asarray([mv[0] for mv in moves])
    move_step = jnp.asarray([mv[1] for mv in moves])

    def candidate_levels(levels, k):
        r, s = move_robot[k], move_step[k]
        onehot = (jnp.arange(n) == r).astype(levels.dtype)
        return levels + s * onehot

    def objective(flat, belief, levels):
        planar = flat.reshape(n, 2)
        u = jnp.concatenate([planar, jnp.zeros((n, 1), planar.dtype)], axis=1).reshape(-1)
        controls = jnp.broadcast_to(u, (horizon, 3 * n))
        mean = belief.mean.at[: 3 * n].set(
            jnp.concatenate(
                [mr.robot_positions(belief.mean, n)[:, :2], alts[levels][:, None]], axis=1
            ).reshape(-1)
        )
        mask = level_rule(levels, n).astype(mean.dtype)

        def avail(x):
            return mask * mr.availability(x, scene, kappa, occlusions=False, margin=margin)

        return planning_cost(
            controls, GaussianBelief(mean, belief.cov), scene, cost, kappa, False, avail
        )

    def init():
        return LevelState(
            jnp.asarray(initial_levels, jnp.int32),
            jnp.zeros((2 * n,), jnp.float64),
            jnp.asarray(-1, jnp.int32),
            jnp.asarray(0, jnp.int32),
            jnp.zeros((), jnp.float64),
        )

    def plan(state, belief, key=None):
        del key
        lev_k = jax.vmap(lambda k: candidate_levels(state.levels, k))(jnp.arange(len(moves)))
        valid = jnp.all((lev_k >= 0) & (lev_k < num_levels), axis=1)
        valid = valid & ((jnp.arange(len(moves)) == 0) | (state.steps_left == 0))

        def solve(levels):
            return projected_newton(
                objective, state.planar, -u_max, u_max, belief, levels, max_iter=max_iter
            )

        res = jax.vmap(solve)(jnp.clip(lev_k, 0, num_levels - 1))
        costs = jnp.where(valid & jnp.isfinite(res.value), res.value, jnp.inf)
        best = jnp.argmin(costs)
        new_levels = lev_k[best]
        planar = res.x[best]
        starts = best > 0
        robot = jnp.where(starts, move_robot[best], state.switching)
        z_hat = mr.robot_positions(belief.mean, n)[:, 2]
        vz_new = (alts[new_levels[jnp.maximum(robot, 0)]] - z_hat[jnp.maximum(robot, 0)]) / (
            switch_steps * scene.dt
        )
        vz_switch = jnp.where(starts, vz_new, state.vz)
        steps_left = jnp.where(starts, switch_steps, state.steps_left)
        hold = jnp.clip((alts[new_levels] - z_hat) / (switch_steps * scene.dt), -u_max, u_max)
        switching_now = steps_left > 0
        vz = jnp.where(switching_now & (jnp.arange(n) == robot), vz_switch, hold)
        u = jnp.concatenate([planar.reshape(n, 2), vz[:, None]], axis=1).reshape(-1)
        steps_left = jnp.maximum(steps_left - 1, 0)
        new_state = LevelState(
            new_levels,
            planar,
            jnp.where(steps_left > 0, robot, -1),
            steps_left,
            vz_switch,
        )
        info = {"iterations": jnp.sum(jnp.where(valid, res.iterations, 0)), "cost": costs[best]}
        return u, new_state, info

    return Planner(init, plan)


class EpisodeHistory(NamedTuple):
    """Per-step records of one closed-loop episode (T steps).

    error_sq: [T] ``‖p̂_xy − p_xy‖²`` (m²); trace: [T] trace of the target's position
    covariance (m²); target_seen: [T] number of target measurements received;
    target_occluded: [T] bool, a target block inside its observer's frustum was hidden
    by an occluder; min_altitude: [T] lowest true quadrotor altitude; iterations: [T]
    planner iterations (samples for the sampling baselines); robots: [T, n, 3] true
    quadrotor positions; target: [T, 2] true target position; estimate: [T, 2] estimated
    target position; visible: [T, B] which blocks were received; predicted: [T, B] the
    availability the ``predict`` argument of :func:`simulate` expected for that step at
    the previous step (zeros without it).
    """

    error_sq: jax.Array
    trace: jax.Array
    target_seen: jax.Array
    target_occluded: jax.Array
    min_altitude: jax.Array
    iterations: jax.Array
    robots: jax.Array
    target: jax.Array
    estimate: jax.Array
    visible: jax.Array
    predicted: jax.Array


def initial_belief(
    robots: jax.Array,
    target: jax.Array,
    robot_std: float = 0.05,
    target_pos_std: float = 0.05,
    target_vel_std: float = 0.1,
) -> GaussianBelief:
    """Joint belief with mean = truth (spec §5.1): robots [n, 3], target [4]."""
    n = robots.shape[0]
    mean = jnp.concatenate([robots.reshape(-1), target])
    std = jnp.concatenate(
        [
            jnp.full((3 * n,), robot_std),
            jnp.full((2,), target_pos_std),
            jnp.full((2,), target_vel_std),
        ]
    )
    return GaussianBelief(mean, jnp.diag(std**2))


def simulate(
    key: jax.Array,
    planner: Planner,
    scene: mr.TrackingScene,
    target_states: jax.Array,
    robots0: jax.Array,
    belief0: GaussianBelief | None = None,
    report: Callable[[jax.Array], None] | None = None,
    report_every: int = 25,
    predict: Callable | None = None,
) -> EpisodeHistory:
    """Closed-loop episode of ``T = len(target_states) − 1`` steps (§3.8, one MPC step):
    move the true quadrotors with the applied control plus velocity noise, deliver the
    truly visible measurements with noise drawn from ``R(d_true)``, run the EKF with
    binary δ (noise evaluated at the predicted estimate), plan the next control.

    Arguments:
      key: PRNG key; target_states: [T + 1, 4] scripted target; robots0: [n, 3].
      report: optional ``steps_done -> None`` host callback, called (through
        ``jax.debug.callback``, also under jit) after every ``report_every`` steps and at
        the end; for progress lines, it does not change the results.
      predict: optional ``x [d] -> [B]``, the planner's availability model; after each
        plan it is evaluated at the state the plan predicts for the next step
        (``f(mean, u)``) and recorded with that step (``predicted``), next to what the
        world then delivers (``visible``): the planner's calibration.
    """
    n = scene.num_robots
    check_shape("robots0", robots0, (n, 3))
    check_shape("target_states", target_states, (None, 4))
    target_states = jnp.asarray(target_states, jnp.float64)
    robots0 = jnp.asarray(robots0, jnp.float64)
    if belief0 is None:
        belief0 = initial_belief(robots0, target_states[0])
    a = jnp.asarray(mr.transition_matrix(scene))
    q = mr.process_noise(scene)
    blocks = mr.measurement_blocks(n)
    tb = blocks.target_blocks

    def h(x):
        return mr.measure(x, scene)

    def r(x):
        return mr.measurement_noise(x, scene)

    key, k0 = jax.random.split(key)
    u0, pstate0, _ = planner.plan(planner.init(), belief0, k0)
    num_blocks = blocks.num_blocks

    def expect(mean, u):
        if predict is None:
            return jnp.zeros((num_blocks,), mean.dtype)
        return predict(mr.motion(mean, u, scene))

    num_steps = target_states.shape[0] - 1
    every = max(int(report_every), 1)

    def step(carry, inp):
        robots, belief, pstate, u, key, expected = carry
        t, target = inp
        if report is not None:
            done = t + 1
            jax.lax.cond(
                (done % every == 0) | (done == num_steps),
                lambda d: jax.debug.callback(report, d),
                lambda d: None,
                done,
            )
        key, k_move, k_meas, k_plan = jax.random.split(key, 4)
        w = scene.velocity_std * jax.random.normal(k_move, (n, 3))
        robots = robots + scene.dt * (u.reshape(n, 3) + w)
        x_true = jnp.concatenate([robots.reshape(-1), target])
        sd_occ = mr.visibility_signed_distance(x_true, scene, occlusions=True)
        sd_fov = mr.visibility_signed_distance(x_true, scene, occlusions=False)
        visible = sd_occ < 0
        std = jnp.repeat(mr.block_noise_std(x_true, scene), 3)
        z = h(x_true) + std * jax.random.normal(k_meas, std.shape)
        prior = GaussianBelief(mr.motion(belief.mean, u, scene), a @ belief.cov @ a.T + q)
        post = availability_update(
            prior, h, r, z, jnp.repeat(visible, 3).astype(jnp.float64), solve=vmap_safe_psd_solve
        )
        u_next, pstate, info = planner.plan(pstate, post, k_plan)
        ts = mr.target_slice(n)
        rec = (
            jnp.sum((post.mean[ts] - target[:2]) ** 2),
            jnp.trace(post.cov[ts, ts]),
            jnp.sum(visible[tb]),
            jnp.any((sd_fov[tb] < 0) & ~visible[tb]),
            jnp.min(robots[:, 2]),
            info["iterations"],
            robots,
            target[:2],
            post.mean[ts],
            visible,
            expected,
        )
        return (robots, post, pstate, u_next, key, expect(post.mean, u_next)), rec

    steps = jnp.arange(num_steps)
    carry0 = (robots0, belief0, pstate0, u0, key, expect(belief0.mean, u0))
    _, recs = jax.lax.scan(step, carry0, (steps, target_states[1:]))
    return EpisodeHistory(*recs)
