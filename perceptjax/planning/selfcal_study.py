"""The self-calibration study of dissertation ch. 2 (Figs. 2.2-2.4, Table 2.1): its config
schema, the optimisation unit, the summaries of the EKF evaluations, the claim checks and
the text report. ``experiments/selfcal.py`` wires these to the shared harness.

Notation: ``λ`` (``lam``) null-space weights of a trajectory; S1 = {p, p_ip} and
S2 = {p, b_a} the error-state sets of the observability objective; "ours" are trajectories
optimised for S1, "trace" those optimised for the covariance-trace baseline.
"""

import hashlib
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np

from perceptjax.core.checks import (
    Count,
    Fraction,
    NonNegative,
    NonNegInt,
    Range,
    Real,
    check_at_least,
)
from perceptjax.core.stats import welch
from perceptjax.io.experiment import unit_key
from perceptjax.io.results import format_table
from perceptjax.planning import selfcal as sc

__all__ = [
    "CHOICES",
    "EvaluationConfig",
    "InitConfig",
    "SelfCalStudyConfig",
    "WaypointConfig",
    "acceptance_checks",
    "describe_optimisation",
    "fig24_summary",
    "feasible_by_cost",
    "num_steps",
    "optimisation_key",
    "optimise",
    "report",
    "representatives",
    "result_dict",
    "scatter_point",
    "summarize",
    "timing_rows",
    "waypoint_comparison",
]

STATES = ("p", "p_ip", "b_a", "b_omega")

#: a fraction strictly between 0 and 1
OpenFraction = Annotated[float, Range(gt=0, lt=1)]


@dataclass(frozen=True)
class InitConfig:
    """Initialisations (spec §4.2): random N(0, s²) weights with s bisected so that about
    ``random_feasible_fraction`` are feasible; PL-random ones with s for
    ``pl_feasible_fraction`` and peak utilisation ≥ ``pl_min_utilisation``; how many of
    each, and how many of the best of ours are re-optimised for the trace baseline."""

    # target of a bisection on the feasible fraction: 0 or 1 would drive the scale to a bound
    random_feasible_fraction: OpenFraction = 0.9
    pl_feasible_fraction: OpenFraction = 0.2
    # feasible samples have peak utilisation <= 1, so a threshold above 1 keeps none
    pl_min_utilisation: Fraction = 0.8
    num_random_inits: Count = 3
    num_pl_inits: Count = 3
    num_trace_inits: NonNegInt = 1  # 0: no covariance-trace baseline

    def validate(self) -> None:
        check_at_least(self, ("num_random_inits", "num_pl_inits"), 1)
        check_at_least(self, ("num_trace_inits",), 0)


@dataclass(frozen=True)
class EvaluationConfig:
    """Monte-Carlo EKF runs per Fig. 2.2/2.3 point and per Fig. 2.4 representative."""

    fig22_runs: Count = 5
    mc_runs: Count = 20

    def validate(self) -> None:
        check_at_least(self, ("fig22_runs", "mc_runs"), 1)


@dataclass(frozen=True)
class WaypointConfig:
    """Table 2.1 waypoint task (spec §4.3): waypoints ``points`` at ``times``, the best
    feasible of ``restarts`` optimisations from min-snap perturbed by ``perturbation``,
    each trajectory evaluated with ``runs`` EKF runs."""

    enabled: bool = True
    times: tuple[NonNegative, ...] = (0.0, 12.5, 25.0, 37.5, 50.0)
    points: tuple[tuple[Real, Real, Real], ...] = (
        (0, 0, 10),
        (15, 0, 12),
        (15, 15, 10),
        (0, 15, 12),
        (5, 5, 10),
    )
    pieces_per_segment: Count = 4
    restarts: Count = 2
    perturbation: NonNegative = 0.3  # 0: every restart starts at min-snap itself
    runs: Count = 20

    def space(self, trajectory: sc.SpaceConfig):
        """The waypoint space with the degree and continuity of ``trajectory``."""
        return sc.waypoint_space(
            np.asarray(self.points, float),
            np.asarray(self.times, float),
            self.pieces_per_segment,
            trajectory.degree,
            trajectory.continuity,
        )


@dataclass(frozen=True)
class SelfCalStudyConfig:
    """``configs/selfcal/selfcal.yaml``: one config group per field that is a config."""

    seed: NonNegInt = 0
    trajectory: sc.SpaceConfig = field(default_factory=sc.SpaceConfig)
    problem: sc.ProblemConfig = field(default_factory=sc.ProblemConfig)
    limits: sc.PhysicalLimits = sc.PhysicalLimits()
    solver: sc.SolverConfig = field(default_factory=sc.SolverConfig)
    init: InitConfig = field(default_factory=InitConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)
    waypoint: WaypointConfig = field(default_factory=WaypointConfig)
    compilation_cache: bool = True
    progress: bool = True


def num_steps(cfg: SelfCalStudyConfig) -> int:
    """Progress steps of a run: optimisations, EKF evaluations and waypoint steps."""
    r, p, t = cfg.init.num_random_inits, cfg.init.num_pl_inits, cfg.init.num_trace_inits
    optimisations = 2 * r + p + t
    evaluations = 3 * r + 2 * p + 2 + 5 + (t > 0)
    waypoint = cfg.waypoint.restarts + 2 if cfg.waypoint.enabled else 0
    return optimisations + evaluations + waypoint


# ------------------------------------------------------------------- the optimisation unit


def result_dict(res: sc.OptimizationResult) -> dict:
    """The arrays of an optimisation that a unit stores (and restores exactly)."""
    return {
        "lam": np.asarray(res.lam),
        "cost": np.asarray(res.cost),
        "initial_cost": np.asarray(res.initial_cost),
        "wall_time": np.asarray(res.wall_time),
        "iterations": np.asarray(res.iterations),
        "max_violation": np.asarray(res.max_violation),
    }


def optimise(problem, lam0, objective: str, solver: sc.SolverConfig, compiled=None) -> dict:
    """One SLSQP optimisation from ``lam0`` as a unit result (:func:`result_dict`)."""
    res = sc.optimize_trajectory(problem, lam0, objective, solver.maxiter, solver.tol, compiled)
    return result_dict(res)


def optimisation_key(name: str, lam0, objective: str, *settings) -> str:
    """Checkpoint key of the optimisation ``name``: it carries the initial weights and the
    settings (space, problem, limits, solver) the result depends on."""
    digest = hashlib.sha1(np.ascontiguousarray(lam0, np.float64).tobytes()).hexdigest()[:12]
    return unit_key(name, objective, digest, *settings)


def describe_optimisation(r: dict) -> str:
    return (
        f"cost {float(r['initial_cost']):.4g} -> {float(r['cost']):.4g} "
        f"({float(r['wall_time']):.1f}s)"
    )


# --------------------------------------------------------------------------- summaries


def summarize(ev: sc.EkfEvaluation) -> dict:
    """Mean and std over runs of the final and integrated RMSE of each state."""
    out = {}
    for name in STATES:
        out[name] = {
            "final_mean": float(ev.final[name].mean()),
            "final_std": float(ev.final[name].std()),
            "integrated_mean": float(ev.integrated[name].mean()),
            "integrated_std": float(ev.integrated[name].std()),
        }
    return out


def scatter_point(problem, lam, ev: sc.EkfEvaluation, cost_s1, cost_s2) -> dict:
    """A Fig. 2.2 / 2.3 point: both costs, final p_ip and b_a RMSE and feasibility."""
    return {
        "cost_S1": float(cost_s1(lam)),
        "cost_S2": float(cost_s2(lam)),
        "final_p_ip": float(ev.final["p_ip"].mean()),
        "final_b_a": float(ev.final["b_a"].mean()),
        "feasible": bool(sc.is_feasible(problem, lam)),
    }


def feasible_by_cost(problem, optimised: dict) -> list:
    """``[(kind, i, result)]`` of the optimised ``{kind: [result]}`` that satisfy the
    physical limits, lowest cost first (representatives and trace initialisations come
    from feasible solutions only)."""
    entries = [(kind, i, r) for kind, rs in optimised.items() for i, r in enumerate(rs)]
    feasible = [e for e in entries if sc.is_feasible(problem, e[2]["lam"])]
    if not feasible:
        raise RuntimeError("no optimised trajectory satisfies the physical limits")
    return sorted(feasible, key=lambda e: float(e[2]["cost"]))


def representatives(ours, trace_runs, inits: dict, heuristics: dict, cost) -> dict:
    """Fig. 2.4 trajectories: the lowest-cost one for optimised methods, the median-cost
    one for the random initialisations ``inits`` (``{"PL-random": …, "random": …}``)."""

    def median_cost(lams):
        c = np.array([float(cost(lam)) for lam in lams])
        return lams[int(np.argsort(c)[len(c) // 2])]

    reps = {"ours": ours[0][2]["lam"]}
    if trace_runs:
        reps["trace"] = min(trace_runs, key=lambda e: float(cost(e[2]["lam"])))[2]["lam"]
    reps["PL-random"] = median_cost(inits["PL-random"])
    reps["star"] = heuristics["star"]
    reps["figure-eight"] = heuristics["figure-eight"]
    reps["random"] = median_cost(inits["random"])
    return reps


def fig24_summary(problem, reps: dict, evals: dict, cost) -> dict:
    out = {name: summarize(ev) for name, ev in evals.items()}
    for name, lam in reps.items():
        out[name]["cost_S1"] = float(cost(lam))
        out[name]["utilisation"] = sc.constraint_utilisation(problem, lam)
    return out


def timing_rows(ours, trace_runs) -> list:
    """Wall-clock and iterations of ours vs the trace baseline from the same init."""
    by_key = {f"{k}{i}": r for k, i, r in ours}
    rows = []
    for kind, i, tr in trace_runs:
        o = by_key[f"{kind}{i}"]
        rows.append(
            {
                "init": f"{kind}{i}",
                "ours_wall_s": float(o["wall_time"]),
                "trace_wall_s": float(tr["wall_time"]),
                "ratio": float(tr["wall_time"]) / float(o["wall_time"]),
                "ours_iterations": int(o["iterations"]),
                "trace_iterations": int(tr["iterations"]),
            }
        )
    return rows


def waypoint_comparison(ev_ms: sc.EkfEvaluation, ev_ours: sc.EkfEvaluation) -> dict:
    """Table 2.1: integrated-RMSE ratios min-snap / ours and one-sided Welch p-values."""
    out = {}
    for name in ("p", "p_ip"):
        a, b = ev_ms.integrated[name], ev_ours.integrated[name]
        out[f"ratio_integrated_{name}"] = float(a.mean() / b.mean())
        out[f"welch_p_{name}"] = welch(a, b, alternative="greater")
    return out


def acceptance_checks(fig24: dict, waypoint: dict | None, calibration) -> dict:
    """The chapter's headline claims, evaluated on this run's numbers."""
    ours = fig24["ours"]
    heur = [k for k in ("figure-eight", "star", "random", "PL-random") if k in fig24]
    b_a0 = float(np.sqrt(np.mean(np.square(calibration.b_a))))  # initial estimate is 0
    checks = {
        "ours_lowest_final_p_ip_vs_heuristics": all(
            ours["p_ip"]["final_mean"] < fig24[k]["p_ip"]["final_mean"] for k in heur
        ),
        "ours_final_b_a_over_initial": ours["b_a"]["final_mean"] / b_a0,
        "ours_final_b_a_below_10pct": ours["b_a"]["final_mean"] < 0.1 * b_a0,
    }
    if waypoint and "ours" in waypoint:
        checks["waypoint_p_ip_ratio_at_least_2"] = waypoint["ratio_integrated_p_ip"] >= 2.0
        checks["waypoint_p_improved"] = (
            waypoint["ratio_integrated_p"] > 1.0 and waypoint["welch_p_p"] < 0.01
        )
    return checks


CHOICES = {
    "quaternion": "Hamilton, scalar first; R = R(q) maps IMU to world; R = R_hat Exp(dtheta)",
    "gravity": "[0, 0, 9.81] m/s^2, world z up",
    "taylor": "order n = 3, horizon 0.1 s, u frozen at each expansion point",
    "gramian_grid": "trapezoid rule, 0.05 s grid, dt-weighted",
    "constraints": "20 Hz grid; c/g <= 1.5, |w| <= pi rad/s, |w_dot| <= 5 rad/s^2, c >= 0.1 g",
    "trajectory": "T = 30 s, 15 pieces, degree 6, C^4; rest at both ends; start yaw 0, end free",
    "time_scaling": "alpha = max(1, longest piece); local scaled time per piece",
    "null_space": "orthonormal SVD basis, pseudo-inverse particular solution",
    "optimiser": (
        "SciPy SLSQP with exact JAX gradients and constraint Jacobians; objective divided "
        "by |o(lambda0)|; constraints aggregated per piece by log-sum-exp (beta = 100) and "
        "tightened by 1 % of each limit; the best feasible iterate is kept if the last "
        "one is infeasible"
    ),
    "random": "N(0, s^2) null-space weights, s bisected for ~90 % feasible; redraw infeasible",
    "pl_random": "s bisected for ~20 % feasible; keep feasible with peak utilisation >= 0.8",
    "heuristics": "figure-eight and pentagram (20 m) on a rest-to-rest minimum-jerk phase, "
    "yaw (pi/2) sin(2 pi t/10), least-squares projected onto the space",
    "ekf": "error-state iterated EKF, 3 iterations, IMU 100 Hz (RK4 strapdown, inputs "
    "linearly interpolated), GPS 10 Hz, Joseph update, F_d to 2nd order",
    "noise": "accel 0.05 m/s^2, gyro 0.005 rad/s per sample; bias walks 1e-4, 1e-5; GPS 0.2 m",
    "initial_std": "p 0.2, v 0.1, theta 0.05, b_w 0.02, b_a 0.1, p_ip 0.2; truth for p,v,q",
    "trace_baseline": "tr of b_w, b_a, p_ip blocks, covariance along noise-free nominal",
    "representatives": "lowest cost for optimised methods, median cost for random ones",
    "waypoints": "spec 4.3 waypoints, 4 pieces/segment, rest at both ends, yaw(0) = 0",
    "rmse": "sqrt(mean over 3 axes of squared error); mean +- std over runs",
}


def report(r: dict) -> str:
    """The text table of a ``results.json`` dict (Fig. 2.4, timing, Table 2.1, checks)."""

    def pm(d, stat, fmt):
        return f"{d[stat + '_mean']:{fmt}}±{d[stat + '_std']:{fmt}}"

    rows = [
        {
            "trajectory": name,
            "cost_S1": s["cost_S1"],
            "final p_ip [m]": pm(s["p_ip"], "final", ".4f"),
            "int p_ip [m s]": pm(s["p_ip"], "integrated", ".3f"),
            "final b_a [m/s2]": pm(s["b_a"], "final", ".4f"),
            "int b_a": pm(s["b_a"], "integrated", ".3f"),
        }
        for name, s in r["fig24"].items()
    ]
    cols = list(rows[0])
    mc_runs = r["config"]["evaluation"]["mc_runs"]
    out = [
        f"Fig. 2.4: representative trajectories ({mc_runs} EKF runs each)",
        format_table(rows, cols),
    ]
    ours = r["fig24"]["ours"]["p_ip"]["final_mean"]
    base = min(v["p_ip"]["final_mean"] for k, v in r["fig24"].items() if k != "ours")
    out.append(f"best baseline / ours, final p_ip RMSE: {base / ours:.2f}x")
    out.append(
        f"mean NEES of ours after 5 s: {r['nees_mean_after_5s']:.2f} "
        f"(error-state dim {r['error_state_dim']})"
    )
    for t in r["optimisation_timing"]:
        out.append(
            f"optimisation wall-clock, init {t['init']}: ours {t['ours_wall_s']:.1f}s "
            f"({t['ours_iterations']} it), covariance trace {t['trace_wall_s']:.1f}s "
            f"({t['trace_iterations']} it), ratio {t['ratio']:.1f}x"
        )
    w = r.get("waypoint")
    if w and "ours" in w:
        rows = [
            {
                "quantity": f"{n} integrated RMSE",
                "min-snap": pm(w["min-snap"][n], "integrated", ".3f"),
                "ours": pm(w["ours"][n], "integrated", ".3f"),
                "ratio": w[f"ratio_integrated_{n}"],
                "Welch p": w[f"welch_p_{n}"],
            }
            for n in ("p", "p_ip")
        ]
        out += [
            "",
            "Table 2.1: waypoint task",
            format_table(rows, ["quantity", "min-snap", "ours", "ratio", "Welch p"]),
        ]
    elif w:
        out.append(f"waypoint task: {w.get('error')}")
    if "checks" in r:
        out += ["", "checks:"] + [f"  {k}: {v}" for k, v in r["checks"].items()]
    return "\n".join(out)
