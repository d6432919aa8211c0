"""The process-wide JAX setup of the experiment entry points (perceptjax.io.runtime).

Each check runs in a fresh interpreter: what it tests is how JAX's backends are created.
"""

import os
import subprocess
import sys
import textwrap

import pytest

from perceptjax.io.runtime import CPU_POOL_ENV

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
pytestmark = pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity"), reason="needs Linux CPU affinity"
)


def _python(code: str, timeout: float, **env) -> subprocess.CompletedProcess:
    # the parent's guard settings stay out unless a test passes its own
    inherited = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", CPU_POOL_ENV)}
    environ = {**inherited, "JAX_PLATFORMS": "cpu", **env}
    return subprocess.run(
        [sys.executable, "-W", "ignore", "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env=environ,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_importing_perceptjax_creates_no_backend():
    """configure_jax can only size XLA's CPU pool before the backends exist, so no module
    may create a JAX array at import time."""
    out = _python(
        """
        import importlib, pkgutil
        import perceptjax
        from jax._src import xla_bridge
        for m in pkgutil.walk_packages(perceptjax.__path__, "perceptjax."):
            importlib.import_module(m.name)
            assert not xla_bridge.backends_are_initialized(), m.name
        print("ok")
        """,
        timeout=300,
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def test_configure_jax_default_sets_the_sequential_scheduler():
    out = _python(
        """
        import os
        from perceptjax.io.runtime import SEQUENTIAL_FLAG, configure_jax, xla_cpu_pool_threads
        configure_jax(compilation_cache=False)
        import jax.numpy as jnp
        float(jnp.ones(2).sum())
        print(SEQUENTIAL_FLAG in os.environ["XLA_FLAGS"].split(), xla_cpu_pool_threads())
        """,
        timeout=120,
        XLA_FLAGS="--xla_cpu_enable_fast_math=false",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    flag, threads = out.stdout.split()
    assert flag == "True"
    assert int(threads) == len(os.sched_getaffinity(0))  # the pool keeps its workers


def test_configure_jax_single_worker_pool_and_affinity_restored():
    out = _python(
        """
        import os
        before = os.sched_getaffinity(0)
        from perceptjax.io.runtime import configure_jax, xla_cpu_pool_threads
        configure_jax(compilation_cache=False)
        import jax.numpy as jnp
        float(jnp.linalg.cholesky(jnp.eye(3)[None].repeat(4, 0)).sum())
        tasks = os.listdir("/proc/self/task")
        restored = all(os.sched_getaffinity(int(t)) == before for t in tasks)
        print(xla_cpu_pool_threads(), restored)
        """,
        timeout=120,
        PERCEPTJAX_XLA_CPU_POOL="single",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["1", "True"]


@pytest.mark.parametrize("mode", ["sequential", "single"])
def test_configure_jax_late_call_warns(mode):
    out = _python(
        """
        import warnings
        import jax.numpy as jnp
        from perceptjax.io.runtime import configure_jax
        float(jnp.ones(2).sum())             # backends created first
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            configure_jax(compilation_cache=False)
        print(any("before it was called" in str(x.message) for x in w))
        """,
        timeout=120,
        PERCEPTJAX_XLA_CPU_POOL=mode,
        XLA_FLAGS="",
    )
    assert out.returncode == 0, out.stderr[-2000:]
    if mode == "sequential" or len(os.sched_getaffinity(0)) > 1:
        assert out.stdout.split() == ["True"]


def test_configure_jax_rejects_unknown_pool_mode(monkeypatch):
    from perceptjax.io.runtime import CPU_POOL_ENV, configure_jax

    monkeypatch.setenv(CPU_POOL_ENV, "many")
    with pytest.raises(ValueError, match="PERCEPTJAX_XLA_CPU_POOL"):
        configure_jax(compilation_cache=False)


DEADLOCK = """
import os
os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:2])  # two workers: two chains fill them
import jax, jax.numpy as jnp
from perceptjax.io.runtime import configure_jax
configure_jax(compilation_cache=False)

def body(c, _):   # two independent batched LAPACK chains of 1024 x 7 x 7
    a, b = c
    la = jnp.linalg.cholesky(a @ jnp.swapaxes(a, -1, -2) + 7 * jnp.eye(7))
    lb = jnp.linalg.cholesky(b @ jnp.swapaxes(b, -1, -2) + 7 * jnp.eye(7))
    xa = jax.scipy.linalg.solve_triangular(la, a, lower=True)
    xb = jax.scipy.linalg.solve_triangular(lb, b, lower=True)
    return (0.5 * a + 0.1 * xa, 0.5 * b + 0.1 * xb), None

k = jax.random.split(jax.random.PRNGKey(0), 2)
a, b = (jax.random.normal(kk, (1024, 7, 7)) for kk in k)
f = jax.jit(lambda a, b: jax.lax.scan(body, (a, b), None, length=2000)[0])
for _ in range(2):
    jax.block_until_ready(f(a, b))
print("ok")
"""


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sequential", "single"])
def test_batched_lapack_does_not_deadlock(mode):
    """Regression: with XLA's defaults (``PERCEPTJAX_XLA_CPU_POOL=shared``) this program
    hangs at 0 % CPU on two cores (measured 3 of 3 runs); with either guard it finishes
    (about 15-20 s)."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("the deadlock needs a pool of two or more workers")
    out = _python(DEADLOCK, timeout=240, PERCEPTJAX_XLA_CPU_POOL=mode, XLA_FLAGS="")
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


@pytest.mark.parametrize(
    "flags, in_effect",
    [
        ("--xla_cpu_enable_concurrency_optimized_scheduler=false", True),
        ("--xla_cpu_enable_concurrency_optimized_scheduler=0", True),
        ("--xla_cpu_enable_concurrency_optimized_scheduler=true", False),
        ("--xla_cpu_enable_concurrency_optimized_scheduler", False),
    ],
)
def test_sequential_scheduler_respects_the_users_flag(monkeypatch, flags, in_effect):
    from perceptjax.io.runtime import sequential_cpu_scheduler

    monkeypatch.setenv("XLA_FLAGS", flags)
    assert sequential_cpu_scheduler() is in_effect
    assert os.environ["XLA_FLAGS"] == flags  # left as the user set it
