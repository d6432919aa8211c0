"""The 7-DoF manipulation tasks of chapter 8 (spec §7, §9): spring-wall, L-wall, rail-push.

One MJCF scene per transfer task, simulated with ``mujoco.mjx``; its pre-training tasks
and the transfer task are the same model with different task settings, so a batch of
actors can mix tasks under ``vmap``. The agent learns about the dynamics changes (string,
wall, rail, table) only through the task id ``t`` (spec §7).

**Arm.** The kinematics, joint ranges, damping, armature and actuators of brax's
``pusher`` (a PR2-like 7-DoF arm): shoulder pan / lift, upper-arm roll, elbow flex,
forearm roll, wrist flex, wrist roll; torque motors of gear 2 N·m with actions in
[-1, 1]. The end effector is brax's rigid, unactuated two-prong tip (three capsules, a U
opening forward), so the action stays 7 torques. Gravity is on for the block and
compensated on the arm (``gravcomp``, as brax's pusher runs without gravity) [choice].

**Scene.** The table plane is the floor (z = 0) of a white container of
``CONTAINER`` × ``CONTAINER`` m with 0.1 m walls, centred at the workspace centre ``C``
[choice: 0.5 m, so its corners stay within the arm's reach]. The block is a 5 cm cube of
0.1 kg on a free joint. The task geometry (walls, table) sits on mocap bodies that each
task places in the scene or parks 10 m below it; the goal is a site for drawing, the
reward is computed here. Contacts: the block with the static geometry and with the tip;
the tip with the static geometry; the rest of the arm collides with nothing [choice: this
keeps MJX's contact set small].

**Tasks** (``SCENES``; distances in metres, ``C`` the workspace centre):

- ``spring_wall``: the block starts at ``C + (0, 0.06)``, the goal is ``C − (0, 0.06)``.
  Pre-training: (0) the block tied by a spring ``F = −k (p − p₀)``, k = 20 N/m, to its
  start, no wall; (1) a 0.2 × 0.02 × 0.06 m wall halfway, no spring. Transfer: both.
  Sparse reward: 1 while the block is within 5 cm of the goal.
- ``lwall``: the goal is at ``C``, the block spawns on a ring of radius 0.2 m around it.
  Pre-training: (0) push the block to the goal, no wall (sparse, 5 cm); (1) lift the block
  0.1 m above the floor (sparse: 1 while its bottom is that high). Transfer: an L of two
  0.15 m segments, 0.05 m high, closes the goal's +x and +y sides; push the block around
  it to the goal (sparse, 5 cm).
- ``rail_push``: a 0.3 × 0.3 × 0.15 m table centred at ``C``; the rail is a vertical axis
  beside its −y edge. Pre-training: (0) lift the block on the rail, no table (shaped by the
  distance to the rail's top, at table height); (1) push the block, which starts on the
  table top, to the table's centre. Transfer: lift on the rail beside the table, then push
  it to the centre. Shaped reward ``1 − tanh(2 d) + 1[d < 0.05]`` with d the distance of the
  block to the target point. While the rail holds the block (it starts on it, and until
  the block's bottom first reaches table height) a stiff horizontal spring-damper pulls
  it onto the rail's axis and an angular damper holds its orientation, applied as
  external force and torque every physics step (spec §9).

Control at 20 Hz (5 physics steps of 10 ms), horizon 150 steps; ``done`` is always 0.

Observation [27]: joint angles (7), joint velocities (7), block position (3), block
orientation quaternion (4, w first), block linear velocity (3, world frame), goal position
(3) — read from ``qpos`` / ``qvel`` of the free joint, which equal MuJoCo's
``framepos`` / ``framequat`` / ``framelinvel`` sensors of the block. ``State.info``: ``task``,
``t`` (int32), ``held`` (the rail still holds the block), ``anchor`` [3] (the block's
start, where the spring is tied); ``State.metrics``: ``distance``
(block to the task's target point), ``success`` (the sparse success indicator).
"""

import numbers
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from mujoco import mjx

from perceptjax.envs.base import register
from perceptjax.envs.mjx_task import MJXEnv

CENTER = (0.45, -0.15)  # workspace centre (x, y), m; the arm's shoulder is at (0, -0.6)
CONTAINER = 0.5  # m, side of the container floor
BLOCK_HALF = 0.025  # m, half the block's side
BLOCK_MASS = 0.1  # kg
SPRING_K = 20.0  # N/m (spec §7)
SUCCESS_RADIUS = 0.05  # m
LIFT_HEIGHT = 0.1  # m, the block's bottom above the floor (spec §7)
TABLE = (0.3, 0.3, 0.15)  # m (spec §7)
RAIL_OFFSET = 0.19  # m, the rail axis from C along −y: a block on it clears the table's
# edge (0.15) by 15 mm, more than the start noise
RAIL_K = 200.0  # N/m, the rail's horizontal spring
RAIL_C = 2.0 * np.sqrt(RAIL_K * BLOCK_MASS)  # N·s/m, critical damping of the rail spring
RAIL_ANGULAR_C = 2e-3  # N·m·s/rad, the rail's orientation damper
PARKED = (0.0, 0.0, -10.0)  # where a task parks a mocap body it does not use
NUM_JOINTS = 7
OBS_SIZE = 27
SCENES = ("spring_wall", "lwall", "rail_push")
PHASES = ("pretrain", "transfer")
REWARDS = ("sparse_goal", "sparse_lift", "shaped")
_RING = 0.2  # m, the L-wall block ring radius (spec §7)
_TABLE_RING = 0.1  # m, start radius on the table top, rail-push pre-training (1)
ARM_STARTS = ("rest", "near_block")
# arm_start="near_block": where the tip site starts, per task, relative to the task's block
# start (the ring's centre for ring starts): beside the block, 1.5 cm above its centre
# height (rail: 6 cm, clear of the table's edge; the table-top ring: 10 cm, above its blocks)
NEAR_BLOCK_TIP = {
    "spring": (0.0, 0.08, 0.015),
    "wall": (0.0, 0.08, 0.015),
    "spring_wall": (0.0, 0.08, 0.015),
    "push": (0.0, 0.0, 0.015),
    "lift": (0.0, 0.0, 0.015),
    "lwall": (0.0, 0.0, 0.015),
    "rail_lift": (0.06, 0.0, 0.06),
    "rail_push": (0.06, 0.0, 0.06),
    "table_push": (0.0, 0.0, 0.1),
}
NEAR_BLOCK_VERSION = 2  # of the pose solver and offsets, part of the studies' unit keys
NEAR_BLOCK_CLEARANCE = 0.005  # m, the tip's distance to the block and the static geometry
NEAR_BLOCK_TOLERANCE = 0.05  # m, how far from its target the tip may end to stay clear


def _arm() -> str:
    """brax ``pusher``'s arm (kinematics, ranges, damping, armature, density), its base on
    the floor plane z = 0 (brax's table is at z = −0.325), gravity compensated."""
    return """
    <body name="r_shoulder_pan_link" pos="0 -0.6 0.325" gravcomp="1">
      <geom type="sphere" rgba="0.6 0.6 0.6 1" pos="-0.06 0.05 0.2" size="0.05"/>
      <geom type="sphere" rgba="0.6 0.6 0.6 1" pos=" 0.06 0.05 0.2" size="0.05"/>
      <geom type="capsule" fromto="0 0 -0.4 0 0 0.2" size="0.1"/>
      <joint name="r_shoulder_pan_joint" axis="0 0 1" range="-2.2854 1.714602" damping="1.0"/>
      <body name="r_shoulder_lift_link" pos="0.1 0 0" gravcomp="1">
        <geom type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>
        <joint name="r_shoulder_lift_joint" axis="0 1 0" range="-0.5236 1.3963" damping="1.0"/>
        <body name="r_upper_arm_roll_link" gravcomp="1">
          <geom type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
          <joint name="r_upper_arm_roll_joint" axis="1 0 0" range="-1.5 1.7" damping="0.1"/>
          <body name="r_upper_arm_link" gravcomp="1">
            <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.06"/>
            <body name="r_elbow_flex_link" pos="0.4 0 0" gravcomp="1">
              <geom type="capsule" fromto="0 -0.02 0 0.0 0.02 0" size="0.06"/>
              <joint name="r_elbow_flex_joint" axis="0 1 0" range="-2.3213 0" damping="0.1"/>
              <body name="r_forearm_roll_link" gravcomp="1">
                <geom type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
                <joint name="r_forearm_roll_joint" axis="1 0 0" range="-1.5 1.5" damping=".1"/>
                <body name="r_forearm_link" gravcomp="1">
                  <geom type="capsule" fromto="0 0 0 0.291 0 0" size="0.05"/>
                  <body name="r_wrist_flex_link" pos="0.321 0 0" gravcomp="1">
                    <geom type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>
                    <joint name="r_wrist_flex_joint" axis="0 1 0" range="-1.094 0" damping=".1"/>
                    <body name="r_wrist_roll_link" gravcomp="1">
                      <joint name="r_wrist_roll_joint" axis="1 0 0" range="-1.5 1.5" damping="0.1"/>
                      <geom name="tip_base" class="tip" fromto="0 -0.1 0 0 0.1 0"/>
                      <geom name="tip_left" class="tip" fromto="0 -0.1 0 0.1 -0.1 0"/>
                      <geom name="tip_right" class="tip" fromto="0 0.1 0 0.1 0.1 0"/>
                      <site name="tip" pos="0.05 0 0" size="0.01"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>"""


_ACTUATORS = "\n".join(
    f'    <motor joint="{j}" gear="2" ctrlrange="-1 1" ctrllimited="true"/>'
    for j in (
        "r_shoulder_pan_joint",
        "r_shoulder_lift_joint",
        "r_upper_arm_roll_joint",
        "r_elbow_flex_joint",
        "r_forearm_roll_joint",
        "r_wrist_flex_joint",
        "r_wrist_roll_joint",
    )
)


def _container(cx: float, cy: float) -> str:
    h, t, s = 0.05, 0.005, CONTAINER / 2  # wall half-height, half-thickness, half-side
    walls = [
        (cx + s + t, cy, t, s + 2 * t),
        (cx - s - t, cy, t, s + 2 * t),
        (cx, cy + s + t, s + 2 * t, t),
        (cx, cy - s - t, s + 2 * t, t),
    ]
    return "\n".join(
        f'    <geom class="static" type="box" pos="{x} {y} {h}" size="{a} {b} {h}"/>'
        for x, y, a, b in walls
    )


def _fixtures(scene: str) -> str:
    """The scene's task geometry, all on one mocap body (placed per task)."""
    if scene == "spring_wall":  # 0.2 × 0.02 × 0.06 m, across the start–goal line
        geoms = '<geom class="static" type="box" size="0.1 0.01 0.03" pos="0 0 0.03"/>'
    elif scene == "lwall":  # two 0.15 m segments, 0.05 m high, corner at (+0.05, +0.05)
        geoms = (
            '<geom class="static" type="box" size="0.075 0.01 0.025" pos="-0.025 0.05 0.025"/>'
            '<geom class="static" type="box" size="0.01 0.075 0.025" pos="0.05 -0.025 0.025"/>'
        )
    else:
        a, b, c = (x / 2 for x in TABLE)
        geoms = f'<geom class="static" type="box" size="{a} {b} {c}" pos="0 0 {c}"/>'
    pos = " ".join(map(str, PARKED))
    return f'<body name="fixture" mocap="true" pos="{pos}">{geoms}</body>'


def manipulation_xml(scene: str) -> str:
    """The MJCF of ``scene`` (one of :data:`SCENES`)."""
    if scene not in SCENES:
        raise ValueError(f"`scene` must be one of {SCENES}; got {scene!r}.")
    cx, cy = CENTER
    return f"""
<mujoco model="manipulation_{scene}">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.01" gravity="0 0 -9.81" integrator="implicitfast" iterations="20"
          ls_iterations="10"/>
  <default>
    <joint type="hinge" armature="0.04" damping="1" limited="true"/>
    <geom density="300" friction="0.8 0.1 0.1" condim="3" contype="0" conaffinity="0"
          rgba="0.4 0.33 0.26 1"/>
    <default class="tip"><geom type="capsule" size="0.02" contype="0" conaffinity="3"/></default>
    <default class="static"><geom contype="2" conaffinity="0" rgba="1 1 1 1"/></default>
  </default>
  <worldbody>
    <light diffuse=".5 .5 .5" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" class="static" type="plane" size="1.5 1.5 0.1" rgba="0.95 0.95 0.95 1"/>
{_container(cx, cy)}
    {_fixtures(scene)}
    <site name="goal" pos="{cx} {cy} 0.001" size="{SUCCESS_RADIUS} 0.001" type="cylinder"
          rgba="1 0 0 0.4"/>
{_arm()}
    <body name="block" pos="{cx} {cy} {BLOCK_HALF}">
      <freejoint name="block"/>
      <geom name="block" type="box" size="{BLOCK_HALF} {BLOCK_HALF} {BLOCK_HALF}"
            mass="{BLOCK_MASS}" contype="1" conaffinity="2" friction="0.8 0.005 0.0001"
            rgba="0.2 0.4 0.9 1"/>
    </body>
  </worldbody>
  <actuator>
{_ACTUATORS}
  </actuator>
</mujoco>"""


@dataclass(frozen=True)
class TaskSetting:
    """One task of a scene: where the block starts, the target point, the reward and which
    dynamics changes are on (see the module docstring)."""

    name: str
    start: tuple[float, float, float]  # block start (centre of a ring when ring > 0)
    ring: float  # start ring radius (0: a point, with the start noise)
    goal: tuple[float, float, float]  # target point of the reward and the observation
    reward: str  # one of REWARDS
    spring: bool = False
    rail: bool = False
    fixture: bool = False  # the scene's fixture (wall, L-wall, table) in place


def scene_tasks(scene: str) -> dict[str, tuple[TaskSetting, ...]]:
    """``{"pretrain": (task 0, task 1), "transfer": (task,)}`` of ``scene``."""
    if scene not in SCENES:
        raise ValueError(f"`scene` must be one of {SCENES}; got {scene!r}.")
    cx, cy = CENTER
    z = BLOCK_HALF
    if scene == "spring_wall":
        start, goal = (cx, cy + 0.06, z), (cx, cy - 0.06, z)
        spring = TaskSetting("spring", start, 0.0, goal, "sparse_goal", spring=True)
        wall = TaskSetting("wall", start, 0.0, goal, "sparse_goal", fixture=True)
        both = TaskSetting("spring_wall", start, 0.0, goal, "sparse_goal", True, False, True)
        return {"pretrain": (spring, wall), "transfer": (both,)}
    if scene == "lwall":
        goal = (cx, cy, z)
        push = TaskSetting("push", goal, _RING, goal, "sparse_goal")
        lift = TaskSetting("lift", goal, _RING, (cx, cy, LIFT_HEIGHT + z), "sparse_lift")
        lwall = TaskSetting("lwall", goal, _RING, goal, "sparse_goal", fixture=True)
        return {"pretrain": (push, lift), "transfer": (lwall,)}
    top = TABLE[2] + z
    rail_xy = (cx, cy - RAIL_OFFSET)
    lift = TaskSetting("rail_lift", (*rail_xy, z), 0.0, (*rail_xy, top), "shaped", rail=True)
    push = TaskSetting(
        "table_push", (cx, cy, top), _TABLE_RING, (cx, cy, top), "shaped", fixture=True
    )
    both = TaskSetting(
        "rail_push", (*rail_xy, z), 0.0, (cx, cy, top), "shaped", rail=True, fixture=True
    )
    return {"pretrain": (lift, push), "transfer": (both,)}


class Manipulation(MJXEnv):
    """A chapter-8 manipulation scene on MJX, one phase's tasks (module docstring).

    Args:
      scene: one of :data:`SCENES`.
      phase: ``"pretrain"`` (2 tasks) or ``"transfer"`` (1 task).
      horizon: episode length in control steps (int ≥ 1; spec: 150); the learner applies it.
      start_noise: half-width (m) of the uniform noise on the block's start position (xy)
        and (rad) on the arm's start joint angles (in [0, 0.1)).
      arm_start: ``"rest"`` (brax's zero pose: the arm stretched out at shoulder height,
        the tip 0.33 m above the floor and about 0.6 m from the container's centre) or
        ``"near_block"`` **[departure]**: per task, the joint angles that put the tip near
        :data:`NEAR_BLOCK_TIP` from the block's start (on L-wall the ring's centre, 0.2 m
        from the block), clear of the block, the walls and the task's fixture, solved once
        by bounded least squares on MuJoCo's kinematics (:func:`near_block_pose`;
        ``near_block_error`` [T] keeps each tip's distance from its target). The spec
        does not state the start pose; with ``rest`` the exploration never reaches the
        block (docs, ch. 8).

    Shapes: observation [27], action [7] (clipped to [-1, 1]).
    """

    n_frames = 5  # 20 Hz control with 10 ms physics steps

    def __init__(
        self,
        scene: str = "lwall",
        phase: str = "pretrain",
        horizon: int = 150,
        start_noise: float = 0.01,
        arm_start: str = "rest",
    ):
        if scene not in SCENES:
            raise ValueError(f"`scene` must be one of {SCENES}; got {scene!r}.")
        if phase not in PHASES:
            raise ValueError(f"`phase` must be one of {PHASES}; got {phase!r}.")
        if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1:
            raise ValueError(f"`horizon` must be an int >= 1; got {horizon!r}.")
        if not isinstance(start_noise, numbers.Real) or not 0 <= float(start_noise) < 0.1:
            raise ValueError(f"`start_noise` must be a number in [0, 0.1); got {start_noise!r}.")
        if arm_start not in ARM_STARTS:
            raise ValueError(f"`arm_start` must be one of {ARM_STARTS}; got {arm_start!r}.")
        super().__init__(manipulation_xml(scene))
        self.arm_start = arm_start
        self.scene, self.phase, self.horizon = scene, phase, int(horizon)
        self.start_noise = float(start_noise)
        self.tasks = scene_tasks(scene)[phase]
        self.num_tasks = len(self.tasks)
        self.task_names = tuple(t.name for t in self.tasks)
        m = self.mj_model
        self._block_body = m.body("block").id
        self._block_q = int(m.jnt_qposadr[m.joint("block").id])
        self._block_v = int(m.jnt_dofadr[m.joint("block").id])
        self._tip_site = m.site("tip").id
        cx, cy = CENTER
        arr = lambda f, dt=jnp.float32: jnp.asarray([f(t) for t in self.tasks], dt)  # noqa: E731
        self._start = arr(lambda t: t.start)  # [T, 3]
        self._ring = arr(lambda t: t.ring)  # [T]
        self._goal = arr(lambda t: t.goal)  # [T, 3]
        self._reward_kind = arr(lambda t: REWARDS.index(t.reward), jnp.int32)  # [T]
        self._spring = arr(lambda t: t.spring, bool)
        self._rail = arr(lambda t: t.rail, bool)
        self._fixture = arr(lambda t: (cx, cy, 0.0) if t.fixture else PARKED)  # [T, 3]
        if arm_start == "near_block":
            poses, self.near_block_error = [], []
            for t in self.tasks:
                block = np.asarray(t.start)
                if t.ring > 0:  # the block anywhere on its ring: 16 places
                    a = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
                    block = block + t.ring * np.stack([np.cos(a), np.sin(a), 0 * a], -1)
                fixture = (cx, cy, 0.0) if t.fixture else PARKED
                target = np.asarray(t.start) + np.asarray(NEAR_BLOCK_TIP[t.name])
                q, err = near_block_pose(m, target, block=block, fixture=fixture)
                poses.append(q)
                self.near_block_error.append(err)
        else:
            poses = [np.zeros(NUM_JOINTS)] * self.num_tasks
        self._arm_q = jnp.asarray(np.stack(poses), jnp.float32)  # [T, 7]
        self._rail_xy = jnp.asarray((cx, cy - RAIL_OFFSET), jnp.float32)
        self._table_top = TABLE[2]

    # brax Env properties -------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return OBS_SIZE

    # task quantities -----------------------------------------------------------------------

    def _check_task(self, task):
        if not isinstance(task, jax.core.Tracer):
            if not 0 <= int(task) < self.num_tasks:
                raise ValueError(f"`task` must be in [0, {self.num_tasks}); got {task!r}.")
        return jnp.asarray(task, jnp.int32)

    def block_pose(self, data) -> tuple[jax.Array, jax.Array, jax.Array]:
        """Block position [3], quaternion [4] (w first) and linear velocity [3] (world)."""
        q, v = data.qpos, data.qvel
        i, j = self._block_q, self._block_v
        return q[i : i + 3], q[i + 3 : i + 7], v[j : j + 3]

    def reward_parts(self, p: jax.Array, task) -> tuple[jax.Array, jax.Array, jax.Array]:
        """``(reward, distance, success)`` of block position ``p`` [3] in ``task``: the
        distance to the task's target point, the sparse success indicator (within 5 cm, or
        for the lift the block's bottom ``LIFT_HEIGHT`` above the floor) and the reward
        (sparse tasks: the indicator; shaped: ``1 − tanh(2 d) + 1[d < 0.05]``)."""
        goal = self._goal[task].astype(p.dtype)
        d = jnp.linalg.norm(p - goal)
        near = d < SUCCESS_RADIUS
        lifted = p[2] - BLOCK_HALF >= LIFT_HEIGHT
        kind = self._reward_kind[task]
        success = jnp.where(kind == 1, lifted, near)
        shaped = 1.0 - jnp.tanh(2.0 * d) + near.astype(p.dtype)
        reward = jnp.where(kind == 2, shaped, success.astype(p.dtype))
        return reward, d, success

    def _external(self, data, task, held, anchor):
        """``xfrc_applied`` [nbody, 6] of the spring and the rail for the block."""
        p, _, v = self.block_pose(data)
        f = jnp.zeros(3, p.dtype)
        spring = self._spring[task]
        f = f + jnp.where(spring, -SPRING_K * (p - anchor), 0.0)
        on_rail = self._rail[task] & held
        rail_f = (
            jnp.zeros(3, p.dtype)
            .at[:2]
            .set(-RAIL_K * (p[:2] - self._rail_xy.astype(p.dtype)) - RAIL_C * v[:2])
        )
        f = f + jnp.where(on_rail, rail_f, 0.0)
        j = self._block_v
        w_local = data.qvel[j + 3 : j + 6]  # free joint: body-frame angular velocity
        torque = -RAIL_ANGULAR_C * jnp.matmul(data.xmat[self._block_body], w_local)
        torque = jnp.where(on_rail, torque, 0.0)
        return data.xfrc_applied.at[self._block_body].set(jnp.concatenate([f, torque]))

    # episode -------------------------------------------------------------------------------

    def _obs(self, data, task):
        p, quat, v = self.block_pose(data)
        goal = self._goal[task].astype(p.dtype)
        return jnp.concatenate([data.qpos[:NUM_JOINTS], data.qvel[:NUM_JOINTS], p, quat, v, goal])

    def _wrap(self, data, task, t, held, anchor, reward, d, success):
        obs = self._obs(data, task)
        return State(
            pipeline_state=data,
            obs=obs,
            reward=reward.astype(obs.dtype),
            done=jnp.zeros((), obs.dtype),
            metrics={"distance": d.astype(obs.dtype), "success": success.astype(obs.dtype)},
            info={"task": task, "t": t, "held": held, "anchor": anchor},
        )

    def reset(self, rng: jax.Array) -> State:
        """A task drawn uniformly, then :meth:`reset_task`."""
        rng_task, rng = jax.random.split(rng)
        task = jax.random.randint(rng_task, (), 0, self.num_tasks, dtype=jnp.int32)
        return self.reset_task(rng, task)

    def reset_task(self, rng: jax.Array, task) -> State:
        """Start of an episode of ``task`` (int32 scalar, may be traced): the arm at rest
        at its start pose (``arm_start``), the block at the task's start (on its ring at a uniform
        angle, or at its point), both with ``start_noise``; ``t = 0``, reward 0."""
        task = self._check_task(task)
        with jax.numpy_rank_promotion("allow"):  # MJX's free-joint and mocap code broadcasts
            return self._reset(rng, task)

    def _reset(self, rng, task):
        k_arm, k_block, k_angle = jax.random.split(rng, 3)
        data0 = mjx.make_data(self.sys)
        ftype = data0.qpos.dtype
        s = self.start_noise
        q_arm = self._arm_q[task].astype(ftype)
        q_arm = q_arm + jax.random.uniform(k_arm, (NUM_JOINTS,), ftype, -s, s)
        q_arm = jnp.clip(
            q_arm, self.mj_model.jnt_range[:NUM_JOINTS, 0], self.mj_model.jnt_range[:NUM_JOINTS, 1]
        )
        angle = jax.random.uniform(k_angle, (), ftype, 0.0, 2 * jnp.pi)
        ring = self._ring[task].astype(ftype)
        xy = self._start[task, :2].astype(ftype) + ring * jnp.stack(
            [jnp.cos(angle), jnp.sin(angle)]
        )
        xy = xy + jax.random.uniform(k_block, (2,), ftype, -s, s)
        block = jnp.concatenate(
            [xy, self._start[task, 2:].astype(ftype), jnp.asarray([1, 0, 0, 0], ftype)]
        )
        q = jnp.concatenate([q_arm, block])
        data = data0.replace(
            qpos=q,
            qvel=jnp.zeros_like(data0.qvel),
            mocap_pos=data0.mocap_pos.at[0].set(self._fixture[task].astype(ftype)),
        )
        data = mjx.forward(self.sys, data)
        held = self._rail[task]
        reward, d, success = self.reward_parts(block[:3], task)
        t0 = jnp.zeros((), jnp.int32)
        return self._wrap(data, task, t0, held, block[:3], 0.0 * reward, d, success)

    def step(self, state: State, action: jax.Array) -> State:
        """One control step of ``action`` [7] (clipped to [-1, 1]): 5 physics steps, the
        spring and rail forces recomputed before each. The rail lets go for good once the
        block's bottom reaches table height. The reward is that of the new state."""
        data, task = state.pipeline_state, state.info["task"]
        anchor = state.info["anchor"]
        u = jnp.clip(action, -1.0, 1.0).astype(data.ctrl.dtype)
        data = data.replace(ctrl=u)

        def body(carry, _):
            d, held = carry
            d = d.replace(xfrc_applied=self._external(d, task, held, anchor))
            d = mjx.step(self.sys, d)
            p = self.block_pose(d)[0]
            return (d, held & (p[2] - BLOCK_HALF < self._table_top)), None

        with jax.numpy_rank_promotion("allow"):
            (data, held), _ = jax.lax.scan(
                body, (data, state.info["held"]), None, length=self.n_frames
            )
        p = self.block_pose(data)[0]
        reward, d, success = self.reward_parts(p, task)
        new = self._wrap(data, task, state.info["t"] + 1, held, anchor, reward, d, success)
        return new.replace(
            info={**state.info, **new.info}, metrics={**state.metrics, **new.metrics}
        )

    def tip_position(self, state: State) -> jax.Array:
        """World position [3] of the tip site (between the prongs)."""
        return state.pipeline_state.site_xpos[self._tip_site]


def near_block_pose(mj_model, target, block=None, fixture=PARKED) -> tuple[np.ndarray, float]:
    """Joint angles [7] within the joint ranges that put the tip site near ``target`` [3]
    (world, m) with every tip capsule at least :data:`NEAR_BLOCK_CLEARANCE` from the floor,
    the container walls, the fixture (its mocap body at ``fixture``) and the block (a cube
    at ``block`` [3], at each of the positions ``block`` [N, 3], or none).

    Bounded least squares on MuJoCo's kinematics and its geometry distances
    (``mj_geomDistance``): the tip's offset from the target, a small pull (weight 0.01)
    towards zero angles and a penalty (weight 10) on any clearance deficit; from up to 16
    seeded starts in the joint ranges (the zero pose first), the best, stopping at one
    within 1 mm of the target and clear. Returns ``(q, distance of the tip from the
    target in m)``; raises ``ValueError`` when no start ends clear within
    :data:`NEAR_BLOCK_TOLERANCE` of the target.
    """
    import mujoco
    from scipy.optimize import least_squares

    m = mj_model
    data = mujoco.MjData(m)
    site = m.site("tip").id
    target = np.asarray(target, np.float64)
    block_body = m.body("block").id
    qb = int(m.jnt_qposadr[m.joint("block").id])
    places = np.reshape(np.asarray(PARKED if block is None else block, np.float64), (-1, 3))
    data.qpos[qb + 3 : qb + 7] = (1.0, 0.0, 0.0, 0.0)
    data.mocap_pos[0] = fixture
    wrist = m.body("r_wrist_roll_link").id
    collides = lambda g: bool(m.geom_contype[g] or m.geom_conaffinity[g])  # noqa: E731
    caps = [g for g in range(m.ngeom) if m.geom_bodyid[g] == wrist and collides(g)]
    others = [
        g
        for g in range(m.ngeom)
        if collides(g)
        and (
            m.geom_bodyid[g] == 0
            or m.body_mocapid[m.geom_bodyid[g]] >= 0
            or (m.geom_bodyid[g] == block_body and block is not None)
        )
    ]
    reach = 4 * NEAR_BLOCK_CLEARANCE
    fromto = np.zeros(6)

    def tip(q, place=places[0]):
        data.qpos[:NUM_JOINTS] = q
        data.qpos[qb : qb + 3] = place
        mujoco.mj_kinematics(m, data)
        return data.site_xpos[site].copy()

    def deficit(q):  # clearance shortfall of every (tip capsule, obstacle) pair -> [P]
        d = []
        for place in places:
            tip(q, place)
            d += [
                mujoco.mj_geomDistance(m, data, a, b, reach, fromto) for a in caps for b in others
            ]
        return np.minimum(0.0, np.asarray(d) - NEAR_BLOCK_CLEARANCE)

    def residual(q):
        return np.concatenate([tip(q) - target, 0.01 * q, 10.0 * deficit(q)])

    lo, hi = m.jnt_range[:NUM_JOINTS, 0], m.jnt_range[:NUM_JOINTS, 1]
    rng = np.random.default_rng(0)
    starts = [np.clip(np.zeros(NUM_JOINTS), lo, hi)] + [rng.uniform(lo, hi) for _ in range(15)]
    best, best_err = None, np.inf
    for q0 in starts:
        q = least_squares(residual, q0, bounds=(lo, hi)).x
        err = float(np.linalg.norm(tip(q) - target))
        if np.all(deficit(q) > -1e-4) and err < best_err:
            best, best_err = q, err
        if best_err < 1e-3:
            break
    if best is None or best_err > NEAR_BLOCK_TOLERANCE:
        raise ValueError(
            f"`target` {target.tolist()}: no start pose keeps the tip clear within "
            f"{NEAR_BLOCK_TOLERANCE} m of it (best {best_err:.3f} m)."
        )
    return best, best_err


def exploration_stats(env: "Manipulation", key: jax.Array, episodes: int = 32, std=None):
    """What undirected exploration reaches: ``episodes`` episodes of a uniformly drawn task
    with i.i.d. Gaussian torques (σ = ``std`` per joint, default e^-0.5, the embedding
    policy's initial scale, redrawn every step, clipped to [-1, 1]); the episodes run one
    after the other (``lax.map``, fast on CPU).

    Returns NumPy arrays [episodes]: ``closest`` (the tip site's smallest distance to the
    block centre, m), ``lowest_tip`` (the tip site's lowest height, m), ``block_moved``
    (the block's largest displacement from its start, m) and ``reward`` (the episode's
    summed task reward).
    """
    std = float(np.exp(-0.5) if std is None else std)
    T = int(env.horizon)

    def episode(k):
        k_task, k_reset, k_act = jax.random.split(k, 3)
        task = jax.random.randint(k_task, (), 0, env.num_tasks)
        s0 = env.reset_task(k_reset, task)
        p0 = env.block_pose(s0.pipeline_state)[0]

        def step(s, kk):
            a = jnp.clip(std * jax.random.normal(kk, (NUM_JOINTS,)), -1.0, 1.0)
            s = env.step(s, a)
            p = env.block_pose(s.pipeline_state)[0]
            tip = env.tip_position(s)
            return s, (jnp.linalg.norm(tip - p), tip[2], jnp.linalg.norm(p - p0), s.reward)

        _, (d, z, moved, r) = jax.lax.scan(step, s0, jax.random.split(k_act, T))
        return d.min(), z.min(), moved.max(), r.sum()

    run = jax.jit(lambda ks: jax.lax.map(episode, ks))
    out = run(jax.random.split(key, int(episodes)))
    names = ("closest", "lowest_tip", "block_moved", "reward")
    return {n: np.asarray(v) for n, v in zip(names, out, strict=True)}


def _factory(scene: str, phase: str):
    def make(**kwargs) -> Manipulation:
        return Manipulation(scene=scene, phase=phase, **kwargs)

    make.__doc__ = f"The {phase} tasks of the {scene!r} scene (:class:`Manipulation`)."
    return make


for _scene in SCENES:
    register(f"{_scene}_pretrain", _factory(_scene, "pretrain"))
    register(_scene, _factory(_scene, "transfer"))
