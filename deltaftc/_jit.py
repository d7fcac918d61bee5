"""`jitable`: mark a scalar function as compilable into the compiled engine (deltaftc.engine.kernel).

The function stays an ordinary Python function (the Python engine calls it as it is); numba's
``register_jitable`` only records that a jitted caller may compile it inline.  That is how the
compiled engine runs the *same* source as the Python engine -- one implementation, two ways to
execute it.  Without numba installed the decorator is the identity and only the Python engine runs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable[..., object])

try:
    from numba.extending import register_jitable as _register
except ImportError:  # pragma: no cover - numba is a dependency; this keeps the Python engine importable
    _register = None


def jitable(fn: F) -> F:
    return fn if _register is None else _register(fn)
