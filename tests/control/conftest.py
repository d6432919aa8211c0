"""Shared linear-quadratic fixtures for the control tests."""

import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control.cost import ExactCost
from perceptjax.control.tvlg import TVLGDynamics


class LQProblem:
    """A controllable 3-state, 2-input discrete LTI system with quadratic cost."""

    def __init__(self, T=12):
        rng = np.random.default_rng(3)
        self.T, self.n, self.m = T, 3, 2
        dt = 0.1
        self.A = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt], [0.0, -0.2 * dt, 1.0 - 0.1 * dt]])
        self.B = np.array([[0.0, 0.0], [dt, 0.0], [0.3 * dt, dt]]) + 0.01 * rng.standard_normal(
            (3, 2)
        )
        self.Q = np.diag([1.0, 0.5, 0.2])
        self.R = np.diag([0.1, 0.2])
        self.x0 = np.array([1.0, -0.5, 0.3])
        A, B, Q, R = (jnp.asarray(a) for a in (self.A, self.B, self.Q, self.R))
        self.cost = ExactCost(lambda x, u, t: 0.5 * x @ Q @ x + 0.5 * u @ R @ u)
        self._AB = (A, B)

    def step(self, x, u):
        A, B = self._AB
        return A @ x + B @ u

    def dynamics(self, noise=1e-8):
        T, n = self.T, self.n
        fxu = np.broadcast_to(np.hstack([self.A, self.B]), (T - 1, n, n + self.m))
        return TVLGDynamics(
            fxu=jnp.asarray(fxu),
            fc=jnp.zeros((T - 1, n)),
            cov=noise * jnp.broadcast_to(jnp.eye(n), (T - 1, n, n)),
            x0_mean=jnp.asarray(self.x0),
            x0_cov=1e-6 * jnp.eye(n),
        )

    def lqr_gains(self):
        """Finite-horizon discrete LQR with stage cost at every t = 1..T."""
        P = np.zeros((self.n, self.n))
        gains = []
        for _ in range(self.T):
            Quu = self.R + self.B.T @ P @ self.B
            Qux = self.B.T @ P @ self.A
            K = -np.linalg.solve(Quu, Qux)
            P = self.Q + self.A.T @ P @ self.A + Qux.T @ K
            P = 0.5 * (P + P.T)
            gains.append(K)
        return np.stack(gains[::-1])


@pytest.fixture(scope="session")
def lq():
    return LQProblem()
