"""numba's on-disk cache sees an edit to any source the compiled code depends on
(:mod:`sim_core.numba_cache`), where numba alone sees only the function's own file.

A small package built in the test (a constant, an inlined helper in another file, the compiled
function that calls it, and a module the compiled code does not import) is run in fresh
processes on one cache directory, editing one file between runs; and the model's own compiled
functions are checked to carry the model's stamp.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, cast

import pytest

import sim_core
from sim_core import numba_cache

REPO = Path(__file__).resolve().parents[2]
MODEL_DIR = Path(sim_core.__file__).resolve().parent

TOY = {
    "__init__.py": (
        "from pathlib import Path\n"
        "from sim_core.numba_cache import install\n"
        "install(Path(__file__).parent)\n"
    ),
    "consts.py": "SCALE = 2.0\n",
    "helpers.py": (
        "from numba import njit\n"
        "from .consts import SCALE\n\n"
        "@njit(cache=True, inline='always')\n"
        "def scaled(x):\n"
        "    return SCALE * x\n"
    ),
    "model.py": (
        "from numba import njit\n"
        "from toy_model import helpers\n\n"
        "@njit(cache=True)\n"
        "def f(x):\n"
        "    return helpers.scaled(x) + 1.0\n"
    ),
    "report.py": "TITLE = 'toy'\n",
}
RUN = (
    "import json, toy_model.model as m, toy_model.report\n"
    "value = m.f(1.0)\n"
    "s = m.f.stats\n"
    "print(json.dumps({'value': value, 'hits': sum(s.cache_hits.values()),"
    " 'misses': sum(s.cache_misses.values())}))\n"
)


def _run(root: Path) -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env["NUMBA_CACHE_DIR"] = str(root / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(root), str(REPO)])
    done = subprocess.run(
        [sys.executable, "-c", RUN], cwd=root, env=env, capture_output=True, text=True,
        timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result: dict[str, Any] = json.loads(done.stdout)
    return result


def _edit(root: Path, name: str, old: str, new: str) -> None:
    path = root / "toy_model" / name
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


@pytest.mark.integration
def test_an_edit_to_a_constant_or_a_helper_in_another_file_recompiles_nothing_else_does(
    tmp_path: Path,
) -> None:
    package = tmp_path / "toy_model"
    package.mkdir()
    for name, text in TOY.items():
        (package / name).write_text(text)

    assert _run(tmp_path) == {"value": 3.0, "hits": 0, "misses": 1}  # compiled, saved
    assert _run(tmp_path) == {"value": 3.0, "hits": 1, "misses": 0}  # loaded from the cache
    _edit(tmp_path, "consts.py", "SCALE = 2.0", "SCALE = 5.0")  # a constant compiled in
    assert _run(tmp_path) == {"value": 6.0, "hits": 0, "misses": 1}
    _edit(tmp_path, "helpers.py", "return SCALE * x", "return SCALE * x - 0.5")  # inlined
    assert _run(tmp_path) == {"value": 5.5, "hits": 0, "misses": 1}
    assert _run(tmp_path) == {"value": 5.5, "hits": 1, "misses": 0}
    _edit(tmp_path, "report.py", "'toy'", "'toy model'")  # not part of the compiled code
    assert _run(tmp_path) == {"value": 5.5, "hits": 1, "misses": 0}


def test_the_models_stamp_covers_the_kernel_its_components_and_the_layout_only() -> None:
    sources = {p.relative_to(MODEL_DIR).as_posix() for p in numba_cache.compiled_sources(MODEL_DIR)}
    compiled = {
        p.relative_to(MODEL_DIR).as_posix()
        for p in MODEL_DIR.rglob("*.py")
        if "njit(" in p.read_text() and p.name != "numba_cache.py"
    }
    assert {"kernel.py", "components/_util.py", "components/fuel_cell.py"} <= compiled
    assert compiled <= sources
    assert "layout.py" in sources  # its offsets are compiled into the kernel as constants
    assert not sources & {"cli.py", "params.py", "matrix.py", "sweep/chunk.py", "bench.py"}


def test_every_cached_function_of_the_model_carries_the_models_stamp() -> None:
    from numba.core.dispatcher import Dispatcher

    import sim_core.kernel  # noqa: F401  (the kernel and every component)

    dispatchers = [
        value
        for name, module in list(sys.modules.items())
        if name == "sim_core" or name.startswith("sim_core.")
        for value in vars(module).values()
        if isinstance(value, Dispatcher)
    ]
    assert len(dispatchers) > 30
    stamp = ("compiled sources sha256", numba_cache.sources_stamp(MODEL_DIR))
    for dispatcher in dispatchers:
        locator = cast(Any, dispatcher)._cache._impl.locator
        assert isinstance(locator, numba_cache.MODEL), dispatcher.py_func.__qualname__
        assert locator.get_source_stamp() == stamp
