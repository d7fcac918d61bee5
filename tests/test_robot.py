"""The analytical model (deltaftc.model.robot): kinematics, Jacobians, dynamics identities, parameter files."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from deltaftc.errors import ConfigError, WorkspaceError
from deltaftc.model.robot import DeltaRobot, load_params
from deltaftc.resources import PARAMS_FILE


def _states(robot, points, seed=0):
    """(q, qd) pairs at the given workspace points, |qd| <= 1 m/s."""
    rng = np.random.default_rng(seed)
    for p in points:
        yield robot.inverse_kinematics(p), rng.uniform(-1.0, 1.0, 3) / math.sqrt(3)


# -- kinematics ---------------------------------------------------------------------------------
def test_ik_fk_identity(robot, workspace_points):
    for p in workspace_points:
        q = robot.inverse_kinematics(p)
        assert np.max(np.abs(robot.forward_kinematics(q) - p)) <= 1e-9
        assert np.max(np.abs(robot.inverse_kinematics(robot.forward_kinematics(q)) - q)) <= 1e-9
        assert np.max(np.abs(robot.constraint(q, p))) <= 1e-12


def test_jacobian_matches_finite_differences_of_fk(robot, workspace_points):
    h = 1e-6
    for p in workspace_points:
        q = robot.inverse_kinematics(p)
        J = robot.jacobian(q)
        Jfd = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            Jfd[:, j] = (robot.forward_kinematics(q + e) - robot.forward_kinematics(q - e)) / (2 * h)
        assert np.max(np.abs(J - Jfd)) <= 1e-7 * max(1.0, np.max(np.abs(J)))


def test_jacobian_dot_matches_finite_differences_along_motion(robot, workspace_points):
    h = 1e-6
    for q, qd in _states(robot, workspace_points):
        Jd = robot.jacobian_dot(q, qd)
        Jd_fd = (robot.jacobian(q + h * qd) - robot.jacobian(q - h * qd)) / (2 * h)
        assert np.max(np.abs(Jd - Jd_fd)) <= 1e-6 * max(1.0, np.max(np.abs(Jd)))


# -- dynamics -----------------------------------------------------------------------------------
def test_mass_matrix_symmetric_positive_definite(robot, workspace_points):
    for p in workspace_points:
        M, _, _ = robot.dynamics(robot.inverse_kinematics(p), np.zeros(3))
        assert np.allclose(M, M.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() >= robot.params.m_q * (1 - 1e-12)  # M = m_q I + m_p J^T J


def test_mdot_minus_2c_is_skew_symmetric(robot, workspace_points):
    h = 1e-6
    for q, qd in _states(robot, workspace_points):
        _, C, _ = robot.dynamics(q, qd)
        Mp, _, _ = robot.dynamics(q + h * qd, qd)
        Mm, _, _ = robot.dynamics(q - h * qd, qd)
        N = (Mp - Mm) / (2 * h) - 2 * C
        assert np.max(np.abs(N + N.T)) <= 1e-6 * max(1.0, np.max(np.abs(C)))


def test_forward_dynamics_inverts_equation_of_motion(robot, workspace_points):
    rng = np.random.default_rng(5)
    for q, qd in _states(robot, workspace_points):
        tau = rng.uniform(-100, 100, 3)
        qdd = robot.forward_dynamics(q, qd, tau)
        M, C, G = robot.dynamics(q, qd)
        assert np.allclose(M @ qdd + C @ qd + G, tau, rtol=0, atol=1e-9)


def test_gravity_is_gradient_of_potential_energy(robot, workspace_points):
    h = 1e-6
    for p in workspace_points[:20]:
        q = robot.inverse_kinematics(p)
        _, _, G = robot.dynamics(q, np.zeros(3))
        dU = [
            (robot.energy(q + h * e, np.zeros(3)) - robot.energy(q - h * e, np.zeros(3))) / (2 * h) for e in np.eye(3)
        ]
        assert np.allclose(G, dU, rtol=0, atol=1e-6)


@pytest.mark.parametrize("qd0", [(0.0, 0.0, 0.0), (-1.5, -1.0, -2.0)])
def test_energy_is_conserved_under_zero_force(robot, qd0):
    def f(t, x):
        return np.concatenate([x[3:], robot.forward_dynamics(x[:3], x[3:], np.zeros(3))])

    x0 = np.concatenate([robot.q0, qd0])
    sol = solve_ivp(f, (0.0, 0.3), x0, method="DOP853", rtol=1e-10, atol=1e-12, t_eval=np.linspace(0, 0.3, 61))
    assert sol.success
    E = np.array([robot.energy(x[:3], x[3:]) for x in sol.y.T])
    assert np.max(np.abs(E - E[0])) < 1e-6
    assert np.max(np.abs(sol.y[:3, -1] - robot.q0)) > 0.05  # it really moved


# -- reference values at home -------------------------------------------------------------------
def test_home_reference_values(robot):
    P = robot.params
    # By hand, limb 1 in its own vertical plane (radial coordinate x, height z): the platform
    # point is at (r, z0), the slider point at (R - q cos b, -q sin b), and
    #   (R - r - q cos b)^2 + (z0 + q sin b)^2 = l^2
    # i.e. q^2 + 2 q [(r - R) cos b + z0 sin b] + (R - r)^2 + z0^2 - l^2 = 0, smaller root.
    z0 = P.p0[2]
    b = (P.r - P.R) * math.cos(P.beta) + z0 * math.sin(P.beta)
    c = (P.R - P.r) ** 2 + z0**2 - P.l**2
    q_hand = -b - math.sqrt(b * b - c)
    # numbers of the shipped file: b = -0.67/sqrt(2) = -0.473762, c = 0.1164 -> q = 0.145052
    assert q_hand == pytest.approx(0.145052, abs=1e-6)
    assert np.allclose(robot.q0, q_hand, rtol=0, atol=1e-12)
    assert robot.q0 == pytest.approx([0.145052] * 3, abs=1e-6)
    assert np.allclose(robot.forward_kinematics(robot.q0), P.p0, rtol=0, atol=1e-12)
    # symmetry at home: equal slider speeds move the platform straight down/up
    pd = robot.jacobian(robot.q0) @ np.ones(3)
    assert np.allclose(pd[:2], 0.0, atol=1e-12) and pd[2] < 0  # sliders move down the rails
    M, _, G = robot.dynamics(robot.q0, np.zeros(3))
    assert np.allclose(np.diag(M), M[0, 0]) and np.allclose(M[~np.eye(3, dtype=bool)], M[0, 1])
    assert np.allclose(G, G[0])
    # holding still at home: the three sliders carry the lumped weights (virtual work along qd = 1)
    assert G.sum() == pytest.approx(-P.m_q * P.g * math.sin(P.beta) * 3 + P.m_p * P.g * pd[2], rel=1e-12)


# -- errors -------------------------------------------------------------------------------------
def test_ik_outside_workspace_raises_with_point(robot):
    with pytest.raises(WorkspaceError, match=re.escape("(0.0000, 0.0000, -1.5000)")):
        robot.inverse_kinematics(np.array([0.0, 0.0, -1.5]))
    assert robot.in_workspace(robot.params.p0)
    msg = robot.workspace_violation(np.array([0.0, 0.0, -1.5]))
    assert msg is not None and "-1.5000" in msg


def _params_variant(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "params.toml"
    path.write_text(text)
    return path


def _sub(pattern: str, repl: str) -> str:
    text, n = re.subn(pattern, repl, PARAMS_FILE.read_text(), count=1, flags=re.M)
    assert n == 1, pattern
    return text


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (_sub(r"^m_e\s*=.*$", ""), ["'mass.m_e' is missing", "a number > 0"]),
        (_sub(r"^l\s*=.*$", 'l = "long"'), ["geometry.l", "a number > 0", "'long'"]),
        (_sub(r"^l\s*=.*$", "l = true"), ["geometry.l"]),
        (_sub(r"^alpha_deg\s*=.*$", "alpha_deg = [0, 120]"), ["geometry.alpha_deg", "3 numbers"]),
        (_sub(r"^beta_deg\s*=.*$", "beta_deg = 95.0"), ["geometry.beta_deg"]),
        (_sub(r"^m_a\s*=.*$", "m_a = -1.0"), ["mass.m_a"]),
        (_sub(r"^w\s*=.*$", "w = 0.06\nwidth = 2"), ["'geometry.width' is unknown"]),
        (_sub(r"^\[slider\]", "[sliders]"), ["'slider' is missing", "a table"]),
        (_sub(r"^q_max\s*=.*$", "q_max = -1.0"), ["slider.q_max"]),
        (PARAMS_FILE.read_text() + "\n[extra]\nx = 1\n", ["'extra' is unknown"]),
        (_sub(r"^R\s*=.*$", "R = = 0.3"), ["malformed TOML"]),
    ],
)
def test_load_params_errors_name_file_and_key(tmp_path, text, words):
    path = _params_variant(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_params(path)
    msg = str(exc.value)
    assert str(path) in msg
    for w in words:
        assert w in msg, msg


def test_load_params_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=re.escape(str(path)) + ".*not found"):
        load_params(path)


def test_unassemblable_geometry_names_file(tmp_path):
    path = _params_variant(tmp_path, _sub(r"^l\s*=.*$", "l = 0.1"))
    with pytest.raises(ConfigError, match=re.escape(str(path)) + ".*cannot be assembled"):
        DeltaRobot.from_file(path)


def test_shipped_params_round_trip(robot):
    P = load_params(PARAMS_FILE)
    assert P.l == 0.35 and P.beta == pytest.approx(math.pi / 4)
    assert np.allclose(P.alpha, np.radians([90, 210, 330]))
    assert P.m_q == pytest.approx(1.1) and P.m_p == pytest.approx(0.8)
    assert robot.source == PARAMS_FILE


def test_joint_reference_is_the_per_point_model_bit_for_bit(robot, workspace_points):
    """The vectorised reference (q, qd, qdd) of a trajectory equals robot.py's IK, J and Jdot point by
    point exactly (the reference every episode tracks must not depend on how it was computed)."""
    from deltaftc.model.kinematics import joint_reference

    rng = np.random.default_rng(7)
    p = np.asarray(workspace_points, float)
    pd = rng.normal(0.0, 0.2, p.shape)
    pdd = rng.normal(0.0, 2.0, p.shape)
    q, qd, qdd = joint_reference(robot, p, pd, pdd)
    for k in range(len(p)):
        qk = robot.inverse_kinematics(p[k])
        J = robot.jacobian(qk, p[k])
        qdk = np.linalg.solve(J, pd[k])
        Jd = robot.jacobian_dot(qk, qdk, p[k])
        assert np.array_equal(q[k], qk)
        assert np.array_equal(qd[k], qdk)
        assert np.array_equal(qdd[k], np.linalg.solve(J, pdd[k] - Jd @ qdk))
