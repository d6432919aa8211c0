"""Sparse coding by orthogonal matching pursuit (OMP) and dictionary learning by K-SVD.

Chapter 5, §2.2 of the spec (Aharon, Elad and Bruckstein 2006; Rubinstein, Zibulevsky and
Elad 2008, "Efficient implementation of the K-SVD algorithm using batch OMP").

Notation: a dictionary ``D`` [H, M] of M unit-norm atoms ``d_m`` (its columns) for signals
of dimension H; a signal ``y`` [H]; a code ``x`` [M] with at most ``K`` (``sparsity``)
non-zeros; a batch of N signals is stored row-wise, ``Y`` [N, H], with codes ``X`` [N, M]
and residual ``E = Y − X Dᵀ`` [N, H]. The problem is

    min_{D, X} ‖Y − X Dᵀ‖²_F   s.t.  ‖d_m‖₂ = 1,  ‖x_i‖₀ ≤ K.

OMP (one signal, K greedy steps; r = y, S = ∅)::

    j* = argmax_{j ∉ S} |d_jᵀ r|,   S ← S ∪ {j*},
    x_S = (D_Sᵀ D_S)⁻¹ D_Sᵀ y,      r = y − D_S x_S.

The normal equations ``(D_Sᵀ D_S) x_S = D_Sᵀ y`` are solved through a K × K Cholesky
factor ``L`` of the Gram matrix, grown by one row per step together with the orthonormal
rows ``Q = L⁻¹ D_Sᵀ`` [K, H] (Gram–Schmidt): for the new atom ``d_j``, ``w = Q d_j`` is
the new row of L, the pivot is ``√(‖d_j‖² − ‖w‖²)``, ``q = (d_j − wᵀQ) / pivot``, the
forward solve ``L z = D_Sᵀ y`` gains ``z_k = qᵀ y`` and the residual is
``r ← r − (qᵀ r) q``; after the K steps one back substitution ``Lᵀ x_S = z`` gives the
coefficients. Everything is stored at the full K × K (K × H) size, so the loop is a
``lax.fori_loop`` of K steps whatever the support size: rows not filled hold the
identity (zeros in Q) with a zero right-hand side, so their coefficients are exactly
zero. A step adds no atom (and every later step neither) when the best correlation is at
round-off, ``(d_jᵀ r)² ≤ ε ‖y‖²`` (the signal is explained; an all-zero y gives an
all-zero code), or when the pivot² is ``≤ ε ‖d_j‖²`` (the atom is linearly dependent on
the selected ones) — scikit-learn's ``orthogonal_mp`` stops early in the same two cases.
An atom is never selected twice (selected atoms are masked out of the argmax). The
solves are plain XLA operations (no LAPACK call), so the OMP vmaps into large vectorised
batches: see :func:`perceptjax.core.linalg.small_spd_solve` for why batched LAPACK calls
are avoided on the CPU.

K-SVD alternates OMP coding of all N signals with an atom-by-atom dictionary update (a
sequential ``lax.fori_loop`` over m). With ``ω_m = {i : X_im ≠ 0}`` and
``E_m = (Y − Σ_{j≠m} x_j d_jᵀ)`` restricted to the rows ω_m, the update is the best rank-1
approximation ``E_m ≈ v d_mᵀ`` with ``‖d_m‖ = 1``; here it is approximated by
``power_iterations`` alternating steps started from the current (d_m, x_m)::

    d_m ← E_mᵀ v / ‖E_mᵀ v‖,   v ← E_m d_m         (v = x_m on ω_m, 0 elsewhere)

(one step is the "approximate K-SVD" of Rubinstein et al.; each step is an exact block-
coordinate minimisation, so the error never increases). ``E_m`` is never formed: the
residual ``E`` is kept for all N signals (stored transposed, [H, N]) and updated by the
rank-2 change ``E ← E + x_m^old d_m^oldᵀ − x_m^new d_m^newᵀ``, the restriction to ω_m being
a mask over all N rows (no gather, static shapes). An atom with ω_m = ∅ is reset to the
normalised worst-reconstructed signal (largest ‖E_i‖; each signal is used at most once per
sweep, so two dead atoms do not get the same replacement).

Departure from plain K-SVD (``monotone=True``, the default): after re-coding, each signal
keeps its previous code where that code, re-evaluated with the updated dictionary,
reconstructs it better than the new OMP code. Both satisfy ‖x_i‖₀ ≤ K, so
this is still a descent step of the same objective, and the reconstruction RMSE is then
non-increasing across iterations by construction (plain OMP re-coding is greedy and can,
rarely, increase it).
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from perceptjax.core.checks import as_array, check_count, check_nonnegative_int, check_rank


class OMPResult(NamedTuple):
    """Codes of one signal (or, from :func:`omp_batch`, of N signals: a leading N axis)."""

    codes: jax.Array  # [M] dense code x, at most K non-zeros
    support: jax.Array  # [K] int32 selected atoms in selection order, −1 for unused steps


class KSVDResult(NamedTuple):
    """A learned dictionary and its reconstruction error history."""

    dictionary: jax.Array  # [H, M] unit-norm atoms (columns)
    # [iterations + 1] RMSE √(‖Y − X Dᵀ‖²_F / (N H)) of the codes of each dictionary:
    # rmse[0] for the initial dictionary's OMP codes, rmse[t] after iteration t (atom
    # sweep, then re-coding with the new dictionary).
    rmse: jax.Array


# ---------------------------------------------------------------------------------------
# validation (trace time: shapes and Python integers only)


def _check_dictionary(D) -> jax.Array:
    D = as_array("D", D)
    check_rank("D", D, 2)
    if D.shape[0] < 1 or D.shape[1] < 1:
        raise ValueError(f"`D` must have at least one row and one atom; got shape {D.shape}.")
    return D


def _check_sparsity(sparsity, H: int, M: int) -> int:
    if isinstance(sparsity, bool) or not isinstance(sparsity, int | np.integer) or sparsity < 1:
        raise ValueError(f"`sparsity` must be an integer >= 1; got {sparsity!r}.")
    if sparsity > H:
        raise ValueError(
            f"`sparsity` must be <= the signal dimension H={H}; got {sparsity} "
            "(more atoms than dimensions are linearly dependent)."
        )
    if sparsity > M:
        raise ValueError(f"`sparsity` must be <= the number of atoms M={M}; got {sparsity}.")
    return int(sparsity)


# ---------------------------------------------------------------------------------------
# OMP core (one signal; vmapped for batches)


def _back_substitute(L: jax.Array, z: jax.Array) -> jax.Array:
    """Solves ``Lᵀ x = z`` for a lower-triangular [K, K] ``L``: a ``fori_loop`` from the
    last row up, ``x_i = (z_i − Σ_{j>i} L_ji x_j) / L_ii`` (entries ≤ i of x are still zero,
    so the sum is the full column product)."""
    K = z.shape[0]

    def row(n, x):
        i = K - 1 - n
        return x.at[i].set((z[i] - L[:, i] @ x) / L[i, i])

    return lax.fori_loop(0, K, row, jnp.zeros_like(z))


def _omp_sparse(D_T: jax.Array, atom_sq: jax.Array, y: jax.Array, K: int):
    """OMP of one signal ``y`` [H] on the atoms ``D_T`` [M, H] (rows) with squared norms
    ``atom_sq`` [M] -> (support [K] int32 with −1 for unused steps, coefficients [K],
    residual [H])."""
    M, H = D_T.shape
    dtype = jnp.result_type(D_T.dtype, y.dtype)
    eps = jnp.finfo(dtype).eps
    y = y.astype(dtype)
    yy = y @ y
    eye = jnp.eye(K, dtype=dtype)

    def step(k, carry):
        support, L, z, Q, atoms, used, done, r = carry
        c = D_T @ r  # Dᵀ r [M]
        j = jnp.argmax(jnp.where(used, -jnp.inf, jnp.abs(c)))
        d_j = D_T[j]
        # Q = L⁻¹ D_S (orthonormal rows spanning the selected atoms; zero rows unfilled),
        # so w = L⁻¹ D_Sᵀ d_j = Q d_j is the new row of the Cholesky factor
        w = Q @ d_j  # [K], zero on unfilled slots
        pivot_sq = atom_sq[j] - w @ w
        accept = (~done) & (c[j] * c[j] > eps * yy) & (pivot_sq > eps * atom_sq[j])
        pivot = jnp.sqrt(jnp.maximum(pivot_sq, eps))
        q = jnp.where(accept, (d_j - w @ Q) / pivot, 0.0)
        L = L.at[k].set(jnp.where(accept, w + pivot * eye[k], eye[k]))
        # forward part of the normal-equation solve, grown by one entry: L z = D_Sᵀ y
        z = z.at[k].set(q @ y)
        Q = Q.at[k].set(q)
        atoms = atoms.at[k].set(jnp.where(accept, d_j, 0.0))
        support = support.at[k].set(jnp.where(accept, j, -1).astype(jnp.int32))
        used = used.at[j].set(used[j] | accept)
        r = r - (q @ r) * q  # y minus its projection on the selected atoms
        return support, L, z, Q, atoms, used, ~accept, r

    carry = (
        jnp.full((K,), -1, jnp.int32),
        eye,
        jnp.zeros((K,), dtype),
        jnp.zeros((K, H), dtype),
        jnp.zeros((K, H), dtype),
        jnp.zeros((M,), bool),
        jnp.asarray(False),
        y,
    )
    support, L, z, _, atoms, _, _, _ = lax.fori_loop(0, K, step, carry)
    coef = _back_substitute(L, z)  # x_S: Lᵀ x_S = z
    return support, coef, y - coef @ atoms


def _dense_codes(support: jax.Array, coef: jax.Array, M: int) -> jax.Array:
    """Scatters (support [K], coefficients [K]) into a dense code [M]."""
    idx = jnp.where(support >= 0, support, M)
    return jnp.zeros((M,), coef.dtype).at[idx].add(coef, mode="drop")


def _prepare(D: jax.Array):
    D_T = D.T
    return D_T, jnp.sum(D_T * D_T, axis=1)


@functools.partial(jax.jit, static_argnames=("sparsity", "return_support"))
def omp(D: jax.Array, y: jax.Array, sparsity: int, *, return_support: bool = False):
    """Orthogonal matching pursuit of one signal (spec §2.2, step 1).

    Batch with ``jax.vmap(omp, in_axes=(None, 0, None))`` or use :func:`omp_batch`.

    Arguments:
      D: [H, M] dictionary with unit-norm columns (the argmax ranks ``|d_jᵀ r|``, which
        is the OMP rule only for unit-norm atoms).
      y: [H] signal.
      sparsity: K, the number of OMP steps, 1 ≤ K ≤ min(H, M) (static).
      return_support: also return the selected atoms.
    Returns: the code x [M] (at most K non-zeros), or with ``return_support`` an
    :class:`OMPResult` (codes [M], support [K] in selection order, −1 for steps that
    added no atom).
    """
    D = _check_dictionary(D)
    y = as_array("y", y)
    check_rank("y", y, 1)
    H, M = D.shape
    if y.shape[0] != H:
        raise ValueError(
            f"`y` must have shape ({H},) to match `D` of shape {D.shape}; got {y.shape}."
        )
    K = _check_sparsity(sparsity, H, M)
    D_T, atom_sq = _prepare(D)
    support, coef, _ = _omp_sparse(D_T, atom_sq, y, K)
    codes = _dense_codes(support, coef, M)
    return OMPResult(codes, support) if return_support else codes


def _chunked_vmap(fn, xs, chunk_size: int):
    """``jax.vmap(fn)(xs)`` computed ``chunk_size`` rows at a time (``lax.map`` over
    chunks), so intermediates stay O(chunk_size). The leading axis of the pytree ``xs`` is
    zero-padded to a multiple of the chunk (one compiled copy of ``fn``, no separate
    remainder) and the padding is cut off the outputs."""
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    chunk = max(1, min(chunk_size, n))
    num_chunks = -(-n // chunk)
    pad = num_chunks * chunk - n

    def split(x):
        x = jnp.concatenate([x, jnp.zeros((pad, *x.shape[1:]), x.dtype)]) if pad else x
        return x.reshape(num_chunks, chunk, *x.shape[1:])

    out = lax.map(jax.vmap(fn), jax.tree.map(split, xs))
    return jax.tree.map(lambda y: y.reshape(num_chunks * chunk, *y.shape[2:])[:n], out)


def _omp_sparse_batch(D_T, atom_sq, Y, K: int, chunk_size: int):
    """OMP of the rows of ``Y`` [N, H] in vmapped chunks of ``chunk_size``
    -> (support [N, K], coefficients [N, K], residuals [N, H])."""
    return _chunked_vmap(lambda y: _omp_sparse(D_T, atom_sq, y, K), Y, chunk_size)


@functools.partial(jax.jit, static_argnames=("sparsity", "chunk_size", "return_support"))
def omp_batch(
    D: jax.Array,
    Y: jax.Array,
    sparsity: int,
    *,
    chunk_size: int = 1024,
    return_support: bool = False,
):
    """:func:`omp` of every row of ``Y``, vmapped over chunks of ``chunk_size`` signals
    that run one after another (``lax.map``), so memory stays O(chunk_size · M).

    Arguments:
      D: [H, M] dictionary with unit-norm columns.
      Y: [N, H] signals (rows).
      sparsity: K, 1 ≤ K ≤ min(H, M) (static).
      chunk_size: signals per vmapped chunk (static).
      return_support: also return the selected atoms.
    Returns: codes X [N, M], or an :class:`OMPResult` (codes [N, M], support [N, K]).
    """
    D = _check_dictionary(D)
    Y = as_array("Y", Y)
    check_rank("Y", Y, 2)
    H, M = D.shape
    if Y.shape[1] != H:
        raise ValueError(
            f"`Y` must have shape (N, {H}) to match `D` of shape {D.shape}; got {Y.shape}."
        )
    K = _check_sparsity(sparsity, H, M)
    chunk_size = check_count("chunk_size", chunk_size)
    dtype = jnp.result_type(D.dtype, Y.dtype)
    if Y.shape[0] == 0:
        codes = jnp.zeros((0, M), dtype)
        return OMPResult(codes, jnp.zeros((0, K), jnp.int32)) if return_support else codes
    D_T, atom_sq = _prepare(D)
    support, coef, _ = _omp_sparse_batch(D_T, atom_sq, Y, K, chunk_size)
    codes = jax.vmap(_dense_codes, in_axes=(0, 0, None))(support, coef, M)
    return OMPResult(codes, support) if return_support else codes


# ---------------------------------------------------------------------------------------
# K-SVD


def _reconstruct_T(D_T: jax.Array, support: jax.Array, coef: jax.Array) -> jax.Array:
    """``X Dᵀ`` transposed, [H, N], from sparse codes (support, coef) [K, N]."""
    atoms = jnp.take(D_T, jnp.maximum(support, 0), axis=0)  # [K, N, H]
    return jnp.einsum("kn,knh->hn", coef, atoms)


def _rmse(E_T: jax.Array) -> jax.Array:
    return jnp.sqrt(jnp.mean(E_T * E_T))


def _atom_sweep(D_T, support, coef, E_T, Y_T, power_iterations: int):
    """One K-SVD dictionary update: atoms m = 0..M−1 in sequence (``lax.fori_loop``).

    D_T [M, H] atoms (rows); support, coef [K, N] sparse codes; E_T [H, N] = (Y − X Dᵀ)ᵀ.
    """
    M = D_T.shape[0]
    N = E_T.shape[1]
    dtype = E_T.dtype
    tiny = jnp.finfo(dtype).tiny

    def update_atom(m, carry):
        D_T, coef, E_T, taken = carry
        d_old = D_T[m]  # [H]
        hit = support == m  # [K, N]; at most one hit per column (no atom twice)
        # the row X_{m,:} [N]; a sum of K rows (a reduction over the short leading axis
        # was ~50x slower on the CPU)
        x_old = functools.reduce(
            jnp.add, [jnp.where(hit[k], coef[k], 0.0) for k in range(support.shape[0])]
        )
        mask = x_old != 0  # ω_m
        unused = ~jnp.any(mask)

        def rank_one(_):
            # alternating (power) steps on E_m = E + x_old d_oldᵀ restricted to ω_m
            def power_step(_, dv):
                d, v = dv
                g = E_T @ v + d_old * (x_old @ v)  # E_mᵀ v [H]
                norm = jnp.sqrt(g @ g)
                d = jnp.where(norm > tiny, g / jnp.maximum(norm, tiny), d)
                v = jnp.where(mask, d @ E_T + x_old * (d_old @ d), 0.0)  # E_m d on ω_m
                return d, v

            d, v = lax.fori_loop(0, power_iterations, power_step, (d_old, x_old))
            return d, v, taken

        def reset(_):
            err = jnp.where(taken, -1.0, jnp.sum(E_T * E_T, axis=0))
            i = jnp.argmax(err)
            y = Y_T[:, i]
            norm = jnp.sqrt(y @ y)
            d = jnp.where(norm > tiny, y / jnp.maximum(norm, tiny), d_old)
            return d, jnp.zeros((N,), dtype), taken.at[i].set(True)

        d_new, x_new, taken = lax.cond(unused, reset, rank_one, None)
        # E ← E + x_old d_oldᵀ − x_new d_newᵀ, as one [H, 2] @ [2, N] product (written as
        # two broadcast outer products it ran ~4x slower on the CPU)
        E_T = E_T + jnp.stack([d_old, -d_new], axis=1) @ jnp.stack([x_old, x_new], axis=0)
        coef = jnp.where(hit, x_new[None, :], coef)
        D_T = D_T.at[m].set(d_new)
        return D_T, coef, E_T, taken

    carry = (D_T, coef, E_T, jnp.zeros((N,), bool))
    D_T, coef, E_T, _ = lax.fori_loop(0, M, update_atom, carry)
    return D_T, coef, E_T


@functools.partial(
    jax.jit,
    static_argnames=(
        "num_atoms",
        "sparsity",
        "iterations",
        "power_iterations",
        "chunk_size",
        "monotone",
    ),
)
def ksvd(
    key: jax.Array,
    Y: jax.Array,
    num_atoms: int,
    sparsity: int,
    iterations: int,
    *,
    power_iterations: int = 1,
    chunk_size: int = 1024,
    monotone: bool = True,
    initial_dictionary: jax.Array | None = None,
) -> KSVDResult:
    """K-SVD dictionary learning (spec §2.2), all on device (``lax.scan`` over iterations).

    Arguments:
      key: PRNG key for the initial dictionary.
      Y: [N, H] training signals (rows), N ≥ ``num_atoms``.
      num_atoms: M ≥ 1 (static).
      sparsity: K, 1 ≤ K ≤ min(H, M) (static).
      iterations: number of (atom sweep, re-coding) iterations ≥ 0 (static).
      power_iterations: alternating rank-1 steps per atom update (static; 1 is the
        approximate K-SVD of Rubinstein et al., more approach the SVD of E_m).
      chunk_size: signals per vmapped OMP chunk (static).
      monotone: keep a signal's previous code where it beats the new OMP code (see the
        module docstring), which makes the RMSE non-increasing by construction.
      initial_dictionary: optional [H, M] start (columns are normalised); by default M
        distinct non-zero signals drawn at random (Gumbel top-k), normalised.
    Returns: :class:`KSVDResult` (dictionary [H, M], rmse [iterations + 1]); unpacks as
    ``D, history = ksvd(...)``.
    """
    Y = as_array("Y", Y)
    check_rank("Y", Y, 2)
    N, H = Y.shape
    M = check_count("num_atoms", num_atoms)
    K = _check_sparsity(sparsity, H, M)
    iterations = check_nonnegative_int("iterations", iterations)
    power_iterations = check_count("power_iterations", power_iterations)
    chunk_size = check_count("chunk_size", chunk_size)
    if H < 1:
        raise ValueError(f"`Y` must have at least one column; got shape {Y.shape}.")
    if N < M:
        raise ValueError(
            f"`Y` must hold at least `num_atoms`={M} signals (rows) to initialise the "
            f"dictionary from data; got {N}."
        )
    dtype = Y.dtype
    tiny = jnp.finfo(dtype).tiny

    if initial_dictionary is None:
        norms = jnp.sqrt(jnp.sum(Y * Y, axis=1))
        scores = jax.random.gumbel(key, (N,), dtype) + jnp.where(norms > tiny, 0.0, -jnp.inf)
        _, idx = lax.top_k(scores, M)
        D_T = Y[idx] / jnp.maximum(norms[idx], tiny)[:, None]
    else:
        D0 = as_array("initial_dictionary", initial_dictionary).astype(dtype)
        if D0.shape != (H, M):
            raise ValueError(f"`initial_dictionary` must have shape ({H}, {M}); got {D0.shape}.")
        norms = jnp.sqrt(jnp.sum(D0 * D0, axis=0))
        D_T = (D0 / jnp.maximum(norms, tiny)[None, :]).T

    Y_T = Y.T

    def iteration(carry, t):
        # code all signals with D_t (rmse[t]), then sweep the atoms (not after the last)
        D_T, support, coef = carry
        atom_sq = jnp.sum(D_T * D_T, axis=1)
        new_support, new_coef, _ = _omp_sparse_batch(D_T, atom_sq, Y, K, chunk_size)
        new_support, new_coef = new_support.T, new_coef.T  # [K, N]
        E_T = Y_T - _reconstruct_T(D_T, new_support, new_coef)
        if monotone:
            # the previous codes (those of the last sweep; at t = 0 no atoms, residual Y)
            # re-evaluated exactly with D_t: keep them where they fit better
            old_E_T = Y_T - _reconstruct_T(D_T, support, coef)
            keep_new = jnp.sum(E_T * E_T, axis=0) <= jnp.sum(old_E_T * old_E_T, axis=0)
            new_support = jnp.where(keep_new[None, :], new_support, support)
            new_coef = jnp.where(keep_new[None, :], new_coef, coef)
            E_T = jnp.where(keep_new[None, :], E_T, old_E_T)
        rmse = _rmse(E_T)
        D_T, new_coef = lax.cond(
            t < iterations,
            lambda: _atom_sweep(D_T, new_support, new_coef, E_T, Y_T, power_iterations)[:2],
            lambda: (D_T, new_coef),
        )
        return (D_T, new_support, new_coef), rmse

    # one compiled copy of the coding and of the sweep: iterations + 1 codings
    no_codes = (jnp.full((K, N), -1, jnp.int32), jnp.zeros((K, N), dtype))
    (D_T, _, _), rmse = lax.scan(iteration, (D_T, *no_codes), jnp.arange(iterations + 1))
    return KSVDResult(D_T.T, rmse)
