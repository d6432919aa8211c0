"""JSON results writer and plain-text tables."""

import json
import math
import os
from collections.abc import Mapping, Sequence

import numpy as np


def to_jsonable(obj):
    """Converts NumPy/JAX arrays, scalars, tuples and NamedTuples into JSON-able objects.

    Non-finite floats become ``None`` (JSON has no NaN), so a result file never carries a
    silent NaN that a reader parses as a number.
    """
    if hasattr(obj, "_asdict"):
        return to_jsonable(obj._asdict())
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, str | bool) or obj is None:
        return obj
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        return v if math.isfinite(v) else None
    if hasattr(obj, "__array__"):
        arr = np.asarray(obj)
        if arr.ndim == 0:
            return to_jsonable(arr.item())
        return [to_jsonable(v) for v in arr.tolist()]
    if isinstance(obj, Sequence):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"cannot convert {type(obj).__name__} to JSON")


def write_json(path: str, data) -> str:
    """Writes ``data`` as indented JSON atomically (write to a temp file, then rename)."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(to_jsonable(data), fh, indent=2)
    os.replace(tmp, path)
    return path


def format_table(rows: Sequence[Mapping], columns: Sequence[str], floatfmt: str = ".4g") -> str:
    """A fixed-width text table of ``rows`` (dicts) with the given ``columns``."""

    def cell(v):
        if isinstance(v, float | np.floating):
            return format(float(v), floatfmt)
        return str(v)

    body = [[cell(r.get(c, "")) for c in columns] for r in rows]
    widths = [
        max(len(c), *(len(b[i]) for b in body)) if body else len(c) for i, c in enumerate(columns)
    ]
    line = "  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))
    sep = "  ".join("-" * w for w in widths)
    out = [line, sep]
    out += ["  ".join(v.ljust(w) for v, w in zip(b, widths, strict=True)) for b in body]
    return "\n".join(out)


def write_outputs(outdir: str, label: str, results: Mapping, table: str) -> str:
    """Writes an experiment's ``results.json`` and ``table.txt`` into ``outdir`` and prints
    the table, its checks and what was written. Returns the JSON path."""
    path = write_json(os.path.join(outdir, "results.json"), results)
    with open(os.path.join(outdir, "table.txt"), "w") as fh:
        fh.write(table + "\n")
    print(table)
    print(f"[{label}] checks: {results.get('checks')}")
    n = len(results.get("plots", ()))
    print(f"[{label}] wrote {outdir}/results.json, table.txt and {n} plots")
    return path
