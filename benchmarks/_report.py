"""``--json PATH`` of the benchmarks: one JSON per machine kind, holding every benchmark
part measured there, each with its command.

``benchmarks/results/<kind>.json`` (``cpu-2core``, ``nvidia-h200``, …; :func:`machine_kind`)
is ``{"kind", "machine", "parts": {part: {"command", "machine", "rows"}}}``; a run replaces
the parts it measured and keeps the others, so several benchmarks (or one benchmark with
other settings) fill one file. ``docs/generate.py`` renders the performance page from
these files.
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
        "x64": bool(jax.config.jax_enable_x64),
        "device": jax.devices()[0].device_kind,
    }


def best_of_interleaved(fns, repeats: int = 10) -> list[float]:
    """Best wall times (s) of several functions timed in turn, so that load which comes and
    goes hits all of them alike; each is run once first (compilation)."""
    import time

    import jax

    for fn in fns:
        jax.block_until_ready(fn())
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def _plain(v):
    """Python scalars for NumPy / JAX scalars (``json`` cannot write them)."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if hasattr(v, "item"):
        return v.item()
    return v


def machine_kind(m: dict | None = None) -> str:
    """``cpu-<cores>core`` on a CPU backend, else the device name (``nvidia-h200``)."""
    m = m or machine()
    if m["backend"] == "cpu":
        return f"cpu-{m['cores']}core"
    return "-".join(str(m["device"]).lower().replace("_", " ").split())


def write_json(path: str, script: str, argv: list[str] | None, rows: list[dict]) -> None:
    """Merges this run's rows into the machine-kind file ``path``: every ``part`` of
    ``rows`` (each row names its part) replaces that part there; ``script`` is the
    benchmark's ``__file__``, ``argv`` its arguments (``None``: ``sys.argv[1:]``). Refuses
    a file of another machine kind."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = f"python benchmarks/{os.path.basename(script)} {shlex.join(argv)}".strip()
    m = machine()
    kind = machine_kind(m)
    doc = {"kind": kind, "machine": m, "parts": {}}
    if os.path.exists(path):
        with open(path) as fh:
            old = json.load(fh)
        if old.get("kind") != kind:
            raise SystemExit(
                f"--json {path}: that file holds results of machine kind {old.get('kind')!r}, "
                f"this machine is {kind!r}; write to benchmarks/results/{kind}.json"
            )
        doc["parts"] = old.get("parts", {})
    new: dict[str, dict] = {}
    for row in _plain(rows):
        part = row.get("part", os.path.basename(script))
        entry = new.setdefault(part, {"command": command, "machine": m, "rows": []})
        entry["rows"].append({k: v for k, v in row.items() if k != "part"})
    doc["parts"].update(new)
    doc["machine"] = m
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=True)
        fh.write("\n")
    print(f"[bench] wrote {len(rows)} rows to {path} ({kind})")
