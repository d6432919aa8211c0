"""Filter throughput, side by side in one process: ours vs dynamax and filterpy (EKF), and
ours vs the ``particles`` library (particle filter).

1. EKF on the chapter-3 joint model (3 quadrotors + target: 13 states, 39 measurement
   rows, constant noise, every measurement delivered): ``perceptjax``'s generic EKF
   (``extended_kalman_filter`` + ``run_filter``), ``dynamax``'s
   ``extended_kalman_filter``, both jitted and vmapped over 1 / 100 / 10 000 independent
   filters, and ``filterpy``'s ``ExtendedKalmanFilter`` in a Python loop (run on at most
   ``--filterpy-max`` filters; its per-filter cost does not depend on the batch). The
   three estimates are checked to agree.
2. Bootstrap particle filter on the classic nonlinear growth model
   (``x' = x/2 + 25x/(1+x²) + 8cos(1.2t) + v``, ``y = x²/20 + w``), systematic
   resampling when ESS < N/2: ``perceptjax.estimation.particle_filter`` (one jitted
   ``lax.scan``) vs ``particles.SMC`` with the same model and resampling rule, for
   1e3 ... 1e6 particles. Both filters' mean estimates are compared with the truth.

Usage::

    python benchmarks/filters.py
    python benchmarks/filters.py --ekf-sizes 1 100 --pf-sizes 1000 100000

``particles`` pins ``numpy<2`` in its metadata but runs on numpy 2; install it next to jax
with ``pip install --no-deps particles==0.4 && pip install numba joblib scikit-learn``.
Prints throughputs (filter-steps/s, particle-steps/s) and the ratios.
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.belief import GaussianBelief
from perceptjax.estimation import (
    extended_kalman_filter,
    particle_filter,
    run_filter,
    run_particle_filter,
)
from perceptjax.io import format_table
from perceptjax.systems import multirobot as mr

from _report import best_of_interleaved, write_json  # isort: skip  (benchmarks/_report.py, beside this script)


def best_of(fn, repeats=3):
    return best_of_interleaved([fn], repeats)[0]


# --------------------------------------------------------------------------------- EKF


def tracking_problem(num_filters: int, steps: int, seed: int = 0):
    """Simulated measurement sequences [N, T, 39] and controls [T, 9] of the joint model."""
    scene = mr.TrackingScene()
    n = scene.num_robots
    rng = np.random.default_rng(seed)
    x0 = np.concatenate([mr.initial_robot_positions(n).ravel(), [0.0, 0.0, 0.2, 0.1]])
    r = np.asarray(mr.measurement_noise(jnp.asarray(x0), scene))
    q = np.asarray(mr.process_noise(scene))
    us = rng.uniform(-0.5, 0.5, (steps, 3 * n))
    a, h = mr.transition_matrix(scene), mr.measurement_matrix(scene)
    b = np.concatenate([scene.dt * np.eye(3 * n), np.zeros((4, 3 * n))])
    cq, cr = np.linalg.cholesky(q + 1e-15 * np.eye(len(q))), np.sqrt(np.diag(r))
    zs = np.empty((num_filters, steps, h.shape[0]))
    x = np.tile(x0, (num_filters, 1))
    for t in range(steps):
        x = x @ a.T + us[t] @ b.T + rng.normal(size=x.shape) @ cq.T
        zs[:, t] = x @ h.T + rng.normal(size=(num_filters, h.shape[0])) * cr
    p0 = np.diag(np.r_[np.full(3 * n, 0.05**2), [0.05**2] * 2, [0.1**2] * 2])
    return scene, x0, p0, q, r, us, zs


def ours_ekf(scene, q, r):
    filt = extended_kalman_filter(
        lambda x, u: mr.motion(x, u, scene), lambda x: mr.measure(x, scene), q, r
    )

    @jax.jit
    def run(x0, p0, us, zs):
        return jax.vmap(lambda z: run_filter(filt, GaussianBelief(x0, p0), us, z).means)(zs)

    return run


def dynamax_ekf(scene, q, r):
    from dynamax.nonlinear_gaussian_ssm import ParamsNLGSSM, extended_kalman_filter

    @jax.jit
    def run(x0, p0, us, zs):
        params = ParamsNLGSSM(
            initial_mean=x0,
            initial_covariance=p0,
            dynamics_function=lambda x, u: mr.motion(x, u, scene),
            dynamics_covariance=q,
            emission_function=lambda x, u: mr.measure(x, scene),
            emission_covariance=r,
        )

        def one(z):
            post = extended_kalman_filter(params, z, inputs=us)
            return post.filtered_means

        return jax.vmap(one)(zs)

    return run


def filterpy_ekf(scene, x0, p0, q, r, us, zs):
    """filterpy's EKF, one filter: predict ``x' = A x + B u`` (its ``predict``), then
    ``update`` with the linear H."""
    from filterpy.kalman import ExtendedKalmanFilter

    n = scene.num_robots
    a, h = mr.transition_matrix(scene), mr.measurement_matrix(scene)
    b = np.concatenate([scene.dt * np.eye(3 * n), np.zeros((4, 3 * n))])
    ekf = ExtendedKalmanFilter(dim_x=len(x0), dim_z=h.shape[0], dim_u=3 * n)
    ekf.x, ekf.P, ekf.F, ekf.Q, ekf.R, ekf.B = x0.copy(), p0.copy(), a, q, r, b
    out = np.empty((len(us), len(x0)))
    for t in range(len(us)):
        ekf.predict(u=us[t])
        ekf.update(zs[t], HJacobian=lambda _x: h, Hx=lambda x: h @ x)
        out[t] = ekf.x
    return out


def bench_ekf(sizes, steps, filterpy_max):
    rows = []
    scene, x0, p0, q, r, us, zs_all = tracking_problem(max(sizes), steps)
    args = [jnp.asarray(v) for v in (x0, p0, us)]
    ours, dyn = ours_ekf(scene, q, r), dynamax_ekf(scene, q, r)
    # dynamax conditions on y_0 first and predicts t -> t+1 with inputs[t+1]; ours predicts
    # with u_t then updates with z_t. So dynamax's prior is our one-step prediction from
    # x0 and its inputs are ours unchanged (inputs[0] unused).
    x1 = mr.transition_matrix(scene) @ x0 + np.r_[scene.dt * us[0], np.zeros(4)]
    a = mr.transition_matrix(scene)
    p1 = a @ p0 @ a.T + q
    us_dyn = jnp.asarray(us)
    for n in sizes:
        zs = jnp.asarray(zs_all[:n])
        t_ours, t_dyn = best_of_interleaved(
            [lambda zs=zs: ours(*args, zs),
             lambda zs=zs: dyn(jnp.asarray(x1), jnp.asarray(p1), us_dyn, zs)],
            repeats=10,
        )  # fmt: skip
        m_ours = np.asarray(ours(*args, zs))
        m_dyn = np.asarray(dyn(jnp.asarray(x1), jnp.asarray(p1), us_dyn, zs))
        k = min(n, filterpy_max)
        t0 = time.perf_counter()
        m_fp = np.stack([filterpy_ekf(scene, x0, p0, q, r, us, zs_all[i]) for i in range(k)])
        t_fp = (time.perf_counter() - t0) / k * n
        d_dyn = float(np.max(np.abs(m_ours - m_dyn)))
        d_fp = float(np.max(np.abs(m_ours[:k] - m_fp)))
        fs = n * steps
        rows.append(
            {
                "filters": n,
                "ours filter-steps/s": fs / t_ours,
                "dynamax filter-steps/s": fs / t_dyn,
                "filterpy filter-steps/s": fs / t_fp,
                "ours/dynamax": t_dyn / t_ours,
                "ours/filterpy": t_fp / t_ours,
                "max |Δ| dynamax": d_dyn,
                "max |Δ| filterpy": d_fp,
            }
        )
        print(f"[bench] EKF {n} filters done", flush=True)
    return rows


# ---------------------------------------------------------------------------------- PF

SIG_V, SIG_W = np.sqrt(10.0), 1.0


def growth_data(steps, seed=0):
    """x_0 ~ N(0, 5), x_t = f(x_{t-1}, t) + v for t >= 1; y_t observes x_t, t = 0..T-1."""
    rng = np.random.default_rng(seed)
    x, xs, ys = rng.normal(0, np.sqrt(5.0)), [], []
    for t in range(steps):
        if t > 0:
            x = 0.5 * x + 25 * x / (1 + x * x) + 8 * np.cos(1.2 * t) + SIG_V * rng.normal()
        xs.append(x)
        ys.append(x * x / 20 + SIG_W * rng.normal())
    return np.asarray(xs), np.asarray(ys)


def ours_pf(num_particles, steps, dtype=jnp.float64, vectorized=True):
    """Our bootstrap filter on the growth model; ``vectorized`` writes the model on the
    whole particle set (one key), otherwise per particle (vmapped, one key each)."""

    def propagate(key, x, t):
        # step 0 only weights the prior draw of x_0 (as particles' PX0 followed by PY)
        mean = 0.5 * x + 25 * x / (1 + x * x) + 8 * jnp.cos(1.2 * t)
        moved = mean + SIG_V * jax.random.normal(key, x.shape, x.dtype)
        return jnp.where(t > 0, moved, x)

    def log_lik(x, y):
        return -0.5 * ((y - x * x / 20) / SIG_W) ** 2

    filt = particle_filter(
        propagate, log_lik, resample_threshold=0.5, scheme="systematic", vectorized=vectorized
    )

    @jax.jit
    def run(key, ys):
        k0, k1 = jax.random.split(key)
        b0 = filt.init(jnp.sqrt(5.0).astype(dtype) * jax.random.normal(k0, (num_particles,), dtype))
        ts = jnp.arange(steps, dtype=dtype)
        _, means = run_particle_filter(filt, b0, ts, ys.astype(dtype), k1)
        return means

    return run


def particles_pf(num_particles, ys):
    import particles
    from particles import distributions as dists
    from particles import state_space_models as ssm

    class Growth(ssm.StateSpaceModel):
        def PX0(self):
            return dists.Normal(loc=0.0, scale=np.sqrt(5.0))

        def PX(self, t, xp):
            mean = 0.5 * xp + 25 * xp / (1 + xp**2) + 8 * np.cos(1.2 * t)
            return dists.Normal(loc=mean, scale=SIG_V)

        def PY(self, t, xp, x):
            return dists.Normal(loc=x**2 / 20, scale=SIG_W)

    fk = ssm.Bootstrap(ssm=Growth(), data=list(ys))
    pf = particles.SMC(
        fk=fk,
        N=num_particles,
        resampling="systematic",
        ESSrmin=0.5,
        store_history=False,
        collect=None,
        verbose=False,
    )
    means = []
    for _ in range(len(ys)):
        next(pf)
        w = pf.W
        means.append(np.sum(w * pf.X))
    return np.asarray(means)


def bench_pf(sizes, steps, particles_max_time, dtype, per_particle_max):
    rows = []
    xs, ys = growth_data(steps)
    if particles_max_time > 0:
        particles_pf(100, ys[:5])  # numba compiles the resampler on first use
    for n in sizes:
        key = jax.random.PRNGKey(0)
        y = jnp.asarray(ys, dtype)
        run = ours_pf(n, steps, dtype, vectorized=True)
        t_ours = best_of(lambda run=run, key=key, y=y: run(key, y))
        m_ours = np.asarray(run(key, y))
        row = {"particles": n, "dtype": jnp.dtype(dtype).name}
        if n <= per_particle_max:  # the per-particle (vmapped) model, same filter
            run_pp = ours_pf(n, steps, dtype, vectorized=False)
            row["ours per-particle model, particle-steps/s"] = (
                n * steps / best_of(lambda run_pp=run_pp, key=key, y=y: run_pp(key, y))
            )
        t_pt = None
        if particles_max_time > 0:
            t0 = time.perf_counter()
            m_pt = particles_pf(n, ys)
            t_pt = time.perf_counter() - t0
        row.update(
            {
                "ours ms/step": 1e3 * t_ours / steps,
                "ours particle-steps/s": n * steps / t_ours,
                "particles particle-steps/s": n * steps / t_pt if t_pt else None,
                "ours/particles": t_pt / t_ours if t_pt else None,
                "ours |x̂−x| mean": float(np.mean(np.abs(m_ours - xs))),
                "particles |x̂−x| mean": float(np.mean(np.abs(m_pt - xs))) if t_pt else None,
            }
        )
        rows.append(row)
        msg = f" ({t_pt:.1f} s for particles)" if t_pt else ""
        print(f"[bench] PF {n} particles done{msg}", flush=True)
        if t_pt and t_pt > particles_max_time:
            print("[bench] no more particles runs: the last one exceeded --pf-max-time")
            particles_max_time = 0.0
    return rows


def pf_components(sizes, dtype, repeats=5):
    """Where a filter step's time goes: each piece of one update alone, jitted, at N
    particles: the per-particle key split + propagate (vmapped) vs one vectorised draw,
    the likelihood + normalisation + ESS, the CDF search resampler
    (``searchsorted``, O(N log N)) vs the O(N) scatter-add one the filter uses, and the
    ancestor gather."""
    from perceptjax.estimation import particle as pf_mod

    rows = []
    for n in sizes:
        key = jax.random.PRNGKey(0)
        x = jax.random.normal(key, (n,), dtype) * 3
        lw = jax.nn.log_softmax(-0.5 * (x - 1.0) ** 2)
        w = jnp.exp(lw)
        idx = pf_mod.resample(key, lw, "systematic")

        def per_particle(key, x, n=n):
            keys = jax.random.split(key, n)
            return jax.vmap(lambda k, xi: 0.5 * xi + jax.random.normal(k, (), dtype))(keys, x)

        def vectorised(key, x):
            return 0.5 * x + jax.random.normal(key, x.shape, dtype)

        def weigh(x, lw):
            lw = pf_mod.normalize_log_weights(lw - 0.5 * (x - 1.0) ** 2)
            return lw, pf_mod.effective_sample_size(lw)

        def search(key, w, n=n):
            u = (jnp.arange(n, dtype=dtype) + jax.random.uniform(key, (), dtype)) / n
            return pf_mod._inverse_cdf(u, w)

        pieces = {
            "propagate, per-particle keys": (per_particle, (key, x)),
            "propagate, one draw": (vectorised, (key, x)),
            "likelihood + normalise + ESS": (weigh, (x, lw)),
            "resample, searchsorted": (search, (key, w)),
            "resample, O(N) scatter-add": (pf_mod._systematic, (key, w)),
            "gather ancestors": (lambda x, i: x[i], (x, idx)),
        }
        row = {"particles": n, "dtype": jnp.dtype(dtype).name}
        for name, (fn, fargs) in pieces.items():
            f = jax.jit(fn)
            row[f"{name} (µs)"] = 1e6 * best_of(lambda f=f, a=fargs: f(*a), repeats)
        rows.append(row)
        print(f"[bench] PF pieces at {n} done", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ekf-sizes", type=int, nargs="+", default=[1, 100, 1000])
    ap.add_argument("--ekf-steps", type=int, default=50)
    ap.add_argument("--filterpy-max", type=int, default=20)
    ap.add_argument("--pf-sizes", type=int, nargs="+", default=[1000, 10000, 100000, 1000000])
    ap.add_argument("--pf-steps", type=int, default=50)
    ap.add_argument("--pf-max-time", type=float, default=300.0,
                    help="then time ours alone (s; 0: never run particles)")  # fmt: skip
    ap.add_argument("--pf-per-particle-max", type=int, default=10**6,
                    help="also time the per-particle model up to this many particles")  # fmt: skip
    ap.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    ap.add_argument("--skip-ekf", action="store_true")
    ap.add_argument("--skip-pf", action="store_true")
    ap.add_argument("--pf-pieces", type=int, nargs="*", default=[],
                    help="also time the pieces of one update at these particle counts")  # fmt: skip
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.dtype(args.dtype)
    print(f"[bench] device: {jax.devices()[0].device_kind} ({jax.default_backend()}), {dtype}")
    rows = []
    if not args.skip_ekf:
        ekf = bench_ekf(args.ekf_sizes, args.ekf_steps, args.filterpy_max)
        print(format_table(ekf, list(ekf[0]), floatfmt=".3g"))
        rows += [
            {"part": f"EKF, chapter-3 joint model ({args.ekf_steps} steps, {dtype})", **r}
            for r in ekf
        ]
    if not args.skip_pf:
        pf = bench_pf(
            args.pf_sizes, args.pf_steps, args.pf_max_time, dtype, args.pf_per_particle_max
        )
        keys = list(dict.fromkeys(k for r in pf for k in r))
        print(format_table([{k: r.get(k) for k in keys} for r in pf], keys, floatfmt=".3g"))
        rows += [
            {"part": f"particle filter, growth model ({args.pf_steps} steps)", **r} for r in pf
        ]
    if args.pf_pieces:
        pieces = pf_components(args.pf_pieces, dtype)
        print(format_table(pieces, list(pieces[0]), floatfmt=".3g"))
        rows += [{"part": "particle filter, time of each piece of one update", **r}
                 for r in pieces]  # fmt: skip
    if args.json:
        write_json(args.json, __file__, argv, rows)


if __name__ == "__main__":
    main()
