"""The docs stay in step with the code and the results: generated tables are current, the
API reference covers every ``__all__``, and the README keeps its shape. Fast (no JAX
compilation, no MkDocs build: ``.ci/run`` runs ``mkdocs build --strict``)."""

import importlib
import importlib.util
import os
import pkgutil
import subprocess
import sys

import pytest
import yaml

import perceptjax

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GENERATE = os.path.join(ROOT, "docs", "generate.py")
GENERATED = os.path.join(ROOT, "docs", "generated")
API = os.path.join(ROOT, "docs", "api")


def _generator():
    spec = importlib.util.spec_from_file_location("docs_generate", GENERATE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_generated_tables_are_current(tmp_path):
    """``python docs/generate.py`` reproduces docs/generated/ byte for byte: a table whose
    generator or input changed without regenerating fails here."""
    assert _generator().main(["--out", str(tmp_path)]) == 0
    fresh = sorted(os.listdir(tmp_path))
    assert sorted(f for f in os.listdir(GENERATED) if f.endswith(".md")) == fresh
    stale = []
    for f in fresh:
        with (
            open(tmp_path / f, encoding="utf-8") as a,
            open(os.path.join(GENERATED, f), encoding="utf-8") as b,
        ):
            if a.read() != b.read():
                stale.append(f)
    assert not stale, f"stale docs/generated/{stale}: run python docs/generate.py"


def test_generate_check_mode_without_jax(tmp_path):
    """``--check`` passes on the committed files, fails on a stale one, and the generator
    needs neither JAX nor the package."""
    code = f"""
import runpy, sys
sys.argv, rc = ["generate.py", "--check"], 0
try:
    runpy.run_path({GENERATE!r}, run_name="__main__")
except SystemExit as e:
    rc = e.code
assert "jax" not in sys.modules and "perceptjax" not in sys.modules, "generate.py imports jax"
sys.exit(rc)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    gen = _generator()
    assert gen.main(["--out", str(tmp_path)]) == 0
    (tmp_path / "pilqr.md").write_text("edited by hand\n")
    assert gen.main(["--check", "--out", str(tmp_path)]) == 1


def _documented() -> set[str]:
    """Identifiers of the ``::: identifier`` blocks of docs/api/*.md, plus
    ``identifier.member`` for each entry of a block's ``options: members:`` list."""
    out = set()
    for f in sorted(os.listdir(API)):
        if not f.endswith(".md"):
            continue
        with open(os.path.join(API, f), encoding="utf-8") as fh:
            lines = fh.read().splitlines()
        for i, line in enumerate(lines):
            if not line.startswith("::: "):
                continue
            ident = line[4:].strip()
            out.add(ident)
            block = []
            for nxt in lines[i + 1 :]:
                if nxt.strip() and not nxt.startswith("    "):
                    break
                block.append(nxt[4:])
            options = (yaml.safe_load("\n".join(block)) or {}).get("options") or {}
            members = options.get("members")
            if isinstance(members, list):
                out |= {f"{ident}.{m}" for m in members}
    return out


SUBPACKAGES = sorted(m.name for m in pkgutil.iter_modules(perceptjax.__path__) if m.ispkg)


@pytest.mark.parametrize("sub", SUBPACKAGES)
def test_api_reference_covers_all(sub):
    """Every name in every subpackage's ``__all__`` is documented in docs/api/."""
    module = importlib.import_module(f"perceptjax.{sub}")
    names = getattr(module, "__all__", None)
    assert names, f"perceptjax.{sub} has no __all__"
    documented = _documented()
    missing = [n for n in names if f"perceptjax.{sub}.{n}" not in documented]
    assert not missing, f"docs/api/{sub}.md does not document perceptjax.{sub}.{missing}"


def test_readme():
    """README: at most 8000 characters, the default experiment and the test command in its
    first half."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    assert len(text) <= 8000, f"README.md has {len(text)} characters (at most 8000)"
    for command in ("python experiments/selfcal.py", 'python -m pytest -m "not slow" -q'):
        assert command in text, f"README.md lacks `{command}`"
        assert text.index(command) < 4000, f"`{command}` is not near the top of README.md"
