"""Per-process memos: one bounded, thread-safe least-recently-used cache for everything a process
makes once and reuses (references, MjModels, loop closures, fault-free bands, tuned gains, ...).

A `Memo` holds at most ``maxsize`` values; a new one pushes out the least recently used.  Under
concurrent `Memo.get_or_make` calls for one key, ``make`` runs once and every caller gets its value;
calls for different keys make their values concurrently; a forked child starts with fresh locks
(a thread of the parent's that held one is not in the child) and the parent's values.  `memo` wraps a function of hashable
arguments in one.  A key part that stands for an object by identity is an `Identity`: it holds the
object weakly and can never equal the key of another object, even one that reuses a dead object's
``id()``.

Standard library only, importable from every layer of the package.
"""

from __future__ import annotations

import functools
import os
import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any, Generic, TypeVar, cast

__all__ = ["Identity", "Memo", "memo"]

V = TypeVar("V")
F = TypeVar("F", bound=Callable[..., Any])

_MISSING = object()
_KWARGS = object()  # parts a call's keyword arguments from its positional ones in a `memo` key


class Identity:
    """A key for one object by identity, held weakly.

    Parameters
    ----------
    obj
        Any object that takes a weak reference.

    Notes
    -----
    Two keys are equal while they stand for the same live object.  Once it is gone a key equals
    only itself, so a new object that gets the dead one's ``id()`` makes a new key: a memo entry
    under the dead key is never found again (it ages out of its memo).
    """

    __slots__ = ("__weakref__", "_hash", "_ref")

    def __init__(self, obj: Any) -> None:
        self._ref = weakref.ref(obj)
        self._hash = id(obj)

    def __hash__(self) -> int:
        return self._hash

    def __eq__(self, other: object) -> bool:
        if self is other:
            return True
        if not isinstance(other, Identity):
            return NotImplemented
        obj = self._ref()
        return obj is not None and obj is other._ref()

    def __call__(self) -> Any:
        """The object, or None once it is gone."""
        return self._ref()

    def __repr__(self) -> str:
        obj = self._ref()
        return f"Identity(<dead {self._hash:#x}>)" if obj is None else f"Identity({type(obj).__name__} {self._hash:#x})"


class Memo(Generic[V]):
    """A bounded least-recently-used memo, safe to share between threads.

    Parameters
    ----------
    maxsize
        The most values held (>= 1); a new value pushes out the least recently used one.

    Examples
    --------
    >>> squares = Memo(maxsize=2)
    >>> squares.get_or_make(3, lambda: 9)
    9
    >>> len(squares)
    1
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self._data: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()
        self._making: dict[Hashable, list[Any]] = {}  # key -> [its lock, callers waiting on it]
        _LIVE.add(self)

    def get_or_make(self, key: Hashable, make: Callable[[], V]) -> V:
        """The value under ``key``, made by ``make()`` (and kept) when there is none.

        Parameters
        ----------
        key
            A hashable key.
        make
            Makes the value; called without the memo's lock held, once per key among concurrent
            callers (a caller that waited gets the value made; if ``make`` raises, nothing is kept
            and the next caller makes it again).

        Returns
        -------
        The value, shared by every caller (do not modify it).
        """
        with self._lock:
            value = self._hit(key)
            if value is not _MISSING:
                return value
            slot = self._making.get(key)
            if slot is None:
                slot = self._making[key] = [threading.Lock(), 0]
            slot[1] += 1
        try:
            with slot[0]:
                with self._lock:
                    value = self._hit(key)
                if value is not _MISSING:
                    return value
                value = make()
                self.put(key, value)
                return value
        finally:
            with self._lock:
                slot[1] -= 1
                if slot[1] == 0 and self._making.get(key) is slot:
                    del self._making[key]

    def get(self, key: Hashable, default: Any = None) -> Any:
        """The value under ``key`` (now the most recently used), else ``default``."""
        with self._lock:
            value = self._hit(key)
        return default if value is _MISSING else value

    def put(self, key: Hashable, value: V) -> None:
        """Keep ``value`` under ``key`` (replacing any), pushing out the least recently used beyond `maxsize`."""
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def clear(self) -> None:
        """Forget every value."""
        with self._lock:
            self._data.clear()

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._data

    def keys(self) -> list[Hashable]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._data)

    def _hit(self, key: Hashable) -> Any:
        """The value under key, marked most recently used, else _MISSING (caller holds the lock)."""
        value = self._data.get(key, _MISSING)
        if value is not _MISSING:
            self._data.move_to_end(key)
        return value

    def __repr__(self) -> str:
        return f"Memo({len(self._data)}/{self.maxsize})"

    def _after_fork(self) -> None:
        """In a forked child: fresh locks (the parent's threads, which may have held them, are not
        in the child) and nothing in the making; the values are kept."""
        self._lock = threading.Lock()
        self._making = {}


_LIVE: weakref.WeakSet[Memo[Any]] = weakref.WeakSet()  # every memo, for a forked child's fresh locks


def _after_fork_in_child() -> None:
    for m in list(_LIVE):
        m._after_fork()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def memo(maxsize: int) -> Callable[[F], F]:
    """Decorator: memoize a function of hashable arguments in a `Memo` of ``maxsize`` values.

    Parameters
    ----------
    maxsize
        The most results held.

    Returns
    -------
    A decorator.  The wrapped function has the memo as ``.memo`` and ``.cache_clear()`` to empty it.

    Examples
    --------
    >>> @memo(maxsize=4)
    ... def double(x):
    ...     return 2 * x
    >>> double(21), len(double.memo)
    (42, 1)
    """

    def wrap(fn: F) -> F:
        store: Memo[Any] = Memo(maxsize)

        @functools.wraps(fn)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            key = (args, _KWARGS, tuple(sorted(kwargs.items()))) if kwargs else args
            return store.get_or_make(key, lambda: fn(*args, **kwargs))

        wrapper.memo = store
        wrapper.cache_clear = store.clear
        return cast(F, wrapper)

    return wrap
