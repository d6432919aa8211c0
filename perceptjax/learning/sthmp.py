"""Tactile images and spatio-temporal hierarchical matching pursuit (ST-HMP) features.

Chapter 5, §2.1 and §2.3 of the spec (Madry, Bo, Kragic and Fox, ICRA 2014), with the
hyperparameters of §6 items 2–3.

Notation: electrode values ``e`` [3, 19] (fingers f = 1..3 × electrodes E1..E19, array
index k−1 for E_k); a tactile image ``I_t`` [7, 9] (rows tip → base; finger f occupies
columns 3(f−1)..3f−1); patches of p × p pixels (stride 1, DC removed) give a patch grid of
R' × C' = (7−p+1) × (9−p+1) signals of dimension H = p²; a dictionary ``D`` [H, M];
OMP codes with K non-zeros (:mod:`perceptjax.learning.sparse_coding`).

Spatial pooling (one frame). Level l of the spatial pyramid splits the R' × C' patch grid
into l × l cells (row boundaries ⌊i R'/l⌋, column boundaries ⌊i C'/l⌋, i = 0..l: sizes as
even as possible, larger cells last); cells are ordered by level, then row-major. Per cell
``F(C_s) = [max_{j∈C_s} |x_{j1}|, …, max_{j∈C_s} |x_{jM}|]``, and the frame vector
``x̂_t = [F(C_1), …, F(C_S)]`` [S, M] is L2-normalised as a whole (an all-zero frame stays
zero), S = Σ_l l².

Temporal pooling (one sequence of T_f frames). Level n splits the frames into n contiguous
parts of L = ⌊T_f/n⌋ frames, [qL, (q+1)L) for q < n−1 and the leftover to the last part,
[(n−1)L, T_f); cells are ordered by level, then in time. Per spatial cell s and temporal
cell τ: ``F(C_sτ) = max_{t∈τ} x̂_{t,s,:}`` [M] (x̂ ≥ 0 already). The descriptor is
``F_P`` [S, T, M], T = Σ_n n, flattened in C order: entry ``(s·T + τ)·M + m`` is spatial
cell s, temporal cell τ, atom m. With the defaults (3 × 3 patches, M = 100, spatial levels
1, 2, 3 → S = 14, temporal levels 1, 2, 4, 8, 16 → T = 31) that is 43 400 numbers.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import as_array, check_count, check_nonnegative_int
from perceptjax.learning import sparse_coding

NUM_FINGERS = 3
NUM_ELECTRODES = 19
IMAGE_SHAPE = (7, 3 * NUM_FINGERS)  # the concatenated tactile image [7, 9]

# The 7 × 3 per-finger grid of spec §2.1 (rows tip → base; columns left, centre, right),
# as zero-based electrode indices (E_k ↦ k − 1); −1 is V1 and −2 is V2, the two cells
# without an electrode.
ELECTRODE_GRID = np.array(
    [
        [6, 7, 8],  # E7  E8  E9   (tip)
        [0, 9, 10],  # E1  E10 E11
        [1, 16, 11],  # E2  E17 E12
        [2, -1, 12],  # E3  V1  E13
        [3, -2, 13],  # E4  V2  E14
        [4, 17, 14],  # E5  E18 E15
        [5, 18, 15],  # E6  E19 E16  (base)
    ],
    dtype=np.int32,
)
ELECTRODE_GRID.setflags(write=False)
# V1 = avg(E17, E18, E12, E2, E13, E3) and V2 = avg(E17, E18, E15, E5, E13, E3) (Fig. 5.2)
V1_ELECTRODES = (16, 17, 11, 1, 12, 2)
V2_ELECTRODES = (16, 17, 14, 4, 12, 2)


class STHMPConfig(NamedTuple):
    """ST-HMP hyperparameters (spec §6 item 2). A static jit argument, so the levels are
    tuples (hashable)."""

    patch: int = 3  # p: patches of p × p pixels, stride 1
    num_atoms: int = 100  # M: dictionary size
    sparsity: int = 4  # K: OMP non-zeros per patch
    spatial_levels: tuple = (1, 2, 3)  # l × l cells per level; S = Σ l²
    temporal_levels: tuple = (1, 2, 4, 8, 16)  # n parts per level; T = Σ n
    ksvd_iterations: int = 30
    max_patches: int = 100_000  # patches sampled for the dictionary


DEFAULT_CONFIG = STHMPConfig()


# ---------------------------------------------------------------------------------------
# tactile image


def tactile_image(electrodes: jax.Array) -> jax.Array:
    """The concatenated tactile image of spec §2.1.

    Arguments:
      electrodes: [..., 3, 19] electrode values (fingers × E1..E19, in order).
    Returns: [..., 7, 9]; finger f's 7 × 3 grid (:data:`ELECTRODE_GRID`, with V1 and V2
    the averages :data:`V1_ELECTRODES`, :data:`V2_ELECTRODES`) in columns 3f..3f+2
    (f = 0, 1, 2).
    """
    e = as_array("electrodes", electrodes)
    if e.ndim < 2 or e.shape[-2:] != (NUM_FINGERS, NUM_ELECTRODES):
        raise ValueError(
            f"`electrodes` must have shape (..., {NUM_FINGERS}, {NUM_ELECTRODES}); got {e.shape}."
        )
    v1 = jnp.mean(e[..., list(V1_ELECTRODES)], axis=-1, keepdims=True)
    v2 = jnp.mean(e[..., list(V2_ELECTRODES)], axis=-1, keepdims=True)
    extended = jnp.concatenate([e, v1, v2], axis=-1)  # [..., 3, 21]: E1..E19, V1, V2
    index = np.where(ELECTRODE_GRID >= 0, ELECTRODE_GRID, NUM_ELECTRODES - 1 - ELECTRODE_GRID)
    grid = extended[..., index]  # [..., 3 (finger), 7 (row), 3 (column)]
    grid = jnp.swapaxes(grid, -3, -2)  # [..., 7, 3 (finger), 3 (column)]
    return grid.reshape(*grid.shape[:-2], IMAGE_SHAPE[1])


# ---------------------------------------------------------------------------------------
# patches and pyramids


def extract_patches(image: jax.Array, patch: int) -> jax.Array:
    """All ``patch`` × ``patch`` patches of an image (stride 1), each minus its mean.

    Arguments:
      image: [..., R, C] image(s).
      patch: p, 1 ≤ p ≤ min(R, C) (static).
    Returns: [..., R−p+1, C−p+1, p²]; the patch at grid cell (i, j) flattened row-major,
    entry a·p + b = pixel (i+a, j+b), DC (patch mean) removed.
    """
    image = as_array("image", image)
    if image.ndim < 2:
        raise ValueError(f"`image` must have at least 2 dimensions; got shape {image.shape}.")
    p = check_count("patch", patch)
    R, C = image.shape[-2:]
    if p > min(R, C):
        raise ValueError(f"`patch` must be <= min(rows, cols)={min(R, C)}; got {p}.")
    rows, cols = R - p + 1, C - p + 1
    patches = jnp.stack(
        [image[..., a : a + rows, b : b + cols] for a in range(p) for b in range(p)], axis=-1
    )
    return patches - jnp.mean(patches, axis=-1, keepdims=True)


def _spatial_cells(rows: int, cols: int, levels) -> list[tuple[int, int, int, int]]:
    """(r0, r1, c0, c1) of every spatial cell, by level then row-major."""
    cells = []
    for level in levels:
        rb = [i * rows // level for i in range(level + 1)]
        cb = [i * cols // level for i in range(level + 1)]
        cells += [(rb[i], rb[i + 1], cb[j], cb[j + 1]) for i in range(level) for j in range(level)]
    return cells


def _temporal_cells(num_frames: int, levels) -> list[tuple[int, int]]:
    """(t0, t1) of every temporal cell, by level then in time (leftover to the last)."""
    cells = []
    for n in levels:
        length = num_frames // n
        cells += [(q * length, (q + 1) * length if q < n - 1 else num_frames) for q in range(n)]
    return cells


def _check_levels(name: str, levels) -> tuple[int, ...]:
    try:
        levels = tuple(levels)
    except TypeError as err:
        raise ValueError(f"`{name}` must be a sequence of integers >= 1; got {levels!r}.") from err
    if not levels:
        raise ValueError(f"`{name}` must not be empty.")
    for level in levels:
        if isinstance(level, bool) or not isinstance(level, int | np.integer) or level < 1:
            raise ValueError(f"`{name}` must hold integers >= 1; got {levels!r}.")
    return levels


def _check_config(config: STHMPConfig, image_shape) -> tuple[int, int]:
    """Validates ``config`` for images of ``image_shape``; returns the patch grid size."""
    if not isinstance(config, STHMPConfig):
        raise ValueError(f"`config` must be an STHMPConfig; got {type(config).__name__}.")
    p = check_count("patch", config.patch)
    check_count("num_atoms", config.num_atoms)
    check_count("sparsity", config.sparsity)
    if len(image_shape) != 2:
        raise ValueError(f"`image_shape` must be (rows, cols); got {tuple(image_shape)}.")
    R, C = (int(s) for s in image_shape)
    if p > min(R, C):
        raise ValueError(f"`patch` must be <= min(rows, cols)={min(R, C)}; got {p}.")
    rows, cols = R - p + 1, C - p + 1
    spatial = _check_levels("spatial_levels", config.spatial_levels)
    _check_levels("temporal_levels", config.temporal_levels)
    if max(spatial) > min(rows, cols):
        raise ValueError(
            f"`spatial_levels` must be <= the patch grid size min({rows}, {cols}) so that no "
            f"cell is empty; got {spatial}."
        )
    return rows, cols


def descriptor_size(config: STHMPConfig = DEFAULT_CONFIG, image_shape=IMAGE_SHAPE) -> int:
    """S·T·M, the ST-HMP descriptor length (S = Σ l², T = Σ n over the pyramids)."""
    _check_config(config, image_shape)
    S = sum(level * level for level in config.spatial_levels)
    T = sum(config.temporal_levels)
    return S * T * config.num_atoms


def _check_D(D, config: STHMPConfig) -> jax.Array:
    D = as_array("D", D)
    H = config.patch * config.patch
    if D.shape != (H, config.num_atoms):
        raise ValueError(
            f"`D` must have shape ({H}, {config.num_atoms}) (patch², num_atoms); got {D.shape}."
        )
    if config.sparsity > min(H, config.num_atoms):
        raise ValueError(
            f"`sparsity` must be <= min(patch², num_atoms)={min(H, config.num_atoms)}; "
            f"got {config.sparsity}."
        )
    return D


def _normalise(v: jax.Array) -> jax.Array:
    """v / ‖v‖ over all entries, 0 for v = 0."""
    norm = jnp.sqrt(jnp.sum(v * v))
    return v / jnp.where(norm > 0, norm, 1.0)


def _hmp_frames(D: jax.Array, frames: jax.Array, config: STHMPConfig) -> jax.Array:
    """HMP vectors of frames [..., R, C] -> [..., S, M] (no validation)."""
    D_T = D.T
    atom_sq = jnp.sum(D_T * D_T, axis=1)
    patches = extract_patches(frames, config.patch)  # [..., R', C', H]
    *lead, rows, cols, H = patches.shape
    flat = patches.reshape(-1, H)
    support, coef, _ = jax.vmap(
        lambda y: sparse_coding._omp_sparse(D_T, atom_sq, y, config.sparsity)
    )(flat)
    # |x| [P, M] as a sum of K one-hot rows (elementwise, so XLA fuses it into the pooling
    # maxima below instead of writing a scattered dense array)
    atoms = jnp.arange(config.num_atoms, dtype=support.dtype)
    codes = functools.reduce(
        jnp.add,
        [
            jnp.where(support[:, k, None] == atoms[None, :], jnp.abs(coef[:, k, None]), 0.0)
            for k in range(config.sparsity)
        ],
    )
    codes = codes.reshape(*lead, rows, cols, config.num_atoms)
    pooled = jnp.stack(
        [
            jnp.max(codes[..., r0:r1, c0:c1, :], axis=(-3, -2))
            for r0, r1, c0, c1 in _spatial_cells(rows, cols, config.spatial_levels)
        ],
        axis=-2,
    )  # [..., S, M]
    pooled = pooled.reshape(-1, *pooled.shape[-2:])
    return jax.vmap(_normalise)(pooled).reshape(*lead, *pooled.shape[-2:])


@functools.partial(jax.jit, static_argnames=("config",))
def hmp_frame(D: jax.Array, image: jax.Array, config: STHMPConfig = DEFAULT_CONFIG) -> jax.Array:
    """HMP of one frame: OMP codes of its DC-free patches, max-pooled |codes| over the
    spatial pyramid, L2-normalised over the whole frame (spec §2.3).

    Arguments:
      D: [p², M] dictionary with unit-norm columns.
      image: [R, C] tactile image (the spec's is [7, 9]).
      config: :class:`STHMPConfig` (static).
    Returns: [S, M] pooled codes (S spatial cells by level, then row-major); all zero for
    a frame without texture (constant or zero).
    """
    D = _check_D(D, config)
    image = as_array("image", image)
    if image.ndim != 2:
        raise ValueError(f"`image` must be a rank-2 array [rows, cols]; got shape {image.shape}.")
    _check_config(config, image.shape)
    return _hmp_frames(D, image, config)


def _temporal_pool(x: jax.Array, levels) -> jax.Array:
    """Temporal pyramid max-pooling of [T_f, S, M] -> [S, T, M]."""
    pooled = jnp.stack(
        [jnp.max(x[t0:t1], axis=0) for t0, t1 in _temporal_cells(x.shape[0], levels)], axis=1
    )
    return pooled


@functools.partial(jax.jit, static_argnames=("config",))
def sthmp(D: jax.Array, frames: jax.Array, config: STHMPConfig = DEFAULT_CONFIG) -> jax.Array:
    """The ST-HMP descriptor of one tactile sequence (spec §2.3).

    Vmap over grasps with ``jax.vmap(sthmp, in_axes=(None, 0, None))``, or use
    :func:`sthmp_batch`.

    Arguments:
      D: [p², M] dictionary with unit-norm columns.
      frames: [T_f, R, C] tactile images, T_f ≥ the largest temporal level.
      config: :class:`STHMPConfig` (static).
    Returns: [S·T·M], the [S, T, M] array F_P flattened in C order (spatial cell, then
    temporal cell, then atom; see the module docstring).
    """
    D = _check_D(D, config)
    frames = as_array("frames", frames)
    if frames.ndim != 3:
        raise ValueError(
            f"`frames` must be a rank-3 array [num_frames, rows, cols]; got shape {frames.shape}."
        )
    _check_config(config, frames.shape[1:])
    if frames.shape[0] < max(config.temporal_levels):
        raise ValueError(
            f"`frames` must hold at least max(temporal_levels)={max(config.temporal_levels)} "
            f"frames so that no temporal cell is empty; got {frames.shape[0]}."
        )
    x = _hmp_frames(D, frames, config)  # [T_f, S, M]
    return _temporal_pool(x, config.temporal_levels).reshape(-1)


@functools.partial(jax.jit, static_argnames=("config", "chunk_size"))
def sthmp_batch(
    D: jax.Array,
    sequences: jax.Array,
    config: STHMPConfig = DEFAULT_CONFIG,
    *,
    chunk_size: int = 8,
) -> jax.Array:
    """:func:`sthmp` of many grasps, vmapped over chunks of ``chunk_size`` sequences that
    run one after another (``lax.map``; the last chunk zero-padded), so memory stays
    bounded.

    Arguments:
      D: [p², M] dictionary.
      sequences: [N, T_f, R, C] tactile sequences.
      config: :class:`STHMPConfig` (static).
      chunk_size: sequences per vmapped chunk (static).
    Returns: [N, S·T·M] descriptors (a JAX array).
    """
    sequences = as_array("sequences", sequences)
    if sequences.ndim != 4:
        raise ValueError(
            "`sequences` must be a rank-4 array [num_grasps, num_frames, rows, cols]; "
            f"got shape {sequences.shape}."
        )
    chunk_size = check_count("chunk_size", chunk_size)
    size = descriptor_size(config, sequences.shape[2:])
    if sequences.shape[0] == 0:
        return jnp.zeros((0, size), jnp.result_type(D, sequences))
    return sparse_coding._chunked_vmap(lambda f: sthmp(D, f, config), sequences, chunk_size)


# ---------------------------------------------------------------------------------------
# dictionary


def fit_dictionary(
    key: jax.Array,
    sequences,
    config: STHMPConfig = DEFAULT_CONFIG,
    *,
    min_patch_norm: float | None = None,
    chunk_size: int = 1024,
) -> sparse_coding.KSVDResult:
    """Learns the ST-HMP dictionary from tactile sequences by K-SVD (spec §2.2, §6.2).

    Every DC-free patch of every frame is a candidate. Patches with ‖patch‖ ≤
    ``min_patch_norm`` are dropped before sampling — by default 10⁻⁶ × the largest patch
    norm, i.e. only numerically flat patches (the zero frames before contact, uniform
    pressure). This is our choice: such patches carry no shape, OMP codes them as zero
    whatever the dictionary, and with many no-contact frames they would otherwise fill the
    sample. (The ST-HMP reference code was not available to check what it does.) Of the
    rest, ``config.max_patches`` are drawn uniformly without replacement (all of them if
    fewer) and :func:`~perceptjax.learning.sparse_coding.ksvd` runs
    ``config.ksvd_iterations`` iterations on them. Fit on training data only (refit per
    cross-validation fold, spec §6.5); this function sees only what it is given.

    Arguments:
      key: PRNG key (patch sample and initial dictionary).
      sequences: [N_grasps, T_f, R, C] tactile sequences (host or device array).
      config: :class:`STHMPConfig`.
      min_patch_norm: drop threshold (absolute), or None for the default above.
      chunk_size: patches per vmapped OMP chunk.
    Returns: :class:`~perceptjax.learning.sparse_coding.KSVDResult` (dictionary [p², M],
    rmse [ksvd_iterations + 1]).
    """
    seq = np.asarray(sequences)
    if seq.ndim != 4:
        raise ValueError(
            "`sequences` must be a rank-4 array [num_grasps, num_frames, rows, cols]; "
            f"got shape {seq.shape}."
        )
    if seq.dtype.kind not in "biuf":
        raise ValueError(f"`sequences` must hold real numbers; got dtype {seq.dtype}.")
    if seq.dtype.kind != "f":
        seq = seq.astype(np.result_type(float))
    _check_config(config, seq.shape[2:])
    check_nonnegative_int("ksvd_iterations", config.ksvd_iterations)
    max_patches = check_count("max_patches", config.max_patches)
    p = config.patch
    frames = seq.reshape(-1, *seq.shape[2:])
    # DC-free patch norms of every frame, a block of frames at a time (bounded memory)
    norms = (
        np.concatenate(
            [
                np.linalg.norm(
                    np.asarray(extract_patches(frames[i : i + 8192], p)), axis=-1
                ).ravel()
                for i in range(0, frames.shape[0], 8192)
            ]
        )
        if frames.shape[0]
        else np.zeros(0)
    )
    largest = float(norms.max()) if norms.size else 0.0
    threshold = 1e-6 * largest if min_patch_norm is None else float(min_patch_norm)
    candidates = np.flatnonzero(norms > threshold)
    if candidates.size < config.num_atoms:
        raise ValueError(
            f"`sequences` hold {candidates.size} patches with norm > {threshold:.3g}; at least "
            f"`num_atoms`={config.num_atoms} are needed to learn the dictionary."
        )
    key_sample, key_ksvd = jax.random.split(key)
    if candidates.size > max_patches:
        pick = np.asarray(
            jax.random.choice(key_sample, candidates.size, (max_patches,), replace=False)
        )
        candidates = np.sort(candidates[pick])
    rows, cols = seq.shape[2] - p + 1, seq.shape[3] - p + 1
    frame, cell = np.divmod(candidates, rows * cols)
    r, c = np.divmod(cell, cols)
    windows = np.stack(
        [frames[frame, r + a, c + b] for a in range(p) for b in range(p)], axis=-1
    )  # [n, p²]
    Y = windows - windows.mean(axis=-1, keepdims=True)
    return sparse_coding.ksvd(
        key_ksvd,
        jnp.asarray(Y),
        config.num_atoms,
        config.sparsity,
        config.ksvd_iterations,
        chunk_size=chunk_size,
    )
