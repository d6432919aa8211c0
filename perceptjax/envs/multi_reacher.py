"""Multi-target 2-DoF reacher of chapter 7 (multi-modal imitation).

brax's ``reacher`` arm (two 0.1 m capsule links on z hinges, armature 1, damping 1, a
fingertip sphere 0.11 m beyond the elbow, gear-200 motors with ``u ∈ [-1, 1]²``, no
contacts) with K targets in the plane instead of one. The targets are drawn per episode,
uniformly in the annulus ``target_min_radius ≤ r ≤ target_radius`` about the base and at
least ``min_separation`` apart; they live in the env state (``info["targets"]``), not in
the model, whose K ``target{k}`` sites are drawing-only.

Shapes: ``targets`` [K, 2]; ``q``, ``q̇`` [2]; action [2]. Observation [6 + 2 + 4K]
in fixed slots (offsets: :func:`obs_layout`, ``MultiReacher.layout``):
``[cos q (2), sin q (2), q̇ (2), tip xy (2), targets (K·2, row-major),
tip − target_k (K·2, row-major)]``.

Two backends with identical observations:

- ``"jax"`` (pure JAX, ``pipeline_state = [q (2), q̇ (2)]`` [4]): MuJoCo's Euler step with
  implicit joint damping (``mjENBL_EULERDAMP``, MuJoCo's default),
  ``(M(q) + h·diag(d)) q̈ = G·clip(u) − c(q, q̇) − d·q̇``, ``q̇' = q̇ + h q̈``,
  ``q' = q + h q̇'``, ``n_frames`` times per control step. M includes the armature; M and
  the bias c come from planar forward kinematics of the compiled ``mujoco.MjModel`` (body
  masses, inertias, frames and joint axes) differentiated with JAX (no hand-computed link
  inertias; gravity is along −z, so the z hinges feel no gravity torque);
- ``"mjx"`` (``pipeline_state`` the ``mujoco.mjx.Data`` of :func:`multi_reacher_xml`'s model).

Reward (for training experts with PPO; imitation learners ignore it):
``−‖tip − target_j‖ − 0.1‖clip(u)‖²`` at the state after the step, with j =
``info["reward_target"]`` (see :class:`MultiReacher`). ``done`` is always 0: episodes last
``horizon`` steps, applied by the trainer. ``State.info``: ``"targets"`` [K, 2], ``"t"``
(int32 step counter), ``"reward_target"`` (int32); ``State.metrics``: ``"distance"`` (tip to
the reward target) and ``"final_distance"`` (that distance on an episode's last step,
``t + 1 == horizon``, else 0, so brax's per-episode sums report d(T)).
"""

import math
import numbers

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from mujoco import mjx

from perceptjax.core.checks import check_count, check_positive
from perceptjax.envs.base import register

BACKENDS = ("jax", "mjx")

# brax reacher's initial-state ranges: q ~ U(±0.1), q̇ ~ U(±0.005) per joint.
Q_NOISE = 0.1
QD_NOISE = 0.005
CTRL_COST = 0.1  # weight of ‖u‖² in the reward
# Target rejection sampling: candidate target sets per draw and draws before the fallback.
_CHUNK = 16
_MAX_DRAWS = 64


def obs_layout(num_targets: int) -> dict[str, tuple[int, int]]:
    """Slots ``name -> (start, stop)`` of the observation of a K-target reacher."""
    K = int(num_targets)
    sizes = [("cos_q", 2), ("sin_q", 2), ("qd", 2), ("tip", 2), ("targets", 2 * K)]
    sizes.append(("tip_minus_targets", 2 * K))
    out, i = {}, 0
    for name, n in sizes:
        out[name] = (i, i + n)
        i += n
    return out


def multi_reacher_xml(
    num_targets: int, timestep: float = 0.01, success_radius: float = 0.02
) -> str:
    """MJCF of the K-target reacher: brax's ``reacher`` arm unchanged (``inertiafromgeom``,
    joint armature 1 and damping 1, 0.1 m capsule links of radius 0.01, the fingertip body
    at 0.11 m with its sphere, gear-200 motors with ctrlrange [-1, 1], no contacts, gravity
    along −z) except: ``integrator="Euler"``; timestep ``timestep`` (s); the elbow
    ``joint1`` unlimited [choice: brax limits it to ±3 rad; without the limit the pure-JAX
    backend needs no constraint solver, and the MJX / C engines agree with it exactly]; and
    no target body or joints, but ``num_targets`` drawing-only sites ``target{k}`` (spheres
    of radius ``success_radius``; their positions in the model are placeholders, the
    targets live in the env state). The arena walls are kept, drawing-only."""
    sites = "\n".join(
        f'    <site name="target{k}" type="sphere" size="{float(success_radius)!r}" '
        f'pos="0 0 0.01" rgba="0.9 0.2 0.2 0.6"/>'
        for k in range(int(num_targets))
    )
    return f"""<mujoco model="multi_reacher">
  <compiler angle="radian" inertiafromgeom="true"/>
  <default>
    <joint armature="1" damping="1" limited="false"/>
    <geom conaffinity="0" contype="0" friction="1 0.1 0.1" rgba="0.4 0.33 0.26 1.0"/>
  </default>
  <option gravity="0 0 -9.81" timestep="{float(timestep)!r}" integrator="Euler"/>
  <worldbody>
    <light diffuse=".5 .5 .5" pos="0 0 3" dir="0 0 -1"/>
    <geom name="ground" pos="0 0 0" size="1 1 10" type="plane" rgba="1 1 1 1"/>
    <geom fromto="-.3 -.3 .01 .3 -.3 .01" name="sideS" size=".02" type="capsule"/>
    <geom fromto=" .3 -.3 .01 .3  .3 .01" name="sideE" size=".02" type="capsule"/>
    <geom fromto="-.3  .3 .01 .3  .3 .01" name="sideN" size=".02" type="capsule"/>
    <geom fromto="-.3 -.3 .01 -.3 .3 .01" name="sideW" size=".02" type="capsule"/>
    <geom fromto="0 0 0 0 0 0.02" name="root" size=".011" type="capsule"/>
{sites}
    <body name="body0" pos="0 0 .01">
      <geom fromto="0 0 0 0.1 0 0" name="link0" size=".01" type="capsule"/>
      <joint axis="0 0 1" name="joint0" pos="0 0 0" type="hinge"/>
      <body name="body1" pos="0.1 0 0">
        <joint axis="0 0 1" name="joint1" pos="0 0 0" type="hinge"/>
        <geom fromto="0 0 0 0.1 0 0" name="link1" size=".01" type="capsule"/>
        <body name="fingertip" pos="0.11 0 0">
          <geom name="fingertip" pos="0 0 0" size=".01" type="sphere"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor ctrllimited="true" ctrlrange="-1.0 1.0" gear="200.0" joint="joint0"/>
    <motor ctrllimited="true" ctrlrange="-1.0 1.0" gear="200.0" joint="joint1"/>
  </actuator>
</mujoco>
"""


def _nonnegative(value, name: str) -> float:
    bad = (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not math.isfinite(value)
        or value < 0
    )
    if bad:
        raise ValueError(f"`{name}` must be a finite number >= 0; got {value!r}.")
    return float(value)


def separation_bound(num_targets: int, target_radius: float) -> float:
    """``2 R sin(π / K)``: the pairwise separation of K points evenly spaced on the rim of
    the target disc (inf for K = 1). ``min_separation`` must be below it, so that such a
    configuration (the sampler's fallback) always satisfies the constraint."""
    K = int(num_targets)
    return math.inf if K == 1 else 2.0 * float(target_radius) * math.sin(math.pi / K)


def _solve(A: jax.Array, b: jax.Array) -> jax.Array:
    """``A⁻¹ b`` for A [n, n] (symmetric positive definite here): Cramer's rule when n = 2
    (under vmap about 1.7x faster on CPU than a batched LU), else ``jnp.linalg.solve``."""
    if A.shape != (2, 2):
        return jnp.linalg.solve(A, b)
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return jnp.stack([A[1, 1] * b[0] - A[0, 1] * b[1], A[0, 0] * b[1] - A[1, 0] * b[0]]) / det


class _PlanarChain:
    """The arm's kinematic chain read from a compiled ``MjModel`` (all constants numpy).

    Every moving body's frame is a rotation about z of its parent's, each joint a hinge
    about ±z at its body's origin, so the motion is planar: body b's heading is
    ``φ_b = φ_parent + yaw_b + Σ s_j q_j`` over its joints j (axis sign s_j), its origin
    ``p_b = p_parent + R(φ_parent) pos_b`` (xy), its centre of mass
    ``com_b = p_b + R(φ_b) ipos_b`` and its angular velocity ``ω_b = A_b · q̇`` (A_b: the
    signed joints of b and its ancestors); only ``I_zz`` of its inertia (in the body frame
    rotated by ``body_iquat``) enters the kinetic energy.
    """

    def __init__(self, m: mujoco.MjModel, tip_body: str):
        nb, nv = m.nbody, m.nv
        if m.nq != nv:
            raise RuntimeError("the planar chain needs hinge joints only (nq == nv)")
        self.nv = nv
        self.parent = [int(p) for p in m.body_parentid]
        self.yaw = [0.0] * nb  # Python floats: weakly typed, they keep q's dtype
        self.pos = [tuple(float(v) for v in p[:2]) for p in m.body_pos]
        self.ipos = np.asarray(m.body_ipos[:, :2], np.float64).copy()
        self.mass = np.asarray(m.body_mass, np.float64).copy()
        self.izz = np.zeros(nb)
        self.joints = [[] for _ in range(nb)]  # (qpos index, sign) per body
        for b in range(nb):
            w, x, y, z = m.body_quat[b]
            if abs(x) > 1e-12 or abs(y) > 1e-12:
                raise RuntimeError(f"body {b} is not rotated about z only")
            self.yaw[b] = 2.0 * math.atan2(float(z), float(w))
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.body_iquat[b])
            rot = rot.reshape(3, 3)
            self.izz[b] = (rot @ np.diag(m.body_inertia[b]) @ rot.T)[2, 2]
        for j in range(m.njnt):
            axis = m.jnt_axis[j]
            if (
                m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE
                or abs(axis[0]) > 1e-12
                or abs(axis[1]) > 1e-12
                or np.any(m.jnt_pos[j] != 0)
            ):
                raise RuntimeError(f"joint {j} is not a hinge about z at its body's origin")
            self.joints[m.jnt_bodyid[j]].append((int(m.jnt_qposadr[j]), float(np.sign(axis[2]))))
        self.ang = np.zeros((nb, nv))  # A: ω_b = A_b · q̇
        for b in range(1, nb):
            self.ang[b] = self.ang[self.parent[b]]
            for i, s in self.joints[b]:
                self.ang[b, i] += s
        self.armature = np.asarray(m.dof_armature, np.float64).copy()
        self.damping = np.asarray(m.dof_damping, np.float64).copy()
        self.tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tip_body)
        # actuation: τ = G · u, motors with gear g on joint trnid
        self.gear = np.zeros((nv, m.nu))
        for a in range(m.nu):
            j = m.actuator_trnid[a, 0]
            self.gear[m.jnt_dofadr[j], a] = m.actuator_gear[a, 0]
        self.ctrlrange = np.asarray(m.actuator_ctrlrange, np.float64).copy()

    def frames(self, q):
        """Headings [nb] and xy origins [nb, 2] of all bodies (world: 0, 0)."""
        zero = jnp.zeros((), q.dtype)
        phi, p = [zero], [jnp.zeros(2, q.dtype)]
        for b in range(1, len(self.parent)):
            pa = self.parent[b]
            c, s = jnp.cos(phi[pa]), jnp.sin(phi[pa])
            x, y = self.pos[b]
            p.append(p[pa] + jnp.stack([c * x - s * y, s * x + c * y]))
            ph = phi[pa] + self.yaw[b]
            for i, sign in self.joints[b]:
                ph = ph + sign * q[i]
            phi.append(ph)
        return jnp.stack(phi), jnp.stack(p)

    def coms(self, q):
        """Centres of mass [nb, 2] (xy)."""
        phi, p = self.frames(q)
        c, s = jnp.cos(phi), jnp.sin(phi)
        ipos = jnp.asarray(self.ipos, q.dtype)
        return p + jnp.stack([c * ipos[:, 0] - s * ipos[:, 1], s * ipos[:, 0] + c * ipos[:, 1]], -1)

    def mass_matrix(self, q):
        """``M(q) = Σ_b m_b J_bᵀ J_b + I_zz,b A_bᵀ A_b + diag(armature)`` [nv, nv], with
        ``J_b = ∂com_b/∂q`` (the Hessian in q̇ of the kinetic energy)."""
        J = jax.jacfwd(self.coms)(q)  # [nb, 2, nv]
        mass = jnp.asarray(self.mass, q.dtype)
        A = jnp.asarray(self.ang, q.dtype)
        M = jnp.einsum("b,bin,bim->nm", mass, J, J)
        M = M + jnp.einsum("b,bn,bm->nm", jnp.asarray(self.izz, q.dtype), A, A)
        return M + jnp.diag(jnp.asarray(self.armature, q.dtype))

    def bias(self, q, qd):
        """Coriolis/centrifugal forces ``c(q, q̇) = Σ_b m_b J_bᵀ (∂²com_b[q̇, q̇])`` [nv] —
        the Lagrangian ``(∂(M q̇)/∂q) q̇ − ∂KE/∂q``; the rotational terms add none, as the
        angular velocities ``A q̇`` are all along z with q-independent ``I_zz``."""
        J = jax.jacfwd(self.coms)(q)  # [nb, 2, nv]

        def vel(q_):
            return jax.jvp(self.coms, (q_,), (qd,))[1]

        acc = jax.jvp(vel, (q,), (qd,))[1]  # J̇ q̇ [nb, 2]
        return jnp.einsum("b,bin,bi->n", jnp.asarray(self.mass, q.dtype), J, acc)


class MultiReacher(Env):
    """brax's reacher with K targets drawn per episode (see the module docstring).

    Args:
      num_targets: K, the number of targets (int ≥ 1).
      horizon: episode length in control steps (int ≥ 1); the learner applies it.
      backend: ``"jax"`` (pure-JAX Euler step) or ``"mjx"`` (MuJoCo MJX).
      n_frames: physics steps per control step (int ≥ 1; brax's reacher: 2).
      min_separation: least distance (m) between any two targets (≥ 0, and below
        :func:`separation_bound` ``2 R sin(π/K)`` for K ≥ 2 [choice: a simple sufficient
        bound — K points evenly on the rim meet it — checked at construction]).
      target_radius: R, targets lie within this distance (m) of the base (> 0; brax: 0.2).
      target_min_radius: r₀, and at least this far from it (m, 0 ≤ r₀ < R) [choice: 0.05
        by default, keeping targets off the base, where the arm (reach 0.01–0.21 m) cannot
        go; 0 gives brax's disc]. Targets are uniform in the annulus:
        ``r = sqrt(r₀² + U (R² − r₀²))``, angle uniform.
      success_radius: a target counts as reached within this distance (m, > 0);
        :meth:`reached`, and the radius of the drawn target sites.
      reward_target: target slot j of the reward (int in [0, K)), or None: slot 0 unless
        an episode sets another with :meth:`reset_with`. The slot of each episode is
        ``info["reward_target"]``; :meth:`step` reads it (0 where a state lacks the key).
      timestep: physics step h (s, > 0); the control period is ``dt = n_frames · h``.

    Attributes: ``num_targets``, ``horizon``, ``n_frames``, ``timestep``, ``min_separation``,
    ``target_radius``, ``target_min_radius``, ``success_radius``, ``reward_target``,
    ``layout`` (:func:`obs_layout` of K), ``mj_model`` (the compiled model), ``sys`` (its
    MJX model, ``"mjx"`` only).

    Under brax's training wrappers: :meth:`step` keeps every ``info`` / ``metrics`` key it
    is given; ``AutoResetWrapper`` restores the first ``pipeline_state`` and ``obs`` but not
    ``info``, which is consistent for ``"targets"`` (constant in an episode, so still the
    first episode's) but leaves ``"t"`` counting on, so ``final_distance`` fires only at the
    end of each env's first training episode (brax's evaluator resets, so its
    ``episode_final_distance`` is exact). The reward does not depend on ``t``.

    The target sampler draws candidate sets of K targets (16 per draw, up to 64 draws) and
    keeps the first that meets ``min_separation`` — so the accepted set is uniform over the
    valid ones; if none of the 1024 does (only near the bound), it returns K targets evenly
    spaced on the rim at a random rotation, which meet it by the construction-time check.
    The loop is a bounded ``lax.while_loop``: it always terminates and is jit-/vmap-able.
    """

    def __init__(
        self,
        num_targets: int = 2,
        horizon: int = 50,
        backend: str = "jax",
        n_frames: int = 2,
        min_separation: float = 0.05,
        target_radius: float = 0.2,
        target_min_radius: float = 0.05,
        success_radius: float = 0.02,
        reward_target: int | None = None,
        timestep: float = 0.01,
    ):
        self.num_targets = check_count("num_targets", num_targets)
        self.horizon = check_count("horizon", horizon)
        if backend not in BACKENDS:
            raise ValueError(f"`backend` must be one of {BACKENDS}; got {backend!r}.")
        self._backend = backend
        self.n_frames = check_count("n_frames", n_frames)
        self.timestep = check_positive("timestep", timestep)
        self.target_radius = check_positive("target_radius", target_radius)
        self.target_min_radius = _nonnegative(target_min_radius, "target_min_radius")
        if self.target_min_radius >= self.target_radius:
            raise ValueError(
                f"`target_min_radius` must be < `target_radius` ({self.target_radius!r}); "
                f"got {target_min_radius!r}."
            )
        self.min_separation = _nonnegative(min_separation, "min_separation")
        bound = separation_bound(self.num_targets, self.target_radius)
        if self.min_separation >= bound:
            raise ValueError(
                f"`min_separation` must be < 2·target_radius·sin(π/num_targets) = {bound!r} "
                f"to place {self.num_targets} targets in the disc; got {min_separation!r}."
            )
        self.success_radius = check_positive("success_radius", success_radius)
        if reward_target is not None and (
            isinstance(reward_target, bool)
            or not isinstance(reward_target, numbers.Integral)
            or not 0 <= reward_target < self.num_targets
        ):
            raise ValueError(
                f"`reward_target` must be None or an int in [0, {self.num_targets}); "
                f"got {reward_target!r}."
            )
        self.reward_target = None if reward_target is None else int(reward_target)

        self.mj_model = mujoco.MjModel.from_xml_string(
            multi_reacher_xml(self.num_targets, self.timestep, self.success_radius)
        )
        self._chain = _PlanarChain(self.mj_model, "fingertip")
        self.layout = obs_layout(self.num_targets)
        if backend == "mjx":
            with jax.numpy_rank_promotion("allow"):
                self.sys = mjx.put_model(self.mj_model)
                self._data0 = mjx.make_data(self.sys)

    # brax Env properties -------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return 8 + 4 * self.num_targets

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return self._backend

    @property
    def dt(self) -> float:
        """Control period (s): ``n_frames`` physics steps."""
        return self.n_frames * self.timestep

    # kinematics and dynamics (pure JAX) ----------------------------------------------------

    def fingertip_at(self, q: jax.Array) -> jax.Array:
        """Fingertip (body origin) xy of joint angles ``q`` [2] -> [2]."""
        return self._chain.frames(q)[1][self._chain.tip]

    def mass_matrix(self, q: jax.Array) -> jax.Array:
        """Joint-space inertia M(q) [2, 2], armature included (MuJoCo's ``mj_fullM``)."""
        return self._chain.mass_matrix(q)

    def bias(self, q: jax.Array, qd: jax.Array) -> jax.Array:
        """Coriolis/centrifugal joint forces c(q, q̇) [2] (MuJoCo's ``qfrc_bias``: the
        hinges are about z, so gravity adds nothing)."""
        return self._chain.bias(q, qd)

    def physics_step(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """One MuJoCo Euler step (implicit damping) of ``x = [q, q̇]`` [4] under controls
        ``u`` [2] (clipped to ctrlrange) -> [4]."""
        ch = self._chain
        h = self.timestep
        q, qd = x[:2], x[2:]
        lo, hi = ch.ctrlrange[:, 0], ch.ctrlrange[:, 1]
        u = jnp.clip(u, lo.astype(x.dtype), hi.astype(x.dtype))
        damping = jnp.asarray(ch.damping, x.dtype)
        tau = jnp.asarray(ch.gear, x.dtype) @ u - damping * qd - self.bias(q, qd)
        qacc = _solve(self.mass_matrix(q) + h * jnp.diag(damping), tau)
        qd = qd + h * qacc
        return jnp.concatenate([q + h * qd, qd])

    # state accessors -----------------------------------------------------------------------

    def joint_state(self, pipeline_state) -> jax.Array:
        """``[q, q̇]`` [4] of a pipeline state of either backend."""
        if self._backend == "mjx":
            return jnp.concatenate([pipeline_state.qpos, pipeline_state.qvel])
        return pipeline_state

    def fingertip(self, pipeline_state) -> jax.Array:
        """Fingertip xy [2] of a pipeline state (either backend)."""
        return self.fingertip_at(self.joint_state(pipeline_state)[:2])

    def target_distances(self, state: State) -> jax.Array:
        """Fingertip distances to each target [K] of a brax ``State``."""
        tip = self.fingertip(state.pipeline_state)
        return jnp.linalg.norm(tip[None, :] - state.info["targets"], axis=-1)

    def reached(self, state: State) -> jax.Array:
        """Whether the fingertip is within ``success_radius`` of each target [K] (bool)."""
        return self.target_distances(state) < self.success_radius

    def observation(self, pipeline_state, targets: jax.Array) -> jax.Array:
        """The observation [8 + 4K] of a pipeline state and ``targets`` [K, 2]."""
        x = self.joint_state(pipeline_state)
        q, qd = x[:2], x[2:]
        tip = self.fingertip_at(q)
        targets = targets.astype(x.dtype)
        rel = tip[None, :] - targets  # [K, 2]
        return jnp.concatenate(
            [jnp.cos(q), jnp.sin(q), qd, tip, targets.reshape(-1), rel.reshape(-1)]
        )

    # targets -------------------------------------------------------------------------------

    def _candidates(self, rng, n: int) -> jax.Array:
        """``n`` sets of K targets uniform in the annulus [n, K, 2]."""
        r0, R = self.target_min_radius, self.target_radius
        u = jax.random.uniform(rng, (n, self.num_targets, 2))
        r = jnp.sqrt(r0**2 + u[..., 0] * (R**2 - r0**2))
        a = jnp.pi * (2.0 * u[..., 1] - 1.0)
        return jnp.stack([r * jnp.cos(a), r * jnp.sin(a)], axis=-1)

    def _valid(self, targets: jax.Array) -> jax.Array:
        """Whether each set [..., K, 2] meets ``min_separation`` -> [...] (bool)."""
        K = self.num_targets
        diff = targets[..., :, None, :] - targets[..., None, :, :]
        d = jnp.linalg.norm(diff, axis=-1)  # [..., K, K]
        upper = jnp.broadcast_to(np.triu(np.ones((K, K), bool), 1), d.shape)
        return jnp.all(jnp.where(upper, d >= self.min_separation, True), axis=(-2, -1))

    def sample_targets(self, rng: jax.Array) -> jax.Array:
        """K targets [K, 2] (see the class docstring for the sampler)."""
        K = self.num_targets
        k_fb, k_loop = jax.random.split(rng)
        if K == 1 or self.min_separation == 0.0:
            return self._candidates(k_loop, 1)[0]
        a = jax.random.uniform(k_fb, (), minval=-jnp.pi, maxval=jnp.pi)
        a = a + 2 * jnp.pi * jnp.arange(K) / K
        fallback = self.target_radius * jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)

        def cond(carry):
            i, found, _, _ = carry
            return jnp.logical_and(jnp.logical_not(found), i < _MAX_DRAWS)

        def body(carry):
            i, _, targets, key = carry
            cand = self._candidates(jax.random.fold_in(key, i), _CHUNK)
            ok = self._valid(cand)
            found = jnp.any(ok)
            return i + 1, found, jnp.where(found, cand[jnp.argmax(ok)], targets), key

        init = (jnp.zeros((), jnp.int32), jnp.zeros((), bool), fallback, k_loop)
        return jax.lax.while_loop(cond, body, init)[2]

    # brax API ------------------------------------------------------------------------------

    def _wrap(self, pipeline_state, info, reward, last):
        """The ``State``; ``last``: whether this is an episode's last step (bool scalar)."""
        x = self.joint_state(pipeline_state)
        tip = self.fingertip_at(x[:2])
        dist = jnp.linalg.norm(tip - info["targets"][info["reward_target"]])
        return State(
            pipeline_state=pipeline_state,
            obs=self.observation(pipeline_state, info["targets"]),
            reward=reward.astype(x.dtype),
            done=jnp.zeros((), x.dtype),
            metrics={"distance": dist, "final_distance": jnp.where(last, dist, 0.0)},
            info=info,
        )

    def reset(self, rng: jax.Array) -> State:
        """Targets from :meth:`sample_targets`, then :meth:`reset_with`."""
        rng_targets, rng = jax.random.split(rng)
        return self.reset_with(rng, self.sample_targets(rng_targets))

    def reset_with(self, rng: jax.Array, targets: jax.Array, reward_target=None) -> State:
        """Start of an episode with the given ``targets`` [K, 2] (may be traced): arm
        ``q ~ U(±0.1)²``, ``q̇ ~ U(±0.005)²`` (brax reacher's), ``t = 0``, reward 0.
        ``reward_target`` (int32 scalar, may be traced; None: the env's, else 0) sets the
        episode's reward slot ``info["reward_target"]``."""
        targets = jnp.asarray(targets)
        if targets.shape != (self.num_targets, 2):
            raise ValueError(
                f"`targets` must have shape ({self.num_targets}, 2); got {targets.shape}."
            )
        if reward_target is None:
            reward_target = 0 if self.reward_target is None else self.reward_target
        elif not isinstance(reward_target, jax.core.Tracer):
            if not 0 <= int(reward_target) < self.num_targets:
                raise ValueError(
                    f"`reward_target` must be in [0, {self.num_targets}); got {reward_target!r}."
                )
        u = jax.random.uniform(rng, (4,), minval=-1.0, maxval=1.0)
        q, qd = Q_NOISE * u[:2], QD_NOISE * u[2:]
        if self._backend == "mjx":
            d = self._data0
            ps = d.replace(qpos=q.astype(d.qpos.dtype), qvel=qd.astype(d.qvel.dtype))
            with jax.numpy_rank_promotion("allow"):
                ps = mjx.forward(self.sys, ps)
        else:
            ps = jnp.concatenate([q, qd])
        info = {
            "targets": targets.astype(q.dtype),
            "t": jnp.zeros((), jnp.int32),
            "reward_target": jnp.asarray(reward_target, jnp.int32),
        }
        return self._wrap(ps, info, jnp.zeros((), q.dtype), False)

    def step(self, state: State, action: jax.Array) -> State:
        """One control step of ``action`` [2] (clipped to [-1, 1]), held for ``n_frames``
        physics steps. Reward and distance are those of the NEW state; ``info["t"]`` is
        incremented; ``final_distance`` is the distance when ``t + 1 == horizon``."""
        x = self.joint_state(state.pipeline_state)
        u = jnp.clip(action, -1.0, 1.0).astype(x.dtype)
        if self._backend == "mjx":
            d = state.pipeline_state.replace(ctrl=u)
            with jax.numpy_rank_promotion("allow"):
                ps = jax.lax.fori_loop(0, self.n_frames, lambda _, d: mjx.step(self.sys, d), d)
        else:
            ps = x
            for _ in range(self.n_frames):  # unrolled: cheap to trace, fast when eager
                ps = self.physics_step(ps, u)
        t = state.info["t"]
        info = {
            "targets": state.info["targets"],
            "t": t + 1,
            "reward_target": state.info.get("reward_target", jnp.zeros((), jnp.int32)),
        }
        new = self._wrap(ps, info, jnp.zeros((), x.dtype), t + 1 == self.horizon)
        reward = -new.metrics["distance"] - CTRL_COST * jnp.sum(u * u)
        # keep the keys wrappers (brax's EpisodeWrapper, AutoResetWrapper) add to the state
        return new.replace(
            reward=reward.astype(x.dtype),
            info={**state.info, **new.info},
            metrics={**state.metrics, **new.metrics},
        )


register("multi_reacher", MultiReacher)
