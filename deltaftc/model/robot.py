"""Analytical model of the 3[P2(US)] delta robot (paper §3 kinematics, §4 dynamics).

Geometry follows eq 8 (eqs 4-6 of the paper disagree with it; eq 8 holds)::

    u_i = (sin a_i, -cos a_i, 0)          radial unit vector of limb i
    A_i = R u_i                            top of rail i
    a_i = -cos(beta) u_i - sin(beta) e_z   rail direction (slider moves down and inwards)
    C_i = A_i + q_i a_i                    slider point
    B_i = p + r u_i                        platform point
    |B_i - C_i| = l                        loop closure (eq 1/8)

With the paper's lumping (eqs 20-22: m_q = m_a + m_II/2, m_p = m_e + 3 m_II/2) the
reduced dynamics (eqs 24-27) read  tau = M qdd + C qd + G  with

    M = m_q I + m_p J^T J,   C = m_p J^T Jdot,   G = -m_q g sin(beta) 1 + m_p g J^T e_z.

All units SI; angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from deltaftc._jit import jitable
from deltaftc.config import REQUIRED, Table, read_toml
from deltaftc.errors import ConfigError, WorkspaceError
from deltaftc.memo import memo
from deltaftc.resources import PARAMS_FILE


@dataclass(frozen=True)
class RealisticParams:
    """Effects present only in the `realistic` MuJoCo plant (the model ignores them)."""

    slider_damping: float = 1.5
    slider_frictionloss: float = 0.3
    slider_armature: float = 0.02
    hinge_damping: float = 0.0005
    payload: float = 0.1


@dataclass(frozen=True)
class RobotParams:
    """Geometric and inertial parameters (SI units, angles in rad)."""

    R: float = 0.30
    r: float = 0.05
    l: float = 0.35
    beta: float = math.radians(45.0)
    alpha: np.ndarray = field(default_factory=lambda: np.radians([90.0, 210.0, 330.0]))
    w: float = 0.06
    m_a: float = 1.0
    m_II: float = 0.2
    m_e: float = 0.5
    g: float = 9.81
    p0: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -0.42]))
    q_min: float = 0.0
    q_max: float = 0.34
    realistic: RealisticParams = field(default_factory=RealisticParams)

    @property
    def m_q(self) -> float:
        """Lumped slider-side mass (eq 21)."""
        return self.m_a + self.m_II / 2.0

    @property
    def m_p(self) -> float:
        """Lumped platform-side mass (eq 21)."""
        return self.m_e + 3.0 * self.m_II / 2.0


def load_params(path: str | Path = PARAMS_FILE) -> RobotParams:
    """Read and validate a parameter file; errors name the file and key (`deltaftc.config.Table`)."""
    path = Path(path)
    top = Table(str(path), "", read_toml(path, "parameter file"))
    geo, mass, env = top.sub("geometry", True), top.sub("mass", True), top.sub("environment", True)
    home, slider, rl = top.sub("home", True), top.sub("slider", True), top.sub("realistic", True)
    vals: dict[str, object] = {f"geometry.{k}": geo.num(k, REQUIRED, above=0.0, unit="m") for k in ("R", "r", "l", "w")}
    vals["geometry.beta_deg"] = geo.num("beta_deg", REQUIRED, above=0.0, below=90.0, unit="degrees")
    vals["geometry.alpha_deg"] = np.array(geo.numbers("alpha_deg", 3, REQUIRED))
    vals |= {f"mass.{k}": mass.num(k, REQUIRED, above=0.0, unit="kg") for k in ("m_a", "m_II", "m_e")}
    vals["environment.g"] = env.num("g", REQUIRED, 0.0, unit="m/s^2")
    vals["home.p0"] = np.array(home.numbers("p0", 3, REQUIRED))
    vals |= {f"slider.{k}": slider.num(k, REQUIRED, unit="m") for k in ("q_min", "q_max")}
    for k in (f.name for f in fields(RealisticParams)):
        vals[f"realistic.{k}"] = rl.num(k, REQUIRED, 0.0)
    for t in (geo, mass, env, home, slider, rl, top):
        t.finish()
    if vals["slider.q_max"] <= vals["slider.q_min"]:
        raise ConfigError(f"{path}: key 'slider.q_max' must be > slider.q_min")
    real = RealisticParams(**{f.name: vals[f"realistic.{f.name}"] for f in fields(RealisticParams)})
    return RobotParams(
        R=vals["geometry.R"],
        r=vals["geometry.r"],
        l=vals["geometry.l"],
        beta=math.radians(vals["geometry.beta_deg"]),
        alpha=np.radians(vals["geometry.alpha_deg"]),
        w=vals["geometry.w"],
        m_a=vals["mass.m_a"],
        m_II=vals["mass.m_II"],
        m_e=vals["mass.m_e"],
        g=vals["environment.g"],
        p0=vals["home.p0"],
        q_min=vals["slider.q_min"],
        q_max=vals["slider.q_max"],
        realistic=real,
    )


class DeltaRobot:
    """Closed-form kinematics and reduced Lagrangian dynamics of the delta robot.

    Arrays are length-3 (one entry per limb) unless stated.  Every method is pure
    (no state), so one instance can be shared by observers and controllers.
    """

    def __init__(self, params: RobotParams, source: Path | None = None):
        self.params = params
        self.source = source
        P = params
        a = np.asarray(P.alpha, dtype=float)
        self.u = np.stack([np.sin(a), -np.cos(a), np.zeros(3)], axis=1)  # rows u_i
        self.t = np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)  # tangential e_z x u_i
        cb, sb = math.cos(P.beta), math.sin(P.beta)
        self.n = cb * self.u + sb * np.array([0.0, 0.0, 1.0])  # -a_i (unit)
        self.rail = -self.n  # a_i
        self.A = P.R * self.u
        self._d0 = (P.r - P.R) * self.u  # p-independent part of B_i - C_i at q = 0
        try:
            self.q0 = self.inverse_kinematics(P.p0)
        except WorkspaceError as exc:
            where = f"{source}: " if source else ""
            raise ConfigError(f"{where}geometry cannot be assembled at home p0={_fmt(P.p0)} m: {exc}") from None

    # -- construction -----------------------------------------------------------------
    @classmethod
    def default(cls) -> DeltaRobot:
        """The robot of the shipped parameter file (`models/delta3p2us/params.toml`), read once per
        process (an instance holds no state, so every caller can share it)."""
        return _default_robot()

    @classmethod
    def from_file(cls, path: str | Path) -> DeltaRobot:
        return cls(load_params(path), source=Path(path))

    def with_params(self, **changes: object) -> DeltaRobot:
        return DeltaRobot(replace(self.params, **changes), source=self.source)

    # -- kinematics (eqs 8-16) --------------------------------------------------------
    def slider_points(self, q: np.ndarray) -> np.ndarray:
        """C_i = A_i + q_i a_i, shape (3, 3)."""
        return self.A + np.asarray(q, dtype=float)[:, None] * self.rail

    def rod_vectors(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """s_i = B_i - C_i (rows), shape (3, 3); |s_i| = l on the manifold."""
        return np.asarray(p, dtype=float) + self._d0 + np.asarray(q, dtype=float)[:, None] * self.n

    def constraint(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """f_i of eq 8 (written as |s_i|^2 - l^2)."""
        s = self.rod_vectors(q, p)
        return np.einsum("ij,ij->i", s, s) - self.params.l**2

    def inverse_kinematics(self, p: np.ndarray) -> np.ndarray:
        """q for platform position p (working branch: the smaller root of each quadratic).

        Raises WorkspaceError when some limb cannot reach p.
        """
        p = np.asarray(p, dtype=float)
        d = p + self._d0  # s_i = d_i + q_i n_i
        dn = np.einsum("ij,ij->i", d, self.n)
        disc = dn * dn - np.einsum("ij,ij->i", d, d) + self.params.l**2
        if np.any(disc < 0) or not np.all(np.isfinite(disc)):
            bad = [i + 1 for i in range(3) if not disc[i] >= 0]
            raise WorkspaceError(f"point {_fmt(p)} m is outside the workspace: limb(s) {bad} cannot reach it")
        return -dn - np.sqrt(disc)

    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """p for slider positions q: the lower intersection of three spheres (same branch as IK)."""
        q = np.asarray(q, dtype=float)
        c = self.slider_points(q) - self.params.r * self.u  # sphere centres, radius l
        l2 = self.params.l**2
        ex = c[1] - c[0]
        d = np.linalg.norm(ex)
        ex = ex / d
        i = ex @ (c[2] - c[0])
        ey = c[2] - c[0] - i * ex
        ny = np.linalg.norm(ey)
        if d < 1e-12 or ny < 1e-12:
            raise WorkspaceError(f"slider positions {_fmt(q)} m give a degenerate sphere configuration")
        ey = ey / ny
        ez = np.array([ex[1] * ey[2] - ex[2] * ey[1], ex[2] * ey[0] - ex[0] * ey[2], ex[0] * ey[1] - ex[1] * ey[0]])
        j = ey @ (c[2] - c[0])
        x = d / 2.0
        y = (i * i + j * j - 2.0 * i * x) / (2.0 * j)
        z2 = l2 - x * x - y * y
        if z2 < 0 or not math.isfinite(z2):
            raise WorkspaceError(f"slider positions {_fmt(q)} m have no forward-kinematics solution")
        z = math.sqrt(z2)
        base = c[0] + x * ex + y * ey
        p1, p2 = base + z * ez, base - z * ez
        return p1 if p1[2] < p2[2] else p2

    def jacobian_parts(self, q: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """J_p = df/dp (rows s_i^T) and the diagonal of J_q = df/dq (s_i . n_i), eqs 10, 14-15.

        (Both scaled by 1/2 relative to d(|s|^2 - l^2), which cancels in J.)
        """
        s = self.rod_vectors(q, p)
        return s, np.einsum("ij,ij->i", s, self.n)

    def jacobian(self, q: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """J with pdot = J qdot (eq 11): J = -J_p^{-1} J_q."""
        if p is None:
            p = self.forward_kinematics(q)
        Jp, dq = self.jacobian_parts(q, p)
        return -np.linalg.solve(Jp, np.diag(dq))

    def jacobian_dot(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """dJ/dt at (q, qdot), from differentiating eq 9 (eq 16): Jdot = -J_p^{-1}(Jdot_p J + Jdot_q)."""
        if p is None:
            p = self.forward_kinematics(q)
        J = self.jacobian(q, p)
        return self._jdot(q, np.asarray(qd, float), p, J)

    def _jdot(self, q: np.ndarray, qd: np.ndarray, p: np.ndarray, J: np.ndarray) -> np.ndarray:
        s = self.rod_vectors(q, p)
        pd = J @ qd
        sd = pd + qd[:, None] * self.n  # d/dt s_i
        # d/dt of (S J + D) = 0, S rows s_i, D = diag(s_i . n_i)
        Sd_J = sd @ J  # row i: sd_i^T J
        Dd = np.einsum("ij,ij->i", sd, self.n)
        return -np.linalg.solve(s, Sd_J + np.diag(Dd))

    # -- dynamics (eqs 20-27) ---------------------------------------------------------
    def dynamics(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M, C, G) with tau = M qdd + C qd + G (eq 26)."""
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        p = self.forward_kinematics(q)
        J = self.jacobian(q, p)
        Jd = self._jdot(q, qd, p, J)
        P = self.params
        mq, mp = P.m_q, P.m_p
        M = mq * np.eye(3) + mp * J.T @ J
        C = mp * J.T @ Jd
        G = -mq * P.g * math.sin(P.beta) * np.ones(3) + mp * P.g * J[2, :]
        return M, C, G

    def model_terms(self, q: np.ndarray) -> ModelTerms:
        """Everything that depends on q only (FK, J, M, M^-1, G), plus a cheap C(qd).

        Evaluated in closed form on Python floats (3x3 inverses by cofactors, no numpy on 3x3:
        about 10x faster than the array version); the compiled engine (`deltaftc.engine.kernel`) compiles
        the same `terms_core`, so both engines give bit-identical results.  Raises like
        `forward_kinematics` (WorkspaceError), or LinAlgError for a singular S or M.
        """
        kc = self.__dict__.get("_kconst")
        if kc is None:
            kc = self._kconst = (model_constants(self), tuple(self.n.ravel().tolist()), float(self.params.m_p))
        q0, q1, q2 = np.asarray(q, float).tolist()
        return ModelTerms._from_flat(_terms_flat(kc[0], q0, q1, q2), (q0, q1, q2), self.n, kc[1], kc[2])

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """qdd = M^{-1}(tau - C qd - G)."""
        M, C, G = self.dynamics(q, qd)
        return np.linalg.solve(M, np.asarray(tau, float) - C @ np.asarray(qd, float) - G)

    def energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """Kinetic + potential energy of the lumped model (eqs 20, 22), J."""
        P = self.params
        p = self.forward_kinematics(q)
        pd = self.jacobian(q, p) @ qd
        K = 0.5 * P.m_q * float(qd @ qd) + 0.5 * P.m_p * float(pd @ pd)
        U = -P.m_q * P.g * math.sin(P.beta) * float(np.sum(q)) + P.m_p * P.g * float(p[2])
        return K + U

    # -- singularities and workspace --------------------------------------------------
    def condition_numbers(self, q: np.ndarray, p: np.ndarray | None = None) -> tuple[float, float]:
        """(cond J_p, cond J_q): J_p -> inf at parallel singularities, J_q at serial ones."""
        if p is None:
            p = self.forward_kinematics(q)
        Jp, dq = self.jacobian_parts(q, p)
        s_norm = Jp / self.params.l  # unit rod directions: scale-free condition number
        cond_p = float(np.linalg.cond(s_norm))
        adq = np.abs(dq) / self.params.l
        cond_q = float(np.inf if adq.min() <= 0 else adq.max() / adq.min())
        return cond_p, cond_q

    def workspace_violation(self, p: np.ndarray, cond_max: float = 20.0) -> str | None:
        """None when p is a usable pose, else a sentence saying which limit it breaks."""
        p = np.asarray(p, float)
        try:
            q = self.inverse_kinematics(p)
        except WorkspaceError as exc:
            return str(exc)
        P = self.params
        for i in range(3):
            if not P.q_min <= q[i] <= P.q_max:
                return (
                    f"point {_fmt(p)} m needs slider {i + 1} at q={q[i]:.4f} m, "
                    f"outside its range [{P.q_min}, {P.q_max}] m"
                )
        cp, cq = self.condition_numbers(q, p)
        if cp > cond_max or cq > cond_max:
            return (
                f"point {_fmt(p)} m is too close to a singularity (cond J_p={cp:.1f}, cond J_q={cq:.1f} > {cond_max})"
            )
        return None

    def in_workspace(self, p: np.ndarray, cond_max: float = 20.0) -> bool:
        return self.workspace_violation(p, cond_max) is None


def model_constants(robot: DeltaRobot) -> tuple[float, ...]:
    """Per-limb geometry and lumped-mass constants of `_terms_flat`, as Python floats."""
    P = robot.params
    A, rail, n, d0 = robot.A.tolist(), robot.rail.tolist(), robot.n.tolist(), robot._d0.tolist()
    ru = (P.r * robot.u).tolist()
    out: list[float] = []
    for i in range(3):
        out += [A[i][0], A[i][1], A[i][2], rail[i][0], rail[i][1], rail[i][2], ru[i][0], ru[i][1], ru[i][2]]
    for i in range(3):
        out += [n[i][0], n[i][1], n[i][2], d0[i][0], d0[i][1], d0[i][2]]
    g0 = -P.m_q * P.g * math.sin(P.beta)
    out += [P.l**2, P.m_q, P.m_p, g0, P.m_p * P.g]
    return tuple(float(x) for x in out)


def _singular(what: str) -> np.linalg.LinAlgError:
    return np.linalg.LinAlgError(f"Singular matrix ({what})")


# error codes of `terms_core` (its compiled callers cannot raise formatted exceptions)
TERMS_OK, TERMS_DEGENERATE, TERMS_NO_FK, TERMS_SINGULAR_S, TERMS_SINGULAR_M = 0, 1, 2, 3, 4


def _terms_flat(K: tuple[float, ...], q0: float, q1: float, q2: float) -> tuple:
    """FK, S^-1, J, M, M^-1, G and the C-factors Lm = -m_p J^T S^-1, Km = M^-1 Lm at q, in scalars.

    Returns ``(p, Sinv, J, M, Minv, G, Lm, Km)`` with every matrix a flat row-major 9-tuple.
    The FK is the lower intersection of three spheres (same construction and same errors as
    `DeltaRobot.forward_kinematics`).
    """
    code, flat = terms_core(K, q0, q1, q2)
    if code:
        raise terms_error(code, (q0, q1, q2))
    return flat


def terms_error(code: int, q: tuple[float, float, float]) -> Exception:
    """The exception `_terms_flat` raises for a `terms_core` error code at slider positions q."""
    if code == TERMS_DEGENERATE:
        return WorkspaceError(f"slider positions {_fmt(q)} m give a degenerate sphere configuration")
    if code == TERMS_NO_FK:
        return WorkspaceError(f"slider positions {_fmt(q)} m have no forward-kinematics solution")
    return _singular("S" if code == TERMS_SINGULAR_S else "M")


_NAN3 = (math.nan, math.nan, math.nan)
_NAN9 = (math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)


@jitable
def terms_core(K, q0: float, q1: float, q2: float) -> tuple:  # tuple or array of 51
    """`_terms_flat` returning ``(error code, flat)`` instead of raising (flat is NaN on error);
    compiled into the compiled engine (deltaftc.engine.kernel) as it is."""
    bad = (_NAN3, _NAN9, _NAN9, _NAN9, _NAN9, _NAN3, _NAN9, _NAN9)
    (A0x, A0y, A0z, r0x, r0y, r0z, u0x, u0y, u0z,
     A1x, A1y, A1z, r1x, r1y, r1z, u1x, u1y, u1z,
     A2x, A2y, A2z, r2x, r2y, r2z, u2x, u2y, u2z,
     n0x, n0y, n0z, d0x, d0y, d0z,
     n1x, n1y, n1z, d1x, d1y, d1z,
     n2x, n2y, n2z, d2x, d2y, d2z,
     l2, mq, mp, g0, mpg) = K  # fmt: skip
    # sphere centres c_i = C_i - r u_i (radius l)
    c0x, c0y, c0z = A0x + q0 * r0x - u0x, A0y + q0 * r0y - u0y, A0z + q0 * r0z - u0z
    c1x, c1y, c1z = A1x + q1 * r1x - u1x, A1y + q1 * r1y - u1y, A1z + q1 * r1z - u1z
    c2x, c2y, c2z = A2x + q2 * r2x - u2x, A2y + q2 * r2y - u2y, A2z + q2 * r2z - u2z
    ex, ey, ez = c1x - c0x, c1y - c0y, c1z - c0z
    d = math.sqrt(ex * ex + ey * ey + ez * ez)
    if d < 1e-12:
        return TERMS_DEGENERATE, bad
    ex, ey, ez = ex / d, ey / d, ez / d
    wx, wy, wz = c2x - c0x, c2y - c0y, c2z - c0z
    i = ex * wx + ey * wy + ez * wz
    fx, fy, fz = wx - i * ex, wy - i * ey, wz - i * ez
    ny = math.sqrt(fx * fx + fy * fy + fz * fz)
    if ny < 1e-12:
        return TERMS_DEGENERATE, bad
    fx, fy, fz = fx / ny, fy / ny, fz / ny
    gx, gy, gz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
    j = fx * wx + fy * wy + fz * wz
    x = d * 0.5
    z2 = math.nan
    if j != 0.0:
        y = (i * i + j * j - 2.0 * i * x) / (2.0 * j)
        z2 = l2 - x * x - y * y
    if not 0.0 <= z2 < math.inf:
        return TERMS_NO_FK, bad
    z = math.sqrt(z2)
    bx, by, bz = c0x + x * ex + y * fx, c0y + x * ey + y * fy, c0z + x * ez + y * fz
    if not bz + z * gz < bz - z * gz:
        z = -z
    px, py, pz = bx + z * gx, by + z * gy, bz + z * gz
    # rod vectors s_i = B_i - C_i (rows of S = J_p) and s_i . n_i (diagonal of J_q)
    s00, s01, s02 = px + d0x + q0 * n0x, py + d0y + q0 * n0y, pz + d0z + q0 * n0z
    s10, s11, s12 = px + d1x + q1 * n1x, py + d1y + q1 * n1y, pz + d1z + q1 * n1z
    s20, s21, s22 = px + d2x + q2 * n2x, py + d2y + q2 * n2y, pz + d2z + q2 * n2z
    e0 = s00 * n0x + s01 * n0y + s02 * n0z
    e1 = s10 * n1x + s11 * n1y + s12 * n1z
    e2 = s20 * n2x + s21 * n2y + s22 * n2z
    # S^-1 by cofactors
    a00, a01, a02 = s11 * s22 - s12 * s21, s02 * s21 - s01 * s22, s01 * s12 - s02 * s11
    a10, a11, a12 = s12 * s20 - s10 * s22, s00 * s22 - s02 * s20, s02 * s10 - s00 * s12
    a20, a21, a22 = s10 * s21 - s11 * s20, s01 * s20 - s00 * s21, s00 * s11 - s01 * s10
    det = s00 * a00 + s01 * a10 + s02 * a20
    if det == 0.0:
        return TERMS_SINGULAR_S, bad
    i00, i01, i02, i10, i11, i12, i20, i21, i22 = (
        a00 / det,
        a01 / det,
        a02 / det,
        a10 / det,
        a11 / det,
        a12 / det,
        a20 / det,
        a21 / det,
        a22 / det,
    )
    # J = -S^-1 diag(s . n)
    j00, j01, j02 = -(i00 * e0), -(i01 * e1), -(i02 * e2)
    j10, j11, j12 = -(i10 * e0), -(i11 * e1), -(i12 * e2)
    j20, j21, j22 = -(i20 * e0), -(i21 * e1), -(i22 * e2)
    # M = m_q I + m_p J^T J (symmetric)
    m00 = mq + mp * (j00 * j00 + j10 * j10 + j20 * j20)
    m11 = mq + mp * (j01 * j01 + j11 * j11 + j21 * j21)
    m22 = mq + mp * (j02 * j02 + j12 * j12 + j22 * j22)
    m01 = mp * (j00 * j01 + j10 * j11 + j20 * j21)
    m02 = mp * (j00 * j02 + j10 * j12 + j20 * j22)
    m12 = mp * (j01 * j02 + j11 * j12 + j21 * j22)
    b00, b01, b02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
    b11, b12, b22 = m00 * m22 - m02 * m02, m02 * m01 - m00 * m12, m00 * m11 - m01 * m01
    detm = m00 * b00 + m01 * b01 + m02 * b02
    if detm == 0.0:
        return TERMS_SINGULAR_M, bad
    v00, v01, v02, v11, v12, v22 = b00 / detm, b01 / detm, b02 / detm, b11 / detm, b12 / detm, b22 / detm
    # Lm = -m_p J^T S^-1  (C(qd) = Lm X(qd)),  Km = M^-1 Lm  (M^-1 C(qd) = Km X(qd))
    l00 = -(mp * (j00 * i00 + j10 * i10 + j20 * i20))
    l01 = -(mp * (j00 * i01 + j10 * i11 + j20 * i21))
    l02 = -(mp * (j00 * i02 + j10 * i12 + j20 * i22))
    l10 = -(mp * (j01 * i00 + j11 * i10 + j21 * i20))
    l11 = -(mp * (j01 * i01 + j11 * i11 + j21 * i21))
    l12 = -(mp * (j01 * i02 + j11 * i12 + j21 * i22))
    l20 = -(mp * (j02 * i00 + j12 * i10 + j22 * i20))
    l21 = -(mp * (j02 * i01 + j12 * i11 + j22 * i21))
    l22 = -(mp * (j02 * i02 + j12 * i12 + j22 * i22))
    k00, k01, k02 = (
        v00 * l00 + v01 * l10 + v02 * l20,
        v00 * l01 + v01 * l11 + v02 * l21,
        v00 * l02 + v01 * l12 + v02 * l22,
    )
    k10, k11, k12 = (
        v01 * l00 + v11 * l10 + v12 * l20,
        v01 * l01 + v11 * l11 + v12 * l21,
        v01 * l02 + v11 * l12 + v12 * l22,
    )
    k20, k21, k22 = (
        v02 * l00 + v12 * l10 + v22 * l20,
        v02 * l01 + v12 * l11 + v22 * l21,
        v02 * l02 + v12 * l12 + v22 * l22,
    )
    return TERMS_OK, (
        (px, py, pz),
        (i00, i01, i02, i10, i11, i12, i20, i21, i22),
        (j00, j01, j02, j10, j11, j12, j20, j21, j22),
        (m00, m01, m02, m01, m11, m12, m02, m12, m22),
        (v00, v01, v02, v01, v11, v12, v02, v12, v22),
        (g0 + mpg * j20, g0 + mpg * j21, g0 + mpg * j22),
        (l00, l01, l02, l10, l11, l12, l20, l21, l22),
        (k00, k01, k02, k10, k11, k12, k20, k21, k22),
    )


@jitable
def mv(A: tuple[float, ...], v0: float, v1: float, v2: float) -> tuple[float, float, float]:
    """A v for a flat row-major 3x3 A."""
    return (
        A[0] * v0 + A[1] * v1 + A[2] * v2,
        A[3] * v0 + A[4] * v1 + A[5] * v2,
        A[6] * v0 + A[7] * v1 + A[8] * v2,
    )


@jitable
def xmat(J, n, qd0: float, qd1: float, qd2: float) -> tuple[float, ...]:  # flat 9-tuples
    """X(qd) = Sdot J + diag(Ddot) for flat J and n (see ModelTerms)."""
    j00, j01, j02, j10, j11, j12, j20, j21, j22 = J
    p0, p1, p2 = mv(J, qd0, qd1, qd2)
    s00, s01, s02 = p0 + qd0 * n[0], p1 + qd0 * n[1], p2 + qd0 * n[2]
    s10, s11, s12 = p0 + qd1 * n[3], p1 + qd1 * n[4], p2 + qd1 * n[5]
    s20, s21, s22 = p0 + qd2 * n[6], p1 + qd2 * n[7], p2 + qd2 * n[8]
    return (
        s00 * j00 + s01 * j10 + s02 * j20 + (s00 * n[0] + s01 * n[1] + s02 * n[2]),
        s00 * j01 + s01 * j11 + s02 * j21,
        s00 * j02 + s01 * j12 + s02 * j22,
        s10 * j00 + s11 * j10 + s12 * j20,
        s10 * j01 + s11 * j11 + s12 * j21 + (s10 * n[3] + s11 * n[4] + s12 * n[5]),
        s10 * j02 + s11 * j12 + s12 * j22,
        s20 * j00 + s21 * j10 + s22 * j20,
        s20 * j01 + s21 * j11 + s22 * j21,
        s20 * j02 + s21 * j12 + s22 * j22 + (s20 * n[6] + s21 * n[7] + s22 * n[8]),
    )


@jitable
def xw(J, n, qd0: float, qd1: float, qd2: float, w0: float, w1: float, w2: float) -> tuple[float, float, float]:
    """X(qd) w without forming X: Sdot (J w) + Ddot * w."""
    p0, p1, p2 = mv(J, qd0, qd1, qd2)
    u0, u1, u2 = mv(J, w0, w1, w2)
    s00, s01, s02 = p0 + qd0 * n[0], p1 + qd0 * n[1], p2 + qd0 * n[2]
    s10, s11, s12 = p0 + qd1 * n[3], p1 + qd1 * n[4], p2 + qd1 * n[5]
    s20, s21, s22 = p0 + qd2 * n[6], p1 + qd2 * n[7], p2 + qd2 * n[8]
    return (
        s00 * u0 + s01 * u1 + s02 * u2 + (s00 * n[0] + s01 * n[1] + s02 * n[2]) * w0,
        s10 * u0 + s11 * u1 + s12 * u2 + (s10 * n[3] + s11 * n[4] + s12 * n[5]) * w1,
        s20 * u0 + s21 * u1 + s22 * u2 + (s20 * n[6] + s21 * n[7] + s22 * n[8]) * w2,
    )


class ModelTerms:
    """Model quantities at one slider position q (see DeltaRobot.model_terms).

    Attributes q, p, J, Sinv, M, Minv, G are numpy arrays made on first access; the hot loop
    uses the flat float tuples (`f_*`) and the methods `xmat`, `cw`, `minv_cw`, which compute
    with the Coriolis factorisation

        Jdot(qd) = -S^-1 X(qd),   X(qd) = Sdot(qd) J + diag(Ddot(qd))    (eq 16)
        C(qd) = m_p J^T Jdot = Lm X(qd),   M^-1 C(qd) = Km X(qd)
    """

    __slots__ = ("f_q", "f_p", "f_Sinv", "f_J", "f_M", "f_Minv", "f_G", "f_L", "f_K", "f_n", "m_p", "_n", "_arr")

    def __init__(self, q, p, J, Sinv, M, Minv, G, n, m_p):  # noqa: N803 - the model's names
        """From arrays (the historical signature); the flat factors are derived from them."""
        f = lambda a: tuple(float(x) for x in np.asarray(a, float).ravel())  # noqa: E731
        self.f_q, self.f_p, self.f_J, self.f_Sinv = f(q), f(p), f(J), f(Sinv)
        self.f_M, self.f_Minv, self.f_G = f(M), f(Minv), f(G)
        L = -float(m_p) * np.asarray(J, float).T @ np.asarray(Sinv, float)
        self.f_L, self.f_K = f(L), f(np.asarray(Minv, float) @ L)
        self._n, self.f_n, self.m_p = np.asarray(n, float), f(n), float(m_p)
        self._arr: dict[str, np.ndarray] = {}

    @classmethod
    def _from_flat(
        cls, flat: tuple, q: tuple[float, float, float], n: np.ndarray, f_n: tuple[float, ...], m_p: float
    ) -> ModelTerms:
        self = object.__new__(cls)
        self.f_p, self.f_Sinv, self.f_J, self.f_M, self.f_Minv, self.f_G, self.f_L, self.f_K = flat
        self.f_q, self._n, self.f_n, self.m_p = q, n, f_n, m_p
        self._arr = {}
        return self

    def _a(self, name: str, flat: tuple[float, ...], shape: tuple[int, ...]) -> np.ndarray:
        a = self._arr.get(name)
        if a is None:
            a = self._arr[name] = np.array(flat).reshape(shape)
        return a

    @property
    def q(self) -> np.ndarray:
        return self._a("q", self.f_q, (3,))

    @property
    def p(self) -> np.ndarray:
        return self._a("p", self.f_p, (3,))

    @property
    def J(self) -> np.ndarray:  # noqa: N802
        return self._a("J", self.f_J, (3, 3))

    @property
    def Sinv(self) -> np.ndarray:  # noqa: N802
        return self._a("Sinv", self.f_Sinv, (3, 3))

    @property
    def M(self) -> np.ndarray:  # noqa: N802
        return self._a("M", self.f_M, (3, 3))

    @property
    def Minv(self) -> np.ndarray:  # noqa: N802
        return self._a("Minv", self.f_Minv, (3, 3))

    @property
    def G(self) -> np.ndarray:  # noqa: N802
        return self._a("G", self.f_G, (3,))

    @property
    def n(self) -> np.ndarray:
        return self._n

    # -- fast scalar products (flat tuples in, tuples out) -----------------------------------
    def xmat(self, qd0: float, qd1: float, qd2: float) -> tuple[float, ...]:
        """X(qd) = Sdot J + diag(Ddot) (flat 3x3): Jdot = -S^-1 X, C = Lm X, M^-1 C = Km X."""
        return xmat(self.f_J, self.f_n, qd0, qd1, qd2)

    def xw(self, qd: tuple[float, float, float], w: tuple[float, float, float]) -> tuple[float, float, float]:
        """X(qd) w without forming X: Sdot (J w) + Ddot * w."""
        return xw(self.f_J, self.f_n, qd[0], qd[1], qd[2], w[0], w[1], w[2])

    def cw(self, qd: tuple[float, float, float], w: tuple[float, float, float]) -> tuple[float, float, float]:
        """C(qd) w."""
        return mv(self.f_L, *self.xw(qd, w))

    def minv_cw(self, qd: tuple[float, float, float], w: tuple[float, float, float]) -> tuple[float, float, float]:
        """M^-1 C(qd) w."""
        return mv(self.f_K, *self.xw(qd, w))

    # -- array API -----------------------------------------------------------------------------
    def jdot(self, qd: np.ndarray) -> np.ndarray:
        """Jdot at (q, qd) (eq 16): -S^-1 (Sdot J + Ddot)."""
        X = np.array(self.xmat(*np.asarray(qd, float).tolist())).reshape(3, 3)
        return -self.Sinv @ X

    def C(self, qd: np.ndarray) -> np.ndarray:  # noqa: N802
        """Coriolis/centrifugal matrix C(q, qd) = m_p J^T Jdot (eq 27)."""
        X = np.array(self.xmat(*np.asarray(qd, float).tolist())).reshape(3, 3)
        return np.array(self.f_L).reshape(3, 3) @ X


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v, float).ravel()) + ")"


@memo(maxsize=1)
def _default_robot() -> DeltaRobot:
    return DeltaRobot.from_file(PARAMS_FILE)
