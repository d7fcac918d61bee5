"""Plug-ins: controllers, observers and detectors from other installed packages, found through entry points.

A package registers a class in its metadata (``pyproject.toml``)::

    [project.entry-points."deltaftc.controllers"]
    my_pd = "my_package.pd:MyPD"        # a deltaftc.interface.Controller subclass

    [project.entry-points."deltaftc.observers"]
    my_obs = "my_package.obs:MyObserver"  # a deltaftc.interface.Observer subclass

    [project.entry-points."deltaftc.detectors"]
    my_det = "my_package.det:MyDetector"  # a deltaftc.fdi.detection.Detector subclass

and scenarios and campaigns name it like a built-in (``controllers = ["my_pd"]``,
``[observer] type = "my_obs"``, ``[detection] type = "my_det"``; a detector runs in the Python
engine only, see `deltaftc.fdi.detection`).  It runs in the Python engine, and compiled when it declares its
law the way controllers/README.md describes.  The entry point's name is the registry name (it
must equal the class's `name`); a plug-in that claims a built-in's name is ignored (`IGNORED`).  A plug-in that fails to load
does not break the package: the error is kept, and only a scenario that names it is refused,
with the entry point and the error in the message.
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

CONTROLLER_GROUP = "deltaftc.controllers"
OBSERVER_GROUP = "deltaftc.observers"
DETECTOR_GROUP = "deltaftc.detectors"

# registry name -> why its plug-in could not be loaded (for the scenario's error message)
BROKEN: dict[str, str] = {}
# built-in name -> the plug-in that claimed it too and was ignored (the built-in wins)
IGNORED: dict[str, str] = {}


def discover(group: str, base: type, builtins: dict[str, Any]) -> dict[str, Any]:
    """The classes the installed packages register in the entry-point `group`, by name (each a
    subclass of `base` whose `name` is its entry point's); a broken one lands in `BROKEN`."""
    out: dict[str, Any] = {}
    for ep in entry_points(group=group):
        where = f"plug-in {ep.name!r} ({ep.value}, entry point group {group!r})"
        if ep.name in builtins:
            IGNORED[ep.name] = f"{where}: ignored, the name of a built-in"
            continue
        try:
            cls = ep.load()
        except Exception as exc:  # a broken plug-in must not break the package
            BROKEN[ep.name] = f"{where} failed to load: {type(exc).__name__}: {exc}"
            continue
        if not (isinstance(cls, type) and issubclass(cls, base)):
            BROKEN[ep.name] = f"{where} is not a subclass of {base.__module__}.{base.__name__}"
        elif getattr(cls, "name", None) != ep.name:
            BROKEN[ep.name] = f"{where}: its class's name is {getattr(cls, 'name', None)!r}"
        else:
            out[ep.name] = cls
    return out


def broken(name: str) -> str | None:
    """Why the plug-in `name` could not be loaded (None: no broken plug-in of that name)."""
    return BROKEN.get(name)
