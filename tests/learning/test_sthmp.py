"""Tactile image and ST-HMP (spec ch. 5 §2.1, §2.3; acceptance check C3): the electrode
grid and V1/V2, patches, the descriptor length S·T·M (43 400 for the spec's pyramids on
130 frames), a one-frame impulse in exactly one cell per temporal level, pooling against
a loop-by-loop reference, jit/vmap/batching and the dictionary fit."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.linear_model import orthogonal_mp

from perceptjax.learning import sparse_coding
from perceptjax.learning import sthmp as st

# The §2.1 table, as printed in the spec (rows tip -> base; left, centre, right)
SPEC_TABLE = [
    ["E7", "E8", "E9"],
    ["E1", "E10", "E11"],
    ["E2", "E17", "E12"],
    ["E3", "V1", "E13"],
    ["E4", "V2", "E14"],
    ["E5", "E18", "E15"],
    ["E6", "E19", "E16"],
]
V1 = ["E17", "E18", "E12", "E2", "E13", "E3"]
V2 = ["E17", "E18", "E15", "E5", "E13", "E3"]

CFG = st.STHMPConfig()  # the spec's defaults: p = 3, M = 100, K = 4, S = 14, T = 31
S, T, M = 14, 31, 100


@pytest.fixture(scope="module")
def D():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(9, M))
    return jnp.asarray(a / np.linalg.norm(a, axis=0, keepdims=True))


def _contact_frames(rng, n):
    """n random non-negative 7 × 9 'contact' images."""
    return np.maximum(rng.normal(size=(n, 7, 9)), 0.0) * rng.uniform(0.5, 2.0, size=(n, 1, 1))


# ---------------------------------------------------------------------------------------
# tactile image


def test_electrode_grid_is_the_spec_table():
    for r, row in enumerate(SPEC_TABLE):
        for c, name in enumerate(row):
            expected = {"V1": -1, "V2": -2}.get(name, None)
            if expected is None:
                expected = int(name[1:]) - 1
            assert st.ELECTRODE_GRID[r, c] == expected, (r, c, name)
    electrodes = sorted(int(v) for v in st.ELECTRODE_GRID.ravel() if v >= 0)
    assert electrodes == list(range(19))
    assert st.V1_ELECTRODES == tuple(int(n[1:]) - 1 for n in V1)
    assert st.V2_ELECTRODES == tuple(int(n[1:]) - 1 for n in V2)


def test_tactile_image_places_electrodes_and_averages(variant):
    rng = np.random.default_rng(1)
    e = rng.normal(size=(2, 3, 19))  # a leading batch axis of 2
    img = np.asarray(variant(st.tactile_image)(jnp.asarray(e)))
    chex.assert_shape(img, (2, 7, 9))
    for b in range(2):
        for f in range(3):
            for r, row in enumerate(SPEC_TABLE):
                for c, name in enumerate(row):
                    if name == "V1":
                        want = np.mean([e[b, f, int(n[1:]) - 1] for n in V1])
                    elif name == "V2":
                        want = np.mean([e[b, f, int(n[1:]) - 1] for n in V2])
                    else:
                        want = e[b, f, int(name[1:]) - 1]
                    np.testing.assert_allclose(img[b, r, 3 * f + c], want, rtol=1e-14)
    vm = np.asarray(jax.vmap(st.tactile_image)(jnp.asarray(e)))
    np.testing.assert_allclose(vm, img, rtol=1e-15)


def test_tactile_image_bad_shape_is_named():
    with pytest.raises(ValueError, match="electrodes"):
        st.tactile_image(np.ones((3, 18)))


# ---------------------------------------------------------------------------------------
# patches and pooling


def test_extract_patches():
    image = np.arange(63.0).reshape(7, 9) ** 1.5
    patches = np.asarray(st.extract_patches(jnp.asarray(image), 3))
    chex.assert_shape(patches, (5, 7, 9))
    for i, j in [(0, 0), (2, 3), (4, 6)]:
        window = image[i : i + 3, j : j + 3].ravel()
        np.testing.assert_allclose(patches[i, j], window - window.mean(), rtol=1e-12)
    np.testing.assert_allclose(patches.mean(axis=-1), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="patch"):
        st.extract_patches(jnp.asarray(image), 8)


def test_descriptor_size_is_s_t_m():
    assert st.descriptor_size(CFG) == S * T * M == 43_400
    small = st.STHMPConfig(num_atoms=10, spatial_levels=(1, 2), temporal_levels=(1, 3))
    assert st.descriptor_size(small) == 5 * 4 * 10


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"spatial_levels": (1, 6)}, "spatial_levels"),  # the patch grid is 5 × 7
        ({"spatial_levels": ()}, "spatial_levels"),
        ({"temporal_levels": (0,)}, "temporal_levels"),
        ({"patch": 8}, "patch"),
        ({"num_atoms": 0}, "num_atoms"),
    ],
)
def test_bad_config_is_named(kw, match):
    with pytest.raises(ValueError, match=match):
        st.descriptor_size(CFG._replace(**kw))


def _reference_hmp(D, image, config):
    """Loop-by-loop HMP of one frame: scikit-learn's OMP of the DC-free patches, cells by
    explicit index ranges."""
    D = np.asarray(D)
    p = config.patch
    R, C = image.shape[0] - p + 1, image.shape[1] - p + 1
    patches = np.stack(
        [image[i : i + p, j : j + p].ravel() for i in range(R) for j in range(C)]
    )  # [R C, p²]
    patches = patches - patches.mean(axis=1, keepdims=True)
    codes = orthogonal_mp(D, patches.T, n_nonzero_coefs=config.sparsity).T
    codes = codes.reshape(R, C, D.shape[1])
    pooled = []
    for level in config.spatial_levels:
        for a in range(level):
            for b in range(level):
                rows = range(a * R // level, (a + 1) * R // level)
                cols = range(b * C // level, (b + 1) * C // level)
                cell = np.abs(codes[np.ix_(rows, cols)]).reshape(-1, D.shape[1])
                pooled.append(cell.max(axis=0))
    pooled = np.stack(pooled)
    return pooled / np.linalg.norm(pooled)


def test_hmp_frame_matches_reference_and_is_unit_norm(D):
    image = _contact_frames(np.random.default_rng(2), 1)[0]
    x = np.asarray(st.hmp_frame(D, jnp.asarray(image), CFG))
    chex.assert_shape(x, (S, M))
    np.testing.assert_allclose(x, _reference_hmp(D, image, CFG), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(x), 1.0, rtol=1e-12)
    # the 1 × 1 cell pools everything, so it dominates every finer cell
    assert (x[0][None, :] >= x[1:] - 1e-15).all()


def test_hmp_frame_of_a_flat_frame_is_zero_not_nan(D):
    for image in (np.zeros((7, 9)), np.full((7, 9), 3.0)):
        x = np.asarray(st.hmp_frame(D, jnp.asarray(image), CFG))
        assert np.isfinite(x).all() and (x == 0).all()


# ---------------------------------------------------------------------------------------
# ST-HMP (C3)


POSITIONS = [0, 64, 65, 120, 129]  # first frame, inside, a boundary, every level's leftover


@pytest.fixture(scope="module")
def sequences():
    """5 impulse sequences of 130 frames, zero except the frame at POSITIONS[n], and 5
    random contact sequences (one shape, so one compilation of ``sthmp_batch``)."""
    rng = np.random.default_rng(3)
    image = _contact_frames(rng, 1)[0]
    impulses = np.zeros((len(POSITIONS), 130, 7, 9))
    for n, t in enumerate(POSITIONS):
        impulses[n, t] = image
    random = np.stack([_contact_frames(rng, 130) for _ in range(len(POSITIONS))])
    return image, jnp.asarray(impulses), jnp.asarray(random)


@pytest.fixture(scope="module")
def impulse_descriptors(D, sequences):
    image, impulses, _ = sequences
    out = np.asarray(st.sthmp_batch(D, impulses, CFG, chunk_size=2))  # last chunk padded
    return out, np.asarray(st.hmp_frame(D, jnp.asarray(image), CFG))


def test_c3_descriptor_length(impulse_descriptors):
    out, _ = impulse_descriptors
    chex.assert_shape(out, (5, 43_400))
    assert out.shape[1] == st.descriptor_size(CFG)


def test_c3_impulse_in_exactly_one_cell_per_temporal_level(impulse_descriptors):
    out, frame = impulse_descriptors
    for t, desc in zip(POSITIONS, out, strict=True):
        F = desc.reshape(S, T, M)  # the documented (s, τ, m) layout
        offset = 0
        for n in CFG.temporal_levels:
            cells = F[:, offset : offset + n]  # [S, n, M]
            hot = np.flatnonzero(np.abs(cells).sum(axis=(0, 2)) > 0)
            length = 130 // n
            assert hot.tolist() == [min(t // length, n - 1)], (t, n, hot)
            # the hot cell holds exactly the frame's HMP vector
            np.testing.assert_allclose(cells[:, hot[0]], frame, atol=1e-14)
            offset += n
        assert offset == T


def test_sthmp_matches_temporal_reference(D, sequences):
    """Random 130-frame sequences through ``sthmp_batch`` (the jitted ``sthmp`` vmapped
    over chunks of grasps) against per-frame HMP and explicit temporal max-pooling (parts
    of ⌊130/n⌋ frames, the leftover in the last)."""
    _, _, random = sequences
    frames = np.stack([st.hmp_frame(D, f, CFG) for f in np.asarray(random[1])])  # [130, S, M]
    parts = []
    for n in CFG.temporal_levels:
        L = 130 // n
        parts += [(q * L, (q + 1) * L if q < n - 1 else 130) for q in range(n)]
    ref = np.stack([frames[a:b].max(axis=0) for a, b in parts], axis=1)  # [S, T, M]
    batch = np.asarray(st.sthmp_batch(D, random, CFG, chunk_size=2))
    chex.assert_shape(batch, (5, S * T * M))
    np.testing.assert_allclose(batch[1], ref.ravel(), atol=1e-14)
    assert np.isfinite(batch).all() and (batch >= 0).all()


def test_sthmp_bad_inputs_are_named(D):
    with pytest.raises(ValueError, match="frames"):
        st.sthmp(D, jnp.zeros((10, 7, 9)), CFG)  # fewer frames than the 16-part level
    with pytest.raises(ValueError, match="`D`"):
        st.sthmp(D[:, :50], jnp.zeros((20, 7, 9)), CFG)
    with pytest.raises(ValueError, match="sequences"):
        st.sthmp_batch(D, jnp.zeros((20, 7, 9)), CFG)


# ---------------------------------------------------------------------------------------
# dictionary fit


def test_fit_dictionary_samples_textured_dc_free_patches(monkeypatch):
    rng = np.random.default_rng(5)
    seqs = np.zeros((4, 30, 7, 9))
    seqs[:, 10:] = np.stack([_contact_frames(rng, 20) for _ in range(4)])  # no contact first
    seqs[:, 10:12] = 2.0  # uniform pressure: flat patches
    cfg = CFG._replace(num_atoms=12, sparsity=2, ksvd_iterations=2, max_patches=1000)
    seen = {}
    real_ksvd = sparse_coding.ksvd

    def spy(key, Y, *args, **kw):
        seen["Y"] = np.asarray(Y)
        return real_ksvd(key, Y, *args, **kw)

    monkeypatch.setattr(sparse_coding, "ksvd", spy)
    D, rmse = st.fit_dictionary(jax.random.key(0), seqs, cfg)
    Y = seen["Y"]
    assert Y.shape == (1000, 9)  # 4 · 18 textured frames · 35 patches = 2520 > 1000
    np.testing.assert_allclose(Y.mean(axis=1), 0.0, atol=1e-12)
    assert np.linalg.norm(Y, axis=1).min() > 1e-6
    chex.assert_shape([D, rmse], [(9, 12), (3,)])
    np.testing.assert_allclose(np.linalg.norm(np.asarray(D), axis=0), 1.0, atol=1e-12)
    assert np.all(np.diff(np.asarray(rmse)) <= 1e-10)
    with pytest.raises(ValueError, match="sequences"):
        st.fit_dictionary(jax.random.key(0), np.zeros((2, 20, 7, 9)), cfg)
