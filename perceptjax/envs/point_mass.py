"""A damped 2-D point mass driven to a goal: the trivial fast environment for tests.

State ``x = [p (2), v (2), g (2)]`` (position, velocity, goal), action ``u ∈ [-1, 1]²``,
``v' = v + dt (gain·u − damping·v)``, ``p' = p + dt v'`` (semi-implicit Euler, dt 0.05 s).
Cost: ``w_t ℓ_{1,0.1}(p − g)`` with ``w_t = (t+1)/T`` plus ``½·10⁻³ ‖u‖²``. Pure JAX, no
physics engine, so a learner runs end to end in seconds. Follows :mod:`perceptjax.envs.base`.
"""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from perceptjax.control.cost import RobustCost, RobustTerm
from perceptjax.envs.base import ControlTask, register

DT = 0.05


class PointMass(ControlTask, Env):
    """Point mass with four fixed conditions (starts at the corners of a square, goal at 0);
    ``reset`` draws a uniform start in the square (the goal stays at 0)."""

    def __init__(self, horizon: int = 30, gain: float = 4.0, damping: float = 0.5):
        self.horizon = int(horizon)
        self.gain, self.damping = float(gain), float(damping)
        self.starts = jnp.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
        self.num_conditions = 4
        T = self.horizon
        self.cost = RobustCost(
            terms=(
                RobustTerm(
                    lambda x, u, t: x[:2] - x[4:6], 1.0, 0.1, lambda t: (t + 1.0) / T, "goal"
                ),
            ),
            torque_weight=1e-3,
        )

    @property
    def observation_size(self) -> int:
        return 6

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jax"

    state_size = 6

    def _state(self, x):
        zero = jnp.zeros((), x.dtype)
        return State(
            pipeline_state=x,
            obs=x,
            reward=zero,
            done=zero,
            metrics={"final_distance": zero},
            info={"t": jnp.zeros((), jnp.int32)},
        )

    def reset(self, rng: jax.Array) -> State:
        p = jax.random.uniform(rng, (2,), minval=-1.0, maxval=1.0)
        return self._state(jnp.concatenate([p, jnp.zeros(4, p.dtype)]))

    def reset_to(self, condition) -> State:
        p = self.starts[condition]
        return self._state(jnp.concatenate([p, jnp.zeros(4, p.dtype)]))

    def tvlg_state(self, state: State) -> jax.Array:
        return state.pipeline_state

    goal_radius = 0.05
    distance_slices = ((0, 2), (4, 6))  # position–goal; network input: x itself

    def step(self, state: State, action: jax.Array) -> State:
        t, x, u, reward = self._step_reward(state, action)
        p, v, g = x[:2], x[2:4], x[4:6]
        v = v + DT * (self.gain * u - self.damping * v)
        p = p + DT * v
        nxt = jnp.concatenate([p, v, g])
        final = self.last_step_metric(t, jnp.linalg.norm(p - g))
        return state.replace(
            pipeline_state=nxt,
            obs=nxt,
            reward=reward.astype(x.dtype),
            metrics={**state.metrics, "final_distance": final},
            info={**state.info, "t": t + 1},
        )


register("point_mass", PointMass)
