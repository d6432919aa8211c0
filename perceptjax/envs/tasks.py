"""Task settings of the control experiments: which registered environment, which of its
fixed conditions, and its construction options, as one validated config object."""

import warnings
from typing import Annotated, NamedTuple

from perceptjax.core.checks import NonNegInt, Range
from perceptjax.envs.base import ControlEnv, make, registered
from perceptjax.envs.door import OBSERVATIONS
from perceptjax.envs.pusher import GOAL_RAMPS

__all__ = ["TaskConfig"]

CONTROL_TASKS = ("gripper_pusher", "reacher", "door_opening", "point_mass")


class TaskConfig(NamedTuple):
    """A control task.

    Attributes:
      name: registered control environment (``gripper_pusher``, ``reacher``,
        ``door_opening``, ``point_mass``).
      conditions: indices of the fixed initial conditions to train on (None: all).
      horizon: episode length T (None: the task's default; pusher 100, reacher 50).
      goal_ramp: gripper pusher only: block–goal weight ``none`` (constant 4) or
        ``quadratic`` (4 (t/T)², the public GPS configuration).
      observation: door only: the MDGPS network's input, ``state`` (the TVLG state) or
        ``joints`` (joint angles and velocities).
    """

    name: str = "gripper_pusher"
    conditions: tuple[NonNegInt, ...] | None = None
    horizon: Annotated[int, Range(ge=2)] | None = None
    goal_ramp: str = "none"
    observation: str = "state"

    def validate(self) -> "TaskConfig":
        if self.name not in CONTROL_TASKS or self.name not in registered():
            raise ValueError(f"`name` must be one of {CONTROL_TASKS}; got {self.name!r}.")
        if self.goal_ramp not in GOAL_RAMPS:
            raise ValueError(f"`goal_ramp` must be one of {GOAL_RAMPS}; got {self.goal_ramp!r}.")
        if self.goal_ramp != "none" and self.name != "gripper_pusher":
            warnings.warn(
                f"`goal_ramp` ({self.goal_ramp!r}) applies to the gripper pusher only; "
                f"ignored for task {self.name!r}",
                stacklevel=2,
            )
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"`observation` must be one of {OBSERVATIONS}; got {self.observation!r}."
            )
        if self.observation != "state" and self.name != "door_opening":
            raise ValueError(
                f"`observation` ({self.observation!r}) applies to door_opening only; "
                f"task {self.name!r} takes `state`."
            )
        if self.horizon is not None and self.horizon < 2:
            raise ValueError(f"`horizon` must be null or >= 2; got {self.horizon}.")
        return self

    def make(self) -> ControlEnv:
        """The environment these settings describe."""
        kw = {} if self.horizon is None else {"horizon": int(self.horizon)}
        if self.goal_ramp != "none" and self.name == "gripper_pusher":
            kw["goal_ramp"] = self.goal_ramp
        if self.observation != "state":
            kw["observation"] = self.observation
        return make(self.name, **kw)

    def condition_indices(self, env: ControlEnv) -> tuple[int, ...]:
        """The chosen conditions, checked against ``env.num_conditions``."""
        if self.conditions is None:
            return tuple(range(env.num_conditions))
        for c in self.conditions:
            if not 0 <= int(c) < env.num_conditions:
                raise ValueError(
                    f"`conditions` holds {c}; {self.name} has {env.num_conditions} conditions "
                    f"(0 … {env.num_conditions - 1})."
                )
        if not self.conditions:
            raise ValueError("`conditions` must be null (all) or a non-empty list.")
        return tuple(int(c) for c in self.conditions)
