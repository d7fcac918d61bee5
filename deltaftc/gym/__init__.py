"""The testbed as a Gymnasium environment (docs/gym.md): `deltaftc.gym.env.DeltaFTCEnv`.

Importing this package registers, in Gymnasium's registry::

    deltaftc/DeltaFTC-v1                 the paper's fault episode (scenario "paper")
    deltaftc/DeltaFTC-<Name>-v1          each built-in scenario (SensorFaults, LockedSlider, MixedFaults, ...)
    deltaftc/DeltaFTC-Campaign<Name>-v1  each built-in campaign: reset(seed=s) runs its drawn episode s

each with ``max_episode_steps`` (its episode's control periods) and a ``vector_entry_point``
(`deltaftc.gym.vector.DeltaFTCVectorEnv`, the batched compiled step), so that
``gymnasium.make("deltaftc/DeltaFTC-v1")`` and ``gymnasium.make_vec(..., num_envs=N)`` work.
Without importing it first, Gymnasium's module prefix does it:
``gymnasium.make("deltaftc.gym:deltaftc/DeltaFTC-v1")``.  (Gymnasium >= 1.0 loads no plug-in entry
points at import, so a registry entry cannot appear without an import of this package; docs/gym.md.)
Versions: docs/gym.md, "Changelog".  Gymnasium is an optional dependency (``pip install 'deltaftc[gym]'``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from deltaftc.config import read_toml
from deltaftc.resources import builtin_scenarios

__all__ = ["ENTRY_POINT", "VECTOR_ENTRY_POINT", "VERSION", "env_ids", "register_envs"]

ENTRY_POINT = "deltaftc.gym.env:DeltaFTCEnv"
VECTOR_ENTRY_POINT = "deltaftc.gym.vector:DeltaFTCVectorEnv"
VERSION = 1  # the ids' version (docs/gym.md, "Changelog")
_DT_CONTROL = 0.001  # s, the scenario files' default control period (scenario.py)


def _periods(path: Path, data: dict[str, Any]) -> int:
    """Control periods of a built-in scenario's or campaign's episode (as prepare_episode counts them)."""
    if "campaign" in data:
        camp = data["campaign"]
        sc_path = path.parent / camp["scenario"]
        sc = read_toml(sc_path, "scenario file")["scenario"]
        duration = float(camp.get("duration", sc["duration"]))
    else:
        sc = data["scenario"]
        duration = float(sc["duration"])
    return int(round(duration / float(sc.get("dt_control", _DT_CONTROL))))


def env_ids() -> dict[str, dict[str, Any]]:
    """Registered id -> its registration: the environment's keyword arguments and max_episode_steps
    (one per built-in scenario and campaign)."""
    out: dict[str, dict[str, Any]] = {}
    for name, path in builtin_scenarios().items():
        data = read_toml(path, "scenario file")
        camel = "".join(w.capitalize() for w in name.split("_"))
        if "campaign" in data:
            if not camel.startswith("Campaign"):
                continue
            kwargs = {"campaign": name}
        elif "scenario" in data:
            kwargs = {"scenario": name}
        else:
            continue
        entry = {"kwargs": kwargs, "max_episode_steps": _periods(path, data)}
        out[f"deltaftc/DeltaFTC-{camel}-v{VERSION}"] = entry
        if name == "paper":
            out[f"deltaftc/DeltaFTC-v{VERSION}"] = entry
    return dict(sorted(out.items()))


def register_envs() -> list[str]:
    """Register every id of `env_ids` (again: a no-op); returns the ids."""
    import gymnasium

    ids = env_ids()
    for env_id, entry in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                               max_episode_steps=entry["max_episode_steps"], kwargs=entry["kwargs"])  # fmt: skip
    return list(ids)


try:
    register_envs()
except ImportError:  # pragma: no cover - gymnasium is the optional extra "gym"
    pass
