"""Walker-2D and Humanoid with the chapter-7 skill rewards (spec §7, §9).

Brax's own MJX-backed ``walker2d`` (6 actuators, observation [17]) and ``humanoid``
(17 actuators, observation [244]), unchanged, with the reward of one skill:

=========== ==================================================================================
skill       reward per step (``v`` the torso's (walker) or centre of mass's (humanoid) velocity)
=========== ==================================================================================
forward     brax's default: ``w_f v_x + healthy − ctrl``
backward    the forward-velocity term negated: ``−w_f v_x + healthy − ctrl``
jump        walker: ``max(0, v_z) + healthy − 10⁻³‖a‖² − 0.1 |v_x|``
balance     humanoid: ``healthy − 0.1 ‖v_xy‖ − ctrl``
=========== ==================================================================================

with brax's constants: walker ``w_f = 1``, healthy 1, ctrl ``10⁻³‖a‖²``; humanoid
``w_f = 1.25``, healthy 5, ctrl ``0.1‖u‖²`` on the actuator-scaled action. Every skill's
reward is computed at every step and kept in ``state.metrics["skill_<name>"]``, so one
rollout scores a policy under all of them (the normalised return matrix of spec E4/E5);
``state.reward`` is the chosen skill's.

``terminate``: brax's early termination when unhealthy (the experts' PPO training,
brax's default, **[choice]**), or none (the imitation learner and every evaluation: a
fixed horizon, spec §9; the healthy term is then brax's indicator ``healthy · 1[healthy]``).
"""

import warnings

import jax
import jax.numpy as jnp
from brax import envs as brax_envs
from brax.envs.base import State, Wrapper

from perceptjax.envs.base import register

__all__ = ["ROBOTS", "Locomotion", "skill_names"]

# robot -> its skills, in label order (the expert of skill k has label k)
ROBOTS = {
    "walker2d": ("forward", "backward", "jump"),
    "humanoid": ("forward", "backward", "balance"),
}


def skill_names(robot: str) -> tuple[str, ...]:
    """The skills of ``robot``; raises ``ValueError`` for an unknown robot."""
    if robot not in ROBOTS:
        raise ValueError(f"`robot` must be one of {tuple(ROBOTS)}; got {robot!r}.")
    return ROBOTS[robot]


class Locomotion(Wrapper):
    """Brax ``walker2d`` / ``humanoid`` (backend ``mjx``) with a chapter-7 skill reward.

    Args:
      robot: ``"walker2d"`` or ``"humanoid"``.
      skill: one of :data:`ROBOTS` [robot]: the reward in ``state.reward``.
      terminate: brax's done flag when unhealthy (True) or a fixed horizon (False).

    ``state.metrics`` adds ``skill_<name>`` (the per-step reward of every skill of the robot)
    and the torso's position ``torso_x``, ``torso_height`` (m) to brax's metrics.
    """

    def __init__(self, robot: str = "walker2d", skill: str = "forward", terminate: bool = False):
        skills = skill_names(robot)
        if skill not in skills:
            raise ValueError(f"`skill` must be one of {skills} for {robot}; got {skill!r}.")
        if not isinstance(terminate, bool):
            raise ValueError(f"`terminate` must be a bool; got {terminate!r}.")
        with warnings.catch_warnings():  # brax's notice that its own envs are unmaintained
            warnings.filterwarnings("ignore", message="Brax System", category=UserWarning)
            env = brax_envs.get_environment(
                robot, backend="mjx", terminate_when_unhealthy=terminate
            )
        super().__init__(env)
        self.robot, self.skill, self.skills = robot, skill, skills
        self.skill_index = skills.index(skill)
        self.terminate = terminate

    def _skill_rewards(self, ps0, ps1, action, metrics) -> dict:
        healthy = metrics["reward_healthy" if self.robot == "walker2d" else "reward_alive"]
        if self.robot == "walker2d":
            fwd, ctrl = metrics["reward_forward"], -metrics["reward_ctrl"]
            vx = metrics["x_velocity"]
            vz = (ps1.x.pos[0, 2] - ps0.x.pos[0, 2]) / self.env.dt
            jump = jnp.maximum(0.0, vz) + healthy - 1e-3 * jnp.sum(action**2) - 0.1 * jnp.abs(vx)
            return {
                "forward": fwd + healthy - ctrl,
                "backward": -fwd + healthy - ctrl,
                "jump": jump,
            }
        fwd, ctrl = metrics["forward_reward"], -metrics["reward_quadctrl"]
        vxy = jnp.sqrt(metrics["x_velocity"] ** 2 + metrics["y_velocity"] ** 2)
        return {
            "forward": fwd + healthy - ctrl,
            "backward": -fwd + healthy - ctrl,
            "balance": healthy - 0.1 * vxy - ctrl,
        }

    def reset(self, rng: jax.Array) -> State:
        with jax.numpy_rank_promotion("allow"):
            state = self.env.reset(rng)
        zero = jnp.zeros((), state.reward.dtype)
        extra = {f"skill_{s}": zero for s in self.skills}
        extra.update(
            torso_x=state.pipeline_state.x.pos[0, 0], torso_height=state.pipeline_state.x.pos[0, 2]
        )
        return state.replace(metrics={**state.metrics, **extra})

    def step(self, state: State, action: jax.Array) -> State:
        with jax.numpy_rank_promotion("allow"):
            nxt = self.env.step(state, action)
        rewards = self._skill_rewards(state.pipeline_state, nxt.pipeline_state, action, nxt.metrics)
        extra = {f"skill_{s}": rewards[s].astype(nxt.reward.dtype) for s in self.skills}
        extra.update(
            torso_x=nxt.pipeline_state.x.pos[0, 0], torso_height=nxt.pipeline_state.x.pos[0, 2]
        )
        return nxt.replace(reward=extra[f"skill_{self.skill}"], metrics={**nxt.metrics, **extra})

    def skill_reward_vector(self, state: State) -> jax.Array:
        """The last step's reward under every skill -> [S] (label order)."""
        return jnp.stack([state.metrics[f"skill_{s}"] for s in self.skills], axis=-1)


def _factory(robot: str, skill: str):
    def make(terminate: bool = False):
        return Locomotion(robot, skill, terminate)

    make.__doc__ = f"``Locomotion({robot!r}, {skill!r}, terminate)``."
    return make


for _robot, _skills in ROBOTS.items():
    for _skill in _skills:
        register(f"{_robot}_{_skill}", _factory(_robot, _skill))
