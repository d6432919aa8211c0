"""Shared bases of the environments simulated with ``mujoco.mjx`` directly:
:class:`MJXEnv` (model loading, the brax ``Env`` properties, the frame-skipped step and
site velocities; the chapter-7 grasp pusher) and :class:`MJXTask`, the control tasks on it
(gripper pusher, door opening), whose subclasses set ``state_size`` and ``n_frames`` and
build their cost."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env
from mujoco import mjx

from perceptjax.envs.base import ControlTask


def track_joints(m, d, q_ref, natural_frequency: float, n_frames: int) -> np.ndarray:
    """One control step of a scripted controller on MuJoCo's C engine: the first
    ``len(q_ref)`` joints (one motor each, in order) track ``q_ref`` by computed torque
    (``M (ω² Δq − 2ω q̇) + bias − passive``, critically damped at ``natural_frequency``
    rad/s), divided by the gears and clipped to [-1, 1]; then ``n_frames`` physics steps.
    Returns the action [len(q_ref)]."""
    n, wn = len(q_ref), float(natural_frequency)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    acc = np.zeros(m.nv)
    acc[:n] = wn**2 * (q_ref - d.qpos[:n]) - 2 * wn * d.qvel[:n]
    tau = (M @ acc)[:n] + d.qfrc_bias[:n] - d.qfrc_passive[:n]
    d.ctrl[:n] = np.clip(tau / m.actuator_gear[:n, 0], -1.0, 1.0)
    for _ in range(n_frames):
        mujoco.mj_step(m, d)
    return d.ctrl[:n].copy()


class MJXEnv(Env):
    """A brax ``Env`` on an MJCF model stepped by ``mujoco.mjx`` (``n_frames`` substeps per
    control step); subclasses define ``observation_size``, ``reset`` and ``step``."""

    n_frames = 10

    def __init__(self, xml: str):
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self.sys = mjx.put_model(self.mj_model)
        m = self.mj_model
        mocap = np.flatnonzero(m.body_mocapid >= 0)
        # mocap bodies with child bodies (the door's arm base); see ``placed_model``
        self._mocap_bodies = mocap[np.isin(mocap, m.body_parentid)]
        self._mocap_index = m.body_mocapid[self._mocap_bodies]

    def placed_model(self, data):
        """``self.sys`` with each mocap body that has child bodies moved to ``data``'s mocap
        pose. MJX's kinematics sets a mocap body's pose after its pass down the kinematic
        tree, so the body's children stay where the model's ``body_pos`` / ``body_quat``
        put it, where MuJoCo's C engine moves them with it. Mocap bodies are children of
        the world, so their model pose is their world pose; writing the mocap pose there
        makes MJX agree with the C engine (a test). MuJoCo Warp fixed the same ordering
        (google-deepmind/mujoco_warp#858); MJX's JAX implementation in mujoco 4.1–4.2 still
        has it. Models without such bodies get ``self.sys`` unchanged."""
        if not len(self._mocap_bodies):
            return self.sys
        ids, idx = self._mocap_bodies, self._mocap_index
        q = data.mocap_quat[idx]
        q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)  # as MJX and MuJoCo normalise it
        pos = jnp.asarray(self.sys.body_pos).at[ids].set(data.mocap_pos[idx])
        quat = jnp.asarray(self.sys.body_quat).at[ids].set(q)
        return self.sys.replace(body_pos=pos, body_quat=quat)

    @property
    def action_size(self) -> int:
        return int(self.mj_model.nu)

    @property
    def backend(self) -> str:
        return "mjx"

    def pipeline_init(self, q, qd, mocap_xy=None):
        """Forward kinematics of ``q``, ``q̇``; ``mocap_xy`` [2] places the first mocap
        body in the plane."""
        data = mjx.make_data(self.sys)
        data = data.replace(qpos=q.astype(data.qpos.dtype), qvel=qd.astype(data.qvel.dtype))
        if mocap_xy is not None:
            mocap = data.mocap_pos.at[0, :2].set(jnp.asarray(mocap_xy, data.mocap_pos.dtype))
            data = data.replace(mocap_pos=mocap)
        return mjx.forward(self.placed_model(data), data)

    def pipeline_step(self, data, action):
        data = data.replace(ctrl=action.astype(data.ctrl.dtype))
        sys = self.placed_model(data)

        def body(d, _):
            return mjx.step(sys, d), None

        data, _ = jax.lax.scan(body, data, None, length=self.n_frames)
        return data

    def site_velocity(self, data, site: int, body: int) -> jax.Array:
        """World velocity [3] of a site fixed to ``body``: ``J_p(site) q̇``."""
        jacp, _ = mjx.jac(self.sys, data, data.site_xpos[site], body)
        return jacp.T @ data.qvel


class MJXTask(ControlTask, MJXEnv):
    """An MJCF task on MJX following :mod:`perceptjax.envs.base`; the network and brax
    observation is the TVLG state."""

    @property
    def observation_size(self) -> int:
        return self.state_size
