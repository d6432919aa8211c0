"""Observability-aware trajectory optimisation for quadrotor self-calibration (ch. 2).

The decision variables are the null-space weights ``λ`` of a constrained piecewise
polynomial in the flat outputs ``[x, y, z, ψ]`` (spec §2.8). The method minimises

    o(λ) = −σ_min(E_Sᵀ W_o(0,T;Δt) E_S)                                (Eq. 2.4, §2.9)

subject to the physical limits ``c/g ≤ 1.5``, ``‖ω‖ ≤ ω_max``, ``‖ω̇‖ ≤ 5 rad/s²`` and the
safeguard ``c ≥ 0.1 g`` on a 20 Hz grid. The baseline objective is the integrated trace
of the EKF covariance of the self-calibration states, ``J_tr = ∫ tr Σ_sc dt`` (§2.10).

Solver: SciPy's SLSQP (an SQP method, as the dissertation's Matlab ``fmincon``-SQP), fed
exact JAX gradients of the objective and Jacobians of all constraints; both are jitted
once per problem.
"""

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from perceptjax.core.belief import GaussianBelief
from perceptjax.core.checks import (
    Count,
    NonNegInt,
    Positive,
    check_index_set,
    check_positive,
)
from perceptjax.core.rotations import quat_from_rotation_matrix
from perceptjax.estimation.ekf import ImuGpsFilterConfig, imu_gps_error_state_ekf, run_filter
from perceptjax.observability import observability_measure, taylor_observability_gramian
from perceptjax.systems import quadrotor_imu_gps as quad
from perceptjax.trajectory import (
    PolynomialSpace,
    coefficients,
    constrained_space,
    evaluate,
    fit_to_samples,
    flat_state,
    imu_readings,
)


class PhysicalLimits(NamedTuple):
    """Physical limits (spec §3.8)."""

    max_thrust_to_weight: Positive = 1.5
    max_body_rate: Positive = float(np.pi)
    max_angular_acceleration: Positive = 5.0
    min_thrust_to_weight: Positive = 0.1


class Calibration(NamedTuple):
    """True / nominal self-calibration values (spec §4.1)."""

    b_omega: tuple = (0.01, 0.01, 0.01)
    b_a: tuple = (0.05, 0.05, 0.05)
    p_ip: tuple = (0.1, 0.1, 0.1)


@dataclass(frozen=True, eq=False)
class SelfCalProblem:
    """Everything the objectives and constraints close over.

    Attributes:
      space: the polynomial space of the flat outputs.
      states: error-state indices S of the measure (e.g. p and p_ip).
      horizon, order: Taylor look-ahead Δt and order n.
      grid_dt: objective grid spacing (trapezoid rule).
      constraint_rate: constraint grid rate (Hz).
      limits, calibration: see :class:`PhysicalLimits`, :class:`Calibration`.
      imu_dt, gps_every: rates used by the covariance-trace baseline.
    """

    space: PolynomialSpace
    states: tuple
    horizon: float = 0.1
    order: int = 3
    grid_dt: float = 0.05
    constraint_rate: float = 20.0
    limits: PhysicalLimits = PhysicalLimits()
    calibration: Calibration = Calibration()
    imu_dt: float = 0.01
    gps_every: int = 10
    filter_config: ImuGpsFilterConfig = field(default_factory=ImuGpsFilterConfig)
    initial_std: tuple = (0.2, 0.1, 0.05, 0.02, 0.1, 0.2)

    def __post_init__(self):
        check_index_set("states", self.states, quad.ERROR_DIM)
        check_positive("horizon", self.horizon)
        check_positive("grid_dt", self.grid_dt)
        if self.order < 0:
            raise ValueError(f"`order` must be >= 0; got {self.order}.")

    def grid(self, dt: float) -> np.ndarray:
        n = int(round(self.space.duration / dt))
        return self.space.knots[0] + dt * np.arange(n + 1)


def selfcal_space(duration: float = 30.0, pieces: int = 15, degree: int = 6, continuity: int = 4):
    """Self-calibration space: start and end at the origin at rest (zero velocity and
    acceleration), start yaw 0, end yaw free (spec §4.1, §6 item 10)."""
    start = np.zeros((4, 3))
    end = np.zeros((4, 3))
    end[3, 0] = np.nan
    return constrained_space(
        np.linspace(0.0, duration, pieces + 1), degree, 4, continuity, start=start, end=end
    )


@dataclass(frozen=True)
class SpaceConfig:
    """The self-calibration trajectory space of :func:`selfcal_space` (spec §2.8, §6.10):
    ``duration`` T (s), ``pieces`` q, polynomial ``degree`` and ``continuity`` C^k."""

    duration: Positive = 30.0
    pieces: Count = 15
    degree: Count = 6
    continuity: NonNegInt = 4  # C^k, k < degree (checked by the space)

    def space(self) -> PolynomialSpace:
        return selfcal_space(self.duration, self.pieces, self.degree, self.continuity)


@dataclass(frozen=True)
class ProblemConfig:
    """The settings of a :class:`SelfCalProblem` other than its space, states and limits:
    Taylor look-ahead ``horizon`` Δt (s) and ``order`` n, objective grid ``grid_dt`` (s),
    ``constraint_rate`` (Hz) and the IMU period ``trace_imu_dt`` (s) of the trace baseline."""

    horizon: Positive = 0.1
    order: NonNegInt = 3
    grid_dt: Positive = 0.05
    constraint_rate: Positive = 20.0
    trace_imu_dt: Positive = 0.01

    def validate(self) -> None:
        if self.order < 0:
            raise ValueError(f"`order` must be >= 0; got {self.order}")
        if self.horizon <= 0:
            raise ValueError(f"`horizon` must be > 0; got {self.horizon}")

    def problem(self, space: PolynomialSpace, states, limits: PhysicalLimits) -> SelfCalProblem:
        """The problem for the error states named in ``states`` (e.g. ``("p", "p_ip")``)."""
        return SelfCalProblem(
            space,
            quad.error_indices(states),
            self.horizon,
            self.order,
            self.grid_dt,
            self.constraint_rate,
            limits,
            imu_dt=self.trace_imu_dt,
        )


@dataclass(frozen=True)
class SolverConfig:
    """SLSQP settings of :func:`optimize_trajectory`: iteration budget and ``ftol``."""

    maxiter: Count = 80
    tol: Positive = 1e-6

    def validate(self) -> None:
        if int(self.maxiter) < 1:
            raise ValueError(f"`maxiter` must be >= 1; got {self.maxiter}")


def waypoint_space(
    waypoints, times, pieces_per_segment: int = 4, degree: int = 6, continuity: int = 4
):
    """Waypoint-task space: positions fixed at the waypoint times, rest at both ends,
    yaw fixed only at ψ(0) = 0 (its rate and acceleration are zero at both ends)."""
    waypoints = np.asarray(waypoints, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if waypoints.ndim != 2 or waypoints.shape[1] != 3 or waypoints.shape[0] != times.size:
        raise ValueError(
            f"`waypoints` must have shape ({times.size}, 3) to match `times`; got "
            f"{waypoints.shape}."
        )
    knots = np.concatenate(
        [
            np.linspace(times[i], times[i + 1], pieces_per_segment + 1)[:-1]
            for i in range(times.size - 1)
        ]
        + [times[-1:]]
    )
    start = np.zeros((4, 3))
    start[:3, 0] = waypoints[0]
    end = np.zeros((4, 3))
    end[:3, 0] = waypoints[-1]
    end[3, 0] = np.nan
    wps = {
        i * pieces_per_segment: np.concatenate([waypoints[i], [np.nan]])
        for i in range(1, times.size - 1)
    }
    return constrained_space(knots, degree, 4, continuity, start=start, end=end, waypoints=wps)


def flat_states(space: PolynomialSpace, lam: jax.Array, t) -> jax.Array:
    """Vector of :class:`~perceptjax.trajectory.FlatState` at times ``t`` [T]."""
    y = evaluate(space, coefficients(space, lam), t, 4)  # [5, T, 4]
    pos = jnp.moveaxis(y[:, :, :3], 1, 0)  # [T, 5, 3]
    yaw = y[:3, :, 3].T  # [T, 3]
    return jax.vmap(flat_state)(pos, yaw)


def nominal_states_inputs(flat, calibration: Calibration):
    """Quadrotor states [T, 19] and noise-free IMU inputs [T, 6] along a flat trajectory."""
    dtype = flat.position.dtype
    b_w = jnp.asarray(calibration.b_omega, dtype)
    b_a = jnp.asarray(calibration.b_a, dtype)
    p_ip = jnp.asarray(calibration.p_ip, dtype)
    q = jax.vmap(quat_from_rotation_matrix)(flat.rotation)
    t = flat.position.shape[0]
    xs = jnp.concatenate(
        [
            flat.position,
            flat.velocity,
            q,
            jnp.broadcast_to(b_w, (t, 3)),
            jnp.broadcast_to(b_a, (t, 3)),
            jnp.broadcast_to(p_ip, (t, 3)),
        ],
        axis=1,
    )
    us = jax.vmap(lambda s: imu_readings(s, b_a, b_w))(flat)
    return xs, us


def observability_gramian(problem: SelfCalProblem, lam: jax.Array, indices=None) -> jax.Array:
    """Taylor-approximated Gramian of the trajectory ``λ``: [18, 18], or the block of
    ``indices`` only."""
    t = problem.grid(problem.grid_dt)
    xs, us = nominal_states_inputs(flat_states(problem.space, lam, t), problem.calibration)
    return taylor_observability_gramian(
        quad.dynamics,
        quad.gps_measurement,
        xs,
        us,
        problem.grid_dt,
        problem.horizon,
        problem.order,
        retract=quad.retract,
        error_dim=quad.ERROR_DIM,
        indices=indices,
    )


def observability_objective(problem: SelfCalProblem, lam: jax.Array) -> jax.Array:
    """``o(λ) = −σ_min(W_S)`` (minimised); only the S block of the Gramian is formed."""
    w_s = observability_gramian(problem, lam, indices=problem.states)
    return -observability_measure(w_s)


def constraint_values(problem: SelfCalProblem, lam: jax.Array) -> jax.Array:
    """Normalised inequality constraints ``g(λ) ≤ 0`` on the constraint grid, [4, T]:
    ``(c/g)/max − 1``, ``‖ω‖/ω_max − 1``, ``‖ω̇‖/ω̇_max − 1``, ``1 − (c/g)/min``."""
    t = problem.grid(1.0 / problem.constraint_rate)
    fs = flat_states(problem.space, lam, t)
    lim = problem.limits
    tw = fs.thrust / quad.GRAVITY

    def norm(v):  # smooth at 0
        return jnp.sqrt(jnp.sum(v**2, -1) + 1e-12)

    return jnp.stack(
        [
            tw / lim.max_thrust_to_weight - 1.0,
            norm(fs.omega) / lim.max_body_rate - 1.0,
            norm(fs.omega_dot) / lim.max_angular_acceleration - 1.0,
            1.0 - tw / lim.min_thrust_to_weight,
        ]
    )


def _piece_groups(problem: SelfCalProblem) -> np.ndarray:
    """[G, K] indices of the constraint-grid samples of each piece (padded by repetition)."""
    t = problem.grid(1.0 / problem.constraint_rate)
    piece = np.clip(
        np.searchsorted(problem.space.knots, t, side="right") - 1, 0, problem.space.num_pieces - 1
    )
    groups = [np.flatnonzero(piece == i) for i in range(problem.space.num_pieces)]
    k = max(len(g) for g in groups)
    return np.stack([np.resize(g, k) for g in groups])


def aggregated_constraints(problem: SelfCalProblem, lam: jax.Array, sharpness: float = 100.0):
    """Per-piece log-sum-exp aggregates of :func:`constraint_values`, [4·q].

    ``LSE_β(g) = β⁻¹ log Σ exp(β g) ≥ max g``, so ``LSE ≤ 0`` implies every grid sample is
    feasible (conservative by at most ``log(K)/β``, ~3 % of each limit for β = 100).
    This replaces 4·T grid constraints by 4·q smooth ones, which keeps SLSQP's QP small.
    """
    g = constraint_values(problem, lam)[:, _piece_groups(problem)]  # [4, q, K]
    return (jax.nn.logsumexp(sharpness * g, axis=-1) / sharpness).reshape(-1)


def constraint_utilisation(problem: SelfCalProblem, lam, rate: float | None = None) -> dict:
    """Peak utilisation (value / limit) of each physical limit on a grid (default 100 Hz)."""
    rate = 100.0 if rate is None else rate
    fs = flat_states(problem.space, jnp.asarray(lam), problem.grid(1.0 / rate))
    lim = problem.limits
    tw = np.asarray(fs.thrust) / quad.GRAVITY
    return {
        "thrust": float(tw.max() / lim.max_thrust_to_weight),
        "body_rate": float(np.linalg.norm(fs.omega, axis=-1).max() / lim.max_body_rate),
        "angular_acceleration": float(
            np.linalg.norm(fs.omega_dot, axis=-1).max() / lim.max_angular_acceleration
        ),
        "min_thrust": float(lim.min_thrust_to_weight / max(tw.min(), 1e-12)),
    }


def is_feasible(problem: SelfCalProblem, lam, rate: float | None = None, rtol=1e-3) -> bool:
    """True if every physical limit holds on the check grid (relative tolerance)."""
    return max(constraint_utilisation(problem, lam, rate).values()) <= 1.0 + rtol


def initial_covariance(problem: SelfCalProblem, dtype=jnp.float64) -> jax.Array:
    """Diagonal [18, 18] initial error covariance from ``initial_std`` per block."""
    std = np.repeat(np.asarray(problem.initial_std), 3)
    return jnp.diag(jnp.asarray(std**2, dtype))


def covariance_trace_objective(problem: SelfCalProblem, lam: jax.Array) -> jax.Array:
    """``J_tr = ∫ tr Σ_sc dt`` (§2.10): EKF covariance recursion along the noise-free
    nominal trajectory at the IMU rate with GPS updates, over the b_ω, b_a, p_ip blocks."""
    t = problem.grid(problem.imu_dt)
    xs, us = nominal_states_inputs(flat_states(problem.space, lam, t), problem.calibration)
    cfg = problem.filter_config._replace(dt=problem.imu_dt, num_iter=1)
    filt = imu_gps_error_state_ekf(cfg)
    n = t.size
    u_pairs = jnp.stack([us[:-1], us[1:]], axis=1)
    mask = (np.arange(1, n) % problem.gps_every) == 0
    cov0 = initial_covariance(problem, lam.dtype)

    def step(cov, inp):
        x, u, z, m = inp
        belief = filt.update(GaussianBelief(x, cov), u, z, m)
        tr = jnp.trace(belief.cov[9:18, 9:18])
        return belief.cov, tr

    zs = jax.vmap(quad.gps_measurement)(xs[1:])
    _, traces = jax.lax.scan(step, cov0, (xs[:-1], u_pairs, zs, jnp.asarray(mask)))
    traces = jnp.concatenate([jnp.trace(cov0[9:18, 9:18])[None], traces])
    w = jnp.full((n,), problem.imu_dt, lam.dtype).at[0].multiply(0.5).at[-1].multiply(0.5)
    return jnp.sum(w * traces)


class OptimizationResult(NamedTuple):
    """Outcome of :func:`optimize_trajectory`.

    If SLSQP ends infeasible, the best feasible iterate it visited is returned instead.

    Attributes:
      lam: [M] optimised weights.
      cost: final objective.
      initial_cost: objective at ``lam0``.
      iterations: SLSQP iterations.
      evaluations: objective evaluations.
      wall_time: seconds (after compilation).
      success: solver status flag.
      message: solver status message.
      max_violation: max normalised (aggregated) constraint value of the returned
        weights (<= 0 is feasible).
      compile_time: seconds to compile objective and constraint Jacobians.
    """

    lam: np.ndarray
    cost: float
    initial_cost: float
    iterations: int
    evaluations: int
    wall_time: float
    compile_time: float
    success: bool
    message: str
    max_violation: float


class CompiledProblem(NamedTuple):
    """Jitted objective value-and-gradient and constraint values/Jacobian."""

    value_and_grad: object
    constraints: object
    constraints_jac: object


def compile_problem(problem: SelfCalProblem, objective: str = "observability") -> CompiledProblem:
    """Jits the objective (``"observability"`` or ``"covariance_trace"``) and constraints."""
    objectives = {
        "observability": observability_objective,
        "covariance_trace": covariance_trace_objective,
    }
    if objective not in objectives:
        raise ValueError(f"`objective` must be one of {sorted(objectives)}; got {objective!r}.")
    fn = objectives[objective]
    vg = jax.jit(jax.value_and_grad(lambda lam: fn(problem, lam)))
    cons = jax.jit(lambda lam: aggregated_constraints(problem, lam))
    # reverse mode: 4q = 60 constraints against 117 weights (2.7x faster than jacfwd here)
    cjac = jax.jit(jax.jacrev(lambda lam: aggregated_constraints(problem, lam)))
    return CompiledProblem(vg, cons, cjac)


def optimize_trajectory(
    problem: SelfCalProblem,
    lam0,
    objective: str = "observability",
    maxiter: int = 200,
    tol: float = 1e-6,
    compiled: CompiledProblem | None = None,
    margin: float = 0.01,
    feasibility_tol: float = 0.0,
) -> OptimizationResult:
    """Constrained optimisation with SLSQP and exact JAX gradients (spec §2.9, §6 item 13).

    Runs in float64 whatever the inputs (it needs ``jax_enable_x64``): SciPy's SLSQP
    works in float64, and the JAX objective, constraints and gradients it calls are
    evaluated in float64 to match.

    Arguments:
      problem: the :class:`SelfCalProblem`.
      lam0: [M] initial weights.
      objective: ``"observability"`` (ours) or ``"covariance_trace"`` (baseline).
      maxiter, tol: SLSQP limits (``tol`` applies to the objective divided by |o(λ0)|).
      compiled: reuse a :func:`compile_problem` result across restarts.
      margin: the solver's constraints are ``g(λ) ≤ −margin`` (normalised units, i.e. a
        fraction of each limit).
      feasibility_tol: an iterate with ``max g(λ) ≤ feasibility_tol`` counts as feasible;
        if the last iterate is not, the best feasible one visited is returned.
    """
    lam0 = np.asarray(lam0, dtype=np.float64)
    if lam0.shape != (problem.space.num_params,):
        raise ValueError(f"`lam0` must have shape ({problem.space.num_params},); got {lam0.shape}.")
    t0 = time.perf_counter()
    if compiled is None:
        compiled = compile_problem(problem, objective)
    vg, cons, cjac = compiled
    x0 = jnp.asarray(lam0)
    initial_cost = float(vg(x0)[0])
    jax.block_until_ready((cons(x0), cjac(x0)))
    compile_time = time.perf_counter() - t0

    # The objective is divided by |o(λ0)| (the minimiser is unchanged): SLSQP's ftol is
    # absolute and σ_min of the S2 block is ~1e-5 of the S1 block.
    scale = 1.0 / max(abs(initial_cost), 1e-300)
    best = {"cost": np.inf, "lam": None}

    def fun(lam):
        v, g = vg(jnp.asarray(lam))
        v = float(v)
        if not np.isfinite(v):
            raise FloatingPointError("objective is not finite during optimisation")
        # track the best feasible iterate: SLSQP may stop at its iteration limit outside
        # the feasible set, and an infeasible trajectory is of no use to the vehicle
        if v < best["cost"] and float(np.max(cons(jnp.asarray(lam)))) <= feasibility_tol:
            best.update(cost=v, lam=np.array(lam))
        return scale * v, scale * np.asarray(g, dtype=np.float64)

    # the solver sees limits tightened by `margin` so that an iterate slightly outside its
    # feasible set at the iteration limit still satisfies the true limits
    constraints = [
        {
            "type": "ineq",
            "fun": lambda lam: -margin - np.asarray(cons(jnp.asarray(lam)), dtype=np.float64),
            "jac": lambda lam: -np.asarray(cjac(jnp.asarray(lam)), dtype=np.float64),
        }
    ]
    t1 = time.perf_counter()
    res = scipy.optimize.minimize(
        fun,
        lam0,
        jac=True,
        method="SLSQP",
        constraints=constraints,
        options={"maxiter": maxiter, "ftol": tol},
    )
    wall = time.perf_counter() - t1
    lam = np.asarray(res.x)
    final_violation = float(np.max(cons(jnp.asarray(lam))))
    if final_violation > feasibility_tol and best["lam"] is not None:
        lam = best["lam"]
    return OptimizationResult(
        lam=lam,
        cost=float(vg(jnp.asarray(lam))[0]),
        initial_cost=initial_cost,
        iterations=int(res.get("nit", 0)),
        evaluations=int(res.get("nfev", 0)),
        wall_time=wall,
        compile_time=compile_time,
        success=bool(res.success),
        message=str(res.message),
        max_violation=float(np.max(cons(jnp.asarray(lam)))),
    )


# ----------------------------------------------------------------------------- heuristics


def _rest_to_rest_phase(t, t0: float, t1: float) -> np.ndarray:
    """Minimum-jerk phase 10τ³ − 15τ⁴ + 6τ⁵ in [0, 1] (zero rate and curvature at the ends)."""
    tau = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _yaw_law(phase_time):
    return 0.5 * np.pi * np.sin(2 * np.pi * phase_time / 10.0)


def _sample_times(space: PolynomialSpace) -> np.ndarray:
    return np.linspace(space.knots[0], space.knots[-1], 40 * space.num_pieces + 1)


def figure_eight(space: PolynomialSpace, altitude: float = 0.0) -> np.ndarray:
    """Figure-eight with added yaw (spec §4.2), projected onto the space.

    ``x = 20 sin(2πs)``, ``y = 10 sin(4πs)``, ``ψ = (π/2) sin(2π sT/10)`` along a
    rest-to-rest minimum-jerk phase ``s(t)`` so the curve shares the space's boundary
    conditions (start and end at the origin, at rest) instead of being clipped by them.
    """
    t = _sample_times(space)
    s = _rest_to_rest_phase(t, space.knots[0], space.knots[-1])
    tgt = np.stack(
        [
            20 * np.sin(2 * np.pi * s),
            10 * np.sin(4 * np.pi * s),
            np.full_like(t, altitude),
            _yaw_law(s * space.duration),
        ],
        axis=1,
    )
    return fit_to_samples(space, t, tgt)


def star(space: PolynomialSpace, radius: float = 20.0) -> np.ndarray:
    """Horizontal pentagram of circumradius ``radius`` traversed once from a vertex at the
    origin, each edge rest-to-rest with a minimum-jerk profile (a vehicle must stop at the
    sharp vertices), with the same yaw law, projected onto the space (spec §4.2)."""
    center = np.array([-radius, 0.0])
    order = [0, 2, 4, 1, 3, 0]
    ang = 2 * np.pi * np.arange(5) / 5
    pts = (center + radius * np.stack([np.cos(ang), np.sin(ang)], 1))[order]
    t = _sample_times(space)
    edge_t = np.linspace(space.knots[0], space.knots[-1], 6)
    seg = np.clip(np.searchsorted(edge_t, t, side="right") - 1, 0, 4)
    frac = np.array(
        [_rest_to_rest_phase(ti, edge_t[k], edge_t[k + 1]) for ti, k in zip(t, seg, strict=True)]
    )
    xy = pts[seg] * (1 - frac[:, None]) + pts[seg + 1] * frac[:, None]
    s = _rest_to_rest_phase(t, space.knots[0], space.knots[-1])
    tgt = np.concatenate([xy, np.zeros((t.size, 1)), _yaw_law(s * space.duration)[:, None]], axis=1)
    return fit_to_samples(space, t, tgt)


def random_weights(key: jax.Array, space: PolynomialSpace, scale: float, num: int) -> jax.Array:
    """``num`` random null-space weight vectors ``λ ~ N(0, scale²)`` [num, M]."""
    return scale * jax.random.normal(key, (num, space.num_params), dtype=jnp.float64)


def feasibility(problem: SelfCalProblem, lams: jax.Array) -> tuple[np.ndarray, np.ndarray]:
    """Feasibility flags [B] and peak utilisation of the upper limits [B] of a batch of
    weights on the constraint grid."""
    g = jax.jit(jax.vmap(lambda lam: constraint_values(problem, lam)))(lams)  # [B, 4, T]
    peak = np.asarray(jnp.max(g, axis=(1, 2)))
    util = np.asarray(jnp.max(g[:, :3] + 1.0, axis=(1, 2)))
    return peak <= 0.0, util


def calibrate_scale(
    problem: SelfCalProblem,
    key: jax.Array,
    target_fraction: float,
    num: int = 64,
    bounds=(1e-3, 100.0),
    iters: int = 14,
) -> float:
    """Bisection (in log scale) for the weight std whose feasible fraction is
    ``target_fraction`` (spec §4.2: 0.9 for random, 0.1-0.3 for PL-random)."""
    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    base = random_weights(key, problem.space, 1.0, num)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        frac = feasibility(problem, np.exp(mid) * base)[0].mean()
        if frac > target_fraction:
            lo = mid
        else:
            hi = mid
    return float(np.exp(0.5 * (lo + hi)))


def sample_feasible(
    problem: SelfCalProblem,
    key: jax.Array,
    scale: float,
    num: int,
    min_utilisation: float = 0.0,
    batch: int = 64,
    max_batches: int = 200,
) -> np.ndarray:
    """Draws feasible random weights (infeasible ones redrawn); PL-random additionally
    keeps only samples whose peak constraint utilisation is >= ``min_utilisation``."""
    out = []
    for _ in range(max_batches):
        key, sub = jax.random.split(key)
        lams = random_weights(sub, problem.space, scale, batch)
        ok, util = feasibility(problem, lams)
        keep = ok & (util >= min_utilisation)
        out.extend(np.asarray(lams)[keep])
        if len(out) >= num:
            return np.stack(out[:num])
    raise RuntimeError(
        f"found only {len(out)} of {num} feasible samples at scale {scale:.3g}; "
        "lower the scale or the utilisation threshold"
    )


# ----------------------------------------------------------------------------- evaluation


class EkfEvaluation(NamedTuple):
    """Monte-Carlo EKF evaluation of one trajectory.

    Attributes:
      times: [T] IMU-grid times.
      rmse: dict name -> [R, T] RMSE over time per run (p, p_ip, b_a, b_omega).
      final: dict name -> [R] final RMSE; integrated: dict name -> [R] ∫RMSE dt.
      nees: [T] mean normalised estimation error squared over runs.
    """

    times: np.ndarray
    rmse: dict
    final: dict
    integrated: dict
    nees: np.ndarray


def truth_along(problem: SelfCalProblem, lam, imu_dt: float = 0.01):
    """True states [T, 19] and exact IMU readings [T, 6] on the IMU grid."""
    t = problem.grid(imu_dt)
    xs, us = nominal_states_inputs(
        flat_states(problem.space, jnp.asarray(lam), t), problem.calibration
    )
    return t, xs, us


def make_ekf_evaluator(problem: SelfCalProblem, imu_dt: float = 0.01, gps_every: int = 10):
    """Returns a jitted ``(xs_true [T,19], us_true [T,6], keys [R]) -> (errors [R,T,18],
    nees [R,T])`` running the full-rate error-state EKF on R Monte-Carlo runs via vmap."""
    cfg = problem.filter_config._replace(dt=imu_dt)
    filt = imu_gps_error_state_ekf(cfg)
    cov0 = initial_covariance(problem)
    n = problem.filter_config.noise

    def one_run(xs_true, us_true, key):
        data = quad.synthesize_measurements(key, xs_true, us_true, n, gps_every)
        # initial belief: truth for p, v, q; zero self-calibration states
        x0 = xs_true[0].at[10:19].set(0.0)
        b0 = filt.init(x0, cov0)
        u_pairs = jnp.stack([data.imu[:-1], data.imu[1:]], axis=1)
        hist = run_filter(filt, b0, u_pairs, data.gps[1:], data.gps_mask[1:])
        means = jnp.concatenate([x0[None], hist.means])
        covs = jnp.concatenate([cov0[None], hist.covs])
        err = jax.vmap(quad.error_between)(xs_true, means)
        nees = jnp.einsum("ti,tij,tj->t", err, jnp.linalg.inv(covs), err)
        return err, nees

    return jax.jit(jax.vmap(one_run, in_axes=(None, None, 0)))


def evaluate_trajectory(
    problem: SelfCalProblem, lam, key: jax.Array, runs: int, evaluator=None, imu_dt=0.01
) -> EkfEvaluation:
    """Runs ``runs`` Monte-Carlo EKF simulations along the trajectory ``λ`` (spec §4.1)."""
    t, xs, us = truth_along(problem, lam, imu_dt)
    evaluator = evaluator or make_ekf_evaluator(problem, imu_dt)
    err, nees = evaluator(xs, us, jax.random.split(key, runs))
    err = np.asarray(err)
    rmse, final, integ = {}, {}, {}
    for name in ("p", "p_ip", "b_a", "b_omega"):
        idx = list(quad.ERROR_INDICES[name])
        r = np.sqrt(np.mean(err[:, :, idx] ** 2, axis=-1))
        rmse[name] = r
        final[name] = r[:, -1]
        integ[name] = np.trapezoid(r, t, axis=1)
    return EkfEvaluation(t, rmse, final, integ, np.asarray(nees).mean(0))
