"""Self-calibration planning on a short (6 s, 3-piece) problem to keep compiles small."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.observability import observability_measure
from perceptjax.planning import selfcal as sc
from perceptjax.systems import quadrotor_imu_gps as quad
from perceptjax.trajectory import constraint_residual


@pytest.fixture(scope="module")
def problem():
    # Taylor order 2 (the default is 3): the objective still nests Lie derivatives, and
    # XLA compiles its value and gradient in half the time (about 45 s of CPU instead of
    # 100 s); the expansion's order itself is checked in tests/observability/test_lie.py.
    space = sc.selfcal_space(duration=6.0, pieces=3, degree=6, continuity=4)
    return sc.SelfCalProblem(space, quad.error_indices(("p", "p_ip")), grid_dt=0.1, order=2)


@pytest.fixture(scope="module")
def compiled(problem):
    return sc.compile_problem(problem, "observability")


@pytest.fixture(scope="module")
def block_gramian(problem):
    return jax.jit(lambda lam: sc.observability_gramian(problem, lam, indices=problem.states))


@pytest.fixture(scope="module")
def init(problem):
    key = jax.random.PRNGKey(4)
    # 6 bisection steps (scale to within 10 %), not 14: each one compiles the constraints
    scale = sc.calibrate_scale(problem, key, 0.9, iters=6)
    return sc.sample_feasible(problem, key, 0.3 * scale, 1)[0]


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_hover_is_unobservable_and_a_tilting_trajectory_is_not(
    problem, compiled, block_gramian, init
):
    lam0 = jnp.zeros(problem.space.num_params)  # rest at the origin, yaw 0: hover
    w = block_gramian(lam0)
    ev = np.linalg.eigvalsh(np.asarray(w))
    assert ev[0] <= 1e-9 * ev[-1]
    cost, grad = compiled.value_and_grad(jnp.asarray(init))
    assert float(cost) < -1e-6
    assert np.all(np.isfinite(grad))


@pytest.mark.slow  # compiles the full 18 x 18 Gramian (about 60 s); the block path is the one used
def test_block_gramian_equals_slice_of_full(problem, block_gramian, init):
    lam = jnp.asarray(init)
    full = jax.jit(lambda lam: sc.observability_gramian(problem, lam))(lam)
    chex.assert_shape(full, (18, 18))
    idx = np.asarray(problem.states)
    block = block_gramian(lam)
    np.testing.assert_allclose(block, np.asarray(full)[np.ix_(idx, idx)], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(
        sc.observability_objective(problem, lam), -observability_measure(block), rtol=1e-9
    )


def test_gradient_matches_finite_differences(problem, compiled, init, rng):
    lam = jnp.asarray(init)
    _, g = compiled.value_and_grad(lam)
    d = rng.normal(size=lam.size)
    d /= np.linalg.norm(d)
    h = 1e-5
    fp = float(compiled.value_and_grad(lam + h * d)[0])
    fm = float(compiled.value_and_grad(lam - h * d)[0])
    np.testing.assert_allclose((fp - fm) / (2 * h), float(np.dot(g, d)), rtol=1e-4, atol=1e-9)


def test_optimisation_improves_observability_within_limits(problem, compiled, init):
    res = sc.optimize_trajectory(problem, init, maxiter=15, compiled=compiled)
    assert res.cost < res.initial_cost
    assert res.max_violation <= 1e-6
    assert sc.is_feasible(problem, res.lam, rtol=1e-2)
    assert constraint_residual(problem.space, jnp.asarray(res.lam)) < 1e-8


def test_covariance_trace_objective_is_finite_and_differentiable(problem, init):
    v, g = jax.jit(jax.value_and_grad(lambda lam: sc.covariance_trace_objective(problem, lam)))(
        jnp.asarray(init)
    )
    assert np.isfinite(float(v)) and float(v) > 0
    assert np.all(np.isfinite(g))


def test_heuristics_satisfy_boundary_conditions(problem):
    for lam in (sc.figure_eight(problem.space), sc.star(problem.space, radius=2.0)):
        assert constraint_residual(problem.space, jnp.asarray(lam)) < 1e-8


def test_error_state_ekf_is_consistent_along_a_trajectory(problem, init):
    """With the true calibration drawn from the filter's prior, the Monte-Carlo NEES of the
    IMU-GPS error-state EKF stays near the error dimension (18): its covariance matches
    its actual errors. Runs share one compiled, vmapped evaluator."""
    evaluator = sc.make_ekf_evaluator(problem)
    t = problem.grid(problem.imu_dt)
    flat = sc.flat_states(problem.space, jnp.asarray(init), t)
    std = np.asarray(problem.initial_std)
    r = np.random.default_rng(7)
    nees = []
    for i in range(12):
        cal = sc.Calibration(*(tuple(r.normal(0.0, s, 3)) for s in std[3:]))
        xs, us = sc.nominal_states_inputs(flat, cal)
        err, n = evaluator(xs, us, jax.random.split(jax.random.PRNGKey(i), 2))
        chex.assert_shape((err, n), ((2, t.size, 18), (2, t.size)))
        nees.append(np.asarray(n))
    nees = np.concatenate(nees)  # [24, T]
    mean_nees = float(nees[:, t >= 2.0].mean())
    assert 0.6 * 18 < mean_nees < 1.6 * 18, mean_nees


def test_bad_states_and_shapes(problem):
    with pytest.raises(ValueError, match="states"):
        sc.SelfCalProblem(problem.space, (0, 18))
    with pytest.raises(ValueError, match="order"):
        sc.SelfCalProblem(problem.space, (0, 1), order=-1)
    with pytest.raises(ValueError, match="lam0"):
        sc.optimize_trajectory(problem, np.zeros(3))
    with pytest.raises(ValueError, match="objective"):
        sc.compile_problem(problem, "entropy")
