"""Episode draws: what episode i of a campaign runs (its plant, noise, fault and plant parameters).

Episode i's draws come from ``numpy.random.default_rng([campaign_seed, i, crc32(quantity)])``
only, so they do not depend on the number of workers, on the executor or on the order
episodes finish in, and adding a drawn quantity moves no other.
"""

from __future__ import annotations

import copy
import math
import zlib
from collections.abc import Iterable
from typing import Any

import numpy as np

from deltaftc.campaign.distributions import Dist
from deltaftc.campaign.spec import CampaignSpec
from deltaftc.errors import ConfigError
from deltaftc.model.robot import DeltaRobot
from deltaftc.scenario.scenario import parse_scenario


def _rng(seed: int, index: int, quantity: str) -> np.random.Generator:
    """One independent stream per (campaign seed, episode, quantity): adding a draw moves no other."""
    return np.random.default_rng([seed, index, zlib.crc32(quantity.encode())])


def _draw(spec: CampaignSpec, index: int, quantity: str, dist: Dist) -> Any:
    """Episode ``index``'s value of ``quantity``, drawn from ``dist`` on its own stream."""
    return dist.sample(_rng(spec.seed, index, quantity))


def _fmt(x: float) -> str:
    """A float as exact text (a drawn scale written into a fault expression)."""
    return repr(float(x))


def draw_episode(spec: CampaignSpec, index: int) -> dict[str, Any]:
    """Episode `index`'s drawn parameters (flat, as in the results) and its scenario dict.

    Returns ``{"columns": {...}, "scenario": dict, "params": {...}}``.
    """
    raw = copy.deepcopy(spec.scenario_raw)
    if spec.trajectory is not None:
        raw["trajectory"] = copy.deepcopy(spec.trajectory)
    cols: dict[str, Any] = {}
    variant = _draw(spec, index, "plant", spec.plant)
    seed = int(_draw(spec, index, "noise_seed", spec.noise_seed))
    raw["scenario"]["plant"] = variant
    raw["scenario"]["seed"] = seed
    cols["plant"] = variant
    cols["seed"] = seed
    if spec.noise_std is not None:
        std = float(_draw(spec, index, "encoder_noise_std", spec.noise_std))
        raw.setdefault("sensors", {})["encoder_noise_std"] = std
    cols["encoder_noise_std"] = float(raw.get("sensors", {}).get("encoder_noise_std", 1e-5))

    if spec.fault is not None:
        F = spec.fault
        ftype = _draw(spec, index, "fault.type", F["type"])
        onset = float(_draw(spec, index, "fault.onset", F["onset"]))
        nu = _draw(spec, index, "fault.nu", F["nu"])
        nu = "inf" if nu == "inf" else float(nu)
        fd: dict[str, Any] = {"type": ftype, "onset": onset, "nu": nu}
        channel: int | None = None
        if ftype == "expression":
            assert spec.fault_template is not None
            mag = float(_draw(spec, index, "fault.scale", F["scale"]))
            tmpl = spec.fault_template
            fd["label"] = f"{tmpl.get('label', 'expression')} x{mag:.3g}"
            fd["expr"] = [e if e.strip() in ("", "0", "0.0") else f"({_fmt(mag)})*({e})" for e in tmpl["expr"]]
        else:
            channel = int(_draw(spec, index, "fault.channel", F["channel"]))
            fd["channel"] = channel
            key = {"bias": "bias", "loss_of_effectiveness": "k", "stuck": "stuck"}[ftype]
            mag = float(_draw(spec, index, f"fault.{key}", F[key]))
            fd["k" if ftype == "loss_of_effectiveness" else "value"] = mag
            fd["label"] = ftype
        raw.setdefault("faults", {})["actuator"] = [fd]
        cols.update(
            fault_type=ftype,
            fault_channel=channel,
            fault_onset=onset,
            fault_nu=math.inf if nu == "inf" else nu,
            fault_magnitude=mag,
        )
    else:
        fl = raw.get("faults", {}).get("actuator", [])
        f0 = fl[0] if fl else {}
        nu = f0.get("nu", "inf") if f0 else None
        cols.update(
            fault_type=f0.get("type"),
            fault_channel=f0.get("channel"),
            fault_onset=f0.get("onset"),
            fault_nu=None if nu is None else (math.inf if nu == "inf" else float(nu)),
            fault_magnitude=f0.get("value", f0.get("k", 1.0 if f0.get("type") == "expression" else None)),
        )

    params: dict[str, float] = {}
    for name, (mode, dist) in spec.params.items():
        x = float(_draw(spec, index, f"params.{name}", dist))
        params[name] = x * spec.nominal_params[name] if mode == "scale" else x
    for name in spec.params:
        cols[f"param_{name}"] = params[name]
    return {"columns": cols, "scenario": raw, "params": params}


def episode_payloads(spec: CampaignSpec, indices: Iterable[int]) -> list[dict[str, Any]]:
    """The self-contained work items (plain, picklable dicts) of the episodes ``indices``, each
    validated here, before any work starts.

    A payload holds the episode's ``index``, the ``campaign`` name, its ``source`` (for errors),
    its drawn ``scenario`` dict, the ``controllers`` and ``duration`` to run, the drawn plant
    ``params`` and the drawn ``columns`` of its results rows.
    """
    robot = DeltaRobot.default()
    out = []
    for i in indices:
        d = draw_episode(spec, i)
        src = f"{spec.scenario_path} (campaign {spec.source}, episode {i})"
        # The trajectory is the same in every episode and was checked with the spec: validate the
        # drawn parts against its end points only (a 176-point workspace check per episode is slow).
        check = dict(d["scenario"])
        tr = check.get("trajectory", {})
        if tr.get("mode", "points") == "points" and len(tr.get("times", [])) > 2:
            check["trajectory"] = {
                **tr,
                "times": [tr["times"][0], tr["times"][-1]],
                "points": [tr["points"][0], tr["points"][-1]],
            }
        try:
            parse_scenario(check, src, robot)
        except ConfigError as exc:
            raise ConfigError(f"{spec.source}: episode {i}: the drawn parameters are rejected: {exc}") from None
        out.append(
            {
                "index": int(i),
                "campaign": spec.name,
                "source": src,
                "scenario": d["scenario"],
                "controllers": list(spec.controllers),
                "duration": spec.duration,
                "params": d["params"],
                "columns": d["columns"],
            }
        )
    return out
