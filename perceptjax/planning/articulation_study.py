"""The active articulation study of dissertation ch. 4 (Figs. 4.7–4.10, spec §2.8, §5, §7):
its config schema, the episode unit (demonstration, then select / act / correct), the
passive BIC baseline (R4), the γ calibration (E6), the claim checks E1–E6 and the table.
``experiments/articulation.py`` wires these to the shared harness.

Notation: ``N`` particles, ``T`` actions of an episode, records at ``T + 1`` instants
(before any action, then after each); model types ``r/p/o/f`` = rigid, prismatic,
rotational, free (:data:`perceptjax.systems.articulation.MODEL_NAMES`); ``γ`` the
manipulation weighting of (4.6), ``σ_r`` the visual rotational std.

The episodes run the MuJoCo scenes of :mod:`perceptjax.envs.articulated`: like the other
``*_study`` modules this one sits at the experiment layer, above ``envs``.
"""

from dataclasses import dataclass, field
from typing import Annotated, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, NonNegative, NonNegInt, Positive, Range, Real
from perceptjax.envs import articulated as env
from perceptjax.io.experiment import unit_key
from perceptjax.io.results import format_table
from perceptjax.planning import action_selection as asel
from perceptjax.systems import articulation as ar

__all__ = [
    "ArticulationStudyConfig",
    "BeliefConfig",
    "CalibrationConfig",
    "ComparisonConfig",
    "DemoConfig",
    "Kernels",
    "PassiveConfig",
    "ScenarioConfig",
    "SensorConfig",
    "TrackerConfig",
    "Unit",
    "calibrate_gamma",
    "checks",
    "choices",
    "describe_episode",
    "episode_runner",
    "passive_baseline",
    "new_poses",
    "passive_fit",
    "paired_interval",
    "plan_units",
    "run_episode",
    "stack_runs",
    "table",
]

NAMES = ar.MODEL_NAMES
CALIBRATION_SCENARIOS = ("drawer", "door", "stapler")
Mode = Literal["physics", "threshold"]


# --------------------------------------------------------------------------- config
@dataclass(frozen=True)
class SensorConfig:
    """The filter's sensor model (spec §2.4): visual stds (4.5), the manipulation model
    (4.6) and the free-body constant (``None`` = the scenario's own, spec §2.4)."""

    sigma_t: Positive = 0.04
    sigma_r_deg: Positive = 30.0
    gamma: Positive = 3.0
    likelihood: str = "quad40"
    log_c_free: Real | None = None

    def validate(self) -> None:
        if self.likelihood not in ar.LIKELIHOODS:
            raise ValueError(f"`likelihood` must be one of {ar.LIKELIHOODS}.")

    @property
    def sigma_r(self) -> float:
        return float(np.deg2rad(self.sigma_r_deg))

    def params(self, scenario: str) -> ar.SensorParams:
        """The :class:`~perceptjax.systems.articulation.SensorParams` used in ``scenario``."""
        c = env.INFO[scenario].log_c_free if self.log_c_free is None else self.log_c_free
        return ar.SensorParams(
            sigma_t=self.sigma_t,
            sigma_r=self.sigma_r,
            log_c_free=float(c),
            gamma=self.gamma,
            likelihood=self.likelihood,
        )


@dataclass(frozen=True)
class BeliefConfig:
    """The particle belief (spec §2.8): ``particles`` MLESAC-initialised hypotheses (a
    multiple of 4: one share per model type), roughening std ``jitter`` after each
    resampling, which new poses each visual correction after the demonstration uses
    (spec 6.14; ``latest``: the authors' code, ``all``: the dissertation's text), and the
    free body's prior weight (``share``: a quarter like every type; ``particle``: one
    particle's worth, 1/N, as the authors' single free-body particle; ``scenario``: the
    scene's own, :data:`perceptjax.envs.articulated.INFO`)."""

    particles: Count = 500
    mlesac_iterations: Count = 3
    jitter: NonNegative = 1e-3
    visual_poses: Literal["all", "latest"] = "latest"
    free_prior: Literal["scenario", "share", "particle"] = "scenario"

    def free_mass(self, scenario: str) -> float | None:
        """Prior weight of the free-body particles in ``scenario`` (None = equal share)."""
        prior = env.INFO[scenario].free_prior if self.free_prior == "scenario" else self.free_prior
        return 1.0 / self.particles if prior == "particle" else None

    def validate(self) -> None:
        if self.particles <= 0 or self.particles % 4:
            raise ValueError("`particles` must be a positive multiple of 4.")


@dataclass(frozen=True)
class TrackerConfig:
    """The simulated marker tracker: extra position std [m] along each marker's line of
    sight (:class:`perceptjax.envs.articulated.ArticulatedObject`'s ``depth_noise``)."""

    depth_noise: NonNegative = 0.0


@dataclass(frozen=True)
class DemoConfig:
    """The door demonstration: a short opening of ``door_opening_deg`` in ``door_poses``
    tracked poses (calibrated to Fig. 4.8's starting belief)."""

    door_poses: Annotated[int, Range(ge=3)] = env.DOOR_POSES
    door_opening_deg: Annotated[float, Range(gt=0, le=100)] = env.DOOR_OPENING_DEG


def _check_strategies(strategies) -> None:
    for s in strategies:
        try:
            asel.check_strategy(s)
        except ValueError as e:
            raise ValueError(f"`strategies`: {e}") from None


@dataclass(frozen=True)
class ComparisonConfig:
    """Strategy comparison (Fig. 4.7, E1) on the cabinet door: ``runs`` runs of
    ``actions`` actions per strategy, outcomes by ``mode`` (``threshold``: the
    dissertation's 30° rule); ``still``: in threshold mode the door stays where it is
    (the authors' runs: the outcome only, static poses)."""

    strategies: tuple[str, ...] = ("kl", "entropy", "random")
    runs: NonNegInt = 5  # 0 = skip the comparison
    actions: Count = 7
    mode: Mode = "threshold"
    still: bool = True

    def validate(self) -> None:
        _check_strategies(self.strategies)


@dataclass(frozen=True)
class ScenarioConfig:
    """Scenarios (Figs. 4.8–4.10, E2–E5): ``runs`` runs of each scene in ``names`` with
    ``actions`` actions each (one count per scene), selection by ``strategy``."""

    names: tuple[str, ...] = ("door", "eraser", "locked_drawer", "stapler")
    actions: tuple[Count, ...] = (4, 3, 7, 3)
    runs: NonNegInt = 5  # 0 = skip the scenarios
    mode: Mode = "physics"
    strategy: str = "kl"

    def validate(self) -> None:
        for s in self.names:
            if s not in env.SCENARIOS:
                raise ValueError(f"`names`: unknown scenario {s!r}; {env.SCENARIOS}")
        if len(self.actions) != len(self.names):
            raise ValueError("`actions` needs one count per scenario.")
        asel.check_strategy(self.strategy)


@dataclass(frozen=True)
class PassiveConfig:
    """R4 baseline: BIC over the best of ``iterations`` MLESAC fits per type, each refined
    by ``refine_steps`` damped-Newton steps (0 iterations = skip)."""

    iterations: NonNegInt = 300
    refine_steps: NonNegInt = 30


@dataclass(frozen=True)
class CalibrationConfig:
    """E6: ML γ of e^{−γφ̄} for the simulated controller, from physics outcomes at 0..90°
    to the true tangent every ``step_deg`` in each scene of ``scenarios`` (() = skip)."""

    scenarios: tuple[str, ...] = CALIBRATION_SCENARIOS
    step_deg: Annotated[float, Range(gt=0, le=45)] = 5.0

    def validate(self) -> None:
        for s in self.scenarios:
            if s not in CALIBRATION_SCENARIOS:
                raise ValueError(
                    f"`scenarios`: {s!r} has no joint; expected values in {CALIBRATION_SCENARIOS}"
                )


@dataclass(frozen=True)
class ArticulationStudyConfig:
    """``configs/articulation/articulation.yaml``: one config group per field that is a
    config."""

    seed: NonNegInt = 0
    sensor: SensorConfig = field(default_factory=SensorConfig)
    belief: BeliefConfig = field(default_factory=BeliefConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    demo: DemoConfig = field(default_factory=DemoConfig)
    comparison: ComparisonConfig = field(default_factory=ComparisonConfig)
    scenarios: ScenarioConfig = field(default_factory=ScenarioConfig)
    passive: PassiveConfig = field(default_factory=PassiveConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    compilation_cache: bool = True
    progress: bool = True


# --------------------------------------------------------------------------- episodes
class Kernels:
    """The jitted pieces of one filter configuration (compiled once, reused by runs)."""

    def __init__(
        self,
        belief: BeliefConfig,
        sensor: ar.SensorParams,
        true_model: int,
        free_mass: float | None = None,
    ):
        n = belief.particles
        self.belief, self.sensor = belief, sensor
        self.init = jax.jit(
            lambda k, demo: asel.visual_correction(
                asel.init_belief(k, demo, n, sensor, belief.mlesac_iterations, free_mass),
                demo,
                sensor,
            )
        )
        self.visual = jax.jit(lambda b, tr: asel.visual_correction(b, tr, sensor))
        self.manip = jax.jit(
            lambda b, gp, gr, u, z: asel.manipulation_correction(b, gp, gr, u, z, sensor)
        )
        self.resample = jax.jit(lambda k, b: asel.resample_and_roughen(k, b, jitter=belief.jitter))

        def metrics(b, p_ref):
            f = asel.model_fractions(b)
            return f, asel.type_entropy_bits(f), asel.parameter_spread(b, true_model, p_ref)

        self.metrics = jax.jit(metrics)
        self.posterior = jax.jit(
            lambda b, p_ref, tr, mask: asel.posterior_reference(
                b, true_model, tr, p_ref, sensor, mask
            )
        )
        self._select = {}

    def select(self, strategy, key, b, gp, gr, p_ref):
        """Chosen candidate direction [3] (reference frame) and the scores [A]."""
        if strategy not in self._select:

            def choose(k, b, gp, gr, pr):
                dirs = ar.candidate_directions(gr)
                idx, scores = asel.select_action(k, strategy, b, gp, gr, dirs, pr, self.sensor)
                return dirs[idx], scores

            self._select[strategy] = jax.jit(choose)
        return self._select[strategy](key, b, gp, gr, p_ref)


def _track(poses) -> ar.Track:
    return ar.Track(jnp.asarray(poses.positions), jnp.asarray(poses.rotations))


def new_poses(track: ar.Track, visual_poses: str) -> ar.Track:
    """The poses of ``track`` (tracked during the last action) that the next visual
    correction uses (spec 6.14): ``"all"`` of them or the ``"latest"`` one."""
    if visual_poses not in ("all", "latest"):
        raise ValueError(f"`visual_poses` must be 'all' or 'latest'; got {visual_poses!r}.")
    used = slice(None) if visual_poses == "all" else slice(-1, None)
    return ar.Track(np.asarray(track.positions)[used], np.asarray(track.rotations)[used])


def run_episode(
    kernels: Kernels,
    scenario: str,
    mode: str,
    strategy: str,
    num_actions: int,
    seed: int,
    tracker: TrackerConfig = TrackerConfig(),
    demo: DemoConfig = DemoConfig(),
    still: bool = False,
) -> dict:
    """One run: demonstration, initialisation, then ``num_actions`` select/act/correct
    steps (``still``: threshold-mode outcomes leave the object in place). Returns numpy
    arrays (metrics at T+1 instants, actions, outcomes), with the Laplace posterior std of
    the true type's canonical parameters on the same poses at every instant
    (:func:`perceptjax.planning.action_selection.posterior_reference`)."""
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed)
    obj = env.ArticulatedObject(
        scenario,
        mode,
        depth_noise=tracker.depth_noise,
        still=still,
        door_poses=demo.door_poses,
        door_opening_deg=demo.door_opening_deg,
    )
    true_model = env.INFO[scenario].true_model
    demonstration = obj.demonstration(rng)
    p_ref = jnp.asarray(demonstration.positions[0])
    key, k0, k1 = jax.random.split(key, 3)
    b = kernels.resample(k1, kernels.init(k0, _track(demonstration)))
    rec = {"fractions": [], "h_type": [], "spread": []}
    beliefs = []

    def record(b):
        f, h, s = kernels.metrics(b, p_ref)
        rec["fractions"].append(np.asarray(f))
        rec["h_type"].append(float(h))
        rec["spread"].append(np.asarray(s))
        beliefs.append(b)

    record(b)
    used = [demonstration]  # the poses of the visual corrections so far, in order
    poses = [demonstration.positions.shape[0]]  # their count behind each record
    latest = (demonstration.positions[-1], demonstration.rotations[-1])
    new = None
    executed, outcomes = [], []
    for _ in range(num_actions):
        if new is not None:
            track = new_poses(new, kernels.belief.visual_poses)
            b = kernels.visual(b, _track(track))
            latest = (new.positions[-1], new.rotations[-1])
            used.append(track)
            poses.append(poses[-1] + track.positions.shape[0])
        else:
            poses.append(poses[-1])
        gp, gr = jnp.asarray(latest[0]), jnp.asarray(latest[1])
        key, ks, kr = jax.random.split(key, 3)
        u, _ = kernels.select(strategy, ks, b, gp, gr, p_ref)
        u = np.asarray(u)
        u_exec = obj.executed_direction(u)
        z, new = obj.execute(u, rng)
        b = kernels.manip(b, gp, gr, jnp.asarray(u_exec), z)
        b = kernels.resample(kr, b)
        record(b)
        executed.append(u_exec)
        outcomes.append(z)
    data = ar.Track(
        jnp.asarray(np.concatenate([t.positions for t in used])),
        jnp.asarray(np.concatenate([t.rotations for t in used])),
    )
    index = jnp.arange(data.positions.shape[0])
    post = [
        kernels.posterior(bt, p_ref, data, index < n) for bt, n in zip(beliefs, poses, strict=True)
    ]
    line = np.linalg.svd(demonstration.positions - demonstration.positions.mean(0))[2][0]
    return {
        "fractions": np.array(rec["fractions"]),  # [T+1, 4]
        "h_type": np.array(rec["h_type"]),  # [T+1]
        "m_true": np.array(rec["fractions"])[:, true_model],  # [T+1]
        "spread": np.array(rec["spread"]),  # [T+1, 9]
        # Laplace posterior std of the true type's canonical parameters on the poses
        # behind each record, and the refined fit's axis it is expanded at
        "posterior_std": np.array([np.asarray(p[0]) for p in post]),  # [T+1, 9]
        "fit_axis": np.array([np.asarray(p[1]) for p in post]),  # [T+1, 3]
        # poses in the visual corrections behind each record (the last action's own
        # poses enter only at the next correction)
        "poses": np.array(poses, np.int32),  # [T+1]
        "actions": np.array(executed).reshape(num_actions, 3),
        "outcomes": np.array(outcomes, np.int32),
        "demo_line": line,
    }


class Unit(NamedTuple):
    """One episode of the protocol: ``study`` ``"cmp"`` (strategy comparison, ``name`` the
    strategy) or ``"scn"`` (scenario, ``name`` the scene), run ``index``."""

    study: str
    name: str
    index: int
    scenario: str
    mode: str
    strategy: str
    actions: int
    seed: int
    still: bool = False  # threshold outcomes leave the object in place

    @property
    def label(self) -> str:
        return f"{self.study}/{self.name}/{self.index}"


def plan_units(cfg: ArticulationStudyConfig) -> list[Unit]:
    """The comparison's runs (door, per strategy), then each scenario's runs; run ``i``
    has seed ``1000 · seed + i`` in both."""
    c, s = cfg.comparison, cfg.scenarios
    units = [
        Unit("cmp", st, i, "door", c.mode, st, c.actions, cfg.seed * 1000 + i, c.still)
        for st in c.strategies
        for i in range(c.runs)
    ]
    units += [
        Unit("scn", sc, i, sc, s.mode, s.strategy, n, cfg.seed * 1000 + i)
        for sc, n in zip(s.names, s.actions, strict=True)
        for i in range(s.runs)
    ]
    return units


def episode_key(cfg: ArticulationStudyConfig, u: Unit) -> str:
    """Checkpoint key of ``u``: it carries every setting the episode depends on (the
    filter, the sensor model, the tracker, the outcome mode, the strategy and the seed),
    but not the protocol's choice of units, so adding runs or scenes resumes the others."""
    name = f"{u.label}/a{u.actions}"
    still = u.still and u.mode == "threshold"
    demo = cfg.demo if u.scenario == "door" else None
    return unit_key(
        name,
        u.scenario,
        u.mode,
        u.strategy,
        u.seed,
        cfg.sensor,
        cfg.belief,
        cfg.tracker,
        still,
        demo,
    )


def episode_runner(cfg: ArticulationStudyConfig):
    """``run(unit) -> episode dict``, compiling each scene's kernels once, on first use."""
    kernels: dict[str, Kernels] = {}

    def run(u: Unit) -> dict:
        if u.scenario not in kernels:
            sensor = cfg.sensor.params(u.scenario)
            kernels[u.scenario] = Kernels(
                cfg.belief,
                sensor,
                env.INFO[u.scenario].true_model,
                cfg.belief.free_mass(u.scenario),
            )
        return run_episode(
            kernels[u.scenario],
            u.scenario,
            u.mode,
            u.strategy,
            u.actions,
            u.seed,
            cfg.tracker,
            cfg.demo,
            u.still and u.mode == "threshold",
        )

    return run


def describe_episode(r: dict) -> str:
    return (
        f"H_type {np.asarray(r['h_type'])[-1]:.2f} bit, "
        f"P(true) {np.asarray(r['m_true'])[-1]:.2f}, "
        f"outcomes {np.asarray(r['outcomes']).tolist()}"
    )


def stack_runs(units: list[Unit], results: list[dict]) -> tuple[dict, dict]:
    """``(comparison, scenarios)``: per strategy / scene, the runs' arrays stacked on a
    leading run axis."""
    grouped: dict[tuple[str, str], list] = {}
    for u, r in zip(units, results, strict=True):
        grouped.setdefault((u.study, u.name), []).append(r)
    out = {"cmp": {}, "scn": {}}
    for (study, name), runs in grouped.items():
        out[study][name] = {k: np.stack([np.asarray(r[k]) for r in runs]) for k in runs[0]}
    return out["cmp"], out["scn"]


# --------------------------------------------------------------------------- baselines
# compiled once per (model, sensor, iterations) and track shape, not once per run
_MLESAC_FIT = jax.jit(ar.mlesac_fit, static_argnums=(1, 3, 4))
_REFINE = jax.jit(ar.refine_fit, static_argnums=(2, 3))
PASSIVE_TYPES = ((ar.RIGID, 6), (ar.PRISMATIC, 8), (ar.ROTATIONAL, 9))


def passive_fit(
    scenario: str,
    seed: int,
    passive: PassiveConfig = PassiveConfig(),
    sensor: SensorConfig = SensorConfig(),
    tracker: TrackerConfig = TrackerConfig(),
):
    """R4 baseline: Sturm-style BIC (−2 log L + k ln n) over the fitted kinematic types
    (rigid, prismatic, rotational), each the best of ``passive.iterations`` MLESAC
    candidates on the demonstration followed by a nonlinear refinement
    (:func:`perceptjax.systems.articulation.refine_fit`). The free body has no fit — its
    constant density is not a kinematic model, and Sturm et al.'s selector has no such
    type — so it is not a candidate; its BIC (k = 0) is still returned for reference.

    Returns ``(choice, bic)``, ``bic`` a dict over the three types plus ``"free"``."""
    rng = np.random.default_rng(seed)
    obj = env.ArticulatedObject(scenario, "threshold", depth_noise=tracker.depth_noise)
    demo = obj.demonstration(rng)
    track = _track(demo)
    params = sensor.params(scenario)
    n = demo.positions.shape[0]
    bic = {}
    for m, k in PASSIVE_TYPES:
        fit = _MLESAC_FIT(jax.random.PRNGKey(seed), m, track, params, passive.iterations)
        fit = _REFINE(fit, track, params, passive.refine_steps)
        ll = float(ar.visual_log_likelihood(fit, track, params))
        bic[NAMES[m]] = -2 * ll + k * np.log(n)
    choice = min(bic, key=bic.get)
    bic["free"] = -2 * n * params.log_c_free
    return choice, bic


def passive_baseline(cfg: ArticulationStudyConfig) -> dict:
    """``{"eraser": [(choice, bic)] per run}`` when the eraser is a scene (R4), else {}."""
    if "eraser" not in cfg.scenarios.names or cfg.passive.iterations <= 0:
        return {}
    return {
        "eraser": [
            passive_fit("eraser", cfg.seed * 1000 + i, cfg.passive, cfg.sensor, cfg.tracker)
            for i in range(cfg.scenarios.runs)
        ]
    }


def calibrate_gamma(calibration: CalibrationConfig, seed: int = 0) -> dict:
    """E6: the maximum-likelihood γ of (4.6) for the simulated compliant controller.

    Per scenario and tilt direction (each world axis not parallel to the tangent), the
    physics outcomes of actions at a grid of angles to the true tangent; γ is fitted with
    the grid weighted by the density sin φ̄ of the angle to a random line. Returns per
    scenario the angles, outcomes, displacements and γ, plus the γ pooled over all.
    """
    if not calibration.scenarios:
        return {}
    angles = np.arange(0.0, 90.0 + 1e-9, calibration.step_deg)
    if angles[-1] < 90.0:
        angles = np.append(angles, 90.0)
    phi = np.radians(angles)
    w = ar.angle_density_weights(phi)

    def fit(curves):  # pooled ML γ over several curves on the same grid
        z = np.concatenate([c["outcomes"] for c in curves])
        return ar.fit_gamma(np.tile(phi, len(curves)), z, np.tile(w, len(curves)))

    out, everything = {}, []
    for s in calibration.scenarios:
        curves = []
        for axis in np.eye(3):
            try:
                z, disp = env.outcome_curve(s, angles, axis, seed=seed)
            except ValueError:  # this axis is the tangent itself: no tilt towards it
                continue
            curves.append(
                {
                    "tilt_axis": axis.tolist(),
                    "outcomes": z,
                    "displacement": disp,
                    "gamma": fit([{"outcomes": z}]),
                }
            )
        out[s] = {"curves": curves, "gamma": fit(curves)}
        everything += curves
    out["angles_deg"] = angles
    out["pooled_gamma"] = fit(everything)
    return out


# --------------------------------------------------------------------------- checks
def _angle_to_plane(u, normal):
    return np.degrees(np.arcsin(np.clip(abs(u @ normal), 0, 1)))


def paired_interval(a, b, level: float = 0.95) -> dict:
    """Paired comparison of two strategies run on the same seeds: per instant, the mean
    difference ``a − b`` over runs and its ``level`` Student-t interval. ``a``, ``b``:
    [R, T+1] (runs × instants, run ``i`` of both on the same seed). Returns lists [T+1]
    ``mean``, ``low``, ``high``."""
    from scipy.stats import t as student_t

    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"`a` and `b` must be [runs, instants] alike; got {a.shape}, {b.shape}.")
    d = a - b
    n = d.shape[0]
    mean = d.mean(0)
    half = (
        student_t.ppf(0.5 + level / 2, n - 1) * d.std(0, ddof=1) / np.sqrt(n)
        if n > 1
        else np.full_like(mean, np.nan)
    )
    return {"mean": mean.tolist(), "low": (mean - half).tolist(), "high": (mean + half).tolist()}


def _spread_vs_posterior(runs, t):
    """Mean over runs of the particle std and of the Laplace posterior std of the true
    type's canonical parameters at record ``t``, and their ratio [d]."""
    sd = runs["spread"][:, t].mean(0)
    post = np.nanmean(runs["posterior_std"][:, t], 0)
    d = int(np.sum(post > 0))
    return sd[:d], post[:d], sd[:d] / post[:d]


def _check_e1(comparison):
    h = {s: v["h_type"].mean(0) for s, v in comparison.items()}
    m = {s: v["m_true"].mean(0) for s, v in comparison.items()}
    last = len(h["kl"]) - 1
    wins = sum(h["kl"][t] < min(h["entropy"][t], h["random"][t]) for t in range(2, last + 1))
    area = {s: float(np.trapezoid(v[1:])) for s, v in h.items()}
    ratio = area["kl"] / min(area["entropy"], area["random"])
    c = comparison
    pairs = {
        "kl_minus_entropy": ("kl", "entropy"),
        "entropy_minus_random": ("entropy", "random"),
        "kl_minus_random": ("kl", "random"),
    }
    paired = {
        k: {
            "h_type": paired_interval(c[a]["h_type"], c[b]["h_type"]),
            "m_true": paired_interval(c[a]["m_true"], c[b]["m_true"]),
        }
        for k, (a, b) in pairs.items()
    }
    start = np.mean([v["fractions"][:, 0] for v in c.values()], axis=(0, 1))
    later = range(2, last + 1)
    kl_le = [bool(h["kl"][t] <= h["entropy"][t]) for t in later]
    ent_lt = [bool(h["entropy"][t] < h["random"][t]) for t in later]
    # a comparison is degenerate when the strategies cannot differ: the same first action
    # in every run, or a belief already settled after it
    same_first = float(
        np.mean(
            [
                np.allclose(np.abs(x @ y), 1.0)
                for x, y in zip(
                    c["kl"]["actions"][:, 0], c["entropy"]["actions"][:, 0], strict=True
                )
            ]
        )
    )
    return {
        "kl_lowest_h_type_at_actions_2_to_T": int(wins),
        "of": last - 1,
        "kl_wins_at_least_5": bool(wins >= min(5, last - 1)),
        "area_ratio_kl_vs_best_other": ratio,
        "area_ratio_le_0.7": ratio <= 0.7,
        "kl_m_rot_after_2": float(m["kl"][2]) if last >= 2 else None,
        "kl_m_rot_after_2_gt_0.5": bool(last >= 2 and m["kl"][2] > 0.5),
        "entropy_area_vs_random": area["entropy"] / area["random"],
        "entropy_at_least_kl_after_1": bool(h["entropy"][1] <= h["kl"][1]),
        "mean_h_type": {s: v.tolist() for s, v in h.items()},
        "mean_m_true": {s: v.tolist() for s, v in m.items()},
        "paired": paired,
        "kl_le_entropy_from_2": kl_le,
        "entropy_lt_random_from_2": ent_lt,
        "claim_kl_le_entropy_lt_random_from_2": bool(all(kl_le) and all(ent_lt)),
        "same_first_action_kl_entropy": same_first,
        "h_type_before": float(h["kl"][0]),
        "fractions_before": start.tolist(),
        "start_belief_ok": bool(
            start[ar.PRISMATIC] >= 0.3
            and start[ar.ROTATIONAL] >= 0.3
            and 0.05 <= start[ar.FREE] <= 0.2
        ),
    }


def _check_e2(d, f):
    a1 = [_angle_to_plane(u, np.array([0, 0, 1.0])) for u in d["actions"][:, 0]]
    ok1 = [(a < 30) and (z == 0) for a, z in zip(a1, d["outcomes"][:, 0], strict=True)]
    rot2, rot4 = f[min(2, len(f) - 1), ar.ROTATIONAL], f[min(4, len(f) - 1), ar.ROTATIONAL]
    sd, post, ratio = _spread_vs_posterior(d, -1)
    return {
        "fractions_before": f[0].tolist(),
        "action1_in_plane_and_resisted_runs": int(sum(ok1)),
        "m_free_after_1": float(f[1, ar.FREE]),
        "m_rot_after_2": float(rot2),
        "m_rot_by_4": float(rot4),
        "final_rot_std": sd.tolist(),
        "final_posterior_std": post.tolist(),
        "final_std_ratio": ratio.tolist(),
        "final_std_ratio_max": float(ratio.max()),
        "final_rot_std_max": float(sd.max()),
        "dissertation_std_bound": 0.04,
        "std_within_1.5x_posterior": bool(np.all(ratio <= 1.5)),
        "pass": bool(
            sum(ok1) >= 0.8 * len(ok1)
            and f[1, ar.FREE] < 0.05
            and rot2 > 0.5
            and rot4 >= 0.9
            and np.all(ratio <= 1.5)
        ),
    }


def _first(cond, f):
    return next((t for t in range(len(f)) if cond(f[t])), None)


def _check_e3(e, f, passive):
    perp = [abs(u @ line) < 0.5 for u, line in zip(e["actions"][:, 0], e["demo_line"], strict=True)]
    picks = [p[0] for p in passive.get("eraser", [])]
    prismatic = sum(p == "prismatic" for p in picks)
    first = _first(lambda x: x[ar.FREE] > 0.5, f)
    return {
        "rigid_before_actions": float(f[0, ar.RIGID]),
        "action1_perpendicular_runs": int(sum(perp)),
        "m_free_after_1": float(f[1, ar.FREE]),
        "first_action_free_majority": first,
        "passive_bic_prismatic_runs": int(prismatic),
        "passive_runs": len(picks),
        "pass": bool(
            f[0, ar.RIGID] < 0.05
            and sum(perp) >= 0.8 * len(perp)
            and f[1, ar.FREE] > 0.5
            and (not picks or prismatic >= 0.8 * len(picks))
        ),
    }


def _check_e4(ld, f):
    r = f[:, ar.RIGID]
    first = _first(lambda x: x[ar.RIGID] > 0.5, f)
    resisted = bool(np.all(ld["outcomes"] == 0))
    rises = [bool(r[t] > r[t - 1]) for t in range(2, len(r))]
    largest_3 = bool(len(f) > 3 and np.argmax(f[3]) == ar.RIGID)
    return {
        "all_resisted": resisted,
        "m_free_after_1": float(f[1, ar.FREE]),
        "fractions_before": f[0].tolist(),
        "rigid": r.tolist(),
        "rigid_rises_after_each_later_action": rises,
        "rigid_largest_at_3": largest_3,
        "first_action_rigid_majority": first,
        "pass": bool(resisted and f[1, ar.FREE] < 0.05 and all(rises) and largest_3),
    }


def _check_e5(st, f):
    sd = st["spread"].mean(0)
    sd1, post1, ratio1 = _spread_vs_posterior(st, 1)
    # the parameters that predict the action tangent a × (p̂ − c): the axis and the centre
    # across it (its component along the axis moves the circle's plane, not the tangent)
    along = int(np.argmax(np.abs(np.nanmean(st["fit_axis"][:, 0], 0))))
    tangent = [k for k in range(3) if k != along] + [3, 4]
    ratio_tangent = float(sd[1, tangent].mean() / sd[0, tangent].mean())
    first = _first(lambda x: x[ar.ROTATIONAL] >= 0.9, f)
    return {
        "m_rot_before": float(f[0, ar.ROTATIONAL]),
        "m_rot_after_1": float(f[1, ar.ROTATIONAL]),
        "first_action_m_rot_ge_0.9": first,
        "rot_std_max_after_1": float(sd[1].max()),
        "rot_std_after_1": sd1.tolist(),
        "posterior_std_after_1": post1.tolist(),
        "std_ratio_after_1": ratio1.tolist(),
        "std_ratio_max_after_1": float(ratio1.max()),
        "dissertation_std_bound": 0.04,
        "std_within_1.5x_posterior": bool(np.all(ratio1 <= 1.5)),
        "tangent_parameters": tangent,
        "tangent_std_mean_ratio_after_vs_before": ratio_tangent,
        "rot_std_mean_ratio_after_vs_before": float(sd[1].mean() / sd[0].mean()),
        "pass": bool(
            f[0, ar.ROTATIONAL] > 0.5
            and f[1, ar.ROTATIONAL] >= 0.9
            and np.all(ratio1 <= 1.5)
            and ratio_tangent <= 0.5
        ),
    }


def checks(
    cfg: ArticulationStudyConfig,
    comparison: dict,
    scenarios: dict,
    passive: dict,
    calibration: dict,
) -> dict:
    """Claims E1 (KL beats the others on the door), E2 (door), E3 (eraser, with the
    passive baseline R4), E4 (locked drawer), E5 (stapler) for the runs present, and E6
    (the calibrated γ beside the configured one)."""
    out = {}
    if {"kl", "entropy", "random"} <= set(comparison):
        out["E1"] = _check_e1(comparison)
    fr = {s: v["fractions"].mean(0) for s, v in scenarios.items()}
    if "door" in scenarios:
        out["E2"] = _check_e2(scenarios["door"], fr["door"])
    if "eraser" in scenarios:
        out["E3"] = _check_e3(scenarios["eraser"], fr["eraser"], passive)
    if "locked_drawer" in scenarios:
        out["E4"] = _check_e4(scenarios["locked_drawer"], fr["locked_drawer"])
    if "stapler" in scenarios:
        out["E5"] = _check_e5(scenarios["stapler"], fr["stapler"])
    if calibration:
        out["E6_gamma_calibration"] = {
            "configured_gamma": cfg.sensor.gamma,
            "ml_gamma_pooled": calibration["pooled_gamma"],
            **{f"ml_gamma_{s}": calibration[s]["gamma"] for s in cfg.calibration.scenarios},
        }
    return out


# --------------------------------------------------------------------------- report
def _pm(x):
    return f"{np.mean(x):.3f} ± {np.std(x):.2f}"


def table(cfg: ArticulationStudyConfig, comparison: dict, scenarios: dict) -> str:
    """Per strategy / scene and record: type entropy, P(true type) (mean ± std over
    runs), and for the scenes the mean type fractions and the largest parameter std."""
    rows = []
    for s, v in comparison.items():
        for t in range(v["h_type"].shape[1]):
            rows.append(
                {
                    "experiment": f"door/{cfg.comparison.mode}/{s}",
                    "after action": t,
                    "H_type [bit]": _pm(v["h_type"][:, t]),
                    "P(true)": _pm(v["m_true"][:, t]),
                }
            )
    sc = cfg.scenarios
    for s, v in scenarios.items():
        for t in range(v["h_type"].shape[1]):
            f = v["fractions"][:, t].mean(0)
            post = np.nanmax(np.nanmean(v["posterior_std"][:, t], 0))
            rows.append(
                {
                    "experiment": f"{s}/{sc.mode}/{sc.strategy}",
                    "after action": t,
                    "H_type [bit]": _pm(v["h_type"][:, t]),
                    "P(true)": _pm(v["m_true"][:, t]),
                    "fractions r/p/o/f": " ".join(f"{x:.2f}" for x in f),
                    "true std max": f"{v['spread'][:, t].mean(0).max():.3f}",
                    "posterior std max": f"{post:.3f}",
                }
            )
    cols = ["experiment", "after action", "H_type [bit]", "P(true)", "fractions r/p/o/f"]
    return format_table(rows, [*cols, "true std max", "posterior std max"])


def choices(cfg: ArticulationStudyConfig) -> dict:
    """The modelling choices of the run, in words (for ``results.json``)."""
    return {
        "sigma": "std 0.04 m, 30 deg (spec 2.4)",
        "manipulation": f"{cfg.sensor.likelihood}, gamma {cfg.sensor.gamma}/rad, folded angle",
        "log_c_free": {s: cfg.sensor.params(s).log_c_free for s in cfg.scenarios.names},
        "candidates": "7 lines in the grasped marker's frame (spec 5)",
        "resampling": f"stratified after every correction, jitter {cfg.belief.jitter}",
        "entropy": "mixed KDE joint entropy, weighted resubstitution (spec 2.7)",
        "comparison_outcomes": cfg.comparison.mode
        + (", object left in place" if cfg.comparison.still else ", object moved"),
        "free_prior": {
            s: ("1/N" if cfg.belief.free_mass(s) else "equal share") for s in cfg.scenarios.names
        },
        "door_demonstration": (
            f"{cfg.demo.door_poses} poses of a {cfg.demo.door_opening_deg:g} deg opening"
        ),
        "posterior_reference": (
            "Laplace approximation of the visual-likelihood posterior at the refined best fit"
        ),
        "scenario_outcomes": cfg.scenarios.mode,
        "visual_poses": f"{cfg.belief.visual_poses} new pose(s) per correction (spec 6.14)",
        "passive_baseline": (
            f"BIC over rigid/prismatic/rotational, best of {cfg.passive.iterations} "
            f"MLESAC fits + {cfg.passive.refine_steps} damped-Newton refinement steps; "
            "free body not a candidate "
            "(its BIC reported for reference)"
        ),
    }
