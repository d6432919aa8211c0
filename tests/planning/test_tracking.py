"""Belief-space tracking MPC: availability update, ML rollout, solver, planners, closed loop."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize

from perceptjax.core.belief import GaussianBelief
from perceptjax.core.optimize import projected_newton
from perceptjax.estimation import availability_update
from perceptjax.planning import tracking as tr
from perceptjax.systems import multirobot as mr

SCENE = mr.TrackingScene()
SCENE1 = mr.TrackingScene(num_robots=1)


@pytest.fixture(scope="module")
def planners():
    """``(planner, jax.jit(planner.plan))`` per planner configuration, built and jitted
    once per module: each planner call makes new closures, which ``jax.jit`` would
    compile again (5-15 s each)."""
    cache = {}

    def get(factory, *args, **kwargs):
        key = (factory.__name__, args, tuple(sorted(kwargs.items())))
        if key not in cache:
            planner = factory(*args, **kwargs)
            cache[key] = planner, jax.jit(planner.plan)
        return cache[key]

    return get


def _belief(scene=SCENE, target=(0.1, 0.0, 0.2, 0.0)):
    r0 = jnp.asarray(mr.initial_robot_positions(scene.num_robots))
    return tr.initial_belief(r0, jnp.asarray(target))


def test_information_form_equals_availability_update(rng):
    b = _belief()
    h = jnp.asarray(mr.measurement_matrix(SCENE))
    for _ in range(5):
        delta = jnp.asarray(rng.uniform(0, 1, 39))
        std = jnp.asarray(rng.uniform(0.01, 0.2, 39))
        ref = availability_update(
            b, lambda x: mr.measure(x, SCENE), jnp.diag(std**2), mr.measure(b.mean, SCENE), delta
        )
        np.testing.assert_allclose(tr.covariance_update(b.cov, h, delta, std), ref.cov, atol=1e-14)
        np.testing.assert_allclose(ref.mean, b.mean, atol=1e-15)  # zero innovation


def test_sharp_sigmoid_matches_binary_update():
    """κ = 1e4: the sigmoid belief update equals the binary one where |sd| > 0.01 m."""
    b = _belief()
    x = b.mean
    sd = np.asarray(mr.visibility_signed_distance(x, SCENE))
    assert np.all(np.abs(sd) > 0.01)
    h = jnp.asarray(mr.measurement_matrix(SCENE))
    std = jnp.repeat(mr.block_noise_std(x, SCENE), 3)
    soft = tr.covariance_update(b.cov, h, jnp.repeat(mr.availability(x, SCENE, 1e4), 3), std)
    hard = tr.covariance_update(b.cov, h, jnp.repeat(jnp.asarray(sd < 0, jnp.float64), 3), std)
    assert float(jnp.max(jnp.abs(soft - hard))) < 1e-6


def test_rollout_means_follow_dynamics_and_cost_is_deterministic(rng):
    b = _belief()
    us = jnp.asarray(rng.uniform(-1, 1, (4, 9)))
    xs, ps = tr.belief_rollout(b, us, SCENE)
    chex.assert_shape(xs, (5, 13))
    chex.assert_shape(ps, (5, 13, 13))
    x = b.mean
    for t in range(4):
        x = mr.motion(x, us[t], SCENE)
        np.testing.assert_allclose(xs[t + 1], x, atol=1e-15)
        assert np.min(np.linalg.eigvalsh(np.asarray(ps[t + 1]))) > 0
    c = jax.jit(lambda u: tr.planning_cost(u, b, SCENE))
    assert float(c(us)) == float(c(us))


def test_cost_gradient_finite_and_informative(rng):
    """Finite everywhere on random configurations; non-zero when the target is near the
    boundary of the lowest robot's view."""
    f = jax.jit(jax.grad(lambda u, b: tr.planning_cost(u, b, SCENE)))
    for _ in range(20):
        r = mr.initial_robot_positions(3) + rng.normal(0, 0.4, (3, 3))
        b = tr.initial_belief(jnp.asarray(r), jnp.asarray([*rng.uniform(-1, 1, 2), 0.0, 0.0]))
        g = f(jnp.asarray(rng.uniform(-1, 1, (2, 9))), b)
        assert np.all(np.isfinite(g))
    # robot 2 at 1.1 m: target at its lateral boundary (tan 28.5° · 1.1 ≈ 0.597 m)
    r = mr.initial_robot_positions(3)
    b = tr.initial_belief(jnp.asarray(r), jnp.asarray([r[2, 0] + 0.55, r[2, 1], 0.0, 0.0]))
    g = np.asarray(f(jnp.zeros((2, 9)), b))
    assert np.linalg.norm(g.reshape(2, 3, 3)[:, 2, :2]) > 1e-3


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_ground_term_is_a_one_sided_quadratic():
    r = mr.initial_robot_positions(3).copy()
    x = jnp.concatenate([jnp.asarray(r.reshape(-1)), jnp.zeros(4)])
    assert float(tr.ground_cost(x, 3, 0.5)) == 0.0  # all above 0.5 m
    r[2, 2] = 0.2
    x = jnp.concatenate([jnp.asarray(r.reshape(-1)), jnp.zeros(4)])
    assert float(tr.ground_cost(x, 3, 0.5)) == pytest.approx(0.09)
    # in the planning cost it pushes the low robot up: d cost / d u_z < 0 for that robot
    b = tr.initial_belief(jnp.asarray(r), jnp.asarray([5.0, 5.0, 0.0, 0.0]))  # target unseen
    g_off, g_on = (
        np.asarray(
            jax.grad(lambda u, c=c: tr.planning_cost(u, b, SCENE, c, 20.0))(jnp.zeros((2, 9)))
        )
        for c in (tr.TrackingCost(), tr.TrackingCost(ground=0.5))
    )
    assert g_on[0, 8] < g_off[0, 8] - 1e-3
    np.testing.assert_allclose(
        np.delete(g_on, [2 * 3 + 2], 1), np.delete(g_off, [8], 1), atol=1e-12
    )


def test_projected_newton_matches_scipy_on_box_qp(rng):
    a = rng.normal(size=(6, 6))
    q = a @ a.T + 0.1 * np.eye(6)
    c = rng.normal(size=6) * 3

    def f(x):
        return 0.5 * x @ jnp.asarray(q) @ x + jnp.asarray(c) @ x

    res = jax.jit(lambda x0: projected_newton(f, x0, -1.0, 1.0, max_iter=50, tol=1e-10))(
        jnp.zeros(6)
    )
    ref = minimize(
        lambda x: 0.5 * x @ q @ x + c @ x,
        np.zeros(6),
        jac=lambda x: q @ x + c,
        bounds=[(-1, 1)] * 6,
        method="L-BFGS-B",
        options={"gtol": 1e-12, "ftol": 1e-15},
    )
    np.testing.assert_allclose(res.x, ref.x, atol=1e-6)
    assert np.any(np.abs(np.asarray(res.x)) == 1.0)  # some bound is active


def test_projected_newton_nonconvex_descends_within_bounds():
    def f(x):  # Rosenbrock-like with a negative-curvature start
        return jnp.sum(jnp.cos(3 * x)) + 0.1 * jnp.sum(x**2)

    x0 = jnp.zeros(4)  # a local maximum: the modified Hessian must still descend
    res = projected_newton(f, x0 + 1e-3, -0.8, 0.8, max_iter=30)
    assert float(res.value) < float(f(x0)) - 1.0
    assert np.all(np.abs(np.asarray(res.x)) <= 0.8)


def test_mpc_planner_improves_on_warm_start_and_respects_bounds():
    b = _belief()
    planner = tr.mpc_planner(SCENE, horizon=2)
    u, state, info = jax.jit(planner.plan)(planner.init(), b, None)
    chex.assert_shape(u, (9,))
    chex.assert_shape(state.controls, (2, 9))
    assert np.all(np.abs(np.asarray(state.controls)) <= 1.0)
    c0 = tr.planning_cost(jnp.zeros((2, 9)), b, SCENE)
    assert float(info["cost"]) < float(c0)
    np.testing.assert_allclose(info["cost"], tr.planning_cost(state.controls, b, SCENE), rtol=1e-12)


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_continuation_never_worse_than_either_start():
    """With ``continuation`` the plan is no costlier (full objective) than the plain warm
    start's or the frustum-only solution refined, and equals the cheaper of the two.

    Horizon 1 and the three planners in one jit: the plain and frustum-only solves are
    the continuation's own first two, so XLA compiles them about once (a third of the
    time of three separate horizon-2 jits)."""
    b = _belief(target=(0.3, -0.2, 0.2, 0.0))
    plain = tr.mpc_planner(SCENE, horizon=1, kappa=20.0)
    cont = tr.mpc_planner(SCENE, horizon=1, kappa=20.0, continuation=True)
    noocc = tr.mpc_planner(SCENE, horizon=1, kappa=20.0, occlusions=False)
    plans = jax.jit(lambda b: [p.plan(p.init(), b, None)[1:] for p in (plain, cont, noocc)])
    (s_p, i_p), (s_c, i_c), (s_n, _) = plans(b)
    np.testing.assert_allclose(s_c.smooth, s_n.controls, atol=1e-12)
    assert float(i_c["cost"]) <= float(i_p["cost"]) + 1e-9
    assert float(i_c["cost"]) <= float(tr.planning_cost(s_n.controls, b, SCENE, kappa=20.0)) + 1e-9
    np.testing.assert_allclose(
        i_c["cost"], tr.planning_cost(s_c.controls, b, SCENE, kappa=20.0), rtol=1e-12
    )
    assert int(i_c["continuation"]) in (0, 1)


@pytest.mark.parametrize("kind", ["random", "lattice"])
def test_sampling_planner_picks_cheapest(kind, planners):
    b = _belief()
    planner, plan = planners(tr.sampling_planner, SCENE, 64, horizon=2, kind=kind, margin=0.0)
    key = jax.random.PRNGKey(3)
    u, _, info = plan(planner.init(), b, key)
    chex.assert_shape(u, (9,))
    if kind == "lattice":
        np.testing.assert_allclose(np.linalg.norm(np.asarray(u).reshape(3, 3), axis=1), 1.0)
    else:
        assert np.all(np.abs(np.asarray(u)) <= 1.0)
    assert float(info["cost"]) <= float(tr.planning_cost(jnp.zeros((2, 9)), b, SCENE)) + 5.0


def test_expected_information_form():
    """``information="expected"`` weighs each measurement by δ̃ instead of δ̃²: equal to the
    gain form (Eq. 3.5) for binary δ, more informative in between, and equal to the gain
    form evaluated at √δ̃."""
    b = _belief()
    u = jnp.zeros((2, 9))
    binary = jnp.asarray(np.tile([1.0, 0.0, 1.0], 5)[:13])
    half = jnp.full((13,), 0.5)

    def roll(avail, information):
        return tr.belief_rollout(
            b, u, SCENE, availability_fn=lambda x: avail, information=information
        )[1]

    np.testing.assert_allclose(roll(binary, "expected"), roll(binary, "gain"), atol=1e-15)
    p_exp, p_gain = roll(half, "expected"), roll(half, "gain")
    gap = np.linalg.eigvalsh(np.asarray(p_gain[-1] - p_exp[-1]))
    assert gap.min() > -1e-15 and gap.max() > 1e-6
    np.testing.assert_allclose(p_exp, roll(jnp.sqrt(half), "gain"), atol=1e-15)
    with pytest.raises(ValueError, match="`information`"):
        roll(half, "mean")


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_altitude_floor_box(rng):
    """Every control sequence in the box keeps all predicted altitudes above ``z_min``; a
    quadrotor below the floor is made to climb."""
    b = _belief()
    # robot 1 at 0.55 m (the floor binds: at most 5 cm of descent in 3 steps), robot 2 at
    # 0.2 m, below a 0.5 m floor
    mean = b.mean.at[5].set(0.55).at[8].set(0.2)
    lower, upper = tr.control_bounds(mean, SCENE, 3, 1.0, z_min=0.5)
    chex.assert_shape((lower, upper), ((3, 9), (3, 9)))
    assert np.all(np.asarray(lower) <= np.asarray(upper))
    np.testing.assert_allclose(np.asarray(lower)[:, 8], 1.0)  # climbs at u_max
    for _ in range(20):
        u = jnp.asarray(rng.uniform(np.asarray(lower), np.asarray(upper)))
        xs, _ = tr.belief_rollout(GaussianBelief(mean, b.cov), u, SCENE)
        z = np.asarray(xs[1:, :9]).reshape(3, 3, 3)[:, :2, 2]  # robots 0 and 1
        assert np.all(z >= 0.5 - 1e-12)
    lo0, up0 = tr.control_bounds(mean, SCENE, 3, 1.0)
    np.testing.assert_array_equal(np.asarray(lo0), -1.0)
    np.testing.assert_array_equal(np.asarray(up0), 1.0)
    planner = tr.mpc_planner(SCENE, horizon=1, z_min=0.5, max_iter=3)  # half the compile of 2
    u, _, _ = jax.jit(planner.plan)(planner.init(), GaussianBelief(mean, b.cov), None)
    assert float(u[8]) >= 1.0 - 1e-12
    with pytest.raises(ValueError, match="`z_min`"):
        tr.mpc_planner(SCENE, z_min=-1.0)


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_baselines_plan_with_the_margin(planners):
    """``margin`` reaches the sampling and level planners' cost: the same candidates
    (same key) cost strictly more when the visible region shrinks by 5 cm. (The
    margin-0 planners are the ones the other tests use; the level planner looks one step
    ahead, half the compile of two.)"""
    b = _belief(target=(0.4, 0.3, 0.2, 0.0))
    key = jax.random.PRNGKey(3)
    costs = []
    for margin in (0.0, 0.05):
        planner, plan = planners(
            tr.sampling_planner, SCENE, 64, horizon=2, kind="random", margin=margin
        )
        costs.append(float(plan(planner.init(), b, key)[2]["cost"]))
    assert costs[1] > costs[0]
    level = []
    for margin in (0.0, 0.05):
        planner, plan = planners(tr.level_planner, SCENE, horizon=1, margin=margin)
        level.append(float(plan(planner.init(), b, None)[2]["cost"]))
    assert level[1] > level[0]


def test_level_rule_chain_topology():
    # levels 0, 1, 2: global -> robot 0 -> robot 1 -> robot 2 -> target
    allowed = np.asarray(tr.level_rule(jnp.asarray([0, 1, 2]), 3))
    b = mr.measurement_blocks(3)
    pairs = {(int(o), int(j)) for o, j, a in zip(b.observer, b.observed, allowed, strict=True) if a}
    assert pairs == {(-1, 0), (0, 1), (1, 2), (2, 3)}
    # two robots on the top level: both seen by the global camera, both see robot 2
    allowed = np.asarray(tr.level_rule(jnp.asarray([0, 0, 1]), 3))
    pairs = {(int(o), int(j)) for o, j, a in zip(b.observer, b.observed, allowed, strict=True) if a}
    assert pairs == {(-1, 0), (-1, 1), (0, 2), (1, 2), (2, 3)}


@pytest.fixture(scope="module")
def short_episode():
    traj = jnp.asarray(mr.target_trajectory("figure_eight", 8))
    r0 = jnp.asarray(mr.initial_robot_positions(1))
    planner = tr.mpc_planner(SCENE1, horizon=1, max_iter=5)
    sim = jax.jit(jax.vmap(lambda k: tr.simulate(k, planner, SCENE1, traj, r0)))
    return sim(jax.random.split(jax.random.PRNGKey(0), 2))


def test_simulate_shapes_and_finite(short_episode):
    h = short_episode
    chex.assert_shape(h.error_sq, (2, 8))
    chex.assert_shape(h.robots, (2, 8, 1, 3))
    chex.assert_shape(h.visible, (2, 8, 3))
    assert np.all(np.isfinite(np.asarray(h.error_sq)))
    assert np.all(np.asarray(h.trace) > 0)
    # the robot starts 1.95 m above the target: it sees it from step 1
    assert np.all(np.asarray(h.target_seen)[:, 0] >= 1)


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_map_and_vmap_batches_give_the_same_episodes(short_episode):
    from perceptjax.planning.tracking_study import run_batch

    traj = jnp.asarray(mr.target_trajectory("figure_eight", 8))
    r0 = jnp.asarray(mr.initial_robot_positions(1))
    planner = tr.mpc_planner(SCENE1, horizon=1, max_iter=5)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    mapped = run_batch(lambda k: tr.simulate(k, planner, SCENE1, traj, r0), keys, "map")
    np.testing.assert_allclose(mapped.error_sq, short_episode.error_sq, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(mapped.robots, short_episode.robots, rtol=1e-9)
    with pytest.raises(ValueError, match="`batch`"):
        run_batch(lambda k: k, keys, "pmap")


def test_vmapped_closed_loop_makes_no_batched_lapack_call():
    """A vmapped batch of 3-robot closed loops (EKF, Newton planner with continuation)
    lowers without batched LAPACK calls: those deadlocked XLA's CPU runtime on two cores
    (both intra-op threads waiting inside the batched triangular solve)."""
    traj = jnp.asarray(mr.target_trajectory("figure_eight", 2))
    r0 = jnp.asarray(mr.initial_robot_positions(3))
    planner = tr.mpc_planner(SCENE, horizon=2, max_iter=2, continuation=True, z_min=0.5)
    sim = jax.jit(jax.vmap(lambda k: tr.simulate(k, planner, SCENE, traj, r0).error_sq))
    hlo = sim.lower(jax.random.split(jax.random.PRNGKey(0), 4)).as_text()
    calls = [ln for ln in hlo.splitlines() if "custom_call" in ln and "lapack" in ln]
    assert calls  # the unbatched factorisations and eigh remain
    assert not [c for c in calls if "tensor<4x" in c]


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_static_oracle_reduces_to_no_gap_without_occluders():
    """With one quadrotor and no columns nothing can occlude: both models are the same
    problem, so their optima and true covariances agree to the solver's tolerance (gap 1;
    the occlusion-aware solve has the frustum-only optimum as one more start), and the
    optimised team sees the target."""
    from perceptjax.planning.tracking_study import static_oracle

    path = mr.figure_eight(200)[[0, 50]]
    o = static_oracle(SCENE1, tr.TrackingCost(), 20.0, path, steps=1, max_iter=5)
    np.testing.assert_allclose(o["gap"], 1.0, rtol=1e-6)
    np.testing.assert_allclose(o["config_frustum_only"], o["config_occlusion_aware"], atol=1e-2)
    assert o["fraction_gap_ge_2"] == 0.0
    assert np.all(np.asarray(o["trace_frustum_only"]) < 2 * 0.05**2)  # below the prior


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_availability_calibration_records_predictions_against_deliveries():
    from perceptjax.planning import tracking_study as ts

    cfg = ts.TrackingStudyConfig(runs=2, targets=("figure_eight",), steps=(6,))
    # the calibration only needs some plan: one solve per step, one step ahead (a fifth
    # of the compile of the study's continuation planner over two steps)
    planner = ts.PlannerSettings(max_iter=3, continuation=False)
    cfg = cfg.__class__(**{**cfg.__dict__, "planner": planner, "horizon": 1})
    c = ts.availability_calibration(cfg, 1)
    assert sum(b["count"] for b in c["bins"]) == 2 * 5 * 3  # runs x (T - 1) x blocks
    for b in c["bins"]:
        if b["count"]:
            assert b["bin"][0] <= b["predicted"] <= b["bin"][1] and 0 <= b["delivered"] <= 1
    # one quadrotor 1.95 m above the target sees it throughout, and the planner expects it
    assert c["per_link_kind"]["robot→target"]["delivered"] == 1.0
    assert c["per_link_kind"]["robot→target"]["mean_predicted"] > 0.9


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_level_planner_step(planners):
    planner, plan = planners(tr.level_planner, SCENE, horizon=1, margin=0.0)
    b = _belief()
    u, state, info = plan(planner.init(), b, None)
    chex.assert_shape(u, (9,))
    assert np.all(np.isfinite(np.asarray(u)))
    assert int(state.levels.min()) >= 0 and int(state.levels.max()) <= 2


def test_bad_input():
    with pytest.raises(ValueError, match="`controls`"):
        tr.planning_cost(jnp.zeros((2, 6)), _belief(), SCENE)
    with pytest.raises(ValueError, match="`horizon`"):
        tr.mpc_planner(SCENE, horizon=0)
    with pytest.raises(ValueError, match="`kind`"):
        tr.sampling_planner(SCENE, 8, kind="grid")
    with pytest.raises(ValueError, match="`num_samples`"):
        tr.sampling_planner(SCENE, 0)
    with pytest.raises(ValueError, match="`robots0`"):
        tr.simulate(
            jax.random.PRNGKey(0),
            tr.mpc_planner(SCENE),
            SCENE,
            jnp.zeros((5, 4)),
            jnp.zeros((2, 3)),
        )
    with pytest.raises(ValueError, match="`x0`"):
        projected_newton(lambda x: jnp.sum(x), jnp.zeros((2, 2)), -1, 1)
