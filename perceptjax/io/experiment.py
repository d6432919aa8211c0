"""The shared experiment harness: resumable units and training loops, progress, outputs.

An experiment is a set of *units* (seeds × methods × tasks …). Each unit's result is a
pytree of arrays that is checkpointed with orbax as soon as it is complete, under a key
that carries the hash of the settings it depends on (:func:`unit_key`), so a re-run in the
same folder restores finished units, recomputes those whose settings changed and computes
the rest. Iterative units (a learner's training run) go through :meth:`Experiment.train`,
which checkpoints the learner state and the per-iteration history after every iteration
and resumes mid-run. The harness imports no learner or planner: the unit function and the
step function are arguments.

Usage::

    exp = Experiment(outdir, "tracking", total=len(units), progress=cfg.progress)
    for u in units:
        batches[u] = exp.unit(unit_key(u, cfg.local), lambda: episode_batch(...))
    exp.finish(results, table)          # results.json, table.txt, wall time
"""

import json
import os
import time
from collections.abc import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.io.checkpoint import CheckpointManager, ResultStore, settings_hash
from perceptjax.io.config import key_dict
from perceptjax.io.progress import Progress
from perceptjax.io.results import write_outputs

__all__ = ["Experiment", "unit_key"]


def unit_key(name: str, *settings) -> str:
    """``"<name>_<hash>"``: the checkpoint key of a unit whose result depends on
    ``settings`` (config objects, dicts or plain values; a field declared with
    :func:`perceptjax.io.config.key_neutral` is left out at its default)."""
    items = {str(i): key_dict(s) for i, s in enumerate(settings)}
    return f"{name}_{settings_hash(items)}"


class Experiment:
    """One run of an experiment in its output folder.

    Arguments:
      outdir: the run folder (Hydra's output dir); checkpoints go to ``outdir/checkpoints``.
      label: prefix of every progress line.
      total: number of progress steps (units, plus iterations of :meth:`train` runs).
      progress: print progress lines.
    """

    def __init__(self, outdir: str, label: str, total: int = 1, progress: bool = True):
        self.outdir, self.label = os.path.abspath(outdir), label
        os.makedirs(self.outdir, exist_ok=True)
        self.ckpt_dir = os.path.join(self.outdir, "checkpoints")
        self.progress = Progress(label, total, enabled=progress)
        self._store: ResultStore | None = None
        self._start = time.perf_counter()
        self.restored, self.computed = 0, 0
        self._earlier = self._read_clock()

    # -- units ---------------------------------------------------------------------------
    @property
    def store(self) -> ResultStore:
        if self._store is None:
            self._store = ResultStore(os.path.join(self.ckpt_dir, "units"), self.label)
        return self._store

    def unit(self, key: str, fn: Callable[[], object], name: str | None = None, describe=None):
        """The result of unit ``key``: restored from an earlier run in this folder, or
        ``fn()`` computed now and checkpointed before returning.

        Arguments:
          key: checkpoint key; build it with :func:`unit_key` so it carries the settings.
          fn: computes the result, a pytree of arrays (dicts of arrays restore exactly).
          name: display name in the progress line (default ``key``).
          describe: ``result -> str`` appended to the progress line.
        """
        hit = key in self.store.data
        t0 = time.perf_counter()
        result = self.store.get_or_run(key, fn)
        if hit:
            self.restored += 1
            what = "restored"
        else:
            self.computed += 1
            what = f"{time.perf_counter() - t0:.0f}s"
        msg = f"{name or key} ({what})"
        if describe is not None:
            msg += f": {describe(result)}"
        self.progress.update(message=msg)
        return result

    def expect(self, keys) -> int:
        """Announces a resume before any unit runs: how many of the run's unit ``keys``
        this folder's checkpoints hold (restored), how many are computed, and how many
        stored units belong to other settings (kept, not used). Returns the restored
        count; prints nothing in a fresh folder."""
        keys = list(dict.fromkeys(keys))
        stored = set(self.store.data)
        hits = sum(k in stored for k in keys)
        if stored:
            other = len(stored - set(keys))
            print(
                f"[{self.label}] resuming: {hits} of {len(keys)} units restored from "
                f"checkpoints, {len(keys) - hits} to compute"
                + (f" ({other} stored units of other settings not used)" if other else ""),
                flush=True,
            )
        return hits

    # -- iterative units -----------------------------------------------------------------
    def train(
        self,
        name: str,
        step: Callable,
        state,
        key: jax.Array,
        iterations: int,
        record: Callable[[Mapping], Mapping] | None = None,
        check: Callable[[int, Mapping], None] | None = None,
        describe: Callable[[int, Mapping], str] | None = None,
        checkpoint_every: int = 1,
    ):
        """Runs ``state, metrics = step(state, fold_in(key, it))`` for ``it < iterations``,
        resuming from ``checkpoints/<name>`` if an earlier run in this folder got further.

        The state is checkpointed (orbax) after every iteration and the recorded metrics
        (``record(metrics)``, default all of them, as NumPy, plus ``seconds``) are written
        beside it, so an interrupted run — or one re-run with more ``iterations`` — goes on
        where it stopped. ``name`` should carry the settings hash (:func:`unit_key`).

        Arguments:
          step: ``(state, key) -> (state, metrics)``, usually jitted.
          state: the initial state (also the structure a checkpoint is restored into).
          check: ``(iteration, metrics) -> None``, may raise (e.g. on non-finite values).
          describe: ``(iteration, record) -> str`` for the progress line.
          checkpoint_every: save the state every this many iterations (and after the
            last); a resume restarts after the last saved one, its history cut to match.
            More than 1 where the state is large (a replay buffer).

        Returns:
          ``(state, history)``: the final state and ``{metric: array [iterations, ...]}``
          (``state`` is None when the folder holds a run longer than ``iterations``: its
          history is cut, its later state not returned).
        """
        if int(checkpoint_every) < 1:
            raise ValueError(f"`checkpoint_every` must be >= 1; got {checkpoint_every}.")
        directory = os.path.join(self.ckpt_dir, name)
        mgr = CheckpointManager(directory, max_to_keep=1)
        hist_path = os.path.join(directory, "history.npz")
        rows: list[dict] = []
        saved_step, saved = mgr.restore_latest(state)
        if saved_step is not None and os.path.exists(hist_path):
            with np.load(hist_path) as old:
                hist = {k: old[k] for k in old.files}
            start = min(int(saved_step), iterations)  # the history never lags the state
            rows = [{k: v[i] for k, v in hist.items()} for i in range(start)]
            print(f"[{self.label}] {name}: resuming after iteration {start}", flush=True)
            self.progress.update(start, message=f"{name}: {start} iterations restored")
            if start < int(saved_step):  # fewer iterations asked for than stored
                mgr.close()
                return None, _stack(rows)
            state = jax.tree.map(jnp.asarray, saved)
        for it in range(len(rows), iterations):
            t0 = time.perf_counter()
            state, metrics = step(state, jax.random.fold_in(key, it))
            metrics = jax.tree.map(np.asarray, metrics)
            if check is not None:
                check(it, metrics)
            rec = dict(record(metrics) if record is not None else metrics)
            rec["seconds"] = np.asarray(time.perf_counter() - t0)
            rows.append({k: np.asarray(v) for k, v in rec.items()})
            _save_npz(hist_path, _stack(rows))  # history first: it never lags the state
            if (it + 1) % checkpoint_every == 0 or it + 1 == iterations:
                mgr.save(it + 1, state)
            self.progress.update(
                message=f"{name} iteration {it + 1}"
                + (f": {describe(it, rows[-1])}" if describe is not None else "")
            )
        mgr.close()
        return state, _stack(rows)

    # -- outputs -------------------------------------------------------------------------
    def _clock_path(self) -> str:
        return os.path.join(self.ckpt_dir, "wall_time.json")

    def _read_clock(self) -> float:
        try:
            with open(self._clock_path()) as fh:
                return float(json.load(fh)["seconds"])
        except (OSError, ValueError, KeyError):
            return 0.0

    def finish(self, results: dict, table: str) -> str:
        """Writes ``results.json`` (with ``seconds`` = wall time including resumed runs,
        ``seconds_this_run``, and the units restored / computed) and ``table.txt``,
        prints the table and checks, and closes the checkpoint store."""
        this_run = time.perf_counter() - self._start
        total = self._earlier + this_run
        results = {
            **results,
            "seconds": total,
            "seconds_this_run": this_run,
            "units_restored": self.restored,
            "units_computed": self.computed,
        }
        os.makedirs(self.ckpt_dir, exist_ok=True)
        with open(self._clock_path(), "w") as fh:
            json.dump({"seconds": total}, fh)
        path = write_outputs(self.outdir, self.label, results, table)
        if self.restored:
            print(
                f"[{self.label}] units: {self.restored} restored from checkpoints, "
                f"{self.computed} computed",
                flush=True,
            )
        self.close()
        return path

    def close(self) -> None:
        if self._store is not None:
            self._store.close()
            self._store = None


def _stack(rows: list[dict]) -> dict:
    """``{metric: [rows, ...]}``. A metric missing from some rows (a history stored before
    the metric was recorded, then resumed) is NaN there, so the newer rows keep it."""
    if not rows:
        return {}
    keys = list(dict.fromkeys(k for r in rows for k in r))
    out = {}
    for k in keys:
        if all(k in r for r in rows):
            out[k] = np.stack([r[k] for r in rows])
        else:
            fill = np.full(np.shape(next(r[k] for r in rows if k in r)), np.nan)
            out[k] = np.stack([np.asarray(r[k], float) if k in r else fill for r in rows])
    return out


def _save_npz(path: str, arrays: dict) -> None:
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)
