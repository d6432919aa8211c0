"""The examples run as a newcomer would run them, and learn."""

import json
import subprocess
import sys

import numpy as np
import pytest

ROOT = __file__.rsplit("/tests/", 1)[0]


@pytest.mark.slow  # end to end (about 40 s); the GPS learner's own tests cover the learning
def test_gps_point_mass_example_learns_and_writes_outputs(tmp_path):
    cmd = [sys.executable, f"{ROOT}/examples/gps_point_mass.py", str(tmp_path), "6"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads((tmp_path / "results.json").read_text())
    for alg in ("pilqr", "lqr_flm"):
        d = np.asarray(out["history"][alg][0]["final_distance"])  # [iterations, 4]
        assert d.shape == (6, 4)
        assert np.all(d[0] > 0.5)  # the corners start √2 from the goal
        assert np.all(d[-1] < 0.25), (alg, d[-1])
    assert (tmp_path / "table.txt").read_text().count("pilqr") == 4
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
