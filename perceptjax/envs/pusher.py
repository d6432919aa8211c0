"""Gripper pusher (spec §6): a 4-DoF arm with a U-shaped gripper pushes a block to a goal.

MJCF built here, simulated with MJX through brax's ``PipelineEnv``. A planar arm on a fixed
base — shoulder, elbow and wrist yaw (vertical axes) and a wrist pitch (the "4th joint"
the cost keeps at zero) — with links 0.3/0.3/0.15 m and two fixed fingers forming a U
(grasp site between them). The block is a 5 cm cube of 0.2 kg constrained to the table
plane (slide x, slide y). Gravity is off (the arm moves in the horizontal plane and the
block has no vertical freedom), so table friction is modelled as viscous damping on the
block joints [choice; contacts are only gripper–block]. Control period 0.05 s (10 substeps
of 5 ms), T = 100, torque actuators with actions in [-1, 1].

Closer to the public GPS gripper-pusher than a first version (each a **[departure]** from
a literal reading of spec §6, which does not fix these numbers):

- the block glides: damping 0.4 N·s/m on 0.2 kg, a time constant of 0.5 s;
- no block yaw (the GPS block does not spin away from the gripper);
- the U opens 15 cm (fingers at ±8.75 cm), three times the block's width;
- a slower arm (gears 2 / 1 / 0.3 N·m, joint damping 1 / 0.5 / 0.1 N·m·s): at full torque
  on one joint the grasp point moves at most about 4.6 cm per control step (2 rad/s at the
  shoulder), instead of 21 cm;
- conditions whose push keeps the wrist within 85 % of its 0.6 m reach.

:func:`scripted_push` solves every condition (a test), so each is known to be solvable.

TVLG state (20): arm q (4), q̇ (4), grasp point position and velocity (3 + 3), block xy and
its velocity (2 + 2), goal xy (2). Cost (A.1.3):
``4·ℓ_{10,0.1}(block − goal) + ℓ_{10,0.1}(grasp − block) + ℓ_{10,0}(q₄) + ½ w_u ‖u‖²``;
with ``goal_ramp="quadratic"`` the first weight is ``4 (t/T)²``.

Four conditions (block, goal): two easy ones with the block between the gripper and the
goal, two hard ones where the gripper starts on the wrong side of the push (top-left: it
has to go around the block, 0.48 m away; bottom-right: it has to turn the hand by 2 rad
and come in from the block's far side); block–goal distances 0.22 / 0.24 / 0.36 / 0.38 m.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State

from perceptjax.control.cost import RobustCost, RobustTerm
from perceptjax.envs.base import register
from perceptjax.envs.mjx_task import MJXTask, track_joints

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
        <joint name="shoulder" type="hinge" axis="0 0 1" damping="1.0"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.5"/>
        <body name="fore" pos="0.3 0 0">
          <joint name="elbow" type="hinge" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.4"/>
          <body name="wrist" pos="0.3 0 0">
            <body name="hand" pos="0 0 0">
              <!-- MJCF's default angle unit is the degree: the pitch range is ±1°. -->
              <joint name="wrist_yaw" type="hinge" axis="0 0 1" damping="0.1"/>
              <joint name="wrist_pitch" type="hinge" axis="0 1 0" range="-1 1" limited="true"
                     damping="2"/>
              <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.015" mass="0.2"/>
              <geom name="palm" type="capsule" fromto="0.1 -0.0875 -0.02 0.1 0.0875 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <geom name="finger_l" type="capsule" fromto="0.1 0.0875 -0.02 0.16 0.0875 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <geom name="finger_r" type="capsule" fromto="0.1 -0.0875 -0.02 0.16 -0.0875 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="1"/>
              <site name="grasp" pos="0.15 0 -0.02" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="block" pos="0 0 0.03">
      <joint name="block_x" type="slide" axis="1 0 0" damping="0.4" armature="0"/>
      <joint name="block_y" type="slide" axis="0 1 0" damping="0.4" armature="0"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.2"
            contype="1" conaffinity="1" rgba="0.2 0.4 0.9 1" friction="0.8 0.01 0.001"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="2" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_yaw" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_pitch" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""

# Initial arm configuration (shoulder, elbow, wrist yaw, wrist pitch) for every condition.
ARM_Q0 = np.array([-0.6, 1.6, 0.9, 0.0])
# (block xy, goal xy) per condition; the grasp point starts at (0.36, 0.22), the hand
# pointing along (-0.32, 0.95).
CONDITIONS = np.array(
    [
        [[0.32, 0.34], [0.25, 0.55]],  # easy: block in front of the gripper, goal beyond
        [[0.22, 0.36], [0.02, 0.50]],  # easy
        [[-0.10, 0.34], [0.26, 0.32]],  # hard (top-left): go around the block, push right
        [[0.30, -0.12], [0.02, -0.38]],  # hard (bottom-right): turn, push down-left
    ]
)
HARD = (2, 3)
# Time profile of the block–goal weight: "none" is the spec's constant 4; "quadratic" is
# 4 (t/T)² (t = 0 … T−1), the ramp of the public GPS gripper-pusher configuration, which
# leaves the block's path free and asks for it to be at the goal at the end. [departure]
GOAL_RAMPS = ("none", "quadratic")


class GripperPusher(MJXTask):
    """Follows :mod:`perceptjax.envs.base`; physics by ``mujoco.mjx`` directly."""

    state_size = 20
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
                    lambda x, u, t: x[14:16] - x[18:20], 10.0, 0.1, goal_weight, "block_goal"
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
        q = jnp.concatenate([jnp.asarray(ARM_Q0, block.dtype), block])
        return self._wrap(self.pipeline_init(q, jnp.zeros_like(q)), goal)

    def reset_to(self, condition) -> State:
        c = self._conds[condition]
        return self._start(c[0], c[1])

    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        ang = jax.random.uniform(k1, (2,), minval=-0.9, maxval=1.6)
        rad = jax.random.uniform(k2, (2,), minval=0.2, maxval=0.45)
        pts = jnp.stack([rad * jnp.cos(ang), rad * jnp.sin(ang)], -1)
        return self._start(pts[0], pts[1])

    def _tvlg(self, ps, goal):
        grasp = ps.site_xpos[self._grasp]
        gvel = self.site_velocity(ps, self._grasp, self._grasp_body)
        return jnp.concatenate(
            [ps.qpos[:4], ps.qvel[:4], grasp, gvel, ps.qpos[4:6], ps.qvel[4:6], goal]
        )

    def _obs(self, ps, goal):
        return self._tvlg(ps, goal)

    def tvlg_state(self, state: State) -> jax.Array:
        return self._tvlg(state.pipeline_state, state.info["goal"])

    goal_radius = 0.05
    distance_slices = ((14, 16), (18, 20))  # block–goal (m); network input: x itself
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


def _arm_ik(p, psi, qref, links=(0.3, 0.3), hand=0.15):
    """Joint angles [4] that put the grasp point at ``p`` [2] with the hand at yaw ``psi``
    (elbow bent as in ``ARM_Q0``, angles unwrapped to the nearest of ``qref``)."""
    l1, l2 = links
    w = p - hand * np.array([np.cos(psi), np.sin(psi)])
    c2 = np.clip((w @ w - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    q2 = np.arccos(c2)
    q1 = np.arctan2(w[1], w[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q1 = qref[0] + (q1 - qref[0] + np.pi) % (2 * np.pi) - np.pi
    q3 = psi - q1 - q2
    q3 = qref[2] + (q3 - qref[2] + np.pi) % (2 * np.pi) - np.pi
    return np.array([q1, q2, q3, 0.0])


def scripted_push(env: GripperPusher, condition: int, natural_frequency: float = 6.0) -> dict:
    """A scripted pusher for one condition, on MuJoCo's C engine with ``env``'s model: the
    check that the condition is solvable with this arm, gripper and block.

    Waypoints of the grasp point and hand yaw, joined by cosine-eased segments:

    1. if the gripper does not start behind the block (relative to the push direction d),
       a detour 0.25 m to its side of the push line;
    2. 10 cm behind the block, the hand along d;
    3. the push, to 1.3 cm past the goal (the block sits against the palm there) at step 92
       of the T = 100.

    Each control step tracks the inverse-kinematics joint angles with
    :func:`~perceptjax.envs.mjx_task.track_joints` at ``natural_frequency`` rad/s.

    Returns:
      ``{"final_distance": block–goal distance (m) at the end, "block_path": [T, 2],
      "actions": [T, 4]}``.
    """
    if not 0 <= int(condition) < env.num_conditions:
        raise ValueError(f"`condition` must be in [0, {env.num_conditions}); got {condition}.")
    m = env.mj_model
    d = mujoco.MjData(m)
    block, goal = (np.asarray(v, float) for v in CONDITIONS[int(condition)])
    d.qpos[:4], d.qpos[4:6] = ARM_Q0, block
    mujoco.mj_forward(m, d)
    start = d.site_xpos[env._grasp][:2].copy()
    direction = (goal - block) / np.linalg.norm(goal - block)
    normal = np.array([-direction[1], direction[0]])
    psi0 = float(np.sum(ARM_Q0[:3]))
    psi = np.arctan2(direction[1], direction[0])
    psi = psi0 + (psi - psi0 + np.pi) % (2 * np.pi) - np.pi
    waypoints = [(start, psi0, 0)]
    pre = block - 0.10 * direction
    if (start - block) @ direction > -0.05:  # not behind the block: go around it
        side = np.sign((start - block) @ normal) or 1.0
        waypoints += [(block + side * 0.25 * normal - 0.05 * direction, psi0, 45), (pre, psi, 55)]
    else:
        waypoints.append((pre, psi, 25))
    waypoints.append((goal + 0.013 * direction, psi, 92))
    qref, path, actions = ARM_Q0.copy(), [], []
    for t in range(env.horizon):
        p, y = waypoints[-1][0], waypoints[-1][1]
        for (pa, ya, ta), (pb, yb, tb) in zip(waypoints[:-1], waypoints[1:], strict=True):
            if ta <= t <= tb:
                s = 0.5 - 0.5 * np.cos(np.pi * (t - ta) / (tb - ta))
                p, y = pa + s * (pb - pa), ya + s * (yb - ya)
                break
        qref = _arm_ik(p, y, qref)
        actions.append(track_joints(m, d, qref, natural_frequency, env.n_frames))
        path.append(d.qpos[4:6].copy())
    path = np.asarray(path)
    return {
        "final_distance": float(np.linalg.norm(path[-1] - goal)),
        "block_path": path,
        "actions": np.asarray(actions),
    }


register("gripper_pusher", GripperPusher)
