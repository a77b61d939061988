"""numba's on-disk cache of the model, stamped with every source its compiled code depends on.

numba stamps a cached function with its own source file only: a change to a function it calls
from another file, or to a module-level constant it reads from one, is not seen (numba's
documented limit: "cache invalidation fails to recognize changes in symbols defined in another
file"). The kernel inlines the components' functions and compiles the offsets of
:mod:`sim_core.layout` in as constants, so an edited component or layout would go on running
from the old machine code, silently.

:func:`install` puts a cache locator first in numba's list for the functions of one package:
it keeps the cache where numba would put it (``NUMBA_CACHE_DIR``, else ``__pycache__`` beside
the source, else the user-wide cache) and stamps each function with the SHA-256 of the
package's compiled sources: every module that uses ``njit`` and every module of the package
they import, transitively. An edit to any of them recompiles the package's functions; an edit
anywhere else in the package (the CLI, the metrics, the sweeps) does not. A process that finds
a different stamp compiles again and replaces the index, as numba does for its own stamps.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import re
import threading
from pathlib import Path
from typing import Any, cast

from numba.core import caching

COMPILED = re.compile(r"\bnjit\b")
"""What marks a module of compiled functions."""

_lock = threading.Lock()


def _locators() -> list[Any]:
    """numba's cache locator classes, tried in order for each cached function."""
    return cast(list[Any], caching.CacheImpl._locator_classes)


def _module_file(package_dir: Path, name: str) -> Path | None:
    """The file of module ``name`` if it is in the package at ``package_dir``."""
    parts = name.split(".")
    if parts[0] != package_dir.name:
        return None
    path = package_dir.joinpath(*parts[1:])
    if (path / "__init__.py").is_file():
        return path / "__init__.py"
    if path.with_suffix(".py").is_file():
        return path.with_suffix(".py")
    return None


def _module_name(package_dir: Path, path: Path) -> str:
    relative = path.relative_to(package_dir).with_suffix("")
    parts = [package_dir.name, *relative.parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(package_dir: Path, path: Path) -> set[Path]:
    """The package's modules that ``path`` imports, with the packages above them."""
    here = _module_name(package_dir, path)
    is_package = path.name == "__init__.py"
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's own package up
                base = here.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    found: set[Path] = set()
    for name in names:
        parts = name.split(".")
        for k in range(1, len(parts) + 1):  # importing a.b.c runs a and a.b first
            file = _module_file(package_dir, ".".join(parts[:k]))
            if file is not None:
                found.add(file)
    return found


def compiled_sources(package_dir: Path) -> list[Path]:
    """The modules of the package whose code numba compiles or bakes in: those that use
    ``njit`` and every module of the package they import, transitively (sorted)."""
    package_dir = package_dir.resolve()
    todo = [p for p in package_dir.rglob("*.py") if COMPILED.search(p.read_text("utf-8"))]
    seen: set[Path] = set()
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        todo.extend(_imported(package_dir, path) - seen)
    return sorted(seen)


@functools.cache
def sources_stamp(package_dir: Path) -> str:
    """The SHA-256 of :func:`compiled_sources`, each file's path in the package and bytes."""
    digest = hashlib.sha256()
    for path in compiled_sources(package_dir):
        name = path.relative_to(package_dir.resolve()).as_posix().encode()
        data = path.read_bytes()
        digest.update(len(name).to_bytes(4, "little") + name)
        digest.update(len(data).to_bytes(8, "little") + data)
    return digest.hexdigest()


class _PackageLocator(caching._CacheLocator):
    """numba's own locator for a function of the package, with the package's stamp."""

    package_dir: Path

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return str(self._inner.get_cache_path())

    def get_source_stamp(self) -> tuple[str, str]:
        return ("compiled sources sha256", sources_stamp(self.package_dir))

    def get_disambiguator(self) -> str:
        return str(self._inner.get_disambiguator())

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> _PackageLocator | None:
        try:
            Path(py_file).resolve().relative_to(cls.package_dir)
        except ValueError:
            return None  # not the package's: numba's own locators take it
        for other in _locators():
            if issubclass(other, _PackageLocator):
                continue
            inner = other.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner)
        return None


def install(package_dir: Path) -> type[_PackageLocator]:
    """Stamp the cached functions of the package at ``package_dir`` with its compiled sources
    (idempotent; call it before the package's first ``njit(cache=True)``)."""
    package_dir = package_dir.resolve()
    with _lock:
        for cls in _locators():
            if issubclass(cls, _PackageLocator) and cls.package_dir == package_dir:
                return cls
        locator = type(
            f"PackageLocator_{package_dir.name}", (_PackageLocator,), {"package_dir": package_dir}
        )
        _locators().insert(0, locator)
        return locator


MODEL = install(Path(__file__).parent)
"""The locator of sim_core's own compiled functions (the kernel and its components)."""
