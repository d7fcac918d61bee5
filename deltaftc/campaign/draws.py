"""Episode draws: what episode i of a campaign runs (its plant variant and parameters, noise and faults).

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
from deltaftc.sim.fault_kinds import EXPRESSION, FAULT_KINDS
from deltaftc.sim.plant_params import PARAMETERS, PlantParams


def _rng(seed: int, index: int, quantity: str) -> np.random.Generator:
    """One independent stream per (campaign seed, episode, quantity): adding a draw moves no other."""
    return np.random.default_rng([seed, index, zlib.crc32(quantity.encode())])


def _draw(spec: CampaignSpec, index: int, quantity: str, dist: Dist) -> Any:
    """Episode ``index``'s value of ``quantity``, drawn from ``dist`` on its own stream."""
    return dist.sample(_rng(spec.seed, index, quantity))


def _fmt(x: float) -> str:
    """A float as exact text (a drawn scale written into a fault expression)."""
    return repr(float(x))


def scaled_expressions(exprs: list[str], scale: float) -> list[str]:
    """A fault's expressions (one per channel) times ``scale``, as exact text; a zero channel stays zero."""
    return [e if e.strip() in ("", "0", "0.0") else f"({_fmt(scale)})*({e})" for e in exprs]


def draw_episode(spec: CampaignSpec, index: int) -> dict[str, Any]:
    """Episode `index`'s drawn parameters (flat, as in the results) and its scenario dict.

    Returns ``{"columns": {...}, "scenario": dict}``: the drawn plant parameters are in the
    scenario's ``[plant]`` table, the drawn faults in its ``[[faults.actuator]]`` and
    ``[[faults.sensor]]`` lists.
    """
    raw = copy.deepcopy(spec.scenario_raw)
    if spec.trajectory is not None:
        raw["trajectory"] = copy.deepcopy(spec.trajectory)
    cols: dict[str, Any] = {}
    variant = _draw(spec, index, "plant", spec.variant)
    seed = int(_draw(spec, index, "noise_seed", spec.noise_seed))
    raw["scenario"]["plant"] = variant
    raw["scenario"]["seed"] = seed
    cols["plant"] = variant
    cols["seed"] = seed
    if spec.noise_std is not None:
        std = float(_draw(spec, index, "encoder_noise_std", spec.noise_std))
        raw.setdefault("sensors", {})["encoder_noise_std"] = std
    cols["encoder_noise_std"] = float(raw.get("sensors", {}).get("encoder_noise_std", 1e-5))

    if spec.sensor_fault is None and spec.sequence is None:
        cols.update(_single_actuator_fault(spec, index, raw))
    else:
        cols.update(_fault_records_columns(_draw_faults(spec, index, raw)))

    params: dict[str, float] = {}
    nominal = PlantParams.nominal()
    for name, (mode, dist) in spec.plant.items():
        x = float(_draw(spec, index, f"params.{name}", dist))
        params[name] = x * getattr(nominal, name) if mode == "scale" else x
    for name in spec.plant:
        cols[f"param_{name}"] = params[name]
    if params:
        table = raw.setdefault("plant", {})
        for name, x in params.items():
            table.pop(name, None)
            table.pop(f"{name}_scale", None)
            if variant == "realistic" or PARAMETERS[name].section == "mass":  # the ideal plant has no others
                table[name] = x
    return {"columns": cols, "scenario": raw}


def _single_actuator_fault(spec: CampaignSpec, index: int, raw: dict[str, Any]) -> dict[str, Any]:
    """[draw.fault] alone: the episode's one actuator fault (or the scenario's) and its columns."""
    if spec.fault is None:
        fl = raw.get("faults", {}).get("actuator", [])
        f0 = fl[0] if fl else {}
        nu = f0.get("nu", "inf") if f0 else None
        return {
            "fault_type": f0.get("type"),
            "fault_channel": f0.get("channel"),
            "fault_onset": f0.get("onset"),
            "fault_nu": None if nu is None else (math.inf if nu == "inf" else float(nu)),
            "fault_magnitude": _kept_magnitude(f0),
        }
    present = _present(spec, index, "fault.", spec.fault)
    fd, rec = _draw_actuator(spec, index, "fault.", None) if present else (None, None)
    raw.setdefault("faults", {})["actuator"] = [fd] if fd is not None else []
    if rec is None:
        return {
            "fault_type": None,
            "fault_channel": None,
            "fault_onset": None,
            "fault_nu": None,
            "fault_magnitude": None,
        }
    return {
        "fault_type": rec["type"],
        "fault_channel": rec["channel"],
        "fault_onset": rec["onset"],
        "fault_nu": rec["nu"],
        "fault_magnitude": rec["magnitude"],
    }


def _present(spec: CampaignSpec, index: int, prefix: str, table: dict[str, Dist]) -> bool:
    """Whether episode ``index`` has the fault of ``table`` (its ``probability``, default 1)."""
    if "probability" not in table:
        return True
    p = float(table["probability"].args[0])
    return bool(_rng(spec.seed, index, f"{prefix}present").uniform() < p)


def _draw_actuator(
    spec: CampaignSpec, index: int, prefix: str, onset: float | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One actuator fault of [draw.fault], its quantities on the streams ``<prefix><key>``; ``onset``
    (a sequence's) replaces the drawn one.  Returns the [[faults.actuator]] table and its record."""
    F = spec.fault
    assert F is not None
    ftype = _draw(spec, index, f"{prefix}type", F["type"])
    if onset is None:
        onset = float(_draw(spec, index, f"{prefix}onset", F["onset"]))
    nu = _draw(spec, index, f"{prefix}nu", F["nu"])
    nu = "inf" if nu == "inf" else float(nu)
    fd: dict[str, Any] = {"type": ftype, "onset": onset, "nu": nu}
    channel: int | None = None
    if ftype == "expression":
        assert spec.fault_template is not None
        key = FAULT_KINDS[ftype].draws[0].key  # the scale
        mag = float(_draw(spec, index, f"{prefix}{key}", F[key]))
        tmpl = spec.fault_template
        fd["label"] = f"{tmpl.get('label', 'expression')} x{mag:.3g}"
        fd["expr"] = scaled_expressions(tmpl["expr"], mag)
    else:
        channel = int(_draw(spec, index, f"{prefix}channel", F["channel"]))
        fd["channel"] = channel
        mag = _draw_magnitude(spec, index, prefix, ftype, fd)
        fd["label"] = ftype
    rec = _record("actuator", None, ftype, channel, onset, mag, math.inf if nu == "inf" else nu, None)
    return fd, rec


def _draw_magnitude(spec: CampaignSpec, index: int, prefix: str, ftype: str, fd: dict[str, Any]) -> float | None:
    """Draw a non-expression fault's magnitude (none for a lock) into ``fd``, then its other draws
    (an intermittent fault's on/off pattern: its mean durations and the pattern's seed); each
    [draw.fault] key and the [[faults.actuator]] key it writes are its kind's (`FAULT_KINDS`)."""
    F = spec.fault
    assert F is not None
    kind = FAULT_KINDS[ftype]
    if not kind.draws:
        return None
    mag = float(_draw(spec, index, f"{prefix}{kind.draws[0].key}", F[kind.draws[0].key]))
    fd[kind.draws[0].target] = mag
    for d in kind.draws[1:]:
        fd[d.target] = float(_draw(spec, index, f"{prefix}{d.key}", F[d.key]))
    if "seed" in kind.keys:  # a seeded pattern: its seed, drawn per episode
        p = kind.param("seed")
        fd[p.key] = int(_rng(spec.seed, index, f"{prefix}pattern_seed").integers(int(p.lo), int(p.hi)))
    return mag


def _kept_magnitude(fd: dict[str, Any]) -> float | None:
    """The magnitude of a fault the episode keeps from its scenario: the value of its kind's
    magnitude key (`FAULT_KINDS`), 1.0 for an expression (at scale 1), None without one."""
    kind = FAULT_KINDS.get(fd.get("type", ""))
    if kind is None:
        return None
    if kind.code == EXPRESSION:
        return 1.0
    return None if kind.magnitude is None else fd.get(kind.magnitude)


def _draw_sensor(
    spec: CampaignSpec, index: int, prefix: str, onset: float | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One sensor fault of [draw.sensor_fault], its quantities on the streams ``<prefix><key>``;
    ``onset`` (a sequence's) replaces the drawn one.  Returns the [[faults.sensor]] table and its record."""
    S = spec.sensor_fault
    assert S is not None
    sensor = _draw(spec, index, f"{prefix}sensor", S["sensor"])
    ftype = _draw(spec, index, f"{prefix}type", S["type"])
    channel = int(_draw(spec, index, f"{prefix}channel", S["channel"]))
    if onset is None:
        onset = float(_draw(spec, index, f"{prefix}onset", S["onset"]))
    dur = _draw(spec, index, f"{prefix}duration", S["duration"])
    dur = math.inf if dur == "inf" else float(dur)
    fd: dict[str, Any] = {"sensor": sensor, "type": ftype, "channel": channel, "onset": onset}
    if math.isfinite(dur):
        fd["duration"] = dur
    mag: float | None = None
    if ftype in S:
        mag = float(_draw(spec, index, f"{prefix}{ftype}", S[ftype]))
        fd["value"] = mag
    fd["label"] = f"{sensor} {ftype}"
    return fd, _record("sensor", sensor, ftype, channel, onset, mag, None, dur)


def _record(
    cls: str,
    sensor: str | None,
    ftype: str,
    channel: int | None,
    onset: float,
    magnitude: float | None,
    nu: float | None,
    duration: float | None,
) -> dict[str, Any]:
    """One fault of an episode as the results record it (column ``drawn_faults``)."""
    return {
        "class": cls,
        "sensor": sensor,
        "type": ftype,
        "channel": channel,
        "onset": float(onset),
        "magnitude": magnitude,
        "nu": nu,
        "duration": duration,
    }


def _scenario_record(cls: str, fd: dict[str, Any]) -> dict[str, Any]:
    """The record of a fault the episode keeps from its scenario."""
    if cls == "sensor":
        dur = fd.get("duration")
        return _record(
            "sensor", fd.get("sensor", "encoder"), fd["type"], int(fd["channel"]), fd["onset"], fd.get("value"),
            None, math.inf if dur is None else float(dur),
        )  # fmt: skip
    nu = fd.get("nu", "inf")
    mag = _kept_magnitude(fd)
    ch = fd.get("channel")
    return _record(
        "actuator", None, fd["type"], None if ch is None else int(ch), fd["onset"], mag,
        math.inf if nu == "inf" else float(nu), None,
    )  # fmt: skip


def _sequence_onsets(spec: CampaignSpec, index: int, n: int) -> list[float]:
    """``n`` onsets uniform in the sequence's window, consecutive ones at least ``spacing`` apart:
    n uniform points on the window shortened by (n - 1) spacings, sorted, the j-th moved by j spacings."""
    seq = spec.sequence
    assert seq is not None
    lo, hi = seq["window"]
    s = seq["spacing"]
    u = np.sort(_rng(spec.seed, index, "sequence.onsets").uniform(0.0, hi - lo - (n - 1) * s, size=n))
    return [float(lo + u[j] + j * s) for j in range(n)]


def _draw_faults(spec: CampaignSpec, index: int, raw: dict[str, Any]) -> list[dict[str, Any]]:
    """The faults of an episode with [draw.sensor_fault] and/or [draw.sequence]: written into
    ``raw``'s fault lists; returns their records, by onset.  A sequence replaces all the scenario's
    faults; otherwise each drawn family replaces the scenario's faults of that family."""
    flt = raw.setdefault("faults", {})
    recs: list[dict[str, Any]] = []
    if spec.sequence is not None:
        n = int(_draw(spec, index, "sequence.count", spec.sequence["count"]))
        lists: dict[str, list[dict[str, Any]]] = {"actuator": [], "sensor": []}
        for j, onset in enumerate(_sequence_onsets(spec, index, n)):
            kind = _draw(spec, index, f"sequence.{j}.kind", spec.sequence["kind"])
            draw = _draw_actuator if kind == "actuator" else _draw_sensor
            fd, rec = draw(spec, index, f"sequence.{j}.{'fault' if kind == 'actuator' else 'sensor_fault'}.", onset)
            lists[kind].append(fd)
            recs.append(rec)
        flt["actuator"], flt["sensor"] = lists["actuator"], lists["sensor"]
    else:
        if spec.fault is not None:
            fd, rec = (
                _draw_actuator(spec, index, "fault.", None)
                if _present(spec, index, "fault.", spec.fault)
                else (None, None)
            )
            flt["actuator"] = [fd] if fd is not None else []
            recs += [rec] if rec is not None else []
        else:
            recs += [_scenario_record("actuator", f) for f in flt.get("actuator", [])]
        assert spec.sensor_fault is not None
        if _present(spec, index, "sensor_fault.", spec.sensor_fault):
            fd, rec = _draw_sensor(spec, index, "sensor_fault.", None)
            flt["sensor"] = [fd]
            recs.append(rec)
        else:
            flt["sensor"] = []
    return sorted(recs, key=lambda r: r["onset"])


def _field(rec: dict[str, Any] | None, key: str) -> Any:
    return None if rec is None else rec[key]


def _fault_records_columns(recs: list[dict[str, Any]]) -> dict[str, Any]:
    """The result columns of an episode's fault records: the first actuator fault's (``fault_*``),
    the first sensor fault's (``sensor_fault_*``), the class ("actuator", "sensor",
    "actuator+sensor" or "none"), the count and every record (``drawn_faults``)."""
    act = next((r for r in recs if r["class"] == "actuator"), None)
    sen = next((r for r in recs if r["class"] == "sensor"), None)
    classes = sorted({r["class"] for r in recs})
    return {
        "fault_type": _field(act, "type"),
        "fault_channel": _field(act, "channel"),
        "fault_onset": _field(act, "onset"),
        "fault_nu": _field(act, "nu"),
        "fault_magnitude": _field(act, "magnitude"),
        "sensor_fault_sensor": _field(sen, "sensor"),
        "sensor_fault_type": _field(sen, "type"),
        "sensor_fault_channel": _field(sen, "channel"),
        "sensor_fault_onset": _field(sen, "onset"),
        "sensor_fault_duration": _field(sen, "duration"),
        "sensor_fault_magnitude": _field(sen, "magnitude"),
        "fault_class": "+".join(classes) if classes else "none",
        "fault_count": len(recs),
        "drawn_faults": recs,
    }


def episode_payloads(spec: CampaignSpec, indices: Iterable[int]) -> list[dict[str, Any]]:
    """The self-contained work items (plain, picklable dicts) of the episodes ``indices``, each
    validated here, before any work starts.

    A payload holds the episode's ``index``, the ``campaign`` name, its ``source`` (for errors),
    its drawn ``scenario`` dict (with its plant parameters and faults), the ``controllers`` and
    ``duration`` to run and the drawn ``columns`` of its results rows.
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
                "columns": d["columns"],
            }
        )
    return out
