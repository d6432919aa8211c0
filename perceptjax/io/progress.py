"""Progress reporting for long loops (plain lines, safe in logs and CI)."""

import sys
import time


class Progress:
    """Prints ``[label] i/n (pct) elapsed, eta, message`` lines.

    Usage::

        prog = Progress("optimise", total=30)
        for i in range(30):
            ...
            prog.update(message=f"cost {c:.3g}")
    """

    def __init__(self, label: str, total: int, stream=None, enabled: bool = True):
        self.label, self.total, self.count = label, max(int(total), 1), 0
        self.stream = stream or sys.stdout
        self.enabled = enabled
        self.start = time.perf_counter()

    def update(self, n: int = 1, message: str = "") -> None:
        self.count += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.start
        eta = el / self.count * (self.total - self.count) if self.count else float("nan")
        pct = 100.0 * self.count / self.total
        print(
            f"[{self.label}] {self.count}/{self.total} ({pct:4.0f}%) "
            f"elapsed {el:6.1f}s eta {eta:6.1f}s {message}",
            file=self.stream,
            flush=True,
        )
