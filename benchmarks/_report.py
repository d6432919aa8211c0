"""``--json PATH`` of the benchmarks: the command, the machine and the measured rows.

The file is the input of ``docs/generate.py``'s performance page: ``rows`` is a list of
dicts, each with a ``part`` naming the table it belongs to.
"""

import json
import os
import platform
import shlex
import sys


def _cpu() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict:
    """Python, platform, CPU, the jax / jaxlib / mujoco versions and jax's device."""
    import jax
    import jaxlib

    try:
        import mujoco

        mj = mujoco.__version__
    except ImportError:
        mj = None
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu": _cpu(),
        "cores": cores,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "mujoco": mj,
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
    }


def _plain(v):
    """Python scalars for NumPy / JAX scalars (``json`` cannot write them)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "item"):
        return v.item()
    return v


def write_json(path: str, script: str, argv: list[str] | None, rows: list[dict]) -> None:
    """Writes ``{"command", "machine", "rows"}`` to ``path``; ``script`` is the benchmark's
    ``__file__``, ``argv`` its arguments (``None``: ``sys.argv[1:]``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = f"python benchmarks/{os.path.basename(script)} {shlex.join(argv)}".strip()
    out = {"command": command, "machine": machine(), "rows": _plain(rows)}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1, allow_nan=True)
        fh.write("\n")
    print(f"[bench] wrote {path}")
