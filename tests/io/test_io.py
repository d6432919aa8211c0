import json

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pytest

from perceptjax.io import (
    CheckpointManager,
    Progress,
    format_table,
    restore_latest,
    save_checkpoint,
    save_figure,
    time_series_band,
    to_jsonable,
    write_json,
)


def test_json_writer_converts_arrays_and_non_finite(tmp_path):
    data = {"a": jnp.arange(3), "b": np.float64("nan"), "c": (1, np.inf), "d": {"e": 2.5}}
    path = write_json(tmp_path / "r.json", data)
    with open(path) as fh:
        back = json.load(fh)
    assert back == {"a": [0, 1, 2], "b": None, "c": [1, None], "d": {"e": 2.5}}
    with pytest.raises(TypeError, match="object"):
        to_jsonable(object())


def test_checkpoint_round_trip_and_latest(tmp_path):
    state = {"lam": np.arange(4.0), "cost": np.asarray(-1.5)}
    save_checkpoint(str(tmp_path / "ck"), 1, state)
    save_checkpoint(str(tmp_path / "ck"), 2, {"lam": np.arange(4.0) + 1, "cost": np.asarray(-2.0)})
    step, back = restore_latest(str(tmp_path / "ck"), None)
    assert step == 2
    np.testing.assert_allclose(back["lam"], np.arange(4.0) + 1)
    mgr = CheckpointManager(str(tmp_path / "empty"))
    assert mgr.restore_latest() == (None, None)
    mgr.close()


def test_table_plot_and_progress(tmp_path, capsys):
    table = format_table(
        [{"name": "ours", "x": 0.123456}, {"name": "fig8", "x": 1.0}], ["name", "x"]
    )
    assert "ours" in table and "0.1235" in table
    fig, ax = plt.subplots()
    time_series_band(ax, np.arange(5), np.random.default_rng(0).normal(size=(3, 5)), label="r")
    path = save_figure(fig, str(tmp_path / "p.png"))
    assert (tmp_path / "p.png").stat().st_size > 0 and path.endswith("p.png")
    import io

    buf = io.StringIO()
    prog = Progress("work", 2, stream=buf)
    prog.update(message="one")
    prog.update(message="two")
    assert "2/2" in buf.getvalue()


def _counter_step(state, key):
    state = {"x": state["x"] + jax.random.uniform(key), "n": state["n"] + 1}
    return state, {"x": state["x"], "n": state["n"]}


def test_train_resumes_extends_and_cuts(tmp_path, capsys):
    from perceptjax.io import Experiment

    init = {"x": jnp.zeros(()), "n": jnp.zeros((), jnp.int32)}
    key = jax.random.PRNGKey(0)
    full = Experiment(str(tmp_path / "full"), "t", progress=False)
    state4, hist4 = full.train("run", _counter_step, init, key, 4)
    # an interrupted run (2 iterations checkpointed), extended to 4: the same history
    part = Experiment(str(tmp_path / "part"), "t", progress=False)
    part.train("run", _counter_step, init, key, 2)
    again = Experiment(str(tmp_path / "part"), "t", progress=False)
    state, hist = again.train("run", _counter_step, init, key, 4)
    assert "run: resuming after iteration 2" in capsys.readouterr().out
    np.testing.assert_array_equal(hist["x"], hist4["x"])
    assert int(state["n"]) == 4 and float(state["x"]) == float(state4["x"])
    # fewer iterations than stored: the history is cut, no state returned
    state, hist = Experiment(str(tmp_path / "part"), "t", progress=False).train(
        "run", _counter_step, init, key, 3
    )
    assert state is None and hist["n"].tolist() == [1, 2, 3]


def test_expect_counts_restored_recomputed_and_other_units(tmp_path, capsys):
    from perceptjax.io import Experiment

    exp = Experiment(str(tmp_path), "t", progress=False)
    for k in ("a", "b", "c"):
        exp.unit(k, lambda k=k: {"v": np.asarray(len(k))})
    exp.close()
    capsys.readouterr()
    again = Experiment(str(tmp_path), "t", progress=False)
    assert again.expect(["a", "b", "d"]) == 2
    line = capsys.readouterr().out
    assert "resuming: 2 of 3 units restored from checkpoints, 1 to compute" in line
    assert "(1 stored units of other settings not used)" in line
    assert Experiment(str(tmp_path / "fresh"), "t", progress=False).expect(["a"]) == 0
    assert capsys.readouterr().out == ""


def test_checkpoint_keeps_zero_size_leaves(tmp_path):
    """Zero-size arrays (MJX data holds some) go through a save and a restore into a
    target with their shapes and dtypes; the rest restores exactly."""
    state = {"act": np.zeros((0,), np.float32), "qpos": np.arange(3.0), "e": np.zeros((2, 0), int)}
    save_checkpoint(str(tmp_path / "ck"), 1, state)
    step, back = restore_latest(str(tmp_path / "ck"), state)
    assert step == 1
    assert back["act"].shape == (0,) and back["act"].dtype == np.float32
    assert back["e"].shape == (2, 0) and back["e"].dtype == state["e"].dtype
    np.testing.assert_array_equal(back["qpos"], state["qpos"])
    _, untargeted = restore_latest(str(tmp_path / "ck"), None)  # as a result store restores
    assert untargeted["e"].shape == (2, 0) and untargeted["act"].dtype == np.float32


def test_key_neutral_field_keeps_earlier_checkpoint_keys():
    """A field added with ``key_neutral`` leaves the unit key of the config as it was
    before the field existed while it holds its default; any other value changes it."""
    import dataclasses

    from perceptjax.io import key_neutral, to_dict, unit_key

    @dataclasses.dataclass(frozen=True)
    class Before:
        a: float = 1.0
        inner: tuple = (1, 2)

    @dataclasses.dataclass(frozen=True)
    class After:
        a: float = 1.0
        inner: tuple = (1, 2)
        b: float = key_neutral(0.0)

    @dataclasses.dataclass(frozen=True)
    class Outer:
        child: After = After()

    assert unit_key("u", Before(), 3) == unit_key("u", After(), 3)
    assert unit_key("u", Before()) != unit_key("u", After(b=0.5))
    assert unit_key("u", {"child": to_dict(Before())}) == unit_key("u", Outer())
    assert to_dict(After()) == {"a": 1.0, "inner": [1, 2], "b": 0.0}  # results keep it


def test_resumed_history_keeps_a_metric_recorded_only_after_the_resume(tmp_path):
    """A history stored before a metric existed, then extended: the new metric is kept
    for the new iterations and NaN for the stored ones; the old metric is unchanged."""
    from perceptjax.io import Experiment

    step = lambda s, k: (s + 1.0, {"a": s, "b": jnp.stack([s, 2 * s])})
    only_a = lambda m: {"a": m["a"]}
    exp = Experiment(str(tmp_path), "t", progress=False)
    _, h2 = exp.train("u", step, jnp.zeros(()), jax.random.PRNGKey(0), 2, record=only_a)
    assert set(h2) == {"a", "seconds"}
    exp = Experiment(str(tmp_path), "t", progress=False)
    _, h4 = exp.train("u", step, jnp.zeros(()), jax.random.PRNGKey(0), 4)
    np.testing.assert_array_equal(h4["a"], [0.0, 1.0, 2.0, 3.0])
    assert h4["b"].shape == (4, 2)
    assert np.isnan(h4["b"][:2]).all()
    np.testing.assert_array_equal(h4["b"][2:], [[2.0, 4.0], [3.0, 6.0]])


def test_key_neutral_refused_in_a_named_tuple():
    from typing import NamedTuple

    from perceptjax.io import key_neutral, unit_key

    class Bad(NamedTuple):
        a: float = 1.0
        b: float = key_neutral(0.0)

    with pytest.raises(TypeError, match="dataclass fields"):
        unit_key("u", Bad())
