"""The regrasping study (dissertation ch. 5, spec §5 S1–S5 and §7 E1–E6).

Per seed and training object (cylinder, box, ball) one unit runs

- **S1** stability prediction: ``s1.grasps`` labelled random grasps → ST-HMP (K-SVD
  dictionary and PCA refitted inside every fold) → linear SVM, 5-fold CV; then the
  dictionary, PCA (5 whitened components) and the SVM refitted on all grasps;
- **S2** REPS on the 30 weights of the linear regrasp policy, ``s2.samples`` regrasp
  samples per update, up to 3 regrasps per predicted failure, rewards 0 / 0.5 / 1, through
  :meth:`perceptjax.io.experiment.Experiment.train` (checkpointed after every update);
- **S3** evaluation of the final policy on ``s3.trials`` random grasps, with up to 3
  regrasps, beside the two controls of E4 (zero-adjustment retry, features of a randomly
  permuted grasp), and the collection of ground-truth-failed grasps for S4.

Per seed one unit then runs **S4** (one pooled dictionary, 20 whitened PCA components of
the transfer inputs, the 546-parameter network by Levenberg–Marquardt on the linear
policies' mean corrections) and **S5** (the combined policy with one regrasp on each
training object and on the novel object, whose predictor is pooled over the three
training objects).

Departures, each for a stated reason (the rest follows the spec's choices):

- put-down: after a predicted failure the object is returned to its pose before the failed
  grasp rather than lowered and released (the bowls of the real setup do the same); the
  regrasp then starts from that pose, with the adjustment applied to the failed grasp;
- the default scale shakes one repetition of the 6-axis pattern (2.7 s, not 8.1 s), and
  the grip is calibrated for it; ``regrasping_paper`` shakes three.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from perceptjax.control import reps
from perceptjax.core.checks import Count, NonNegInt, Positive, Range
from perceptjax.core.learner import Learner, iteration
from perceptjax.envs import tactile as env
from perceptjax.io.experiment import unit_key
from perceptjax.io.results import format_table
from perceptjax.learning import regrasp as rg
from perceptjax.learning import sthmp

TRAINING_OBJECTS = ("cylinder", "box", "ball")
BLOCK = 32  # sequences per ST-HMP call
DEG = np.pi / 180.0


# --------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class ObjectCalibration:
    """Grip and friction of one object (calibrated for a 35–60 % random-grasp success)."""

    grip_torque: Positive = 0.6
    friction: Annotated[float, Range(ge=0.1, le=2.0)] = 0.7
    mass_scale: Positive = 1.0


@dataclass(frozen=True)
class SceneConfig:
    """The simulated scene shared by all objects (spec §5)."""

    shake_repeats: Count = 1
    threads: Count = 2
    chunk: Count = 64
    cylinder: ObjectCalibration = field(default_factory=lambda: ObjectCalibration(1.0, 0.8))
    box: ObjectCalibration = field(default_factory=lambda: ObjectCalibration(0.6, 0.7))
    ball: ObjectCalibration = field(default_factory=lambda: ObjectCalibration(0.4, 0.7))
    novel: ObjectCalibration = field(default_factory=lambda: ObjectCalibration(0.6, 0.7))
    placement_translation: Positive = 0.003
    placement_yaw_deg: Positive = 5.0
    execution_translation: Positive = 0.002
    execution_rotation_deg: Positive = 1.0

    def hand(self, name: str) -> env.HandConfig:
        c: ObjectCalibration = getattr(self, name)
        return env.HandConfig(
            friction=c.friction,
            grip_torque=c.grip_torque,
            mass_scale=c.mass_scale,
            shake_repeats=self.shake_repeats,
        )


@dataclass(frozen=True)
class FeatureConfig:
    """ST-HMP settings (spec §6 item 2)."""

    num_atoms: Count = 100
    sparsity: Count = 4
    ksvd_iterations: Count = 10
    max_patches: Count = 20_000
    spatial_levels: tuple[Count, ...] = (1, 2, 3)
    temporal_levels: tuple[Count, ...] = (1, 2, 4, 8, 16)
    pca_components: Count = 5

    def sthmp(self) -> sthmp.STHMPConfig:
        return sthmp.STHMPConfig(
            num_atoms=self.num_atoms,
            sparsity=self.sparsity,
            spatial_levels=tuple(self.spatial_levels),
            temporal_levels=tuple(self.temporal_levels),
            ksvd_iterations=self.ksvd_iterations,
            max_patches=self.max_patches,
        )


@dataclass(frozen=True)
class S1Config:
    """Stability prediction: ``grasps`` labelled random grasps per object, ``folds``-fold CV."""

    grasps: Count = 150
    folds: Count = 5


@dataclass(frozen=True)
class S2Config:
    """REPS: ``samples`` regrasp samples per update, at most ``updates`` updates, stop when
    the mean reward changes by < ``tolerance`` over 2 updates (spec S2)."""

    samples: Count = 40
    updates: Count = 6
    epsilon: Positive = 0.5
    regularization: Positive = 1e-4
    max_regrasps: Count = 3
    tolerance: Positive = 0.02
    batch: Count = 32


@dataclass(frozen=True)
class S3Config:
    """Evaluation: ``trials`` random grasps, up to ``max_regrasps`` regrasps."""

    trials: Count = 40
    max_regrasps: Count = 3


@dataclass(frozen=True)
class TransferConfig:
    """S4–S5: the transfer set (``fraction`` of 1380 / 1035 / 936 failed grasps), the
    network (``hidden`` tanh units), its PCA inputs and the evaluation."""

    fraction: Annotated[float, Range(gt=0, le=1)] = 0.1
    counts: tuple[Count, ...] = (1380, 1035, 936)
    pca_components: Count = 20
    hidden: Count = 20
    trials: Count = 40
    architecture_search: bool = False
    max_epochs: Count = 1000
    patience: Count = 6


@dataclass(frozen=True)
class RegraspStudyConfig:
    """``configs/regrasping/regrasping.yaml``."""

    seeds: tuple[NonNegInt, ...] = (0,)
    objects: tuple[str, ...] = TRAINING_OBJECTS
    scene: SceneConfig = field(default_factory=SceneConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    s1: S1Config = field(default_factory=S1Config)
    s2: S2Config = field(default_factory=S2Config)
    s3: S3Config = field(default_factory=S3Config)
    transfer: TransferConfig = field(default_factory=TransferConfig)
    sensor_noise: Positive = 0.02
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> None:
        for o in self.objects:
            if o not in TRAINING_OBJECTS:
                raise ValueError(f"`objects` entries must be in {TRAINING_OBJECTS}, got {o!r}")
        if len(set(self.objects)) != len(self.objects):
            raise ValueError(f"`objects` must not repeat, got {self.objects}")
        if len(self.transfer.counts) != len(TRAINING_OBJECTS):
            raise ValueError(
                f"`transfer.counts` needs one count per training object, got {self.transfer.counts}"
            )


# --------------------------------------------------------------------------- the world
_FIELDS = ("obj", "pos", "rot", "frames", "touched", "held", "shaken")


class Grasps:
    """Executed grasps of ``B`` trials.

    Attributes:
      obj: [B, 3] object poses (x, y, yaw); pos: [B, 3], rot: [B, 3, 3] grasp poses;
      frames: [B, 130, 3, 19] electrode frames; touched: [B] some finger touched;
      held: [B] survived shaking (valid where ``shaken``); shaken: [B];
      state: the simulator's decision-time batch (for shaking later).
    """

    def __init__(self, obj, pos, rot, frames, touched, held, shaken, state):
        self.obj, self.pos, self.rot, self.frames = obj, pos, rot, frames
        self.touched, self.held, self.shaken, self.state = touched, held, shaken, state

    def take(self, idx) -> Grasps:
        idx = np.asarray(idx)
        return Grasps(
            *(np.asarray(getattr(self, k))[idx] for k in _FIELDS),
            env.GraspBatch(*(np.asarray(a)[idx] for a in self.state)),
        )

    @staticmethod
    def concat(parts) -> Grasps:
        return Grasps(
            *(np.concatenate([getattr(p, k) for p in parts]) for k in _FIELDS),
            env.GraspBatch(
                *(np.concatenate(a) for a in zip(*(p.state for p in parts), strict=True))
            ),
        )


class World:
    """Trials of one object: random grasps, regrasps, tactile frames, ground truth."""

    def __init__(self, name: str, cfg: RegraspStudyConfig):
        self.name, self.cfg = name, cfg
        self.sim = env.GraspSimulator(
            name, cfg.scene.hand(name), threads=cfg.scene.threads, chunk=cfg.scene.chunk
        )
        self.sensor = env.TactileSensor(noise=cfg.sensor_noise)
        self.nominal = env.nominal_grasp(name)

    def object_poses(self, rng, n):
        s = self.cfg.scene
        return np.c_[
            rng.normal(0, s.placement_translation, (n, 2)),
            rng.normal(0, s.placement_yaw_deg * DEG, n),
        ]

    def random_poses(self, rng, n):
        p0, r0 = self.nominal
        noise = env.sample_grasp_noise(rng, n)
        return env.adjust_pose(np.tile(p0, (n, 1)), np.tile(r0, (n, 1, 1)), noise)

    def grasp(self, rng, obj, pos, rot) -> Grasps:
        """The grasp phase (up to the predictor's decision); nothing shaken yet."""
        batch = self.sim.grasp(obj, pos, rot)
        frames = env.electrode_frames(batch.touch, rng, self.sim.dt, self.sensor)
        b = len(obj)
        state = batch._replace(touch=np.zeros((b, 0)))  # the raw window is not kept
        return Grasps(
            obj,
            pos,
            rot,
            frames.astype(np.float32),
            batch.touched,
            np.zeros(b, bool),
            np.zeros(b, bool),
            state,
        )

    def shake(self, g: Grasps, mask=None) -> None:
        """Shakes the trials ``mask`` [B] (default all) of ``g`` in place: sets ``held``."""
        idx = np.arange(len(g.obj)) if mask is None else np.where(mask)[0]
        idx = idx[~g.shaken[idx]]
        if idx.size:
            sub = env.GraspBatch(*(np.asarray(a)[idx] for a in g.state))
            g.held[idx] = self.sim.shake(sub).held
            g.shaken[idx] = True

    def random_grasps(self, rng, n, shake=True) -> Grasps:
        """``n`` random grasps that touch the object (untouched ones are resampled)."""
        parts, got = [], 0
        while got < n:
            m = max(8, int(1.15 * (n - got)) + 2)
            pos, rot = self.random_poses(rng, m)
            g = self.grasp(rng, self.object_poses(rng, m), pos, rot)
            keep = np.where(g.touched)[0][: n - got]
            parts.append(g.take(keep))
            got += len(keep)
        g = Grasps.concat(parts)
        if shake:
            self.shake(g)
        return g

    def regrasp(self, rng, failed: Grasps, delta) -> Grasps:
        """Regrasps from ``failed``: the object back at its pose, the adjustment ``delta``
        [B, 6] (clipped, plus 2 mm / 1° execution noise) applied to the failed grasp."""
        s = self.cfg.scene
        delta = np.asarray(rg.clip_adjustment(jnp.asarray(delta)), dtype=float)
        n = len(delta)
        delta = (
            delta
            + np.c_[
                rng.normal(0, s.execution_translation, (n, 3)),
                rng.normal(0, s.execution_rotation_deg * DEG, (n, 3)),
            ]
        )
        pos, rot = env.adjust_pose(failed.pos, failed.rot, delta)
        return self.grasp(rng, failed.obj, pos, rot)


# --------------------------------------------------------------------------- features
class Featurizer:
    """Electrode frames → ST-HMP descriptors with one dictionary ``D`` [9, M]."""

    def __init__(self, D, cfg: FeatureConfig):
        self.D, self.cfg, self.st = jnp.asarray(D), cfg, cfg.sthmp()

    @staticmethod
    def fit(key, frames, cfg: FeatureConfig) -> Featurizer:
        images = sthmp.tactile_image(jnp.asarray(frames))
        return Featurizer(sthmp.fit_dictionary(key, images, cfg.sthmp()).dictionary, cfg)

    def __call__(self, frames) -> np.ndarray:
        if len(frames) == 0:
            return np.zeros((0, sthmp.descriptor_size(self.st)))
        # fixed blocks of `BLOCK` sequences (the last one padded): one compilation
        frames = np.asarray(frames)
        n = len(frames)
        pad = (-n) % BLOCK
        frames = np.concatenate([frames, np.zeros((pad, *frames.shape[1:]), frames.dtype)])
        out = []
        for i in range(0, len(frames), BLOCK):
            images = sthmp.tactile_image(jnp.asarray(frames[i : i + BLOCK]))
            out.append(np.asarray(sthmp.sthmp_batch(self.D, images, self.st)))
        return np.concatenate(out)[:n]


class LinearPredictor:
    """A fitted linear SVM as arrays: "stable" iff ``w · F / scale + b ≥ 0``."""

    def __init__(self, w, b, scale):
        self.w, self.b, self.scale = np.asarray(w), float(b), float(scale)

    @staticmethod
    def fit(features, labels, seed=0) -> LinearPredictor:
        labels = np.asarray(labels).astype(int)
        if len(np.unique(labels)) < 2:  # one class: predict it
            return LinearPredictor(np.zeros(features.shape[1]), 1.0 if labels[0] else -1.0, 1.0)
        p = rg.fit_stability_predictor(features, labels, seed=seed)
        return LinearPredictor(p.svm.coef_.ravel(), p.svm.intercept_[0], p.scale)

    def __call__(self, features) -> np.ndarray:
        return (np.asarray(features) / self.scale) @ self.w + self.b >= 0.0

    def arrays(self, prefix="svm") -> dict:
        return {
            f"{prefix}_w": self.w,
            f"{prefix}_b": np.asarray(self.b),
            f"{prefix}_scale": np.asarray(self.scale),
        }


class Pipeline:
    """Per-object perception from a finished S1: features, predictor, policy inputs φ."""

    def __init__(self, s1: dict, cfg: FeatureConfig):
        self.features = Featurizer(s1["D"], cfg)
        self.predict = LinearPredictor(s1["svm_w"], s1["svm_b"], s1["svm_scale"])
        self.pca = rg.PCA(
            jnp.asarray(s1["pca_mean"]),
            jnp.asarray(s1["pca_components"]),
            jnp.asarray(s1["pca_scale"]),
        )

    def phi(self, F) -> np.ndarray:
        return np.asarray(rg.pca_transform(self.pca, jnp.asarray(F)))


# --------------------------------------------------------------------------- S1
def s1_stability(cfg: RegraspStudyConfig, world: World, key, rng) -> dict:
    """Labelled random grasps → CV accuracy (dictionary refitted per fold) → the final
    dictionary, SVM and PCA fitted on all of them."""
    g = world.random_grasps(rng, cfg.s1.grasps)
    labels = g.held.astype(int)
    k_cv, k_fin = jax.random.split(key)
    fold_keys = iter(jax.random.split(k_cv, cfg.s1.folds))

    def featurize(train_raw, test_raw):
        fz = Featurizer.fit(next(fold_keys), train_raw, cfg.features)
        return fz(train_raw), fz(test_raw)

    counts = np.bincount(labels, minlength=2)
    if counts.min() >= cfg.s1.folds:
        cv = rg.cross_validate_predictor(
            g.frames,
            labels,
            folds=cfg.s1.folds,
            seed=int(rng.integers(1 << 30)),
            featurize=featurize,
        )
        cv_out = {
            "fold_accuracy": np.asarray(cv.fold_accuracy),
            "accuracy": np.asarray(cv.accuracy),
            "majority_rate": np.asarray(cv.majority_rate),
            "confusion": np.asarray(cv.confusion),
        }
    else:  # (nearly) one class: the accuracy is the majority rate
        rate = counts.max() / counts.sum()
        cv_out = {
            "fold_accuracy": np.full(cfg.s1.folds, rate),
            "accuracy": np.asarray(rate),
            "majority_rate": np.asarray(rate),
            "confusion": np.zeros((2, 2)),
        }
    fz = Featurizer.fit(k_fin, g.frames, cfg.features)
    F = fz(g.frames)
    pred = LinearPredictor.fit(F, labels)
    pca = rg.fit_pca(jnp.asarray(F), cfg.features.pca_components)
    return {
        **{f"cv_{k}": v for k, v in cv_out.items()},
        "success_rate": np.asarray(labels.mean()),
        "train_accuracy": np.asarray((pred(F) == labels.astype(bool)).mean()),
        "D": np.asarray(fz.D),
        **pred.arrays(),
        "pca_mean": np.asarray(pca.mean),
        "pca_components": np.asarray(pca.components),
        "pca_scale": np.asarray(pca.scale),
        "frames": g.frames,
        "labels": labels,
    }


# --------------------------------------------------------------------------- regrasping
def regrasp_trials(
    world: World,
    pipe: Pipeline,
    rng,
    initial: Grasps,
    policy,
    max_regrasps,
    shake_failures: bool,
    F0=None,
) -> list[dict]:
    """Regrasps each initial grasp predicted to fail, up to ``max_regrasps`` times, with
    ``policy(phi [b, n], F [b, D], trials [b]) -> (delta [b, 6], theta [b, d] | None)`` on
    the features of the most recent failed grasp. A regrasp predicted successful ends its
    sequence and is shaken (reward 0.5 / 1); one predicted to fail gets reward 0 and, with
    ``shake_failures``, is shaken too (for the evaluation's last-grasp truth). ``F0``: the
    initial grasps' features, when the caller has them already.

    Returns per regrasp round: ``trials`` [b] (indices into ``initial``), ``predicted``,
    ``held``, ``reward``, ``theta``, and the grasps themselves (``grasps``).
    """
    F = pipe.features(initial.frames) if F0 is None else F0
    current = initial
    active = np.where(~np.asarray(pipe.predict(F), bool))[0]
    rounds = []
    for _ in range(max_regrasps):
        if active.size == 0:
            break
        failed = current.take(active)
        delta, theta = policy(pipe.phi(F[active]), F[active], active)
        g = world.regrasp(rng, failed, delta)
        Fk = pipe.features(g.frames)
        ok = np.asarray(pipe.predict(Fk), bool)
        world.shake(g, ok | shake_failures)
        reward = np.where(ok, np.where(g.held, 1.0, 0.5), 0.0)
        rounds.append(
            dict(
                trials=active,
                predicted=ok,
                held=g.held.copy(),
                reward=reward,
                theta=theta,
                grasps=g,
            )
        )
        current = _replace(current, active, g)
        F = F.copy()
        F[active] = Fk
        active = active[~ok]
    return rounds


def _replace(base: Grasps, idx, new: Grasps) -> Grasps:
    """A copy of ``base`` whose trials ``idx`` are those of ``new``."""
    out = base.take(np.arange(len(base.obj)))
    for k in _FIELDS:
        getattr(out, k)[idx] = getattr(new, k)
    fields = []
    for a, b in zip(out.state, new.state, strict=True):
        a = np.array(a)
        a[idx] = b
        fields.append(a)
    out.state = env.GraspBatch(*fields)
    return out


def linear_policy(state: reps.REPSState, key, sample: bool = True):
    """``policy(phi, F, trials)`` of the linear regrasp policy: θ ~ N(μ, Σ) per regrasp
    (``sample``) or θ = μ."""
    counter = iter(range(1 << 30))

    def policy(phi, F, trials):
        n = len(phi)
        if sample:
            k = jax.random.fold_in(key, next(counter))
            theta = np.asarray(reps.sample_parameters(state, k, n))
        else:
            theta = np.tile(np.asarray(state.mu), (n, 1))
        return _adjust(theta, phi), theta

    return policy


def _adjust(theta, phi) -> np.ndarray:
    return np.asarray(jax.vmap(rg.linear_adjustment)(jnp.asarray(theta), jnp.asarray(phi)))


# --------------------------------------------------------------------------- S2
def reps_collect(world: World, pipe: Pipeline, s2: S2Config, seed: int):
    """``collect(state, key) -> (theta [N, 30], reward [N])``: random grasps until
    ``s2.samples`` regrasp samples (each regrasp of a predicted failure is one sample)."""

    def collect(state, key):
        rng = np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel().tolist() + [seed])
        thetas, rewards = [], []
        while sum(len(r) for r in rewards) < s2.samples:
            initial = world.random_grasps(rng, s2.batch, shake=False)
            for r in regrasp_trials(
                world,
                pipe,
                rng,
                initial,
                linear_policy(state, key),
                s2.max_regrasps,
                shake_failures=False,
            ):
                thetas.append(r["theta"])
                rewards.append(r["reward"])
                key = jax.random.fold_in(key, 1)
        theta = np.concatenate(thetas)[: s2.samples]
        reward = np.concatenate(rewards)[: s2.samples]
        return jnp.asarray(theta), jnp.asarray(reward)

    return collect


def s2_reps(cfg: RegraspStudyConfig, world: World, pipe: Pipeline, exp, name, key):
    """REPS over the linear policy's 30 weights, one checkpointed update per iteration."""
    n = cfg.features.pca_components
    cov0 = rg.initial_policy_cov(n)
    learner = reps.reps_learner(jnp.zeros(6 * n), cov0, cfg.s2.epsilon, cfg.s2.regularization)
    collect = reps_collect(world, pipe, cfg.s2, int(jax.random.randint(key, (), 0, 1 << 30)))
    step = iteration(Learner(learner.init, jax.jit(learner.update), collect))
    state, history = exp.train(
        name,
        step,
        learner.init(key),
        key,
        cfg.s2.updates,
        describe=lambda it, rec: f"mean reward {float(rec['mean_reward']):.3f}",
    )
    return state, history


# --------------------------------------------------------------------------- S3
def evaluate(world: World, pipe: Pipeline, rng, initial: Grasps, policy, max_regrasps, F0=None):
    """Success after 0..``max_regrasps`` regrasps (spec §6 item 11): the truth of the last
    executed grasp within the first ``k`` regrasps. ``initial`` must be shaken."""
    F0 = pipe.features(initial.frames) if F0 is None else F0
    rounds = regrasp_trials(
        world, pipe, rng, initial, policy, max_regrasps, shake_failures=True, F0=F0
    )
    last = initial.held.copy()
    success = [last.mean()]
    for k in range(max_regrasps):
        if k < len(rounds):
            last = last.copy()
            last[rounds[k]["trials"]] = rounds[k]["held"]
        success.append(last.mean())
    predicted_ok = pipe.predict(F0)
    return {
        "success": np.asarray(success),
        "regrasped": np.asarray(
            [len(r["trials"]) for r in rounds] + [0] * (max_regrasps - len(rounds))
        ),
        "initial_predicted_and_held": np.asarray((predicted_ok & initial.held).mean()),
        "successes": np.asarray(np.round(np.asarray(success) * len(last)).astype(int)),
        "trials": np.asarray(len(last)),
    }


def _rng(*ints) -> np.random.Generator:
    return np.random.default_rng([int(i) for i in ints])


def zero_policy(phi, F, trials):
    """The E4 control: retry the failed grasp (execution noise only)."""
    return np.zeros((len(phi), 6)), None


# --------------------------------------------------------------------------- units
def object_unit(cfg: RegraspStudyConfig, seed: int, obj: str, exp) -> dict:
    """S1, S2, S3 (with the E4 controls) and the S4 transfer inputs of one object."""
    i = TRAINING_OBJECTS.index(obj)
    world = World(obj, cfg)
    key = jax.random.fold_in(jax.random.key(seed), i)
    k1, k2, k3 = jax.random.split(key, 3)
    s1 = s1_stability(cfg, world, k1, _rng(seed, i, 1))
    pipe = Pipeline(s1, cfg.features)
    # the REPS state is only valid with this S1's features: its digest is in the key
    digest = {
        k: float(np.asarray(s1[k], np.float64).sum()) for k in ("D", "svm_w", "pca_components")
    }
    name = unit_key(
        f"reps_s{seed}_{obj}", cfg.scene, cfg.features, cfg.s1, cfg.s2, cfg.sensor_noise, digest
    )
    state, hist = s2_reps(cfg, world, pipe, exp, name, k2)
    # S3: one set of shaken random grasps shared by the policy and the two controls
    rng = _rng(seed, i, 3)
    initial = world.random_grasps(rng, cfg.s3.trials)
    F_init = pipe.features(initial.frames)  # shared by the policy and both controls
    ev = evaluate(
        world, pipe, rng, initial, linear_policy(state, k3), cfg.s3.max_regrasps, F0=F_init
    )
    zero = evaluate(world, pipe, rng, initial, zero_policy, 1, F0=F_init)
    perm = rng.permutation(len(initial.obj))
    pol = linear_policy(state, jax.random.fold_in(k3, 7))

    def permuted(phi, F, trials):  # features of a randomly permuted grasp
        return pol(pipe.phi(F_init[perm[trials]]), F, trials)

    shuffled = evaluate(world, pipe, rng, initial, permuted, 1, F0=F_init)
    # S4 inputs: ground-truth-failed random grasps, labelled with the policy's mean output
    need = int(round(cfg.transfer.fraction * cfg.transfer.counts[i]))
    failed = [s1["frames"][s1["labels"] == 0]]
    extra = _rng(seed, i, 4)
    while sum(len(f) for f in failed) < need:
        g = world.random_grasps(extra, max(16, need - sum(len(f) for f in failed)))
        failed.append(g.frames[~g.held])
    failed = np.concatenate(failed)[:need]
    phi = pipe.phi(pipe.features(failed))
    targets = _adjust(np.tile(np.asarray(state.mu), (len(failed), 1)), phi)
    return {
        "s1": {k: v for k, v in s1.items()},
        "s2": {
            **{k: np.asarray(v) for k, v in hist.items()},
            "mu": np.asarray(state.mu),
            "cov": np.asarray(state.cov),
        },
        "s3": ev,
        "s3_zero": zero,
        "s3_permuted": shuffled,
        "transfer_frames": failed,
        "transfer_targets": targets,
    }


def transfer_unit(cfg: RegraspStudyConfig, seed: int, objects: dict) -> dict:
    """S4 (pooled dictionary, PCA-20, the 546-parameter network) and S5 (one regrasp with
    the combined policy on each training object and the novel object)."""
    key = jax.random.fold_in(jax.random.key(seed), 100)
    k_dict, k_net, k_search = jax.random.split(key, 3)
    names = [o for o in TRAINING_OBJECTS if o in objects]
    frames = np.concatenate([objects[o]["s1"]["frames"] for o in names])
    labels = np.concatenate([objects[o]["s1"]["labels"] for o in names])
    pooled = Featurizer.fit(k_dict, frames, cfg.features)
    F_all = pooled(frames)
    pooled_predict = LinearPredictor.fit(F_all, labels)
    U_frames = np.concatenate([objects[o]["transfer_frames"] for o in names])
    Y = np.concatenate([objects[o]["transfer_targets"] for o in names])
    groups = np.concatenate(
        [np.full(len(objects[o]["transfer_frames"]), j) for j, o in enumerate(names)]
    )
    F_u = pooled(U_frames)
    pca = rg.fit_pca(jnp.asarray(F_u), cfg.transfer.pca_components)
    U = np.asarray(rg.pca_transform(pca, jnp.asarray(F_u)))
    t = cfg.transfer
    fit = rg.fit_general_policy(
        k_net,
        jnp.asarray(U, jnp.float64),
        jnp.asarray(Y, jnp.float64),
        groups,
        hidden=t.hidden,
        seed=seed,
        max_epochs=t.max_epochs,
        patience=t.patience,
    )
    out = {
        "network_parameters": np.asarray(rg.count_parameters(fit.policy.params)),
        "examples": np.asarray([int((groups == j).sum()) for j in range(len(names))]),
        "test_mse": np.asarray(fit.test_mse),
        "train_mse": np.asarray(fit.lm.train_mse),
        "val_mse": np.asarray(fit.lm.val_mse),
        "epochs": np.asarray(fit.lm.epochs),
    }
    if t.architecture_search:
        search = rg.architecture_search(
            k_search,
            jnp.asarray(U, jnp.float64),
            jnp.asarray(Y, jnp.float64),
            groups,
            seed=seed,
            max_epochs=t.max_epochs,
            patience=t.patience,
        )
        out["search_val_mse"] = np.asarray(search.val_mse)
        out["search_n_params"] = np.asarray(search.n_params)

    def network(phi, F, trials):
        u = rg.pca_transform(pca, jnp.asarray(F_pooled[trials]))
        return np.asarray(jax.vmap(lambda x: rg.general_policy_apply(fit.policy, x))(u)), None

    for j, obj in enumerate([*names, "novel"]):
        world = World(obj, cfg)
        rng = _rng(seed, j, 5)
        initial = world.random_grasps(rng, t.trials)
        if obj == "novel":
            pipe = _PooledPipeline(pooled, pooled_predict)
        else:
            pipe = Pipeline(objects[obj]["s1"], cfg.features)
        F_pooled = pooled(initial.frames)
        out[f"s5_{obj}"] = evaluate(world, pipe, rng, initial, network, 1)
    return out


class _PooledPipeline:
    def __init__(self, features, predict):
        self.features, self.predict = features, predict

    def phi(self, F):
        return F


# --------------------------------------------------------------------------- summary
def _ms(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"mean": v.mean(axis=0).tolist(), "std": v.std(axis=0).tolist()}


def converged_at(rewards, tolerance: float) -> int:
    """The update after which the spec's rule stops (mean reward changing by less than
    ``tolerance`` over 2 updates), or the number of updates when it never does."""
    r = np.asarray(rewards)
    for k in range(2, len(r)):
        if abs(r[k] - r[k - 2]) < tolerance and abs(r[k] - r[k - 1]) < tolerance:
            return k + 1
    return len(r)


def summarize(cfg: RegraspStudyConfig, runs: dict) -> dict:
    """Per object and seed: the R1 / R2 numbers; means ± std over seeds."""
    out = {}
    for obj in cfg.objects:
        per = [runs[(s, obj)] for s in cfg.seeds]
        rewards = np.stack([np.asarray(p["s2"]["mean_reward"]) for p in per])
        out[obj] = {
            "cv_accuracy": _ms([p["s1"]["cv_accuracy"] for p in per]),
            "majority_rate": _ms([p["s1"]["cv_majority_rate"] for p in per]),
            "random_success_s1": _ms([p["s1"]["success_rate"] for p in per]),
            "confusion": np.sum([p["s1"]["cv_confusion"] for p in per], axis=0).tolist(),
            "reps_mean_reward": _ms(rewards),
            "reps_converged_at": [converged_at(r, cfg.s2.tolerance) for r in rewards],
            "reps_spearman": [
                float(scipy.stats.spearmanr(np.arange(len(r)), r)[0]) if np.ptp(r) > 0 else 0.0
                for r in rewards
            ],
            "success_after_regrasps": _ms([p["s3"]["success"] for p in per]),
            "successes": [np.asarray(p["s3"]["successes"]).tolist() for p in per],
            "trials": [int(p["s3"]["trials"]) for p in per],
            "initial_predicted_and_held": _ms([p["s3"]["initial_predicted_and_held"] for p in per]),
            "zero_adjustment_1": _ms([p["s3_zero"]["success"][1] for p in per]),
            "permuted_features_1": _ms([p["s3_permuted"]["success"][1] for p in per]),
        }
    return out


def summarize_transfer(cfg: RegraspStudyConfig, transfer: dict) -> dict:
    out = {
        "network_parameters": int(next(iter(transfer.values()))["network_parameters"]),
        "examples": np.asarray(next(iter(transfer.values()))["examples"]).tolist(),
        "test_mse": _ms([t["test_mse"] for t in transfer.values()]),
    }
    for obj in [*cfg.objects, "novel"]:
        out[obj] = {
            "success": _ms([t[f"s5_{obj}"]["success"] for t in transfer.values()]),
            "successes": [
                np.asarray(t[f"s5_{obj}"]["successes"]).tolist() for t in transfer.values()
            ],
        }
    return out


def checks(cfg: RegraspStudyConfig, summary: dict, transfer: dict | None) -> dict:
    """The must-gates of spec §7 (E1–E6), each with its numbers and a pass flag."""
    c: dict = {}
    for obj, s in summary.items():
        acc, maj = s["cv_accuracy"]["mean"], s["majority_rate"]["mean"]
        r = s["reps_mean_reward"]["mean"]
        succ = s["success_after_regrasps"]["mean"]
        c[obj] = {
            "E1_accuracy": {
                "value": acc,
                "majority": maj,
                "pass": bool(acc >= 0.80 and acc >= maj + 0.15),
            },
            "E2_reps": {
                "first": r[0],
                "last": r[-1],
                "spearman": s["reps_spearman"],
                "pass": bool(r[-1] - r[0] >= 0.15 and np.mean(s["reps_spearman"]) >= 0.6),
            },
            "E3_calibration": {"no_regrasp": succ[0], "pass": bool(0.35 <= succ[0] <= 0.60)},
            "E3_one_regrasp": {"gain": succ[1] - succ[0], "pass": bool(succ[1] - succ[0] >= 0.30)},
            "E3_three_regrasps": {
                "value": succ[-1],
                "pass": bool(succ[-1] >= 0.90 and all(np.diff(succ) >= -1e-12)),
            },
            "E4_touch": {
                "policy": succ[1],
                "zero": s["zero_adjustment_1"]["mean"],
                "permuted": s["permuted_features_1"]["mean"],
                "pass": bool(
                    succ[1] - max(s["zero_adjustment_1"]["mean"], s["permuted_features_1"]["mean"])
                    >= 0.15
                ),
            },
        }
    if transfer is not None:
        higher = []
        for obj in summary:
            comb = transfer[obj]["success"]["mean"][1]
            lin = summary[obj]["success_after_regrasps"]["mean"][1]
            c[obj]["E5_combined"] = {
                "combined": comb,
                "linear_1": lin,
                "pass": bool(comb >= lin - 0.02),
            }
            higher.append(comb > lin)
        nov = transfer["novel"]["success"]["mean"]
        c["E5_parameters"] = {
            "value": transfer["network_parameters"],
            "pass": transfer["network_parameters"] == 546,
        }
        c["E5_strictly_higher"] = {"count": int(sum(higher)), "pass": bool(sum(higher) >= 2)}
        c["E6_novel"] = {
            "no_regrasp": nov[0],
            "one_regrasp": nov[1],
            "pass": bool(nov[1] - nov[0] >= 0.25 and nov[1] >= 0.70),
        }
    return c


def table(summary: dict, transfer: dict | None) -> str:
    """A Table 5.1-style text table (success %, mean over seeds) and R1."""
    k_max = len(next(iter(summary.values()))["success_after_regrasps"]["mean"]) - 1
    regrasps = [f"{k} regrasp{'s' if k > 1 else ''}" for k in range(1, k_max + 1)]
    head = ["object", "CV acc %", "no regrasp", *regrasps, "combined (1)"]
    rows = []
    for obj, s in summary.items():
        succ = s["success_after_regrasps"]["mean"]
        comb = transfer[obj]["success"]["mean"][1] if transfer else float("nan")
        vals = [
            obj,
            f"{100 * s['cv_accuracy']['mean']:.1f}",
            *(f"{100 * v:.1f}" for v in succ),
            f"{100 * comb:.1f}",
        ]
        rows.append(dict(zip(head, vals, strict=True)))
    if transfer:
        nov = transfer["novel"]["success"]["mean"]
        vals = ["novel", "-", f"{100 * nov[0]:.1f}", *(["-"] * k_max), f"{100 * nov[1]:.1f}"]
        rows.append(dict(zip(head, vals, strict=True)))
    return format_table(rows, head)


def choices(cfg: RegraspStudyConfig) -> dict:
    """The open choices of spec §6 as run, and the departures (module docstring)."""
    return {
        "predictor": "scikit-learn LinearSVC, L2 squared hinge, C from {0.1, 1, 10} by "
        "inner 3-fold CV, features / training 99th percentile",
        "grip": "position actuators with a torque cap (the spec's force-grip alternative)",
        "put_down": "object returned to its pre-grasp pose (departure)",
        "shake_repeats": cfg.scene.shake_repeats,
        "friction": "impratio 10 (elliptic cones; soft friction otherwise creeps)",
        "stopping_rule": "reported as reps_converged_at, not applied: every run does "
        "s2.updates updates and S3 uses the last policy (departure)",
        "s5_trials": "S5 draws its own random grasps (not S3's), so E5 compares two "
        "independent samples of s3.trials / transfer.trials grasps",
    }


# --------------------------------------------------------------------------- diagnosis
def correction_to_nominal(world: World, pos, rot) -> np.ndarray:
    """[B, 6] gripper-frame adjustments that take grasps ``(pos, rot)`` back to the nominal
    top grasp: ``Δp = Rᵀ (p₀ − p)``, ``R_x R_y R_z = Rᵀ R₀``."""
    from scipy.spatial.transform import Rotation

    p0, r0 = world.nominal
    dp = np.einsum("bji,bj->bi", rot, p0[None] - pos)
    rel = np.einsum("bji,jk->bik", rot, r0)
    return np.c_[dp, Rotation.from_matrix(rel).as_euler("XYZ")]


def linear_ceiling(cfg: RegraspStudyConfig, seed: int, obj: str, s1: dict) -> dict:
    """How far a linear map of the 5 PCA features can go (a sim-only diagnosis).

    On ground-truth-failed random grasps the correction back to the nominal grasp is
    known. Half of them fit ``Δ = W φ`` by least squares (no bias, as the policy); the
    other half regrasp with (a) the exact correction, (b) the fitted ``W φ`` and (c) no
    adjustment, and report R² of the fit per output and the three success rates.
    """
    i = TRAINING_OBJECTS.index(obj)
    world, pipe = World(obj, cfg), Pipeline(s1, cfg.features)
    rng = _rng(seed, i, 6)
    n = cfg.s3.trials
    parts = []
    while sum(len(p.obj) for p in parts) < n:
        g = world.random_grasps(rng, 2 * n)
        parts.append(g.take(np.where(~g.held)[0]))
    failed = Grasps.concat(parts).take(np.arange(n))
    target = np.asarray(
        rg.clip_adjustment(jnp.asarray(correction_to_nominal(world, failed.pos, failed.rot)))
    )
    phi = pipe.phi(pipe.features(failed.frames))
    half = n // 2
    W, *_ = np.linalg.lstsq(phi[:half], target[:half], rcond=None)
    test = failed.take(np.arange(half, n))
    pred = phi[half:] @ W
    resid = target[half:] - pred
    r2 = 1 - (resid**2).sum(0) / ((target[half:] - target[half:].mean(0)) ** 2).sum(0)
    out = {"r2": r2, "n_fit": np.asarray(half), "n_test": np.asarray(n - half)}
    for name, delta in (
        ("exact", target[half:]),
        ("linear_fit", pred),
        ("zero", np.zeros_like(pred)),
    ):
        g = world.regrasp(rng, test, delta)
        world.shake(g)
        out[f"success_{name}"] = np.asarray(g.held.mean())
    return out
