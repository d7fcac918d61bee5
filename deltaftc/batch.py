"""Batch mode: many fault episodes stepped together, the analytical side vectorised over a batch axis.

    run_batch(scenario, spec, seeds)  ->  [EpisodeResult, ...]     (one per seed, same order)

Each episode keeps its own MuJoCo plant (a loop over the B `MjData`: the physics is what it
is), while everything the controller side computes per control period -- encoder noise,
diagnosis, the model terms (FK, S^-1, J, M, M^-1, G, the Coriolis factors), the STW-TOSM
observer, the detector, the controller, saturation, the actuator faults and the disturbance
-- runs as numpy operations on arrays of shape (B, 3) and (B, 3, 3).

The results are *bit-identical* to `deltaftc.episode.run_episode` with the same arguments:
every vectorised expression below performs the same IEEE operations, in the same order, as
the scalar code it mirrors (`robot._terms_flat`, `ModelTerms.xmat/xw`, `STWTOSM.update`,
the controllers, `Detector`, `Diagnoser`, `FaultSet`); where numpy's own kernels would round
differently from the C library (pow, exp, sin and the like use SIMD approximations), the
values are computed per element with the same Python/libm calls.  tests/test_batch.py holds
the two modes to equality; a change to one of the mirrored functions needs the same change here.

Supported subset (anything else raises `BatchUnsupportedError` naming the reason): no camera
(``[sensors.camera]`` disabled), no sensor faults, the ``stw_tosm`` observer and the
controllers ``hinf``, ``ftc_hinf``, ``smc``, ``fl``.  Episodes may differ in their noise seed
and, through ``scenarios=``, in everything that keeps the structure: faults (type, channel,
onset, growth rate, magnitude, expression constants), disturbance, encoder noise, saturation
and the plant (``plants=``, e.g. perturbed MuJoCo models); they share the controller, the
duration and control period, the trajectory, the observer, detection and diagnosis settings.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from itertools import repeat
from typing import Any

import numpy as np

from .episode import (
    MAX_CONSTRAINT_VIOLATION,
    MAX_TILT,
    SERIES,
    EpisodeResult,
    _params_dict,
    _warning_text,
    declared_faults,
    make_controller,
)
from .errors import DeltaFTCError
from .expr import CONSTANTS
from .faults import FaultSet
from .plant import Plant, load_model
from .robot import DeltaRobot, _model_constants
from .scenario import ControllerSpec, Scenario
from .trajectory import Reference, Trajectory

SUPPORTED_CONTROLLERS = ("hinf", "ftc_hinf", "smc", "fl")
_C23 = 2.0 / 3.0


class BatchUnsupportedError(DeltaFTCError, ValueError):
    """The scenario (or the mix of scenarios) is outside what batch mode supports."""


# =============================================================================================
# element-wise libm calls (numpy's SIMD pow/exp/sin round differently from the C library)
# =============================================================================================
def _pow_elem(a: np.ndarray, c: float) -> np.ndarray:
    """a ** c per element, as Python floats (libm pow), for a >= 0 or NaN."""
    return np.array(list(map(pow, a.ravel().tolist(), repeat(c))), dtype=float).reshape(a.shape)


# =============================================================================================
# model terms over a batch axis (mirror of robot._terms_flat and ModelTerms)
# =============================================================================================
# S^-1 by cofactors as robot._terms_flat writes them (a01 = s02 s21 - s01 s22, ...): for each flat
# entry 3 r + c the operands (x, y, u, v) of adj = x y - u v, as flat indices of S
_ADJ_WRITTEN = (
    ((1, 1), (2, 2), (1, 2), (2, 1)),
    ((0, 2), (2, 1), (0, 1), (2, 2)),
    ((0, 1), (1, 2), (0, 2), (1, 1)),
    ((1, 2), (2, 0), (1, 0), (2, 2)),
    ((0, 0), (2, 2), (0, 2), (2, 0)),
    ((0, 2), (1, 0), (0, 0), (1, 2)),
    ((1, 0), (2, 1), (1, 1), (2, 0)),
    ((0, 1), (2, 0), (0, 0), (2, 1)),
    ((0, 0), (1, 1), (0, 1), (1, 0)),
)
_ADJ = np.array([[3 * r + c for r, c in ops] for ops in _ADJ_WRITTEN]).T  # (4, 9)
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # M entries computed (m00 m11 m22 m01 m02 m12)
_PA = np.array([a for a, _ in _PAIRS])
_PB = np.array([b for _, b in _PAIRS])
_SYM = np.array([0, 3, 4, 3, 1, 5, 4, 5, 2])  # full 3x3 (row-major) from the 6 unique entries
_D = np.arange(3)


@dataclasses.dataclass
class _Terms:
    """ModelTerms for a batch: arrays (B, 3) and (B, 3, 3); `bad` flags episodes whose scalar
    evaluation raises (degenerate FK, no FK solution, singular S or M)."""

    p: np.ndarray
    Sinv: np.ndarray
    J: np.ndarray
    M: np.ndarray
    Minv: np.ndarray
    G: np.ndarray
    L: np.ndarray
    K: np.ndarray
    bad: np.ndarray


class _Model:
    """The robot's constants laid out for `_terms`."""

    def __init__(self, robot: DeltaRobot):
        K = _model_constants(robot)
        limb = np.array(K[:27]).reshape(3, 3, 3)  # [i] = (A_i, rail_i, r u_i)
        self.A, self.rail, self.ru = limb[:, 0], limb[:, 1], limb[:, 2]
        nd = np.array(K[27:45]).reshape(3, 2, 3)
        self.n, self.d0 = nd[:, 0], nd[:, 1]
        self.l2, self.mq, self.mp, self.g0, self.mpg = K[45:]

    def terms(self, Y: np.ndarray) -> _Terms:
        """Mirror of robot._terms_flat for readings Y (B, 3)."""
        B = Y.shape[0]
        # sphere centres (B, limb, xyz)
        C = self.A + Y[:, :, None] * self.rail - self.ru
        E = C[:, 1] - C[:, 0]
        E2 = E * E
        d = np.sqrt(E2[:, 0] + E2[:, 1] + E2[:, 2])
        bad = d < 1e-12
        E = E / d[:, None]
        W = C[:, 2] - C[:, 0]
        EW = E * W
        i = EW[:, 0] + EW[:, 1] + EW[:, 2]
        F = W - i[:, None] * E
        F2 = F * F
        ny = np.sqrt(F2[:, 0] + F2[:, 1] + F2[:, 2])
        bad |= ny < 1e-12
        F = F / ny[:, None]
        ex, ey, ez = E[:, 0], E[:, 1], E[:, 2]
        fx, fy, fz = F[:, 0], F[:, 1], F[:, 2]
        Gv = np.stack([ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx], axis=1)
        FW = F * W
        j = FW[:, 0] + FW[:, 1] + FW[:, 2]
        x = d * 0.5
        y = (i * i + j * j - 2.0 * i * x) / (2.0 * j)
        z2 = np.where(j != 0.0, self.l2 - x * x - y * y, np.nan)
        bad |= ~((z2 >= 0.0) & (z2 < math.inf))
        z = np.sqrt(z2)
        Bv = C[:, 0] + x[:, None] * E + y[:, None] * F
        bz, gz = Bv[:, 2], Gv[:, 2]
        z = np.where(bz + z * gz < bz - z * gz, z, -z)
        P = Bv + z[:, None] * Gv
        # rod vectors (rows of S) and s_i . n_i
        S = (P[:, None, :] + self.d0) + Y[:, :, None] * self.n
        SN = S * self.n
        e = SN[:, :, 0] + SN[:, :, 1] + SN[:, :, 2]
        S9 = S.reshape(B, 9)
        adj = S9[:, _ADJ[0]] * S9[:, _ADJ[1]] - S9[:, _ADJ[2]] * S9[:, _ADJ[3]]
        det = S9[:, 0] * adj[:, 0] + S9[:, 1] * adj[:, 3] + S9[:, 2] * adj[:, 6]
        bad |= det == 0.0
        Sinv = (adj / det[:, None]).reshape(B, 3, 3)
        J = -(Sinv * e[:, None, :])
        mp, mq = self.mp, self.mq
        T = J[:, :, _PA] * J[:, :, _PB]  # (B, k, pair)
        m = mp * (T[:, 0] + T[:, 1] + T[:, 2])
        m[:, :3] = mq + m[:, :3]
        m00, m11, m22, m01, m02, m12 = m.T
        b00, b01, b02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
        b11, b12, b22 = m00 * m22 - m02 * m02, m02 * m01 - m00 * m12, m00 * m11 - m01 * m01
        detm = m00 * b00 + m01 * b01 + m02 * b02
        bad |= detm == 0.0
        binv = np.stack([b00, b11, b22, b01, b02, b12], axis=1) / detm[:, None]
        M = m[:, _SYM].reshape(B, 3, 3)
        Minv = binv[:, _SYM].reshape(B, 3, 3)
        T = J[:, :, :, None] * Sinv[:, :, None, :]  # (B, k, a, b): J_ka Sinv_kb
        L = -(mp * (T[:, 0] + T[:, 1] + T[:, 2]))
        T = Minv[:, :, :, None] * L[:, None, :, :]  # (B, r, k, c): Minv_rk L_kc
        Km = T[:, :, 0] + T[:, :, 1] + T[:, :, 2]
        G = self.g0 + self.mpg * J[:, 2, :]
        return _Terms(P, Sinv, J, M, Minv, G, L, Km, bad)

    def _sdot(self, J: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(Sdot rows s_i = J qd + qd_i n_i (B, 3, 3), Ddot_i = s_i . n_i (B, 3))."""
        pd = _mv(J, qd)
        Sd = pd[:, None, :] + qd[:, :, None] * self.n
        SN = Sd * self.n
        return Sd, SN[:, :, 0] + SN[:, :, 1] + SN[:, :, 2]

    def xmat(self, J: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Mirror of ModelTerms.xmat: X = Sdot J + diag(Ddot), (B, 3, 3)."""
        Sd, Dd = self._sdot(J, qd)
        T = Sd[:, :, :, None] * J[:, None, :, :]  # (B, i, k, c): sd_ik J_kc
        X = T[:, :, 0] + T[:, :, 1] + T[:, :, 2]
        X[:, _D, _D] = X[:, _D, _D] + Dd
        return X

    def xw(self, J: np.ndarray, qd: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Mirror of ModelTerms.xw: X(qd) w = Sdot (J w) + Ddot * w, (B, 3)."""
        Sd, Dd = self._sdot(J, qd)
        U = _mv(J, w)
        T = Sd * U[:, None, :]
        return T[:, :, 0] + T[:, :, 1] + T[:, :, 2] + Dd * w


def _mv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Mirror of robot._mv: rows (A_r0 v0 + A_r1 v1) + A_r2 v2, for A (B, 3, 3), v (B, 3)."""
    T = A * v[:, None, :]
    return T[:, :, 0] + T[:, :, 1] + T[:, :, 2]


def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Mirror of stw_tosm._mm: (A_r0 B_0c + A_r1 B_1c) + A_r2 B_2c."""
    T = A[:, :, :, None] * B[:, None, :, :]
    return T[:, :, 0] + T[:, :, 1] + T[:, :, 2]


# =============================================================================================
# fault and disturbance expressions over a batch axis (mirror of deltaftc.expr closures)
# =============================================================================================
class _VExpr:
    """One expression structure evaluated for a group of episodes whose texts differ only in
    their numeric constants.  The scalar episode evaluates the closures of deltaftc.expr with
    numpy float64 variables; every node here reproduces that node's arithmetic per element."""

    def __init__(self, trees: list[ast.AST]):
        consts = [_constants(t) for t in trees]
        self.consts = [c[0] if len(set(map(repr, c))) == 1 else np.array(c, float) for c in zip(*consts, strict=True)]
        self._ci = 0
        self.fn = self._build(trees[0])

    def _build(self, node: ast.AST) -> tuple[Callable[[dict[str, Any]], Any], bool]:
        """(f(env), is_np64): is_np64 tells whether the scalar closure's value is a numpy float64
        (it involves a variable outside any function call) or a Python float."""
        if isinstance(node, ast.Constant):
            v = self.consts[self._ci]
            self._ci += 1
            return (lambda env: v), False
        if isinstance(node, ast.Name):
            name = node.id
            if name in CONSTANTS:
                c = CONSTANTS[name]
                return (lambda env: c), False
            return (lambda env: env[name]), True
        if isinstance(node, ast.BinOp):
            (fa, na), (fb, nb) = self._build(node.left), self._build(node.right)
            np64 = na or nb
            if isinstance(node.op, ast.Pow):
                return (lambda env: _vpow(fa(env), fb(env), np64)), np64
            op = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.true_divide}[type(node.op)]
            if not np64:  # Python floats in the scalar closure (constants, function results)
                return (lambda env: _vbinop(fa(env), fb(env), op, type(node.op))), False
            return (lambda env: op(fa(env), fb(env))), True
        if isinstance(node, ast.UnaryOp):
            fa, na = self._build(node.operand)
            if isinstance(node.op, ast.USub):
                return (lambda env: -fa(env)), na
            return fa, na
        if isinstance(node, ast.Call):
            fname = node.func.id  # type: ignore[attr-defined]
            args = [self._build(a) for a in node.args]
            fns = [f for f, _ in args]
            if fname == "abs" and len(fns) == 1:
                f0 = fns[0]
                return (lambda env: _to_float(np.abs(f0(env)))), False
            if fname == "step" and len(fns) == 1:
                f0 = fns[0]
                return (lambda env: _step(f0(env))), False
            if fname in ("min", "max") and len(fns) >= 2:
                pick = np.less if fname == "min" else np.greater
                return (lambda env: _fold(pick, [f(env) for f in fns])), False
            from .expr import FUNCTIONS

            fm = FUNCTIONS[fname]
            if len(fns) == 1:
                f0, n0 = args[0]
                return (lambda env: _vcall1(fm, f0(env), n0)), False
            return (lambda env: _vcalln(fm, [f(env) for f in fns], [n for _, n in args])), False
        raise BatchUnsupportedError(f"expression node {type(node).__name__} is not supported in batch mode")

    def __call__(self, env: dict[str, Any], n: int) -> np.ndarray:
        v = self.fn[0](env)
        return np.broadcast_to(np.asarray(v, float), (n,))


def _constants(tree: ast.AST) -> list[float]:
    out: list[float] = []

    def walk(node: ast.AST) -> None:  # same traversal order as _VExpr._build
        if isinstance(node, ast.Constant):
            out.append(float(node.value))
        elif isinstance(node, ast.BinOp):
            walk(node.left)
            walk(node.right)
        elif isinstance(node, ast.UnaryOp):
            walk(node.operand)
        elif isinstance(node, ast.Call):
            for a in node.args:
                walk(a)

    walk(tree)
    return out


def _structure(text: str) -> tuple[str, ast.AST]:
    """(structure key, tree) of an expression: the tree with every numeric constant blanked."""
    tree = ast.parse(text.strip() or "0", mode="eval").body

    class Blank(ast.NodeTransformer):
        def visit_Constant(self, node: ast.Constant) -> ast.AST:  # noqa: N802
            return ast.Constant(value=0.0)

    return ast.dump(Blank().visit(ast.parse(text.strip() or "0", mode="eval").body)), tree


def _to_float(x: Any) -> Any:
    return float(x) if np.ndim(x) == 0 else x


def _step(x: Any) -> Any:
    if np.ndim(x) == 0:
        return 1.0 if x >= 0 else 0.0
    return np.where(x >= 0, 1.0, 0.0)


def _fold(pick: Any, vals: list[Any]) -> Any:
    """Python's min/max over the arguments (keep the first unless a later one is strictly
    smaller/larger), per element."""
    cur = vals[0]
    for v in vals[1:]:
        cur = np.where(pick(v, cur), v, cur)
    return _to_float(cur) if all(np.ndim(v) == 0 for v in vals) else cur


def _elems(x: Any, np64: bool) -> list[Any]:
    """The elements as the scalar closure sees them: numpy float64 or Python float."""
    return list(x) if np64 else x.tolist()


def _vcall1(f: Callable[..., Any], x: Any, np64: bool) -> Any:
    if np.ndim(x) == 0:
        return float(f(x))
    return np.array([float(f(v)) for v in _elems(x, np64)])


def _vcalln(f: Callable[..., Any], xs: list[Any], np64: list[bool]) -> Any:
    if all(np.ndim(x) == 0 for x in xs):
        return float(f(*xs))
    n = max(np.size(x) for x in xs)
    cols = [_elems(np.broadcast_to(x, (n,)), nb) if np.ndim(x) else [x] * n for x, nb in zip(xs, np64, strict=True)]
    return np.array([float(f(*row)) for row in zip(*cols, strict=True)])


def _vbinop(a: Any, b: Any, op: Any, kind: type) -> Any:
    """+ - * / on values that are Python floats in the scalar closure (per episode constants
    arrive as arrays: the same IEEE operation; a Python ZeroDivisionError is reproduced)."""
    if kind is ast.Div and np.any(np.asarray(b) == 0.0):
        raise ZeroDivisionError("float division by zero")
    if np.ndim(a) == 0 and np.ndim(b) == 0:
        return float(op(a, b))
    return op(a, b)


def _vpow(a: Any, b: Any, np64: bool) -> Any:
    """a ** b as the scalar closure computes it: libm pow per element (numpy float64 semantics
    -- inf on overflow, NaN for a negative base -- where a variable is involved)."""
    if np.ndim(a) == 0 and np.ndim(b) == 0:
        return a**b
    n = max(np.size(a), np.size(b))
    A = np.broadcast_to(np.asarray(a, float), (n,))
    Bx = np.broadcast_to(np.asarray(b, float), (n,))
    out = []
    for x, y in zip(A.tolist(), Bx.tolist(), strict=True):
        try:
            r = x**y
        except (OverflowError, ZeroDivisionError):
            if not np64:
                raise
            r = complex(0)  # recompute below with numpy float64
        if type(r) is complex:
            r = float(np.float64(x) ** np.float64(y)) if np64 else r
        out.append(r)
    return np.array(out, dtype=float)


class _Faults:
    """FaultSet.evaluate for a batch of episodes (per-episode faults of any mix of types)."""

    def __init__(self, fsets: list[FaultSet]):
        self.B = len(fsets)
        for fs in fsets:
            exprs = [f.texts for f in fs.actuator if f.type == "expression"]
            if fs.disturbance.exprs is not None:
                exprs.append(fs.disturbance.texts)
            if any(len(tx) != 3 for tx in exprs):
                raise BatchUnsupportedError("batch mode needs the expression texts of every fault and disturbance")
        self.slots: list[list[dict[str, Any]]] = []
        for j in range(max((len(f.actuator) for f in fsets), default=0)):
            groups: dict[Any, list[int]] = {}
            for b, fs in enumerate(fsets):
                if len(fs.actuator) > j:
                    f = fs.actuator[j]
                    key = (f.type, f.channel) if f.type != "expression" else ("expression", _keys(f.texts))
                    groups.setdefault(key, []).append(b)
            slot = []
            for key, idx in groups.items():
                fl = [fsets[b].actuator[j] for b in idx]
                g: dict[str, Any] = {
                    "type": key[0],
                    "idx": np.array(idx),
                    "onset": np.array([f.onset for f in fl], float),
                    "nu": np.array([f.nu for f in fl], float),
                    "value": np.array([f.value for f in fl], float),
                    "c": fl[0].channel - 1,
                }
                if key[0] == "expression":
                    g["exprs"] = [_VExpr([_structure(f.texts[i])[1] for f in fl]) for i in range(3)]
                slot.append(g)
            self.slots.append(slot)
        self.dist: list[dict[str, Any]] = []
        dgroups: dict[Any, list[int]] = {}
        for b, fs in enumerate(fsets):
            if fs.disturbance.exprs is not None:
                dgroups.setdefault(_keys(fs.disturbance.texts), []).append(b)
        for idx in dgroups.values():
            texts = [fsets[b].disturbance.texts for b in idx]
            self.dist.append(
                {"idx": np.array(idx), "exprs": [_VExpr([_structure(t[i])[1] for t in texts]) for i in range(3)]}
            )

    def evaluate(
        self, t: np.float64, Q: np.ndarray, QD: np.ndarray, TAU: np.ndarray, active: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        delta = np.zeros((self.B, 3))
        for slot in self.slots:
            for g in slot:
                sel = active[g["idx"]]
                if not sel.any():
                    continue
                idx, onset, nu = g["idx"][sel], g["onset"][sel], g["nu"][sel]
                # profile (eq 29): 0 before onset, 1 for nu = inf, else 1 - exp(-nu (t - onset))
                on = t >= onset
                if not on.any():
                    d = np.zeros((len(idx), 3))
                    delta[idx] = delta[idx] + d
                    continue
                b = np.zeros(len(idx))
                inf = np.isinf(nu)
                b[on & inf] = 1.0
                k = np.nonzero(on & ~inf)[0]
                if len(k):
                    b[k] = [
                        1.0 - math.exp(-n * (t - o)) for n, o in zip(nu[k].tolist(), onset[k].tolist(), strict=True)
                    ]
                out = np.zeros((len(idx), 3))
                live = b != 0.0
                if live.any():
                    li = idx[live]
                    if g["type"] == "expression":
                        env = _env(t, Q[li], QD[li], TAU[li])
                        for i in range(3):
                            out[live, i] = g["exprs"][i](env, len(li))
                    else:
                        c, val = g["c"], g["value"][sel][live]
                        if g["type"] == "bias":
                            out[live, c] = val
                        elif g["type"] == "loss_of_effectiveness":
                            out[live, c] = -val * TAU[li, c]
                        elif g["type"] == "stuck":
                            out[live, c] = val - TAU[li, c]
                    out[live] = b[live, None] * out[live]
                delta[idx] = delta[idx] + out
        dist = np.zeros((self.B, 3))
        for g in self.dist:
            sel = active[g["idx"]]
            if not sel.any():
                continue
            idx = g["idx"][sel]
            env = _env(t, Q[idx], QD[idx], TAU[idx])
            dist[idx] = np.stack([g["exprs"][i](env, len(idx)) for i in range(3)], axis=1)
        return delta, dist


def _keys(texts: Sequence[str]) -> tuple[str, ...]:
    return tuple(_structure(s)[0] for s in texts)


def _env(t: np.float64, Q: np.ndarray, QD: np.ndarray, TAU: np.ndarray) -> dict[str, Any]:
    return {
        "t": t,
        "q1": Q[:, 0],
        "q2": Q[:, 1],
        "q3": Q[:, 2],
        "qd1": QD[:, 0],
        "qd2": QD[:, 1],
        "qd3": QD[:, 2],
        "tau1": TAU[:, 0],
        "tau2": TAU[:, 1],
        "tau3": TAU[:, 2],
    }


# =============================================================================================
# the batch episode
# =============================================================================================
def check_supported(sc: Scenario, spec: ControllerSpec) -> None:
    """Raise BatchUnsupportedError when batch mode cannot run this scenario/controller."""
    where = f"scenario {sc.name!r} ({sc.source})"
    if sc.camera.enabled:
        raise BatchUnsupportedError(f"{where}: batch mode does not support the camera ([sensors.camera] enabled)")
    if sc.sensor_faults:
        raise BatchUnsupportedError(f"{where}: batch mode does not support sensor faults ([[faults.sensor]])")
    if sc.observer_type != "stw_tosm":
        raise BatchUnsupportedError(
            f"{where}: batch mode supports the stw_tosm observer only, not {sc.observer_type!r}"
        )
    if spec.type not in SUPPORTED_CONTROLLERS:
        raise BatchUnsupportedError(
            f"controller {spec.name!r} of type {spec.type!r}: batch mode supports {', '.join(SUPPORTED_CONTROLLERS)}"
        )
    for f in sc.faults.actuator:
        if f.type not in ("expression", "bias", "loss_of_effectiveness", "stuck"):
            raise BatchUnsupportedError(f"{where}: actuator fault type {f.type!r} is not supported in batch mode")


_SHARED = ("duration", "dt_control", "observer_type", "observer_params", "detection", "diagnosis")


def run_batch(
    scenario: Scenario,
    spec: ControllerSpec,
    seeds: Sequence[int | None],
    *,
    scenarios: Sequence[Scenario] | None = None,
    plants: Sequence[Plant] | None = None,
    robot: DeltaRobot | None = None,
    reference: Reference | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[EpisodeResult]:
    """Run `spec` through B = len(seeds) episodes at once; returns what `run_episode(scenarios[b],
    spec, seeds[b], robot, reference, plant=plants[b])` returns for each b, bit for bit (but
    `wall_time`, which is the batch's wall time divided by B).

    scenarios: per-episode scenarios (default: `scenario` for all); they may differ in faults,
    disturbance, noise, saturation and plant variant, not in what `_SHARED` lists or the trajectory.
    plants: per-episode plants (default: a fresh `Plant(sc.plant)` each; pass perturbed models here).
    progress: called with the number of episode-steps done since the previous call.
    """
    wall0 = time.perf_counter()
    B = len(seeds)
    if B == 0:
        return []
    scs = list(scenarios) if scenarios is not None else [scenario] * B
    if len(scs) != B:
        raise ValueError(f"scenarios has {len(scs)} entries for {B} seeds")
    if plants is not None and len(plants) != B:
        raise ValueError(f"plants has {len(plants)} entries for {B} seeds")
    for s in scs:
        check_supported(s, spec)
        for k in _SHARED:
            if getattr(s, k) != getattr(scs[0], k):
                raise BatchUnsupportedError(
                    f"scenario {s.name!r}: '{k}' differs across the batch ({getattr(s, k)!r} vs {getattr(scs[0], k)!r}); "
                    "batch episodes must share it"
                )
        if reference is None and not (
            np.array_equal(s.traj_times, scs[0].traj_times) and np.array_equal(s.traj_points, scs[0].traj_points)
        ):
            raise BatchUnsupportedError(f"scenario {s.name!r}: the trajectory differs across the batch")
    sc0 = scs[0]
    robot = robot or DeltaRobot.default()
    seeds_i = [s.seed if sd is None else int(sd) for s, sd in zip(scs, seeds, strict=True)]
    dt = sc0.dt_control
    n = int(round(sc0.duration / dt))
    t = np.arange(n) * dt
    if reference is None:
        reference = Trajectory(sc0.traj_times, sc0.traj_points).reference(robot, t)

    # -- per-episode set-up (as run_episode) ----------------------------------------------------
    pl: list[Plant] = []
    models: dict[str, Any] = {}  # one MjModel per variant, shared by the episodes' MjData (read-only)
    for b, s in enumerate(scs):
        if plants is not None:
            p = plants[b]
        else:
            if s.plant not in models:
                models[s.plant] = load_model(s.plant)
            p = Plant(s.plant, substeps=1, model=models[s.plant])
        ts = float(p.model.opt.timestep)
        p.substeps = max(1, int(round(dt / ts)))
        if abs(p.substeps * ts - dt) > 1e-12:
            raise ValueError(f"dt_control={dt} is not a multiple of the MuJoCo timestep {ts}")
        p.set_state(reference.q[0], np.zeros(3), robot)
        pl.append(p)
    std = np.array([s.encoder_noise_std for s in scs], float)
    noisy = std > 0
    noise = np.zeros((B, n, 3))
    for b in np.nonzero(noisy)[0]:
        noise[b] = np.random.default_rng(seeds_i[b]).normal(0.0, std[b], (n, 3))
    sat = np.array([s.saturation for s in scs], float)[:, None]
    controller = make_controller(spec, robot, dt)  # resolves the protocol-tuned gains
    cparams = controller.params
    faults = _Faults([s.faults for s in scs])
    model = _Model(robot)
    op = sc0.observer_params
    g2, g1, g0 = op.gains
    nsub = int(op.substeps)
    h = dt / nsub
    hg0 = h * g0
    det_p, diag_p = sc0.detection, sc0.diagnosis
    a_det = dt / (det_p.filter_time + dt) if det_p.filter_time > 0 else 1.0
    thr = np.asarray(det_p.threshold)
    thr_release = det_p.release_ratio * thr
    confirm = diag_p.confirm_time if diag_p.confirm_time >= 0 else 0.0  # no camera
    noisy_col = noisy[:, None]

    # -- state -------------------------------------------------------------------------------------
    m0 = pl[0]
    sq, sdof, enc = m0.slider_qpos, m0.slider_dof, m0.encoder_adr
    pdof, pbody = m0.platform_dof, m0.platform_body
    nq = m0.model.nq
    S = {k: np.full((B, n, c), np.nan) for k, (c, _, _) in SERIES.items()}
    QPOS = np.full((B, n, nq), np.nan)
    active = np.ones(B, bool)
    last = np.full(B, n)
    status = ["ok"] * B
    reason: list[str | None] = [None] * B
    max_viol = np.zeros(B)
    max_tilt = np.zeros(B)
    events: list[list[dict[str, Any]]] = [[] for _ in range(B)]
    alarms: list[list[tuple[Any, int]]] = [[] for _ in range(B)]
    isolated: list[set[int]] = [set() for _ in range(B)]
    t_detect: list[Any] = [None] * B
    # observer
    x1 = np.zeros((B, 3))
    x2 = np.zeros((B, 3))
    zh = np.zeros((B, 3))
    tau_prev = np.zeros((B, 3))
    e_int = np.zeros((B, 3))
    # detector
    residual = np.zeros((B, 3))
    above = np.full((B, 3), np.nan)
    alarm_on = np.zeros((B, 3), bool)
    # diagnoser (no camera)
    enc_faulty = np.zeros((B, 3), bool)
    reconstructed = np.zeros((B, 3), bool)
    prev_raw = np.full((B, 3), np.nan)
    frozen_count = np.zeros((B, 3), int)
    last_valid = np.zeros((B, 3))
    y_used = np.zeros((B, 3))
    last_sensor_event = np.full(B, -math.inf)
    detected = np.zeros(B, bool)
    t_det = np.full(B, np.nan)
    cand = np.full(B, np.nan)
    # per-episode views of MjData (stable numpy views onto the MuJoCo buffers)
    v_qpos = [p.data.qpos for p in pl]
    v_qvel = [p.data.qvel for p in pl]
    v_sens = [p.data.sensordata for p in pl]
    v_xpos = [p.data.xpos for p in pl]
    QP = np.empty((B, nq))
    QV = np.empty((B, pl[0].model.nv))
    SD = np.empty((B, pl[0].model.nsensordata))
    XP = np.empty((B, 3))
    ctype = spec.type
    hinf_like = ctype in ("hinf", "ftc_hinf")
    if hinf_like:
        a_h = cparams.omega3 / cparams.omega1
        b_h = math.sqrt(cparams.omega2**2 + 2 * cparams.omega1 * cparams.omega3) / cparams.omega1
        wu2 = cparams.omega_u**2
    ramp_one = 0.5 * (1.0 - math.cos(math.pi * 1.0))
    ref_q, ref_qd, ref_qdd, ref_p = reference.q, reference.qd, reference.qdd, reference.p
    done_steps = 0

    def stop(b: int, why: str, at: int) -> None:
        active[b] = False
        status[b], reason[b], last[b] = "diverged", why, at

    with np.errstate(all="ignore"):  # the scalar code's inf/NaN arithmetic, without warnings
        for k in range(n):
            tk = t[k]
            act = np.nonzero(active)[0]
            if len(act) == 0:
                break
            for b in act:
                QP[b] = v_qpos[b]
                QV[b] = v_qvel[b]
                SD[b] = v_sens[b]
                XP[b] = v_xpos[b][pbody]
            q_true = QP[:, sq]
            qd_true = QV[:, sdof]
            y_raw = SD[:, enc]
            y_raw = np.where(noisy_col, y_raw + noise[:, k], y_raw)
            # -- Diagnoser.reading (no camera) ----------------------------------------------------
            if k == 0:
                last_valid = np.where(np.isnan(y_raw), 0.0, y_raw)
            missing = np.isnan(y_raw)
            frozen = (y_raw == prev_raw) & ~missing
            prev_raw = y_raw
            frozen_count = np.where(frozen, frozen_count + 1, 0)
            stuck = (frozen_count >= diag_p.freeze_samples) & noisy_col
            new_stuck = stuck & ~enc_faulty & active[:, None]
            if new_stuck.any():
                for b, i in zip(*np.nonzero(new_stuck), strict=True):
                    enc_faulty[b, i] = True
                    _sensor_event(events[b], tk, int(i) + 1, "frozen reading")
                    last_sensor_event[b] = tk
            new_missing = missing & ~enc_faulty & active[:, None]
            if new_missing.any():
                for b, i in zip(*np.nonzero(new_missing), strict=True):
                    enc_faulty[b, i] = True
                    _sensor_event(events[b], tk, int(i) + 1, "missing samples")
                    last_sensor_event[b] = tk
            y = np.where(missing, last_valid, y_raw)
            last_valid = y
            use_rec = enc_faulty & (diag_p.accommodate_sensors | missing)
            if use_rec.any():
                prev = y_used if k > 0 else y
                y = np.where(use_rec, prev + x2 * dt, y)  # dead reckoning (no camera left)
            y_used = y
            # -- model terms ----------------------------------------------------------------------------
            T = model.terms(y)
            if (T.bad & active).any():
                for b in np.nonzero(T.bad & active)[0]:
                    try:
                        robot.model_terms(y[b])
                        msg = None
                    except Exception as exc:  # noqa: BLE001 - the scalar loop's verdict
                        msg = f"t={tk:.3f} s: model evaluation failed: {exc}"
                    if msg is not None:  # pragma: no cover - the mirror disagrees with the scalar code
                        raise RuntimeError(
                            f"batch model terms flagged episode {b} at t={tk} but the scalar code does not"
                        )
                    stop(int(b), msg, k)
                if not active.any():
                    break
            # -- observer ---------------------------------------------------------------------------------
            if k == 0:
                x1, x2, zh = y.copy(), np.zeros((B, 3)), np.zeros((B, 3))
            else:
                newly = enc_faulty & ~reconstructed
                if newly.any():
                    x1 = np.where(newly, y, x1)
                    x2 = np.where(newly, 0.0, x2)
                a = _mv(T.Minv, tau_prev - T.G)
                Bm = _mm(T.K, model.xmat(T.J, x2))
                for _ in range(nsub):
                    bx = _mv(Bm, x2)
                    e = y - x1
                    pos, neg = e > 0.0, e < 0.0
                    pe = _pow_elem(np.abs(e), _C23)
                    v = np.where(pos, g2 * pe, np.where(neg, -g2 * pe, 0.0))
                    sv = np.where(pos, 1.0, np.where(neg, -1.0, 0.0))
                    x1 = x1 + h * (x2 + v)
                    x2 = x2 + h * (a - bx + g1 * sv * np.sqrt(np.abs(v)) + zh)
                    zh = zh + hg0 * sv
            reconstructed = enc_faulty.copy()
            fault_est = _mv(T.M, zh)
            # -- Detector.update ---------------------------------------------------------------------------
            residual = residual + a_det * (fault_est - residual)
            over = np.abs(residual) > thr
            above = np.where(over & np.isnan(above), tk, above)
            rise = over & ~alarm_on & (tk - above >= det_p.hold_time - 1e-12)
            # hysteresis: an alarm clears only below release_ratio x threshold
            alarm_on = (alarm_on | rise) & ~(~over & (np.abs(residual) < thr_release))
            above = np.where(over, above, np.nan)
            if (rise & active[:, None]).any():
                for b, i in zip(*np.nonzero(rise & active[:, None]), strict=True):
                    alarms[b].append((tk, int(i) + 1))
            # -- Diagnoser.actuator ---------------------------------------------------------------------------
            over_now = np.abs(residual) > thr
            win = detected & active & (tk - t_det <= det_p.isolation_window)
            if (win[:, None] & over_now).any():
                for b in np.nonzero(win & over_now.any(axis=1))[0]:
                    isolated[b] |= {int(i) + 1 for i in np.nonzero(over_now[b])[0]}
            und = ~detected & active
            anyal = alarm_on.any(axis=1)
            cand = np.where(und & ~anyal, np.nan, cand)
            cand = np.where(und & anyal & np.isnan(cand), tk, cand)
            ready = und & anyal & ~(tk - cand < confirm - 1e-12)
            echo = ready & (last_sensor_event >= cand - confirm - diag_p.settle_time)
            cand = np.where(echo, tk, cand)
            fire = ready & ~echo
            if fire.any():
                for b in np.nonzero(fire)[0]:
                    detected[b], t_det[b], t_detect[b] = True, tk, tk
                    chans = [int(i) + 1 for i in np.nonzero(over_now[b])[0]] or [
                        int(i) + 1 for i in np.nonzero(alarm_on[b])[0]
                    ]
                    isolated[b] |= set(chans)
                    for c in chans:
                        events[b].append(
                            {
                                "t": float(tk),
                                "class": "actuator",
                                "component": "actuator",
                                "channel": c,
                                "type": "observer residual",
                            }
                        )
            # -- controller --------------------------------------------------------------------------------------
            rq, rqd, rqdd = ref_q[k], ref_qd[k], ref_qdd[k]
            if hinf_like:
                vel = qd_true if cparams.true_velocity else x2
                e = y - rq
                dd = vel - rqd
                e_int = e_int + e * dt
                w = dd + b_h * e + a_h * e_int
                c = _mv(T.K, model.xw(T.J, vel, w))
                mw = _mv(T.Minv, w)
                u = rqdd - (b_h * dd + a_h * e) - (c + mw / wu2)
            elif ctype == "fl":
                vel = x2
                wf = cparams.omega
                u = rqdd - (2.0 * wf) * (vel - rqd) - (wf * wf) * (y - rq)
            else:  # smc
                vel = x2
                lam = kk = cparams.omega
                de = vel - rqd
                s_ = de + lam * (y - rq)
                u = rqdd - lam * de - kk * s_ - cparams.eta * np.minimum(np.maximum(s_ / cparams.phi, -1.0), 1.0)
            tau_cmd = (_mv(T.M, u) + _mv(T.L, model.xw(T.J, vel, vel))) + T.G
            if ctype == "ftc_hinf":  # switch_in(t, t_detect, ramp) > 0: subtract s LPF(M z_hat)
                on = detected & active & (tk >= t_det)
                if on.any():
                    s = np.zeros(B)
                    if cparams.ramp_time <= 0:
                        s[on] = 1.0
                    else:
                        xr = (tk - t_det[on]) / cparams.ramp_time
                        xr = np.where(xr < 1.0, xr, 1.0)  # min(1.0, x)
                        s[on] = [ramp_one if xx == 1.0 else 0.5 * (1.0 - math.cos(math.pi * xx)) for xx in xr.tolist()]
                    on = s > 0.0
                    f = residual if cparams.filtered else fault_est
                    tau_cmd = np.where(on[:, None], tau_cmd - s[:, None] * f, tau_cmd)
            tau_sat = np.clip(tau_cmd, -sat, sat)
            delta, dist = faults.evaluate(tk, q_true, qd_true, tau_sat, active)
            # -- record --------------------------------------------------------------------------------------
            S["q"][:, k], S["qd"][:, k], S["q_meas"][:, k], S["q_used"][:, k] = q_true, qd_true, y_raw, y
            S["q_d"][:, k], S["qd_d"][:, k] = rq, rqd
            S["qd_hat"][:, k], S["z_hat"][:, k], S["fault_est"][:, k], S["residual"][:, k] = x2, zh, fault_est, residual
            S["tau_cmd"][:, k], S["tau_sat"][:, k], S["fault"][:, k], S["dist"][:, k] = tau_cmd, tau_sat, delta, dist
            fd = delta + dist
            S["tau_applied"][:, k] = tau_sat + delta + dist
            S["p"][:, k], S["p_d"][:, k], S["pd"][:, k] = XP, ref_p[k], QV[:, pdof : pdof + 3]
            S["pd_hat"][:, k] = _mv(T.J, x2)
            QPOS[:, k] = QP
            bad = ~(np.isfinite(tau_cmd).all(axis=1) & np.isfinite(x2).all(axis=1)) & active
            for b in np.nonzero(bad)[0]:
                stop(int(b), f"t={tk:.3f} s: non-finite control or estimate", k + 1)
            # -- plants ---------------------------------------------------------------------------------------
            check = k % 10 == 0 or k == n - 1
            for b in np.nonzero(active)[0]:
                p = pl[b]
                p.step(tau_sat[b], fd[b])
                if check:
                    hh = p.health()
                    max_viol[b] = max(max_viol[b], hh.constraint_violation_m)
                    max_tilt[b] = max(max_tilt[b], hh.tilt_rad)
                    why = None
                    if not np.all(np.isfinite(p.data.qpos)):
                        why = "non-finite MuJoCo state"
                    elif hh.warnings:
                        why = "MuJoCo warning: " + _warning_text(p)
                    elif hh.constraint_violation_m > MAX_CONSTRAINT_VIOLATION:
                        why = f"loop-closure violation {hh.constraint_violation_m:.2e} m > {MAX_CONSTRAINT_VIOLATION} m"
                    elif hh.tilt_rad > MAX_TILT:
                        why = f"platform tilt {hh.tilt_rad:.2e} rad > {MAX_TILT} rad"
                    if why:
                        stop(int(b), f"t={tk + dt:.3f} s: {why}", k + 1)
            tau_prev = tau_sat
            if progress is not None:
                done_steps += int(active.sum())
                if (k + 1) % 100 == 0:
                    progress(done_steps)
                    done_steps = 0

    wall = (time.perf_counter() - wall0) / B
    out = []
    cp = {"controller_params": _params_dict(cparams)}
    for b, s in enumerate(scs):
        m = int(last[b])
        out.append(
            EpisodeResult(
                controller=spec.name,
                scenario=s.name,
                plant=s.plant,
                seed=seeds_i[b],
                dt=dt,
                fault_time=s.fault_time,
                faulty_channels=s.faults.faulty_channels(),
                threshold=list(s.detection.threshold),
                t=t[:m].copy(),
                series={k2: v[b, :m].copy() for k2, v in S.items()},
                qpos=QPOS[b, :m].copy(),
                status=status[b],
                reason=reason[b],
                t_detect=t_detect[b],
                alarms=[(float(a), int(c)) for a, c in alarms[b]],
                events=events[b],
                faults=declared_faults(s),
                isolated_channels=sorted(isolated[b]),
                max_constraint_violation=float(max_viol[b]),
                max_tilt=float(max_tilt[b]),
                wall_time=wall,
                extra=dict(cp),
            )
        )
    return out


def _sensor_event(ev: list[dict[str, Any]], t: Any, channel: int, kind: str) -> None:
    ev.append({"t": float(t), "class": "sensor", "component": "encoder", "channel": channel, "type": kind})
