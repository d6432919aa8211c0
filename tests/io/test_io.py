import json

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
