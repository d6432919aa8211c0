"""Constrained piecewise polynomials with a null-space parameterisation (spec §2.8).

A k-output, degree-d trajectory with q pieces on knots ``t_0 < … < t_q``::

    y(t) = P_i 𝐭(τ),   τ = (t − t_i)/α ∈ [0, τ_i],   𝐭(τ) = [τ⁰, …, τᵈ]ᵀ

Time scaling (Mellinger & Kumar): ``α = max(1, max_i (t_{i+1} − t_i))`` so every piece
lasts ``τ_i ≤ 1`` in scaled local time, and ``y⁽ʲ⁾(t) = α⁻ʲ ỹ⁽ʲ⁾(τ)``.

Per output ℓ the equality constraints (boundary derivatives, waypoints, continuity of
derivatives 0..r at interior knots) form ``A_ℓ p_ℓ = b_ℓ`` (the transpose of the
dissertation's ``p_ℓ M_ℓ = c_ℓ``). All solutions are

    p_ℓ = A_ℓ⁺ b_ℓ + N_ℓ λ_ℓ

with the pseudo-inverse (minimum-norm) particular solution and an orthonormal null-space
basis ``N_ℓ`` from the SVD. The decision vector is ``λ = [λ_1, …, λ_k]``.

Construction runs once in NumPy float64 (the system is ill-conditioned); evaluation is
JAX and differentiable in ``λ``.
"""

from dataclasses import dataclass
from math import factorial

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import as_array, check_nonnegative_int, check_rank, check_shape


def _float64(name: str, value) -> np.ndarray:
    """``value`` as a NumPy float64 array (construction runs in float64), or ``TypeError``
    naming it for strings, None, objects, complex values, ragged lists and tracers."""
    try:
        arr = None if isinstance(value, str) else np.asarray(value)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError):
        arr = None
    if arr is None or arr.dtype.kind not in "biuf":
        text = repr(value)
        text = text if len(text) <= 60 else text[:57] + "..."
        raise TypeError(f"`{name}` must be a (static) array of real numbers; got {text}.")
    return arr.astype(np.float64)


def _check_space(space) -> None:
    if not isinstance(space, PolynomialSpace):
        raise TypeError(
            f"`space` must be a PolynomialSpace (from constrained_space); got "
            f"{type(space).__name__}."
        )


def _times(name: str, t) -> np.ndarray:
    """Static, finite times [T]."""
    t = _float64(name, t)
    check_rank(name, t, 1)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"`{name}` must be finite; got {t.tolist()}.")
    return t


def monomial_derivative_basis(tau, degree: int, order: int, xp=jnp):
    """``𝐭⁽ʲ⁾(τ)``: entries ``l!/(l−j)! τ^(l−j)`` (0 for l < j), shape [..., d+1].

    Arguments:
      tau: [...] real local times; degree: d >= 0; order: derivative j >= 0;
      xp: the array namespace, ``jax.numpy`` (default) or ``numpy``.
    """
    degree = check_nonnegative_int("degree", degree)
    order = check_nonnegative_int("order", order)
    if not all(hasattr(xp, a) for a in ("asarray", "zeros_like", "stack")):
        raise TypeError(f"`xp` must be an array namespace (numpy or jax.numpy); got {xp!r}.")
    if isinstance(tau, jax.Array):  # tracers included
        as_array("tau", tau)  # dtype check only
    else:
        _float64("tau", tau)
    tau = xp.asarray(tau)
    cols = []
    for l in range(degree + 1):
        if l < order:
            cols.append(xp.zeros_like(tau))
        else:
            c = factorial(l) / factorial(l - order)
            cols.append(c * tau ** (l - order))
    return xp.stack(cols, axis=-1)


@dataclass(frozen=True, eq=False)
class PolynomialSpace:
    """The constraint-satisfying polynomial space. Arrays are NumPy float64 constants.

    Attributes:
      knots: [q+1] physical knot times.
      degree: polynomial degree d.
      continuity: highest continuous derivative r.
      alpha: time scale α (scaled time s = t/α).
      particular: [k, q·(d+1)] minimum-norm particular solution (scaled local time).
      bases: tuple of k arrays [q·(d+1), m_ℓ], orthonormal null-space bases.
      constraints: tuple of k (A_ℓ, b_ℓ) pairs in scaled time.
      physical_constraints: tuple of k lists of (time, derivative, value) in physical units.
    """

    knots: np.ndarray
    degree: int
    continuity: int
    alpha: float
    particular: np.ndarray
    bases: tuple
    constraints: tuple
    physical_constraints: tuple

    @property
    def num_pieces(self) -> int:
        return len(self.knots) - 1

    @property
    def num_outputs(self) -> int:
        return self.particular.shape[0]

    @property
    def duration(self) -> float:
        return float(self.knots[-1] - self.knots[0])

    @property
    def param_sizes(self) -> tuple[int, ...]:
        return tuple(b.shape[1] for b in self.bases)

    @property
    def num_params(self) -> int:
        return int(sum(self.param_sizes))

    @property
    def block_basis(self) -> np.ndarray:
        """Block-diagonal [k·q·(d+1), Σ m_ℓ] basis mapping λ to all coefficients."""
        rows = sum(b.shape[0] for b in self.bases)
        out = np.zeros((rows, self.num_params))
        r = c = 0
        for b in self.bases:
            out[r : r + b.shape[0], c : c + b.shape[1]] = b
            r += b.shape[0]
            c += b.shape[1]
        return out


def _as_condition_array(name, value, k, max_order):
    if value is None:
        return np.full((k, 0), np.nan)
    arr = _float64(name, value)
    if arr.ndim != 2 or arr.shape[0] != k or arr.shape[1] > max_order + 1:
        raise ValueError(
            f"`{name}` must have shape ({k}, J) with J <= {max_order + 1} (derivative orders "
            f"0..J-1 per output, NaN = free); got shape {arr.shape}."
        )
    if np.any(np.isinf(arr)):
        raise ValueError(f"`{name}` must hold finite values or NaN (free); got {arr.tolist()}.")
    return arr


def constrained_space(
    knots,
    degree: int,
    num_outputs: int,
    continuity: int,
    start=None,
    end=None,
    waypoints: dict | None = None,
) -> PolynomialSpace:
    """Builds the null-space parameterisation of a constrained piecewise polynomial.

    Arguments:
      knots: [q+1] finite, strictly increasing knot times (s).
      degree: d >= 0; continuity: r >= 0 (derivatives 0..r continuous at interior knots,
        r < d).
      num_outputs: k >= 1.
      start, end: [k, J] values of derivatives 0..J−1 at the first/last knot, in
        physical units (J <= d+1); NaN leaves an entry free (±inf is an error).
      waypoints: ``{knot_index: [k] values}`` (or ``(knot_index, values)`` pairs)
        position constraints at interior knots (NaN = free).

    Returns:
      A :class:`PolynomialSpace`.

    Raises ``ValueError`` / ``TypeError`` naming the argument, also when the constraints
    cannot all hold (e.g. more boundary conditions than the degree allows).
    """
    knots = _float64("knots", knots)
    check_rank("knots", knots, 1)
    if knots.size < 2 or not np.all(np.isfinite(knots)) or np.any(np.diff(knots) <= 0):
        raise ValueError(
            f"`knots` must be >= 2 finite, strictly increasing times; got {knots.tolist()}."
        )
    degree = check_nonnegative_int("degree", degree)
    continuity = check_nonnegative_int("continuity", continuity)
    if continuity >= degree:
        raise ValueError(f"`continuity` must be < `degree` ({degree}); got {continuity}.")
    k = check_nonnegative_int("num_outputs", num_outputs)
    if k == 0:
        raise ValueError("`num_outputs` must be an integer >= 1; got 0.")
    start = _as_condition_array("start", start, k, degree)
    end = _as_condition_array("end", end, k, degree)
    try:
        waypoints = dict(waypoints or {})  # a mapping, or (index, values) pairs
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"`waypoints` must be a mapping {{knot index: [{k}] values}}; got "
            f"{type(waypoints).__name__}."
        ) from err
    q = knots.size - 1
    checked = {}
    for idx, val in waypoints.items():
        if isinstance(idx, bool) or not (isinstance(idx, int | np.integer) and 0 < idx < q):
            raise ValueError(
                f"`waypoints` keys must be interior knot indices in [1, {q - 1}]; got {idx!r}."
            )
        val = _float64(f"waypoints[{idx}]", val)
        if val.shape != (k,):
            raise ValueError(f"`waypoints[{idx}]` must have shape ({k},); got {val.shape}.")
        if np.any(np.isinf(val)):
            raise ValueError(
                f"`waypoints[{idx}]` must hold finite values or NaN (free); got {val.tolist()}."
            )
        checked[int(idx)] = val
    waypoints = checked

    d1 = degree + 1
    durations = np.diff(knots)
    alpha = float(max(1.0, durations.max()))
    taus = durations / alpha

    def row(piece, tau, order):
        r = np.zeros(q * d1)
        r[piece * d1 : (piece + 1) * d1] = monomial_derivative_basis(tau, degree, order, np)
        return r

    particular, bases, constraints, phys = [], [], [], []
    for ell in range(k):
        rows, rhs, pc = [], [], []
        for j, val in enumerate(start[ell]):
            if np.isfinite(val):
                rows.append(row(0, 0.0, j))
                rhs.append(alpha**j * val)
                pc.append((knots[0], j, val))
        for j, val in enumerate(end[ell]):
            if np.isfinite(val):
                rows.append(row(q - 1, taus[-1], j))
                rhs.append(alpha**j * val)
                pc.append((knots[-1], j, val))
        for idx in sorted(waypoints):
            val = float(waypoints[idx][ell])
            if np.isfinite(val):
                rows.append(row(idx, 0.0, 0))
                rhs.append(val)
                pc.append((knots[idx], 0, val))
        for i in range(q - 1):
            for j in range(continuity + 1):
                rows.append(row(i, taus[i], j) - row(i + 1, 0.0, j))
                rhs.append(0.0)
        a = np.asarray(rows).reshape(-1, q * d1)
        b = np.asarray(rhs)
        u, s, vt = np.linalg.svd(a)
        rank = int(np.sum(s > s[0] * max(a.shape) * np.finfo(float).eps)) if s.size else 0
        if rank < a.shape[0] and not np.allclose(a @ np.linalg.pinv(a) @ b, b, atol=1e-9):
            raise ValueError(
                f"The `start`, `end` and `waypoints` constraints of output {ell} are "
                f"inconsistent: no piecewise polynomial of `degree` {degree} with "
                f"`continuity` {continuity} meets them all."
            )
        particular.append(np.linalg.pinv(a) @ b)
        bases.append(vt[rank:].T.copy())
        constraints.append((a, b))
        phys.append(pc)
    return PolynomialSpace(
        knots=knots,
        degree=degree,
        continuity=continuity,
        alpha=alpha,
        particular=np.stack(particular),
        bases=tuple(bases),
        constraints=tuple(constraints),
        physical_constraints=tuple(phys),
    )


def coefficients(space: PolynomialSpace, lam: jax.Array) -> jax.Array:
    """Null-space weights λ [Σ m_ℓ] -> coefficients [k, q, d+1] (scaled local time).

    Integer weights are made float (the default float dtype)."""
    _check_space(space)
    lam = as_array("lam", lam)
    check_rank("lam", lam, 1)
    if lam.shape[0] != space.num_params:
        raise ValueError(
            f"`lam` must have shape ({space.num_params},) for this space; got {lam.shape}."
        )
    out, c = [], 0
    for ell, b in enumerate(space.bases):
        m = b.shape[1]
        p = (
            jnp.asarray(space.particular[ell], lam.dtype)
            + jnp.asarray(b, lam.dtype) @ lam[c : c + m]
        )
        out.append(p)
        c += m
    return jnp.stack(out).reshape(space.num_outputs, space.num_pieces, space.degree + 1)


def _locate(space: PolynomialSpace, t):
    t = np.asarray(t, dtype=np.float64)
    idx = np.clip(np.searchsorted(space.knots, t, side="right") - 1, 0, space.num_pieces - 1)
    tau = (t - space.knots[idx]) / space.alpha
    return idx, tau


def evaluate(space: PolynomialSpace, coeffs: jax.Array, t, max_order: int) -> jax.Array:
    """Derivatives 0..max_order of the trajectory at times ``t`` (physical units).

    Arguments:
      coeffs: [k, q, d+1] from :func:`coefficients`.
      t: [T] static, finite evaluation times (NumPy; the piece lookup is precomputed).
      max_order: highest derivative (an integer >= 0).

    Returns:
      [max_order+1, T, k] array ``y⁽ʲ⁾(t)``.
    """
    _check_space(space)
    coeffs = as_array("coeffs", coeffs)
    check_shape("coeffs", coeffs, (space.num_outputs, space.num_pieces, space.degree + 1))
    t = _times("t", t)
    max_order = check_nonnegative_int("max_order", max_order)
    idx, tau = _locate(space, t)
    gathered = coeffs[:, idx, :]  # [k, T, d+1]
    out = []
    for j in range(max_order + 1):
        basis = jnp.asarray(monomial_derivative_basis(tau, space.degree, j, np), coeffs.dtype)
        out.append(jnp.einsum("tl,ktl->tk", basis, gathered) * space.alpha ** (-j))
    return jnp.stack(out)


def constraint_residual(space: PolynomialSpace, lam: jax.Array) -> float:
    """Max |violation| of every equality constraint, evaluated in physical time.

    Boundary/waypoint values are checked with :func:`evaluate`; continuity of
    derivatives 0..r is checked by evaluating both adjacent pieces at each interior knot.
    """
    coeffs = np.asarray(coefficients(space, lam))
    worst = 0.0
    d = space.degree
    a = space.alpha
    for ell, pcs in enumerate(space.physical_constraints):
        for t, j, val in pcs:
            y = np.asarray(evaluate(space, jnp.asarray(coeffs), np.asarray([t]), j))[j, 0, ell]
            worst = max(worst, abs(y - val))
        for i in range(space.num_pieces - 1):
            tau_end = (space.knots[i + 1] - space.knots[i]) / a
            for j in range(space.continuity + 1):
                left = coeffs[ell, i] @ monomial_derivative_basis(tau_end, d, j, np)
                right = coeffs[ell, i + 1] @ monomial_derivative_basis(0.0, d, j, np)
                worst = max(worst, abs(left - right) * a ** (-j))
    return float(worst)


def snap_cost_matrix(space: PolynomialSpace, order: int = 4) -> np.ndarray:
    """Hessian ``Q`` [q·(d+1), q·(d+1)] of ``∫ (y⁽ᵒʳᵈᵉʳ⁾(t))² dt`` for one output
    (``order`` an integer >= 0)."""
    _check_space(space)
    order = check_nonnegative_int("order", order)
    d1 = space.degree + 1
    q = space.num_pieces
    a = space.alpha
    out = np.zeros((q * d1, q * d1))
    c = np.array([factorial(l) / factorial(l - order) if l >= order else 0.0 for l in range(d1)])
    for i in range(q):
        tau = (space.knots[i + 1] - space.knots[i]) / a
        blk = np.zeros((d1, d1))
        for l in range(order, d1):
            for m in range(order, d1):
                e = l + m - 2 * order + 1
                blk[l, m] = c[l] * c[m] * tau**e / e
        # y^(o)(t) = α^-o ỹ^(o)(τ), dt = α dτ
        out[i * d1 : (i + 1) * d1, i * d1 : (i + 1) * d1] = blk * a ** (1 - 2 * order)
    return out


def minimum_snap(space: PolynomialSpace, outputs=(0, 1, 2), order: int = 4) -> np.ndarray:
    """Minimum-snap weights (Mellinger & Kumar): minimises ``Σ_ℓ ∫ (y_ℓ⁽⁴⁾)² dt`` over λ
    for the listed outputs; the others keep λ_ℓ = 0 (the particular solution).

    ``outputs`` is a collection of integer output indices; indices the space does not have
    are ignored (the default suits the quadrotor's ``[x, y, z, ψ]``).

    Returns:
      [Σ m_ℓ] NumPy weights λ.
    """
    _check_space(space)
    outputs = _output_set(outputs)
    qmat = snap_cost_matrix(space, order)
    lam = []
    for ell, b in enumerate(space.bases):
        if ell in outputs and b.shape[1] > 0:
            h = b.T @ qmat @ b
            g = b.T @ qmat @ space.particular[ell]
            lam.append(np.linalg.lstsq(h, -g, rcond=None)[0])
        else:
            lam.append(np.zeros(b.shape[1]))
    return np.concatenate(lam)


def _output_set(outputs) -> frozenset[int]:
    """Output indices as a set of ints (a 1-D collection of integers)."""
    try:
        arr = None if isinstance(outputs, str) else np.asarray(outputs)
    except (TypeError, ValueError):
        arr = None
    if arr is None or (arr.size and (arr.ndim != 1 or arr.dtype.kind not in "iu")):
        raise ValueError(
            f"`outputs` must be a sequence of integer output indices; got {outputs!r}."
        )
    return frozenset(int(o) for o in arr.reshape(-1))


def fit_to_samples(space: PolynomialSpace, t, targets) -> np.ndarray:
    """Least-squares projection of a curve onto the space: argmin_λ Σ ‖y(t_s) − target_s‖².

    Arguments:
      t: [S] finite sample times; targets: [S, k] finite target values (positions / yaw).

    Returns:
      [Σ m_ℓ] NumPy weights λ (the constraints hold exactly by construction).
    """
    _check_space(space)
    t = _times("t", t)
    targets = _float64("targets", targets)
    if targets.shape != (t.size, space.num_outputs):
        raise ValueError(
            f"`targets` must have shape ({t.size}, {space.num_outputs}); got {targets.shape}."
        )
    if not np.all(np.isfinite(targets)):
        raise ValueError("`targets` must be finite.")
    idx, tau = _locate(space, t)
    d1 = space.degree + 1
    e = np.zeros((t.size, space.num_pieces * d1))
    basis = monomial_derivative_basis(tau, space.degree, 0, np)
    for s in range(t.size):
        e[s, idx[s] * d1 : (idx[s] + 1) * d1] = basis[s]
    lam = []
    for ell, b in enumerate(space.bases):
        resid = targets[:, ell] - e @ space.particular[ell]
        lam.append(np.linalg.lstsq(e @ b, resid, rcond=None)[0])
    return np.concatenate(lam)
