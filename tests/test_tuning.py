"""The tuning protocol (controllers/tuning.py): one bandwidth, critically damped, for every controller."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from deltaftc.controllers import REGISTRY
from deltaftc.controllers.fl import FLParams
from deltaftc.controllers.hinf import TABLE1, HInfParams
from deltaftc.controllers.smc import SMCParams
from deltaftc.controllers.tuning import (
    PD_BANDWIDTH_RATIO,
    analytic_knobs,
    hinf_bandwidths,
    hinf_weights,
    knob_params,
    matched_omega,
    protocol_hinf,
    protocol_params,
    scaled_knobs,
    scaled_params,
    target_bandwidth,
    tuned_table,
)

from deltaftc.engine.episode import make_controller
from deltaftc.model.robot import DeltaRobot, load_params
from deltaftc.scenario.scenario import load_scenario


@pytest.fixture(scope="module")
def Minv():  # noqa: N802
    r = DeltaRobot(load_params())
    return r.model_terms(r.q0).Minv


def _gm(x):
    return float(np.exp(np.mean(np.log(x))))


def test_every_controller_gets_the_bandwidth_of_table_1s_design(Minv):  # noqa: N803
    B = target_bandwidth(Minv)
    assert B == pytest.approx(_gm(hinf_bandwidths(TABLE1, Minv)))
    p = protocol_hinf(Minv)
    assert _gm(hinf_bandwidths(p, Minv)) == pytest.approx(B, rel=1e-9)
    w_pd = matched_omega(TABLE1, Minv)
    assert w_pd * PD_BANDWIDTH_RATIO == pytest.approx(B, rel=1e-12)
    # the gains differ from Table 1's, the bandwidth does not
    assert not np.allclose([p.omega2, p.omega3, p.omega_u], [TABLE1.omega2, TABLE1.omega3, TABLE1.omega_u])


def test_protocol_hinf_is_critically_damped_a_triple_pole_in_the_mean_direction(Minv):  # noqa: N803
    p = protocol_hinf(Minv)
    a = p.omega3 / p.omega1
    c = np.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
    lam = np.linalg.eigvalsh(Minv)
    for li in lam:  # eq 47's error dynamics s^3 + kd s^2 + kp s + ki factorise as (s + b)(s^2 + c s + a)
        b = li / p.omega_u**2
        roots = np.sort(np.roots([1.0, c + b, a + c * b, a * b]).real)
        assert np.allclose(np.sort([-b, -np.sqrt(a), -np.sqrt(a)]), roots, rtol=1e-5)
        assert np.all(np.abs(np.roots([1.0, c + b, a + c * b, a * b]).imag) < 1e-3 * np.sqrt(a))  # real poles
    assert c == pytest.approx(2 * np.sqrt(a))  # (s + w)^2
    assert _gm(lam) / p.omega_u**2 == pytest.approx(np.sqrt(a))  # the integral pole at w in the mean direction
    # Table 1's PD factor is overdamped, its slow pole 0.63 rad/s
    a1 = TABLE1.omega3 / TABLE1.omega1
    c1 = np.sqrt(TABLE1.omega2**2 + 2 * TABLE1.omega1 * TABLE1.omega3) / TABLE1.omega1
    assert min(abs(np.roots([1.0, c1, a1]))) == pytest.approx(0.63, abs=0.01)


def test_zeros_mean_the_tuned_defaults_and_the_episode_resolves_them(Minv):  # noqa: N803
    tuned = tuned_table()["knobs"]
    assert protocol_params(HInfParams(), Minv) == hinf_weights(tuned["hinf"]["w"], Minv)
    assert protocol_params(TABLE1, Minv) == TABLE1  # set weights are kept
    with pytest.raises(ValueError, match="set all four weights, or none"):
        HInfParams(omega1=0.5)
    sc = load_scenario("paper")
    robot = DeltaRobot(load_params())
    spec = {c.name: c for c in sc.with_controllers(["hinf", "hinf_table1", "ftc_hinf", "smc", "fl"]).controllers}
    made = {n: make_controller(s, robot, sc.dt_control, sc.saturation) for n, s in spec.items()}
    assert made["hinf"].params == hinf_weights(tuned["hinf"]["w"], Minv)
    assert dataclasses.astuple(made["hinf_table1"].params) == dataclasses.astuple(TABLE1)
    assert made["ftc_hinf"].params.omega_u == made["hinf"].params.omega_u
    assert (made["smc"].params.omega, made["smc"].params.phi) == (tuned["smc"]["omega"], tuned["smc"]["phi"])
    assert made["fl"].params.omega == tuned["fl"]["omega"]
    assert all(c.saturation == sc.saturation for c in made.values())
    assert {"hinf_table1", "ftc_hinf_table1"} <= set(REGISTRY)
    # a gain set in the scenario is kept (smc's phi alone, too)
    assert protocol_params(SMCParams(omega=10.0, phi=0.2), Minv) == SMCParams(omega=10.0, phi=0.2)
    assert protocol_params(SMCParams(phi=0.2), Minv).phi == 0.2


@pytest.mark.parametrize("family", ["hinf", "smc", "fl"])
def test_one_gain_scale_moves_every_pole_by_the_factor(family, Minv):  # noqa: N803
    """`scaled_knobs` (the tune's knob space) and `scaled_params` (any gains of the family) are the same scale."""
    params = {"hinf": HInfParams(), "smc": SMCParams(), "fl": FLParams()}[family]
    knobs = analytic_knobs(family, Minv)
    for s in (0.5, 1.7):
        a = knob_params(family, scaled_knobs(family, knobs, s), params, Minv)
        b = scaled_params(knob_params(family, knobs, params, Minv), s)
        for f in dataclasses.fields(a):
            assert getattr(a, f.name) == pytest.approx(getattr(b, f.name), rel=1e-12)
    if family == "hinf":  # eq 47's poles: every one times s, for Table 1's (not triple-pole) gains as well
        for p0 in (TABLE1, knob_params("hinf", knobs, params, Minv)):
            p1 = scaled_params(p0, 2.0)
            for li in np.linalg.eigvalsh(Minv):

                def poles(p, li=li):
                    a = p.omega3 / p.omega1
                    c = np.sqrt(p.omega2**2 + 2 * p.omega1 * p.omega3) / p.omega1
                    b = li / p.omega_u**2
                    return np.sort(np.roots([1.0, c + b, a + c * b, a * b]).real)  # a double root: real parts

                assert np.allclose(poles(p1), 2.0 * poles(p0), rtol=1e-5)
    with pytest.raises(ValueError, match="gain scale"):
        scaled_params(params, 0.0)
    with pytest.raises(ValueError, match="gain scale"):
        scaled_params(params, -1.0)
