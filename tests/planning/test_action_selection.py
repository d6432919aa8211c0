"""Action selection over articulation beliefs (ch. 4): IG identities, the normalisation
trap, a hand-built two-hypothesis case, belief updates, jit/vmap."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.estimation.information import binary_entropy
from perceptjax.planning import action_selection as asel
from perceptjax.systems import articulation as ar


def test_information_gain_deterministic_equals_outcome_entropy(rng):
    w = rng.dirichlet(np.ones(30))
    pi = (rng.uniform(size=(5, 30)) < 0.4).astype(float)
    ig = asel.information_gain(jnp.asarray(w), jnp.asarray(pi))
    np.testing.assert_allclose(ig, binary_entropy(jnp.asarray(pi @ w)), atol=1e-12)
    # ... which for deterministic outcomes is also the mutual information
    np.testing.assert_allclose(asel.mutual_information(jnp.asarray(w), jnp.asarray(pi)), ig)


def test_information_gain_zero_for_certain_outcomes_and_nonnegative(rng):
    w = jnp.asarray(rng.dirichlet(np.ones(20)))
    assert float(jnp.max(jnp.abs(asel.information_gain(w, jnp.ones((3, 20)))))) < 1e-12
    pi = jnp.asarray(rng.uniform(size=(50, 20)))
    assert float(jnp.min(asel.information_gain(w, pi))) >= -1e-12


def test_normalised_expected_posterior_is_the_trap(rng):
    """Averaging per-outcome-normalised posteriors under the predictive gives Q ≡ P (zero
    score for every action); the criterion uses the unnormalised Q and does not."""
    w = rng.dirichlet(np.ones(10))
    pi = rng.uniform(size=(4, 10))
    (w0, w1), (p0, p1) = asel.outcome_posteriors(jnp.asarray(w), jnp.asarray(pi), floor=0.0)
    q_norm = np.asarray(p0)[:, None] * np.asarray(w0) + np.asarray(p1)[:, None] * np.asarray(w1)
    kl_norm = np.sum(w[None] * np.log(w[None] / q_norm), axis=1)
    np.testing.assert_allclose(kl_norm, 0.0, atol=1e-12)
    assert np.all(np.asarray(asel.information_gain(jnp.asarray(w), jnp.asarray(pi))) > 1e-3)


def _two_hypotheses(n_each=12, seed=0):
    """Two prismatic clusters, axes x and y, equal weight (tiny jitter so the KDE has
    spread)."""
    rng = np.random.default_rng(seed)
    n = 2 * n_each
    axes = np.r_[np.tile([1.0, 0, 0], (n_each, 1)), np.tile([0, 1.0, 0], (n_each, 1))]
    axes = axes + rng.normal(size=axes.shape) * 1e-3
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    parts = ar.Articulation(
        jnp.full((n,), ar.PRISMATIC, jnp.int32),
        jnp.asarray(rng.normal(size=(n, 3)) * 1e-3),
        jnp.tile(jnp.eye(3), (n, 1, 1)),
        jnp.asarray(axes),
        jnp.zeros(n),
    )
    return asel.ArticulationBelief(parts, jnp.full((n,), -np.log(n)))


@pytest.mark.parametrize("strategy", ["kl", "entropy", "mi"])
def test_strategies_pick_the_informative_action(strategy):
    belief = _two_hypotheses()
    s = 1 / np.sqrt(2)
    dirs = jnp.array([[s, s, 0.0], [1.0, 0, 0], [0, 0, 1.0]])  # 45° to both | x | ⊥ both
    idx, scores = jax.jit(
        lambda k: asel.select_action(
            k, strategy, belief, jnp.zeros(3), jnp.eye(3), dirs, jnp.zeros(3)
        )
    )(jax.random.PRNGKey(0))
    chex.assert_shape(scores, (3,))
    assert int(idx) == 1, np.asarray(scores)


def test_random_strategy_and_bad_strategy():
    belief = _two_hypotheses(4)
    dirs = ar.candidate_directions(jnp.eye(3))
    picks = {
        int(
            asel.select_action(
                jax.random.PRNGKey(s),
                "random",
                belief,
                jnp.zeros(3),
                jnp.eye(3),
                dirs,
                jnp.zeros(3),
            )[0]
        )
        for s in range(30)
    }
    assert picks <= set(range(7)) and len(picks) > 3
    with pytest.raises(ValueError, match="strategy"):
        asel.action_scores("greedy", belief, jnp.zeros(3), jnp.eye(3), dirs, jnp.zeros(3))
    with pytest.raises(ValueError, match="directions"):
        asel.success_matrix(belief.particles, jnp.zeros(3), jnp.eye(3), jnp.zeros(3))


def test_belief_updates_jit_and_vmap():
    rng = np.random.default_rng(4)
    art = ar.Articulation(
        jnp.int32(ar.PRISMATIC), jnp.zeros(3), jnp.eye(3), jnp.array([1.0, 0, 0]), jnp.zeros(())
    )
    qs = jnp.linspace(0.0, 0.2, 12)
    ps, rs = jax.vmap(lambda q: ar.forward(art, q))(qs)
    track = ar.Track(ps + jnp.asarray(rng.normal(size=(12, 3))) * 0.002, rs)

    def loop(key):
        k1, k2, k3 = jax.random.split(key, 3)
        b = asel.init_belief(k1, track, 40)
        b = asel.visual_correction(b, track)
        b = asel.resample_and_roughen(k2, b)
        b = asel.manipulation_correction(b, ps[-1], rs[-1], jnp.array([1.0, 0, 0]), 1)
        return asel.model_fractions(b), b

    # one compile for both: jit of the vmapped loop (a batch of 3 beliefs); the first
    # batch entry is the single-belief run
    frs, bs = jax.jit(jax.vmap(loop))(
        jnp.stack([jax.random.PRNGKey(0), *jax.random.split(jax.random.PRNGKey(1), 2)])
    )
    chex.assert_shape(frs, (3, 4))
    fr, b = frs[0], jax.tree.map(lambda a: a[0], bs)
    chex.assert_shape(fr, (4,))
    np.testing.assert_allclose(jnp.sum(jnp.exp(b.log_weights)), 1.0, rtol=1e-12)
    assert float(fr[ar.RIGID]) < 1e-6  # "moved" rules out rigid
    # the generating model gains mass over its initial quarter (a straight line is also
    # explained by large-radius rotations and, nearly as well, by the free body)
    assert float(fr[ar.PRISMATIC]) > 0.3
    assert 0.0 <= float(asel.type_entropy_bits(fr)) <= 2.0
    spread = asel.parameter_spread(b, ar.PRISMATIC, ps[0])
    chex.assert_shape(spread, (9,))
    assert np.all(np.isfinite(np.asarray(spread)))
