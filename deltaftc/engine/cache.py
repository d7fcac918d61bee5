"""The compiled engine's on-disk cache, keyed by the content of the compiled sources.

numba's own cache (``cache=True``) files a function under a folder derived from its source file's
*path* and validates it by the file's modification time and size, so every fresh clone or
reinstall of the package compiles again.  Here a function is compiled with `cached_jit`, which
finds every module whose code numba compiles into it (the function, its closure and, transitively,
every function they call by name) and keys the cache by the hash of those modules' sources:

    <DELTAFTC_CACHE_DIR or ~/.cache/deltaftc>/numba-<numba version>-<content hash>/

`ContentCacheLocator` (registered with numba's cache implementation, claiming only functions
compiled here) puts the cache there and stamps it with the same hash, so a copy of the sources at
another path, with new modification times, loads the compiled code, and an edit recompiles.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

_MARK = "_deltaftc_cache"  # attribute on a function compiled by `cached_jit`: (cache folder, content hash)


def cache_root() -> Path:
    """The folder of every compiled-engine cache (DELTAFTC_CACHE_DIR, else ~/.cache/deltaftc)."""
    return Path(os.environ.get("DELTAFTC_CACHE_DIR") or Path.home() / ".cache" / "deltaftc")


def compiled_modules(fn: Callable[..., Any]) -> list[types.ModuleType]:
    """The modules whose code numba compiles into ``fn``: its own, its closure's and those of every
    Python function they reference by a global name, transitively (sorted by name)."""
    seen: set[int] = set()
    mods: dict[str, types.ModuleType] = {}
    todo = [fn]
    while todo:
        f = todo.pop()
        if id(f) in seen or not inspect.isfunction(f):
            continue
        seen.add(id(f))
        mod = sys.modules.get(f.__module__)
        if mod is not None and getattr(mod, "__file__", None):
            mods[mod.__name__] = mod
        todo.extend(c.cell_contents for c in f.__closure__ or ())
        for name in _names(f.__code__):
            obj = f.__globals__.get(name)
            if inspect.isfunction(obj):
                todo.append(obj)
            elif isinstance(obj, type) and issubclass(obj, tuple):  # NamedTuple records built in compiled code
                mod = sys.modules.get(obj.__module__)
                if mod is not None and getattr(mod, "__file__", None):
                    mods[mod.__name__] = mod
    return [mods[k] for k in sorted(mods)]


def _names(code: types.CodeType) -> set[str]:
    out = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            out |= _names(c)
    return out


def content_key(modules: list[types.ModuleType]) -> str:
    """Hash of the modules' names and sources."""
    h = hashlib.sha256()
    for m in modules:
        h.update(m.__name__.encode() + b"\0" + Path(m.__file__).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_dir(fn: Callable[..., Any]) -> Path:
    """Where `cached_jit` caches ``fn``."""
    import numba

    return cache_root() / f"numba-{numba.__version__}-{content_key(compiled_modules(fn))}"


def is_cached(fn: Callable[..., Any]) -> bool:
    """Whether ``fn`` has an index in its cache folder (compiled before, by this content)."""
    d = cache_dir(fn)
    stem = f"{Path(inspect.getfile(fn)).stem}.{fn.__qualname__}".replace("<", "").replace(">", "")
    return any(d.glob(f"{stem}-*.nbi"))


def cached_jit(fn: Callable[..., Any], **options: Any) -> Any:
    """``numba.njit(fn, cache=True, **options)`` cached by content (uncached when the folder is
    not writable: then it compiles in every process)."""
    import numba

    d = cache_dir(fn)
    try:
        d.mkdir(parents=True, exist_ok=True)
        cache = os.access(d, os.W_OK)
    except OSError:
        cache = False
    if cache:
        _register()
        setattr(fn, _MARK, (str(d), d.name))
    return numba.njit(cache=cache, **options)(fn)


def _register() -> None:
    from numba.core.caching import CacheImpl

    if ContentCacheLocator not in CacheImpl._locator_classes:
        CacheImpl._locator_classes.insert(0, ContentCacheLocator)


try:
    from numba.core.caching import _CacheLocator as _Base
except ImportError:  # pragma: no cover - numba is a dependency
    _Base = object


class ContentCacheLocator(_Base):
    """numba cache locator for functions compiled by `cached_jit`: the cache folder and the source
    stamp come from the content hash, not from the source file's path and modification time."""

    def __init__(self, py_func: Callable[..., Any], py_file: str):
        self._py_file = py_file  # numba reads these two in its warnings
        self._lineno = py_func.__code__.co_firstlineno
        self._dir, self._stamp = getattr(py_func, _MARK)

    def get_cache_path(self) -> str:
        return self._dir

    def get_source_stamp(self) -> str:
        return self._stamp

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Callable[..., Any], py_file: str) -> ContentCacheLocator | None:
        if getattr(py_func, _MARK, None) is None:
            return None  # not ours: numba's own locators take it
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self
