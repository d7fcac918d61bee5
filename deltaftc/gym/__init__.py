"""The testbed as a Gymnasium environment (docs/gym.md): `deltaftc.gym.env.DeltaFTCEnv`.

Importing this package registers, in Gymnasium's registry::

    deltaftc/DeltaFTC-v0                 the paper's fault episode (scenario "paper")
    deltaftc/DeltaFTC-<Name>-v0          each built-in scenario (SensorFaults, LockedSlider, MixedFaults, ...)
    deltaftc/DeltaFTC-Campaign<Name>-v0  each built-in campaign: reset(seed=s) runs its drawn episode s

so that ``gymnasium.make("deltaftc/DeltaFTC-v0")`` and ``gymnasium.make_vec(..., num_envs=N)`` work
(or, without importing it first, ``gymnasium.make("deltaftc.gym:deltaftc/DeltaFTC-v0")``).
Gymnasium is an optional dependency (``pip install 'deltaftc[gym]'``).
"""

from __future__ import annotations

from deltaftc.config import read_toml
from deltaftc.resources import builtin_scenarios

ENTRY_POINT = "deltaftc.gym.env:DeltaFTCEnv"


def env_ids() -> dict[str, dict[str, str]]:
    """Registered id -> the environment's keyword arguments (one per built-in scenario and campaign)."""
    out: dict[str, dict[str, str]] = {"deltaftc/DeltaFTC-v0": {"scenario": "paper"}}
    for name, path in builtin_scenarios().items():
        data = read_toml(path, "scenario file")
        camel = "".join(w.capitalize() for w in name.split("_"))
        if "campaign" in data:
            if camel.startswith("Campaign"):
                out[f"deltaftc/DeltaFTC-{camel}-v0"] = {"campaign": name}
        elif "scenario" in data:
            out[f"deltaftc/DeltaFTC-{camel}-v0"] = {"scenario": name}
    return out


def register_envs() -> list[str]:
    """Register every id of `env_ids` (again: a no-op); returns the ids."""
    import gymnasium

    ids = env_ids()
    for env_id, kwargs in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=ENTRY_POINT, kwargs=kwargs)
    return list(ids)


try:
    register_envs()
except ImportError:  # pragma: no cover - gymnasium is the optional extra "gym"
    pass
