"""Articulated-object scenes for active articulation estimation (dissertation ch. 4, spec §5).

Four MuJoCo scenes: a cabinet door (hinge), two erasers (one free), a locked drawer (no
joint) and a stapler (hinge on a moving base), plus an unlocked drawer (slide) as a
prismatic control. Each :class:`ArticulatedObject` provides

- ``demonstration(rng)``: the scripted demonstration, tracked at 10 Hz;
- ``observe(rng)``: one tracked relative pose (moving marker in the reference marker's
  frame) with random noise (5 mm, 3°) and, for the stapler, the systematic view-angle bias
  of a fixed virtual camera;
- ``execute(direction, rng)``: a short (10 cm) compliant translation along a unit
  direction in the reference frame, returning the binary outcome and the poses tracked
  during the action. ``mode="physics"``: a point-mass hand with three slide joints and
  position actuators (k_p 300 N/m, k_v 30 N·s/m, ±30 N) grasps the marker through a
  ``connect`` equality and follows a minimum-jerk target for 1 s, holds 0.5 s; the outcome
  is 1 iff the marker moved ≥ 0.75 × 10 cm along the direction. ``mode="threshold"``: the
  dissertation's simulated rule (success iff the angle to the true tangent line is < 30°),
  the joint then moved kinematically by ``0.10 cos φ̄`` — or, with ``still=True`` (the
  authors' simulated runs), left where it is, the outcome alone reported.

Physics is MuJoCo's (timestep 2 ms, implicitfast), stepped with the classic CPU engine:
one action is 750 steps of a 4–10-DOF model with at most a few contacts, which the
C engine runs in milliseconds, while the filter and action selection (the batched part)
are pure JAX. Demonstrations are scripted kinematically (joint positions set along the
scripted path, then forward kinematics).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from perceptjax.systems import articulation as ar

DT = 0.002
TRACK_HZ = 10.0
ACTION_LENGTH = 0.10
SUCCESS_FRACTION = 0.75  # cos² 30°
THRESHOLD_DEG = 30.0
DOOR_POSES = 20  # door demonstration: poses of the opening (10 Hz)
DOOR_OPENING_DEG = 22.0  # ... and its angle
SCENARIOS = ("door", "eraser", "locked_drawer", "stapler", "drawer")

_HAND = """
    <body name="hand" pos="{hx} {hy} {hz}" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="1"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="1"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="1"/>
      <geom type="sphere" size="0.01" mass="0.3" contype="0" conaffinity="0"/>
    </body>"""

_ACTUATORS = """
  <actuator>
    <position joint="hand_x" kp="300" kv="30" forcelimited="true" forcerange="-30 30"/>
    <position joint="hand_y" kp="300" kv="30" forcelimited="true" forcerange="-30 30"/>
    <position joint="hand_z" kp="300" kv="30" forcelimited="true" forcerange="-30 30"/>
  </actuator>"""


def _xml(body: str, hand_pos, grasp_body: str, extra_eq: str = "") -> str:
    hand = _HAND.format(hx=hand_pos[0], hy=hand_pos[1], hz=hand_pos[2])
    return f"""
<mujoco model="articulated">
  <option timestep="{DT}" integrator="implicitfast"/>
  <worldbody>
    <geom name="table" type="plane" size="2 2 0.1" pos="0 0 0"/>
{body}
{hand}
  </worldbody>
  <equality>
    <connect name="grasp" body1="hand" body2="{grasp_body}" anchor="0 0 0" active="false"/>
    {extra_eq}
  </equality>
{_ACTUATORS}
</mujoco>"""


# Cabinet front at y = 0.3 (facing +y, toward the robot); hinge on the door's left edge.
# Door marker: on the handle 0.40 m from the hinge, z = outward normal (+y), x horizontal.
_DOOR = """
    <body name="cabinet" pos="0 0 0.5">
      <geom type="box" size="0.25 0.15 0.32" pos="0 0.15 0" rgba=".6 .5 .4 1"/>
      <site name="ref" pos="0.3 0.30 0.2" zaxis="0 1 0"/>
      <body name="door" pos="-0.225 0.31 0">
        <joint name="joint" type="hinge" axis="0 0 1" range="0 100" damping="0.5"
               frictionloss="0.2"/>
        <geom type="box" size="0.225 0.01 0.3" pos="0.225 0 0" mass="2"/>
        <site name="marker" pos="0.40 0.011 0" zaxis="0 1 0"/>
      </body>
    </body>"""

_DRAWER = """
    <body name="cabinet" pos="0 0 0.5">
      <geom type="box" size="0.25 0.2 0.2" pos="0 0 0" rgba=".6 .5 .4 1"/>
      <site name="ref" pos="0.22 0.201 0.15" zaxis="0 1 0"/>
      <body name="drawer" pos="0 0.2 0">
        {joint}
        <geom type="box" size="0.2 0.01 0.075" pos="0 0.01 0" mass="1"/>
        <site name="marker" pos="0 0.021 0" zaxis="0 1 0"/>
      </body>
    </body>"""

_SLIDE = (
    '<joint name="joint" type="slide" axis="0 1 0" range="0 0.35" damping="2" frictionloss="1"/>'
)

# Erasers on the table (z up); the moving one 0.2 m beside the fixed reference eraser.
_ERASER = """
    <body name="reference" pos="0 0 0.015">
      <geom type="box" size="0.075 0.025 0.015" rgba=".2 .2 .8 1"/>
      <site name="ref" pos="0 0 0.0151"/>
    </body>
    <body name="eraser" pos="0 0.2 0.0151">
      <freejoint name="joint"/>
      <geom type="box" size="0.075 0.025 0.015" mass="0.06" friction="0.6" rgba=".8 .2 .2 1"/>
      <site name="marker" pos="0 0 0.0151"/>
    </body>"""

# Stapler: base on a free joint, arm hinged at the rear (axis across the width, y).
_STAPLER = """
    <body name="base" pos="0 0 0.01">
      <freejoint name="base_free"/>
      <geom type="box" size="0.075 0.02 0.01" mass="0.2"/>
      <site name="ref" pos="0.02 0 0.0101"/>
      <body name="arm" pos="-0.075 0 0.025">
        <joint name="joint" type="hinge" axis="0 -1 0" range="0 60" stiffness="0.05"
               damping="0.01"/>
        <geom type="box" size="0.075 0.018 0.008" pos="0.075 0 0" mass="0.1"/>
        <site name="marker" pos="0.14 0 0.0081"/>
      </body>
    </body>"""


@dataclass(frozen=True)
class ScenarioInfo:
    """What a scenario is (not what the robot knows)."""

    name: str
    true_model: int  # articulation.RIGID / PRISMATIC / ROTATIONAL / FREE
    log_c_free: float  # spec §2.4 free-body constant used in this scenario
    systematic_noise: bool
    outward: tuple  # reference part's outward normal (reference frame), executed sign
    # prior weight of the free body: "share" (a quarter, like every type) or "particle"
    # (one particle's worth, 1/N, as the authors' code's single free-body particle)
    free_prior: str = "share"


# The door's constant (2.1) and free-body prior are calibrated to the starting belief of
# the dissertation's Fig. 4.8 (free body 0.05-0.2, prismatic and rotational >= 0.3 each
# after the default 20-pose, 22-degree demonstration).
INFO = {
    "door": ScenarioInfo("door", ar.ROTATIONAL, 2.1, False, (0.0, 0.0, 1.0), "particle"),
    "eraser": ScenarioInfo("eraser", ar.FREE, 2.0, False, (0.0, 0.0, 1.0)),
    "locked_drawer": ScenarioInfo("locked_drawer", ar.RIGID, 2.0, False, (0.0, 0.0, 1.0)),
    "stapler": ScenarioInfo("stapler", ar.ROTATIONAL, 0.2, True, (0.0, 0.0, 1.0)),
    "drawer": ScenarioInfo("drawer", ar.PRISMATIC, 2.0, False, (0.0, 0.0, 1.0)),
}


def _rotvec_to_mat(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def _min_jerk(s):
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class ArticulatedObject:
    """One scenario's MuJoCo scene with its tracker and manipulation primitive.

    Arguments:
      scenario: one of :data:`SCENARIOS`.
      mode: ``"physics"`` or ``"threshold"`` (how action outcomes are produced).
      systematic_noise: override the scenario's default (stapler: on).
      position_noise, rotation_noise_deg: tracker noise std (5 mm, 3°).
      depth_noise: extra position noise std (m) along each marker's line of sight from
        the virtual camera (ablation, default 0): marker trackers are least precise in
        depth, which makes jitter-fitted axes cluster instead of spreading uniformly.
      still: threshold mode only: the object stays where it is after a successful action
        (the outcome is reported, the poses tracked are static), as in the authors'
        simulated strategy comparison.
      door_poses, door_opening_deg: the door demonstration, a short opening from closed
        to ``door_opening_deg`` tracked at 10 Hz (``door_poses`` poses; the door stays
        open). Default 20 poses of a 22° opening, calibrated to the starting belief of
        the dissertation's Fig. 4.8 (prismatic and rotational both plausible).
    """

    def __init__(
        self,
        scenario: str,
        mode: str = "physics",
        systematic_noise: bool | None = None,
        position_noise: float = 0.005,
        rotation_noise_deg: float = 3.0,
        depth_noise: float = 0.0,
        still: bool = False,
        door_poses: int = DOOR_POSES,
        door_opening_deg: float = DOOR_OPENING_DEG,
    ):
        if scenario not in SCENARIOS:
            raise ValueError(f"`scenario` must be one of {SCENARIOS}; got {scenario!r}.")
        if mode not in ("physics", "threshold"):
            raise ValueError(f"`mode` must be 'physics' or 'threshold'; got {mode!r}.")
        self.info = INFO[scenario]
        self.name, self.mode = scenario, mode
        self.systematic = (
            self.info.systematic_noise if systematic_noise is None else systematic_noise
        )
        self.position_noise = position_noise
        self.rotation_noise = np.deg2rad(rotation_noise_deg)
        if depth_noise < 0:
            raise ValueError(f"`depth_noise` must be >= 0; got {depth_noise}.")
        self.depth_noise = depth_noise
        if int(door_poses) != door_poses or door_poses < 3:
            raise ValueError(f"`door_poses` must be an integer >= 3; got {door_poses}.")
        if not 0 < door_opening_deg <= 100:
            raise ValueError(f"`door_opening_deg` must lie in (0, 100]; got {door_opening_deg}.")
        self.still = bool(still)
        self.door_poses, self.door_opening = int(door_poses), float(door_opening_deg)
        body, grasp = {
            "door": (_DOOR, "door"),
            "eraser": (_ERASER, "eraser"),
            "locked_drawer": (_DRAWER.format(joint=""), "drawer"),
            "stapler": (_STAPLER, "arm"),
            "drawer": (_DRAWER.format(joint=_SLIDE), "drawer"),
        }[scenario]
        # first compile to find the marker's home position, then place the hand there
        probe = mujoco.MjModel.from_xml_string(_xml(body, (0, 0, 1), grasp))
        pd = mujoco.MjData(probe)
        mujoco.mj_kinematics(probe, pd)
        home = pd.site("marker").xpos.copy()
        self.model = mujoco.MjModel.from_xml_string(_xml(body, home, grasp))
        self.data = mujoco.MjData(self.model)
        self.hand_home = home
        self._hand_qadr = [self.model.joint(f"hand_{a}").qposadr[0] for a in "xyz"]
        self._hand_dadr = [self.model.joint(f"hand_{a}").dofadr[0] for a in "xyz"]
        self._grasp_eq = self.model.equality("grasp").id
        self._has_joint = scenario != "locked_drawer"
        if self._has_joint:
            j = self.model.joint("joint")
            self._jq, self._jd = j.qposadr[0], j.dofadr[0]
            self._jtype = int(j.type[0])
            self._range = np.array(self.model.jnt_range[j.id]) if j.limited[0] else None
        self._base = None
        if scenario == "stapler":
            b = self.model.joint("base_free")
            self._base = (b.qposadr[0], b.dofadr[0])
        mujoco.mj_forward(self.model, self.data)
        self._cam = None

    # ------------------------------------------------------------------ poses
    def _world_pose(self, site: str):
        s = self.data.site(site)
        return s.xpos.copy(), s.xmat.reshape(3, 3).copy()

    def true_pose(self):
        """Noise-free relative pose (p [3], R [3, 3]) of the marker in the reference frame."""
        pr, rr = self._world_pose("ref")
        pm, rm = self._world_pose("marker")
        return rr.T @ (pm - pr), rr.T @ rm

    def _camera(self):
        if self._cam is None:  # fixed virtual camera 1.2 m in front of the scene, 0.5 m up
            pr, rr = self._world_pose("ref")
            self._cam = pr + np.array([0.0, 1.2, 0.5])
        return self._cam

    def _biased(self, p, r):
        """Systematic view-angle bias (spec §5) of a marker pose in world coordinates."""
        ell = p - self._camera()
        ell /= np.linalg.norm(ell)
        n = r[:, 2]
        alpha = np.arccos(np.clip(-n @ ell, -1.0, 1.0))
        k = np.cross(n, ell)
        k = k / max(np.linalg.norm(k), 1e-12)
        p = p + 0.02 * np.sin(alpha) ** 2 * ell
        r = _rotvec_to_mat(np.deg2rad(10.0) * np.sin(alpha) * k) @ r
        return p, r

    def observe(self, rng: np.random.Generator):
        """One tracked relative pose (p [3], R [3, 3]) with tracker noise."""
        pr, rr = self._world_pose("ref")
        pm, rm = self._world_pose("marker")
        if self.systematic:
            pr, rr = self._biased(pr, rr)
            pm, rm = self._biased(pm, rm)
        if self.depth_noise > 0:  # independent depth errors of the two markers
            los_ref, los_marker = (x - self._camera() for x in (pr, pm))
            pr = pr + rng.normal() * self.depth_noise * los_ref / np.linalg.norm(los_ref)
            pm = pm + rng.normal() * self.depth_noise * los_marker / np.linalg.norm(los_marker)
        p, r = rr.T @ (pm - pr), rr.T @ rm
        p = p + rng.normal(size=3) * self.position_noise
        r = _rotvec_to_mat(rng.normal(size=3) * self.rotation_noise) @ r
        return p, r

    # ------------------------------------------------------------------ scripted motion
    def _set_joint(self, q):
        self.data.qpos[self._jq] = q
        mujoco.mj_kinematics(self.model, self.data)

    def demonstration(self, rng: np.random.Generator) -> ar.Track:
        """The scenario's scripted demonstration tracked at 10 Hz (spec §5) as a Track of
        numpy arrays: door 0→``door_opening_deg`` (default 22°) in ``door_poses``
        (default 20) poses, a half-cosine profile, the door left open; eraser 0.25 m
        along its long axis (50); locked drawer 3 s static (30); stapler base on a
        smooth random path while the arm opens to 40° twice (100); drawer 0→0.1 m→0
        (40)."""
        d = self.data
        poses = []
        if self.name == "door":
            n, q1 = self.door_poses, np.deg2rad(self.door_opening)
            for k in range(n):
                self._set_joint(0.5 * q1 * (1 - np.cos(np.pi * k / (n - 1))))
                poses.append(self.observe(rng))
        elif self.name == "drawer":
            for k in range(40):
                t = k / TRACK_HZ
                self._set_joint(0.05 * (1 - np.cos(2 * np.pi * t / 4.0)))
                poses.append(self.observe(rng))
            self._set_joint(0.0)
        elif self.name == "eraser":
            start = d.qpos[self._jq : self._jq + 3].copy()
            for k in range(50):
                d.qpos[self._jq : self._jq + 3] = start + np.array([0.05 * k / TRACK_HZ, 0, 0])
                mujoco.mj_kinematics(self.model, d)
                poses.append(self.observe(rng))
        elif self.name == "locked_drawer":
            mujoco.mj_kinematics(self.model, d)
            poses = [self.observe(rng) for _ in range(30)]
        else:  # stapler
            qa = self._base[0]
            p0 = d.qpos[qa : qa + 3].copy()
            freqs = rng.uniform(0.05, 0.2, size=6)
            phases = rng.uniform(0, 2 * np.pi, size=6)
            amp = np.array([0.2, 0.2, 0.0, np.deg2rad(20), np.deg2rad(20), np.deg2rad(45)])
            for k in range(100):
                t = k / TRACK_HZ
                s = amp * np.sin(2 * np.pi * freqs * t + phases)
                s = s - amp * np.sin(phases)  # start at the rest pose
                d.qpos[qa : qa + 3] = p0 + s[:3]
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, _rotvec_to_mat(s[3:]).reshape(-1))
                d.qpos[qa + 3 : qa + 7] = quat
                d.qpos[self._jq] = np.deg2rad(20.0) * (1 - np.cos(2 * np.pi * t / 5.0))
                mujoco.mj_kinematics(self.model, d)
                poses.append(self.observe(rng))
            # the demonstrator puts the stapler back down, closed
            d.qpos[qa : qa + 3] = p0
            d.qpos[qa + 3 : qa + 7] = (1.0, 0.0, 0.0, 0.0)
            d.qpos[self._jq] = 0.0
            mujoco.mj_kinematics(self.model, d)
        mujoco.mj_forward(self.model, d)
        ps, rs = zip(*poses, strict=True)
        return ar.Track(np.array(ps), np.array(rs))

    # ------------------------------------------------------------------ actions
    def _reference_rotation(self):
        return self._world_pose("ref")[1]

    def executed_direction(self, direction: np.ndarray) -> np.ndarray:
        """Executed sign of a candidate line (spec §5): positive along the reference
        part's outward normal ("up"/"toward the robot"); own sign when orthogonal."""
        u = np.asarray(direction, float)
        u = u / np.linalg.norm(u)
        out = np.array(self.info.outward)
        if self.name in ("door", "drawer", "locked_drawer"):
            out = np.array([0.0, 0.0, 1.0])  # the reference marker's z = cabinet normal
        return -u if u @ out < 0 else u

    def _true_tangent(self):
        """Unit tangent of the marker's true path (reference frame) and the joint's
        d(position)/dq, from a finite difference of MuJoCo's kinematics."""
        q = self.data.qpos[self._jq]
        p0, _ = self.true_pose()
        self._set_joint(q + 1e-6)
        p1, _ = self.true_pose()
        self._set_joint(q)
        dp = (p1 - p0) / 1e-6
        return dp / np.linalg.norm(dp), np.linalg.norm(dp)

    def execute(self, direction: np.ndarray, rng: np.random.Generator):
        """Attempt a 10 cm compliant translation along ``direction`` (reference frame;
        the executed sign is chosen here). Returns ``(outcome, track)``: outcome 1 =
        moved as commanded, track = the poses tracked at 10 Hz during the action."""
        u = self.executed_direction(direction)
        if self.mode == "threshold":
            return self._execute_threshold(u, rng)
        return self._execute_physics(u, rng)

    def _execute_threshold(self, u, rng):
        poses = []
        if self.name == "locked_drawer":
            return 0, self._static_track(rng, 10)
        if self.name == "eraser":
            qa = self._jq
            start = self.data.qpos[qa : qa + 3].copy()
            u_world = self._reference_rotation() @ u
            for k in range(1, 11):
                self.data.qpos[qa : qa + 3] = start + ACTION_LENGTH * _min_jerk(k / 10) * u_world
                mujoco.mj_kinematics(self.model, self.data)
                poses.append(self.observe(rng))
            return 1, self._stack(poses)
        t, dpdq = self._true_tangent()
        cos = abs(float(t @ u))
        if np.degrees(np.arccos(min(cos, 1.0))) >= THRESHOLD_DEG:
            return 0, self._static_track(rng, 10)
        if self.still:  # the authors' runs: the outcome only, the object left in place
            q0 = self.data.qpos[self._jq]
            at_limit = self._range is not None and not (
                self._range[0] < q0 + np.sign(t @ u) * 1e-6 < self._range[1]
            )
            return int(not at_limit), self._static_track(rng, 10)
        sign = np.sign(t @ u)
        q0 = self.data.qpos[self._jq]
        dq = sign * ACTION_LENGTH * cos / dpdq
        if self._range is not None:
            q1 = np.clip(q0 + dq, *self._range)
        else:
            q1 = q0 + dq
        if abs(q1 - q0) < 1e-9:  # at the joint limit in the executed direction
            return 0, self._static_track(rng, 10)
        for k in range(1, 11):
            self._set_joint(q0 + (q1 - q0) * _min_jerk(k / 10))
            poses.append(self.observe(rng))
        mujoco.mj_forward(self.model, self.data)
        return 1, self._stack(poses)

    def _static_track(self, rng, n):
        mujoco.mj_forward(self.model, self.data)
        return self._stack([self.observe(rng) for _ in range(n)])

    @staticmethod
    def _stack(poses):
        ps, rs = zip(*poses, strict=True)
        return ar.Track(np.array(ps), np.array(rs))

    def _execute_physics(self, u, rng):
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        marker0, _ = self._world_pose("marker")
        p_rel0, _ = self.true_pose()
        # place the hand at the marker and grasp
        offset = marker0 - self.hand_home
        for i, (qa, da) in enumerate(zip(self._hand_qadr, self._hand_dadr, strict=True)):
            d.qpos[qa] = offset[i]
            d.qvel[da] = 0.0
            d.ctrl[i] = offset[i]
        d.eq_active[self._grasp_eq] = 1
        held = None
        if self._base is not None:  # the reference part is held during actions
            qa, da = self._base
            held = d.qpos[qa : qa + 7].copy()
        mujoco.mj_forward(m, d)
        u_world = self._reference_rotation() @ u
        n_move, n_hold = int(1.0 / DT), int(0.5 / DT)
        every = int(1.0 / (TRACK_HZ * DT))
        poses = []
        for k in range(n_move + n_hold):
            s = min((k + 1) / n_move, 1.0)
            d.ctrl[:3] = offset + ACTION_LENGTH * _min_jerk(s) * u_world
            mujoco.mj_step(m, d)
            if held is not None:
                qa, da = self._base
                d.qpos[qa : qa + 7] = held
                d.qvel[da : da + 6] = 0.0
                mujoco.mj_forward(m, d)
            if (k + 1) % every == 0:
                poses.append(self.observe(rng))
        p_rel1, _ = self.true_pose()
        displacement = float((p_rel1 - p_rel0) @ u)
        d.eq_active[self._grasp_eq] = 0
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        outcome = int(displacement >= SUCCESS_FRACTION * ACTION_LENGTH)
        self.last_displacement = displacement
        return outcome, self._stack(poses)


def outcome_curve(
    scenario: str,
    angles_deg,
    perpendicular=(1.0, 0.0, 0.0),
    mode: str = "physics",
    seed: int = 0,
):
    """Outcomes of actions at controlled angles to the true tangent (γ calibration).

    For each angle a fresh scene (the joint at its initial configuration) executes one
    action ``u = cos φ t + sin φ p``, with ``t`` the marker path's true unit tangent and
    ``p`` the unit component of ``perpendicular`` (reference frame) orthogonal to it.
    Pass the result to :func:`perceptjax.systems.articulation.fit_gamma` to calibrate the
    manipulation model (4.6) against this controller.

    Arguments:
      scenario: a scenario with a joint (``door``, ``drawer``, ``stapler``).
      angles_deg: [K] angles in [0, 90] degrees.
      perpendicular: [3] the direction the action tilts towards.

    Returns:
      ``(outcomes [K] int, displacements [K] m along the executed direction)``.
    """
    if scenario not in ("door", "drawer", "stapler"):
        raise ValueError(f"`scenario` must have a joint (door, drawer, stapler); got {scenario!r}.")
    angles = np.asarray(angles_deg, float)
    if angles.ndim != 1 or np.any(angles < 0) or np.any(angles > 90):
        raise ValueError("`angles_deg` must be a 1-D array of angles in [0, 90] degrees.")
    rng = np.random.default_rng(seed)
    outcomes, displacements = [], []
    for deg in angles:
        obj = ArticulatedObject(scenario, mode=mode)
        t, _ = obj._true_tangent()
        p = np.asarray(perpendicular, float)
        p = p - (p @ t) * t
        if np.linalg.norm(p) < 1e-9:
            raise ValueError("`perpendicular` must not be parallel to the joint's tangent.")
        p /= np.linalg.norm(p)
        a = np.radians(deg)
        z, _ = obj.execute(np.cos(a) * t + np.sin(a) * p, rng)
        outcomes.append(z)
        if mode == "physics":
            displacements.append(obj.last_displacement)
        else:
            displacements.append(np.nan)
    return np.asarray(outcomes, int), np.asarray(displacements)
