"""Articulation models (ch. 4): kinematics, sensor models, canonical form, MLESAC."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.rotations import so3_exp
from perceptjax.systems import articulation as ar

# jitted once per module: eager lax.switch dispatch would retrace on every call
forward = jax.jit(ar.forward)
inverse = jax.jit(ar.inverse)
project = jax.jit(ar.project)
tangent = jax.jit(ar.tangent)
pose_ll = jax.jit(ar.pose_log_likelihoods, static_argnums=2)
visual_ll = jax.jit(ar.visual_log_likelihood, static_argnums=2)
success = jax.jit(ar.success_probability, static_argnums=4)
mlesac_fit = jax.jit(ar.mlesac_fit, static_argnums=(1, 3, 4))


def _rand_rot(rng):
    return so3_exp(jnp.asarray(rng.normal(size=3)))


def _rand_unit(rng):
    v = rng.normal(size=3)
    return jnp.asarray(v / np.linalg.norm(v))


def _hyp(rng, model, radius=0.3):
    return ar.Articulation(
        jnp.int32(model),
        jnp.asarray(rng.normal(size=3)),
        _rand_rot(rng),
        _rand_unit(rng),
        jnp.asarray(radius),
    )


def _track(art, qs):
    return ar.Track(*jax.vmap(lambda q: forward(art, q))(jnp.asarray(qs)))


@pytest.mark.parametrize("model", [ar.RIGID, ar.PRISMATIC, ar.ROTATIONAL])
@pytest.mark.parametrize("radius", [0.3, 0.01])
def test_kinematics_round_trip_and_tangent(model, radius):
    rng = np.random.default_rng(model + 10 * int(radius * 100))
    for _ in range(3):
        art = _hyp(rng, model, radius)
        for q in rng.uniform(-3.0, 3.0, size=4):
            p, r = forward(art, jnp.asarray(q))
            q_hat = inverse(art, p, r)
            if model == ar.ROTATIONAL:
                assert abs(np.angle(np.exp(1j * (float(q_hat) - q)))) < 1e-9
            elif model == ar.PRISMATIC:
                assert abs(float(q_hat) - q) < 1e-9
            p2, r2 = project(art, p, r)
            np.testing.assert_allclose(p2, p, atol=1e-9)
            np.testing.assert_allclose(r2, r, atol=1e-9)
            # the tangent matches a finite difference of f's position (angle < 0.1°)
            t = np.asarray(tangent(art, p, r))
            fd = (np.asarray(forward(art, jnp.asarray(q + 1e-6))[0]) - np.asarray(p)) / 1e-6
            if model == ar.RIGID:
                assert np.all(t == 0)
            else:
                cos = t @ fd / (np.linalg.norm(t) * np.linalg.norm(fd))
                assert np.degrees(np.arccos(min(cos, 1.0))) < 0.1


def test_rotational_sign_flip_is_the_same_joint(rng):
    art = _hyp(rng, ar.ROTATIONAL)
    flipped = art._replace(axis=-art.axis, rotation=jnp.asarray(ar.ROT_X_PI) @ art.rotation)
    for q in (0.2, 1.0, -2.0):
        p, r = forward(art, jnp.asarray(q))
        p2, r2 = forward(flipped, jnp.asarray(-q))
        np.testing.assert_allclose(p2, p, atol=1e-12)
        np.testing.assert_allclose(r2, r, atol=1e-12)
        # and projection of any pose is unchanged
        pz = p + jnp.asarray(rng.normal(size=3)) * 0.05
        a, b = project(art, pz, r), project(flipped, pz, r)
        np.testing.assert_allclose(a[0], b[0], atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], atol=1e-12)


def test_visual_likelihood_noise_free_and_free_body(rng):
    art = _hyp(rng, ar.ROTATIONAL)
    track = _track(art, np.linspace(0.0, 0.5, 12))
    ll = pose_ll(art, track)
    chex.assert_shape(ll, (12,))
    np.testing.assert_allclose(ll, 2.028, atol=5e-4)  # log N(0; 0, Σ) = 2.028
    free = art._replace(model=jnp.int32(ar.FREE))
    sensor = ar.SensorParams(log_c_free=0.7)
    assert float(visual_ll(free, track, sensor)) == pytest.approx(12 * 0.7)


@pytest.mark.parametrize("model", [ar.RIGID, ar.PRISMATIC, ar.ROTATIONAL])
def test_visual_likelihood_is_maximal_at_the_truth(model):
    rng = np.random.default_rng(3 + model)
    art = _hyp(rng, model)
    qs = np.linspace(0.0, 0.6, 15) if model != ar.RIGID else np.zeros(15)
    track = _track(art, qs)
    best = float(visual_ll(art, track))
    for _ in range(10):
        pert = art._replace(
            position=art.position + jnp.asarray(rng.normal(size=3)) * 0.02,
            rotation=art.rotation @ so3_exp(jnp.asarray(rng.normal(size=3)) * 0.05),
            axis=ar._normalize(art.axis + jnp.asarray(rng.normal(size=3)) * 0.05),
            radius=art.radius + rng.normal() * 0.02,
        )
        assert float(visual_ll(pert, track)) < best


def test_manipulation_model_formula_and_special_cases():
    art = ar.Articulation(
        jnp.int32(ar.PRISMATIC), jnp.zeros(3), jnp.eye(3), jnp.array([1.0, 0, 0]), jnp.zeros(())
    )
    p, r = jnp.zeros(3), jnp.eye(3)
    expected = {0: 1.0, 10: 0.59, 30: 0.21, 45: 0.095, 90: 0.009}
    for deg, val in expected.items():
        a = np.radians(deg)
        for sign in (1.0, -1.0):  # folded angle: both senses of the line agree
            d = sign * jnp.array([np.cos(a), np.sin(a), 0.0])
            pi = float(success(art, p, r, d))
            assert pi == pytest.approx(np.exp(-3.0 * a), rel=1e-12)
            assert pi == pytest.approx(val, abs=0.006)
    d = jnp.array([0.0, 1.0, 0.0])
    assert float(success(art._replace(model=jnp.int32(ar.RIGID)), p, r, d)) == 0
    assert float(success(art._replace(model=jnp.int32(ar.FREE)), p, r, d)) == 1
    q40 = ar.SensorParams(likelihood="quad40")
    d30 = jnp.array([np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0])
    d50 = jnp.array([np.cos(np.radians(50)), np.sin(np.radians(50)), 0.0])
    assert float(success(art, p, r, d30, q40)) == pytest.approx(
        4 / np.pi**2 * (np.radians(30) - np.pi / 2) ** 2
    )
    assert float(success(art, p, r, d50, q40)) == 0.0
    # clipping: log-likelihoods stay finite at π ∈ {0, 1}
    ll = ar.manipulation_log_likelihood(jnp.array([0.0, 1.0]), 1)
    np.testing.assert_allclose(ll, [np.log(1e-12), 0.0])


@pytest.mark.parametrize("model", [ar.RIGID, ar.PRISMATIC, ar.ROTATIONAL])
def test_mlesac_one_iteration_recovers_noise_free_models(model):
    rng = np.random.default_rng(20 + model)
    art = _hyp(rng, model, 0.35)
    qs = np.linspace(0.0, 0.8, 20) if model != ar.RIGID else np.zeros(20)
    track = _track(art, qs)
    modes = set()
    for seed in range(8):
        fit = mlesac_fit(jax.random.PRNGKey(seed), model, track, ar.DEFAULT_SENSOR, 1)
        assert int(fit.model) == model
        # every pose projects onto itself: the fit explains the track exactly
        ll = pose_ll(fit, track)
        np.testing.assert_allclose(ll, ll[0], atol=1e-9)
        assert float(ll[0]) == pytest.approx(2.028, abs=5e-4)
        if model == ar.ROTATIONAL:
            np.testing.assert_allclose(fit.position, art.position, atol=1e-6)
            np.testing.assert_allclose(abs(float(fit.axis @ art.axis)), 1.0, atol=1e-9)
            np.testing.assert_allclose(fit.radius, art.radius, atol=1e-6)
            modes.add(round(float(fit.position[0]), 12) == round(float(art.position[0]), 12))
        if model == ar.PRISMATIC:
            np.testing.assert_allclose(abs(float(fit.axis @ art.axis)), 1.0, atol=1e-9)
            np.testing.assert_allclose(fit.rotation, art.rotation, atol=1e-9)
        if model == ar.RIGID:
            np.testing.assert_allclose(fit.position, art.position, atol=1e-12)


def test_rotation_angle_matches_log_and_has_finite_gradient():
    rng = np.random.default_rng(7)
    for angle in (1e-6, 1e-3, 0.5, 2.0, 3.1):  # below π, where ‖Log‖ = ‖w‖
        w = _rand_unit(rng) * angle
        r = _rand_rot(rng)
        assert float(ar.rotation_angle(r, r @ so3_exp(w))) == pytest.approx(
            float(jnp.linalg.norm(w)), rel=1e-7
        )
    g = jax.grad(lambda x: ar.rotation_angle(jnp.eye(3), so3_exp(x)) ** 2)(jnp.zeros(3))
    np.testing.assert_array_equal(g, 0.0)  # d(θ²)/dω = 0 at θ = 0, not NaN


refine = jax.jit(ar.refine_fit, static_argnums=(2, 3))


@pytest.mark.parametrize("model", [ar.RIGID, ar.PRISMATIC, ar.ROTATIONAL])
def test_refine_fit_climbs_to_the_maximum(model):
    """From a perturbed hypothesis, refinement raises the likelihood and, on a
    noise-free track, returns to its maximum 2.028 per pose (within 1e-6)."""
    rng = np.random.default_rng(40 + model)
    art = _hyp(rng, model, 0.35)
    qs = np.linspace(0.0, 0.8, 20) if model != ar.RIGID else np.zeros(20)
    track = _track(art, qs)
    pert = art._replace(
        position=art.position + jnp.asarray(rng.normal(size=3)) * 0.01,
        rotation=art.rotation @ so3_exp(jnp.asarray(rng.normal(size=3)) * 0.03),
        axis=ar._normalize(art.axis + jnp.asarray(rng.normal(size=3)) * 0.03),
        radius=art.radius + 0.01,
    )
    before = float(visual_ll(pert, track))
    fit = refine(pert, track, ar.DEFAULT_SENSOR, 30)
    after = float(visual_ll(fit, track))
    assert after > before
    assert after == pytest.approx(
        20 * float(ar.residual_log_density(jnp.zeros(2), 0.04, np.radians(30))), abs=1e-6
    )
    free = pert._replace(model=jnp.int32(ar.FREE))
    chex.assert_trees_all_close(refine(free, track, ar.DEFAULT_SENSOR, 5), free)


def test_canonical_vectors_fix_the_gauges(rng):
    """Equivalent parameterisations (prismatic origin along the axis, axis signs) map to
    the same canonical vector."""
    pr = _hyp(rng, ar.PRISMATIC)
    ro = _hyp(rng, ar.ROTATIONAL)
    pr2 = pr._replace(position=pr.position + 0.3 * pr.axis, axis=-pr.axis)
    ro2 = ro._replace(axis=-ro.axis, rotation=jnp.asarray(ar.ROT_X_PI) @ ro.rotation)
    parts = jax.tree.map(lambda *x: jnp.stack(x), pr, pr2, ro, ro2)
    canon = ar.canonical_vectors(parts, jnp.full(4, 0.25), jnp.zeros(3))
    chex.assert_shape(canon, (4, 9))
    np.testing.assert_allclose(canon[0], canon[1], atol=1e-9)
    np.testing.assert_allclose(canon[2], canon[3], atol=1e-9)
    assert np.all(np.asarray(canon[0, 8]) == 0)  # padding past the 8 prismatic entries


def test_initialize_particles_split_and_vmap():
    rng = np.random.default_rng(5)
    art = _hyp(rng, ar.ROTATIONAL)
    track = _track(art, np.linspace(0, 0.5, 10))
    parts = jax.jit(lambda k: ar.initialize_particles(k, track, 40))(jax.random.PRNGKey(0))
    chex.assert_shape(parts.position, (40, 3))
    chex.assert_shape(parts.rotation, (40, 3, 3))
    np.testing.assert_array_equal(np.bincount(np.asarray(parts.model)), [10, 10, 10, 10])
    # vmap over hypotheses of mixed types in one call
    ll = jax.vmap(lambda a: visual_ll(a, track))(parts)
    chex.assert_shape(ll, (40,))
    assert np.all(np.isfinite(np.asarray(ll)))
    np.testing.assert_allclose(ll[30:], 10 * 2.0)  # free body: N_t log c_free


def test_candidate_directions():
    d = np.asarray(ar.candidate_directions(jnp.eye(3)))
    assert d.shape == (7, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    gram = np.abs(d @ d.T) - np.eye(7)
    assert gram.max() < 1 - 1e-6  # 7 distinct lines
    assert np.asarray(ar.candidate_directions(jnp.eye(3), lattice=True)).shape == (13, 3)
    out = ar.executed_direction(jnp.array([0.0, 0, -1.0]), jnp.array([0.0, 0, 1.0]))
    np.testing.assert_allclose(out, [0, 0, 1.0])


def test_bad_input():
    with pytest.raises(ValueError, match="unknown articulation model"):
        ar.model_index("hinge")
    with pytest.raises(ValueError, match="model types in 0..3"):
        ar.check_model("model", np.array([0, 5]))
    with pytest.raises(ValueError, match=r"track.positions"):
        ar.check_track("track", (jnp.zeros((4, 2)), jnp.zeros((4, 3, 3))))
    with pytest.raises(ValueError, match=r"track.rotations"):
        ar.check_track("track", (jnp.zeros((4, 3)), jnp.zeros((3, 3, 3))))
    with pytest.raises(ValueError, match="empty track"):
        ar.initialize_particles(jax.random.PRNGKey(0), (jnp.zeros((0, 3)), jnp.zeros((0, 3, 3))))
    with pytest.raises(ValueError, match="num_particles"):
        ar.initialize_particles(
            jax.random.PRNGKey(0), (jnp.zeros((5, 3)), jnp.tile(jnp.eye(3), (5, 1, 1))), 10
        )
    with pytest.raises(ValueError, match="sensor.likelihood"):
        success(
            ar.Articulation(jnp.int32(1), jnp.zeros(3), jnp.eye(3), jnp.ones(3), jnp.zeros(())),
            jnp.zeros(3),
            jnp.eye(3),
            jnp.ones(3),
            ar.SensorParams(likelihood="linear"),
        )


def test_fit_gamma_recovers_the_generating_value():
    rng = np.random.default_rng(0)
    phi = rng.uniform(0.0, np.pi / 2, 4000)
    for gamma in (1.0, 3.0, 5.0):
        z = (rng.uniform(size=phi.size) < np.exp(-gamma * phi)).astype(int)
        assert ar.fit_gamma(phi, z) == pytest.approx(gamma, rel=0.1)
    # weights act as repeat counts: a duplicated sample equals weight 2
    phi_s, z_s = phi[:50], (rng.uniform(size=50) < np.exp(-2.0 * phi[:50])).astype(int)
    doubled = ar.fit_gamma(np.concatenate([phi_s, phi_s[:10]]), np.concatenate([z_s, z_s[:10]]))
    weighted = ar.fit_gamma(phi_s, z_s, np.r_[np.full(10, 2.0), np.ones(40)])
    assert weighted == pytest.approx(doubled, rel=1e-4)


def test_fit_gamma_of_the_30_degree_rule():
    """The threshold rule z = 1[φ̄ < 30°] over random lines: the ML γ is where the
    derivative of the expected log-likelihood vanishes, found here by a dense scan."""
    phi = np.linspace(0.0, np.pi / 2, 721)
    w = ar.angle_density_weights(phi)
    np.testing.assert_allclose(w.sum(), 1.0)
    # the weights integrate sin: the mass below 30° is 1 − cos 30°
    assert w[phi < np.radians(30) - 1e-9].sum() == pytest.approx(
        1 - np.cos(np.radians(30)), abs=3e-3
    )
    z = (phi < np.radians(30)).astype(int)
    g = ar.fit_gamma(phi, z, w)
    grid = np.linspace(0.5, 10, 2000)
    p = np.exp(-grid[:, None] * phi)
    ll = np.sum(
        w * np.where(z > 0, np.log(np.clip(p, 1e-12, 1)), np.log(np.clip(1 - p, 1e-12, 1))), 1
    )
    assert g == pytest.approx(grid[np.argmax(ll)], abs=0.01)
    assert 2.5 < g < 3.5  # the spec's default γ = 3 is this rule's ML value


def test_fit_gamma_bad_input():
    with pytest.raises(ValueError, match="`outcome`"):
        ar.fit_gamma([0.1, 0.2], [1, 2])
    with pytest.raises(ValueError, match="`outcome`"):
        ar.fit_gamma([0.1, 0.2], [1])
    with pytest.raises(ValueError, match="`weights`"):
        ar.fit_gamma([0.1, 0.2], [1, 0], [-1.0, 1.0])
    with pytest.raises(ValueError, match="`phi`"):
        ar.fit_gamma([], [])
    with pytest.raises(ValueError, match="`bounds`"):
        ar.fit_gamma([0.1], [1], bounds=(0.0, 1.0))
    with pytest.raises(ValueError, match="`phi`"):
        ar.angle_density_weights([0.3, 0.2])
    with pytest.raises(ValueError, match="`phi`"):
        ar.angle_density_weights([0.0, 2.0])


laplace = jax.jit(ar.laplace_std, static_argnums=4)


def _one_frame(art):
    return ar.canonical_frame(jax.tree.map(lambda x: x[None], art), jnp.ones(1))


def test_laplace_std_of_a_rigid_fit_has_the_closed_form(rng):
    """Rigid: the position residual is exactly quadratic, so the posterior std of p₀ is
    σ_t/√N at the mean position; the rotation's is σ_r/√N to first order in the (small)
    rotation scatter, at their chordal mean. A mask counts only the poses it selects."""
    n = 25
    p, r = rng.normal(size=3), _rand_rot(rng)
    ps = p + 0.01 * rng.normal(size=(n, 3))
    rs = jnp.stack([r @ so3_exp(jnp.asarray(0.01 * rng.normal(size=3))) for _ in range(n)])
    track = ar.Track(jnp.asarray(ps), rs)
    for m in (n, 10):
        mask = jnp.arange(n) < m
        fit = ar.Articulation(
            jnp.int32(ar.RIGID),
            jnp.asarray(ps[:m].mean(0)),
            ar.chordal_mean(rs[:m], jnp.ones(m)),
            jnp.eye(3)[2],
            jnp.zeros(()),
        )
        std = np.asarray(
            laplace(fit, track, _one_frame(fit), jnp.zeros(3), ar.DEFAULT_SENSOR, mask)
        )
        np.testing.assert_allclose(std[:3], 0.04 / np.sqrt(m), rtol=1e-9)
        np.testing.assert_allclose(std[3:6], np.radians(30) / np.sqrt(m), rtol=2e-3)
        np.testing.assert_array_equal(std[6:], 0.0)


@pytest.mark.slow
def test_laplace_std_matches_importance_sampling_for_a_rotational_joint(rng):
    """Rotational, 30 noisy poses on a 90° arc, the filter's stds equal to the tracker
    noise (5 mm, 3°): the Laplace std of all 9 canonical parameters agrees with
    self-normalised importance sampling of the exact posterior (10⁵ draws from a
    widened Gaussian proposal) to 10%."""
    sensor = ar.SensorParams(sigma_t=0.005, sigma_r=float(np.radians(3.0)))
    truth = _hyp(rng, ar.ROTATIONAL, radius=0.4)
    clean = _track(truth, np.linspace(0.0, np.radians(90), 30))
    ps = clean.positions + 0.005 * rng.normal(size=(30, 3))
    rs = jnp.stack(
        [r @ so3_exp(jnp.asarray(np.radians(3) * rng.normal(size=3))) for r in clean.rotations]
    )
    track = ar.Track(ps, rs)
    fit = refine(truth, track, sensor, 30)
    frame = _one_frame(fit)
    std = np.asarray(laplace(fit, track, frame, jnp.zeros(3), sensor, None))

    @jax.jit
    def sample(key):
        chart = lambda d: ar.local_chart(fit, d)  # noqa: E731
        ll = lambda d: ar.visual_log_likelihood(chart(d), track, sensor)  # noqa: E731
        cov = jnp.linalg.inv(-jax.hessian(ll)(jnp.zeros(9)))
        chol = jnp.linalg.cholesky(cov) * 1.5
        eps = jax.random.normal(key, (100_000, 9))
        d = eps @ chol.T
        logw = jax.vmap(ll)(d) + 0.5 * jnp.sum(eps**2, 1)  # target / proposal
        w = jax.nn.softmax(logw)
        v = jax.vmap(lambda x: ar.canonical_vector(chart(x), frame, jnp.zeros(3)))(d)
        mean = w @ v
        return jnp.sqrt(w @ (v - mean[None]) ** 2), 1.0 / jnp.sum(w**2)

    is_std, ess = sample(jax.random.PRNGKey(0))
    assert float(ess) > 5_000  # the proposal covers the posterior
    np.testing.assert_allclose(std, np.asarray(is_std), rtol=0.1)
