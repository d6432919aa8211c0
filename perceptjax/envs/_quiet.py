"""Imports MuJoCo MJX without the notices it prints about optional GPU backends.

``mujoco.mjx`` prints ``Failed to import warp: ...`` and ``Failed to import mujoco_warp:
...`` on stdout when the optional Warp backend is not installed; perceptjax does not use
that backend, so the two lines are dropped (anything else printed is passed through).
"""

import contextlib
import io
import sys

_NOTICES = ("Failed to import warp", "Failed to import mujoco_warp")


def import_mjx() -> None:
    """Imports ``mujoco.mjx`` once, dropping its optional-backend notices."""
    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        import mujoco.mjx  # noqa: F401
    for line in buf.getvalue().splitlines():
        if not line.startswith(_NOTICES):
            print(line)


import_mjx()
