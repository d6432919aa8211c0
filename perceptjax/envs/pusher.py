"""Gripper pusher (spec §6): a 4-DoF arm with a U-shaped gripper pushes a block to a goal.

MJCF built here, simulated with MJX through brax's ``PipelineEnv``. A planar arm on a fixed
base — shoulder, elbow and wrist yaw (vertical axes) and a wrist pitch (the "4th joint"
the cost keeps at zero) — with links 0.3/0.3/0.15 m and two fixed fingers forming a U
(grasp site between them). The block is a 5 cm cube of 0.2 kg constrained to the table
plane (slide x, slide y, hinge z). Gravity is off (the arm moves in the horizontal plane
and the block has no vertical freedom), so table friction is modelled as viscous damping on
the block joints [choice; contacts are only gripper–block]. Control period 0.05 s
(10 substeps of 5 ms), T = 100, torque actuators with actions in [-1, 1].

TVLG state (22): arm q (4), q̇ (4), grasp point position and velocity (3 + 3), block
``[x, y, yaw]`` and velocities (3 + 3), goal xy (2). Cost (A.1.3):
``4·ℓ_{10,0.1}(block − goal) + ℓ_{10,0.1}(grasp − block) + ℓ_{10,0}(q₄) + ½ w_u ‖u‖²``;
with ``goal_ramp="quadratic"`` the first weight is ``4 (t/T)²``.

Four conditions (block, goal): two easy ones with the block roughly between gripper and
goal, two hard ones (top-left, bottom-right) with block–gripper and block–goal distances
≥ 60 % of the 0.75 m reach.
"""

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State

from perceptjax.control.cost import RobustCost, RobustTerm
from perceptjax.envs.base import register
from perceptjax.envs.mjx_task import MJXTask

_XML = """
<mujoco model="gripper_pusher">
  <option timestep="0.005" gravity="0 0 0" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.01"/>
    <geom contype="0" conaffinity="0" rgba="0.5 0.5 0.6 1"/>
  </default>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.1" rgba="0.9 0.9 0.9 1"/>
    <site name="goal" pos="0 0 0.001" size="0.05 0.001" type="cylinder" rgba="1 0 0 0.5"/>
    <body name="base" pos="0 0 0.05">
      <geom type="cylinder" size="0.05 0.05" mass="1"/>
      <body name="upper" pos="0 0 0">
        <joint name="shoulder" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.5"/>
        <body name="fore" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.4"/>
          <body name="wrist" pos="0.3 0 0">
            <body name="hand" pos="0 0 0">
              <!-- MJCF's default angle unit is the degree: the pitch range is ±1°. -->
              <joint name="wrist_yaw" type="hinge" axis="0 0 1"/>
              <joint name="wrist_pitch" type="hinge" axis="0 1 0" range="-1 1" limited="true"
                     damping="2"/>
              <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.015" mass="0.2"/>
              <geom name="palm" type="capsule" fromto="0.1 -0.05 -0.02 0.1 0.05 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <geom name="finger_l" type="capsule" fromto="0.1 0.05 -0.02 0.16 0.05 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <geom name="finger_r" type="capsule" fromto="0.1 -0.05 -0.02 0.16 -0.05 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <site name="grasp" pos="0.15 0 -0.02" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="block" pos="0 0 0.03">
      <joint name="block_x" type="slide" axis="1 0 0" damping="1.0" armature="0"/>
      <joint name="block_y" type="slide" axis="0 1 0" damping="1.0" armature="0"/>
      <joint name="block_yaw" type="hinge" axis="0 0 1" damping="0.01" armature="0"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.2"
            contype="1" conaffinity="1" rgba="0.2 0.4 0.9 1" friction="0.8 0.01 0.001"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="4" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="3" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_yaw" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_pitch" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""

# Initial arm configuration (shoulder, elbow, wrist yaw, wrist pitch) for every condition.
ARM_Q0 = np.array([-0.6, 1.6, 0.9, 0.0])
# (block xy, goal xy) per condition; the grasp point starts at (0.36, 0.22), opening
# towards (-0.32, 0.95).
CONDITIONS = np.array(
    [
        [[0.32, 0.34], [0.25, 0.55]],  # easy: block in front of the gripper, goal beyond
        [[0.22, 0.36], [0.02, 0.50]],  # easy
        [[-0.15, 0.55], [0.30, 0.60]],  # hard (top-left): go around the block
        [[0.55, -0.25], [0.15, -0.50]],  # hard (bottom-right)
    ]
)
HARD = (2, 3)
# Time profile of the block–goal weight: "none" is the spec's constant 4; "quadratic" is
# 4 (t/T)² (t = 0 … T−1), the ramp of the public GPS gripper-pusher configuration, which
# leaves the block's path free and asks for it to be at the goal at the end. [departure]
GOAL_RAMPS = ("none", "quadratic")


class GripperPusher(MJXTask):
    """Follows :mod:`perceptjax.envs.base`; physics by ``mujoco.mjx`` directly."""

    state_size = 22
    hard_conditions = HARD

    def __init__(self, horizon: int = 100, torque_weight: float = 1e-3, goal_ramp: str = "none"):
        if goal_ramp not in GOAL_RAMPS:
            raise ValueError(f"`goal_ramp` must be one of {GOAL_RAMPS}; got {goal_ramp!r}.")
        super().__init__(_XML)
        self.horizon = int(horizon)
        T = float(self.horizon)
        goal_weight = 4.0 if goal_ramp == "none" else (lambda t: 4.0 * (t / T) ** 2)
        self.num_conditions = len(CONDITIONS)
        self._conds = jnp.asarray(CONDITIONS)
        self._grasp = self.mj_model.site("grasp").id
        self._grasp_body = int(self.mj_model.site_bodyid[self._grasp])
        self.cost = RobustCost(
            terms=(
                RobustTerm(
                    lambda x, u, t: x[14:16] - x[20:22], 10.0, 0.1, goal_weight, "block_goal"
                ),
                RobustTerm(lambda x, u, t: x[8:10] - x[14:16], 10.0, 0.1, 1.0, "grasp_block"),
                RobustTerm(lambda x, u, t: x[3:4], 10.0, 0.0, 1.0, "wrist_pitch"),
            ),
            torque_weight=torque_weight,
        )

    def _wrap(self, ps, goal):
        zero = jnp.zeros(())
        info = {"t": jnp.zeros((), jnp.int32), "goal": goal}
        obs = self._obs(ps, goal)
        return State(ps, obs, zero, zero, {"distance": zero, "final_distance": zero}, info)

    def _start(self, block, goal):
        q = jnp.concatenate([jnp.asarray(ARM_Q0, block.dtype), block, jnp.zeros(1, block.dtype)])
        return self._wrap(self.pipeline_init(q, jnp.zeros_like(q)), goal)

    def reset_to(self, condition) -> State:
        c = self._conds[condition]
        return self._start(c[0], c[1])

    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        ang = jax.random.uniform(k1, (2,), minval=-0.9, maxval=1.6)
        rad = jax.random.uniform(k2, (2,), minval=0.3, maxval=0.65)
        pts = jnp.stack([rad * jnp.cos(ang), rad * jnp.sin(ang)], -1)
        return self._start(pts[0], pts[1])

    def _tvlg(self, ps, goal):
        grasp = ps.site_xpos[self._grasp]
        gvel = self.site_velocity(ps, self._grasp, self._grasp_body)
        return jnp.concatenate(
            [ps.qpos[:4], ps.qvel[:4], grasp, gvel, ps.qpos[4:7], ps.qvel[4:7], goal]
        )

    def _obs(self, ps, goal):
        return self._tvlg(ps, goal)

    def tvlg_state(self, state: State) -> jax.Array:
        return self._tvlg(state.pipeline_state, state.info["goal"])

    goal_radius = 0.05
    distance_slices = ((14, 16), (20, 22))  # block–goal (m); network input: x itself
    contact_slice = (14, 16)  # the block's xy: first contact when it has moved 2 mm
    contact_tol = 0.002

    def step(self, state: State, action: jax.Array) -> State:
        # the observation is the TVLG state: no second site Jacobian per step
        t, x, action, reward = self._step_reward(state, action, state.obs)
        ps = self.pipeline_step(state.pipeline_state, action)
        goal = state.info["goal"]
        dist = jnp.linalg.norm(ps.qpos[4:6] - goal)
        final = self.last_step_metric(t, dist)
        return state.replace(
            pipeline_state=ps,
            obs=self._obs(ps, goal),
            reward=reward,
            metrics={**state.metrics, "distance": dist, "final_distance": final},
            info={**state.info, "t": t + 1},
        )


register("gripper_pusher", GripperPusher)
