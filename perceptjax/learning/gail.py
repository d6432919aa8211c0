"""Multi-modal imitation: GAIL with a latent intention (dissertation ch. 7, spec §3–§6).

One stochastic policy ``π_θ(a | s, i)`` is learned from a pool of unlabelled, shuffled
expert state-action pairs that mixes several skills. The generator reward (7.9) is

    r_t = log D_w(s_t, a_t) + λ_I log p_ψ(i | s_t, a_t)                       (log form)
    r_t = −log(1 − D_w(s_t, a_t)) + λ_I (log p_ψ(i | s_t, a_t) + log K)      (positive form)

with ``D_w = σ(f_w)`` the probability that ``(s, a)`` is an expert pair (label 1) and
``p_ψ`` the intention predictor, the InfoGAN posterior (7.11). Plain GAIL is the same
learner with ``λ_I = 0`` (the policy still sees the intention code).

One training iteration (:func:`gail_learner`'s ``collect`` then ``update``, one jitted
function each):

1. ``num_envs`` episodes of ``horizon`` steps, an intention drawn per episode
   (:class:`perceptjax.envs.intention.IntentionWrapper`); the env reward is ignored;
2. ``disc_steps`` Adam steps on the discriminator's cross-entropy, each on a minibatch of
   generator pairs and as many expert pairs, both standardised with the expert data's
   statistics plus Gaussian instance noise σ_n;
3. ``predictor_steps`` Adam steps on ``−log p_ψ(i | s, a)`` over the batch's triples
   (standardised like D's inputs; with ``predictor_noise`` σ_p > 0, plus Gaussian noise
   of that standard deviation);
4. rewards recomputed with the updated networks, without noise;
5. the generator's policy update on the rewards, one of
   - ``generator="ppo"`` (default): brax.training's ``compute_ppo_loss`` (its GAE and
     clipped surrogate) over ``epochs`` × ``minibatches``, the spec's permitted substitute
     for TRPO (spec §5 item 5, a reported deviation);
   - ``generator="trpo"``: the dissertation's update, one trust-region step
     (:func:`perceptjax.learning.trpo.trpo_step`) on the importance-weighted GAE
     advantages with brax's ``compute_gae``, then ``epochs`` × ``minibatches`` Adam steps
     fitting the value function to the GAE returns;
6. σ_n annealed linearly to 0 at ``noise_anneal`` of ``iterations`` (or adapted to the
   held-out discriminator accuracy).

Shapes: ``d_s`` the env's own observation, ``d_c`` the intention code (K one-hot, or 1),
``d_a`` the action; a batch holds ``[B, T, …]`` with B = ``num_envs``, T = ``horizon``.
"""

import functools
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import networks as brax_networks
from brax.training import types as brax_types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks

from perceptjax.core.checks import Count, Fraction, NonNegative, NonNegInt, Positive, check_shape
from perceptjax.core.learner import Learner
from perceptjax.envs.intention import INTENTION_KINDS, IntentionWrapper, check_intention
from perceptjax.io.config import key_neutral
from perceptjax.learning.networks import MLP
from perceptjax.learning.trpo import gaussian_kl, trpo_step

__all__ = [
    "ADVANTAGE_NORMALIZATIONS",
    "DISC_CONDITIONINGS",
    "PREDICTOR_INPUTS",
    "GENERATORS",
    "POLICY_CONDITIONINGS",
    "POLICY_DISTRIBUTIONS",
    "REWARD_FORMS",
    "Demonstrations",
    "GailBatch",
    "GailConfig",
    "GailModel",
    "GailState",
    "gail_learner",
    "gail_model",
    "gail_reward",
    "generator_update_choice",
    "learner_choice",
    "policy_choice",
    "standardize_advantages",
    "intention_log_prob",
    "noise_schedule",
]

REWARD_FORMS = ("log", "positive")
GENERATORS = ("ppo", "trpo")
POLICY_DISTRIBUTIONS = ("tanh_normal", "gaussian")
DISC_CONDITIONINGS = ("none", "label", "label_separate")
POLICY_CONDITIONINGS = ("input", "separate")
ADVANTAGE_NORMALIZATIONS = ("batch", "intention")
PREDICTOR_INPUTS = ("state_action", "state")
_LOG_STD_RANGE = (-4.0, 1.0)  # the continuous predictor's log σ_ψ (spec §4)


@dataclass(frozen=True)
class GailConfig:
    """Settings of the imitation learner (spec §4–§6; defaults are its choices).

    Attributes:
      intention: ``"categorical"`` (K values, one-hot) or ``"continuous"`` (U[-1, 1]).
      num_intentions: K (categorical, >= 2).
      lambda_i: intention weight λ_I (0: plain GAIL).
      lambda_h: entropy weight λ'_H = λ_H − λ_I of the conditional Gaussian surrogate.
      reward_form: ``"log"`` (log D + λ_I log p) or ``"positive"`` (spec §10 item 6).
      policy_hidden, value_hidden: tanh MLP widths of π_θ and V_φ (inputs [s; e(i)]).
      disc_hidden, predictor_hidden: tanh MLP widths of D_w and p_ψ (inputs [s; a]).
      num_envs: episodes per iteration (B); the batch is B × horizon steps.
      iterations: the run's length, for the noise schedule.
      noise_std: σ₀ of the instance noise, in standardised units.
      noise_anneal: σ_n reaches 0 at this fraction of ``iterations`` (0: constant σ₀).
      noise_adaptive: instead, σ_n ×1.1 when held-out D accuracy > 0.8, ×0.9 below 0.6.
      std_floor: lower bound (raw units) on the expert standard deviations that D's and
        p_ψ's inputs are divided by. A feature the experts hold almost constant (a joint
        held at zero) otherwise becomes hundreds of standard units wide for the generator,
        and D separates on it whatever the instance noise. The default keeps the plain
        standardisation (only an exactly constant feature is left unscaled).
      disc_steps, predictor_steps: Adam steps per iteration (n_D, n_ψ).
      disc_batch: generator pairs (and as many expert pairs) per discriminator step; the
        predictor's minibatch too.
      lr_disc, lr_predictor: Adam learning rates.
      lr_policy: PPO's Adam learning rate (under TRPO, the value function's).
      epochs, minibatches: PPO epochs per iteration and minibatches per epoch (the
        minibatches split the B episodes); under TRPO, the value fit's.
      clip, gamma, gae_lambda: PPO's ratio clip, discount and GAE λ.
      vf_coefficient, max_grad_norm: value-loss weight and global gradient-norm clip.
      holdout: fraction of the expert pairs held out for the D-accuracy diagnostic.
      env_reward_weight: w, adds ``w × the env reward`` to the generator reward (0: pure
        imitation, the method; > 0: PPO on the task reward as well, a check of the policy
        update or a shaped variant).
      reward_normalization: standardise each batch's rewards (mean 0, std 1) before PPO
        **[choice]**. Every episode lasts T steps, so the shift changes no policy's ranking
        and the scale only the step size; without it, log D falls to −4 and below as D
        gets confident, the returns (and the value loss) grow into the hundreds, and the
        shared gradient-norm clip leaves the policy almost no step (measured: no progress
        in 300 iterations).
      predictor_noise: σ_p, standard deviation (standardised units) of Gaussian noise on
        the intention predictor's training inputs (0: none, the method). The rewards read
        p_ψ on clean inputs, as they read D. With noise, intentions that differ by less
        than about σ_p in (s, a) cannot be told apart, so the intention term keeps asking
        for larger behavioural differences instead of being satisfied by any small one
        (an option for the stall of ch. 7's E1, not the dissertation's method).
      predictor_input: what p_ψ sees: ``"state_action"`` (the method, spec §4:
        p_ψ(i | s, a)) or ``"state"``: p_ψ(i | s), the states of the standardised pairs
        only (as skill-discovery methods discriminate skills, e.g. DIAYN's q(z | s)). The
        policy sees its code, so intentions that act slightly differently are told apart
        from single actions at once; from states alone they must go to different places.
        A departure, an option for E1.
      predictor_labels: share (in [0, 1]) of the training expert pairs whose hidden skill
        label (``demos.label``) p_ψ is also trained on, categorical only: semi-supervised
        InfoGAN (Spurr et al. 2017) on the intention predictor. Each p_ψ step adds
        ``predictor_label_weight`` × the cross-entropy of a minibatch of labelled expert
        pairs (their label as the code) to the cross-entropy of the generator's triples;
        D_w still sees no intention and the labels enter the rewards only through p_ψ.
        Code i then means "acts like skill i", which breaks the symmetry between the
        intentions that the method leaves to chance (0: none, the method; a departure, an
        option for E1). The labelled pairs are the first share of the shuffled training
        pairs, so they are spread over the demonstrations' episodes; each p_ψ step draws
        ``min(disc_batch, B T)`` of them with replacement, with the same ``predictor_noise``
        and ``predictor_input`` as the generator's triples.
      predictor_label_weight: weight of the labelled pairs' cross-entropy (read only when
        ``predictor_labels`` > 0).
      predictor_generator_weight: weight of the generator triples' cross-entropy in p_ψ's
        loss (1: the method). 0 (with ``predictor_labels`` > 0) trains p_ψ on the labelled
        expert pairs only: a supervised skill classifier, no longer InfoGAN's posterior of
        the generator's intention, whose log p_ψ(i | s, a) rewards intention i for pairs
        that look like skill i's (an E1 ablation, a departure).
      generator: the policy update, ``"ppo"`` (the substitute, default) or ``"trpo"``
        (the dissertation's; spec §5: use ``gamma`` 0.995 and ``gae_lambda`` 0.97 with it).
      max_kl, cg_iterations, cg_damping: TRPO's trust region δ on the mean
        KL(π_old ‖ π_θ), conjugate-gradient iterations and Fisher damping (GAIL's
        defaults; read only under TRPO). ``clip`` and ``vf_coefficient`` are PPO's only.
      policy_distribution: π_θ's action distribution. ``"tanh_normal"`` (default): brax's
        PPO policy, the MLP outputs a mean and a softplus scale (state-dependent), the
        sample is squashed by tanh. ``"gaussian"``: the spec's (§4, GAIL's) policy, the
        MLP outputs the mean and a state-independent log σ parameter sets the scale; the
        sample is clipped to [-1, 1] (the experts' action range) for the env and for D and
        p_ψ, and the log-likelihood is the unclipped sample's.
      policy_init_std: σ at initialisation under ``"gaussian"`` (log σ = log of it).
      policy_std_bounds: ``()`` (none, the spec's) or ``(lo, hi)``, 0 < lo <= hi: under
        ``"gaussian"``, σ is clamped into [lo, hi] wherever the policy is evaluated
        (sampling, likelihoods, KL); ``lo == hi`` fixes σ. ``policy_init_std`` must lie
        in [lo, hi]. The clamp passes no gradient outside [lo, hi], so a bound σ reaches
        is kept. A departure, for the E1
        ablations: an unbounded learned σ collapses, and with an entropy bonus grows
        without limit, because clipped actions do not feel it.
      disc_grad_penalty: γ of an R1 gradient penalty (Mescheder et al. 2018) added to
        D's loss, γ/2 E_πE ‖∇_x f_w(x)‖² on the noised, standardised expert inputs (0:
        none, the method; an E1 ablation, since D outruns the generator). ``d_loss`` logs
        the cross-entropy without it.
      disc_conditioning: ``"none"`` (the method: D_w(s, a) sees no intention) or
        ``"label"``: an oracle diagnostic, conditional GAIL with the skill labels the
        method is never given. D_w(s, a, i) sees the code (appended to its standardised
        input); the generator's pairs carry their episode's code, the expert pairs the
        one-hot of their hidden skill label (``demos.label`` in [0, K), categorical only).
        Intention i is then asked to imitate skill i, and whether the generator can learn
        several target-specific skills from an adversarial reward is separated from
        whether the latent intention finds the skills on its own. Not the method.
        ``"label_separate"``: the same diagnostic with K discriminators that share no
        weights, D_w(s, a, i) = f_{w_i}(s, a), each trained only on the pairs of code i
        (K independent GAILs on D's side; the policy stays one network), to tell the cost
        of sharing D's weights across skills from the cost of sharing π_θ's.
      bc_steps: Adam steps (rate ``lr_policy``, minibatches of ``disc_batch`` pairs) of
        behaviour cloning at ``init``, each pair given a code drawn from the intention
        prior, since the pairs carry no intention; the observation normaliser starts from
        the demonstrations' statistics (0: none, the method; a departure, an E1 option).
        Under ``"gaussian"`` the loss is the log-likelihood of the expert actions (mean
        and σ); under ``"tanh_normal"`` least squares between the mean action tanh(loc)
        and the expert's, the scale left at its start.
      policy_conditioning: how π_θ(a | s, i) takes the intention. ``"input"`` (the
        method): one network, the code appended to its input. ``"separate"``: K policy
        networks that share no weights (each with its own σ), the episode's code selects
        one; V stays one network with the code in its input (categorical only; a
        diagnostic that removes the sharing of π_θ's weights across intentions).
      advantage_normalization: TRPO's standardisation of the GAE advantages: over the
        whole batch (``"batch"``, the method) or within each intention's episodes
        (``"intention"``: every code's advantages get mean 0 and std 1, so an intention
        whose rewards vary less is not drowned by one whose rewards vary more in the
        shared step; categorical, TRPO only; a departure).
    """

    intention: str = "categorical"
    num_intentions: Count = 2
    lambda_i: NonNegative = 1.0
    lambda_h: NonNegative = 0.0
    reward_form: str = "log"
    policy_hidden: tuple[Count, ...] = (100, 100)
    value_hidden: tuple[Count, ...] = (100, 100)
    disc_hidden: tuple[Count, ...] = (100, 100)
    predictor_hidden: tuple[Count, ...] = (100, 100)
    num_envs: Count = 128
    iterations: Count = 3000
    noise_std: NonNegative = 0.5
    noise_anneal: Fraction = 0.8
    noise_adaptive: bool = False
    std_floor: NonNegative = 0.0
    disc_steps: Count = 5
    predictor_steps: Count = 5
    disc_batch: Count = 1024
    lr_disc: Positive = 3e-4
    lr_predictor: Positive = 3e-4
    lr_policy: Positive = 3e-4
    epochs: Count = 10
    minibatches: Count = 32
    clip: Positive = 0.2
    gamma: Fraction = 0.99
    gae_lambda: Fraction = 0.95
    vf_coefficient: Positive = 0.5
    max_grad_norm: Positive = 0.5
    holdout: Fraction = 0.1
    env_reward_weight: NonNegative = 0.0
    reward_normalization: bool = True
    predictor_noise: NonNegative = key_neutral(0.0)
    generator: str = key_neutral("ppo")
    max_kl: Positive = key_neutral(0.01)
    cg_iterations: Count = key_neutral(10)
    cg_damping: Positive = key_neutral(0.1)
    policy_distribution: str = key_neutral("tanh_normal")
    policy_init_std: Positive = key_neutral(1.0)
    policy_std_bounds: tuple[Positive, ...] = key_neutral(())
    disc_grad_penalty: NonNegative = key_neutral(0.0)
    disc_conditioning: str = key_neutral("none")
    predictor_input: str = key_neutral("state_action")
    predictor_labels: Fraction = key_neutral(0.0)
    predictor_label_weight: NonNegative = key_neutral(1.0)
    predictor_generator_weight: NonNegative = key_neutral(1.0)
    bc_steps: NonNegInt = key_neutral(0)
    policy_conditioning: str = key_neutral("input")
    advantage_normalization: str = key_neutral("batch")

    def validate(self) -> "GailConfig":
        check_intention(self.intention, self.num_intentions)
        for name, allowed in (
            ("reward_form", REWARD_FORMS),
            ("generator", GENERATORS),
            ("policy_distribution", POLICY_DISTRIBUTIONS),
            ("predictor_input", PREDICTOR_INPUTS),
            ("disc_conditioning", DISC_CONDITIONINGS),
            ("policy_conditioning", POLICY_CONDITIONINGS),
            ("advantage_normalization", ADVANTAGE_NORMALIZATIONS),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"`{name}` must be one of {allowed}; got {getattr(self, name)!r}.")
        for name in ("policy_hidden", "value_hidden", "disc_hidden", "predictor_hidden"):
            widths = getattr(self, name)
            if not widths or any(int(w) < 1 for w in widths):
                raise ValueError(
                    f"`{name}` must be a non-empty tuple of widths >= 1; got {widths}."
                )
        if int(self.num_envs) % int(self.minibatches):
            raise ValueError(
                f"`minibatches` must divide `num_envs`; got {self.minibatches} and {self.num_envs}."
            )
        if not 0.0 <= float(self.holdout) < 1.0:
            raise ValueError(f"`holdout` must be in [0, 1); got {self.holdout}.")
        if not float(self.policy_init_std) > 0.0:
            raise ValueError(f"`policy_init_std` must be > 0; got {self.policy_init_std}.")
        bounds = tuple(float(b) for b in self.policy_std_bounds)
        if bounds and not (len(bounds) == 2 and 0.0 < bounds[0] <= bounds[1]):
            raise ValueError(
                f"`policy_std_bounds` must be () or (lo, hi) with 0 < lo <= hi; got {bounds}."
            )
        if bounds and not bounds[0] <= float(self.policy_init_std) <= bounds[1]:
            raise ValueError(
                f"`policy_init_std` must lie in `policy_std_bounds` {bounds}; got "
                f"{self.policy_init_std}."
            )
        if self.policy_distribution != "gaussian" and float(self.policy_init_std) != 1.0:
            raise ValueError(
                "`policy_init_std` applies to `policy_distribution='gaussian'` only; got "
                f"{self.policy_init_std} with {self.policy_distribution!r}."
            )
        if bounds and self.policy_distribution != "gaussian":
            raise ValueError(
                "`policy_std_bounds` applies to `policy_distribution='gaussian'` only; got "
                f"{self.policy_distribution!r}."
            )
        for name in (
            "disc_grad_penalty",
            "predictor_noise",
            "predictor_label_weight",
            "predictor_generator_weight",
        ):  # (NaN fails too)
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"`{name}` must be >= 0; got {getattr(self, name)}.")
        if not 0.0 <= float(self.predictor_labels) <= 1.0:
            raise ValueError(
                f"`predictor_labels` must be a share in [0, 1]; got {self.predictor_labels}."
            )
        if float(self.predictor_generator_weight) == 0.0 and not (
            float(self.predictor_labels) > 0.0 and float(self.predictor_label_weight) > 0.0
        ):
            raise ValueError(
                "`predictor_generator_weight` 0 leaves p_ψ nothing to learn: it needs "
                "`predictor_labels` > 0 and `predictor_label_weight` > 0; got "
                f"{self.predictor_labels} and {self.predictor_label_weight}."
            )
        if self.advantage_normalization == "intention" and self.generator != "trpo":
            raise ValueError(
                "`advantage_normalization='intention'` needs `generator='trpo'` (brax's PPO "
                f"loss standardises over the minibatch); got {self.generator!r}."
            )
        for option, on in (
            (f"disc_conditioning={self.disc_conditioning!r}", self.labelled_disc),
            (
                "advantage_normalization='intention'",
                self.advantage_normalization == "intention",
            ),
            ("policy_conditioning='separate'", self.policy_conditioning == "separate"),
            ("predictor_labels > 0", float(self.predictor_labels) > 0.0),
        ):
            if on and self.intention != "categorical":
                raise ValueError(
                    f"`{option}` needs a categorical intention (one code per skill label); "
                    f"got {self.intention!r}."
                )
        if int(self.bc_steps) < 0:
            raise ValueError(f"`bc_steps` must be >= 0; got {self.bc_steps}.")
        return self

    @property
    def code_size(self) -> int:
        return int(self.num_intentions) if self.intention == "categorical" else 1

    @property
    def labelled_disc(self) -> bool:
        """Whether D_w sees the hidden skill labels (``disc_conditioning`` not ``"none"``)."""
        return self.disc_conditioning != "none"

    @property
    def num_modes(self) -> int:
        """K for the positive form's log K offset (1 for a continuous intention)."""
        return int(self.num_intentions) if self.intention == "categorical" else 1


class Demonstrations(NamedTuple):
    """Shuffled expert pairs. ``obs`` [N, d_s] (the env's own observation, no code),
    ``action`` [N, d_a], ``label`` [N] int32: the hidden expert of each pair, which the
    method never sees (it scores segmentation, spec E6); only the diagnostics and
    departures of a label ``disc_conditioning`` and ``predictor_labels`` > 0 read it."""

    obs: jax.Array
    action: jax.Array
    label: jax.Array


class GailBatch(NamedTuple):
    """One iteration's episodes, leaves ``[B, T, …]``: ``obs`` [B, T, d_s + d_c] (the
    policy's input), ``next_obs`` likewise, ``action`` [B, T, d_a] (executed, in the
    control range), ``raw_action`` [B, T, d_a] (the sample: pre-tanh, or unclipped under
    ``"gaussian"``), ``log_prob`` [B, T], ``dist_params`` [B, T, 2 d_a] (loc and raw
    scale; loc and σ under ``"gaussian"``), ``code`` [B, T, d_c], ``env_reward`` [B, T]
    (logged, not learned from)."""

    obs: jax.Array
    next_obs: jax.Array
    action: jax.Array
    raw_action: jax.Array
    log_prob: jax.Array
    dist_params: jax.Array
    code: jax.Array
    env_reward: jax.Array


class GailState(NamedTuple):
    """Learner state: PPO parameters and optimiser, the observation normaliser, D_w and
    p_ψ with their optimisers, the instance-noise σ_n and the iteration counter."""

    policy: Any
    policy_opt: Any
    normalizer: Any
    disc: Any
    disc_opt: Any
    predictor: Any
    predictor_opt: Any
    noise: jax.Array
    iteration: jax.Array


# -- the pieces (spec §3, A3) -------------------------------------------------------------


def intention_log_prob(kind: str, output: jax.Array, code: jax.Array) -> jax.Array:
    """``log p_ψ(i | s, a)`` from the predictor's output and the code.

    Args:
      kind: ``"categorical"``: ``output`` [..., K] logits, ``code`` [..., K] one-hot;
        ``"continuous"``: ``output`` [..., 2] (mean, pre-squash log σ), ``code`` [..., 1].

    Returns:
      [...] log-probabilities (categorical) or log-densities (continuous).
    """
    if kind == "categorical":
        return jnp.sum(code * jax.nn.log_softmax(output, axis=-1), axis=-1)
    if kind != "continuous":
        raise ValueError(f"`kind` must be one of {INTENTION_KINDS}; got {kind!r}.")
    mean, raw = output[..., 0], output[..., 1]
    lo, hi = _LOG_STD_RANGE
    log_std = lo + 0.5 * (hi - lo) * (jnp.tanh(raw) + 1.0)
    z = (code[..., 0] - mean) * jnp.exp(-log_std)
    return -0.5 * z**2 - log_std - 0.5 * math.log(2 * math.pi)


def gail_reward(
    disc_logit: jax.Array,
    log_p: jax.Array,
    lambda_i: float,
    form: str = "log",
    num_modes: int = 1,
) -> jax.Array:
    """The generator reward (7.9), element-wise.

    Args:
      disc_logit: f_w(s, a) [...] (D = σ(f), the probability of "expert").
      log_p: log p_ψ(i | s, a) [...].
      lambda_i: λ_I (0: the GAIL reward ``log D``).
      form: ``"log"``: ``log σ(f) + λ_I log p``; ``"positive"``:
        ``−log(1 − σ(f)) + λ_I (log p + log K)``.
      num_modes: K of the positive form's offset.
    """
    if form == "log":
        return jax.nn.log_sigmoid(disc_logit) + lambda_i * log_p
    if form == "positive":
        return -jax.nn.log_sigmoid(-disc_logit) + lambda_i * (log_p + math.log(num_modes))
    raise ValueError(f"`form` must be one of {REWARD_FORMS}; got {form!r}.")


def standardize_advantages(adv: jax.Array, code: jax.Array | None = None) -> jax.Array:
    """Advantages ``adv`` [B, T] standardised to mean 0 and std 1 over the batch, or, with
    one-hot ``code`` [B, T, K], within each code's entries (a code with no entries is
    left out)."""
    if code is None:
        return (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
    w = code.astype(adv.dtype)
    n = jnp.maximum(jnp.sum(w, axis=(0, 1)), 1.0)  # [K]
    mu = (jnp.sum(w * adv[..., None], axis=(0, 1)) / n)[None, None]  # [1, 1, K]
    var = (jnp.sum(w * jnp.square(adv[..., None] - mu), axis=(0, 1)) / n)[None, None]
    return jnp.sum(w * (adv[..., None] - mu) / (jnp.sqrt(var) + 1e-8), axis=-1)


def generator_update_choice(cfg: GailConfig) -> str:
    """The generator update of ``cfg`` in words, as an experiment's results record it
    (spec §5 item 5: TRPO; PPO is a deviation)."""
    if cfg.generator == "trpo":
        text = (
            f"TRPO (max KL {cfg.max_kl:g}, {cfg.cg_iterations} CG iterations, damping "
            f"{cfg.cg_damping:g}; value by Adam on GAE returns) as the spec has it"
        )
        if cfg.advantage_normalization == "intention":
            text += "; advantages standardised within each intention [departure]"
        return text
    return "PPO (brax.training's loss and GAE) in place of TRPO [deviation]"


def policy_choice(cfg: GailConfig) -> str:
    """π_θ's parameterisation of ``cfg`` in words, as an experiment's results record it
    (spec §4: a Gaussian mean with a state-independent log-std parameter)."""
    if cfg.policy_distribution == "gaussian":
        text = (
            f"Gaussian: MLP mean and a state-independent log σ (σ₀ = {cfg.policy_init_std:g}), "
            "actions clipped to [-1, 1], as the spec has it"
        )
        if cfg.policy_std_bounds:
            lo, hi = (float(b) for b in cfg.policy_std_bounds)
            bound = f"σ fixed at {lo:g}" if lo == hi else f"σ clamped to [{lo:g}, {hi:g}]"
            text += f"; {bound} [departure]"
    else:
        text = (
            "brax's tanh_normal PPO policy: the MLP outputs the mean and a softplus scale "
            "(state-dependent; the spec's log σ is state-independent) [departure]"
        )
    if cfg.policy_conditioning == "separate":
        text += "; one such network per intention, no shared weights [departure]"
    return text


def learner_choice(cfg: GailConfig) -> str:
    """D_w's and p_ψ's inputs, π_θ's start and any penalty on D of ``cfg`` in words, as
    an experiment's results record them (the method: D_w(s, a), p_ψ(i | s, a), π_θ from
    its random initialisation, no penalty)."""
    parts = []
    if cfg.disc_conditioning == "label":
        parts.append(
            "D_w(s, a, i) conditioned on the hidden skill labels (oracle conditional GAIL, "
            "a diagnostic) [departure]"
        )
    elif cfg.disc_conditioning == "label_separate":
        parts.append(
            "D_w(s, a, i) = f_{w_i}(s, a), one discriminator per hidden skill label, no "
            "shared weights (oracle conditional GAIL, a diagnostic) [departure]"
        )
    else:
        parts.append("D_w(s, a), no intention, as the spec has it")
    if int(cfg.bc_steps):
        parts.append(
            f"π_θ started by {int(cfg.bc_steps)} behaviour-cloning steps (codes from the "
            "prior, no labels) [departure]"
        )
    if float(cfg.disc_grad_penalty):
        parts.append(f"R1 penalty γ = {float(cfg.disc_grad_penalty):g} [departure]")
    if cfg.predictor_input == "state":
        parts.append("p_ψ(i | s), states only [departure]")
    if float(cfg.predictor_labels):
        parts.append(
            f"p_ψ also trained on the skill labels of {float(cfg.predictor_labels):.3g} of "
            f"the expert pairs (weight {float(cfg.predictor_label_weight):g}; "
            "semi-supervised) [departure]"
        )
    if float(cfg.predictor_generator_weight) != 1.0:
        parts.append(
            "p_ψ's generator triples weighted "
            f"{float(cfg.predictor_generator_weight):g} (0: a supervised skill classifier) "
            "[departure]"
        )
    return "; ".join(parts)


def noise_schedule(cfg: GailConfig, iteration, noise, held_out_accuracy) -> jax.Array:
    """σ_n for the next iteration: ``σ₀ max(0, 1 − k / (noise_anneal · iterations))`` at
    iteration ``k + 1`` (constant σ₀ when ``noise_anneal`` = 0), or, adaptive, ``noise``
    ×1.1 above a held-out D accuracy of 0.8 and ×0.9 below 0.6."""
    if cfg.noise_adaptive:
        up = jnp.where(held_out_accuracy > 0.8, 1.1, jnp.where(held_out_accuracy < 0.6, 0.9, 1.0))
        return noise * up
    if float(cfg.noise_anneal) == 0.0:
        return jnp.full_like(noise, cfg.noise_std)
    k = (iteration + 1).astype(noise.dtype)
    span = float(cfg.noise_anneal) * float(cfg.iterations)
    return float(cfg.noise_std) * jnp.maximum(0.0, 1.0 - k / span)


# -- networks -----------------------------------------------------------------------------


class GailModel(NamedTuple):
    """The networks as pure functions.

    - ``policy(state, obs [..., d_s + d_c], key, deterministic) -> (action, extras)``
      (brax's inference function: extras ``log_prob``, ``raw_action`` and
      ``distribution_params`` [..., 2 d_a], under ``"gaussian"`` loc and σ concatenated
      where brax has a tuple; a deterministic call returns no extras);
    - ``disc_logit(params, s [..., d_s], a [..., d_a], code=None) -> f_w [...]`` (``code``
      [..., d_c] required under a label ``disc_conditioning``);
    - ``log_p(params, s, a, code [..., d_c]) -> log p_ψ(i | s, a) [...]`` (``a`` unused
      under ``predictor_input="state"``: p_ψ(i | s));
    - ``predict(params, s, a) -> output`` (logits [..., K] or (mean, raw log σ) [..., 2]);
    - ``reward(state, s, a, code) -> r [...]`` (7.9) with the state's D_w and p_ψ;
    - ``networks``: brax's PPONetworks (σ bounded under ``policy_std_bounds``).
    """

    policy: Any
    disc_logit: Any
    log_p: Any
    predict: Any
    reward: Any
    networks: Any


def _allow_promotion(fn):
    """Traces ``fn`` with implicit rank promotion allowed (brax's networks and normaliser
    broadcast [d] against [..., d])."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.numpy_rank_promotion("allow"):
            return fn(*args, **kwargs)

    return wrapped


def _standardizer(demos: Demonstrations, floor: float = 0.0):
    x = jnp.concatenate([demos.obs, demos.action], axis=-1)
    mean, std = jnp.mean(x, axis=0), jnp.std(x, axis=0)
    return mean, jnp.maximum(jnp.where(std > 1e-6, std, 1.0), floor)


def _pick_by_code(stacked: jax.Array, code: jax.Array) -> jax.Array:
    """Row-wise choice among K stacked outputs: ``stacked`` [K, *batch, *event] and a
    one-hot ``code`` [*batch, K] give [*batch, *event] (the output of each row's code)."""
    c = jnp.moveaxis(code.astype(stacked.dtype), -1, 0)  # [K, *batch]
    c = c.reshape(c.shape + (1,) * (stacked.ndim - c.ndim))
    return jnp.sum(stacked * c, axis=0)


def _separate(base, k: int):
    """K copies of brax's policy network ``base`` with stacked weights [K, ...]; the one-hot
    code in the last ``k`` entries of the (raw) observation picks each row's output."""

    def init(key):
        return jax.vmap(base.init)(jax.random.split(key, k))

    def apply(processor_params, params, obs):
        out = jax.vmap(lambda p: base.apply(processor_params, p, obs))(params)  # [K, ..., j]
        return jax.tree.map(lambda o: _pick_by_code(o, obs[..., -k:]), out)

    return brax_networks.FeedForwardNetwork(init=init, apply=apply)


def _build(env: IntentionWrapper, cfg: GailConfig, demos: Demonstrations):
    d_a = int(env.action_size)
    networks = ppo_networks.make_ppo_networks(
        env.observation_size,
        d_a,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=tuple(int(w) for w in cfg.policy_hidden),
        value_hidden_layer_sizes=tuple(int(w) for w in cfg.value_hidden),
        activation=nn.tanh,
        # "tanh_normal": brax's PPO policy, the MLP outputs the mean and a softplus scale
        # of a Gaussian, squashed by tanh. "gaussian" (brax's "normal" with a log-σ
        # parameter): mean from the MLP, a state-independent log σ, no squashing.
        **(
            dict(distribution_type="tanh_normal")
            if cfg.policy_distribution == "tanh_normal"
            else dict(
                distribution_type="normal",
                noise_std_type="log",
                init_noise_std=float(cfg.policy_init_std),
                state_dependent_std=False,
            )
        ),
    )
    if cfg.policy_std_bounds:
        lo, hi = (float(b) for b in cfg.policy_std_bounds)
        base = networks.policy_network

        def bounded_apply(*args):
            loc, scale = base.apply(*args)
            if lo == hi:  # a fixed σ: no gradient reaches the log σ parameter
                return loc, jnp.full_like(scale, lo)
            return loc, jnp.clip(scale, lo, hi)

        networks = networks.replace(
            policy_network=brax_networks.FeedForwardNetwork(init=base.init, apply=bounded_apply)
        )
    if cfg.policy_conditioning == "separate":
        networks = networks.replace(
            policy_network=_separate(networks.policy_network, cfg.code_size)
        )
    make_policy = ppo_networks.make_inference_fn(networks)
    mean, std = _standardizer(demos, float(cfg.std_floor))
    disc_net = MLP(tuple(cfg.disc_hidden), 1, zero_output=False, activation=nn.tanh)
    pred_out = cfg.code_size if cfg.intention == "categorical" else 2
    pred_net = MLP(tuple(cfg.predictor_hidden), pred_out, zero_output=False, activation=nn.tanh)

    def standardize(s, a):
        return (jnp.concatenate([s, a], axis=-1) - mean.astype(s.dtype)) / std.astype(s.dtype)

    def d_apply(params, x, code):
        """f_w on standardised pairs x [..., d_s + d_a], with the codes [..., d_c] under
        label conditioning (ignored otherwise)."""
        if cfg.disc_conditioning == "label_separate":  # params stacked [K, ...]: f_{w_i}
            return _pick_by_code(jax.vmap(lambda p: disc_net.apply(p, x)[..., 0])(params), code)
        if cfg.disc_conditioning == "label":
            x = jnp.concatenate([x, code.astype(x.dtype)], axis=-1)
        return disc_net.apply(params, x)[..., 0]

    def disc_logit(params, s, a, code=None):
        if cfg.labelled_disc and code is None:
            raise ValueError("`code` is required: D_w is conditioned on the intention.")
        return d_apply(params, standardize(s, a), code)

    d_s = int(env.base_size)

    def p_apply(params, x):
        """p_ψ's output on standardised pairs x [..., d_s + d_a] (their states [..., d_s]
        only under ``predictor_input="state"``)."""
        if cfg.predictor_input == "state":
            x = x[..., :d_s]
        return pred_net.apply(params, x)

    def predict(params, s, a):
        return p_apply(params, standardize(s, a))

    def log_p(params, s, a, code):
        return intention_log_prob(cfg.intention, predict(params, s, a), code)

    def policy(state, obs, key, deterministic=False):
        params = (state.normalizer, state.policy.policy, state.policy.value)
        action, extras = make_policy(params, deterministic=deterministic)(obs, key)
        if cfg.policy_distribution == "gaussian":
            # the env, D and p_ψ see the executed action; raw_action keeps the sample;
            # brax's (loc, scale) pair is stored as one [..., 2 d_a] array like tanh_normal's
            action = jnp.clip(action, -1.0, 1.0)
            if "distribution_params" in extras:  # (a deterministic call has no extras)
                extras = {
                    **extras,
                    "distribution_params": jnp.concatenate(extras["distribution_params"], axis=-1),
                }
        return action, extras

    def reward(state, s, a, code):
        return gail_reward(
            disc_logit(state.disc, s, a, code),
            log_p(state.predictor, s, a, code),
            float(cfg.lambda_i),
            cfg.reward_form,
            cfg.num_modes,
        )

    fns = [_allow_promotion(f) for f in (policy, disc_logit, log_p, predict, reward)]
    return GailModel(*fns, networks), d_apply, p_apply, disc_net, pred_net, (mean, std)


def gail_model(env: IntentionWrapper, cfg: GailConfig, demos: Demonstrations) -> GailModel:
    """The networks of :func:`gail_learner` for ``env`` (an :class:`IntentionWrapper`) and
    the standardisation statistics of ``demos`` (the same functions the learner uses)."""
    return _build(env, cfg.validate(), _check_demos(env, demos))[0]


# -- the learner --------------------------------------------------------------------------


def _check_demos(env: IntentionWrapper, demos: Demonstrations) -> Demonstrations:
    if not isinstance(demos, Demonstrations):
        raise ValueError(f"`demos` must be a Demonstrations tuple; got {type(demos).__name__}.")
    check_shape("demos.obs", demos.obs, (None, env.base_size))
    n = demos.obs.shape[0]
    check_shape("demos.action", demos.action, (n, env.action_size))
    check_shape("demos.label", demos.label, (n,))
    if n < 2:
        raise ValueError(f"`demos` must hold at least 2 pairs; got {n}.")
    obs, act = np.asarray(demos.obs), np.asarray(demos.action)
    if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(act))):
        raise ValueError("`demos` must be finite; got NaN or infinite entries.")
    return Demonstrations(
        jnp.asarray(obs, jnp.float32),
        jnp.asarray(act, jnp.float32),
        jnp.asarray(demos.label, jnp.int32),
    )


def gail_learner(
    env: IntentionWrapper,
    cfg: GailConfig,
    demos: Demonstrations,
    horizon: int,
    holdout_seed: int = 0,
) -> tuple[Learner, GailModel]:
    """The imitation learner as ``Learner(init, update, collect)`` and its networks.

    Args:
      env: the task inside an :class:`IntentionWrapper` of ``cfg``'s intention kind; its
        ``step`` must keep ``state.info`` keys (the code lives there).
      cfg: :class:`GailConfig`.
      demos: shuffled expert pairs of the env's own observation (no code) [N, d_s] and the
        action [N, d_a]; a share ``cfg.holdout`` is held out for the D-accuracy diagnostic.
        Their labels [N] enter only under a label ``disc_conditioning`` or
        ``predictor_labels`` > 0.
      horizon: episode length T (fixed, no early termination).
      holdout_seed: seed of the train / held-out split of ``demos``.

    Returns:
      ``(learner, model)``. ``collect(state, key) -> GailBatch``; ``update(state, batch,
      key) -> (state, metrics)`` with metrics (scalars): ``d_loss``, ``d_acc_expert`` and
      ``d_acc_generator`` (held out: expert pairs D never trains on, and this batch's
      pairs before D trains on them), ``d_acc``, ``pred_loss`` (p_ψ's training loss, on
      the noisy inputs when ``predictor_noise`` > 0; the generator triples' part under
      ``predictor_labels``), ``pred_acc`` (this batch's clean
      triples before p_ψ trains on them; accuracy: argmax = i, or |μ − i| < 0.2),
      ``noise``, ``mean_log_d``, ``mean_log_p`` (clean: what the rewards read),
      ``reward``, ``env_return``, the generator update's ``policy_loss``, ``v_loss``,
      ``kl``, ``policy_std`` (and under TRPO ``trpo_step_fraction``, the accepted share
      of the full step, 0 when the line search kept the old policy, and ``trpo_gain``,
      the surrogate's improvement; under ``predictor_labels`` > 0 ``pred_label_loss``,
      the labelled expert pairs' part (unweighted, the last step's minibatch), and
      ``pred_label_acc``, p_ψ's accuracy on the held-out expert pairs' labels before the
      update; with ``holdout`` 0 there are none, and it reads one training pair).
    """
    cfg = cfg.validate()
    if not isinstance(env, IntentionWrapper):
        raise ValueError(f"`env` must be an IntentionWrapper; got {type(env).__name__}.")
    if env.kind != cfg.intention or env.code_size != cfg.code_size:
        raise ValueError(
            f"`env` draws a {env.kind!r} intention with a code of size {env.code_size}; "
            f"`cfg` asks for {cfg.intention!r} with {cfg.code_size}."
        )
    T = int(horizon)
    if T < 1:
        raise ValueError(f"`horizon` must be >= 1; got {horizon!r}.")
    demos = _check_demos(env, demos)
    labelled = cfg.labelled_disc
    semi = float(cfg.predictor_labels) > 0.0  # p_ψ also trains on labelled expert pairs
    if labelled or semi:
        labels = np.asarray(demos.label)
        if labels.min() < 0 or labels.max() >= cfg.code_size:
            option = (
                f"disc_conditioning={cfg.disc_conditioning!r}"
                if labelled
                else "predictor_labels > 0"
            )
            raise ValueError(
                f"`demos.label` must lie in [0, num_intentions) under `{option}`; got "
                f"labels in [{labels.min()}, {labels.max()}] with num_intentions "
                f"{cfg.code_size}."
            )
    model, d_apply, p_apply, disc_net, pred_net, (mean, std) = _build(env, cfg, demos)

    def standardized(x):  # [..., d_s + d_a]
        shape = (1,) * (x.ndim - 1) + mean.shape
        return (x - mean.reshape(shape)) / std.reshape(shape)

    networks = model.networks
    d_s, d_a, d_c = env.base_size, int(env.action_size), cfg.code_size
    B = int(cfg.num_envs)

    n = demos.obs.shape[0]
    perm = np.random.default_rng(holdout_seed).permutation(n)
    n_hold = int(round(float(cfg.holdout) * n))
    hold_idx, train_idx = jnp.asarray(perm[:n_hold]), jnp.asarray(perm[n_hold:])
    expert = standardized(jnp.concatenate([demos.obs, demos.action], axis=-1))
    label_code = jax.nn.one_hot(demos.label, d_c)  # the hidden skill labels as codes

    def split(x):  # [n, ...] -> (training rows, held-out rows; one training row if none)
        train = x[train_idx]
        return train, (x[hold_idx] if n_hold else train[:1])

    # the codes D sees with the expert pairs (label conditioning only: their skill labels)
    expert_code = label_code if labelled else jnp.zeros((n, 0))
    (expert_train, expert_hold), (code_train, code_hold) = split(expert), split(expert_code)
    n_train = expert_train.shape[0]
    # semi-supervised p_ψ: the first share of the (shuffled) training pairs, with labels
    n_lab = int(round(float(cfg.predictor_labels) * n_train))
    if semi and n_lab < 1:
        raise ValueError(
            f"`predictor_labels` {cfg.predictor_labels} labels no pair of the {n_train} "
            "training expert pairs; use a larger share (or 0 for none)."
        )
    label_train, label_hold = split(label_code)
    expert_lab, code_lab = expert_train[:n_lab], label_train[:n_lab]

    dist = networks.parametric_action_distribution
    policy_apply = networks.policy_network.apply
    value_apply = networks.value_network.apply
    ppo_opt = optax.chain(
        optax.clip_by_global_norm(float(cfg.max_grad_norm)), optax.adam(float(cfg.lr_policy))
    )
    disc_opt = optax.adam(float(cfg.lr_disc))
    pred_opt = optax.adam(float(cfg.lr_predictor))

    def prior_codes(key, count):
        """``count`` intention codes [count, d_c] from the prior (uniform)."""
        if cfg.intention == "categorical":
            return jax.nn.one_hot(jax.random.randint(key, (count,), 0, d_c), d_c)
        return jax.random.uniform(key, (count, 1), minval=-1.0, maxval=1.0)

    def behaviour_cloning(policy, normalizer, key):
        """``bc_steps`` Adam steps (PPO's optimiser, a fresh state) cloning a_E from
        (s_E, i), i from the prior; returns the policy parameters and the normaliser
        (``normalizer``, a fresh state) started from the demonstrations.

        ``"gaussian"``: −log π_θ(a_E | s_E, i); σ is one vector for all states, so the
        mean's gradient is a least-squares one. ``"tanh_normal"``: least squares between
        tanh(loc) and a_E; the state-dependent scale is left to GAIL. (A likelihood
        weights each state by 1/σ²(s): with deterministic expert actions σ collapses
        first where the mean fits, and those states then take every step of the shared
        layers; measured, a second code's action stayed near 0 for an expert at 0.9.)"""
        k_norm, k_steps = jax.random.split(key)
        obs_all = jnp.concatenate([demos.obs, prior_codes(k_norm, n)], axis=-1)
        normalizer = running_statistics.update(normalizer, obs_all)
        m = min(int(cfg.disc_batch), n)

        def loss(p, idx, codes):
            obs = jnp.concatenate([demos.obs[idx], codes], axis=-1)
            params = policy_apply(normalizer, p, obs)
            if cfg.policy_distribution == "gaussian":
                return -jnp.mean(dist.log_prob(params, demos.action[idx]))
            loc = jnp.split(params, 2, axis=-1)[0]
            return jnp.mean(jnp.sum(jnp.square(jnp.tanh(loc) - demos.action[idx]), axis=-1))

        def step(carry, k):
            p, o = carry
            k_i, k_c = jax.random.split(k)
            idx = jax.random.randint(k_i, (m,), 0, n)
            value, grads = jax.value_and_grad(loss)(p, idx, prior_codes(k_c, m))
            upd, o = ppo_opt.update(grads, o, p)
            return (optax.apply_updates(p, upd), o), value

        (policy, _), _ = jax.lax.scan(
            step, (policy, ppo_opt.init(policy)), jax.random.split(k_steps, int(cfg.bc_steps))
        )
        return policy, normalizer

    def init(key):
        k_pol, k_val, k_d, k_p = jax.random.split(key, 4)
        params = ppo_losses.PPONetworkParams(
            policy=networks.policy_network.init(k_pol), value=networks.value_network.init(k_val)
        )
        normalizer = running_statistics.init_state(
            specs.Array((env.observation_size,), jnp.dtype("float32"))
        )
        if int(cfg.bc_steps):
            policy, normalizer = behaviour_cloning(
                params.policy, normalizer, jax.random.fold_in(k_pol, 1)
            )
            params = params.replace(policy=policy)
        if cfg.disc_conditioning == "label_separate":  # K discriminators, stacked
            x0 = jnp.zeros((1, d_s + d_a))
            disc = jax.vmap(lambda k: disc_net.init(k, x0))(jax.random.split(k_d, d_c))
        else:
            disc = disc_net.init(k_d, jnp.zeros((1, d_s + d_a + (d_c if labelled else 0))))
        pred_in = d_s if cfg.predictor_input == "state" else d_s + d_a
        pred = pred_net.init(k_p, jnp.zeros((1, pred_in)))
        return GailState(
            policy=params,
            # PPO: Adam over policy and value; TRPO: over the value function only
            policy_opt=ppo_opt.init(params if cfg.generator == "ppo" else params.value),
            normalizer=normalizer,
            disc=disc,
            disc_opt=disc_opt.init(disc),
            predictor=pred,
            predictor_opt=pred_opt.init(pred),
            noise=jnp.asarray(float(cfg.noise_std), jnp.float32),
            iteration=jnp.zeros((), jnp.int32),
        )

    def collect(state, key):
        # (with JAX's partitionable threefry, ``split(key, 3)[1] == fold_in(key, 1)``: these
        # keys are the p_ψ steps' 0 and 1 of ``update`` under the same iteration key, so the
        # resets and p_ψ's first minibatches share random bits; kept, as stored runs
        # depend on the streams)
        k_reset, k_act = jax.random.split(jax.random.fold_in(key, 1))
        env_state = jax.vmap(env.reset)(jax.random.split(k_reset, B))

        def step(es, k):
            obs = es.obs.astype(jnp.float32)
            action, extras = model.policy(state, obs, k)
            nxt = jax.vmap(env.step)(es, action.astype(es.obs.dtype))
            out = (
                obs,
                nxt.obs.astype(jnp.float32),
                action,
                extras["raw_action"],
                extras["log_prob"],
                extras["distribution_params"],
                es.info["intention"].astype(jnp.float32),
                nxt.reward.astype(jnp.float32),
            )
            return nxt, out

        _, out = jax.lax.scan(step, env_state, jax.random.split(k_act, T))
        return GailBatch(*(jnp.swapaxes(x, 0, 1) for x in out))  # [B, T, ...]

    def disc_loss(params, gen, exp, key, sigma, c_gen, c_exp):
        # instance noise on the standardised pairs (not on the codes of label conditioning)
        k_g, k_e = jax.random.split(key)
        f_g = d_apply(params, gen + sigma * jax.random.normal(k_g, gen.shape), c_gen)
        x_e = exp + sigma * jax.random.normal(k_e, exp.shape)
        f_e = d_apply(params, x_e, c_exp)
        # −E_πE log D − E_π log(1 − D)
        loss = -jnp.mean(jax.nn.log_sigmoid(f_e)) - jnp.mean(jax.nn.log_sigmoid(-f_g))
        if float(cfg.disc_grad_penalty) > 0.0:  # R1: γ/2 E_πE ‖∇_x f_w‖² (standardised x)
            grad_x = jax.vmap(jax.grad(lambda x, c: d_apply(params, x, c)))(x_e, c_exp)
            r1 = 0.5 * jnp.mean(jnp.sum(jnp.square(grad_x), axis=-1))
            return loss + float(cfg.disc_grad_penalty) * r1, loss
        return loss, loss

    def pred_loss(params, x, code):
        return -jnp.mean(intention_log_prob(cfg.intention, p_apply(params, x), code))

    def pred_objective(params, x, code, x_lab, c_lab):
        """p_ψ's loss: the generator triples' cross-entropy, plus under ``predictor_labels``
        the weighted one of labelled expert pairs; aux: (generator part, labelled part)."""
        gen_loss = pred_loss(params, x, code)
        if not semi:
            return gen_loss, (gen_loss, jnp.zeros(()))
        lab_loss = pred_loss(params, x_lab, c_lab)
        w_gen, w_lab = float(cfg.predictor_generator_weight), float(cfg.predictor_label_weight)
        return w_gen * gen_loss + w_lab * lab_loss, (gen_loss, lab_loss)

    def pred_accuracy(output, code):
        if cfg.intention == "categorical":
            return jnp.mean(jnp.argmax(output, -1) == jnp.argmax(code, -1))
        return jnp.mean(jnp.abs(output[..., 0] - code[..., 0]) < 0.2)

    n_mb = int(cfg.minibatches)

    def dist_params(stored):
        """brax's distribution parameters from a batch's [..., 2 d_a] array."""
        if cfg.policy_distribution == "gaussian":
            return tuple(jnp.split(stored, 2, axis=-1))
        return stored

    def minibatch_epochs(step_fn, params, opt, data, key):
        """``epochs`` passes over ``data`` (leaves [B, …]) in ``minibatches`` shuffled
        episode minibatches; ``step_fn(params, opt, mb, key) -> (params, opt, metrics)``."""

        def epoch(carry, k):
            params, opt = carry
            k_perm, k_mb = jax.random.split(k)
            perm = jax.random.permutation(k_perm, B)
            mbs = jax.tree.map(lambda x: x[perm].reshape((n_mb, B // n_mb) + x.shape[1:]), data)

            def mb_step(c, xs):
                p, o, m = step_fn(*c, *xs)
                return (p, o), m

            return jax.lax.scan(mb_step, (params, opt), (mbs, jax.random.split(k_mb, n_mb)))

        (params, opt), metrics = jax.lax.scan(
            epoch, (params, opt), jax.random.split(key, int(cfg.epochs))
        )
        return params, opt, metrics

    def ppo_update(state, normalizer, data, key):
        """brax's PPO loss over ``epochs`` × ``minibatches`` (policy and value together)."""

        def loss_fn(params, mb, k):
            return ppo_losses.compute_ppo_loss(
                params,
                normalizer,
                mb,
                k,
                networks,
                entropy_cost=float(cfg.lambda_h),
                discounting=float(cfg.gamma),
                gae_lambda=float(cfg.gae_lambda),
                clipping_epsilon=float(cfg.clip),
                vf_coefficient=float(cfg.vf_coefficient),
            )

        def step(p, o, mb, k):
            (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(p, mb, k)
            upd, o = ppo_opt.update(grads, o, p)
            return optax.apply_updates(p, upd), o, metrics

        params, opt, m = minibatch_epochs(step, state.policy, state.policy_opt, data, key)
        return (
            params,
            opt,
            {
                "policy_loss": jnp.mean(m["policy_loss"]),
                "v_loss": jnp.mean(m["v_loss"]),
                "kl": jnp.mean(m["kl_mean"]),
                "policy_std": jnp.mean(m["policy_dist_mean_std"]),
            },
        )

    def trpo_update(state, normalizer, batch, reward, key):
        """One TRPO step of the policy on GAE advantages of ``reward`` [B, T] (values of
        the current V_φ; the last step ends the episode), then the value fit to the GAE
        returns. The sampling policy's distribution is recomputed under ``normalizer``,
        so the surrogate's ratio is 1 and the KL 0 at the old parameters."""
        k_ent, k_vf = jax.random.split(key)
        obs, raw = batch.obs, batch.raw_action
        old = jax.lax.stop_gradient(policy_apply(normalizer, state.policy.policy, obs))
        old_dist = dist.create_dist(old)
        old_log_prob = dist.log_prob(old, raw)
        values = value_apply(normalizer, state.policy.value, obs)  # [B, T]
        bootstrap = value_apply(normalizer, state.policy.value, batch.next_obs[:, -1])
        termination = jnp.broadcast_to((jnp.arange(T) == T - 1).astype(reward.dtype), (B, T))
        returns, adv = ppo_losses.compute_gae(  # time-major [T, B]
            truncation=jnp.zeros((T, B), reward.dtype),
            termination=termination.T,
            rewards=reward.T,
            values=values.T,
            bootstrap_value=bootstrap,
            lambda_=float(cfg.gae_lambda),
            discount=float(cfg.gamma),
        )
        returns, adv = returns.T, adv.T  # [B, T]
        by_code = cfg.advantage_normalization == "intention"
        adv = standardize_advantages(adv, batch.code if by_code else None)

        def surrogate_at(logits):
            ratio = jnp.exp(dist.log_prob(logits, raw) - old_log_prob)
            out = jnp.mean(ratio * adv)
            if float(cfg.lambda_h) > 0.0:
                out = out + float(cfg.lambda_h) * jnp.mean(dist.entropy(logits, k_ent))
            return out

        def surrogate(p):
            return surrogate_at(policy_apply(normalizer, p, obs))

        def mean_kl(p):
            new = dist.create_dist(policy_apply(normalizer, p, obs))
            return jnp.mean(gaussian_kl(old_dist.loc, old_dist.scale, new.loc, new.scale))

        policy, info = trpo_step(
            surrogate,
            mean_kl,
            state.policy.policy,
            max_kl=float(cfg.max_kl),
            cg_iterations=int(cfg.cg_iterations),
            damping=float(cfg.cg_damping),
        )

        def v_loss(v, mb):
            pred = value_apply(normalizer, v, mb[0])
            return 0.5 * jnp.mean(jnp.square(pred - mb[1]))

        def v_step(v, o, mb, k):
            loss, grads = jax.value_and_grad(v_loss)(v, mb)
            upd, o = ppo_opt.update(grads, o, v)
            return optax.apply_updates(v, upd), o, loss

        value, opt, losses = minibatch_epochs(
            v_step, state.policy.value, state.policy_opt, (obs, returns), k_vf
        )
        new_logits = policy_apply(normalizer, policy, obs)  # one pass for both metrics
        scale = dist.create_dist(new_logits).scale
        params = ppo_losses.PPONetworkParams(policy=policy, value=value)
        return (
            params,
            opt,
            {
                "policy_loss": -surrogate_at(new_logits),
                "v_loss": jnp.mean(losses),
                "kl": info.kl,
                "policy_std": jnp.mean(scale),
                "trpo_step_fraction": info.step_fraction,
                "trpo_gain": info.gain,
            },
        )

    def update(state, batch, key):
        check_shape("batch.obs", batch.obs, (B, T, d_s + d_c))
        check_shape("batch.action", batch.action, (B, T, d_a))
        k_d, k_p, k_ppo = jax.random.split(key, 3)
        s = batch.obs[..., :d_s].reshape(B * T, d_s)
        a = batch.action.reshape(B * T, d_a)
        code = batch.code.reshape(B * T, d_c)
        gen = standardized(jnp.concatenate([s, a], axis=-1))
        exp_hold = expert_hold

        # held-out diagnostics, before D and p_ψ see this batch
        c_gen = code if labelled else code[:, :0]
        acc_e = jnp.mean(d_apply(state.disc, exp_hold, code_hold) > 0)
        acc_g = jnp.mean(d_apply(state.disc, gen, c_gen) < 0)
        pred_acc = pred_accuracy(p_apply(state.predictor, gen), code)

        # 2. discriminator
        m = min(int(cfg.disc_batch), B * T)

        def d_step(carry, k):
            params, opt = carry
            k_g, k_e, k_n = jax.random.split(k, 3)
            i_g = jax.random.choice(k_g, B * T, (m,), replace=False)
            i_e = jax.random.randint(k_e, (m,), 0, n_train)
            (_, loss), grads = jax.value_and_grad(disc_loss, has_aux=True)(
                params, gen[i_g], expert_train[i_e], k_n, state.noise, c_gen[i_g], code_train[i_e]
            )
            upd, opt = disc_opt.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), loss

        (disc, d_opt), d_losses = jax.lax.scan(
            d_step, (state.disc, state.disc_opt), jax.random.split(k_d, int(cfg.disc_steps))
        )

        # 3. intention predictor (instance noise σ_p, default none; labelled expert pairs
        # under predictor_labels)
        def p_step(carry, k):
            params, opt = carry
            idx = jax.random.choice(k, B * T, (m,), replace=False)
            x = gen[idx]
            x_lab, c_lab = expert_lab[:0], code_lab[:0]
            if semi:  # (none: the earlier key stream)
                i_l = jax.random.randint(jax.random.fold_in(k, 2), (m,), 0, n_lab)
                x_lab, c_lab = expert_lab[i_l], code_lab[i_l]
            sigma = float(cfg.predictor_noise)
            if sigma > 0.0:  # (σ_p = 0 keeps the earlier key stream)
                noisy = lambda x, tag: (
                    x
                    + sigma
                    * jax.random.normal(  # noqa: E731
                        jax.random.fold_in(k, tag), x.shape, x.dtype
                    )
                )
                x = noisy(x, 1)
                x_lab = noisy(x_lab, 3) if semi else x_lab
            (_, losses), grads = jax.value_and_grad(pred_objective, has_aux=True)(
                params, x, code[idx], x_lab, c_lab
            )
            upd, opt = pred_opt.update(grads, opt, params)
            return (optax.apply_updates(params, upd), opt), losses

        (pred, p_opt), (p_losses, p_label_losses) = jax.lax.scan(
            p_step,
            (state.predictor, state.predictor_opt),
            jax.random.split(k_p, int(cfg.predictor_steps)),
        )

        # 4. rewards from the updated networks, no noise
        f = d_apply(disc, gen, c_gen)
        log_p = intention_log_prob(cfg.intention, p_apply(pred, gen), code)
        reward = gail_reward(f, log_p, float(cfg.lambda_i), cfg.reward_form, cfg.num_modes)
        reward = reward.reshape(B, T) + float(cfg.env_reward_weight) * batch.env_reward
        ppo_reward = reward
        if cfg.reward_normalization:
            ppo_reward = (reward - jnp.mean(reward)) / (jnp.std(reward) + 1e-8)

        # 5. the generator's update: finite horizon, the last step ends the episode
        normalizer = running_statistics.update(state.normalizer, batch.obs)
        if cfg.generator == "trpo":
            params, opt, gen_metrics = trpo_update(state, normalizer, batch, ppo_reward, k_ppo)
        else:
            last = (jnp.arange(T) == T - 1).astype(reward.dtype)
            data = brax_types.Transition(
                observation=batch.obs,
                action=batch.action,
                reward=ppo_reward,
                discount=jnp.broadcast_to(1.0 - last, (B, T)),
                next_observation=batch.next_obs,
                extras={
                    "policy_extras": {
                        "log_prob": batch.log_prob,
                        "raw_action": batch.raw_action,
                        "distribution_params": dist_params(batch.dist_params),
                    },
                    "state_extras": {"truncation": jnp.zeros((B, T), reward.dtype)},
                },
            )
            params, opt, gen_metrics = ppo_update(state, normalizer, data, k_ppo)

        acc_d = 0.5 * (acc_e + acc_g)
        noise = noise_schedule(cfg, state.iteration, state.noise, acc_d)
        new = GailState(
            policy=params,
            policy_opt=opt,
            normalizer=normalizer,
            disc=disc,
            disc_opt=d_opt,
            predictor=pred,
            predictor_opt=p_opt,
            noise=noise.astype(jnp.float32),
            iteration=state.iteration + 1,
        )
        metrics = {
            "d_loss": d_losses[-1],
            "d_acc_expert": acc_e,
            "d_acc_generator": acc_g,
            "d_acc": acc_d,
            "pred_loss": p_losses[-1],
            "pred_acc": pred_acc,
            "noise": state.noise,
            "mean_log_d": jnp.mean(jax.nn.log_sigmoid(f)),
            "mean_log_p": jnp.mean(log_p),
            "reward": jnp.mean(reward),
            "env_return": jnp.mean(jnp.sum(batch.env_reward, axis=1)),
            **gen_metrics,
        }
        if semi:  # p_ψ against the held-out expert pairs' labels (before this update)
            metrics["pred_label_loss"] = p_label_losses[-1]
            metrics["pred_label_acc"] = pred_accuracy(
                p_apply(state.predictor, exp_hold), label_hold
            )
        return new, metrics

    return (
        Learner(_allow_promotion(init), _allow_promotion(update), _allow_promotion(collect)),
        model,
    )
