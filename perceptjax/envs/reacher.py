"""2-DoF reacher (brax's Gym-geometry ``reacher`` on MJX) as a control environment.

Follows :mod:`perceptjax.envs.base`. Sixteen fixed conditions (initial arm configuration
and target) are drawn once from Gym's initial distribution with a fixed seed (spec §6);
``reset`` draws fresh ones for testing and for PPO/SAC. TVLG state (10):
``[q (2), q̇ (2), fingertip xy (2), fingertip velocity xy (2), target xy (2)]``; the
target is constant within an episode. Observation (networks, PPO, SAC): brax's 11 values
(with the true fingertip velocity; brax's leaves the offset unrotated) plus the joint
velocities (13). Cost: ``ℓ_{0,1}(fingertip − target)`` plus
``½·10⁻³‖u‖²`` (spec §3.11). Control period 0.02 s (brax default), T = 50.
"""

import jax
import jax.numpy as jnp
from brax import base as brax_base
from brax import math as brax_math
from brax.envs.base import State
from brax.envs.reacher import Reacher as BraxReacher

from perceptjax.control.cost import RobustCost, RobustTerm
from perceptjax.envs.base import ControlTask, register

TIP_OFFSET = (0.11, 0.0, 0.0)  # fingertip in the second link's frame (m)


def _tip() -> brax_base.Transform:
    """The fingertip's transform in the second link's frame (built on use: importing the
    module creates no JAX array)."""
    return brax_base.Transform.create(pos=jnp.array(TIP_OFFSET))


class Reacher(ControlTask, BraxReacher):
    """brax reacher on the MJX backend with fixed conditions, a TVLG state and our cost."""

    state_size = 10

    def __init__(self, num_conditions: int = 16, horizon: int = 50, seed: int = 0, **kwargs):
        super().__init__(backend=kwargs.pop("backend", "mjx"), **kwargs)
        self.horizon = int(horizon)
        self.num_conditions = int(num_conditions)
        keys = jax.random.split(jax.random.PRNGKey(seed), self.num_conditions)
        self._q0, self._qd0 = jax.vmap(self._sample_q)(keys)
        self.cost = RobustCost(
            terms=(RobustTerm(lambda x, u, t: x[4:6] - x[8:10], 0.0, 1.0, 1.0, "tip"),),
            torque_weight=1e-3,
        )

    def _sample_q(self, rng):
        rng1, rng2, rng3 = jax.random.split(rng, 3)
        q = self.sys.init_q + jax.random.uniform(
            rng1, (self.sys.q_size(),), minval=-0.1, maxval=0.1
        )
        qd = jax.random.uniform(rng2, (self.sys.qd_size(),), minval=-0.005, maxval=0.005)
        _, target = self._random_target(rng3)
        return q.at[2:].set(target), qd.at[2:].set(0.0)

    def _wrap(self, pipeline_state):
        zero = jnp.zeros(())
        return State(
            pipeline_state,
            self._get_obs(pipeline_state),
            zero,
            zero,
            {"distance": zero, "final_distance": zero},
            {"t": jnp.zeros((), jnp.int32)},
        )

    def reset(self, rng: jax.Array) -> State:
        q, qd = self._sample_q(rng)
        return self._wrap(self.pipeline_init(q, qd))

    def reset_to(self, condition) -> State:
        return self._wrap(self.pipeline_init(self._q0[condition], self._qd0[condition]))

    @staticmethod
    def _state_of(ps) -> jax.Array:
        link, motion, tip_in_link = ps.x.take(1), ps.xd.take(1), _tip()
        tip = link.do(tip_in_link).pos[:2]
        # velocity of a point fixed in the link: v + ω × (R · offset), the offset rotated
        # into the world frame. brax's reacher observation adds ω × offset unrotated, which
        # is not the fingertip's velocity once the arm turns; we use the true one in the
        # state and in the observation. [departure]
        offset = brax_math.rotate(tip_in_link.pos, link.rot)
        tip_vel = (motion.vel + jnp.cross(motion.ang, offset))[:2]
        return jnp.concatenate([ps.q[:2], ps.qd[:2], tip, tip_vel, ps.q[2:4]])

    def tvlg_state(self, state: State) -> jax.Array:
        return self._state_of(state.pipeline_state)

    goal_radius = 0.01
    distance_slices = ((4, 6), (8, 10))  # fingertip–target (m)

    @staticmethod
    def policy_observation(x: jax.Array) -> jax.Array:
        """The 13-dim network observation as a function of the TVLG state [10]."""
        q, qd, tip_vel, tip, target = x[0:2], x[2:4], x[6:8], x[4:6], x[8:10]
        rel = jnp.concatenate([tip - target, jnp.zeros(1, x.dtype)])
        return jnp.concatenate([jnp.cos(q), jnp.sin(q), target, tip_vel, rel, qd])

    def _get_obs(self, pipeline_state) -> jax.Array:
        # brax's 11-dim observation (with the true fingertip velocity, see ``_state_of``)
        # plus the joint velocities: without them no network can reproduce the local
        # policies' velocity feedback (with gear 200 the arm then oscillates); Gym's reacher
        # observation has them too. [choice]
        return self.policy_observation(self._state_of(pipeline_state))

    def step(self, state: State, action: jax.Array) -> State:
        t, x, action, reward = self._step_reward(state, action)
        ps = self.pipeline_step(state.pipeline_state, action)
        x_next = self._state_of(ps)  # once: the observation and the distance both read it
        obs = self.policy_observation(x_next)
        nxt = state.replace(pipeline_state=ps, obs=obs, reward=reward)
        dist = jnp.linalg.norm(x_next[4:6] - x[8:10])
        final = self.last_step_metric(t, dist)
        metrics = {**state.metrics, "distance": dist, "final_distance": final}
        return nxt.replace(metrics=metrics, info={**state.info, "t": t + 1})


register("reacher", Reacher)
