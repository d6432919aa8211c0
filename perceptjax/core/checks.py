"""Trace-time argument checks that raise ``ValueError`` naming the argument.

All checks read only static shapes, so they cost nothing at run time and fire while
``jit`` traces a function.
"""

from collections.abc import Sequence

import numpy as np


def check_shape(name: str, x, expected: Sequence[int | None]) -> None:
    """Raises ``ValueError`` unless ``x.shape`` matches ``expected`` (``None`` = any size)."""
    shape = tuple(np.shape(x))
    expected = tuple(expected)
    ok = len(shape) == len(expected) and all(
        e is None or int(e) == s for s, e in zip(shape, expected, strict=False)
    )
    if not ok:
        pretty = "(" + ", ".join("*" if e is None else str(e) for e in expected) + ")"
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
