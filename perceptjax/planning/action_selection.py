"""Information-driven action selection over an articulation particle belief (ch. 4).

The belief is a weighted particle set over articulation hypotheses
(:class:`perceptjax.systems.articulation.Articulation`); it is corrected by the visual
model (4.5) and the manipulation model (4.6), resampled (stratified) and roughened, and the
next action is chosen from a candidate set by

- ``"kl"``: information gain ``IG(A) = D_KL(P ‖ Q)`` (4.14), (4.15), (4.22) with the
  expected posterior ``Q_i = w_i g_i``, ``g_i = p̂₁ π_i + p̂₀ (1 − π_i)`` — **not**
  renormalised per outcome nor after averaging (either makes ``Q ≡ P``);
- ``"entropy"``: minimum expected joint entropy (4.13), the KDE mixed entropy of
  :func:`perceptjax.estimation.information.mixed_kde_entropy` on the unchanged particle
  locations with each outcome's posterior weights;
- ``"mi"``: mutual information ``h(p̂₁) − Σ w_i h(π_i)`` (ablation);
- ``"random"``: uniform over the candidates.

Notation: ``N`` particles, ``A`` candidate actions, ``w`` [N] normalised weights,
``π`` [A, N] success probabilities ``p(z^a = 1 | M_i, θ_i, A)``, ``p̂₁ = Σ w_i π_i`` [A].
Every criterion scores all candidates (and both outcomes) at once with ``vmap``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.estimation.information import binary_entropy, mixed_kde_entropy
from perceptjax.estimation.particle import normalize_log_weights, resample
from perceptjax.systems import articulation as ar

STRATEGIES = ("kl", "entropy", "mi", "random")


class ArticulationBelief(NamedTuple):
    """Particle belief over articulation models."""

    particles: ar.Articulation  # [N] hypotheses
    log_weights: jax.Array  # [N] normalised log-weights


def check_strategy(strategy: str) -> str:
    if strategy not in STRATEGIES:
        raise ValueError(f"`strategy` must be one of {STRATEGIES}; got {strategy!r}.")
    return strategy


# --------------------------------------------------------------------------- belief updates
def init_belief(
    key: jax.Array,
    demonstration: ar.Track,
    num_particles: int = 500,
    sensor: ar.SensorParams = ar.DEFAULT_SENSOR,
    iterations: int = 3,
    free_mass: float | None = None,
) -> ArticulationBelief:
    """MLESAC-initialised particles (spec §2.8); the visual correction with the
    demonstration is a separate :func:`visual_correction`.

    Prior weights: uniform (each type a quarter) by default; ``free_mass`` in (0, 1) sets
    the free-body particles' total prior weight instead (the authors' code: a single
    free-body particle, i.e. ``1/N``), the other particles sharing the rest equally."""
    particles = ar.initialize_particles(key, demonstration, num_particles, sensor, iterations)
    n = particles.model.shape[0]
    dt = particles.position.dtype
    if free_mass is None:
        return ArticulationBelief(particles, jnp.full((n,), -jnp.log(n), dt))
    if not 0.0 < free_mass < 1.0:
        raise ValueError(f"`free_mass` must lie in (0, 1); got {free_mass}.")
    per = n // 4  # free-body particles (initialize_particles: one quarter)
    free = particles.model == ar.FREE
    lw = jnp.where(free, jnp.log(free_mass / per), jnp.log((1.0 - free_mass) / (n - per)))
    return ArticulationBelief(particles, lw.astype(dt))


def visual_correction(
    belief: ArticulationBelief, track: ar.Track, sensor=ar.DEFAULT_SENSOR, mask=None
) -> ArticulationBelief:
    """Adds ``log p(z^m | M_i, θ_i)`` over the track's poses (``mask`` [T]: which to use)
    and normalises."""
    track = ar.check_track("track", track)
    ll = jax.vmap(lambda a: ar.visual_log_likelihood(a, track, sensor, mask))(belief.particles)
    return belief._replace(log_weights=normalize_log_weights(belief.log_weights + ll))


def success_matrix(
    particles: ar.Articulation,
    grasp_position: jax.Array,
    grasp_rotation: jax.Array,
    directions: jax.Array,
    sensor=ar.DEFAULT_SENSOR,
) -> jax.Array:
    """``π`` [A, N]: success probabilities of every candidate direction [A, 3] for every
    particle, at the latest grasp pose."""
    if jnp.ndim(directions) != 2 or jnp.shape(directions)[1] != 3:
        raise ValueError(f"`directions` must have shape [A, 3]; got {jnp.shape(directions)}.")
    one = lambda a, d: ar.success_probability(a, grasp_position, grasp_rotation, d, sensor)  # noqa: E731
    return jax.vmap(lambda d: jax.vmap(lambda a: one(a, d))(particles))(directions)


def manipulation_correction(
    belief: ArticulationBelief,
    grasp_position: jax.Array,
    grasp_rotation: jax.Array,
    direction: jax.Array,
    outcome,
    sensor=ar.DEFAULT_SENSOR,
) -> ArticulationBelief:
    """Adds ``log p(z^a | M_i, θ_i, A)`` (4.6), likelihoods clipped to [1e-12, 1], and
    normalises."""
    pi = success_matrix(belief.particles, grasp_position, grasp_rotation, direction[None], sensor)
    ll = ar.manipulation_log_likelihood(pi[0], outcome, sensor.floor)
    return belief._replace(log_weights=normalize_log_weights(belief.log_weights + ll))


def resample_and_roughen(
    key: jax.Array, belief: ArticulationBelief, scheme: str = "stratified", jitter: float = 1e-3
) -> ArticulationBelief:
    """Resampling (stratified by default) to uniform weights, then roughening: Gaussian
    jitter of std ``jitter`` on the canonical coordinates (spec §2.8)."""
    k1, k2 = jax.random.split(key)
    idx = resample(k1, belief.log_weights, scheme)
    particles = jax.tree.map(lambda x: x[idx], belief.particles)
    if jitter > 0:
        particles = ar.apply_canonical_jitter(particles, k2, jitter)
    n = idx.shape[0]
    return ArticulationBelief(particles, jnp.full((n,), -jnp.log(n), belief.log_weights.dtype))


# --------------------------------------------------------------------------- criteria
def _predictive(w, pi):
    return jnp.clip(pi @ w, 0.0, 1.0)  # [A]


def information_gain(weights: jax.Array, pi: jax.Array) -> jax.Array:
    """``IG(A) = D_KL(P ‖ Q) = −Σ_i w_i ln g_i(A)`` [A] ≥ 0 (4.22), with
    ``g_i = p̂₁ π_i + p̂₀ (1 − π_i)`` (unnormalised expected posterior, spec §2.6b).
    With deterministic ``π_i ∈ {0, 1}`` it equals ``h(p̂₁)``."""
    p1 = _predictive(weights, pi)
    g = p1[:, None] * pi + (1.0 - p1)[:, None] * (1.0 - pi)
    logg = jnp.log(jnp.maximum(g, 1e-300))
    return -jnp.sum(jnp.where(weights[None] > 0, weights[None] * logg, 0.0), axis=1)


def mutual_information(weights: jax.Array, pi: jax.Array) -> jax.Array:
    """``I(A) = h(p̂₁) − Σ_i w_i h(π_i)`` [A] between outcome and hypothesis."""
    return binary_entropy(_predictive(weights, pi)) - binary_entropy(pi) @ weights


def outcome_posteriors(weights: jax.Array, pi: jax.Array, floor: float = 1e-12):
    """Per-outcome normalised posterior weights ``(w⁽⁰⁾, w⁽¹⁾)`` [A, N] each and the
    predictive ``(p̂₀, p̂₁)`` [A] each."""
    p1 = _predictive(weights, pi)
    l1 = jnp.clip(pi, floor, 1.0)
    l0 = jnp.clip(1.0 - pi, floor, 1.0)
    w1 = weights[None] * l1
    w0 = weights[None] * l0
    w1 = w1 / jnp.sum(w1, axis=1, keepdims=True)
    w0 = w0 / jnp.sum(w0, axis=1, keepdims=True)
    return (w0, w1), (1.0 - p1, p1)


def joint_entropy(
    particles: ar.Articulation, weights: jax.Array, canonical: jax.Array
) -> jax.Array:
    """Mixed model-type / parameter entropy [] (nats) of a weighted particle set with
    canonical vectors ``canonical`` [N, 9] (spec §2.7)."""
    return mixed_kde_entropy(canonical, particles.model, weights, ar.CANONICAL_DIMS)


def expected_entropy(
    particles: ar.Articulation, weights: jax.Array, pi: jax.Array, canonical: jax.Array
) -> jax.Array:
    """``E[H](A) = p̂₁ Ĥ(w⁽¹⁾) + p̂₀ Ĥ(w⁽⁰⁾)`` [A] (4.13) on the unchanged particle
    locations."""
    (w0, w1), (p0, p1) = outcome_posteriors(weights, pi)
    h = jax.vmap(lambda w: joint_entropy(particles, w, canonical))
    return p1 * h(w1) + p0 * h(w0)


def action_scores(
    strategy: str,
    belief: ArticulationBelief,
    grasp_position: jax.Array,
    grasp_rotation: jax.Array,
    directions: jax.Array,
    p_ref: jax.Array,
    sensor=ar.DEFAULT_SENSOR,
) -> jax.Array:
    """Scores [A], larger = better, of every candidate under ``strategy`` (``"entropy"``
    returns the negated expected entropy; ``"random"`` all zeros)."""
    check_strategy(strategy)
    pi = success_matrix(belief.particles, grasp_position, grasp_rotation, directions, sensor)
    w = jnp.exp(belief.log_weights)
    if strategy == "kl":
        return information_gain(w, pi)
    if strategy == "mi":
        return mutual_information(w, pi)
    if strategy == "entropy":
        canon = ar.canonical_vectors(belief.particles, w, p_ref)
        return -expected_entropy(belief.particles, w, pi, canon)
    return jnp.zeros(directions.shape[0], w.dtype)


def select_action(
    key: jax.Array,
    strategy: str,
    belief: ArticulationBelief,
    grasp_position: jax.Array,
    grasp_rotation: jax.Array,
    directions: jax.Array,
    p_ref: jax.Array,
    sensor=ar.DEFAULT_SENSOR,
) -> tuple[jax.Array, jax.Array]:
    """Index [] of the chosen candidate and the scores [A]. ``"random"`` draws uniformly;
    the others take the arg-max (ties broken at random)."""
    scores = action_scores(
        strategy, belief, grasp_position, grasp_rotation, directions, p_ref, sensor
    )
    noise = jax.random.uniform(key, scores.shape, scores.dtype)
    if strategy == "random":
        return jnp.argmax(noise), scores
    top = scores >= jnp.max(scores) - 1e-12 * (1.0 + jnp.abs(jnp.max(scores)))
    return jnp.argmax(jnp.where(top, noise, -1.0)), scores


# --------------------------------------------------------------------------- metrics
def model_fractions(belief: ArticulationBelief) -> jax.Array:
    """Weighted fraction of each model type [4] (particle fractions after resampling)."""
    w = jnp.exp(belief.log_weights)
    return jnp.stack([jnp.sum(jnp.where(belief.particles.model == m, w, 0.0)) for m in range(4)])


def type_entropy_bits(fractions: jax.Array) -> jax.Array:
    """Entropy over model types ``−Σ m_M log₂ m_M`` [] in bits, in [0, 2] (floored at 0:
    fractions that sum to 1 + ulp would otherwise give −0.000 for a settled belief)."""
    f = jnp.asarray(fractions)
    h = -jnp.sum(jnp.where(f > 0, f * jnp.log2(jnp.where(f > 0, f, 1.0)), 0.0))
    return jnp.maximum(h, 0.0)


def parameter_spread(belief: ArticulationBelief, model: int, p_ref: jax.Array) -> jax.Array:
    """Weighted standard deviation [9] of the canonical parameters of type ``model``
    (entries past the type's dimension are 0; NaN-free when the type is empty)."""
    w = jnp.exp(belief.log_weights)
    canon = ar.canonical_vectors(belief.particles, w, p_ref)
    wm = jnp.where(belief.particles.model == model, w, 0.0)
    wm = wm / jnp.maximum(jnp.sum(wm), 1e-300)
    mean = wm @ canon
    return jnp.sqrt(jnp.maximum(wm @ (canon - mean[None]) ** 2, 0.0))


def posterior_reference(
    belief: ArticulationBelief,
    model: int,
    track: ar.Track,
    p_ref: jax.Array,
    sensor=ar.DEFAULT_SENSOR,
    mask=None,
    refine_steps: int = 30,
) -> tuple[jax.Array, jax.Array]:
    """Independent reference for :func:`parameter_spread`: the Laplace posterior std [9]
    of type ``model``'s canonical parameters on the same poses (``track``, ``mask`` [T]:
    those the corrections used), in the canonical coordinates of the belief's own
    :func:`~perceptjax.systems.articulation.canonical_frame`. Expanded at the best fit:
    the type's particle of highest visual likelihood on those poses, refined by
    ``refine_steps`` damped-Newton steps (:func:`~perceptjax.systems.articulation.refine_fit`).
    The manipulation outcomes are left out: with the folded-angle models their
    log-likelihood is flat or kinked near the fit, not a curvature. Returns ``(std [9],
    the fit's axis [3])``; NaN std when the belief holds no particle of ``model``."""
    parts = belief.particles
    frame = ar.canonical_frame(parts, jnp.exp(belief.log_weights))
    ll = jax.vmap(lambda a: ar.visual_log_likelihood(a, track, sensor, mask))(parts)
    ll = jnp.where(parts.model == model, ll, -jnp.inf)
    best = jax.tree.map(lambda x: x[jnp.argmax(ll)], parts)
    fit = ar.refine_fit(best, track, sensor, refine_steps, mask=mask)
    std = ar.laplace_std(fit, track, frame, p_ref, sensor, mask)
    return jnp.where(jnp.any(parts.model == model), std, jnp.nan), fit.axis
