"""Active articulation model estimation (dissertation ch. 4).

Protocol (spec §2.8, §5, §7):

1. Strategy comparison (Fig. 4.7, E1): cabinet door, ``comparison_mode`` outcomes
   (default: the dissertation's 30° threshold rule), KL vs expected entropy vs random,
   ``comparison_actions`` actions, ``comparison_runs`` runs each.
2. Scenarios (Figs. 4.8–4.10, E2–E5): KL selection on the door, eraser, locked drawer and
   stapler, ``scenario_mode`` outcomes (default: MuJoCo physics).
3. Passive baseline (R4): BIC over the best MLESAC fit of each type on the demonstration.
4. γ calibration (E6): physics outcomes of actions at a grid of angles to the true
   tangent (``gamma_calibration`` scenes) and the maximum-likelihood γ of (4.6) for them.

Per action: model-type fractions, entropy over types (bits), probability of the true
type, weighted std of the true type's canonical parameters, the chosen direction and its
outcome. Checks E1–E5 are evaluated and written with the results.

Usage::

    python experiments/articulation.py                      # default (minutes on CPU)
    python experiments/articulation.py --config-name articulation_paper
    python experiments/articulation.py -m gamma=1,2,3,5      # sensitivity sweep

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax, one unit
per run; re-running in the same folder resumes) into the Hydra run folder.
"""

import os
import sys
import time
from dataclasses import dataclass

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from experiments.selfcal import parse_config  # noqa: E402
from perceptjax.envs import articulated as env  # noqa: E402
from perceptjax.io import (  # noqa: E402
    Progress,
    ResultStore,
    configure_jax,
    format_table,
    save_figure,
    settings_hash,
    write_outputs,
)
from perceptjax.planning import action_selection as asel  # noqa: E402
from perceptjax.systems import articulation as ar  # noqa: E402

NAMES = ar.MODEL_NAMES


@dataclass(frozen=True)
class ArticulationConfig:
    seed: int = 0
    particles: int = 500
    mlesac_iterations: int = 3
    sigma_t: float = 0.04
    sigma_r_deg: float = 30.0
    gamma: float = 3.0
    likelihood: str = "exp"
    log_c_free: float | None = None  # None = per scenario (spec §2.4)
    jitter: float = 1e-3
    tracker_depth_noise: float = 0.0
    visual_poses: str = "all"  # per correction: all new poses, or only the latest
    comparison_strategies: tuple = ("kl", "entropy", "random")
    comparison_runs: int = 5
    comparison_actions: int = 7
    comparison_mode: str = "threshold"
    scenarios: tuple = ("door", "eraser", "locked_drawer", "stapler")
    scenario_actions: tuple = (4, 3, 4, 3)
    scenario_runs: int = 5
    scenario_mode: str = "physics"
    scenario_strategy: str = "kl"
    passive_iterations: int = 300
    # E6: calibrate γ against the simulated controller (physics outcomes at 0..90° to the
    # true tangent, every `gamma_calibration_step_deg`, tilting towards each world axis)
    gamma_calibration: tuple = ("drawer", "door", "stapler")
    gamma_calibration_step_deg: float = 5.0
    compilation_cache: bool = True
    progress: bool = True


def check_config(cfg: ArticulationConfig) -> ArticulationConfig:
    for s in cfg.comparison_strategies + (cfg.scenario_strategy,):
        asel.check_strategy(s)
    for s in cfg.scenarios:
        if s not in env.SCENARIOS:
            raise ValueError(f"config key `scenarios`: unknown scenario {s!r}; {env.SCENARIOS}")
    if len(cfg.scenario_actions) != len(cfg.scenarios):
        raise ValueError("config key `scenario_actions` needs one count per scenario.")
    for key in ("comparison_mode", "scenario_mode"):
        if getattr(cfg, key) not in ("physics", "threshold"):
            raise ValueError(f"config key `{key}` must be 'physics' or 'threshold'.")
    if cfg.visual_poses not in ("all", "latest"):
        raise ValueError("config key `visual_poses` must be 'all' or 'latest'.")
    if cfg.likelihood not in ar.LIKELIHOODS:
        raise ValueError(f"config key `likelihood` must be one of {ar.LIKELIHOODS}.")
    if cfg.particles <= 0 or cfg.particles % 4:
        raise ValueError("config key `particles` must be a positive multiple of 4.")
    for s in cfg.gamma_calibration:
        if s not in CALIBRATION_SCENARIOS:
            raise ValueError(
                f"config key `gamma_calibration`: {s!r} has no joint; "
                f"expected values in {CALIBRATION_SCENARIOS}"
            )
    if not 0 < cfg.gamma_calibration_step_deg <= 45:
        raise ValueError("config key `gamma_calibration_step_deg` must lie in (0, 45].")
    return cfg


CALIBRATION_SCENARIOS = ("drawer", "door", "stapler")

# Settings that choose which units run (not what a unit computes); left out of checkpoint
# keys so that adding a strategy or scenario resumes the others.
UNIT_FIELDS = (
    "comparison_strategies",
    "comparison_runs",
    "scenarios",
    "scenario_actions",
    "scenario_runs",
    "passive_iterations",
    "gamma_calibration",
    "gamma_calibration_step_deg",
    "compilation_cache",
    "progress",
)


def settings_fingerprint(cfg: ArticulationConfig) -> str:
    """Hash of every setting a run depends on, for its checkpoint key: a re-run in the same
    folder with other settings recomputes instead of restoring stale runs."""
    return settings_hash(cfg, UNIT_FIELDS)


def calibrate_gamma(cfg: ArticulationConfig) -> dict:
    """E6: the maximum-likelihood γ of (4.6) for the simulated compliant controller.

    Per scenario and tilt direction (each world axis not parallel to the tangent), the
    physics outcomes of actions at a grid of angles to the true tangent; γ is fitted with
    the grid weighted by the density sin φ̄ of the angle to a random line. Returns per
    scenario the angles, outcomes, displacements and γ, plus the γ pooled over all.
    """
    if not cfg.gamma_calibration:
        return {}
    angles = np.arange(0.0, 90.0 + 1e-9, cfg.gamma_calibration_step_deg)
    if angles[-1] < 90.0:
        angles = np.append(angles, 90.0)
    phi = np.radians(angles)
    w = ar.angle_density_weights(phi)

    def fit(curves):  # pooled ML γ over several curves on the same grid
        z = np.concatenate([c["outcomes"] for c in curves])
        return ar.fit_gamma(np.tile(phi, len(curves)), z, np.tile(w, len(curves)))

    out, everything = {}, []
    for s in cfg.gamma_calibration:
        curves = []
        for axis in np.eye(3):
            try:
                z, disp = env.outcome_curve(s, angles, axis, seed=cfg.seed)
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


def sensor_for(cfg, scenario):
    c = env.INFO[scenario].log_c_free if cfg.log_c_free is None else cfg.log_c_free
    return ar.SensorParams(
        sigma_t=cfg.sigma_t,
        sigma_r=float(np.deg2rad(cfg.sigma_r_deg)),
        log_c_free=float(c),
        gamma=cfg.gamma,
        likelihood=cfg.likelihood,
    )


class Kernels:
    """The jitted pieces of one filter configuration (compiled once, reused by runs)."""

    def __init__(self, cfg, sensor, true_model):
        n = cfg.particles
        self.init = jax.jit(
            lambda k, demo: asel.visual_correction(
                asel.init_belief(k, demo, n, sensor, cfg.mlesac_iterations), demo, sensor
            )
        )
        self.visual = jax.jit(lambda b, tr: asel.visual_correction(b, tr, sensor))
        self.manip = jax.jit(
            lambda b, gp, gr, u, z: asel.manipulation_correction(b, gp, gr, u, z, sensor)
        )
        self.resample = jax.jit(lambda k, b: asel.resample_and_roughen(k, b, jitter=cfg.jitter))

        def metrics(b, p_ref):
            f = asel.model_fractions(b)
            return f, asel.type_entropy_bits(f), asel.parameter_spread(b, true_model, p_ref)

        self.metrics = jax.jit(metrics)
        self._select = {}
        self.sensor = sensor

    def select(self, strategy, key, b, gp, gr, p_ref):
        """Chosen candidate direction [3] (reference frame) and the scores [A]."""
        if strategy not in self._select:

            def choose(k, b, gp, gr, pr):
                dirs = ar.candidate_directions(gr)
                idx, scores = asel.select_action(k, strategy, b, gp, gr, dirs, pr, self.sensor)
                return dirs[idx], scores

            self._select[strategy] = jax.jit(choose)
        return self._select[strategy](key, b, gp, gr, p_ref)


def run_episode(cfg, kernels, scenario, mode, strategy, num_actions, seed):
    """One run: demonstration, initialisation, then ``num_actions`` select/act/correct
    steps. Returns numpy arrays (metrics at T+1 instants, actions, outcomes)."""
    rng = np.random.default_rng(seed)
    key = jax.random.PRNGKey(seed)
    obj = env.ArticulatedObject(scenario, mode, depth_noise=cfg.tracker_depth_noise)
    true_model = env.INFO[scenario].true_model
    demo = obj.demonstration(rng)
    p_ref = jnp.asarray(demo.positions[0])
    key, k0, k1 = jax.random.split(key, 3)
    b = kernels.init(k0, ar.Track(jnp.asarray(demo.positions), jnp.asarray(demo.rotations)))
    b = kernels.resample(k1, b)
    rec = {"fractions": [], "h_type": [], "spread": []}

    def record(b):
        f, h, s = kernels.metrics(b, p_ref)
        rec["fractions"].append(np.asarray(f))
        rec["h_type"].append(float(h))
        rec["spread"].append(np.asarray(s))

    record(b)
    poses = [demo.positions.shape[0]]  # poses used by the visual corrections so far
    latest = (demo.positions[-1], demo.rotations[-1])
    new = None
    actions, executed, outcomes = [], [], []
    for _ in range(num_actions):
        if new is not None:
            used = slice(None) if cfg.visual_poses == "all" else slice(-1, None)
            b = kernels.visual(
                b, ar.Track(jnp.asarray(new.positions[used]), jnp.asarray(new.rotations[used]))
            )
            latest = (new.positions[-1], new.rotations[-1])
            poses.append(poses[-1] + new.positions[used].shape[0])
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
        actions.append(u)
        executed.append(u_exec)
        outcomes.append(z)
    line = np.linalg.svd(demo.positions - demo.positions.mean(0))[2][0]
    return {
        "fractions": np.array(rec["fractions"]),  # [T+1, 4]
        "h_type": np.array(rec["h_type"]),  # [T+1]
        "m_true": np.array(rec["fractions"])[:, true_model],  # [T+1]
        "spread": np.array(rec["spread"]),  # [T+1, 9]
        # poses in the visual corrections behind each record (the last action's own
        # poses enter only at the next correction)
        "poses": np.array(poses, np.int32),  # [T+1]
        "actions": np.array(executed).reshape(num_actions, 3),
        "outcomes": np.array(outcomes, np.int32),
        "demo_line": line,
    }


# compiled once per (model, sensor, iterations) and track shape, not once per run
_MLESAC_FIT = jax.jit(ar.mlesac_fit, static_argnums=(1, 3, 4))
_REFINE = jax.jit(ar.refine_fit, static_argnums=(2, 3))
PASSIVE_TYPES = ((ar.RIGID, 6), (ar.PRISMATIC, 8), (ar.ROTATIONAL, 9))
PASSIVE_REFINE_STEPS = 30


def passive_fit(cfg, scenario, seed):
    """R4 baseline: Sturm-style BIC (−2 log L + k ln n) over the fitted kinematic types
    (rigid, prismatic, rotational), each the best of ``passive_iterations`` MLESAC
    candidates on the demonstration followed by a nonlinear refinement
    (:func:`perceptjax.systems.articulation.refine_fit`). The free body has no fit — its
    constant density is not a kinematic model, and Sturm et al.'s selector has no such
    type — so it is not a candidate; its BIC (k = 0) is still returned for reference.

    Returns ``(choice, bic)``, ``bic`` a dict over the three types plus ``"free"``."""
    rng = np.random.default_rng(seed)
    obj = env.ArticulatedObject(scenario, "threshold", depth_noise=cfg.tracker_depth_noise)
    demo = obj.demonstration(rng)
    track = ar.Track(jnp.asarray(demo.positions), jnp.asarray(demo.rotations))
    sensor = sensor_for(cfg, scenario)
    n = demo.positions.shape[0]
    bic = {}
    for m, k in PASSIVE_TYPES:
        fit = _MLESAC_FIT(jax.random.PRNGKey(seed), m, track, sensor, cfg.passive_iterations)
        fit = _REFINE(fit, track, sensor, PASSIVE_REFINE_STEPS)
        ll = float(ar.visual_log_likelihood(fit, track, sensor))
        bic[NAMES[m]] = -2 * ll + k * np.log(n)
    choice = min(bic, key=bic.get)
    bic["free"] = -2 * n * sensor.log_c_free
    return choice, bic


def _pm(x):
    return f"{np.mean(x):.3f} ± {np.std(x):.2f}"


def _stack(runs):
    return {k: np.stack([r[k] for r in runs]) for k in runs[0]}


def _angle_to_plane(u, normal):
    return np.degrees(np.arcsin(np.clip(abs(u @ normal), 0, 1)))


def _offset_floor(runs, t, sigma_r):
    """Smallest possible posterior std of an orientation-offset coordinate after record
    ``t``: each pose's rotational residual carries information ``1/σ_r²`` on a common
    offset, so an exact posterior has std ≥ ``σ_r / √N`` with ``N`` poses used."""
    return float(sigma_r / np.sqrt(np.mean(runs["poses"][:, t])))


def evaluate(comparison, scenarios, passive, sigma_r):
    checks = {}
    if comparison:
        h = {s: v["h_type"].mean(0) for s, v in comparison.items()}
        m = {s: v["m_true"].mean(0) for s, v in comparison.items()}
        if {"kl", "entropy", "random"} <= set(comparison):
            last = len(h["kl"]) - 1
            wins = sum(
                h["kl"][t] < min(h["entropy"][t], h["random"][t]) for t in range(2, last + 1)
            )
            area = {s: float(np.trapezoid(v[1:])) for s, v in h.items()}
            checks["E1"] = {
                "kl_lowest_h_type_at_actions_2_to_T": int(wins),
                "of": last - 1,
                "kl_wins_at_least_5": bool(wins >= min(5, last - 1)),
                "area_ratio_kl_vs_best_other": area["kl"] / min(area["entropy"], area["random"]),
                "area_ratio_le_0.7": area["kl"] / min(area["entropy"], area["random"]) <= 0.7,
                "kl_m_rot_after_2": float(m["kl"][2]) if last >= 2 else None,
                "kl_m_rot_after_2_gt_0.5": bool(last >= 2 and m["kl"][2] > 0.5),
                "entropy_area_vs_random": area["entropy"] / area["random"],
                "entropy_at_least_kl_after_1": bool(h["entropy"][1] <= h["kl"][1]),
            }
    fr = {s: v["fractions"].mean(0) for s, v in scenarios.items()}
    if "door" in scenarios:
        d = scenarios["door"]
        a1 = [_angle_to_plane(u, np.array([0, 0, 1.0])) for u in d["actions"][:, 0]]
        ok1 = [(a < 30) and (z == 0) for a, z in zip(a1, d["outcomes"][:, 0], strict=True)]
        f = fr["door"]
        checks["E2"] = {
            "action1_in_plane_and_resisted_runs": int(sum(ok1)),
            "m_free_after_1": float(f[1, ar.FREE]),
            "m_rot_after_2": float(f[min(2, len(f) - 1), ar.ROTATIONAL]),
            "m_rot_by_4": float(f[min(4, len(f) - 1), ar.ROTATIONAL]),
            "final_rot_std_max": float(d["spread"][:, -1, :9].mean(0).max()),
            "final_rot_std": d["spread"][:, -1, :9].mean(0).tolist(),
            "orientation_offset_std_floor": _offset_floor(d, -1, sigma_r),
            "pass": bool(
                sum(ok1) >= 0.8 * len(ok1)
                and f[1, ar.FREE] < 0.05
                and f[min(2, len(f) - 1), ar.ROTATIONAL] > 0.5
                and f[min(4, len(f) - 1), ar.ROTATIONAL] >= 0.9
                and d["spread"][:, -1, :9].mean(0).max() < 0.04
            ),
        }
    if "eraser" in scenarios:
        e = scenarios["eraser"]
        perp = [
            abs(u @ line) < 0.5 for u, line in zip(e["actions"][:, 0], e["demo_line"], strict=True)
        ]
        f = fr["eraser"]
        picks = [p[0] for p in passive.get("eraser", [])]
        checks["E3"] = {
            "rigid_before_actions": float(f[0, ar.RIGID]),
            "action1_perpendicular_runs": int(sum(perp)),
            "m_free_after_1": float(f[1, ar.FREE]),
            "passive_bic_prismatic_runs": int(sum(p == "prismatic" for p in picks)),
            "passive_runs": len(picks),
            "pass": bool(
                f[0, ar.RIGID] < 0.05
                and sum(perp) >= 0.8 * len(perp)
                and f[1, ar.FREE] > 0.5
                and (not picks or sum(p == "prismatic" for p in picks) >= 0.8 * len(picks))
            ),
        }
    if "locked_drawer" in scenarios:
        ld = scenarios["locked_drawer"]
        f = fr["locked_drawer"]
        first = next((t for t in range(len(f)) if f[t, ar.RIGID] > 0.5), None)
        checks["E4"] = {
            "all_resisted": bool(np.all(ld["outcomes"] == 0)),
            "m_free_after_1": float(f[1, ar.FREE]),
            "fractions_before": f[0].tolist(),
            "first_action_rigid_majority": first,
            "pass": bool(
                np.all(ld["outcomes"] == 0)
                and f[1, ar.FREE] < 0.05
                and first is not None
                and first <= 3
            ),
        }
    if "stapler" in scenarios:
        st = scenarios["stapler"]
        f = fr["stapler"]
        sd = st["spread"].mean(0)
        checks["E5"] = {
            "m_rot_before": float(f[0, ar.ROTATIONAL]),
            "m_rot_after_1": float(f[1, ar.ROTATIONAL]),
            "rot_std_max_after_1": float(sd[1].max()),
            "rot_std_after_1": sd[1].tolist(),
            "orientation_offset_std_floor": _offset_floor(st, 1, sigma_r),
            "rot_std_mean_ratio_after_vs_before": float(sd[1].mean() / sd[0].mean()),
            "pass": bool(
                f[0, ar.ROTATIONAL] > 0.5
                and f[1, ar.ROTATIONAL] >= 0.9
                and sd[1].max() < 0.04
                and sd[1].mean() <= 0.5 * sd[0].mean()
            ),
        }
    return checks


def plot_comparison(outdir, comparison):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for s, v in comparison.items():
        t = np.arange(v["h_type"].shape[1])
        for ax, key in zip(axes, ("h_type", "m_true"), strict=True):
            mu, sd = v[key].mean(0), v[key].std(0)
            ax.plot(t, mu, marker="o", label=s)
            ax.fill_between(t, mu - sd, mu + sd, alpha=0.2)
    axes[0].set_ylabel("entropy over model types [bits]")
    axes[1].set_ylabel("P(rotational)")
    for ax in axes:
        ax.set_xlabel("action")
        ax.legend()
    fig.suptitle("cabinet door: action-selection strategies (mean ± std)")
    return save_figure(fig, os.path.join(outdir, "strategies_door.png"))


def plot_histograms(outdir, name, runs):
    import matplotlib.pyplot as plt

    f = runs["fractions"].mean(0)  # [T+1, 4]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    bottom = np.zeros(f.shape[0])
    for m in range(4):
        ax.bar(np.arange(f.shape[0]), f[:, m], bottom=bottom, label=NAMES[m])
        bottom += f[:, m]
    ax.set_xticks(np.arange(f.shape[0]), ["demo"] + [f"a{t}" for t in range(1, f.shape[0])])
    ax.set_ylabel("model-type fraction")
    ax.set_title(f"{name}: belief before/after each action (KL, mean over runs)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1, 1))
    fig.tight_layout()
    return save_figure(fig, os.path.join(outdir, f"types_{name}.png"))


def run(cfg: ArticulationConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    t_start = time.perf_counter()
    store = ResultStore(os.path.join(outdir, "checkpoints"), "articulation")
    units = [("cmp", s, i) for s in cfg.comparison_strategies for i in range(cfg.comparison_runs)]
    units += [("scn", s, i) for s in cfg.scenarios for i in range(cfg.scenario_runs)]
    prog = Progress("articulation", len(units), enabled=cfg.progress)
    fp = settings_fingerprint(cfg)
    kernels = {}

    def kern(scenario):
        if scenario not in kernels:
            sensor = sensor_for(cfg, scenario)
            kernels[scenario] = Kernels(cfg, sensor, env.INFO[scenario].true_model)
        return kernels[scenario]

    comparison, scenarios = {}, {}
    for kind, name, i in units:
        seed = cfg.seed * 1000 + i
        if kind == "cmp":
            key, args = (
                f"cmp/{name}/{i}",
                ("door", cfg.comparison_mode, name, cfg.comparison_actions),
            )
        else:
            n_act = cfg.scenario_actions[cfg.scenarios.index(name)]
            key, args = f"scn/{name}/{i}", (name, cfg.scenario_mode, cfg.scenario_strategy, n_act)
        r = store.get_or_run(
            f"{key}/a{args[3]}/{fp}", lambda a=args, s=seed: run_episode(cfg, kern(a[0]), *a, s)
        )
        (comparison if kind == "cmp" else scenarios).setdefault(name, []).append(r)
        prog.update(
            message=f"{key}: H_type {np.asarray(r['h_type'])[-1]:.2f} bit, "
            f"P(true) {np.asarray(r['m_true'])[-1]:.2f}, "
            f"outcomes {np.asarray(r['outcomes']).tolist()}"
        )
    comparison = {k: _stack(v) for k, v in comparison.items()}
    scenarios = {k: _stack(v) for k, v in scenarios.items()}
    passive = {}
    if "eraser" in cfg.scenarios and cfg.passive_iterations > 0:
        passive["eraser"] = [
            passive_fit(cfg, "eraser", cfg.seed * 1000 + i) for i in range(cfg.scenario_runs)
        ]
    checks = evaluate(comparison, scenarios, passive, float(np.deg2rad(cfg.sigma_r_deg)))
    calibration = calibrate_gamma(cfg)
    if calibration:
        checks["E6_gamma_calibration"] = {
            "configured_gamma": cfg.gamma,
            "ml_gamma_pooled": calibration["pooled_gamma"],
            **{f"ml_gamma_{s}": calibration[s]["gamma"] for s in cfg.gamma_calibration},
        }
    rows = []
    for s, v in comparison.items():
        for t in range(v["h_type"].shape[1]):
            rows.append(
                {
                    "experiment": f"door/{cfg.comparison_mode}/{s}",
                    "after action": t,
                    "H_type [bit]": _pm(v["h_type"][:, t]),
                    "P(true)": _pm(v["m_true"][:, t]),
                }
            )
    for s, v in scenarios.items():
        for t in range(v["h_type"].shape[1]):
            f = v["fractions"][:, t].mean(0)
            rows.append(
                {
                    "experiment": f"{s}/{cfg.scenario_mode}/{cfg.scenario_strategy}",
                    "after action": t,
                    "H_type [bit]": _pm(v["h_type"][:, t]),
                    "P(true)": _pm(v["m_true"][:, t]),
                    "fractions r/p/o/f": " ".join(f"{x:.2f}" for x in f),
                    "true std max": f"{v['spread'][:, t].mean(0).max():.3f}",
                }
            )
    cols = ["experiment", "after action", "H_type [bit]", "P(true)", "fractions r/p/o/f"]
    cols.append("true std max")
    table = format_table(rows, cols)
    plots = []
    if comparison:
        plots.append(plot_comparison(outdir, comparison))
    for s, v in scenarios.items():
        plots.append(plot_histograms(outdir, s, v))
    results = {
        "config": cfg.__dict__,
        "choices": {
            "sigma": "std 0.04 m, 30 deg (spec 2.4)",
            "manipulation": f"{cfg.likelihood}, gamma {cfg.gamma}/rad, folded angle",
            "log_c_free": {s: sensor_for(cfg, s).log_c_free for s in cfg.scenarios},
            "candidates": "7 lines in the grasped marker's frame (spec 5)",
            "resampling": f"stratified after every correction, jitter {cfg.jitter}",
            "entropy": "mixed KDE joint entropy, weighted resubstitution (spec 2.7)",
            "comparison_outcomes": cfg.comparison_mode,
            "scenario_outcomes": cfg.scenario_mode,
            "visual_poses": f"{cfg.visual_poses} new poses per correction (spec 6.14)",
            "passive_baseline": (
                f"BIC over rigid/prismatic/rotational, best of {cfg.passive_iterations} "
                f"MLESAC fits + {PASSIVE_REFINE_STEPS} damped-Newton refinement steps; "
                "free body not a candidate "
                "(its BIC reported for reference)"
            ),
        },
        "comparison": comparison,
        "scenarios": scenarios,
        "passive_bic": passive,
        "gamma_calibration": calibration,
        "checks": checks,
        "plots": plots,
        "wall_time_s": time.perf_counter() - t_start,
    }
    write_outputs(outdir, "articulation", results, table)
    store.close()
    return results


@hydra.main(config_path="../configs", config_name="articulation", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg = check_config(parse_config(OmegaConf.to_container(raw, resolve=True), ArticulationConfig))
    outdir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    run(cfg, outdir)


if __name__ == "__main__":
    main()
