"""A three-finger tactile hand grasping objects from the top (dissertation ch. 5, spec §5).

The scene (MJCF built by :func:`scene_xml`):

- **Hand.** A palm box 8 × 8 × 3 cm on a free ``wrist`` body, driven by a ``mocap`` body
  through a ``weld`` equality (6-DOF Cartesian control for approach, lift and shaking).
  Fingers F1 and F2 sit on one side, F3 opposes them. Each finger has a proximal and a
  distal hinge coupled by a ``joint`` equality (distal = ⅓ proximal) and a ``position``
  actuator whose ``forcerange`` caps the torque, so the finger closes until contact and
  then presses with a bounded force (the spec's force-grip alternative). A ``force`` and a
  ``torque`` sensor sit at the wrist–palm interface.
- **Tactile pads.** Each fingertip is a capsule (radius 7 mm, length 25 mm) that does not
  collide; 19 taxel spheres (radius 2 mm, protruding 1 mm) sit at the cells of the 7 × 3
  electrode grid of spec §2.1 (rows 4 mm apart along the finger, columns 4 mm apart
  across it) and collide with the object through soft contacts (``solref`` 0.01 1,
  ``solimp`` 0.9 0.95 0.002); each carries a ``touch`` site of radius 3 mm, so
  neighbouring taxels share a load. Electrode ``k`` of finger ``f`` is touch sensor
  ``f * 19 + k``.
- **Objects** (free bodies on a table): cylinder, box, ball (on a ring of 8 capsules), and
  the novel composite (box base, neck, round lid, centre of mass in the base).

Frames. The gripper frame has its origin at the palm centre and ``z`` along the approach
axis (pointing from the palm towards the object); the nominal top grasp is
``R₀ = R_z(ψ₀) R_x(π)`` (ψ₀ = 0 in the experiments). A grasp pose is ``(p, R)`` in the
world; an adjustment ``(Δp, Δα, Δβ, Δγ)`` acts in the gripper frame: ``p' = p + R Δp``,
``R' = R R_x(Δα) R_y(Δβ) R_z(Δγ)`` (spec §5).

The trial script (:class:`TrialTiming`, minimum-jerk segments): start 10 cm back along the
approach axis with the fingers open; approach; close; settle 0.7 s; lift 10 cm at 10 cm/s.
The tactile window is ``[t_lift − 0.65, t_lift + 0.65]`` s; the predictor decides at its
end (:meth:`GraspSimulator.grasp`). Shaking (:meth:`GraspSimulator.shake`): the rest of the
lift, then per axis (x, y, z, roll, pitch, yaw) +A, −A, 0 with A = 3 cm or 15°, 0.15 s a
segment, ``shake_repeats`` times, then 0.5 s still; the object counts as held iff the rise
in wrist vertical force over the empty hand is ≥ 0.5 m g, cross-checked against the
privileged test (object centre within 8 cm of the palm and lifted off the table).

Physics: the classic C engine (timestep 2 ms, ``implicitfast``, Newton, elliptic cones,
``condim`` 4), batched over trials with :func:`mujoco.rollout.rollout` on a thread pool —
the whole script is open loop in the mocap pose and the finger set points, so each phase
of a batch of trials is one rollout call. The same MJCF loads in MJX with
``round_as_mesh=True`` (MJX's JAX backend has no cylinder–sphere collisions), which
:mod:`benchmarks.regrasping` measures beside the C engine.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout
from scipy.spatial.transform import Rotation

__all__ = [
    "ELECTRODE_CELLS",
    "OBJECTS",
    "GraspBatch",
    "GraspSimulator",
    "HandConfig",
    "ObjectSpec",
    "ShakeResult",
    "TactileSensor",
    "electrode_frames",
    "nominal_grasp",
    "TrialTiming",
    "adjust_pose",
    "minimum_jerk",
    "sample_grasp_noise",
    "scene_xml",
]

NUM_FINGERS = 3
NUM_ELECTRODES = 19
DEG = np.pi / 180.0

# Electrode k (0-based, E{k+1}) → (row, column) of the 7 × 3 grid of spec §2.1 (row 0 at
# the tip, column 0 left). V1, V2 are the two cells without an electrode.
ELECTRODE_CELLS = np.array(
    [
        (1, 0),  # E1
        (2, 0),  # E2
        (3, 0),  # E3
        (4, 0),  # E4
        (5, 0),  # E5
        (6, 0),  # E6
        (0, 0),  # E7
        (0, 1),  # E8
        (0, 2),  # E9
        (1, 1),  # E10
        (1, 2),  # E11
        (2, 2),  # E12
        (3, 2),  # E13
        (4, 2),  # E14
        (5, 2),  # E15
        (6, 2),  # E16
        (2, 1),  # E17
        (5, 1),  # E18
        (6, 1),  # E19
    ]
)


class ObjectSpec(NamedTuple):
    """One graspable object.

    Attributes:
      name: ``cylinder``, ``box``, ``ball`` or ``novel``.
      mass: kg.
      height: m, from the table to the top (the nominal grasp sits above it).
      half_extent: m, the largest horizontal half-width (for the approach clearance).
      grasp_depth: m, how far below the top the palm's underside aims at (nominal grasp).
    """

    name: str
    mass: float
    height: float
    half_extent: float
    grasp_depth: float = -0.005


OBJECTS: dict[str, ObjectSpec] = {
    "cylinder": ObjectSpec("cylinder", 0.35, 0.16, 0.035),
    "box": ObjectSpec("box", 0.35, 0.16, 0.045),
    "ball": ObjectSpec("ball", 0.15, 0.09 + 0.01, 0.045),
    "novel": ObjectSpec("novel", 0.40, 0.14, 0.045),
}


class HandConfig(NamedTuple):
    """Physical and script settings of the scene (calibrated per object, spec §5).

    Attributes:
      friction: sliding friction of object and taxels (μ ∈ [0.5, 1]).
      torsional: torsional friction (``condim`` 4).
      grip_torque: N·m, the proximal actuators' torque cap (the grip force).
      mass_scale: multiplies the object's nominal mass.
      timestep: s.
      shake_repeats: repetitions of the 6-axis shaking pattern (3 in the spec).
      shake_translation: m, A of the translational shakes.
      shake_rotation: rad, A of the rotational shakes.
      shake_segment: s per +A / −A / 0 segment.
      round_as_mesh: round objects as convex meshes (for MJX's JAX backend).
      finger_spread: m, lateral offset of F1 and F2 from the hand's midplane.
    """

    friction: float = 0.7
    torsional: float = 0.002
    grip_torque: float = 0.35
    mass_scale: float = 1.0
    timestep: float = 0.002
    shake_repeats: int = 3
    shake_translation: float = 0.03
    shake_rotation: float = 15.0 * DEG
    shake_segment: float = 0.15
    round_as_mesh: bool = False
    finger_spread: float = 0.012


class TrialTiming(NamedTuple):
    """Durations (s) of the trial script's phases."""

    approach: float = 0.3
    close: float = 0.3
    settle: float = 0.7
    lift: float = 1.0
    lift_height: float = 0.10
    window: float = 0.65
    hold: float = 0.5
    pregrasp: float = 0.10


# -- MJCF ---------------------------------------------------------------------------------

_PROX_LEN, _DIST_LEN = 0.055, 0.005
_PAD_RADIUS, _PAD_HALF = 0.007, 0.0125
_PAD_CENTER = _DIST_LEN + _PAD_HALF
_OPEN, _CLOSED = -0.35, 1.9


def _taxel_positions() -> np.ndarray:
    """[19, 3] taxel centres in the distal link's frame (z along the finger, +y inwards)."""
    rows, cols = ELECTRODE_CELLS[:, 0], ELECTRODE_CELLS[:, 1]
    axial = _PAD_CENTER + (3 - rows) * 0.004
    phi = (cols - 1) * (0.004 / _PAD_RADIUS)  # 4 mm of arc across the pad
    r = _PAD_RADIUS + 0.001 - 0.002  # protrudes 1 mm through the pad
    return np.stack([r * np.sin(phi), r * np.cos(phi), axial], axis=-1)


def _finger_xml(f: int, spread: float) -> str:
    x, y, yaw = ((spread, 0.06, np.pi), (-spread, 0.06, np.pi), (0.0, -0.06, 0.0))[f]
    taxels = []
    for k, (tx, ty, tz) in enumerate(_taxel_positions()):
        taxels.append(
            f'<geom name="taxel{f}_{k}" class="taxel" pos="{tx:.5f} {ty:.5f} {tz:.5f}"/>'
            f'<site name="touch{f}_{k}" pos="{tx:.5f} {ty:.5f} {tz:.5f}" size="0.003"/>'
        )
    return f"""
        <body name="prox{f}" pos="{x} {y} 0.015" euler="0 0 {yaw}">
          <joint name="prox{f}" axis="-1 0 0" range="-0.6 2.2" damping="0.02" armature="0.001"/>
          <geom class="link" fromto="0 0 0 0 0 {_PROX_LEN}" size="0.008" mass="0.06"/>
          <body name="dist{f}" pos="0 0 {_PROX_LEN}">
            <joint name="dist{f}" axis="-1 0 0" range="-0.3 0.9" damping="0.01"
                   armature="0.0005"/>
            <geom name="pad{f}" class="pad" fromto="0 0 {_DIST_LEN} 0 0 {_DIST_LEN + 2 * _PAD_HALF}"
                  size="{_PAD_RADIUS}" mass="0.03"/>
            <geom class="link" fromto="0 0 0 0 0 {_DIST_LEN + 2 * _PAD_HALF}"
                  size="{_PAD_RADIUS - 0.0015}" mass="0.001"/>
            {"".join(taxels)}
          </body>
        </body>"""


def _object_xml(spec: ObjectSpec, cfg: HandConfig) -> tuple[str, str, str]:
    """(assets, body, static world geoms) of one object."""
    m = spec.mass * cfg.mass_scale
    assets, static = "", ""
    if spec.name == "cylinder":
        if cfg.round_as_mesh:
            assets = _cylinder_mesh("cyl", 0.035, 0.08)
            geoms = f'<geom class="object" type="mesh" mesh="cyl" mass="{m}"/>'
        else:
            geoms = f'<geom class="object" type="cylinder" size="0.035 0.08" mass="{m}"/>'
        z = 0.08
    elif spec.name == "box":
        geoms = f'<geom class="object" type="box" size="0.03 0.045 0.08" mass="{m}"/>'
        z = 0.08
    elif spec.name == "ball":
        geoms = f'<geom class="object" type="sphere" size="0.045" mass="{m}"/>'
        z = 0.045 + 0.01
        ring = []
        for i in range(8):
            a0, a1 = 2 * np.pi * i / 8, 2 * np.pi * (i + 1) / 8
            r = 0.032
            ring.append(
                f'<geom class="ring" fromto="{r * np.cos(a0):.4f} {r * np.sin(a0):.4f} 0.006 '
                f'{r * np.cos(a1):.4f} {r * np.sin(a1):.4f} 0.006" size="0.006"/>'
            )
        static = "".join(ring)
    elif spec.name == "novel":
        # box base 8 × 8 × 8 cm, neck r 2.5 cm h 3 cm, lid r 4.5 cm h 3 cm; the base
        # carries most of the mass so the centre of mass is in it
        if cfg.round_as_mesh:
            assets = _cylinder_mesh("neck", 0.025, 0.015) + _cylinder_mesh("lid", 0.045, 0.015)
            neck = '<geom class="object" type="mesh" mesh="neck" pos="0 0 0.015"'
            lid = '<geom class="object" type="mesh" mesh="lid" pos="0 0 0.045"'
        else:
            neck = '<geom class="object" type="cylinder" size="0.025 0.015" pos="0 0 0.015"'
            lid = '<geom class="object" type="cylinder" size="0.045 0.015" pos="0 0 0.045"'
        geoms = (
            f'<geom class="object" type="box" size="0.04 0.04 0.04" pos="0 0 -0.04" '
            f'mass="{0.8 * m}"/>{neck} mass="{0.05 * m}"/>{lid} mass="{0.15 * m}"/>'
        )
        z = 0.08
    else:
        raise ValueError(f"`object` must be one of {sorted(OBJECTS)}, got {spec.name!r}")
    body = f"""
    <body name="object" pos="0 0 {z}">
      <freejoint name="object"/>
      {geoms}
    </body>"""
    return assets, body, static


def _cylinder_mesh(name: str, radius: float, half: float, n: int = 16) -> str:
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], -1)
    verts = np.concatenate([np.c_[ring, np.full(n, -half)], np.c_[ring, np.full(n, half)]], axis=0)
    vs = " ".join(f"{v:.5f}" for v in verts.ravel())
    return f'<mesh name="{name}" vertex="{vs}" maxhullvert="64"/>'


def scene_xml(object_name: str, cfg: HandConfig | None = None) -> str:
    """The MJCF of the hand, the table and one object (see the module docstring)."""
    if object_name not in OBJECTS:
        raise ValueError(f"`object_name` must be one of {sorted(OBJECTS)}, got {object_name!r}")
    cfg = HandConfig() if cfg is None else cfg
    spec = OBJECTS[object_name]
    assets, body, static = _object_xml(spec, cfg)
    fingers = "".join(_finger_xml(f, cfg.finger_spread) for f in range(NUM_FINGERS))
    sensors = "".join(
        f'<touch name="touch{f}_{k}" site="touch{f}_{k}"/>'
        for f in range(NUM_FINGERS)
        for k in range(NUM_ELECTRODES)
    )
    couplings = "".join(
        f'<joint joint1="dist{f}" joint2="prox{f}" polycoef="0 0.3333 0 0 0" solref="0.005 1"/>'
        for f in range(NUM_FINGERS)
    )
    actuators = "".join(
        f'<position joint="prox{f}" kp="8" kv="0.1" forcerange="{-cfg.grip_torque} '
        f'{cfg.grip_torque}" ctrlrange="{_OPEN} {_CLOSED}"/>'
        for f in range(NUM_FINGERS)
    )
    mu = cfg.friction
    return f"""
<mujoco model="tactile_{object_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{cfg.timestep}" integrator="implicitfast" solver="Newton" cone="elliptic"
          iterations="30" ls_iterations="20" impratio="10"/>
  <asset>{assets}</asset>
  <default>
    <geom contype="0" conaffinity="0" condim="3"/>
    <default class="link"><geom type="capsule" contype="2" conaffinity="4" condim="4"
      friction="{mu} {cfg.torsional} 0.0001"/></default>
    <default class="pad"><geom type="capsule" contype="0" conaffinity="0" rgba="0.8 0.6 0.3 0.5"/>
    </default>
    <default class="taxel"><geom type="sphere" size="0.002" contype="2" conaffinity="4"
      condim="4" mass="0.0001" friction="{mu} {cfg.torsional} 0.0001" solref="0.01 1"
      solimp="0.9 0.95 0.002" rgba="0.2 0.2 0.9 1"/></default>
    <default class="object"><geom contype="1" conaffinity="3" condim="4"
      friction="{mu} {cfg.torsional} 0.0001" rgba="0.8 0.3 0.3 1"/></default>
    <default class="ring"><geom type="capsule" contype="1" conaffinity="1" condim="3"
      friction="1 0.005 0.0001" rgba="0.4 0.4 0.4 1"/></default>
    <site type="sphere" rgba="0 1 0 0"/>
  </default>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="table" type="plane" size="0.5 0.5 0.01" contype="1" conaffinity="1"
          friction="1 0.005 0.0001" rgba="0.7 0.7 0.7 1"/>
    {static}
    {body}
    <body name="target" mocap="true" pos="0 0 0.4" euler="3.14159265 0 0"/>
    <body name="wrist" pos="0 0 0.4" euler="3.14159265 0 0">
      <freejoint name="wrist"/>
      <geom type="cylinder" size="0.02 0.01" pos="0 0 -0.025" mass="0.2"/>
      <body name="palm">
        <site name="ft" pos="0 0 -0.015"/>
        <geom name="palm" type="box" size="0.04 0.04 0.015" mass="0.5" contype="2"
              conaffinity="4" condim="4" friction="{mu} {cfg.torsional} 0.0001"/>
        {fingers}
      </body>
    </body>
  </worldbody>
  <equality>
    <weld body1="target" body2="wrist" solref="0.01 1"/>
    {couplings}
  </equality>
  <actuator>{actuators}</actuator>
  <sensor>
    {sensors}
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
    <framequat name="ft_quat" objtype="site" objname="ft"/>
    <framepos name="object_pos" objtype="body" objname="object"/>
    <framepos name="pad0" objtype="geom" objname="pad0"/>
    <framepos name="pad1" objtype="geom" objname="pad1"/>
    <framepos name="pad2" objtype="geom" objname="pad2"/>
  </sensor>
</mujoco>"""


# -- poses and the trial script -------------------------------------------------------------


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile ``10 s³ − 15 s⁴ + 6 s⁵`` of a phase ``s ∈ [0, 1]``."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def _euler_xyz(angles: np.ndarray) -> np.ndarray:
    """[..., 3] intrinsic x-y-z Euler angles → [..., 3, 3] ``R_x(α) R_y(β) R_z(γ)``."""
    return (
        Rotation.from_euler("XYZ", np.reshape(angles, (-1, 3)))
        .as_matrix()
        .reshape(np.shape(angles)[:-1] + (3, 3))
    )


def nominal_grasp(object_name: str, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The nominal top grasp ``(p [3], R [3, 3])`` of an object at the origin: the palm's
    underside ``grasp_depth`` below the top (negative: above it), approach axis down."""
    spec = OBJECTS[object_name]
    p = np.array([0.0, 0.0, spec.height - spec.grasp_depth + 0.015])
    r = Rotation.from_euler("xz", [np.pi, yaw]).as_matrix()
    return p, r


def adjust_pose(p: np.ndarray, r: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Applies a gripper-frame adjustment ``delta = (Δx, Δy, Δz, Δα, Δβ, Δγ)`` [..., 6] to
    poses ``(p [..., 3], R [..., 3, 3])``: ``p' = p + R Δp``, ``R' = R R_x R_y R_z``."""
    delta = np.asarray(delta, dtype=float)
    if delta.shape[-1] != 6:
        raise ValueError(f"`delta` must have a trailing axis of 6, got shape {delta.shape}")
    p2 = p + np.einsum("...ij,...j->...i", r, delta[..., :3])
    r2 = np.einsum("...ij,...jk->...ik", r, _euler_xyz(delta[..., 3:]))
    return p2, r2


def sample_grasp_noise(
    rng: np.random.Generator,
    n: int,
    translation: float = 0.01,
    tilt: float = 10.0 * DEG,
    yaw: float = 60.0 * DEG,
) -> np.ndarray:
    """[n, 6] random-grasp noise (spec §3): σ 1 cm per translation, 10° roll and pitch,
    60° yaw, applied as a gripper-frame adjustment of the nominal grasp."""
    sig = np.array([translation] * 3 + [tilt, tilt, yaw])
    return rng.normal(size=(n, 6)) * sig


def _quat(r: np.ndarray) -> np.ndarray:
    """[..., 3, 3] → [..., 4] MuJoCo (w, x, y, z) quaternions."""
    q = Rotation.from_matrix(np.reshape(r, (-1, 3, 3))).as_quat()  # x y z w
    return np.concatenate([q[:, 3:], q[:, :3]], -1).reshape(np.shape(r)[:-2] + (4,))


class GraspBatch(NamedTuple):
    """The outcome of the grasp phase of a batch of ``B`` trials (up to the decision).

    Attributes:
      touch: [B, W, 3, 19] raw touch-sensor forces (N) over the window, every step.
      touched: [B] bool, some finger touches the object after closing (else resample).
      state: [B, nstate] the full physics state at the decision time.
      grasp_pos: [B, 3], grasp_rot: [B, 3, 3] the executed grasp poses.
      finger_angles: [B, 3] proximal angles at the decision time.
    """

    touch: np.ndarray
    touched: np.ndarray
    state: np.ndarray
    grasp_pos: np.ndarray
    grasp_rot: np.ndarray
    finger_angles: np.ndarray


class ShakeResult(NamedTuple):
    """Ground truth after shaking ``B`` trials.

    Attributes:
      held: [B] bool, the wrist's vertical force rose by ≥ 0.5 m g over the empty hand.
      privileged: [B] bool, the object's centre is within 8 cm of the palm and lifted.
      force_rise: [B] the rise in vertical wrist force over the empty hand (N).
    """

    held: np.ndarray
    privileged: np.ndarray
    force_rise: np.ndarray


_SPEC_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_SPEC_CONTROL = (
    mujoco.mjtState.mjSTATE_CTRL
    | mujoco.mjtState.mjSTATE_MOCAP_POS
    | mujoco.mjtState.mjSTATE_MOCAP_QUAT
)


class GraspSimulator:
    """Batched grasp trials of one object on the MuJoCo C engine (see module docstring).

    Arguments:
      object_name: one of :data:`OBJECTS`.
      cfg: physical settings (:class:`HandConfig`).
      timing: the trial script's durations (:class:`TrialTiming`).
      threads: rollout threads (one MjData each).
      chunk: trials per rollout call (bounds the memory of the recorded states).
    """

    def __init__(
        self,
        object_name: str,
        cfg: HandConfig | None = None,
        timing: TrialTiming | None = None,
        threads: int = 2,
        chunk: int = 64,
    ):
        if threads < 1:
            raise ValueError(f"`threads` must be ≥ 1, got {threads}")
        if object_name not in OBJECTS:
            raise ValueError(f"`object_name` must be one of {sorted(OBJECTS)}, got {object_name!r}")
        cfg = HandConfig() if cfg is None else cfg
        timing = TrialTiming() if timing is None else timing
        self.object_name, self.cfg, self.timing = object_name, cfg, timing
        self.spec = OBJECTS[object_name]
        self.model = mujoco.MjModel.from_xml_string(scene_xml(object_name, cfg))
        self.datas = [mujoco.MjData(self.model) for _ in range(threads)]
        self.chunk = chunk
        m = self.model
        self.dt = m.opt.timestep
        self._obj_q = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object")]
        self._wrist_q = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "wrist")]
        self._prox_q = np.array(
            [
                m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"prox{f}")]
                for f in range(NUM_FINGERS)
            ]
        )
        self._ft = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "ft_force")]
        self.object_mass = float(m.body_subtreemass[m.body("object").id])
        d = mujoco.MjData(m)
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        self._rest_z = float(d.qpos[self._obj_q + 2])
        self._nstate = mujoco.mj_stateSize(m, _SPEC_STATE)
        self._empty_force = self._empty_hand_force()

    # -- helpers ---------------------------------------------------------------------------
    def _steps(self, seconds: float) -> int:
        return int(round(seconds / self.dt))

    def _rollout(self, state0: np.ndarray, control: np.ndarray):
        states, sensors = [], []
        for i in range(0, state0.shape[0], self.chunk):
            s, y = mj_rollout.rollout(
                self.model,
                self.datas,
                state0[i : i + self.chunk],
                control[i : i + self.chunk],
                control_spec=_SPEC_CONTROL,
            )
            states.append(s)
            sensors.append(y)
        return np.concatenate(states), np.concatenate(sensors)

    def _sensor(self, name: str, dim: int) -> slice:
        adr = self.model.sensor_adr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)]
        return slice(adr, adr + dim)

    def _empty_hand_force(self) -> np.ndarray:
        """World-frame wrist force of the still, empty, closed hand (N)."""
        m, d = self.model, mujoco.MjData(self.model)
        mujoco.mj_resetData(m, d)
        d.qpos[self._obj_q : self._obj_q + 3] = [2.0, 2.0, self._rest_z]  # out of reach
        d.ctrl[:] = _CLOSED
        for _ in range(self._steps(1.0)):
            mujoco.mj_step(m, d)
        return self._world_force(d.sensordata[None], d.site_xmat[None, m.site("ft").id])[0]

    def _world_force(self, sensordata: np.ndarray, site_xmat: np.ndarray) -> np.ndarray:
        f = sensordata[..., self._ft : self._ft + 3]
        return np.einsum("...ij,...j->...i", site_xmat.reshape(-1, 3, 3), f)

    def initial_states(
        self, object_pose: np.ndarray, grasp_pos: np.ndarray, grasp_rot: np.ndarray
    ) -> np.ndarray:
        """[B, nstate] trial start states: object at ``object_pose`` [B, 3] (x, y, yaw), hand
        ``pregrasp`` back along the approach axis of the grasp, fingers open."""
        m, d = self.model, self.datas[0]
        b = object_pose.shape[0]
        out = np.empty((b, self._nstate))
        pre = grasp_pos - self.timing.pregrasp * grasp_rot[:, :, 2]
        quat = _quat(grasp_rot)
        for i in range(b):
            mujoco.mj_resetData(m, d)
            x, y, yaw = object_pose[i]
            d.qpos[self._obj_q : self._obj_q + 7] = [
                x,
                y,
                self._rest_z,
                np.cos(yaw / 2),
                0.0,
                0.0,
                np.sin(yaw / 2),
            ]
            d.qpos[self._wrist_q : self._wrist_q + 3] = pre[i]
            d.qpos[self._wrist_q + 3 : self._wrist_q + 7] = quat[i]
            d.qpos[self._prox_q] = _OPEN
            d.qpos[self._prox_q + 1] = _OPEN / 3
            d.mocap_pos[0], d.mocap_quat[0] = pre[i], quat[i]
            d.ctrl[:] = _OPEN
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, out[i], _SPEC_STATE)
        return out

    # -- phases ----------------------------------------------------------------------------
    def grasp_controls(self, grasp_pos: np.ndarray, grasp_rot: np.ndarray) -> np.ndarray:
        """[B, N_A, 10] controls (finger set points, mocap position, mocap quaternion) of the
        grasp phase: approach, close, settle, and the lift up to the decision."""
        t = self.timing
        b = grasp_pos.shape[0]
        n_app, n_close = self._steps(t.approach), self._steps(t.close)
        n_settle, n_lift = self._steps(t.settle), self._steps(t.window)
        n = n_app + n_close + n_settle + n_lift
        k = np.arange(1, n + 1)
        s_app = minimum_jerk(k / n_app)
        s_close = minimum_jerk((k - n_app) / n_close)
        s_lift = minimum_jerk((k - n_app - n_close - n_settle) / self._steps(t.lift))
        approach = grasp_rot[:, None, :, 2] * (t.pregrasp * (s_app - 1.0))[None, :, None]
        pos = grasp_pos[:, None, :] + approach
        pos[..., 2] += t.lift_height * s_lift[None, :]
        ctrl = np.broadcast_to((_OPEN + (_CLOSED - _OPEN) * s_close)[None, :, None], (b, n, 3))
        quat = np.broadcast_to(_quat(grasp_rot)[:, None, :], (b, n, 4))
        return np.concatenate([ctrl, pos, quat], axis=-1)

    def grasp(self, object_pose: np.ndarray, grasp_pos: np.ndarray, grasp_rot: np.ndarray):
        """Runs the grasp phase of ``B`` trials; returns a :class:`GraspBatch`."""
        object_pose = np.atleast_2d(np.asarray(object_pose, dtype=float))
        grasp_pos = np.atleast_2d(np.asarray(grasp_pos, dtype=float))
        grasp_rot = np.asarray(grasp_rot, dtype=float).reshape(-1, 3, 3)
        b = object_pose.shape[0]
        if object_pose.shape != (b, 3) or grasp_pos.shape != (b, 3) or grasp_rot.shape[0] != b:
            raise ValueError(
                "`object_pose` [B, 3], `grasp_pos` [B, 3] and `grasp_rot` [B, 3, 3] must "
                f"agree, got {object_pose.shape}, {grasp_pos.shape}, {grasp_rot.shape}"
            )
        state0 = self.initial_states(object_pose, grasp_pos, grasp_rot)
        control = self.grasp_controls(grasp_pos, grasp_rot)
        states, sensors = self._rollout(state0, control)
        t = self.timing
        w = self._steps(2 * t.window)
        touch = sensors[:, -w:, : NUM_FINGERS * NUM_ELECTRODES]
        touch = touch.reshape(b, w, NUM_FINGERS, NUM_ELECTRODES)
        settle_end = self._steps(t.approach + t.close + t.settle) - 1
        touched = sensors[:, settle_end, : NUM_FINGERS * NUM_ELECTRODES].sum(-1) > 1e-3
        final = states[:, -1]
        qpos = final[:, 1 : 1 + self.model.nq]
        return GraspBatch(touch, touched, final, grasp_pos, grasp_rot, qpos[:, self._prox_q])

    def shake_controls(self, grasp_pos: np.ndarray, grasp_rot: np.ndarray) -> np.ndarray:
        """[B, N_B, 10] controls of the rest of the lift, the shaking and the hold."""
        t, c = self.timing, self.cfg
        b = grasp_pos.shape[0]
        n_rest = self._steps(t.lift - t.window)
        k = np.arange(1, n_rest + 1) + self._steps(t.window)
        lift = t.lift_height * minimum_jerk(k / self._steps(t.lift))
        seg = self._steps(c.shake_segment)
        # per axis: 0 → +A → −A → 0, min-jerk between set points, `shake_repeats` times
        ramp = minimum_jerk(np.arange(1, seg + 1) / seg)
        pattern = np.concatenate([ramp, 1.0 - 2.0 * ramp, -1.0 + ramp])
        offsets = np.zeros((6 * pattern.size, 6))
        for axis in range(6):
            amp = c.shake_translation if axis < 3 else c.shake_rotation
            offsets[axis * pattern.size : (axis + 1) * pattern.size, axis] = amp * pattern
        offsets = np.tile(offsets, (c.shake_repeats, 1))
        n_hold = self._steps(t.hold)
        rel = np.concatenate(
            [np.zeros((n_rest, 6)), offsets, np.zeros((n_hold, 6))], axis=0
        )  # [N, 6]
        n = rel.shape[0]
        base_z = np.concatenate(
            [lift, np.full(n - n_rest, t.lift_height)]
        )  # lift continues, then held
        pos = grasp_pos[:, None, :] + rel[None, :, :3]
        pos[..., 2] += base_z[None, :]
        shake_rot = Rotation.from_rotvec(rel[:, 3:]).as_matrix()  # world axes at the palm
        rots = np.einsum("nij,bjk->bnik", shake_rot, grasp_rot)
        quat = _quat(rots)
        ctrl = np.full((b, n, 3), _CLOSED)
        return np.concatenate([ctrl, pos, quat], axis=-1)

    def shake(self, batch: GraspBatch) -> ShakeResult:
        """Continues ``batch`` from its decision states: lift, shake, hold, ground truth."""
        control = self.shake_controls(batch.grasp_pos, batch.grasp_rot)
        _, sensors = self._rollout(batch.state, control)
        tail = sensors[:, -self._steps(0.2) :]  # the last 0.2 s of the hold
        quat = tail[..., self._sensor("ft_quat", 4)]
        rmat = Rotation.from_quat(
            np.concatenate([quat[..., 1:], quat[..., :1]], -1).reshape(-1, 4)
        ).as_matrix()
        f = tail[..., self._sensor("ft_force", 3)].reshape(-1, 3)
        fz = np.einsum("nj,nj->n", rmat[:, 2], f).reshape(tail.shape[:2]).mean(1)
        obj = tail[:, -1, self._sensor("object_pos", 3)]
        pads = np.stack([tail[:, -1, self._sensor(f"pad{k}", 3)] for k in range(3)], 1)
        rise = np.sign(self._empty_force[2]) * (fz - self._empty_force[2])
        held = rise >= 0.5 * self.object_mass * 9.81
        # privileged: the object's centre near the fingertips and off the table
        privileged = (np.linalg.norm(obj - pads.mean(1), axis=-1) < 0.08) & (
            obj[:, 2] > self._rest_z + 0.03
        )
        return ShakeResult(held, privileged, rise)


# -- the tactile signal --------------------------------------------------------------------


class TactileSensor(NamedTuple):
    """Electrode signal model (spec §5): first-order low-pass (``tau``), sampled at
    ``rate``, Gaussian noise ``noise`` (N), a per-trial, per-finger gain ``U[gain]``."""

    tau: float = 0.02
    rate: float = 100.0
    noise: float = 0.02
    gain: tuple[float, float] = (0.9, 1.1)


def electrode_frames(
    touch: np.ndarray, rng: np.random.Generator, dt: float, sensor: TactileSensor | None = None
) -> np.ndarray:
    """Raw touch forces ``touch`` [B, W, 3, 19] (every physics step ``dt``) → electrode
    frames [B, W·dt·rate, 3, 19]: low-passed, sampled at ``sensor.rate``, gain and noise."""
    sensor = TactileSensor() if sensor is None else sensor
    touch = np.asarray(touch, dtype=float)
    if touch.ndim != 4 or touch.shape[2:] != (NUM_FINGERS, NUM_ELECTRODES):
        raise ValueError(f"`touch` must be [B, W, 3, 19], got shape {touch.shape}")
    a = 1.0 - np.exp(-dt / sensor.tau)
    y = np.zeros_like(touch[:, 0])
    every = int(round(1.0 / (sensor.rate * dt)))
    frames = []
    for k in range(touch.shape[1]):
        y = y + a * (touch[:, k] - y)
        if (k + 1) % every == 0:
            frames.append(y)
    out = np.stack(frames, axis=1)
    b = touch.shape[0]
    gain = rng.uniform(*sensor.gain, size=(b, 1, NUM_FINGERS, 1))
    return out * gain + sensor.noise * rng.normal(size=out.shape)
