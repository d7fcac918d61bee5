"""Where the data shipped with the package lives: the robot model and the built-in scenarios.

The repository keeps them in its top-level ``models/`` and ``scenarios/`` folders; installed, they are
the package data of ``deltaftc.models`` and ``deltaftc.scenarios``.  Every module finds them here.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from deltaftc.errors import ConfigError

MODEL_DIR = Path(str(files("deltaftc.models"))) / "delta3p2us"
PARAMS_FILE = MODEL_DIR / "params.toml"
SCENARIO_DIR = Path(str(files("deltaftc.scenarios")))
DEFAULT_SCENARIO = SCENARIO_DIR / "paper.toml"


def builtin_scenarios() -> dict[str, Path]:
    """Built-in episode scenarios and campaign specs by name (file stem), sorted."""
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def scenario_path(name_or_path: str | Path) -> Path:
    """A scenario (or campaign spec) file: an existing path, else a built-in name (``paper``,
    ``sensor_faults``; with or without ``.toml``)."""
    p = Path(name_or_path)
    if p.exists() or p.suffix == ".toml" and (p.parent != Path(".") or not (SCENARIO_DIR / p.name).exists()):
        return p
    stem = p.name[: -len(".toml")] if p.name.endswith(".toml") else p.name
    known = builtin_scenarios()
    if str(p.parent) == "." and stem in known:
        return known[stem]
    raise ConfigError(f"{name_or_path}: no such file, and not a built-in scenario (built-in: {', '.join(known)})")
