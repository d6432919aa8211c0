"""Trace-time argument checks that raise ``ValueError`` naming the argument.

All checks read only static shapes, so they cost nothing at run time and fire while
``jit`` traces a function.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated

import numpy as np


def check_shape(name: str, x, expected: Sequence[int | None]) -> None:
    """Raises ``ValueError`` unless ``x.shape`` matches ``expected`` (``None`` = any size)."""
    shape = tuple(np.shape(x))
    expected = tuple(expected)
    ok = len(shape) == len(expected) and all(
        e is None or int(e) == s for s, e in zip(shape, expected, strict=False)
    )
    if not ok:
        pretty = "(" + ", ".join("*" if e is None else str(e) for e in expected)
        pretty += ",)" if len(expected) == 1 else ")"
        raise ValueError(f"`{name}` must have shape {pretty}; got shape {shape}.")


def check_rank(name: str, x, rank: int) -> None:
    """Raises ``ValueError`` unless ``x`` has ``rank`` dimensions."""
    if np.ndim(x) != rank:
        raise ValueError(f"`{name}` must be a rank-{rank} array; got shape {tuple(np.shape(x))}.")


def check_index_set(name: str, indices, size: int) -> np.ndarray:
    """Validates a static set of state indices in ``[0, size)`` and returns it as an array."""
    try:
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`{name}` must be a sequence of integers; got {indices!r}.") from err
    if idx.size == 0:
        raise ValueError(f"`{name}` must not be empty.")
    if np.any(idx < 0) or np.any(idx >= size):
        raise ValueError(
            f"`{name}` must hold indices in [0, {size}) for a state of dimension {size}; "
            f"got {idx.tolist()}."
        )
    if len(np.unique(idx)) != idx.size:
        raise ValueError(f"`{name}` must not repeat indices; got {idx.tolist()}.")
    return idx


def check_nonnegative_int(name: str, value) -> int:
    """Raises ``ValueError`` unless ``value`` is a (Python) integer >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ValueError(f"`{name}` must be an integer >= 0; got {value!r}.")
    return int(value)


def leading_size(name: str, tree, axis: str = "leading") -> int:
    """The shared leading size of every leaf of the pytree ``tree``; ``ValueError`` naming
    ``name`` (and the ``axis`` it calls that dimension) if there is no leaf, a scalar leaf,
    or two sizes."""
    import jax

    leaves = jax.tree_util.tree_leaves(tree)
    if not leaves:
        raise ValueError(f"`{name}` must be a pytree with at least one array leaf.")
    sizes = {np.shape(x)[0] if np.ndim(x) > 0 else None for x in leaves}
    if len(sizes) != 1 or None in sizes:
        raise ValueError(
            f"`{name}` leaves must share a leading {axis} axis; got leading sizes "
            f"{sorted(str(s) for s in sizes)}."
        )
    return int(sizes.pop())


def check_count(name: str, value) -> int:
    """Raises ``ValueError`` unless ``value`` is a (Python) integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"`{name}` must be an integer >= 1; got {value!r}.")
    return int(value)


def call_named(name: str, fn, *args):
    """``fn(*args)`` for a user-supplied function argument ``name``: not callable is a
    ``TypeError``, and a failure inside ``fn`` (e.g. a model written for another state
    size) is re-raised as a ``ValueError`` naming ``name`` and the argument shapes."""
    if not callable(fn):
        raise TypeError(f"`{name}` must be callable; got {fn!r}.")
    try:
        return fn(*args)
    except (TypeError, ValueError, IndexError) as err:
        shapes = ", ".join(str(tuple(np.shape(a))) for a in args)
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(
            f"`{name}` raised {type(err).__name__} when called with arguments of shapes "
            f"{shapes}: {first}"
        ) from err


def check_positive(name: str, value) -> float:
    """Raises ``ValueError`` unless ``value`` is a finite number > 0."""
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`{name}` must be a positive number; got {value!r}.") from err
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"`{name}` must be a positive number; got {value!r}.")
    return v


def check_at_least(cfg, keys: Sequence[str], low: int) -> None:
    """Raises ``ValueError`` naming the first field of ``cfg`` (a config object) among
    ``keys`` whose value is below ``low``."""
    for key in keys:
        if getattr(cfg, key) < low:
            raise ValueError(f"`{key}` must be >= {low}; got {getattr(cfg, key)}.")


@dataclass(frozen=True)
class Range:
    """A numeric range for config fields, read by :func:`perceptjax.io.parse_config`.

    Use it in a field's annotation, ``Annotated[int, Range(ge=1)]`` (or one of the aliases
    :data:`Count`, :data:`NonNegInt`, :data:`Positive`, :data:`NonNegative`,
    :data:`Fraction`, :data:`Real`); ``Range()`` states that any finite value is valid.
    Floats are always required to be finite unless ``finite=False``.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    finite: bool = True

    def describe(self) -> str:
        """``">= 1"``, ``"> 0"``, ``"in [0, 1]"``, ``"finite"`` …"""
        lo = (
            ("[", self.ge)
            if self.ge is not None
            else ("(", self.gt)
            if self.gt is not None
            else None
        )
        hi = (
            (self.le, "]")
            if self.le is not None
            else (self.lt, ")")
            if self.lt is not None
            else None
        )
        if lo and hi:
            return f"in {lo[0]}{_num(lo[1])}, {_num(hi[0])}{hi[1]}"
        if lo:
            return f"{'>=' if lo[0] == '[' else '>'} {_num(lo[1])}"
        if hi:
            return f"{'<=' if hi[1] == ']' else '<'} {_num(hi[0])}"
        return "finite" if self.finite else "any number"

    def contains(self, value) -> bool:
        if isinstance(value, int | np.integer):  # exact, also beyond the float range
            v = int(value)
        else:
            v = float(value)

        if isinstance(v, float) and (np.isnan(v) or (self.finite and not np.isfinite(v))):
            return False
        return not (
            (self.ge is not None and v < self.ge)
            or (self.gt is not None and v <= self.gt)
            or (self.le is not None and v > self.le)
            or (self.lt is not None and v >= self.lt)
        )


def _num(x) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


#: an integer >= 1 (runs, samples, iterations, sizes)
Count = Annotated[int, Range(ge=1)]
#: an integer >= 0 (seeds, optional counts where 0 skips a stage)
NonNegInt = Annotated[int, Range(ge=0)]
#: a finite number > 0 (noise levels, step sizes, durations)
Positive = Annotated[float, Range(gt=0)]
#: a finite number >= 0
NonNegative = Annotated[float, Range(ge=0)]
#: a number in [0, 1] (probabilities, fractions)
Fraction = Annotated[float, Range(ge=0, le=1)]
#: any finite number (offsets, signed margins)
Real = Annotated[float, Range()]


def is_concrete(x) -> bool:
    """Whether ``x`` holds values now (not a tracer inside ``jit`` / ``vmap`` / ``grad``)."""
    import jax

    return not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(x))


def check_finite(name: str, x) -> None:
    """Raises ``ValueError`` if a concrete array ``x`` holds NaN or ±inf (tracers pass)."""
    if x is None or not is_concrete(x):
        return
    a = np.asarray(x)
    if a.dtype.kind in "fc" and not np.all(np.isfinite(a)):
        bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
        raise ValueError(f"`{name}` must be finite; got {bad} NaN or infinite entries.")


def check_covariance(name: str, cov, size: int | None = None, definite: bool = False) -> None:
    """Raises ``ValueError`` unless a concrete ``cov`` is a finite, symmetric, positive
    semidefinite (``definite=True``: positive definite) ``[size, size]`` matrix.

    Tracers (inside ``jit``) are checked for shape only; use the filters' ``checked`` mode
    for values computed inside a compiled loop. Tolerances scale with the dtype's
    precision and the matrix's magnitude.
    """
    shape = tuple(np.shape(cov))
    if len(shape) != 2 or shape[0] != shape[1] or (size is not None and shape[0] != size):
        want = f"({size}, {size})" if size is not None else "(n, n)"
        raise ValueError(f"`{name}` must be a square covariance of shape {want}; got {shape}.")
    if not is_concrete(cov):
        return
    a = np.asarray(cov)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"`{name}` must be a real matrix; got dtype {a.dtype}.")
    a = a.astype(np.float64 if a.dtype.itemsize >= 8 else np.float32)
    check_finite(name, a)
    if a.size == 0:
        return
    eps = float(np.finfo(a.dtype).eps)
    scale = max(float(np.max(np.abs(a))), np.finfo(a.dtype).tiny)
    asym = float(np.max(np.abs(a - a.T)))
    if asym > 1e3 * eps * scale:
        raise ValueError(
            f"`{name}` must be symmetric; got max |C - Cᵀ| = {asym:.3g} (max |C| = {scale:.3g})."
        )
    low = float(np.linalg.eigvalsh(0.5 * (a + a.T)).min())
    tol = 1e3 * eps * scale * a.shape[0]
    if definite and low <= tol:
        raise ValueError(f"`{name}` must be positive definite; got smallest eigenvalue {low:.3g}.")
    if low < -tol:
        raise ValueError(
            f"`{name}` must be positive semidefinite; got smallest eigenvalue {low:.3g}."
        )


def as_array(name: str, x):
    """``x`` as a JAX array of real numbers (integers and booleans become the default float
    dtype), or ``TypeError`` naming the argument for strings, objects, complex values,
    ``None`` and ragged lists. Tracers pass through with a dtype check."""
    import jax
    import jax.numpy as jnp

    if isinstance(x, jax.Array):
        kind = np.dtype(x.dtype).kind
        if kind not in "biuf":
            raise TypeError(f"`{name}` must be an array of real numbers; got dtype {x.dtype}.")
        return x if kind == "f" else x.astype(jnp.result_type(float))
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as err:
        raise TypeError(f"`{name}` must be an array of real numbers; got {_short(x)}.") from err
    if a.dtype.kind not in "biuf":
        raise TypeError(f"`{name}` must be an array of real numbers; got {_short(x)}.")
    if a.dtype.kind != "f":
        return jnp.asarray(a, dtype=jnp.result_type(float))
    return jnp.asarray(a)


def _short(x) -> str:
    text = repr(x)
    return text if len(text) <= 60 else text[:57] + "..."
