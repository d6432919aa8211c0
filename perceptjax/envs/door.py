"""Door opening (spec §6): a 6-DoF arm with an L-shaped hook pulls a hinged door open.

MJCF built here, simulated with ``mujoco.mjx`` directly (like the gripper pusher). The arm
hangs off a mocap base placed at reset anywhere in a 0.2 × 0.2 m square of the floor; its
joints are shoulder yaw and pitch, elbow pitch, forearm roll, wrist pitch and wrist roll
(links 0.35 / 0.3 m), all torque-driven with actions in [-1, 1]. The end effector is a
rigid L of two capsules:
a 0.12 m shaft and a 0.07 m prong pointing down, with sites at the prong's bottom and at
the shaft's tip. The door is a 0.6 × 0.04 × 0.8 m panel on a vertical hinge, range
[-1.6, 0] rad, damping 0.5, opening negative (towards the robot). Its handle is a
horizontal bar held 6 cm off the panel by two posts; the hook's prong goes into that gap
from above and pulls. Gravity is off [choice]: the hinge is vertical, so the door does
not feel it, and a torque-limited 3-D arm under gravity would spend the episode holding
itself up. Control period 0.05 s (10 substeps of 5 ms), T = 100.

TVLG state (28): arm q (6), q̇ (6), door angle and angular velocity (2), hook bottom and
tip positions (3 + 3) and velocities (3 + 3), base xy (2; constant within an episode, so
one cost and one model serve every condition). Cost (A.1.3, with the spec's choices):
``5 (t/T)² ℓ_{1,0}(θ + 1)`` plus, for ``t ≤ 25``, ``ℓ_{10,0.1}(hook bottom − point 5 cm
above the handle)`` and after that ``ℓ_{10,0.1}(hook bottom − point inside the handle)``,
plus ``½·10⁻³‖u‖²``. The handle points are closed-form functions of θ (they ride on the
door), so the cost is a function of x.

Conditions: the base at the four corners of the square (training); ``reset`` draws a
uniform position in the square (testing).

Placement [choice]: the hinge stands 0.70 m in front of the square's centre. With it at
0.55 m (the first version) the handle's arc passed within 0.1–0.15 m of the bases nearest the
door: the arm, holding the handle from its start configuration (elbow up, prong down), hit
its elbow limit at −0.475 / −0.55 rad from the two near corners and before −0.8 rad from
48 % of random test positions (:func:`handle_path`), so opening the door would have needed
a change of arm configuration mid-pull. At 0.70 m the start configuration holds the handle
to at least −0.95 rad from every corner, and :func:`scripted_open` opens the door past
−0.8 rad from every corner and every tested position (tests).

Network input (``observation``): ``"state"``, the whole TVLG state (28), or ``"joints"``,
the joint angles and velocities only (arm q and q̇, door angle and angular velocity; 14),
the network input of the public GPS door. With ``"joints"`` the network does not see the
base position: the arm starts in the same configuration from every base.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from scipy.optimize import least_squares

from perceptjax.control.cost import RobustCost, RobustTerm
from perceptjax.envs.base import register
from perceptjax.envs.mjx_task import MJXTask, track_joints

# Door geometry (world frame). The hinge is a vertical axis at HINGE; the closed panel
# extends from the hinge towards −y, its robot-side face at x = HINGE[0] − 0.02. The
# placement is a choice (module docstring).
HINGE = np.array([0.70, 0.30])
PANEL_HALF = np.array([0.02, 0.30, 0.40])  # thickness, width, height (half sizes)
HANDLE_Z = 0.45
HANDLE_OFF = 0.06  # bar axis distance from the panel face
HANDLE_Y = -0.40  # along the closed panel, relative to the hinge
ABOVE = 0.05
OBSERVATIONS = ("state", "joints")

_XML = f"""
<mujoco model="door_opening">
  <compiler angle="radian"/>
  <option timestep="0.005" gravity="0 0 0" integrator="implicitfast"/>
  <default>
    <joint damping="0.5" armature="0.02"/>
    <geom contype="0" conaffinity="0" rgba="0.5 0.5 0.6 1"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.9 0.9 0.9 1"/>
    <body name="base" mocap="true" pos="0 0 0.45">
      <geom type="cylinder" size="0.06 0.05" mass="1"/>
      <body name="upper" pos="0 0 0">
        <joint name="shoulder_yaw" type="hinge" axis="0 0 1" range="-1.5 1.5"/>
        <joint name="shoulder_pitch" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 0.35 0 0" size="0.025" mass="1.0"/>
        <body name="fore" pos="0.35 0 0">
          <joint name="elbow_pitch" type="hinge" axis="0 1 0" range="-2.5 2.5"/>
          <joint name="forearm_roll" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.6"/>
          <body name="hand" pos="0.3 0 0">
            <joint name="wrist_pitch" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
            <joint name="wrist_roll" type="hinge" axis="1 0 0" range="-1.5 1.5"/>
            <geom name="shaft" type="capsule" fromto="0 0 0 0.12 0 0" size="0.01" mass="0.1"
                  contype="1" conaffinity="1"/>
            <geom name="prong" type="capsule" fromto="0.12 0 0 0.12 0 -0.07" size="0.008"
                  mass="0.05" contype="1" conaffinity="1"/>
            <site name="hook_bottom" pos="0.12 0 -0.07" size="0.01"/>
            <site name="hook_tip" pos="0.12 0 0" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
    <body name="door" pos="{HINGE[0]} {HINGE[1]} 0">
      <joint name="hinge" type="hinge" axis="0 0 1" range="-1.6 0" limited="true"
             damping="0.5" armature="0"/>
      <geom name="panel" type="box" pos="0 {-PANEL_HALF[1]} {PANEL_HALF[2]}"
            size="{PANEL_HALF[0]} {PANEL_HALF[1]} {PANEL_HALF[2]}" mass="2"
            contype="2" conaffinity="1" rgba="0.6 0.4 0.2 1"/>
      <geom name="post_a" type="capsule" size="0.008" mass="0.02" contype="2" conaffinity="1"
            fromto="{-PANEL_HALF[0]} {HANDLE_Y - 0.06} {HANDLE_Z}
                    {-PANEL_HALF[0] - HANDLE_OFF} {HANDLE_Y - 0.06} {HANDLE_Z}"/>
      <geom name="post_b" type="capsule" size="0.008" mass="0.02" contype="2" conaffinity="1"
            fromto="{-PANEL_HALF[0]} {HANDLE_Y + 0.06} {HANDLE_Z}
                    {-PANEL_HALF[0] - HANDLE_OFF} {HANDLE_Y + 0.06} {HANDLE_Z}"/>
      <geom name="bar" type="capsule" size="0.01" mass="0.05" contype="2" conaffinity="1"
            fromto="{-PANEL_HALF[0] - HANDLE_OFF} {HANDLE_Y - 0.06} {HANDLE_Z}
                    {-PANEL_HALF[0] - HANDLE_OFF} {HANDLE_Y + 0.06} {HANDLE_Z}"
            rgba="0.8 0.8 0.1 1"/>
      <site name="in_handle" pos="{-PANEL_HALF[0] - HANDLE_OFF / 2} {HANDLE_Y} {HANDLE_Z}"
            size="0.01"/>
      <site name="above_handle"
            pos="{-PANEL_HALF[0] - HANDLE_OFF / 2} {HANDLE_Y} {HANDLE_Z + ABOVE}" size="0.01"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder_yaw" gear="6" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="shoulder_pitch" gear="6" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow_pitch" gear="4" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="forearm_roll" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_pitch" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_roll" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""

# Arm start (shoulder yaw, shoulder pitch, elbow, forearm roll, wrist pitch, wrist roll):
# elbow folded, prong vertical, hook bottom 0.36 m in front of the base at handle height.
ARM_Q0 = np.array([0.0, -1.2, 2.4, 0.0, -1.2, 0.0])
SQUARE = 0.1  # half side of the base square, centred at the origin
CORNERS = np.array([[-SQUARE, -SQUARE], [-SQUARE, SQUARE], [SQUARE, -SQUARE], [SQUARE, SQUARE]])
TARGET_ANGLE = -1.0
SUCCESS_ANGLE = -0.8
SWITCH_STEP = 25


def handle_points(theta):
    """World xyz of the point inside the handle and the point 5 cm above it [2, 3] at door
    angle ``theta`` (closed form, differentiable)."""
    local = jnp.array([-PANEL_HALF[0] - HANDLE_OFF / 2, HANDLE_Y])
    c, s = jnp.cos(theta), jnp.sin(theta)
    xy = jnp.asarray(HINGE) + jnp.stack([c * local[0] - s * local[1], s * local[0] + c * local[1]])
    inside = jnp.concatenate([xy, jnp.full((1,), HANDLE_Z)])
    return jnp.stack([inside, inside + jnp.array([0.0, 0.0, ABOVE])])


class DoorOpening(MJXTask):
    """Follows :mod:`perceptjax.envs.base`; physics by ``mujoco.mjx`` directly."""

    state_size = 28

    def __init__(self, horizon: int = 100, torque_weight: float = 1e-3, observation: str = "state"):
        if observation not in OBSERVATIONS:
            raise ValueError(f"`observation` must be one of {OBSERVATIONS}; got {observation!r}.")
        super().__init__(_XML)
        self.observation = observation
        self.horizon = int(horizon)
        self.num_conditions = len(CORNERS)
        self._corners = jnp.asarray(CORNERS)
        self._sites = tuple(self.mj_model.site(n).id for n in ("hook_bottom", "hook_tip"))
        self._hand = int(self.mj_model.body("hand").id)
        T = self.horizon

        def approach(x, u, t):
            above, inside = handle_points(x[12])
            return x[14:17] - jnp.where(t <= SWITCH_STEP, above, inside)

        self.cost = RobustCost(
            terms=(
                RobustTerm(
                    lambda x, u, t: jnp.sqrt(5.0) * (t / T) * (x[12:13] - TARGET_ANGLE),
                    1.0,
                    0.0,
                    1.0,
                    "door_angle",
                ),
                RobustTerm(approach, 10.0, 0.1, 1.0, "hook_handle"),
            ),
            torque_weight=torque_weight,
        )

    goal_radius = 0.2  # |θ − θ*| ≤ 0.2 rad, i.e. θ ≤ −0.8 (the spec's success)
    metric_label = "max(min θ + 1, 0) [rad]"
    contact_slice = (12, 13)  # the hinge angle: first contact when the door has moved 0.01 rad
    contact_tol = 0.01

    @staticmethod
    def distance(x):
        """``max(θ − θ*, 0)`` (rad) for TVLG states [..., 28]: how far the door is from
        open (θ* = −1)."""
        return jnp.maximum(x[..., 12] - TARGET_ANGLE, 0.0)

    @classmethod
    def episode_distance(cls, xs):
        """``max(min_t θ_t − θ*, 0)`` of episodes [..., T, 28]; success (min angle ≤ −0.8)
        is a value ≤ ``goal_radius``."""
        return jnp.maximum(jnp.min(xs[..., 12], axis=-1) - TARGET_ANGLE, 0.0)

    secondary_name = "hook_handle_distance"

    @classmethod
    def secondary_metric(cls, xs):
        """Closest approach (m) of the hook bottom to the point inside the handle after the
        cost's switch step, for episodes [..., T, 28] (spec E2: "within 3 cm")."""
        late = xs[..., SWITCH_STEP + 1 :, :]
        inside = jax.vmap(lambda th: handle_points(th)[0])(late[..., 12].reshape(-1))
        inside = inside.reshape(*late.shape[:-1], 3)
        return jnp.min(jnp.linalg.norm(late[..., 14:17] - inside, axis=-1), axis=-1)

    def policy_observation(self, x):
        """Network input of TVLG states ``x`` [..., 28]: ``x`` itself, or ``x[..., :14]``
        (joint angles and velocities) with ``observation="joints"``."""
        return x[..., :14] if self.observation == "joints" else x

    def _start(self, base):
        q = jnp.concatenate([jnp.asarray(ARM_Q0, base.dtype), jnp.zeros(1, base.dtype)])
        ps = self.pipeline_init(q, jnp.zeros_like(q), base)
        zero = jnp.zeros(())
        info = {"t": jnp.zeros((), jnp.int32), "base": base, "min": zero}
        metrics = {"angle": zero, "min_angle": zero, "final_distance": zero}
        return State(ps, self._tvlg(ps, base), zero, zero, metrics, info)

    def reset_to(self, condition) -> State:
        return self._start(self._corners[condition])

    def reset(self, rng: jax.Array) -> State:
        return self._start(jax.random.uniform(rng, (2,), minval=-SQUARE, maxval=SQUARE))

    def _tvlg(self, ps, base):
        pos = [ps.site_xpos[sid] for sid in self._sites]
        vel = [self.site_velocity(ps, sid, self._hand) for sid in self._sites]
        return jnp.concatenate(
            [ps.qpos[:6], ps.qvel[:6], ps.qpos[6:7], ps.qvel[6:7], *pos, *vel, base]
        )

    def tvlg_state(self, state: State) -> jax.Array:
        return self._tvlg(state.pipeline_state, state.info["base"])

    def step(self, state: State, action: jax.Array) -> State:
        # the observation is the TVLG state: no second set of site Jacobians per step
        t, x, action, reward = self._step_reward(state, action, state.obs)
        ps = self.pipeline_step(state.pipeline_state, action)
        theta = ps.qpos[6]
        # Minimum hinge angle so far; brax sums per-step metrics, so the episode minimum is
        # reported on the last step only (as the reacher's final distance).
        running = jnp.where(t == 0, theta, jnp.minimum(state.info["min"], theta))
        metrics = {
            **state.metrics,
            "angle": theta,
            "min_angle": self.last_step_metric(t, running),
            # The task metric max(min θ − θ*, 0) (``episode_distance``).
            "final_distance": self.last_step_metric(t, jnp.maximum(running - TARGET_ANGLE, 0.0)),
        }
        return state.replace(
            pipeline_state=ps,
            obs=self._tvlg(ps, state.info["base"]),
            reward=reward,
            metrics=metrics,
            info={**state.info, "t": t + 1, "min": running},
        )


def _hook_ik(m, d, target, theta, v0, slide=0.04, prong_weight=0.1):
    """Joint angles and hook slide ``v`` [7] putting the hook's bottom at ``target`` [3]
    moved by ``v[6]`` (|v[6]| ≤ ``slide``) along the handle bar, prong near vertical, door at
    ``theta``; least squares from ``v0`` (weakly regularised towards it). Returns ``(v,
    position error (m), number of contacts at the solution)``."""
    bottom, tip = (m.site(n).id for n in ("hook_bottom", "hook_tip"))
    lo = np.r_[m.jnt_range[:6, 0], -slide - 1e-9]
    hi = np.r_[m.jnt_range[:6, 1], slide + 1e-9]
    bar = np.array([-np.sin(theta), np.cos(theta), 0.0])

    def residual(v):
        d.qpos[:6], d.qpos[6] = v[:6], theta
        mujoco.mj_kinematics(m, d)
        b, t = d.site_xpos[bottom], d.site_xpos[tip]
        return np.concatenate(
            [b - target - v[6] * bar, prong_weight * (t[:2] - b[:2]), 1e-3 * (v - v0)]
        )

    sol = least_squares(residual, np.clip(v0, lo, hi), bounds=(lo, hi))
    d.qpos[:6], d.qpos[6] = sol.x[:6], theta
    mujoco.mj_forward(m, d)
    return sol.x, float(np.linalg.norm(sol.fun[:3])), int(d.ncon)


def _check_base(base) -> np.ndarray:
    base = np.asarray(base, float)
    if base.shape != (2,) or not np.all(np.abs(base) <= SQUARE + 1e-9):
        raise ValueError(
            f"`base` must be an xy position [2] in the square |x|, |y| ≤ {SQUARE}; got {base!r}."
        )
    return base


def handle_path(env: DoorOpening, base, theta_end: float = -1.0, num: int = 21):
    """The arm's path holding the handle from its start configuration (``ARM_Q0``: elbow
    up, prong down) as the door opens from 0 to ``theta_end``, for a base at ``base`` [2]:
    inverse kinematics at ``num`` hinge angles, each from the previous solution, with the
    hook's bottom in the handle's gap (it may slide 4 cm along the bar) and the prong near
    vertical. The path ends where the solution leaves the handle (error > 2 mm) or the hook
    touches the door (the elbow at its limit, typically).

    Returns ``(thetas [k], q [k, 6])``: the hinge angles held (``thetas[-1]`` is the most
    open; ``k = 0`` if the closed door's handle is out of reach) and the joint angles.

    Raises ``ValueError`` for a ``base`` outside the square, ``theta_end`` outside the
    hinge's opening range [-1.6, 0) or ``num`` < 2.
    """
    base = _check_base(base)
    if not -1.6 <= float(theta_end) < 0.0:
        raise ValueError(f"`theta_end` must be in [-1.6, 0) rad (opening); got {theta_end}.")
    if int(num) < 2:
        raise ValueError(f"`num` must be at least 2; got {num}.")
    m = env.mj_model
    d = mujoco.MjData(m)
    d.mocap_pos[0, :2] = base
    v, thetas, path = np.r_[ARM_Q0, 0.0], [], []
    for theta in np.linspace(0.0, float(theta_end), int(num)):
        v, err, ncon = _hook_ik(m, d, np.asarray(handle_points(theta))[0], theta, v)
        if err > 2e-3 or ncon:
            break
        thetas.append(theta)
        path.append(v[:6])
    return np.asarray(thetas), np.asarray(path).reshape(-1, 6)


def scripted_open(
    env: DoorOpening, base, natural_frequency: float = 20.0, lead: float = 0.1
) -> dict:
    """A scripted door opener for a base at ``base`` [2], on MuJoCo's C engine with
    ``env``'s model: the check that the door can be opened past the success angle within
    ``env.horizon`` steps under the action bounds, by the hook's contact (the hook is the
    arm's only colliding part).

    1. Steps 0–20: joint-space cosine move from ``ARM_Q0`` to a pose with the hook's
       bottom 8 cm above the point inside the handle (inverse kinematics seeded from the
       first pose of :func:`handle_path`).
    2. Steps 20–32: down to that first pose, the hook in the handle's gap.
    3. Then the pull: the reference is :func:`handle_path` at the door's current angle
       minus ``lead`` (rad), clipped to the path's range, so the prong presses the bar
       towards the robot.

    Each control step tracks the reference with
    :func:`~perceptjax.envs.mjx_task.track_joints` at ``natural_frequency`` rad/s.

    Returns:
      ``{"min_angle": min_t θ_t (rad), "angles": [T], "actions": [T, 6], "reach": the most
      open angle of the planned path}``.

    Raises ``ValueError`` for a ``base`` outside the square or from which the handle is out
    of reach, ``env.horizon`` < 40 (no time to pull), ``natural_frequency`` ≤ 0 or
    ``lead`` < 0.
    """
    base = _check_base(base)
    if env.horizon < 40:
        raise ValueError(f"`env.horizon` must be at least 40 steps; got {env.horizon}.")
    if not float(natural_frequency) > 0.0:
        raise ValueError(f"`natural_frequency` must be positive; got {natural_frequency}.")
    if not float(lead) >= 0.0:
        raise ValueError(f"`lead` must be non-negative; got {lead}.")
    thetas, path = handle_path(env, base)
    if len(thetas) < 2:
        raise ValueError(f"the handle is out of the arm's reach from `base` {base}.")
    m = env.mj_model
    d = mujoco.MjData(m)
    d.mocap_pos[0, :2] = base
    above = np.asarray(handle_points(0.0))[1] + np.array([0.0, 0.0, 0.03])
    v_above, err, ncon = _hook_ik(m, d, above, 0.0, np.r_[path[0], 0.0], slide=0.0)
    if err > 2e-3 or ncon:
        raise ValueError(f"no collision-free pose above the handle from `base` {base}.")
    q_above = v_above[:6]
    d = mujoco.MjData(m)
    d.qpos[:6] = ARM_Q0
    d.mocap_pos[0, :2] = base
    mujoco.mj_forward(m, d)
    angles, actions = [], []

    def ease(t, t0, t1):
        return 0.5 - 0.5 * np.cos(np.pi * (t - t0) / (t1 - t0))

    for t in range(env.horizon):
        if t <= 20:
            q_ref = ARM_Q0 + ease(t, 0, 20) * (q_above - ARM_Q0)
        elif t <= 32:
            q_ref = q_above + ease(t, 20, 32) * (path[0] - q_above)
        else:
            held = np.clip(d.qpos[6] - lead, thetas[-1], 0.0)
            q_ref = np.array([np.interp(-held, -thetas, path[:, j]) for j in range(6)])
        actions.append(track_joints(m, d, q_ref, natural_frequency, env.n_frames))
        angles.append(float(d.qpos[6]))
    angles = np.asarray(angles)
    return {
        "min_angle": float(angles.min()),
        "angles": angles,
        "actions": np.asarray(actions),
        "reach": float(thetas[-1]),
    }


register("door_opening", DoorOpening)
