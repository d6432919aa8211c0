"""The chapter-7 reacher study: configs, the evaluation statistics on known inputs, and the
tiny experiment end to end with resume (slow)."""

import json

import numpy as np
import pytest

from perceptjax.io.config import parse_config
from perceptjax.learning import imitation_study as study
from perceptjax.learning.imitation_study import RUNS, ImitationStudyConfig

TINY = [
    "iterations=2",
    "expert.kind=scripted",
    "expert.episodes_per_skill=4",
    "eval.episodes=6",
    "eval.plot_episodes=2",
    "learner.num_envs=4",
    "learner.minibatches=2",
    "learner.epochs=1",
    "learner.disc_batch=32",
    "learner.policy_hidden=[8]",
    "learner.value_hidden=[8]",
    "learner.disc_hidden=[8]",
    "learner.predictor_hidden=[8]",
    "checkpoint_every=1",
    "demo_cache=''",
]


@pytest.mark.parametrize(
    "name",
    [
        "imitation/imitation",
        "imitation/imitation_paper",
        "imitation/imitation_e1",
        "imitation/imitation_e1_spec",
        "imitation/imitation_e1_oracle",
        "imitation/imitation_e1_labelstart",
        "imitation/imitation_e1_semisup",
    ],
)
def test_shipped_configs_parse(name, shipped_config):
    cfg = parse_config(shipped_config(name), ImitationStudyConfig)
    cfg.validate()
    if name.endswith("paper"):
        # every run of the spec; the reference runs (one skill, labelled start) are not
        assert set(cfg.runs) == set(RUNS) - set(study.UNGATED) and cfg.seeds == (0, 1, 2)
        assert cfg.iterations == 3000
    for run in cfg.runs:
        lcfg = cfg.run_config(run)
        assert lcfg.iterations == cfg.iterations
        assert (lcfg.lambda_i == 0) == ("gail" in run or run in study.SINGLE_SKILL)
        assert lcfg.disc_conditioning == ("label" if name.endswith("oracle") else "none")
        assert (lcfg.predictor_labels > 0) == name.endswith("semisup")


def test_bad_run_and_expert(shipped_config):
    with pytest.raises(ValueError, match="runs"):
        parse_config(
            shipped_config("imitation/imitation", ["runs=[e9]"]), ImitationStudyConfig
        ).validate()
    with pytest.raises(ValueError, match="expert.kind"):
        parse_config(
            shipped_config("imitation/imitation", ["expert.kind=oracle"]), ImitationStudyConfig
        ).validate()


def test_intention_statistics_on_known_outcomes():
    """Two intentions, 2 targets: i0 ends at target 1, i1 at target 0 (a bijection), one
    episode of i1 misses; a collapsed pair ends at the same target every time."""
    E = 10
    d = np.full((2, E, 2), 0.1)
    d[0, :, 1] = 0.005
    d[1, :, 0] = 0.01
    d[1, 3, 0] = 0.05  # a miss
    st = study._intention_stats({"final_distance": d}, 0.02)
    np.testing.assert_allclose(st["success"], [1.0, 0.9])
    assert list(st["modal_target"]) == [1, 0]
    np.testing.assert_allclose(st["consistency"], [1.0, 0.9])
    assert st["same_target_share"] == 0.0
    d2 = np.full((2, E, 2), 0.1)
    d2[:, :, 0] = 0.01
    st2 = study._intention_stats({"final_distance": d2}, 0.02)
    assert st2["same_target_share"] == 1.0 and list(st2["modal_target"]) == [0, 0]


def test_centroid_statistics_flag_an_averaged_skill():
    """Targets at (±0.1, 0): a fingertip that ends at the midpoint is nearer the centroid
    than either target (mode averaging); one that ends on a target is not."""
    E, T = 4, 3
    targets = np.broadcast_to(np.array([[0.1, 0.0], [-0.1, 0.0]]), (E, 2, 2))
    tips = np.zeros((2, E, T + 1, 2))
    tips[1, :, -1] = [0.1, 0.01]  # intention 1 on target 0; intention 0 at the midpoint
    d = np.linalg.norm(tips[:, :, -1, None] - targets[None], axis=-1)  # [M, E, K]
    st = study._intention_stats({"final_distance": d, "tips": tips, "targets": targets}, 0.02)
    np.testing.assert_allclose(st["nearer_centroid"], [1.0, 0.0])
    assert st["half_separation"] == pytest.approx(0.1)
    np.testing.assert_allclose(st["centroid_distance"], [0.0, np.hypot(0.1, 0.01)])
    np.testing.assert_allclose(st["success"], [0.0, 1.0])


def test_batch_nearest_scores_each_episode_at_its_own_nearest_target():
    """Intention 0 ends on target 0 in one episode and on target 1 in the other: its
    per-episode nearest distance is 0, while the per-target means give half the
    separation (the old training curve)."""
    from types import SimpleNamespace

    import jax.numpy as jnp

    from perceptjax.envs.intention import IntentionWrapper
    from perceptjax.envs.multi_reacher import MultiReacher

    env = IntentionWrapper(MultiReacher(num_targets=2, horizon=3), "categorical", 2)
    lo, hi = env.env.layout["tip_minus_targets"]
    obs = np.zeros((3, 3, env.observation_size), np.float32)
    # tip − target_k at the last step: episodes 0 and 1 (intention 0) end on target 0 and
    # on target 1, 0.2 m from the other; episode 2 (intention 1) ends 0.05 m from both
    obs[0, -1, lo:hi] = [0.0, 0.0, 0.2, 0.0]
    obs[1, -1, lo:hi] = [0.2, 0.0, 0.0, 0.0]
    obs[2, -1, lo:hi] = [0.05, 0.0, 0.0, 0.05]
    code = np.zeros((3, 3, 2), np.float32)
    code[:2, :, 0], code[2, :, 1] = 1.0, 1.0
    batch = SimpleNamespace(next_obs=jnp.asarray(obs), code=jnp.asarray(code))
    np.testing.assert_allclose(study._batch_nearest(batch, env, 2), [0.0, 0.05], atol=1e-7)
    np.testing.assert_allclose(
        np.asarray(study._batch_distances(batch, env, 2)).min(-1), [0.1, 0.05], atol=1e-7
    )


def test_single_skill_run_learns_from_one_label_only(monkeypatch):
    """``e1_single`` (``e1_single_1``): the 2-target run's learner is given the pairs of
    skill 0 (1) only."""
    seen = {}

    def fake_learner(env, cfg, demos, horizon, holdout_seed=0):
        seen["labels"] = np.unique(np.asarray(demos.label))
        seen["n"] = len(demos.obs)
        raise RuntimeError("stop")

    monkeypatch.setattr(study, "gail_learner", fake_learner)
    labels = np.arange(10) % 2
    demos = {"obs": np.zeros((10, 14)), "action": np.zeros((10, 2)), "label": labels}
    cfg = ImitationStudyConfig()
    for run, expect in (
        ("e1_single", ([0], 5)),
        ("e1_single_1", ([1], 5)),
        ("e1_gail", ([0, 1], 10)),
    ):
        with pytest.raises(RuntimeError, match="stop"):
            study.run_unit(cfg, 0, run, None, demos)
        assert list(seen["labels"]) == expect[0] and seen["n"] == expect[1]


def test_label_start_trains_from_the_oracle_runs_unit(shipped_config):
    """The ``*_labelstart`` runs start from the very training unit that
    ``imitation_e1_oracle`` trains (same checkpoint key, so one folder trains it once);
    their own keys carry that start, and the method after it sees no labels."""
    from perceptjax.io.experiment import unit_key

    ls = parse_config(shipped_config("imitation/imitation_e1_labelstart"), ImitationStudyConfig)
    oracle = parse_config(shipped_config("imitation/imitation_e1_oracle"), ImitationStudyConfig)
    ls.validate()
    scfg = ls.label_start_config()
    assert scfg.disc_conditioning == "label" and scfg.lambda_i == 0
    assert scfg.iterations == ls.label_start_iterations == oracle.iterations == 1000

    spec = parse_config(shipped_config("imitation/imitation_e1_spec"), ImitationStudyConfig)
    for seed in (0, 2):
        key = study.label_start_key(ls, seed)
        assert key == study.train_key(oracle, "e1_gail", seed)
        assert key != study.train_key(spec, "e1_gail", seed)  # plain GAIL: no labels
    # the key as run_unit built it before the helpers (stored runs restore)
    assert study.train_key(spec, "e1_gail", 1) == unit_key(
        "train_e1_gail_s1", spec.run_config("e1_gail"), spec.horizon, spec.expert, 2, 1.0
    )
    other = parse_config(
        shipped_config("imitation/imitation_e1_labelstart", ["label_start_iterations=500"]),
        ImitationStudyConfig,
    )
    assert study.label_start_key(other, 0) != study.label_start_key(ls, 0)
    assert ls.start_settings("e1_info") == ()
    assert ls.start_settings("e1_info_labelstart") != other.start_settings("e1_info_labelstart")
    for run in study.LABEL_START:
        assert ls.run_config(run).disc_conditioning == "none"
    with pytest.raises(ValueError, match="disc_conditioning"):
        parse_config(
            shipped_config(
                "imitation/imitation_e1_labelstart", ["learner.disc_conditioning=label"]
            ),
            ImitationStudyConfig,
        ).validate()


def test_label_start_run_goes_on_from_the_labelled_state(monkeypatch):
    """``run_unit`` of a ``*_labelstart`` run: the labelled run is trained first (under
    the oracle's unit name, with labels and λ_I = 0), the method's run starts from its
    final state through ``carry_over``, and the start is evaluated on the same test
    episodes as the end."""
    calls, evals = [], []

    def fake_train(cfg, exp, name, seed, lcfg, env, demos, key, start=None):
        calls.append((name, lcfg, start, np.asarray(key).tolist()))
        trained = f"state after {name}"
        init = start("fresh") if start else "fresh"
        return "model", init, trained, {"pred_loss": np.zeros(2)}

    def fake_eval(env, model, state, ecfg, key):
        evals.append((state, np.asarray(key).tolist()))
        return {"final_distance": np.zeros((2, 1, 2)), "tips": 0, "targets": 0}

    monkeypatch.setattr(study, "_train", fake_train)
    monkeypatch.setattr(study, "carry_over", lambda fresh, trained: ("carried", fresh, trained))
    monkeypatch.setattr(study, "evaluate", fake_eval)
    monkeypatch.setattr(study, "segmentation_purity", lambda *a: 0.5)
    labels = np.arange(10) % 2
    demos = {"obs": np.zeros((10, 14)), "action": np.zeros((10, 2)), "label": labels}
    cfg = ImitationStudyConfig(label_start_iterations=7, iterations=3)
    res = study.run_unit(cfg, 0, "e1_info_labelstart", None, demos)
    (n1, c1, s1, k1), (n2, c2, s2, k2) = calls
    assert n1 == study.label_start_key(cfg, 0) and s1 is None
    assert n2 == study.train_key(cfg, "e1_info_labelstart", 0)
    import jax

    # the labelled phase draws the oracle run's stream; the method's phase another one
    assert k1 == np.asarray(jax.random.PRNGKey(10_000)).tolist() and k2 != k1
    assert (c1.disc_conditioning, c1.lambda_i, c1.iterations) == ("label", 0.0, 7)
    assert n2.startswith("train_e1_info_labelstart_s0_") and s2 is not None
    assert (c2.disc_conditioning, c2.lambda_i, c2.iterations) == ("none", 1.0, 3)
    start = ("carried", "fresh", f"state after {n1}")
    assert [e[0] for e in evals] == [f"state after {n2}", start]
    assert evals[0][1] == evals[1][1]  # the same test episodes
    assert set(res["start"]) == {"final_distance", "tips", "targets"}
    assert len(calls) == 2 and "start" not in study.run_unit(cfg, 0, "e1_info", None, demos)


def test_label_start_from_copies_the_labelled_unit(tmp_path, monkeypatch):
    """``label_start_from``: the labelled unit is copied from another run folder into
    this run's checkpoints (and not trained again from scratch there); a folder without
    it is refused, naming the key."""
    from types import SimpleNamespace

    cfg = ImitationStudyConfig(
        label_start_iterations=7, iterations=3, label_start_from=str(tmp_path / "oracle")
    )
    key = study.label_start_key(cfg, 0)
    src = tmp_path / "oracle" / "checkpoints" / key
    src.mkdir(parents=True)
    (src / "history.npz").write_bytes(b"stored")
    exp = SimpleNamespace(ckpt_dir=str(tmp_path / "run" / "checkpoints"))
    seen = []

    def fake_train(cfg, exp, name, *a, **k):
        seen.append((name, (tmp_path / "run" / "checkpoints" / name / "history.npz").exists()))
        raise RuntimeError("stop")

    monkeypatch.setattr(study, "_train", fake_train)
    demos = {"obs": np.zeros((4, 14)), "action": np.zeros((4, 2)), "label": np.arange(4) % 2}
    with pytest.raises(RuntimeError, match="stop"):
        study.run_unit(cfg, 0, "e1_gail_labelstart", exp, demos)
    assert seen == [(key, True)]
    bad = ImitationStudyConfig(label_start_from=str(tmp_path / "run" / "nothing"))
    with pytest.raises(ValueError, match="`label_start_from`.*train_e1_gail_s1_"):
        study.run_unit(bad, 1, "e1_gail_labelstart", exp, demos)


def test_summary_reads_the_start_of_a_label_start_run():
    """A ``*_labelstart`` result's ``start`` is summarised like its end: here the start
    holds the map i → target i and the end has lost it to one target."""
    E = 4
    start = np.full((2, E, 2), 0.1)
    start[0, :, 0], start[1, :, 1] = 0.01, 0.01
    end = np.full((2, E, 2), 0.1)
    end[:, :, 0] = 0.01
    tips = np.zeros((2, E, 3, 2))
    targets = np.broadcast_to(np.array([[0.1, 0.0], [-0.1, 0.0]]), (E, 2, 2))
    hist = {k: np.zeros(5) for k in ("pred_loss", "d_acc", "seconds")}
    res = {"history": hist, "final_distance": end, "tips": tips, "targets": targets}
    res["start"] = {"final_distance": start, "tips": tips, "targets": targets}
    cfg = ImitationStudyConfig(runs=("e1_info_labelstart",))
    row = study.summarize(cfg, {(0, "e1_info_labelstart"): res})["e1_info_labelstart/s0"]
    assert row["start"]["modal_target"] == [0, 1] and row["start"]["same_target_share"] == 0
    assert row["modal_target"] == [0, 0] and row["same_target_share"] == 1
    np.testing.assert_allclose(row["start"]["slot_share"], np.eye(2))
    without = {k: v for k, v in res.items() if k != "start"}
    assert (
        "start"
        not in study.summarize(cfg, {(0, "e1_info_labelstart"): without})["e1_info_labelstart/s0"]
    )
    assert study.checks(cfg, {"e1_info_labelstart/s0": row}) == {}  # out of the gates


def test_path_classifier_separates_distinct_paths_only():
    """Elbow-up vs elbow-down-like paths (bowing to either side of the line to the target)
    are told apart; two draws of the same path family are not (chance level)."""
    r = np.random.default_rng(0)
    E, T = 40, 20
    ang = r.uniform(-np.pi, np.pi, E)
    targets = 0.15 * np.stack([np.cos(ang), np.sin(ang)], -1)[:, None, :]  # [E, 1, 2]
    s = np.linspace(0, 1, T + 1)

    def paths(side):
        bow = side * 0.05 * np.sin(np.pi * s)
        local = np.stack([0.15 * s, bow[None].repeat(E, 0)[0]], -1)  # [T+1, 2], target on +x
        out = []
        for e in range(E):
            c, sn = np.cos(ang[e]), np.sin(ang[e])
            R = np.array([[c, -sn], [sn, c]])
            out.append(local @ R.T + r.normal(scale=0.005, size=local.shape))
        return np.stack(out)

    distinct = np.stack([paths(+1), paths(-1)])
    same = np.stack([paths(+1), paths(+1)])
    assert study.path_classifier_accuracy(distinct, targets) > 0.95
    assert study.path_classifier_accuracy(same, targets) < 0.75


@pytest.mark.slow
def test_tiny_run_writes_results_and_resumes(tmp_path, run_main):
    out = tmp_path / "run"
    runs = "runs=[e1_info,e3_one]"
    run_main("imitation", out, *TINY, runs)
    res = json.loads((out / "results.json").read_text())
    assert {"E1_intention_bijection", "E3_two_paths"} <= set(res["checks"])
    row = res["runs"]["e1_info/s0"]
    assert len(row["success"]) == 2 and 0 <= row["purity"] <= 1
    pairs = res["expert"]["targets_2"]["pairs"]  # successful episodes of 50 steps
    assert 0 < pairs <= 2 * 4 * 50 and pairs % 50 == 0
    assert 0 < res["expert"]["targets_1"]["pairs"] <= round(0.25 * 4 * 50)  # 1 skill, 25 %
    for png in res["plots"]:
        assert (out / png).stat().st_size > 0
    run_main("imitation", out, *TINY, runs)
    res2 = json.loads((out / "results.json").read_text())
    assert res2["units_computed"] == 0 and res2["runs"] == res["runs"]
