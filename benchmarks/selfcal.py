"""Self-calibration benchmarks (dissertation ch. 2), side by side in one process.

1. Objective + gradient: the observability objective −σ_min(W_S1) vs the covariance-trace
   objective ∫ tr Σ_sc dt, both with exact JAX gradients, on the same trajectory space.
2. Full optimisation: the same SLSQP solver, initialisation and iteration budget.
3. IMU-GPS error-state EKF: our jitted, vmapped filter vs the same filter written with
   ``filterpy`` (NumPy nominal propagation, filterpy's covariance predict and EKF update)
   run in a Python loop, per Monte-Carlo run. Both use a single linearisation per update
   (filterpy has no iterated update) and their estimates are checked to agree.

``dynamax``'s ``extended_kalman_filter`` is not run: it filters an additive-Gaussian state
with a constant process-noise covariance and a measurement at every step, whereas this
model needs an error state on SO(3) (quaternion retraction), IMU noise that enters through
R(q) (state-dependent Q) and GPS at 1/10 of the IMU rate (masked updates).

Usage::

    python benchmarks/selfcal.py                 # default (T = 30 s, q = 15)
    python benchmarks/selfcal.py --maxiter 50 --runs 1 16 256

Prints absolute times for this machine and the ratios.
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.estimation import ImuGpsFilterConfig, imu_gps_error_state_ekf, run_filter
from perceptjax.io import format_table
from perceptjax.planning import selfcal as sc
from perceptjax.systems import quadrotor_imu_gps as quad

from _report import write_json  # isort: skip  (benchmarks/_report.py, beside this script)


def timeit(fn, repeats):
    fn()  # warm (compiled)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


# ----------------------------------------------------------------- NumPy/filterpy peer


def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _qmul(p, q):
    pw, pv, qw, qv = p[0], p[1:], q[0], q[1:]
    return np.concatenate([[pw * qw - pv @ qv], pw * qv + qw * pv + np.cross(pv, qv)])


def _qrot(q):
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _qexp(phi):
    a = np.linalg.norm(phi)
    if a < 1e-12:
        return np.concatenate([[1.0], 0.5 * phi])
    return np.concatenate([[np.cos(a / 2)], np.sin(a / 2) * phi / a])


def _dyn(x, u):
    q, bw, ba = x[6:10], x[10:13], x[13:16]
    vd = _qrot(q) @ (u[:3] - ba) - np.array([0, 0, quad.GRAVITY])
    qd = 0.5 * _qmul(q, np.concatenate([[0.0], u[3:] - bw]))
    return np.concatenate([x[3:6], vd, qd, np.zeros(9)])


def _strapdown(x, u0, u1, dt):
    um = 0.5 * (u0 + u1)
    k1 = _dyn(x, u0)
    k2 = _dyn(x + 0.5 * dt * k1, um)
    k3 = _dyn(x + 0.5 * dt * k2, um)
    k4 = _dyn(x + dt * k3, u1)
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    x[6:10] /= np.linalg.norm(x[6:10])
    return x


def filterpy_error_state_ekf(x0, cov0, imu, gps, mask, cfg: ImuGpsFilterConfig):
    """The error-state EKF of :func:`imu_gps_error_state_ekf` (one linearisation) with
    filterpy's ``ExtendedKalmanFilter`` holding the 18-D error state."""
    from filterpy.kalman import ExtendedKalmanFilter

    n, dt = cfg.noise, cfg.dt
    dens = np.array(
        [n.accel_std * dt**0.5] * 3
        + [n.gyro_std * dt**0.5] * 3
        + [n.gyro_bias_walk] * 3
        + [n.accel_bias_walk] * 3
    )
    qc = np.diag(dens**2)
    ekf = ExtendedKalmanFilter(dim_x=18, dim_z=3)
    ekf.P = np.array(cov0)
    ekf.R = np.eye(3) * n.gps_std**2
    x = np.array(x0)
    means = []
    for t in range(imu.shape[0] - 1):
        u0, u1 = imu[t], imu[t + 1]
        um = 0.5 * (u0 + u1)
        r = _qrot(x[6:10])
        f = np.zeros((18, 18))
        f[0:3, 3:6] = np.eye(3)
        f[3:6, 6:9] = -r @ _skew(um[:3] - x[13:16])
        f[3:6, 12:15] = -r
        f[6:9, 6:9] = -_skew(um[3:] - x[10:13])
        f[6:9, 9:12] = -np.eye(3)
        g = np.zeros((18, 12))
        g[3:6, 0:3] = -r
        g[6:9, 3:6] = -np.eye(3)
        g[9:12, 6:9] = np.eye(3)
        g[12:15, 9:12] = np.eye(3)
        fd = f * dt
        ekf.F = np.eye(18) + fd + 0.5 * fd @ fd
        ekf.Q = g @ qc @ g.T * dt
        ekf.x = np.zeros(18)
        ekf.predict()
        x = _strapdown(x, u0, u1, dt)
        if mask[t + 1]:
            rq = _qrot(x[6:10])

            def h_jac(_, rq=rq, p_ip=x[16:19]):
                h = np.zeros((3, 18))
                h[:, 0:3] = np.eye(3)
                h[:, 6:9] = -rq @ _skew(p_ip)
                h[:, 15:18] = rq
                return h

            ekf.update(gps[t + 1], h_jac, lambda _, x=x: x[0:3] + _qrot(x[6:10]) @ x[16:19])
            dx = ekf.x
            x = np.concatenate(
                [
                    x[:6] + dx[:6],
                    _qmul(x[6:10], _qexp(dx[6:9])),
                    x[10:13] + dx[9:12],
                    x[13:16] + dx[12:15],
                    x[16:19] + dx[15:18],
                ]
            )
            x[6:10] /= np.linalg.norm(x[6:10])
        means.append(x.copy())
    return np.stack(means)


# ------------------------------------------------------------------------------ main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--pieces", type=int, default=15)
    ap.add_argument("--maxiter", type=int, default=30, help="SLSQP iterations per optimisation")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--runs", type=int, nargs="+", default=[1, 16, 128])
    ap.add_argument("--filterpy-runs", type=int, default=2)
    ap.add_argument("--skip-optimisation", action="store_true")
    ap.add_argument("--json", metavar="PATH",
                    help="merge the rows into benchmarks/results/<kind>.json")  # fmt: skip
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    print(f"[bench] jax {jax.__version__} on {jax.devices()[0].device_kind}")

    space = sc.selfcal_space(args.duration, args.pieces)
    prob = sc.SelfCalProblem(space, quad.error_indices(("p", "p_ip")))
    key = jax.random.PRNGKey(0)
    lam0 = sc.sample_feasible(prob, key, sc.calibrate_scale(prob, key, 0.9), 1)[0]
    x = jnp.asarray(lam0)

    # 1. objective + gradient ---------------------------------------------------------
    rows = []
    comps = {}
    for name in ("observability", "covariance_trace"):
        t0 = time.perf_counter()
        comp = sc.compile_problem(prob, name)
        jax.block_until_ready(comp.value_and_grad(x))
        compile_s = time.perf_counter() - t0
        per = timeit(lambda c=comp: jax.block_until_ready(c.value_and_grad(x)), args.repeats)
        comps[name] = comp
        rows.append({"objective": name, "compile_s": compile_s, "value+grad_s": per})
    ratio_eval = rows[1]["value+grad_s"] / rows[0]["value+grad_s"]

    # 2. full optimisation ------------------------------------------------------------
    if not args.skip_optimisation:
        for row in rows:
            res = sc.optimize_trajectory(
                prob, lam0, row["objective"], maxiter=args.maxiter, compiled=comps[row["objective"]]
            )
            row.update(
                optimise_s=res.wall_time, iterations=res.iterations, evaluations=res.evaluations
            )
        ratio_opt = rows[1]["optimise_s"] / rows[0]["optimise_s"]
    print(format_table(rows, list(rows[0])))
    print(f"[bench] covariance-trace / observability, value+grad: {ratio_eval:.1f}x")
    if not args.skip_optimisation:
        print(
            f"[bench] covariance-trace / observability, full optimisation "
            f"({args.maxiter} SLSQP iterations max): {ratio_opt:.1f}x"
        )

    # 3. batched EKF vs filterpy ------------------------------------------------------
    cfg = ImuGpsFilterConfig(num_iter=1)
    filt = imu_gps_error_state_ekf(cfg)
    t, xs, us = sc.truth_along(prob, lam0)
    cov0 = sc.initial_covariance(prob)
    x0 = xs[0].at[10:19].set(0.0)

    def one_run(k):
        data = quad.synthesize_measurements(k, xs, us, cfg.noise, 10)
        pairs = jnp.stack([data.imu[:-1], data.imu[1:]], axis=1)
        return run_filter(filt, filt.init(x0, cov0), pairs, data.gps[1:], data.gps_mask[1:]).means

    batched = jax.jit(jax.vmap(one_run))
    steps = t.size - 1
    erows = []
    for r in args.runs:
        keys = jax.random.split(jax.random.PRNGKey(1), r)
        per = timeit(
            lambda keys=keys: jax.block_until_ready(batched(keys)), max(1, args.repeats // 2)
        )
        erows.append(
            {
                "filter": f"perceptjax vmap x{r}",
                "runs": r,
                "s_per_run": per / r,
                "run_steps_per_s": r * steps / per,
            }
        )

    keys = jax.random.split(jax.random.PRNGKey(1), args.filterpy_runs)
    ours = np.asarray(batched(keys))
    t0 = time.perf_counter()
    worst = 0.0
    for i in range(args.filterpy_runs):
        data = quad.synthesize_measurements(keys[i], xs, us, cfg.noise, 10)
        ref = filterpy_error_state_ekf(
            np.asarray(x0),
            np.asarray(cov0),
            np.asarray(data.imu),
            np.asarray(data.gps),
            np.asarray(data.gps_mask),
            cfg,
        )
        worst = max(worst, float(np.max(np.abs(ref[:, 16:19] - ours[i, :, 16:19]))))
    per = (time.perf_counter() - t0) / args.filterpy_runs
    erows.append(
        {
            "filter": "filterpy loop",
            "runs": args.filterpy_runs,
            "s_per_run": per,
            "run_steps_per_s": steps / per,
        }
    )
    print(f"[bench] IMU-GPS error-state EKF, {steps} IMU steps per run, GPS every 10th")
    print(format_table(erows, list(erows[0])))
    print(f"[bench] filterpy and perceptjax lever-arm estimates agree to {worst:.2e} m")
    for row in erows[:-1]:
        print(f"[bench] {row['filter']}: {per / row['s_per_run']:.1f}x filterpy throughput")
    if args.json:
        out = [{"part": "objective + gradient", **r} for r in rows]
        out.append(
            {"part": "ratios", "quantity": "covariance trace / observability, value+grad"}
            | {"ratio": ratio_eval}
        )
        if not args.skip_optimisation:
            out.append(
                {"part": "ratios", "quantity": "covariance trace / observability, optimisation"}
                | {"ratio": ratio_opt, "SLSQP iterations max": args.maxiter}
            )
        for r in erows:
            ratio = per / r["s_per_run"]
            out.append(
                {"part": f"IMU-GPS error-state EKF ({steps} IMU steps per run)", **r}
                | {"vs filterpy": ratio, "max |Δ p_ip| vs filterpy [m]": worst}
            )
        write_json(args.json, __file__, argv, out)


if __name__ == "__main__":
    main()
