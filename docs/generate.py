"""Renders the docs' result tables from the experiments' and benchmarks' JSON files.

    python docs/generate.py            # writes docs/generated/*.md
    python docs/generate.py --check    # exit 1 (listing them) if any committed file is stale
    python docs/generate.py --out DIR  # writes into DIR instead

Inputs: ``docs/results/<experiment>.json`` (the ``results.json`` of the default run of
``python experiments/<experiment>.py``) and ``benchmarks/results/<kind>.json``, one per
machine kind (written by ``python benchmarks/<b>.py --json benchmarks/results/<kind>.json``).
Outputs:
``docs/generated/{selfcal,tracking,articulation,pilqr,performance}.md``, included into the
pages with ``--8<-- "docs/generated/<name>.md"``. Standard library only (no JAX), and
deterministic: the same inputs give the same bytes.
"""

import argparse
import json
import math
import os
import re
import sys
from collections.abc import Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join("docs", "results")
BENCHMARKS = os.path.join("benchmarks", "results")
GENERATED = os.path.join("docs", "generated")
EXPERIMENTS = (
    "selfcal",
    "tracking",
    "articulation",
    "regrasping",
    "pilqr",
    "imitation",
    "imitation_pusher",
    "imitation_locomotion",
    "embedding",
    "embedding_transfer",
)

# experiments whose configs share a folder, and whose default config is named otherwise
CONFIG_FOLDERS = {"imitation_pusher": "imitation", "imitation_locomotion": "imitation"}
CONFIG_NAMES = {"imitation_locomotion": "imitation_walker"}


# --------------------------------------------------------------------------- formatting
def num(x, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; bools, None and strings as words."""
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "✅ true" if x else "❌ false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if 10**digits <= abs(x) < 1e9:  # no exponent for large numbers: 32768, not 3.277e+04
            return f"{x:.0f}"
        return format(x, f".{digits}g")
    if isinstance(x, list):
        return "[" + ", ".join(num(v, 3) for v in x) + "]"
    if isinstance(x, dict):
        if not x:
            return "—"
        return ", ".join(f"{k}: {num(v, 3)}" for k, v in x.items())
    return str(x)


def mean_std(xs) -> tuple[float, float]:
    """Mean and population standard deviation (as ``numpy.std``)."""
    m = sum(xs) / len(xs)
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / len(xs))


def pm(xs, decimals: int = 3) -> str:
    """``mean ± std`` in fixed point (as the experiments' own tables)."""
    m, s = mean_std(xs)
    return f"{m:.{decimals}f} ± {s:.{decimals - 1}f}"


def cell(v) -> str:
    return (v if isinstance(v, str) else num(v)).replace("|", "\\|").replace("\n", " ")


def table(rows: list[dict], columns: list[str] | None = None) -> str:
    """A markdown table of ``rows`` (dicts); columns default to the keys in first-seen order."""
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    out = [
        "| " + " | ".join(map(cell, columns)) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    out += ["| " + " | ".join(cell(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(out)


def flatten(d: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out += flatten(v, f"{prefix}{k}.")
        else:
            out.append((f"{prefix}{k}", v))
    return out


def choices_section(choices) -> list[str]:
    if not isinstance(choices, dict) or not choices:
        return []
    rows = [{"choice": f"`{k}`", "in this run": v} for k, v in choices.items()]
    return ["### Modelling choices (as recorded in the results)", "", table(rows), ""]


def checks_section(checks: dict | None) -> list[str]:
    if not checks:
        return []
    rows = [{"check": f"`{k}`", "value": v} for k, v in flatten(checks)]
    return ["### Checks", "", table(rows), ""]


def header(name: str, r: dict) -> list[str]:
    seconds = r.get("seconds")
    took = ""
    if isinstance(seconds, int | float):
        took = f", {seconds / 60:.0f} min" if seconds >= 120 else f", {seconds:.0f} s"
        took += " wall time"
    versions = r.get("versions") or r.get("packages")
    pkgs = f"; {num(versions)}" if isinstance(versions, dict) else ""
    return [
        f"Produced by `python experiments/{name}.py` (config "
        f"`configs/{CONFIG_FOLDERS.get(name, name)}/{CONFIG_NAMES.get(name, name)}.yaml`"
        f"{took}{pkgs}) from `docs/results/{name}.json`; regenerate with "
        "`python docs/generate.py`.",
        "",
    ]


# --------------------------------------------------------------------------- chapters
def render_selfcal(r: dict) -> list[str]:
    out = []
    runs = r["config"]["evaluation"]["mc_runs"]

    def stat(d, s, decimals):  # fixed point, as the experiment's own table
        return f"{d[s + '_mean']:.{decimals}f} ± {d[s + '_std']:.{decimals}f}"

    rows = [
        {
            "trajectory": name,
            "cost S1": s["cost_S1"],
            "final p_ip RMSE [m]": stat(s["p_ip"], "final", 4),
            "∫ p_ip RMSE [m s]": stat(s["p_ip"], "integrated", 3),
            "final b_a RMSE [m/s²]": stat(s["b_a"], "final", 4),
            "∫ b_a RMSE [m/s]": stat(s["b_a"], "integrated", 3),
        }
        for name, s in r["fig24"].items()
    ]
    out += [f"### Fig. 2.4: representative trajectories ({runs} EKF runs each)", ""]
    out += [table(rows), ""]
    ours = r["fig24"]["ours"]["p_ip"]["final_mean"]
    base = min(v["p_ip"]["final_mean"] for k, v in r["fig24"].items() if k != "ours")
    out += [
        f"Best baseline / ours, final p_ip RMSE: **{base / ours:.2f}×**. Mean NEES of ours "
        f"after 5 s: {r['nees_mean_after_5s']:.2f} (error-state dimension "
        f"{r['error_state_dim']}).",
        "",
    ]
    rows = []
    for fig, key in (("2.2", "fig22"), ("2.3", "fig23")):
        for group, points in (r.get(key) or {}).items():
            if points:
                rows.append(
                    {
                        "figure": fig,
                        "points": group,
                        "n": len(points),
                        "feasible": sum(bool(p["feasible"]) for p in points),
                        "mean cost S1": mean_std([p["cost_S1"] for p in points])[0],
                        "mean cost S2": mean_std([p["cost_S2"] for p in points])[0],
                        "mean final p_ip RMSE [m]": mean_std([p["final_p_ip"] for p in points])[0],
                        "mean final b_a RMSE [m/s²]": mean_std([p["final_b_a"] for p in points])[0],
                    }
                )
    if rows:
        out += ["### Figs. 2.2 and 2.3: initialisations vs optimised trajectories", ""]
        out += [
            f"Final RMSE: mean over {r['config']['evaluation']['fig22_runs']} EKF runs per point.",
            "",
        ]
        out += [table(rows), ""]
    if r.get("optimisation_timing"):
        rows = [
            {
                "initialisation": t["init"],
                "ours [s]": t["ours_wall_s"],
                "ours iterations": t["ours_iterations"],
                "covariance trace [s]": t["trace_wall_s"],
                "trace iterations": t["trace_iterations"],
                "ratio": f"{num(t['ratio'], 3)}×",
            }
            for t in r["optimisation_timing"]
        ]
        out += ["### Optimisation wall-clock: ours vs covariance trace", "", table(rows), ""]
    w = r.get("waypoint")
    if w and "ours" in w:
        rows = [
            {
                "quantity": f"{n} integrated RMSE",
                "min-snap": stat(w["min-snap"][n], "integrated", 3),
                "ours": stat(w["ours"][n], "integrated", 3),
                "ratio": w[f"ratio_integrated_{n}"],
                "Welch p": w[f"welch_p_{n}"],
            }
            for n in ("p", "p_ip")
        ]
        out += ["### Table 2.1: waypoint task", "", table(rows), ""]
        out += [
            f"Observability cost S1: min-snap {num(w['min_snap_cost'])} (feasible: "
            f"{'yes' if w['min_snap_feasible'] else 'no'}), ours {num(w['ours_cost'])}; "
            "ratio: min-snap / ours integrated RMSE; Welch p one-sided.",
            "",
        ]
    elif w:
        out += [f"Waypoint task: {w.get('error')}.", ""]
    return out


TRACKING_LABELS = {  # as perceptjax.planning.tracking_study.LABELS (not imported: no JAX)
    "level": "level-based 2D opt.",
    "lattice": "lattice",
    "random": "sampling",
    "no_occ": "3D opt. no occ.",
    "ours": "ours (3D opt.)",
}


def render_tracking(r: dict) -> list[str]:
    cfg = r["config"]
    n, h, summary = cfg["scene"]["num_robots"], cfg["horizon"], r["summary"]
    fig8 = "figure_eight" if "figure_eight" in cfg["targets"] else cfg["targets"][0]
    label = {m: TRACKING_LABELS.get(m, m) for m in cfg["methods"]}
    rows = []
    for t in cfg["targets"]:
        s = {m: summary[f"{t}/{m}/n{n}/h{h}"] for m in cfg["methods"]}
        for metric, name in (("avg_max_error_m2", "avg. max"), ("avg_error_m2", "avg.")):
            worst = max(v[metric] for v in s.values())
            rows.append(
                {"metric": f"{name} tracking error ({t}) [m²]"}
                | {label[m]: f"{v[metric]:.3g} ± {v[metric + '_std']:.2g}" for m, v in s.items()}
            )
            rows.append(
                {"metric": f"{name} rel. ({t})"}
                | {label[m]: f"{worst / v[metric]:.1f}×" for m, v in s.items()}
            )
    runs = cfg["runs"]
    out = [f"### Table 3.1: methods ({n} robots, horizon {h}, {runs} runs per target)", ""]
    out += [table(rows, ["metric", *label.values()]), ""]
    rows = []
    for t in cfg["targets"]:
        for m in cfg["methods"]:
            v = summary[f"{t}/{m}/n{n}/h{h}"]
            rows.append(
                {
                    "target": t,
                    "method": label[m],
                    "avg. error [m]": v["avg_error_m"],
                    "avg. max error [m]": v["avg_max_error_m"],
                    "mean cov. trace [m²]": v["mean_trace_m2"],
                    "occluded fraction": v["occluded_fraction"],
                    "low-altitude steps": v["low_altitude_steps"],
                    "mean iterations": v["mean_iterations"],
                }
            )
    out += ["### Per method: Euclidean errors, covariance, occlusion", "", table(rows), ""]
    team = r.get("team_size_avg_error_m2") or {}
    if len(team) > 1:
        rows = [{"robots": k, f"avg. error [m²], ours, {fig8}": v} for k, v in team.items()]
        out += ["### Team size (Fig. 3.6)", "", table(rows), ""]
    horizon = [
        {"horizon": k, f"avg. error [m²], ours, {fig8}": summary[key]["avg_error_m2"]}
        for k in cfg["horizons"]
        if (key := f"{fig8}/ours/n{n}/h{k}") in summary
    ]
    if len(horizon) > 1:
        out += ["### Horizon (Fig. 3.4)", "", table(horizon), ""]
    timing = r.get("timing") or {}
    if timing:
        rows = [
            {
                "planner": re.sub(r"^(\w+)_n(\d+)$", r"\1, \2 robots", k),
                "MPC step [ms]": f"{1e3 * v['mean_s']:.1f} ± {1e3 * v['std_s']:.1f}",
            }
            for k, v in timing.items()
        ]
        out += ["### MPC step time (filter + optimisation; dissertation: 156 ms)", ""]
        out += [table(rows), ""]
    budget = f"Sampling budget N_s of the sampling and lattice planners: {r['sampling_budget_Ns']}"
    t_ours = r.get("ours_plan_time_at_calibration_s")
    if isinstance(t_ours, int | float):
        budget += (
            f" (the largest power of two whose planning step is no slower than ours' "
            f"{1e3 * t_ours:.1f} ms optimisation)"
        )
    out += [budget + ".", ""]
    return out


def render_articulation(r: dict) -> list[str]:
    cfg = r["config"]
    out = []
    comp, sc = cfg["comparison"], cfg["scenarios"]
    rows = []
    for s, v in r["comparison"].items():
        for t in range(len(v["h_type"][0])):
            rows.append(
                {
                    "strategy": s,
                    "after action": t,
                    "H_type [bit]": pm([run[t] for run in v["h_type"]]),
                    "P(true type)": pm([run[t] for run in v["m_true"]]),
                }
            )
    out += [
        f"### Fig. 4.7: action selection strategies (door, {comp['mode']} outcomes, "
        f"{comp['runs']} runs)",
        "",
        table(rows),
        "",
    ]
    rows = []
    for s, v in r["scenarios"].items():
        for t in range(len(v["h_type"][0])):
            fractions = [mean_std([run[t][k] for run in v["fractions"]])[0] for k in range(4)]
            spread = [mean_std([run[t][k] for run in v["spread"]])[0] for k in range(9)]
            rows.append(
                {
                    "scene": s,
                    "after action": t,
                    "H_type [bit]": pm([run[t] for run in v["h_type"]]),
                    "P(true type)": pm([run[t] for run in v["m_true"]]),
                    "fractions r / p / o / f": " / ".join(f"{x:.2f}" for x in fractions),
                    "true-type param. std max": f"{max(spread):.3f}",
                }
            )
    out += [
        f"### Figs. 4.8–4.10: scenes ({sc['strategy']} selection, {sc['mode']} outcomes, "
        f"{sc['runs']} runs)",
        "",
        table(rows),
        "",
    ]
    passive = r.get("passive_bic") or {}
    if passive:
        rows = []
        for scene, runs in passive.items():
            for i, (best, bic) in enumerate(runs):
                rows.append({"scene": scene, "run": i, "BIC choice": best} | bic)
        out += ["### Passive baseline (R4): BIC per model type, lower is better", ""]
        note = (r.get("choices") or {}).get("passive_baseline")
        out += [f"{note}.", ""] if note else []
        out += [table(rows), ""]
    cal = r.get("gamma_calibration") or {}
    if cal:
        rows = [
            {"scene": k, "ML γ [1/rad]": v["gamma"]}
            for k, v in cal.items()
            if isinstance(v, dict) and "gamma" in v
        ]
        rows.append({"scene": "pooled", "ML γ [1/rad]": cal.get("pooled_gamma")})
        out += [
            f"### γ calibration (configured γ = {num(cfg['sensor']['gamma'])})",
            "",
            table(rows),
            "",
        ]
    return out


def render_regrasping(r: dict) -> list[str]:
    cfg = r["config"]
    objs, tr = r["objects"], r.get("transfer") or {}
    seeds = len(cfg["seeds"])
    rows = []
    for o, v in objs.items():
        acc, maj = v["cv_accuracy"], v["majority_rate"]
        rows.append(
            {
                "object": o,
                "CV accuracy": f"{acc['mean']:.3f} ± {acc['std']:.3f}",
                "majority class": f"{maj['mean']:.3f}",
                "random-grasp success": f"{v['random_success_s1']['mean']:.3f}",
            }
        )
    out = [
        f"### R1: stability prediction ({cfg['s1']['grasps']} grasps per object, "
        f"{cfg['s1']['folds']}-fold CV, {seeds} seed(s))",
        "",
        table(rows),
        "",
    ]
    rows = []
    for o, v in objs.items():
        s = v["success_after_regrasps"]["mean"]
        row = {"object": o, "trials": v["trials"][0]}
        row |= {
            ("no regrasp" if k == 0 else f"{k} regrasp(s)"): f"{100 * x:.1f}"
            for k, x in enumerate(s)
        }
        row["zero adj. (1)"] = f"{100 * v['zero_adjustment_1']['mean']:.1f}"
        row["permuted (1)"] = f"{100 * v['permuted_features_1']['mean']:.1f}"
        if o in tr:
            row["combined (1)"] = f"{100 * tr[o]['success']['mean'][1]:.1f}"
        rows.append(row)
    if "novel" in tr:
        nov = tr["novel"]["success"]["mean"]
        rows.append(
            {
                "object": "novel",
                "no regrasp": f"{100 * nov[0]:.1f}",
                "combined (1)": f"{100 * nov[1]:.1f}",
            }
        )
    out += [
        f"### R2 (Table 5.1): success % ({cfg['s3']['trials']} trials per object; controls "
        "of E4 and the combined policy with one regrasp)",
        "",
        table(rows),
        "",
    ]
    rows = []
    for o, v in objs.items():
        m = v["reps_mean_reward"]["mean"]
        rows.append(
            {
                "object": o,
                "mean reward per update": " ".join(f"{x:.2f}" for x in m),
                "rule stops after": v["reps_converged_at"][0],
            }
        )
    out += [
        f"### R4 (Fig. 5.4): REPS mean reward per update ({cfg['s2']['samples']} regrasp "
        f"samples per update, ε = {cfg['s2']['epsilon']})",
        "",
        table(rows),
        "",
    ]
    ceiling = r.get("linear_ceiling") or {}
    if ceiling:
        rows = [
            {
                "object, seed": k,
                "exact correction": f"{100 * v['success_exact']:.0f}",
                "least-squares W φ": f"{100 * v['success_linear_fit']:.0f}",
                "no adjustment": f"{100 * v['success_zero']:.0f}",
                "R² per output (x y z roll pitch yaw)": " ".join(f"{x:.2f}" for x in v["r2"]),
            }
            for k, v in ceiling.items()
        ]
        n = next(iter(ceiling.values()))
        out += [
            f"### Linear ceiling: regrasp success % of ground-truth-failed grasps (W fitted on "
            f"{n['n_fit']}, tested on {n['n_test']})",
            "",
            table(rows),
            "",
        ]
    if tr:
        out += [
            f"Combined network: {tr['network_parameters']} parameters, transfer examples "
            f"{' / '.join(str(x) for x in tr['examples'])} (cylinder / box / ball), test MSE "
            f"(standardised) {tr['test_mse']['mean']:.3f}.",
            "",
        ]
    return out


def render_pilqr(r: dict) -> list[str]:
    summary, conditions = r["summary"], r["conditions"]
    out = [f"### Task `{r['task']}`: last iteration (goal radius {num(r['goal_radius'], 3)})", ""]
    known = {"final_distance_mean", "success_mean", "global_final_distance_mean"}
    rows = []
    for alg, s in summary.items():
        extra = [k[: -len("_mean")] for k in s if k.endswith("_mean") and k not in known]
        extra = [k for k in extra if isinstance(s[k + "_mean"], list) and k + "_std" in s]
        if "global_final_distance_mean" in s:
            rows.append(
                {
                    "algorithm": f"mdgps-{alg} (network, {r['config']['test_episodes']} tests)",
                    "condition": "random",
                    "episodes": s["total_episodes"],
                    "final distance": f"{s['global_final_distance_mean']:.4f} ± "
                    f"{s['global_final_distance_std']:.4f}",
                    "success": f"{s['global_success_mean']:.0%}",
                }
            )
        for j, c in enumerate(conditions):
            row = {
                "algorithm": alg,
                "condition": c,
                "episodes": s["episodes_per_condition"],
                "final distance": f"{s['final_distance_mean'][j]:.4f} ± "
                f"{s['final_distance_std'][j]:.4f}",
                "success": f"{s['success_mean'][j]:.0%}",
            }
            for k in extra:
                row[k] = f"{s[k + '_mean'][j]:.4f} ± {s[k + '_std'][j]:.4f}"
            rows.append(row)
    for name, b in (r.get("baselines") or {}).items():
        best = b.get("best") or {}
        if best:
            rows.append(
                {
                    "algorithm": f"{name}, best of grid",
                    "condition": "random",
                    "episodes": int(best["episodes"][-1]),
                    "final distance": f"{best['final_distance'][-1]:.4f}",
                }
            )
    out += [table(rows), ""]
    seeds = r["config"].get("seeds", 1)
    out += [
        f"Mean ± std over {seeds} seed(s); success: fraction of the last iteration's samples.",
        "",
    ]

    history = r.get("history") or {}
    if history:
        curves = {}
        for alg, runs in history.items():
            for j, c in enumerate(conditions):
                per_seed = [[it[j] for it in run["final_distance"]] for run in runs]
                curves[f"{alg}, cond. {c}"] = [mean_std(v)[0] for v in zip(*per_seed, strict=True)]
        episodes = next(iter(history.values()))[0]["episodes_per_condition"]
        rows = [
            {"iteration": i + 1, "episodes per condition": e}
            | {k: f"{v[i]:.4f}" for k, v in curves.items()}
            for i, e in enumerate(episodes)
        ]
        out += ["### Learning curves: final distance per iteration (mean over seeds)", ""]
        out += [table(rows), ""]
    rows = [
        {
            "algorithm": alg,
            "episodes per condition": s["episodes_per_condition"],
            "total episodes": s["total_episodes"],
            "seconds per iteration": s["seconds_per_iteration"],
        }
        for alg, s in summary.items()
    ]
    out += ["### Samples and time", "", table(rows), ""]
    return out


# --------------------------------------------------------------------------- performance
def _machine_line(m: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in m.items() if v is not None)


def _seed_stat(v) -> str:
    """Mean ± std over seeds of the numbers in ``v`` (the mean alone for one seed)."""
    v = [x for x in v if isinstance(x, int | float)]
    if not v:
        return "–"
    mean = sum(v) / len(v)
    sd = (sum((x - mean) ** 2 for x in v) / len(v)) ** 0.5
    return f"{mean:.3f} ± {sd:.3f}" if len(v) > 1 else f"{mean:.3f}"


def render_embedding(r: dict) -> list[str]:
    cfg, runs = r["config"], r["runs"]

    rows = []
    for name, v in runs.items():
        reach = [sum(x) / len(x) for x in v["reach"]]
        rows.append(
            {
                "run": name,
                "eval return": _seed_stat(v["final_return"]),
                f"inference error (steps ≥ {cfg['eval']['error_from']})": _seed_stat(v["error"]),
                "E abs(z − μ_t)": _seed_stat(v["prior_error"]),
                "spread [m]": _seed_stat(v["spread"]),
                "reach": _seed_stat(reach),
                "goals ≥ 10 %": _seed_stat(v["goals_reached"]),
                "mean c_k": _seed_stat([h["mean_c"] for h in v["health"]]),
            }
        )
    out = [
        f"### Point-mass runs ({len(cfg['seeds'])} seed(s), {cfg['episodes']} training "
        f"episodes of {cfg['horizon']} steps each, goal radius {cfg.get('goal_radius', 0.2)} m)",
        "",
        table(rows),
        "",
    ]
    kl_rows = []
    for name, v in runs.items():
        for seed, k in zip(cfg["seeds"], v["kl"], strict=True):
            if len(k) > 1:
                kl_rows.append(
                    {"run": name, "seed": seed}
                    | {f"KL(p1‖p{j + 1})": f"{k[0][j]:.4f}" for j in range(1, len(k))}
                )
    if kl_rows:
        out += ["### Embedding KL between tasks (closed form, end of training)", ""]
        out += [table(kl_rows), ""]
    return out


def render_embedding_transfer(r: dict) -> list[str]:
    cfg, methods = r["config"], r["methods"]

    rows = []
    for name, v in methods.items():
        pre = v.get("pretrain_success", {})
        rows.append(
            {
                "method": name,
                "pre-training success": ", ".join(f"{k} {_seed_stat(x)}" for k, x in pre.items())
                or "–",
                "E7 spread [m]": _seed_stat(v.get("coverage_spread", [])),
                "E7 lifts": _seed_stat(v.get("coverage_lifts", [])),
                "transfer return": _seed_stat(v["transfer_return"]),
                "transfer success": _seed_stat(v["transfer_success"]),
                "mean c_k (transfer)": _seed_stat(v["mean_c"]),
            }
        )
    return [
        f"### {cfg['scene']} ({len(cfg['seeds'])} seed(s), {cfg['pretrain_episodes']} "
        f"pre-training and {cfg['transfer_episodes']} transfer episodes of "
        f"{cfg['horizon']} steps)",
        "",
        table(rows),
        "",
    ]


def render_imitation(r: dict) -> list[str]:
    cfg, runs = r["config"], r["runs"]

    def vec(v):
        return " ".join(f"{x:.2f}" for x in v)

    rows = []
    for name, v in runs.items():
        rows.append(
            {
                "run / seed": name,
                "success per intention": vec(v["success"]),
                "target per intention": " ".join(str(t) for t in v["modal_target"]),
                "consistency": vec(v["consistency"]),
                "same target (share of episodes)": f"{v['same_target_share']:.2f}",
                "predictor loss (end) / log K": (
                    f"{v['pred_loss_end']:.3f} / {v['log_k']:.3f}"
                    if v["log_k"] == v["log_k"]
                    else f"{v['pred_loss_end']:.3f}"
                ),
                "held-out D acc (end)": f"{v['d_acc_end']:.2f}",
                "purity": f"{v['purity']:.2f}" if "purity" in v else "–",
                "path classifier": (
                    f"{v['path_classifier']:.2f}" if "path_classifier" in v else "–"
                ),
            }
        )
    ex = r.get("expert", {})
    out = [
        f"### Reacher runs ({len(cfg['seeds'])} seed(s), {cfg['iterations']} iterations of "
        f"{cfg['learner']['num_envs']} episodes × {cfg['horizon']} steps; "
        f"{cfg['eval']['episodes']} test episodes per intention value, mean actions, "
        f"success within {cfg['eval']['success_radius']} m)",
        "",
        table(rows),
        "",
    ]
    tasks = [k for k in ex if k.startswith("targets_")]
    if tasks:
        out += ["### Experts and demonstrations", ""]
        out += [
            table(
                [
                    {
                        "task": k.replace("targets_", "") + " target(s)",
                        "pairs": ex[k]["pairs"],
                        "kept share": ex[k]["subsample"],
                        "expert within the success radius": f"{ex[k]['expert_success']:.2f}",
                        "expert mean final distance [m]": (
                            f"{ex[k]['expert_mean_final_distance']:.4f}"
                        ),
                    }
                    for k in tasks
                ]
            ),
            "",
        ]
    return out


def render_imitation_pusher(r: dict) -> list[str]:
    cfg, runs, demos = r["config"], r["runs"], r.get("demonstrations", {})

    def vec(v):
        return " / ".join(f"{x:.2f}" for x in v)

    rows = [
        {
            "run / seed": name,
            "grasp rate (intention 0 / 1)": vec(v["grasp_rate"]),
            "push rate (intention 0 / 1)": vec(v["push_rate"]),
            "switch: held / then in goal": f"{v['switch_grasped']:.2f} / {v['switch_rate']:.2f}",
            "purity": f"{v['purity']:.2f}",
            "predictor loss (end) / log K": f"{v['pred_loss_end']:.3f} / {v['log_k']:.3f}",
            "held-out D acc (end)": f"{v['d_acc_end']:.2f}",
        }
        for name, v in runs.items()
    ]
    out = [
        f"### Gripper-pusher runs ({len(cfg['seeds'])} seed(s), {cfg['iterations']} iterations "
        f"of {cfg['learner']['num_envs']} episodes × {cfg['horizon']} steps, "
        f"`{cfg['train_mode']}` resets; {cfg['eval']['episodes']} test starts of each kind "
        f"per intention, mean actions, goal radius {cfg['eval']['goal_radius']} m, switch at "
        f"step {cfg['eval']['switch_step']})",
        "",
        table(rows),
        "",
    ]
    if demos:
        out += [
            f"Demonstrations: {demos['pairs']} pairs; the scripted grasp expert holds the "
            f"block in {demos['expert_grasp_success']:.0%} of its episodes, the push expert "
            f"ends within the goal radius in {demos['expert_push_success']:.0%}.",
            "",
        ]
    return out


def render_imitation_locomotion(r: dict) -> list[str]:
    cfg, runs, experts = r["config"], r["runs"], r["experts"]
    skills = list(experts["ppo"])

    def mat(m):
        return " · ".join("/".join(f"{v:.2f}" for v in row) for row in m)

    rows = [
        {
            "run / seed": "experts (row k: expert k)",
            f"normalised return, rows = intentions ({' / '.join(skills)})": mat(experts["matrix"]),
            "assignment": "—",
            "best skill per row": "—",
            "purity": "—",
            "predictor loss (end) / log K": "—",
            "held-out D acc (end)": "—",
        }
    ]
    rows += [
        {
            "run / seed": name,
            f"normalised return, rows = intentions ({' / '.join(skills)})": mat(v["matrix"]),
            "assignment": " / ".join(v["assignment"]),
            "best skill per row": " / ".join(v["best_skill"]),
            "purity": f"{v['purity']:.2f}",
            "predictor loss (end) / log K": f"{v['pred_loss_end']:.3f} / {v['log_k']:.3f}",
            "held-out D acc (end)": f"{v['d_acc_end']:.2f}",
        }
        for name, v in runs.items()
    ]

    def kept(p):  # the evaluation return of the parameters kept as the expert
        return p["eval_return"][p["steps"].index(p["best_step"])]

    best = ", ".join(f"{s} {kept(experts['ppo'][s]):.1f}" for s in skills)
    e = cfg["expert"]
    return [
        f"### {cfg['robot']} runs ({len(cfg['seeds'])} seed(s), {cfg['iterations']} iterations "
        f"of {cfg['learner']['num_envs']} episodes × {cfg['horizon']} steps; "
        f"{cfg['eval']['episodes']} test episodes per intention, mean actions)",
        "",
        table(rows),
        "",
        f"Experts: brax PPO, {e['timesteps']} steps per skill on {e['num_envs']} envs "
        f"(episodes of {e['episode_length']} steps, early termination {e['terminate']}); the "
        f"kept evaluation's return {best}; {experts['pairs']} demonstration pairs "
        f"({e['episodes_per_skill']} episodes of {cfg['horizon']} steps per skill).",
        "",
    ]


def render_performance(benchmarks: dict[str, dict]) -> list[str]:
    out = [
        "Produced by `python benchmarks/<benchmark>.py … --json benchmarks/results/<kind>.json`"
        " (each table names its exact command) from `benchmarks/results/`, one file per "
        "machine kind; regenerate with `python docs/generate.py`.",
        "",
    ]
    if not benchmarks:
        return out + ["No benchmark results yet: `benchmarks/results/` is empty.", ""]
    for kind, b in benchmarks.items():
        m = b.get("machine", {})
        out += [f"### {kind}", "", f"Machine: {_machine_line(m)}.", ""]
        for part, entry in b.get("parts", {}).items():
            out += [f"**{part}**", "", f"`{entry.get('command', '')}`", ""]
            pm_ = entry.get("machine", m)
            if pm_ != m:
                out += [f"Machine of this run: {_machine_line(pm_)}.", ""]
            out += [table(entry.get("rows", [])), ""]
    return out


RENDERERS: dict[str, Callable[[dict], list[str]]] = {
    "selfcal": render_selfcal,
    "tracking": render_tracking,
    "articulation": render_articulation,
    "regrasping": render_regrasping,
    "pilqr": render_pilqr,
    "imitation": render_imitation,
    "imitation_pusher": render_imitation_pusher,
    "imitation_locomotion": render_imitation_locomotion,
    "embedding": render_embedding,
    "embedding_transfer": render_embedding_transfer,
}


def render_experiment(name: str, root: str = ROOT) -> str:
    path = os.path.join(root, RESULTS, f"{name}.json")
    if not os.path.exists(path):
        lines = [
            '!!! note "Not generated yet"',
            f"    `docs/results/{name}.json` does not exist yet: run `python experiments/"
            f"{name}.py`, copy its `results.json` there and run `python docs/generate.py`.",
            "",
        ]
    else:
        with open(path) as fh:
            r = json.load(fh)
        lines = header(name, r) + RENDERERS[name](r) + checks_section(r.get("checks"))
        lines += choices_section(r.get("choices"))
    return "\n".join(lines).rstrip() + "\n"


def load_benchmarks(root: str = ROOT) -> dict[str, dict]:
    folder = os.path.join(root, BENCHMARKS)
    out = {}
    if os.path.isdir(folder):
        for f in sorted(os.listdir(folder)):
            if f.endswith(".json"):
                with open(os.path.join(folder, f)) as fh:
                    out[f[: -len(".json")]] = json.load(fh)
    return out


def render_all(root: str = ROOT) -> dict[str, str]:
    """File name -> contents of every generated page."""
    pages = {f"{n}.md": render_experiment(n, root) for n in EXPERIMENTS}
    pages["performance.md"] = "\n".join(render_performance(load_benchmarks(root))).rstrip() + "\n"
    return pages


def _read(path: str) -> str:
    with open(path, encoding="utf-8") as fh:
        return fh.read()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale files")
    parser.add_argument("--out", default=None, help="output folder (default docs/generated)")
    args = parser.parse_args(argv)
    out = args.out or os.path.join(ROOT, GENERATED)
    pages = render_all()
    if args.check:
        stale = []
        for f, text in pages.items():
            path = os.path.join(out, f)
            if not os.path.exists(path) or _read(path) != text:
                stale.append(os.path.relpath(path, ROOT))
        if stale:
            print("stale (run python docs/generate.py):\n  " + "\n  ".join(stale))
            return 1
        print(f"docs/generated is up to date ({len(pages)} files)")
        return 0
    os.makedirs(out, exist_ok=True)
    for f, text in pages.items():
        with open(os.path.join(out, f), "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
    print(f"wrote {len(pages)} files to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
