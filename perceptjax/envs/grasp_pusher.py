"""Gripper-pusher with an actuated parallel gripper (chapter 7, spec §7 E7).

The chapter-6 gripper-pusher arm (:mod:`perceptjax.envs.pusher`: a planar arm on a fixed
base, shoulder, elbow and wrist yaw on vertical axes plus a wrist pitch held at zero, links
0.3 / 0.3 m, the same gears and joint damping, gravity off, 0.05 s control period of 10
substeps) with the fixed U replaced by a parallel gripper: two fingers on slide joints
coupled by a joint equality (they open and close together) and driven by one position
actuator, so ``d_u = 5`` (shoulder, elbow, wrist yaw, wrist pitch, gripper). A 5 cm block of
0.2 kg slides on the table (slide x, slide y, hinge z, each damped); the fingers and the
palm are its only contacts, with friction 1, enough to hold it. The goal is a site.

Gripper: the finger opening is ``s`` (m, per finger, 0 = 4.5 cm from the hand axis); the
actuator's command ``a₅ ∈ [-1, 1]`` sets the target ``s* = 0.03 a₅`` (stiffness 200 N/m),
limited to ``s ∈ [-0.03, 0.015]``. Fingers touch an aligned block at ``s = −0.01``, so a
closed command squeezes it with about 4 N.

Resets (``mode``):

- ``"grasp"``: random arm (shoulder in [-0.9, 0.9], elbow in [0.6, 2.0], wrist yaw in
  [-1, 1] rad), gripper open, block and goal uniform in the annulus 0.3–0.55 m about the
  base at angles [-1.2, 1.2] rad, the block at least 0.12 m from the hand and the goal at
  least 0.15 m from the block (the grasp experts' and the imitation learner's starts);
- ``"push"``: the block already inside the closed gripper at a random arm configuration
  whose grasp point lies in that annulus, a random goal (the push experts' starts);
- ``"mixed"``: either, with probability ½ each.

Observation [19]: ``[q (4), q̇ (4), s, ṡ, grasp point xy (2), block xy (2), block yaw,
block velocity xy (2), goal xy (2)]`` (offsets: :data:`OBS`). Reward (for experts;
imitation ignores it): grasp mode ``−‖grasp − block‖ + grasped``, push mode
``−‖block − goal‖``, mixed: their sum. ``State.metrics``: ``grasped`` (1 when the block sits
centred in the closed gripper, :meth:`GraspPusher.grasped`), ``block_goal`` (m).

:func:`expert_action` is the scripted expert of either skill (inverse kinematics plus
joint PD control, spec §7's allowed experts), a function of the observation only.
"""

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State

from perceptjax.envs.base import register
from perceptjax.envs.mjx_task import MJXEnv

__all__ = ["MODES", "OBS", "SKILLS", "GraspPusher", "expert_action", "grasp_point"]

MODES = ("grasp", "push", "mixed")
SKILLS = ("grasp", "push")
LINKS = (0.3, 0.3)
HAND = 0.14  # wrist → grasp point (block centre against the palm)
OPEN_SCALE = 0.03  # finger target per unit command (m)
CONTACT_S = -0.01  # finger opening at which the fingers touch an aligned block
GEARS = (2.0, 1.0, 0.3, 0.3)
# Observation slots (start, stop).
OBS = {
    "q": (0, 4),
    "qd": (4, 8),
    "s": (8, 9),
    "sd": (9, 10),
    "grasp": (10, 12),
    "block": (12, 14),
    "block_yaw": (14, 15),
    "block_vel": (15, 17),
    "goal": (17, 19),
}

_XML = """
<mujoco model="grasp_pusher">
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
              <joint name="wrist_yaw" type="hinge" axis="0 0 1" damping="0.1"/>
              <joint name="wrist_pitch" type="hinge" axis="0 1 0" range="-1 1" limited="true"
                     damping="2"/>
              <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.015" mass="0.2"/>
              <geom name="palm" type="capsule" fromto="0.1 -0.065 -0.02 0.1 0.065 -0.02"
                    size="0.012" mass="0.05" contype="1" conaffinity="2" friction="1 0.01 0.001"/>
              <body name="finger_l" pos="0.135 0.045 -0.02">
                <joint name="finger_l" type="slide" axis="0 1 0" range="-0.03 0.015"
                       limited="true" damping="2" armature="0.01"/>
                <geom type="capsule" fromto="-0.035 0 0 0.035 0 0" size="0.01" mass="0.05"
                      contype="1" conaffinity="2" friction="1 0.01 0.001"/>
              </body>
              <body name="finger_r" pos="0.135 -0.045 -0.02">
                <joint name="finger_r" type="slide" axis="0 -1 0" range="-0.03 0.015"
                       limited="true" damping="2" armature="0.01"/>
                <geom type="capsule" fromto="-0.035 0 0 0.035 0 0" size="0.01" mass="0.05"
                      contype="1" conaffinity="2" friction="1 0.01 0.001"/>
              </body>
              <site name="grasp" pos="0.14 0 -0.02" size="0.01"/>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="block" pos="0 0 0.03">
      <joint name="block_x" type="slide" axis="1 0 0" damping="0.4" armature="0"/>
      <joint name="block_y" type="slide" axis="0 1 0" damping="0.4" armature="0"/>
      <joint name="block_yaw" type="hinge" axis="0 0 1" damping="0.002" armature="0"/>
      <geom name="block" type="box" size="0.025 0.025 0.025" mass="0.2"
            contype="2" conaffinity="1" rgba="0.2 0.4 0.9 1" friction="1 0.01 0.001"/>
    </body>
  </worldbody>
  <equality>
    <joint joint1="finger_r" joint2="finger_l" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <motor joint="shoulder" gear="2" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="1" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_yaw" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist_pitch" gear="0.3" ctrlrange="-1 1" ctrllimited="true"/>
    <position joint="finger_l" gear="33.3333333" kp="0.18" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""

# qpos layout: arm 0:4, fingers 4:6 (l, r), block 6:9 (x, y, yaw).
_ARM, _FINGERS, _BLOCK = slice(0, 4), slice(4, 6), slice(6, 9)


def grasp_point(q: jax.Array) -> jax.Array:
    """Grasp point xy [..., 2] of arm angles ``q`` [..., ≥3] (planar forward kinematics)."""
    a1 = q[..., 0]
    a2 = a1 + q[..., 1]
    a3 = a2 + q[..., 2]
    l1, l2 = LINKS
    x = l1 * jnp.cos(a1) + l2 * jnp.cos(a2) + HAND * jnp.cos(a3)
    y = l1 * jnp.sin(a1) + l2 * jnp.sin(a2) + HAND * jnp.sin(a3)
    return jnp.stack([x, y], -1)


def _wrap_near(angle, ref):
    return ref + jnp.mod(angle - ref + jnp.pi, 2 * jnp.pi) - jnp.pi


def arm_ik(p: jax.Array, psi: jax.Array, qref: jax.Array) -> jax.Array:
    """Arm angles [4] putting the grasp point at ``p`` [2] with hand yaw ``psi`` (elbow bent
    positively; angles unwrapped near ``qref`` [4]; out-of-reach targets clip to the
    workspace boundary)."""
    l1, l2 = LINKS
    w = p - HAND * jnp.stack([jnp.cos(psi), jnp.sin(psi)])
    c2 = jnp.clip((w @ w - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0)
    q2 = jnp.arccos(c2)
    q1 = jnp.arctan2(w[1], w[0]) - jnp.arctan2(l2 * jnp.sin(q2), l1 + l2 * jnp.cos(q2))
    q1 = _wrap_near(q1, qref[0])
    q3 = _wrap_near(psi - q1 - q2, qref[2])
    return jnp.stack([q1, q2, q3, jnp.zeros_like(q1)])


# Joint PD gains of the scripted experts (N·m/rad, N·m·s/rad).
KP = np.array([6.0, 3.0, 0.6, 0.6])  # (NumPy: importing creates no JAX backend)
KD = np.array([0.6, 0.3, 0.04, 0.04])


def expert_action(obs: jax.Array, skill) -> jax.Array:
    """The scripted expert's action [5] for observation ``obs`` [19]; ``skill`` 0 = grasp,
    1 = push (may be traced).

    - grasp: the hand turns radially (yaw of the block's bearing from the base) and the grasp
      point goes to 8 cm short of the block on that ray, then, once within 1.2 cm of the
      ray and behind the block, slides onto the block; the gripper stays open and closes
      when the grasp point is within 1.2 cm of the block centre;
    - push: the gripper stays closed and the grasp point moves towards the goal by at most
      5 cm per step's target, the hand's yaw kept.

    Both track the inverse-kinematics joint targets with joint PD (:data:`KP`, :data:`KD`),
    scaled by the gears and clipped to [-1, 1]; the wrist pitch is held at zero.
    """
    if obs.ndim != 1 or obs.shape[0] < OBS["goal"][1]:
        raise ValueError(
            f"`obs` must be one observation of shape ({OBS['goal'][1]},) (vmap for a batch); "
            f"got shape {obs.shape}."
        )
    if isinstance(skill, int | np.integer) and skill not in (0, 1):
        raise ValueError(f"`skill` must be 0 (grasp) or 1 (push); got {skill}.")
    sl = lambda name: obs[slice(*OBS[name])]
    q, qd, grasp, block, goal = sl("q"), sl("qd"), sl("grasp"), sl("block"), sl("goal")
    # grasp
    psi = jnp.arctan2(block[1], block[0])
    h = jnp.stack([jnp.cos(psi), jnp.sin(psi)])
    rel = grasp - block
    along = rel @ h
    lateral = jnp.abs(rel @ jnp.stack([-h[1], h[0]]))
    yaw = q[0] + q[1] + q[2]
    aligned = (lateral < 0.012) & (along < 0.01) & (jnp.abs(_wrap_near(yaw, psi) - psi) < 0.15)
    target_g = jnp.where(aligned, block, block - 0.08 * h)
    close_g = jnp.linalg.norm(rel) < 0.012
    # push
    d = goal - block
    dist = jnp.linalg.norm(d)
    step = jnp.minimum(dist, 0.05) * d / jnp.maximum(dist, 1e-6)
    target_p = grasp + step
    is_push = jnp.asarray(skill) == 1
    target = jnp.where(is_push, target_p, target_g)
    psi_t = jnp.where(is_push, yaw, _wrap_near(psi, yaw))
    q_star = arm_ik(target, psi_t, q)
    tau = KP * (q_star - q) - KD * qd
    arm = jnp.clip(tau / jnp.asarray(GEARS), -1.0, 1.0)
    grip = jnp.where(is_push | close_g, -1.0, 1.0)
    return jnp.concatenate([arm, grip[None]]).astype(obs.dtype)


class GraspPusher(MJXEnv):
    """brax ``Env`` on ``mujoco.mjx``; see the module docstring.

    Arguments:
      mode: reset distribution, one of :data:`MODES`.
      horizon: episode length T (the step counter ``info["t"]``; ``done`` stays 0).
    """

    n_frames = 10

    def __init__(self, mode: str = "grasp", horizon: int = 100):
        if mode not in MODES:
            raise ValueError(f"`mode` must be one of {MODES}; got {mode!r}.")
        if int(horizon) < 1:
            raise ValueError(f"`horizon` must be >= 1; got {horizon}.")
        self.mode, self.horizon = mode, int(horizon)
        super().__init__(_XML)
        self._grasp = self.mj_model.site("grasp").id

    @property
    def observation_size(self) -> int:
        return OBS["goal"][1]

    @property
    def dt(self) -> float:
        return self.n_frames * float(self.mj_model.opt.timestep)

    # -- state ------------------------------------------------------------------------
    def observation(self, data, goal: jax.Array) -> jax.Array:
        """Observation [19] of MJX data and the goal [2]."""
        qp, qv = data.qpos, data.qvel
        grasp = data.site_xpos[self._grasp][:2]
        return jnp.concatenate(
            [qp[_ARM], qv[_ARM], qp[4:5], qv[4:5], grasp, qp[6:8], qp[8:9], qv[6:8], goal]
        )

    @staticmethod
    def grasped(obs: jax.Array) -> jax.Array:
        """1.0 where the block sits centred (within 2.5 cm of the grasp point) in a gripper
        closed onto it (opening below 0), for observations [..., 19]."""
        g, b = obs[..., 10:12], obs[..., 12:14]
        ok = (jnp.linalg.norm(g - b, axis=-1) < 0.025) & (obs[..., 8] < 0.0)
        return ok.astype(obs.dtype)

    def _reward(self, obs, mode_push):
        g, b, goal = obs[10:12], obs[12:14], obs[17:19]
        grasp_r = -jnp.linalg.norm(g - b) + self.grasped(obs)
        push_r = -jnp.linalg.norm(b - goal)
        if self.mode == "mixed":
            return grasp_r + push_r
        return jnp.where(mode_push, push_r, grasp_r)

    # -- resets -----------------------------------------------------------------------
    def _sample_arm(self, rng):
        lo = jnp.array([-0.9, 0.6, -1.0])
        hi = jnp.array([0.9, 2.0, 1.0])
        q3 = jax.random.uniform(rng, (3,), minval=lo, maxval=hi)
        return jnp.concatenate([q3, jnp.zeros(1)])

    @staticmethod
    def _annulus(rng):
        k1, k2 = jax.random.split(rng)
        r = jax.random.uniform(k1, (), minval=0.3, maxval=0.55)
        a = jax.random.uniform(k2, (), minval=-1.2, maxval=1.2)
        return r * jnp.stack([jnp.cos(a), jnp.sin(a)])

    @staticmethod
    def _first_valid(valid, values):
        i = jnp.argmax(valid)  # the first candidate that passes (0 if none does)
        return jax.tree.map(lambda v: v[i], values)

    def _grasp_start(self, rng, candidates: int = 64):
        ka, kb, kg = jax.random.split(rng, 3)
        arms = jax.vmap(self._sample_arm)(jax.random.split(ka, candidates))
        blocks = jax.vmap(self._annulus)(jax.random.split(kb, candidates))
        goals = jax.vmap(self._annulus)(jax.random.split(kg, candidates))
        hand = grasp_point(arms)
        wrist_side = hand - 0.1 * jnp.stack(
            [jnp.cos(arms[:, :3].sum(-1)), jnp.sin(arms[:, :3].sum(-1))], -1
        )
        valid = (
            (jnp.linalg.norm(blocks - hand, axis=-1) > 0.12)
            & (jnp.linalg.norm(blocks - wrist_side, axis=-1) > 0.12)
            & (jnp.linalg.norm(goals - blocks, axis=-1) > 0.15)
        )
        q, block, goal = self._first_valid(valid, (arms, blocks, goals))
        fingers = jnp.full(2, 0.015)
        return q, fingers, jnp.concatenate([block, jnp.zeros(1)]), goal

    def _push_start(self, rng, candidates: int = 64):
        ka, kg = jax.random.split(rng)
        arms = jax.vmap(self._sample_arm)(jax.random.split(ka, candidates))
        goals = jax.vmap(self._annulus)(jax.random.split(kg, candidates))
        hand = grasp_point(arms)
        r = jnp.linalg.norm(hand, axis=-1)
        ang = jnp.arctan2(hand[:, 1], hand[:, 0])
        valid = (
            (r > 0.3)
            & (r < 0.55)
            & (jnp.abs(ang) < 1.2)
            & (jnp.linalg.norm(goals - hand, axis=-1) > 0.15)
        )
        q, block, goal = self._first_valid(valid, (arms, hand, goals))
        yaw = q[0] + q[1] + q[2]
        fingers = jnp.full(2, CONTACT_S)
        return q, fingers, jnp.concatenate([block, yaw[None]]), goal

    def reset(self, rng: jax.Array) -> State:
        km, ks = jax.random.split(rng)
        if self.mode == "grasp":
            push = jnp.asarray(False)
        elif self.mode == "push":
            push = jnp.asarray(True)
        else:
            push = jax.random.bernoulli(km)
        g_start, p_start = self._grasp_start(ks), self._push_start(ks)
        q, fingers, block, goal = jax.tree.map(lambda a, b: jnp.where(push, b, a), g_start, p_start)
        qpos = jnp.concatenate([q, fingers, block])
        data = self.pipeline_init(qpos, jnp.zeros_like(qpos))
        data = data.replace(ctrl=jnp.zeros_like(data.ctrl).at[4].set(jnp.where(push, -1.0, 1.0)))
        obs = self.observation(data, goal)
        zero = jnp.zeros(())
        info = {"t": jnp.zeros((), jnp.int32), "goal": goal, "push_start": push}
        metrics = {"grasped": self.grasped(obs), "block_goal": jnp.linalg.norm(block[:2] - goal)}
        return State(data, obs, zero, zero, metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        data = self.pipeline_step(state.pipeline_state, jnp.clip(action, -1.0, 1.0))
        goal = state.info["goal"]
        obs = self.observation(data, goal)
        reward = self._reward(obs, state.info["push_start"])
        metrics = {
            "grasped": self.grasped(obs),
            "block_goal": jnp.linalg.norm(obs[12:14] - goal),
        }
        info = {**state.info, "t": state.info["t"] + 1}
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, metrics=metrics, info=info
        )


register("grasp_pusher", GraspPusher)
