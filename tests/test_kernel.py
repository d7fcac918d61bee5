"""The compiled engine (deltaftc.engine.kernel) gives the Python engine's episodes bit for bit (issue 9).

Every series, qpos, decision and divergence reason of `run_episode(engine="compiled")` must
equal `run_episode(engine="python")` on the real MuJoCo plant: the paper episode for every
controller, every expression function, the ftc_hinf variants, a diverging episode, and the
hand-over to the Python engine at a sensor event.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import numpy as np
import pytest
from helpers import assert_same_episode

from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import EngineUnavailable, unsupported_reason
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.sim.expr import FUNC1, VARIABLES, compile_expr, to_program

PAPER = tomllib.loads(DEFAULT_SCENARIO.read_text())


def scenario(duration: float | None = None, **changes) -> object:
    d = copy.deepcopy(PAPER)
    if duration is not None:
        d["scenario"]["duration"] = duration
    for k, v in changes.items():
        *path, key = k.split(".")
        t = d
        for p in path:
            t = t.setdefault(p, {})
        t[key] = v
    return parse_scenario(d, "test_kernel")


def both(sc, name: str, **kw):
    spec = sc.with_controllers([name]).controllers[0]
    a = run_episode(sc, spec, engine="python", **kw)
    b = run_episode(sc, spec, engine="compiled", **kw)
    return a, b


def assert_same(a, b) -> None:
    assert a.extra["engine"] == "python" and b.extra["engine"] == "compiled"
    assert_same_episode(a, b)


@pytest.fixture(scope="module")
def paper_sc():
    return load_scenario()


@pytest.mark.parametrize("name", ["ftc_hinf", "hinf", "smc", "fl", "hinf_truevel"])
def test_paper_episode_equal_in_both_engines(paper_sc, name):
    a, b = both(paper_sc, name)
    assert_same(a, b)
    assert a.status == "ok"
    if name == "ftc_hinf":  # the whole story ran: detection at 24 ms, isolated channel 2, compensation
        assert 0.0 < b.t_detect - 1.5 < 0.1 and b.isolated_channels == [2]
        assert np.max(np.abs(b["tau_cmd"][b.t > b.t_detect + 0.05] - a["tau_cmd"][a.t > a.t_detect + 0.05])) == 0.0


def test_every_expression_function_equal():
    funcs = " + ".join(f"0.01*{f}(qd1 + 0.5)" for f in FUNC1 if f not in ("log", "sqrt"))
    exprs = [
        f"{funcs} + 0.01*log(2 + q1) + 0.01*sqrt(abs(tau1)) + min(q1, q2, q3) - max(0.1, qd2, -qd3)",
        "2*q2**2 + 5*qd1*q3 / (1 + t) - -tau2*0.01 + +pi*e*0.001 + 3**-t",
        "step(t - 0.1)*sign(qd3)*4 + 0.2*tau3",
    ]
    sc = scenario(0.3, **{"disturbance.expr": exprs})
    a, b = both(sc, "ftc_hinf")
    assert_same(a, b)
    assert np.all(np.abs(b["dist"]).max(axis=0) > 1e-3)  # each channel's disturbance really acts


def test_program_matches_closure_on_numbers():
    env = {v: 0.1 * (i + 1) - 0.3 for i, v in enumerate(VARIABLES)}
    for text in ["min(q1, q2, q3)", "max(qd1, 0.05) - 2**q2", "sign(q1) + step(-q2) * tanh(tau1)", "-(q1)"]:
        code, consts = to_program(text)
        stack: list[float] = []
        for op, arg in code:  # a tiny reference interpreter of the instruction set
            if op == 0:
                stack.append(consts[arg])
            elif op == 1:
                stack.append(env[VARIABLES[arg]])
            elif op == 7:
                stack.append(-stack.pop())
            elif op in (8, 9):
                y, x = stack.pop(), stack.pop()
                stack.append((y if y < x else x) if op == 8 else (y if y > x else x))
            elif op >= 16:
                stack.append(float(compile_expr(f"{FUNC1[op - 16]}(x)", variables=("x",))({"x": stack.pop()})))
            else:
                y, x = stack.pop(), stack.pop()
                stack.append({2: x.__add__, 3: x.__sub__, 4: x.__mul__, 5: x.__truediv__, 6: x.__pow__}[op](y))
        assert stack == [compile_expr(text)(env)], text


@pytest.mark.parametrize(
    "fault",
    [
        {"type": "bias", "channel": 2, "value": 25.0, "onset": 0.08, "nu": "inf"},
        {"type": "loss_of_effectiveness", "channel": 1, "k": 0.5, "onset": 0.05, "nu": 40.0},
        {"type": "stuck", "channel": 3, "value": 10.0, "onset": 0.1},
    ],
)
def test_fault_types_and_ftc_variants_equal(fault):
    sc = scenario(0.3, **{"faults.actuator": [fault], "controller.ftc_hinf.filtered": False,
                          "controller.ftc_hinf.ramp_time": 0.0})  # fmt: skip
    a, b = both(sc, "ftc_hinf")
    assert_same(a, b)
    assert b.t_detect is not None  # the unfiltered, unramped compensation really ran


@pytest.mark.parametrize(
    "changes, why",
    [
        ({"faults.actuator": [{"type": "bias", "channel": 3, "value": 3000.0, "onset": 0.05}]}, "loop-closure"),
        ({"encoder_noise_std": 0.3}, "model evaluation failed"),  # readings outside the model's domain
    ],
)
def test_diverging_episode_equal(changes, why):
    noise = changes.pop("encoder_noise_std", None)  # beyond what a scenario file may declare
    sc = scenario(0.3, **changes)
    a, b = both(sc if noise is None else dataclasses.replace(sc, encoder_noise_std=noise), "hinf")
    assert_same(a, b)
    assert b.status == "diverged" and why in b.reason and b.n < 300


def test_sensor_event_hands_over_to_python():
    # encoder 1 clamped by its MuJoCo sensor cutoff, noise far below one ulp: its reading repeats bit
    # for bit, which the diagnoser calls a frozen encoder -- a sensor event only the Python engine handles
    from deltaftc.sim.plant import Plant

    sc = scenario(0.1, **{"sensors.encoder_noise_std": 1e-30})
    spec = sc.controllers[0]

    def plant():
        p = Plant("realistic")
        sid = list(p.model.sensor_adr).index(p.encoder_adr[0])
        p.model.sensor_cutoff[sid] = 0.01
        return p

    a = run_episode(sc, spec, engine="python", plant=plant())
    b = run_episode(sc, spec, engine="compiled", plant=plant())
    assert [e["type"] for e in a.events][:1] == ["frozen reading"]
    assert b.extra["engine"].startswith("python (compiled engine handed over")
    assert a.events == b.events and a.status == b.status and a.reason == b.reason
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k


def test_unsupported_scenarios_run_in_python_or_refuse():
    sensor = dataclasses.replace(load_scenario(SCENARIO_DIR / "sensor_faults.toml"), duration=0.05)
    spec = sensor.controllers[0]
    assert "camera" in unsupported_reason(sensor, spec)
    assert run_episode(sensor, spec).extra["engine"] == "python"  # auto
    with pytest.raises(EngineUnavailable, match="camera"):
        run_episode(sensor, spec, engine="compiled")
    with pytest.raises(ValueError, match="engine must be one of"):
        run_episode(sensor, spec, engine="fast")
    paper = load_scenario()
    assert unsupported_reason(paper, paper.controllers[0]) is None
    assert "mystery" in unsupported_reason(paper, dataclasses.replace(spec, type="mystery", name="mystery"))


def test_cache_key_covers_every_compiled_module():
    # a jitable function from a module outside the key would be served stale from the disk cache
    import inspect

    from deltaftc.engine import kernel

    used = {
        inspect.getmodule(v).__name__
        for v in vars(kernel).values()
        if inspect.isfunction(v) and v.__module__.startswith("deltaftc") and v.__module__ != "deltaftc.engine.kernel"
    }
    keyed = {m.__name__ for m in kernel.source_modules()}
    assert used and used <= keyed, used - keyed
