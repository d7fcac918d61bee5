"""The fault-kind table (deltaftc/sim/fault_kinds.py) is the one home of each actuator fault kind:
its codes are the force law's, and the scenario parser, the campaign's draws, the report and the
envelope read their names, keys, ranges and units from it."""

from __future__ import annotations

import copy
import dataclasses
import inspect
import math
import re
import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from deltaftc.campaign import envelope
from deltaftc.campaign.distributions import num_range
from deltaftc.campaign.draws import draw_episode
from deltaftc.campaign.spec import parse_campaign
from deltaftc.errors import ConfigError
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR
from deltaftc.scenario.scenario import parse_scenario
from deltaftc.sim import fault_kinds, faults
from deltaftc.sim.fault_kinds import FAULT_KINDS, FAULT_TYPES
from deltaftc.sim.faults import ActuatorFault, Disturbance, FaultSet, FaultTable, fault_arrays
from deltaftc.viz.report.sections import scenario_section

PAPER = tomllib.loads(DEFAULT_SCENARIO.read_text())
FAULT_FREE = SCENARIO_DIR / "fault_free.toml"
CONSTANTS = ("EXPRESSION", "BIAS", "LOSS_OF_EFFECTIVENESS", "STUCK", "LOCKED", "GAIN_DRIFT", "DROPOUT", "INTERMITTENT")
COMMON = {"type", "onset", "duration", "nu", "channel", "label"}  # the keys every kind takes (the parser's)


def _scenario(*afaults: dict) -> object:
    """The paper's scenario on a two-point path (no planning), with these actuator faults."""
    d = copy.deepcopy(PAPER)
    d["scenario"]["duration"] = 2.0
    d["trajectory"] = {"mode": "points", "times": [0.0, 2.0], "points": [[-0.1, -0.08, -0.42], [0.1, 0.07, -0.42]]}
    d["faults"]["actuator"] = list(afaults)
    return parse_scenario(d, "kinds.toml")


def _fault(kind: str, **keys) -> dict:
    """A valid [[faults.actuator]] table of ``kind`` (each key at the middle of its range)."""
    k = FAULT_KINDS[kind]
    fd = {"type": kind, "onset": 0.5, **({"channel": 2} if k.channel else {})}
    if kind == "expression":
        fd["expr"] = ["0", "5.0", "0"]
    fd.update({p.key: int(p.lo) if p.integer else 0.5 * (p.lo + p.hi) for p in k.params})
    fd.update(keys)
    return fd


# ---------------------------------------------------------------- the table
def test_every_kind_has_a_name_a_named_code_keys_and_a_description():
    assert FAULT_TYPES == tuple(FAULT_KINDS) == faults.FAULT_TYPES
    assert [getattr(fault_kinds, c) for c in CONSTANTS] == [FAULT_KINDS[n].code for n in FAULT_TYPES]
    assert [k.code for k in FAULT_KINDS.values()] == list(range(len(FAULT_KINDS)))  # FaultTable.kind's values
    assert faults.LOCKED == FAULT_KINDS["locked"].code
    for k in FAULT_KINDS.values():
        assert k.description and "\n" not in k.description, k.name
        assert k.magnitude is None or k.magnitude in [p.key for p in k.params], k.name
        assert not set(k.keys) & COMMON and len(set(k.keys)) == len(k.keys), k.name
        for p in k.params:
            assert p.lo < p.hi and p.meaning, (k.name, p.key)
        for d in k.draws:
            assert d.lo < d.hi, (k.name, d.key)
            assert d.target is None or d.target in k.keys or d.target in COMMON, (k.name, d.key)
    draw_keys = [d.key for k in FAULT_KINDS.values() for d in k.draws]
    assert len(draw_keys) == len(set(draw_keys))  # one [draw.fault] key, one kind
    assert not set(draw_keys) & {"type", "onset", "nu", "channel", "probability"}


def test_every_kind_has_its_force_law_on_its_named_code():
    """A kind's force law compares the kind against its named code, never a bare integer."""
    forces, lock = inspect.getsource(faults.fault_forces), inspect.getsource(faults.lock_targets)
    for name in CONSTANTS:
        assert f"== {name}" in (lock if name == "LOCKED" else forces), name
    assert not any(f"kind == {i}" in forces for i in range(10))


def test_fault_arrays_are_the_kernels_types_by_field():
    fs = FaultSet(
        (
            ActuatorFault("bias", 1.0, channel=2, value=3.0),
            ActuatorFault("gain_drift", 0.5, 10.0, channel=1, value=0.2, duration=1.0),
            ActuatorFault("expression", 0.2, texts=("q1", "0", "2*tau3")),
        ),
        Disturbance(None, ("0.1", "0", "sin(t)")),
    )
    ft = fs.table
    arr = fault_arrays(ft)
    assert isinstance(arr, FaultTable) and arr._fields == ft._fields and len(ft._fields) == 14
    ints = {"kind", "channel", "start", "end", "ops", "args"}
    for name in ft._fields:
        a, b = getattr(arr, name), getattr(ft, name)
        if name in ("disturbance", "model_terms"):
            assert type(a) is bool and a == b, name
            continue
        assert isinstance(a, np.ndarray) and a.dtype == (np.int64 if name in ints else np.float64), name
        assert a.tolist() == list(b), name
    assert arr.kind.tolist() == [FAULT_KINDS[n].code for n in ("bias", "gain_drift", "expression")]


# ---------------------------------------------------------------- the scenario parser
@pytest.mark.parametrize("kind", [k for k in FAULT_TYPES])
def test_each_kind_parses_with_its_keys_and_its_magnitude(kind):
    sc = _scenario(_fault(kind))
    (f,) = sc.faults.actuator
    k = FAULT_KINDS[kind]
    assert f.type == kind and sc.faults.table.kind == (k.code,)
    assert f.value == (0.0 if k.magnitude_param is None else _fault(kind)[k.magnitude])


@pytest.mark.parametrize(
    ("kind", "key"), [(k.name, p.key) for k in FAULT_KINDS.values() for p in k.params if not p.integer]
)
def test_an_out_of_range_key_names_file_key_range_and_unit(kind, key):
    p = FAULT_KINDS[kind].param(key)
    want = f"kinds.toml: key 'faults.actuator[0].{key}' must be a number in [{p.lo}, {p.hi}]"
    want += f" {p.unit}" if p.unit else ""
    with pytest.raises(ConfigError) as e:
        _scenario(_fault(kind, **{key: p.hi * 2 + 1}))
    assert str(e.value) == f"{want}, got {p.hi * 2 + 1!r}"
    missing = {k: v for k, v in _fault(kind).items() if k != key}
    with pytest.raises(ConfigError, match=f"key 'faults.actuator\\[0\\].{key}' is missing"):
        _scenario(missing)


def test_the_ranges_are_those_the_parser_had():
    keys = {(k.name, p.key): (p.lo, p.hi, p.unit) for k in FAULT_KINDS.values() for p in k.params}
    assert keys == {
        ("bias", "value"): (-1e4, 1e4, "N"), ("stuck", "value"): (-1e4, 1e4, "N"),
        ("intermittent", "value"): (-1e4, 1e4, "N"), ("loss_of_effectiveness", "k"): (0.0, 1.0, ""),
        ("gain_drift", "rate"): (1e-6, 1e3, "1/s"), ("intermittent", "mean_on"): (1e-3, 1e4, "s"),
        ("intermittent", "mean_off"): (1e-3, 1e4, "s"), ("intermittent", "seed"): (0, 2**32 - 1, ""),
    }  # fmt: skip
    with pytest.raises(ConfigError, match=r"key 'faults.actuator\[0\].rate' must be a number in \[1e-06, 1000.0\] 1/s"):
        _scenario(_fault("gain_drift", rate=0.0))


def test_the_parser_reads_its_ranges_from_the_table(monkeypatch):
    kind = FAULT_KINDS["gain_drift"]
    narrow = dataclasses.replace(kind.param("rate"), hi=5.0)
    monkeypatch.setitem(FAULT_KINDS, "gain_drift", dataclasses.replace(kind, params=(narrow,)))
    with pytest.raises(ConfigError, match=r"key 'faults.actuator\[0\].rate' must be a number in \[1e-06, 5.0\] 1/s"):
        _scenario(_fault("gain_drift", rate=6.0))
    with pytest.raises(ConfigError, match=r"key 'faults.actuator\[0\].value' is unknown"):
        _scenario(_fault("locked", value=1.0))  # a kind without a magnitude takes none


# ---------------------------------------------------------------- the report
def _definitions(*afaults: ActuatorFault) -> list[str]:
    md = scenario_section(SimpleNamespace(faults=FaultSet(afaults)), {})
    start = md.index("### Faults and disturbance")
    rows = [line for line in md[start:] if re.match(r"\| \d+ \|", line)]
    return [r.rstrip(" |").rsplit(" | ", 1)[-1] for r in rows]


def test_the_report_writes_each_magnitude_with_its_unit():
    got = _definitions(
        ActuatorFault("gain_drift", 1.0, channel=2, value=0.5),
        ActuatorFault("locked", 1.0, channel=1),
        ActuatorFault("dropout", 1.0, channel=3, duration=0.1),
        ActuatorFault("bias", 1.0, channel=1, value=20.0),
        ActuatorFault("loss_of_effectiveness", 1.0, channel=2, value=0.4),
        ActuatorFault("stuck", 1.0, channel=3, value=-7.0),
    )
    desc = {n: f" ({FAULT_KINDS[n].description})" for n in FAULT_TYPES}
    assert got == [
        "channel 2: rate = 0.5 1/s" + desc["gain_drift"],
        "channel 1" + desc["locked"],
        "channel 3" + desc["dropout"],
        "channel 1: value = 20 N" + desc["bias"],
        "channel 2: k = 0.4" + desc["loss_of_effectiveness"],
        "channel 3: value = -7 N" + desc["stuck"],
    ]
    assert not any(g.split(" (")[0].endswith(" N") for g in got[:3])  # no force unit on a rate, a lock, a dropout


# ---------------------------------------------------------------- the campaign's draws
def _campaign(**fault) -> dict:
    return {
        "campaign": {"name": "kinds", "scenario": str(FAULT_FREE), "episodes": 4, "seed": 3, "controllers": ["hinf"],
                     "duration": 2.0},
        "draw": {"fault": {"onset": {"uniform": [0.5, 1.0]}, "nu": "inf", **fault}},
    }  # fmt: skip


@pytest.mark.parametrize(
    ("kind", "key"), [(k.name, d.key) for k in FAULT_KINDS.values() for d in k.draws if k.name != "expression"]
)
def test_a_draw_reads_its_kinds_range(kind, key):
    d = next(d for d in FAULT_KINDS[kind].draws if d.key == key)
    if d.target in FAULT_KINDS[kind].keys:  # a kind's key is drawn over the range the scenario accepts
        p = FAULT_KINDS[kind].param(d.target)
        assert (d.lo, d.hi, d.unit) == (p.lo, p.hi, p.unit)
    others = {x.key: {"uniform": [x.lo, x.hi]} for x in FAULT_KINDS[kind].draws if x.key != key}
    bad = {"uniform": [d.lo, d.hi + abs(d.hi)]}
    with pytest.raises(ConfigError) as e:
        parse_campaign(_campaign(type=kind, **others, **{key: bad}), "camp.toml")
    expect = num_range(d.lo, d.hi, d.unit).expect
    assert f"camp.toml: key 'draw.fault.{key}' must draw {expect}, but can give" in str(e.value)
    with pytest.raises(ConfigError, match=f"key 'draw.fault.{key}' is missing: fault type '{kind}' needs it"):
        parse_campaign(_campaign(type=kind, **others), "camp.toml")
    with pytest.raises(ConfigError, match=f"key 'draw.fault.{key}' is given but fault type '{kind}' is never drawn"):
        parse_campaign(_campaign(type="locked", **{key: d.lo}), "camp.toml")


def test_the_draws_write_each_kinds_keys():
    spec = parse_campaign(
        _campaign(type=["gain_drift", "dropout", "stuck"], rate={"uniform": [0.1, 1.0]},
                  dropout_duration={"uniform": [0.01, 0.1]}, stuck={"uniform": [-20.0, 20.0]}),
        "camp.toml",
    )  # fmt: skip
    seen = set()
    for i in range(12):
        d = draw_episode(spec, i)
        (fd,) = d["scenario"]["faults"]["actuator"]
        target = {"gain_drift": "rate", "dropout": "duration", "stuck": "value"}[fd["type"]]
        assert d["columns"]["fault_magnitude"] == fd[target]
        seen.add(fd["type"])
        parse_scenario(d["scenario"], "ep")  # a valid scenario
    assert seen == {"gain_drift", "dropout", "stuck"}


def test_a_kept_fault_records_its_kinds_magnitude(tmp_path):
    path = tmp_path / "drift.toml"
    path.write_text(
        FAULT_FREE.read_text() + '\n[[faults.actuator]]\ntype = "gain_drift"\nchannel = 1\nrate = 0.25\nonset = 1.0\n'
    )
    doc = _campaign()
    doc["campaign"]["scenario"] = str(path)
    del doc["draw"]["fault"]
    cols = draw_episode(parse_campaign(doc, "camp.toml"), 0)["columns"]
    assert cols["fault_type"] == "gain_drift" and cols["fault_magnitude"] == 0.25


# ---------------------------------------------------------------- the envelope
def test_the_envelope_names_its_families_from_the_table():
    assert envelope.FAMILIES == ("bias", "loe", "expression")
    assert envelope.FAULT_TYPE == {"bias": "bias", "loe": "loss_of_effectiveness", "expression": "expression"}
    assert envelope.UNITS == {"bias": "N", "loe": "", "expression": "x eq", "nu": "1/s"}
    assert envelope._family("loss_of_effectiveness") == envelope._family("loe") == "loe"
    with pytest.raises(ConfigError, match="unknown fault family 'stuck'"):
        envelope._family("stuck")
    cell = envelope.Cell("hinf", "loe", "magnitude", 2, 1.0, nu=math.inf)
    assert envelope._fault(None, cell, 0.3) == {
        "type": "loss_of_effectiveness", "onset": 1.0, "nu": "inf", "channel": 2, "k": 0.3,
        "label": "loss_of_effectiveness",
    }  # fmt: skip
    cell = envelope.Cell("hinf", "bias", "magnitude", 1, 1.0, sign=-1, nu=30.0)
    assert envelope._fault(None, cell, 4.0) == {
        "type": "bias", "onset": 1.0, "nu": 30.0, "channel": 1, "value": -4.0, "label": "bias",
    }  # fmt: skip
