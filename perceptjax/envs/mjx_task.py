"""Shared bases of the environments simulated with ``mujoco.mjx`` directly:
:class:`MJXEnv` (model loading, the brax ``Env`` properties, the frame-skipped step and
site velocities; the chapter-7 grasp pusher) and :class:`MJXTask`, the control tasks on it
(gripper pusher, door opening), whose subclasses set ``state_size`` and ``n_frames`` and
build their cost."""

import jax
import jax.numpy as jnp
import mujoco
from brax.envs.base import Env
from mujoco import mjx

from perceptjax.envs.base import ControlTask


class MJXEnv(Env):
    """A brax ``Env`` on an MJCF model stepped by ``mujoco.mjx`` (``n_frames`` substeps per
    control step); subclasses define ``observation_size``, ``reset`` and ``step``."""

    n_frames = 10

    def __init__(self, xml: str):
        self.mj_model = mujoco.MjModel.from_xml_string(xml)
        self.sys = mjx.put_model(self.mj_model)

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
        return mjx.forward(self.sys, data)

    def pipeline_step(self, data, action):
        data = data.replace(ctrl=action.astype(data.ctrl.dtype))

        def body(d, _):
            return mjx.step(self.sys, d), None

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
