"""The tuning protocol (controllers/tuning.py): one bandwidth, critically damped, for every controller."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from deltaftc.controllers import REGISTRY
from deltaftc.controllers.hinf import TABLE1, HInfParams
from deltaftc.controllers.tuning import (
    PD_BANDWIDTH_RATIO,
    hinf_bandwidths,
    matched_omega,
    protocol_hinf,
    protocol_params,
    target_bandwidth,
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


def test_zeros_mean_the_protocol_and_the_episode_resolves_them(Minv):  # noqa: N803
    assert protocol_params(HInfParams(), Minv) == dataclasses.replace(protocol_hinf(Minv), true_velocity=False)
    assert protocol_params(TABLE1, Minv) == TABLE1  # set weights are kept
    with pytest.raises(ValueError, match="set all four weights, or none"):
        HInfParams(omega1=0.5)
    sc = load_scenario("paper")
    robot = DeltaRobot(load_params())
    spec = {c.name: c for c in sc.with_controllers(["hinf", "hinf_table1", "ftc_hinf", "smc"]).controllers}
    made = {n: make_controller(s, robot, sc.dt_control, sc.saturation) for n, s in spec.items()}
    assert made["hinf"].params == protocol_hinf(Minv) and dataclasses.astuple(
        made["hinf_table1"].params
    ) == dataclasses.astuple(TABLE1)
    assert made["ftc_hinf"].params.omega_u == protocol_hinf(Minv).omega_u
    assert made["smc"].params.omega == pytest.approx(matched_omega(TABLE1, Minv))
    assert all(c.saturation == sc.saturation for c in made.values())
    assert {"hinf_table1", "ftc_hinf_table1"} <= set(REGISTRY)
