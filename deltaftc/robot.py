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
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import ConfigError, WorkspaceError

MODEL_DIR = Path(__file__).resolve().parent.parent / "models" / "delta3p2us"
PARAMS_FILE = MODEL_DIR / "params.toml"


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


_SCHEMA: dict[str, dict[str, str]] = {
    "geometry": {"R": "pos", "r": "pos", "l": "pos", "beta_deg": "angle", "alpha_deg": "vec3", "w": "pos"},
    "mass": {"m_a": "pos", "m_II": "pos", "m_e": "pos"},
    "environment": {"g": "nonneg"},
    "home": {"p0": "vec3"},
    "slider": {"q_min": "num", "q_max": "num"},
    "realistic": {
        "slider_damping": "nonneg",
        "slider_frictionloss": "nonneg",
        "slider_armature": "nonneg",
        "hinge_damping": "nonneg",
        "payload": "nonneg",
    },
}
_EXPECT = {
    "pos": "a number > 0",
    "nonneg": "a number >= 0",
    "num": "a number",
    "angle": "an angle in degrees, 0 < beta < 90",
    "vec3": "a list of 3 numbers",
}


def _check_value(path: Path, key: str, kind: str, v: object) -> object:
    def bad() -> ConfigError:
        return ConfigError(f"{path}: key '{key}' must be {_EXPECT[kind]}, got {v!r}")

    if kind == "vec3":
        if not (isinstance(v, list) and len(v) == 3 and all(_is_num(x) for x in v)):
            raise bad()
        return np.array(v, dtype=float)
    if not _is_num(v):
        raise bad()
    x = float(v)  # type: ignore[arg-type]
    if not math.isfinite(x):
        raise bad()
    if kind == "pos" and x <= 0 or kind == "nonneg" and x < 0 or kind == "angle" and not 0 < x < 90:
        raise bad()
    return x


def _is_num(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def load_params(path: str | Path = PARAMS_FILE) -> RobotParams:
    """Read and validate a parameter file; errors name the file and key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: parameter file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None
    vals: dict[str, object] = {}
    for section, keys in _SCHEMA.items():
        sec = data.get(section)
        if sec is None:
            raise ConfigError(f"{path}: missing section [{section}]")
        if not isinstance(sec, dict):
            raise ConfigError(f"{path}: '{section}' must be a table")
        for k in sec:
            if k not in keys:
                raise ConfigError(f"{path}: unknown key '{section}.{k}' (expected one of {sorted(keys)})")
        for k, kind in keys.items():
            if k not in sec:
                raise ConfigError(f"{path}: missing key '{section}.{k}' ({_EXPECT[kind]})")
            vals[f"{section}.{k}"] = _check_value(path, f"{section}.{k}", kind, sec[k])
    for section in data:
        if section not in _SCHEMA:
            raise ConfigError(f"{path}: unknown section [{section}] (expected {sorted(_SCHEMA)})")
    if vals["slider.q_max"] <= vals["slider.q_min"]:  # type: ignore[operator]
        raise ConfigError(f"{path}: key 'slider.q_max' must be > slider.q_min")
    real = RealisticParams(**{k: vals[f"realistic.{k}"] for k in _SCHEMA["realistic"]})  # type: ignore[arg-type]
    return RobotParams(
        R=vals["geometry.R"],  # type: ignore[arg-type]
        r=vals["geometry.r"],  # type: ignore[arg-type]
        l=vals["geometry.l"],  # type: ignore[arg-type]
        beta=math.radians(vals["geometry.beta_deg"]),  # type: ignore[arg-type]
        alpha=np.radians(vals["geometry.alpha_deg"]),  # type: ignore[arg-type]
        w=vals["geometry.w"],  # type: ignore[arg-type]
        m_a=vals["mass.m_a"],  # type: ignore[arg-type]
        m_II=vals["mass.m_II"],  # type: ignore[arg-type]
        m_e=vals["mass.m_e"],  # type: ignore[arg-type]
        g=vals["environment.g"],  # type: ignore[arg-type]
        p0=vals["home.p0"],  # type: ignore[arg-type]
        q_min=vals["slider.q_min"],  # type: ignore[arg-type]
        q_max=vals["slider.q_max"],  # type: ignore[arg-type]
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
        """The robot of the shipped parameter file (`models/delta3p2us/params.toml`)."""
        return cls.from_file(PARAMS_FILE)

    @classmethod
    def from_file(cls, path: str | Path) -> DeltaRobot:
        return cls(load_params(path), source=Path(path))

    def with_params(self, **changes: object) -> DeltaRobot:
        return DeltaRobot(replace(self.params, **changes), source=self.source)  # type: ignore[arg-type]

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
        """Everything that depends on q only (FK, J, M, M^-1, G), plus a cheap C(qd)."""
        q = np.asarray(q, float)
        p = self.forward_kinematics(q)
        S, dq = self.jacobian_parts(q, p)
        Sinv = np.linalg.inv(S)
        J = -Sinv * dq  # -S^-1 diag(dq)
        P = self.params
        M = P.m_q * np.eye(3) + P.m_p * J.T @ J
        G = -P.m_q * P.g * math.sin(P.beta) * np.ones(3) + P.m_p * P.g * J[2, :]
        return ModelTerms(q, p, J, Sinv, M, np.linalg.inv(M), G, self.n, P.m_p)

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


@dataclass
class ModelTerms:
    """Model quantities at one slider position q (see DeltaRobot.model_terms)."""

    q: np.ndarray
    p: np.ndarray
    J: np.ndarray
    Sinv: np.ndarray
    M: np.ndarray
    Minv: np.ndarray
    G: np.ndarray
    n: np.ndarray
    m_p: float

    def jdot(self, qd: np.ndarray) -> np.ndarray:
        """Jdot at (q, qd) (eq 16): -S^-1 (Sdot J + Ddot)."""
        pd = self.J @ qd
        sd = pd + qd[:, None] * self.n
        Dd = np.einsum("ij,ij->i", sd, self.n)
        return -self.Sinv @ (sd @ self.J + np.diag(Dd))

    def C(self, qd: np.ndarray) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, qd) = m_p J^T Jdot (eq 27)."""
        return self.m_p * self.J.T @ self.jdot(qd)


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in np.asarray(v, float).ravel()) + ")"
