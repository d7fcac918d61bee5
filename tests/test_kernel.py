"""The compiled engine (deltaftc.engine.kernel) gives the Python engine's episodes bit for bit.

Every series, qpos, decision and divergence reason of `run_episode(engine="compiled")` must
equal `run_episode(engine="python")` on the real MuJoCo plant: the paper episode for every
controller, every expression function, the ftc_hinf variants, a diverging episode, a frozen
encoder (tests/test_sensor_engine.py: the sensor side), and a controller and an observer defined in
this file (the contract of deltaftc.interface).  The compile cache is keyed by content: a copy
of the sources elsewhere loads it without compiling.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from deltaftc.controllers import REGISTRY as CONTROLLERS
from deltaftc.observers import REGISTRY as OBSERVERS
from helpers import assert_same_episode

from deltaftc._jit import jitable
from deltaftc.engine.episode import run_episode
from deltaftc.engine.kernel import unsupported_reason
from deltaftc.errors import ConfigError
from deltaftc.interface import Controller, Observer
from deltaftc.model.robot import mv
from deltaftc.resources import DEFAULT_SCENARIO, SCENARIO_DIR
from deltaftc.scenario.scenario import ControllerSpec, load_scenario, parse_scenario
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


@pytest.mark.parametrize(
    "name", ["ftc_hinf", *(pytest.param(c, marks=pytest.mark.slow) for c in ("hinf", "smc", "fl", "hinf_truevel"))]
)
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


@pytest.mark.parametrize("text", ["1/(t - t)", "log(t - t)", "sqrt(-1 - t)", "exp(1000 + t)", "(-2 - t)**0.5"])
def test_expression_domain_errors_are_one_outcome_in_both_engines(text):
    sc = scenario(0.05, **{"disturbance.expr": [text, "0", "0"]})
    a, b = both(sc, "hinf")
    assert_same(a, b)
    # a non-finite force on slider 1 ends the episode as an error of the scenario, naming the expression
    assert a.status == "error" and a.reason.startswith("t=0.000 s: disturbance channel 1: ")
    assert text in a.reason and a.n == 1


def test_evaluator_gives_ieee_results_where_python_would_raise():
    env = {v: 0.0 for v in VARIABLES}
    cases = {"1/t": math.inf, "-1/t": -math.inf, "log(t)": -math.inf, "exp(800)": math.inf, "0**-1": math.inf,
             "10**400": math.inf, "(-10)**401": -math.inf, "(-8)**(1/3)": math.nan, "sqrt(-1)": math.nan,
             "log(-1)": math.nan, "t/t": math.nan, "2**3": 8.0, "(-2)**3": -8.0}  # fmt: skip
    for text, want in cases.items():
        got = compile_expr(text)(env)
        assert (math.isnan(got) and math.isnan(want)) or got == want, (text, got)
    with pytest.raises(ConfigError, match="number too large"):
        compile_expr("1" + "0" * 400 + " * t")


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


def test_frozen_encoder_diagnosed_in_both_engines():
    # encoder 1 clamped by its MuJoCo sensor cutoff, noise far below one ulp: its reading repeats bit
    # for bit, which the diagnoser calls a frozen encoder -- a sensor event, diagnosed in both engines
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
    assert b.extra["engine"] == "compiled"
    assert a.events == b.events and a.status == b.status and a.reason == b.reason
    for k in a.series:
        assert np.array_equal(a.series[k], b.series[k], equal_nan=True), k
    assert_same(a, b)


def test_unsupported_scenarios_run_in_python_or_refuse():
    sensor = dataclasses.replace(load_scenario(SCENARIO_DIR / "sensor_faults.toml"), duration=0.05)
    spec = sensor.controllers[0]
    assert unsupported_reason(sensor, spec) is None  # camera and sensor faults run compiled
    assert run_episode(sensor, spec).extra["engine"] == "compiled"  # auto
    assert "observer" in unsupported_reason(dataclasses.replace(sensor, observer_type="other"), spec)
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


# ---------------------------------------------------------------- the contract: a controller and an observer here
@dataclasses.dataclass(frozen=True)
class PDParams:
    kp: float = 400.0  # 1/s^2
    kd: float = 40.0  # 1/s


class PDLaw(NamedTuple):
    kp: float
    kd: float


@jitable
def pd_law(p, s, t, x, ref, m):
    """Computed-torque PD on the model: tau = M (qdd_d - kd de - kp e) + G; s counts the periods."""
    u0 = ref.qdd[0] - p.kd * (x.qd[0] - ref.qd[0]) - p.kp * (x.q[0] - ref.q[0])
    u1 = ref.qdd[1] - p.kd * (x.qd[1] - ref.qd[1]) - p.kp * (x.q[1] - ref.q[1])
    u2 = ref.qdd[2] - p.kd * (x.qd[2] - ref.qd[2]) - p.kp * (x.q[2] - ref.q[2])
    f0, f1, f2 = mv(m.M, u0, u1, u2)
    s[0] += 1.0
    return f0 + m.G[0], f1 + m.G[1], f2 + m.G[2]


class PD(Controller):
    name = "pd_test"
    Params = PDParams
    law = staticmethod(pd_law)
    state_size = 1

    def law_params(self) -> PDLaw:
        return PDLaw(self.params.kp, self.params.kd)


@dataclasses.dataclass(frozen=True)
class HGOParams:
    eps: float = 0.01  # s, high-gain time constant


class HGOStep(NamedTuple):
    a1: float
    a2: float


@jitable
def hgo_start(p, x, y):
    for i in range(3):
        x.q[i], x.qd[i], x.z[i] = y[i], 0.0, 0.0
    x.extra[0] = 0.0


@jitable
def hgo_step(p, x, y, tau, m, dt):
    """A high-gain observer of (q, qd) on the model's M^-1 (tau - G); z stays 0, extra[0] counts steps."""
    a = mv(m.Minv, tau[0] - m.G[0], tau[1] - m.G[1], tau[2] - m.G[2])
    for i in range(3):
        e = y[i] - x.q[i]
        x.q[i] += dt * (x.qd[i] + p.a1 * e)
        x.qd[i] += dt * (a[i] + p.a2 * e)
    x.extra[0] += 1.0


class HGO(Observer):
    name = "hgo_test"
    Params = HGOParams
    start = staticmethod(hgo_start)
    step = staticmethod(hgo_step)
    extra_size = 1

    def step_params(self) -> HGOStep:
        return HGOStep(2.0 / self.params.eps, 1.0 / self.params.eps**2)


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(CONTROLLERS, PD.name, PD)
    monkeypatch.setitem(OBSERVERS, HGO.name, HGO)


def test_a_controller_defined_here_runs_compiled_bit_identical(registered):
    sc = scenario(1.7)  # the paper fault from 1.5 s: detection and alarms happen
    spec = ControllerSpec("pd", PD.name, PDParams())
    assert unsupported_reason(sc, spec) is None
    a = run_episode(sc, spec, engine="python")
    b = run_episode(sc, spec, engine="compiled")
    assert_same(a, b)
    assert a.status == "ok" and a.t_detect is not None and a.alarms
    err = np.abs(a["q"] - a["q_d"])
    assert np.max(err[a.t < 1.5]) < 2e-3 < np.max(err)  # it tracks, until the (uncompensated) fault


def test_an_observer_defined_here_runs_compiled_bit_identical(registered):
    sc = dataclasses.replace(scenario(0.5), observer_type=HGO.name, observer_params=HGOParams())
    spec = sc.with_controllers(["hinf"]).controllers[0]
    assert unsupported_reason(sc, spec) is None
    a = run_episode(sc, spec, engine="python")
    b = run_episode(sc, spec, engine="compiled")
    assert_same(a, b)
    assert a.status == "ok" and np.all(a["z_hat"] == 0.0)
    assert 0.0 < np.max(np.abs(a["qd_hat"])) < 1.0 and np.max(np.abs(a["qd_hat"] - a["qd"])) < 0.05


_CACHE_PROBE = """
import dataclasses, json, sys
import deltaftc
from deltaftc.engine import kernel
from deltaftc.engine.episode import run_episode
from deltaftc.errors import ConfigError
from deltaftc.scenario.scenario import load_scenario

sc = dataclasses.replace(load_scenario(), duration=0.01)
hits = misses = 0
for spec in sc.with_controllers(["smc", "ftc_smc"]).controllers:  # a law, and an accommodated one (a closure)
    run_episode(sc, spec, engine="compiled")
    st = kernel.kernel(spec.type).stats
    hits, misses = hits + sum(st.cache_hits.values()), misses + sum(st.cache_misses.values())
print(json.dumps({"package": deltaftc.__file__, "hits": hits, "misses": misses}))
"""


@pytest.mark.slow
def test_cache_is_keyed_by_content_not_install_path(tmp_path):
    # the package's sources copied to a second location, with new modification times
    src = Path(__import__("deltaftc").__file__).parent
    top = src.parent
    site = tmp_path / "clone"
    shutil.copytree(src, site / "deltaftc", copy_function=shutil.copy, ignore=shutil.ignore_patterns("__pycache__"))
    for sub in ("controllers", "observers"):
        shutil.copytree(top / sub, site / "deltaftc" / sub, copy_function=shutil.copy,
                        ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    for data in ("models", "scenarios"):
        (site / "deltaftc" / data).symlink_to(top / data)
    env = dict(os.environ, DELTAFTC_CACHE_DIR=str(tmp_path / "cache"), MUJOCO_GL="egl")

    def probe(pythonpath: str | None) -> dict:
        e = dict(env, PYTHONPATH=pythonpath) if pythonpath else env
        out = subprocess.run([sys.executable, "-c", textwrap.dedent(_CACHE_PROBE)], env=e, cwd=tmp_path, capture_output=True,
                             text=True, check=True, timeout=600)  # fmt: skip
        return json.loads(out.stdout.strip().splitlines()[-1])

    first = probe(None)
    second = probe(str(site))
    assert Path(first["package"]).parent == src and Path(second["package"]).parent == site / "deltaftc"
    assert first["misses"] == 2 and first["hits"] == 0  # compiled once each, into the empty cache
    assert second["hits"] == 2 and second["misses"] == 0  # the clone loads them: no compilation


@pytest.mark.parametrize("base", ["smc", "fl"])
def test_accommodated_baselines_equal_in_both_engines_and_compensate_after_the_detection(base):
    # ftc_smc / ftc_fl: the base law, then the accommodation of controllers/accommodation.py
    sc = scenario(1.7)  # the paper's eq 48 fault from 1.5 s, detected about 30 ms later
    a, b = both(sc, f"ftc_{base}")
    assert_same(a, b)
    plain = both(sc, base)[1]
    td = b.t_detect
    assert td is not None and 1.5 < td < 1.56
    before = b.t < td
    np.testing.assert_array_equal(b["tau_cmd"][before], plain["tau_cmd"][before])  # exactly the base before
    after = b.t > td + 0.1
    assert np.abs(b["tau_cmd"][after] - plain["tau_cmd"][after]).max() > 0.1  # another loop after the fault
    e = lambda r: np.sqrt(np.mean(np.sum((r["q"] - r["q_d"])[after] ** 2, axis=1)))  # noqa: E731
    assert e(b) < 0.5 * e(plain)  # and pays: the accommodated baseline tracks better after the fault
