"""The run-comparison plot of the chapter-7 reacher study: it reads the training histories
of run folders and reduces them to the nearest-target distance."""

import os

import numpy as np
import pytest

from perceptjax.learning.imitation_plots import (
    compare_target_map,
    compare_training_distances,
    main,
    target_map,
    training_distances,
)


def _run(folder, unit, matrix, nearest=None):
    path = os.path.join(folder, "checkpoints", unit)
    os.makedirs(path)
    extra = {} if nearest is None else {"nearest_distance": nearest}
    np.savez(os.path.join(path, "history.npz"), distance_matrix=matrix, d_acc=np.zeros(3), **extra)


def test_training_distances_prefers_the_per_episode_nearest_target(tmp_path):
    dm = np.array([[[0.3, 0.1], [0.2, 0.4]], [[0.05, 0.5], [0.6, 0.01]]])  # [it, M, K]
    _run(str(tmp_path / "old"), "train_e1_info_s0_x", dm)
    os.makedirs(tmp_path / "old" / "checkpoints" / "units")  # not a training unit
    out = training_distances(str(tmp_path / "old"))
    assert list(out) == ["train_e1_info_s0_x"]
    np.testing.assert_allclose(out["train_e1_info_s0_x"], [[0.1, 0.2], [0.05, 0.01]])
    nearest = np.array([[0.02, 0.03], [0.01, 0.04]])
    _run(str(tmp_path / "new"), "train_e1_info_s0_x", dm, nearest)
    np.testing.assert_allclose(
        training_distances(str(tmp_path / "new"))["train_e1_info_s0_x"], nearest
    )


def test_compare_writes_a_png_and_names_an_empty_folder(tmp_path):
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    r = np.random.default_rng(0)
    _run(a, "train_e1_gail_s0_x", r.uniform(0.01, 0.2, (50, 2, 2)))
    _run(b, "train_e1_single_s0_x", r.uniform(0.01, 0.2, (50, 2, 2)))
    out = str(tmp_path / "cmp.png")
    main([out, f"latent={a}", f"one skill={b}", "--smooth", "5"])
    with open(out, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="`runs\\['empty'\\]`"):
        compare_training_distances(out, {"empty": str(tmp_path / "none")})
    with pytest.raises(SystemExit):
        main([out, "no-label"])


def test_label_start_plot_reads_the_labelled_and_the_method_units(tmp_path):
    """The ``*_labelstart`` figure reads each seed's labelled unit (the oracle's key) and
    the method's unit after it; a folder holding another run's unit of the same name
    prefix is refused, naming the folder."""
    from perceptjax.learning import imitation_study as study
    from perceptjax.learning.imitation_plots import plot_label_start

    cfg = study.ImitationStudyConfig(
        seeds=(0, 1), runs=("e1_info_labelstart",), label_start_iterations=5, iterations=4
    )
    r = np.random.default_rng(0)
    folder, decoy = str(tmp_path / "run"), str(tmp_path / "decoy")
    for s in cfg.seeds:
        _run(folder, study.label_start_key(cfg, s), r.uniform(0.01, 0.2, (5, 2, 2)))
        _run(folder, study.train_key(cfg, "e1_info_labelstart", s), r.uniform(0.01, 0.2, (4, 2, 2)))
        _run(decoy, f"train_e1_gail_s{s}_0000000000", r.uniform(0.01, 0.2, (5, 2, 2)))
    out = plot_label_start(str(tmp_path / "ls.png"), folder, cfg)
    with open(out, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="decoy"):
        plot_label_start(str(tmp_path / "x.png"), decoy, cfg)


def test_target_map_takes_the_assignment_the_run_ends_with(tmp_path):
    """``target_map``: a run whose intention 0 ends at target 1 and intention 1 at target
    0 is read under that swapped assignment (own = the near distances, other = the far
    ones), one ending on the identity under the identity; ``compare_target_map`` keeps only
    the units named and reports their ends."""
    it = np.linspace(0, 1, 60)[:, None]
    near, far = 0.2 - 0.15 * it[:, 0], np.full(60, 0.2)
    swapped = np.stack([[far, near], [near, far]], -1).transpose(1, 0, 2)  # [it, i, j]
    identity = swapped[:, :, ::-1]
    for dm, perm in ((swapped, (1, 0)), (identity, (0, 1))):
        own, other, p = target_map(dm, tail=10)
        assert p == perm
        np.testing.assert_allclose(own, near)
        np.testing.assert_allclose(other, far)
    k3 = np.random.default_rng(0).uniform(0.1, 0.2, (20, 3, 3))
    k3[:, [0, 1, 2], [2, 0, 1]] = 0.01
    own, other, p = target_map(k3)
    assert p == (2, 0, 1) and np.allclose(own, 0.01) and np.all(other > 0.1)
    with pytest.raises(ValueError, match="`dm` must be"):
        target_map(np.zeros((5, 2, 3)))
    a = str(tmp_path / "a")
    _run(a, "train_e1_info_s0_x", swapped)
    _run(a, "train_e1_gail_s0_x", identity * 2)
    ends = compare_target_map(str(tmp_path / "m.png"), {"a": a}, unit="e1_info", smooth=5)
    assert len(ends["a"]) == 1
    np.testing.assert_allclose(ends["a"][0], (near[-5:].mean(), 0.2))
    with pytest.raises(ValueError, match="no training history matching 'e9'"):
        compare_target_map(str(tmp_path / "m.png"), {"a": a}, unit="e9")
    main([str(tmp_path / "c.png"), f"a={a}", "--target-map", "--unit", "e1_gail"])
    assert (tmp_path / "c.png").stat().st_size > 0
