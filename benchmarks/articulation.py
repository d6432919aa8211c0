"""One full action-selection step over an articulation belief, side by side in one process:
``perceptjax`` (jitted, vmapped over particles, candidates and outcomes) vs a
straightforward NumPy implementation that loops over particles and candidates.

The step: success probabilities of all 7 candidate lines for all particles at the latest
grasp pose, then the KL information gain (and, with ``--entropy``, the expected KDE joint
entropy for both outcomes of every candidate). The belief is the real one after the door
demonstration (MLESAC initialisation + visual correction, 500 particles). Both
implementations' scores are checked to agree.

Usage::

    python benchmarks/articulation.py
    python benchmarks/articulation.py --particles 500 2000 --repeats 5
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.envs import articulated as env
from perceptjax.planning import action_selection as asel
from perceptjax.systems import articulation as ar

from _report import write_json  # isort: skip  (benchmarks/_report.py, beside this script)

jax.config.update("jax_enable_x64", True)


# --------------------------------------------------------------------------- NumPy peer
def _np_frame(a):
    u = np.eye(3)[np.argmin(np.abs(a))]
    b1 = u - (u @ a) * a
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(a, b1), a], axis=1)


def _np_success(model, pos, rot, axis, radius, gp, gr, d, gamma):
    if model == ar.RIGID:
        return 0.0
    if model == ar.FREE:
        return 1.0
    if model == ar.PRISMATIC:
        t = axis
    else:
        frame = _np_frame(axis)
        if radius < ar.SMALL_RADIUS:
            g = frame.T @ gr @ rot.T
            q = np.arctan2(g[1, 0] - g[0, 1], g[0, 0] + g[1, 1])
        else:
            s = frame.T @ (gp - pos)
            q = np.arctan2(s[1], s[0])
        c, sn = np.cos(q), np.sin(q)
        ph = pos + radius * frame @ np.array([c, sn, 0.0])
        t = np.cross(axis, ph - pos)
    nt = np.linalg.norm(t)
    if nt < 1e-12:
        phi = np.pi / 2
    else:
        phi = np.arccos(np.clip(t @ d / (nt * np.linalg.norm(d)), -1, 1))
        phi = min(phi, np.pi - phi)
    return np.exp(-gamma * phi)


def _np_mixed_entropy(canon, model, w):
    total = 0.0
    for m, d in enumerate(ar.CANONICAL_DIMS):
        idx = np.nonzero(model == m)[0]
        mass = w[idx].sum()
        point = -mass * np.log(mass) if mass > 0 else 0.0
        if d == 0 or len(idx) < 2 or mass <= 0:
            total += point
            continue
        x = canon[idx, :d]
        wt = w[idx] / mass
        mean = wt @ x
        std = np.maximum(np.sqrt(wt @ (x - mean) ** 2), 1e-3)
        h = len(idx) ** (-1.0 / (d + 4)) * std
        z = x / h
        sq = ((z[:, None] - z[None]) ** 2).sum(-1)
        log_k = -0.5 * sq - 0.5 * d * np.log(2 * np.pi) - np.log(h).sum()
        wi = w[idx]
        with np.errstate(divide="ignore"):
            lw = np.log(wi)
        a = log_k + lw[None]
        amax = a.max(1, keepdims=True)
        log_f = (amax + np.log(np.exp(a - amax).sum(1, keepdims=True)))[:, 0]
        total += -(wi[wi > 0] * log_f[wi > 0]).sum()
    return total


def numpy_step(parts, w, gp, gr, dirs, gamma, canon=None):
    n, a = len(w), len(dirs)
    pi = np.empty((a, n))
    for j in range(a):
        for i in range(n):
            pi[j, i] = _np_success(
                parts["model"][i], parts["position"][i], parts["rotation"][i],
                parts["axis"][i], parts["radius"][i], gp, gr, dirs[j], gamma,
            )  # fmt: skip
    p1 = pi @ w
    g = p1[:, None] * pi + (1 - p1)[:, None] * (1 - pi)
    ig = -(w[None] * np.log(np.maximum(g, 1e-300))).sum(1)
    if canon is None:
        return ig, None
    ee = np.empty(a)
    for j in range(a):
        l1, l0 = np.clip(pi[j], 1e-12, 1), np.clip(1 - pi[j], 1e-12, 1)
        w1, w0 = w * l1 / (w * l1).sum(), w * l0 / (w * l0).sum()
        ee[j] = p1[j] * _np_mixed_entropy(canon, parts["model"], w1) + (
            1 - p1[j]
        ) * _np_mixed_entropy(canon, parts["model"], w0)
    return ig, ee


def timeit(fn, repeats, *fn_args):
    """Median wall-clock seconds of ``fn(*fn_args)`` (results blocked on)."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*fn_args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--particles", type=int, nargs="+", default=[500])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--entropy", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    print(f"jax {jax.__version__} on {jax.devices()[0].device_kind}")
    sensor = ar.SensorParams()
    obj = env.ArticulatedObject("door", "threshold")
    demo = obj.demonstration(np.random.default_rng(0))
    track = ar.Track(jnp.asarray(demo.positions), jnp.asarray(demo.rotations))
    gp, gr = track.positions[-1], track.rotations[-1]
    dirs = ar.candidate_directions(gr)
    p_ref = track.positions[0]
    print(
        f"{'N':>6} {'criterion':>10} {'ours [s]':>10} {'numpy [s]':>10} {'ratio':>8} {'max |Δ|':>9}"
    )
    rows = []
    part = "one action-selection step, 7 candidates (door belief)"
    for n in args.particles:
        b = jax.jit(lambda k, n=n: asel.visual_correction(asel.init_belief(k, track, n), track))(
            jax.random.PRNGKey(0)
        )
        # a belief with every type present (as before the first action): flatten the
        # weights so that the step is not trivially dominated by one type
        b = b._replace(log_weights=jnp.full(n, -np.log(n)))
        w = np.exp(np.asarray(b.log_weights))
        parts = {k: np.asarray(v) for k, v in b.particles._asdict().items()}
        kl = jax.jit(lambda b: asel.action_scores("kl", b, gp, gr, dirs, p_ref, sensor))
        ent = jax.jit(lambda b: asel.action_scores("entropy", b, gp, gr, dirs, p_ref, sensor))
        canon = np.asarray(ar.canonical_vectors(b.particles, jnp.asarray(w), p_ref))
        np_args = (parts, w, np.asarray(gp), np.asarray(gr), np.asarray(dirs), sensor.gamma)
        ig_np, ee_np = numpy_step(*np_args, canon if args.entropy else None)
        jax.block_until_ready(kl(b))
        t_ours = timeit(kl, args.repeats * 10, b)
        t_np = timeit(numpy_step, args.repeats, *np_args)
        err = float(np.max(np.abs(np.asarray(kl(b)) - ig_np)))
        print(f"{n:>6} {'KL':>10} {t_ours:>10.4f} {t_np:>10.4f} {t_np / t_ours:>7.0f}x {err:>9.1e}")
        rows.append(_row(part, n, "KL", t_ours, t_np, err))
        if args.entropy:
            jax.block_until_ready(ent(b))
            t_ours = timeit(ent, args.repeats, b)
            t_np = timeit(numpy_step, args.repeats, *np_args, canon)
            err = float(np.max(np.abs(-np.asarray(ent(b)) - ee_np)))
            print(
                f"{n:>6} {'entropy':>10} {t_ours:>10.4f} {t_np:>10.4f} "
                f"{t_np / t_ours:>7.0f}x {err:>9.1e}"
            )
            rows.append(_row(part, n, "entropy", t_ours, t_np, err))
    if args.json:
        write_json(args.json, __file__, argv, rows)


def _row(part, n, criterion, t_ours, t_np, err):
    return {
        "part": part,
        "particles": n,
        "criterion": criterion,
        "ours [s]": t_ours,
        "numpy [s]": t_np,
        "numpy / ours": t_np / t_ours,
        "max |Δ|": err,
    }


if __name__ == "__main__":
    main()
