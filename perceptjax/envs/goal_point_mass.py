"""Multi-task goal-reaching point mass of chapter 8 (PM-2, PM-4, PM-dup; spec §7, §9).

A sphere (radius 0.05 m, mass 1 kg) on two damped slide joints (damping 1 N·s/m) is pushed
by two motors (gear 1, force ``u ∈ [-1, 1]²``) on a plane. Per episode a task ``t`` is drawn
uniformly; the reward is graded inside the goal regions of that task and 0 outside:
``r = max_g max(0, 1 − ‖p − g‖ / goal_radius)`` over the task's goals ``g``.

Variants (goals in metres):

- ``"pm2"``: 2 tasks, goal ``(−1, 0)`` (task 0) and ``(1, 0)`` (task 1);
- ``"pm4"``: 1 task with four goals ``(±1, 0)``, ``(0, ±1)``, any of which rewards;
- ``"pmdup"``: 4 tasks, goals ``(1, 0)``, ``(−1, 0)``, ``(1, 0)`` (task 2 ≡ task 0), ``(0, 1)``.

Shapes: ``goals`` [T, G, 2] and ``goal_mask`` [T, G] (bool; the goal sets padded to the
largest, G); ``goal_points`` [K, 2] (the distinct goals of the variant). Observation [4]:
``[p (2), v (2)]``; action [2]. Two backends with identical observations:

- ``"jax"`` (pure JAX, ``pipeline_state = [p, v]`` [4]): MuJoCo's Euler step with implicit
  joint damping (``mjENBL_EULERDAMP``, MuJoCo's default),
  ``v' = v + h (u − d v) / (m + h d)``, ``p' = p + h v'`` with m = 1, d = 1, h = ``timestep``;
- ``"mjx"`` (``pipeline_state`` the ``mujoco.mjx.Data`` of :func:`point_mass_xml`'s model).

``done`` is always 0: the learner ends episodes after ``horizon`` steps. ``State.info``
holds ``"task"`` and ``"t"`` (int32 scalars); ``State.metrics["distance"]`` is the distance
to the task's nearest goal.
"""

import math
import numbers

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from perceptjax.envs.base import register

VARIANTS = ("pm2", "pm4", "pmdup")
BACKENDS = ("jax", "mjx")

_R, _L, _U, _D = (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)
# Goal sets of each variant's tasks (spec §7).
_GOAL_SETS = {
    "pm2": ((_L,), (_R,)),
    "pm4": ((_R, _L, _U, _D),),
    "pmdup": ((_R,), (_L,), (_R,), (_U,)),
}

MASS = 1.0  # kg, the sphere
DAMPING = 1.0  # N·s/m, each slide joint
RADIUS = 0.05  # m, the sphere


def point_mass_xml(
    timestep: float = 0.01,
    goals=(_R, _L, _U, _D),
    goal_radius: float = 0.2,
) -> str:
    """MJCF of the point mass: ground plane, a sphere (radius 0.05, mass 1, no contacts) on
    slide joints x and y (damping 1, no armature), two motors (gear 1, ctrlrange [-1, 1]),
    Euler integration with ``timestep`` (s), and one drawing-only site of radius
    ``goal_radius`` per goal in ``goals`` [K, 2]."""
    sites = "\n".join(
        f'    <site name="goal{i}" type="cylinder" size="{float(goal_radius)!r} 0.001" '
        f'pos="{float(x)!r} {float(y)!r} 0.001" rgba="0.2 0.8 0.2 0.4"/>'
        for i, (x, y) in enumerate(goals)
    )
    return f"""<mujoco model="goal_point_mass">
  <option timestep="{float(timestep)!r}" integrator="Euler"/>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="ground" type="plane" size="2 2 0.1" rgba="0.9 0.9 0.9 1"/>
{sites}
    <body name="mass" pos="0 0 {RADIUS!r}">
      <joint name="x" type="slide" axis="1 0 0" damping="{DAMPING!r}" armature="0"/>
      <joint name="y" type="slide" axis="0 1 0" damping="{DAMPING!r}" armature="0"/>
      <geom name="mass" type="sphere" size="{RADIUS!r}" mass="{MASS!r}"
            contype="0" conaffinity="0" rgba="0.8 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
    <motor name="fy" joint="y" gear="1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


def _positive(value, name: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"`{name}` must be a finite number > 0; got {value!r}.")
    return float(value)


class GoalPointMass(Env):
    """The chapter-8 point mass with a task id drawn at reset (see the module docstring).

    Args:
      variant: one of :data:`VARIANTS`.
      horizon: episode length in steps (int ≥ 1); the learner applies it.
      backend: ``"jax"`` (closed-form Euler step) or ``"mjx"`` (MuJoCo MJX).
      goal_radius: radius (m) of the graded reward region around each goal (> 0).
      start_noise: standard deviation (m) of the start position about the origin (≥ 0).
      timestep: integration and control step h (s, > 0).
    """

    def __init__(
        self,
        variant: str = "pm2",
        horizon: int = 500,
        backend: str = "jax",
        goal_radius: float = 0.2,
        start_noise: float = 0.01,
        timestep: float = 0.01,
    ):
        if variant not in VARIANTS:
            raise ValueError(f"`variant` must be one of {VARIANTS}; got {variant!r}.")
        if isinstance(horizon, bool) or not isinstance(horizon, numbers.Integral) or horizon < 1:
            raise ValueError(f"`horizon` must be an int >= 1; got {horizon!r}.")
        if backend not in BACKENDS:
            raise ValueError(f"`backend` must be one of {BACKENDS}; got {backend!r}.")
        self.goal_radius = _positive(goal_radius, "goal_radius")
        self.timestep = _positive(timestep, "timestep")
        if (
            isinstance(start_noise, bool)
            or not isinstance(start_noise, numbers.Real)
            or not math.isfinite(start_noise)
            or start_noise < 0
        ):
            raise ValueError(f"`start_noise` must be a finite number >= 0; got {start_noise!r}.")
        self.start_noise = float(start_noise)
        self.variant, self.horizon, self._backend = variant, int(horizon), backend

        sets = _GOAL_SETS[variant]
        self.num_tasks = len(sets)
        G = max(len(s) for s in sets)
        goals = np.zeros((self.num_tasks, G, 2))
        mask = np.zeros((self.num_tasks, G), bool)
        for t, s in enumerate(sets):
            goals[t, : len(s)] = s
            mask[t, : len(s)] = True
        self.goals, self.goal_mask = jnp.asarray(goals), jnp.asarray(mask)  # [T, G, 2], [T, G]
        self.goal_points = jnp.asarray(list(dict.fromkeys(g for s in sets for g in s)))  # [K, 2]

        self.mj_model = mujoco.MjModel.from_xml_string(
            point_mass_xml(self.timestep, np.asarray(self.goal_points), self.goal_radius)
        )
        if backend == "mjx":
            with jax.numpy_rank_promotion("allow"):
                self.sys = mjx.put_model(self.mj_model)
                self._data0 = mjx.make_data(self.sys)

    # brax Env properties -------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return 4

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def dt(self) -> float:
        """Control period (s): one integration step."""
        return self.timestep

    # goals and reward ----------------------------------------------------------------------

    def _task_distances(self, p, task):
        """Distances ``p`` [..., 2] -> [..., G] to the goals of ``task`` (padding: inf)."""
        g = self.goals[task].astype(p.dtype)  # [G, 2]
        g = g.reshape((1,) * (p.ndim - 1) + g.shape)
        d = jnp.linalg.norm(p[..., None, :] - g, axis=-1)
        mask = self.goal_mask[task].reshape((1,) * (p.ndim - 1) + self.goal_mask.shape[1:])
        return jnp.where(mask, d, jnp.inf)

    def task_distance(self, p: jax.Array, task) -> jax.Array:
        """Distance from positions ``p`` [..., 2] to the nearest goal of ``task`` (scalar,
        may be traced) -> [...]."""
        return jnp.min(self._task_distances(jnp.asarray(p), task), axis=-1)

    def reward_at(self, p: jax.Array, task) -> jax.Array:
        """Reward of positions ``p`` [..., 2] in ``task``: the maximum over the task's goals
        of ``max(0, 1 − d / goal_radius)`` -> [...]."""
        d = self.task_distance(p, task)
        return jnp.maximum(1.0 - d / self.goal_radius, 0.0).astype(d.dtype)

    def nearest_goal(self, p: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Nearest of the variant's distinct goals to ``p`` [..., 2]: ``(index [...] int32
        into goal_points, distance [...])``."""
        p = jnp.asarray(p)
        g = self.goal_points.astype(p.dtype).reshape((1,) * (p.ndim - 1) + (-1, 2))
        d = jnp.linalg.norm(p[..., None, :] - g, axis=-1)  # [..., K]
        return jnp.argmin(d, axis=-1).astype(jnp.int32), jnp.min(d, axis=-1)

    # dynamics ------------------------------------------------------------------------------

    def _pv(self, pipeline_state) -> jax.Array:
        """``[p, v]`` [4] of a pipeline state of either backend."""
        if self._backend == "mjx":
            return jnp.concatenate([pipeline_state.qpos, pipeline_state.qvel])
        return pipeline_state

    def _wrap(self, pipeline_state, task, t, reward):
        x = self._pv(pipeline_state)
        return State(
            pipeline_state=pipeline_state,
            obs=x,
            reward=reward.astype(x.dtype),
            done=jnp.zeros((), x.dtype),
            metrics={"distance": self.task_distance(x[:2], task)},
            info={"task": task, "t": t},
        )

    def reset(self, rng: jax.Array) -> State:
        """A task drawn uniformly, then :meth:`reset_task`."""
        rng_task, rng = jax.random.split(rng)
        task = jax.random.randint(rng_task, (), 0, self.num_tasks, dtype=jnp.int32)
        return self.reset_task(rng, task)

    def reset_task(self, rng: jax.Array, task) -> State:
        """Start of an episode of ``task`` (int32 scalar, may be traced): position
        ``N(0, start_noise²)`` per coordinate, zero velocity, ``t = 0``, reward 0."""
        if not isinstance(task, jax.core.Tracer):
            if not 0 <= int(task) < self.num_tasks:
                raise ValueError(f"`task` must be in [0, {self.num_tasks}); got {task!r}.")
        task = jnp.asarray(task, jnp.int32)
        p = self.start_noise * jax.random.normal(rng, (2,))
        if self._backend == "mjx":
            d = self._data0
            ps = d.replace(qpos=p.astype(d.qpos.dtype), qvel=jnp.zeros_like(d.qvel))
            with jax.numpy_rank_promotion("allow"):
                ps = mjx.forward(self.sys, ps)
        else:
            ps = jnp.concatenate([p, jnp.zeros_like(p)])
        return self._wrap(ps, task, jnp.zeros((), jnp.int32), jnp.zeros((), p.dtype))

    def step(self, state: State, action: jax.Array) -> State:
        """One step of ``action`` [2] (clipped to [-1, 1]). The reward is that of the NEW
        position (after the step); ``info["t"]`` is incremented."""
        x = self._pv(state.pipeline_state)
        u = jnp.clip(action, -1.0, 1.0).astype(x.dtype)
        if self._backend == "mjx":
            d = state.pipeline_state.replace(ctrl=u)
            with jax.numpy_rank_promotion("allow"):
                ps = mjx.step(self.sys, d)
        else:
            h = self.timestep
            p, v = x[:2], x[2:]
            v = v + h * (u - DAMPING * v) / (MASS + h * DAMPING)
            ps = jnp.concatenate([p + h * v, v])
        nxt = self._pv(ps)
        task = state.info["task"]
        new = self._wrap(ps, task, state.info["t"] + 1, self.reward_at(nxt[:2], task))
        # keep the keys wrappers (brax's EpisodeWrapper, AutoResetWrapper) add to the state
        return new.replace(
            info={**state.info, **new.info}, metrics={**state.metrics, **new.metrics}
        )


def _factory(variant: str):
    def make(**kwargs) -> GoalPointMass:
        return GoalPointMass(variant=variant, **kwargs)

    make.__doc__ = f"The {variant!r} variant of :class:`GoalPointMass` (kwargs forwarded)."
    return make


for _variant in VARIANTS:
    register(_variant, _factory(_variant))
