"""Safe arithmetic expressions for fault and disturbance functions (never Python ``eval``).

An expression such as ``"20*q1**2 + 15*qd1 + 14*cos(q1)"`` is parsed with :mod:`ast`, checked
against a whitelist (numbers, the declared variable names, + - * / ** and unary minus, a few math
functions) and compiled into a postfix `Program`: a list of (op, arg) instructions and a constant
pool.  One evaluator, `eval_program` (jitable), runs every program in both engines: the Python
engine calls it on Python floats, the compiled engine compiles it into its loop.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from deltaftc._jit import jitable
from deltaftc.errors import ConfigError

Env = Mapping[str, float]
Fn = Callable[[Env], float]

# the analytical model at the true state: J (workspace Jacobian, p_dot = J q_dot), M (inertia), G (gravity)
MODEL_VARIABLES = (
    *(f"J{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)),
    *(f"M{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)),
    "G1", "G2", "G3",
)  # fmt: skip
# t (s), slider positions q (m) and velocities qd (m/s), saturated command tau (N), the platform
# position x, y, z (m, MuJoCo), then the model terms
VARIABLES = ("t", "q1", "q2", "q3", "qd1", "qd2", "qd3", "tau1", "tau2", "tau3", "x", "y", "z", *MODEL_VARIABLES)
FUNC1 = ("sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh", "sign", "step")  # one argument each
FUNCTIONS = (*FUNC1, "min", "max")  # min/max: several arguments, folded left as Python's min/max do
CONSTANTS = {"pi": math.pi, "e": math.e}
_MAX_LEN = 500

# instruction set: (op, arg) pairs
OP_CONST, OP_VAR, OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_POW, OP_NEG, OP_MIN, OP_MAX = range(10)
OP_FUNC = 16  # + index in FUNC1
_BINCODE = {ast.Add: OP_ADD, ast.Sub: OP_SUB, ast.Mult: OP_MUL, ast.Div: OP_DIV, ast.Pow: OP_POW}


@dataclass(frozen=True)
class Program:
    """A compiled expression: call it with an environment (name -> value) to evaluate it."""

    text: str
    variables: tuple[str, ...]
    ops: tuple[int, ...]
    args: tuple[int, ...]  # constant index (OP_CONST), variable index (OP_VAR), else 0
    consts: tuple[float, ...]

    def __call__(self, env: Env) -> float:
        values = [float(env[v]) if v in env else math.nan for v in self.variables]
        return eval_program(self.ops, self.args, self.consts, 0, len(self.ops), values, [0.0] * (len(self.ops) + 1))


def compile_expr(text: str, where: str = "expression", variables: tuple[str, ...] = VARIABLES) -> Program:
    """Compile ``text`` into a `Program`; raise ConfigError naming ``where`` on bad input."""
    if not isinstance(text, str):
        raise ConfigError(f"{where}: expected an expression string, got {text!r}")
    if len(text) > _MAX_LEN:
        raise ConfigError(f"{where}: expression longer than {_MAX_LEN} characters")
    try:
        tree = ast.parse(text.strip() or "0", mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: bad syntax in {text!r}: {exc.msg}") from None
    code: list[tuple[int, int]] = []
    consts: list[float] = []

    def const(v: float) -> None:
        try:
            x = float(v)
        except OverflowError:
            raise ConfigError(f"{where}: number too large in {text!r}") from None
        if not math.isfinite(x):
            raise ConfigError(f"{where}: number too large in {text!r}")
        code.append((OP_CONST, len(consts)))
        consts.append(x)

    def emit(node: ast.AST) -> None:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            const(node.value)
        elif isinstance(node, ast.Name) and (node.id in CONSTANTS or node.id in variables):
            if node.id in CONSTANTS:
                const(CONSTANTS[node.id])
            else:
                code.append((OP_VAR, variables.index(node.id)))
        elif isinstance(node, ast.Name):
            raise ConfigError(
                f"{where}: unknown name {node.id!r} in {text!r} (allowed: {', '.join(variables)}, "
                f"{', '.join(CONSTANTS)}; functions {', '.join(FUNCTIONS)})"
            )
        elif isinstance(node, ast.BinOp) and type(node.op) in _BINCODE:
            emit(node.left)
            emit(node.right)
            code.append((_BINCODE[type(node.op)], 0))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            emit(node.operand)
            if isinstance(node.op, ast.USub):
                code.append((OP_NEG, 0))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            name = node.func.id
            if name not in FUNCTIONS:
                raise ConfigError(f"{where}: unknown function {name!r} in {text!r} (allowed: {', '.join(FUNCTIONS)})")
            if not node.args:
                raise ConfigError(f"{where}: function {name!r} needs an argument in {text!r}")
            emit(node.args[0])
            if name in ("min", "max"):
                for a in node.args[1:]:
                    emit(a)
                    code.append((OP_MIN if name == "min" else OP_MAX, 0))
            elif len(node.args) != 1:
                raise ConfigError(f"{where}: function {name!r} takes one argument in {text!r}")
            else:
                code.append((OP_FUNC + FUNC1.index(name), 0))
        else:
            what = {
                "Attribute": "attribute access",
                "Call": "method call",
                "Subscript": "indexing",
                "Lambda": "lambda",
            }.get(type(node).__name__, type(node).__name__)
            raise ConfigError(
                f"{where}: unsupported syntax ({what}) in {text!r}: only numbers, variables, + - * / ** and functions"
            )

    emit(tree.body)
    return Program(text, variables, tuple(op for op, _ in code), tuple(a for _, a in code), tuple(consts))


def to_program(text: str, variables: tuple[str, ...] = VARIABLES) -> tuple[list[tuple[int, int]], list[float]]:
    """``text`` as ``(instructions, constants)``: the (op, arg) pairs of its `Program`."""
    p = compile_expr(text, variables=variables)
    return list(zip(p.ops, p.args, strict=True)), list(p.consts)


@jitable
def eval_program(ops, args, consts, start, end, env, stack):
    """Evaluate instructions start..end-1 of a program on the variable values env (a scratch
    stack of at least end - start + 1 entries); the one expression evaluator of both engines."""
    sp = 0
    for i in range(start, end):
        op = ops[i]
        if op == OP_CONST:
            stack[sp] = consts[args[i]]
            sp += 1
        elif op == OP_VAR:
            stack[sp] = env[args[i]]
            sp += 1
        elif op < OP_MIN:
            if op == OP_NEG:
                stack[sp - 1] = -stack[sp - 1]
                continue
            sp -= 1
            a, b = stack[sp - 1], stack[sp]
            if op == OP_ADD:
                stack[sp - 1] = a + b
            elif op == OP_SUB:
                stack[sp - 1] = a - b
            elif op == OP_MUL:
                stack[sp - 1] = a * b
            elif op == OP_DIV:
                stack[sp - 1] = _div(a, b)
            else:
                stack[sp - 1] = _pow(a, b)
        elif op == OP_MIN:  # Python's min keeps the first unless a later one is smaller
            sp -= 1
            if stack[sp] < stack[sp - 1]:
                stack[sp - 1] = stack[sp]
        elif op == OP_MAX:
            sp -= 1
            if stack[sp] > stack[sp - 1]:
                stack[sp - 1] = stack[sp]
        else:
            stack[sp - 1] = _func1(op - OP_FUNC, stack[sp - 1])
    return stack[0]


_EXP_MAX = 709.782712893384  # exp overflows above this


@jitable
def _div(a, b):
    """a / b with IEEE 754 results where Python would raise (b = 0: +-inf, or NaN for 0/0)."""
    if b != 0.0:
        return a / b
    if a == 0.0 or a != a:
        return math.nan
    return math.copysign(math.inf, a) * math.copysign(1.0, b)


@jitable
def _pow(a, b):
    """a ** b with IEEE 754 results where Python would raise or give a complex number: a
    negative base to a non-integer power is NaN, 0 to a negative power inf, an overflow +-inf."""
    if a != a or b != b:
        return math.nan
    if a == 0.0:
        return math.inf if b < 0.0 else (1.0 if b == 0.0 else 0.0)
    if a < 0.0 and b != math.floor(b):
        return math.nan
    if b * math.log(abs(a)) >= _EXP_MAX:
        odd = a < 0.0 and b / 2.0 != math.floor(b / 2.0)  # b is an integer here (a < 0)
        return -math.inf if odd else math.inf
    return a**b


@jitable
def _func1(f, x):
    """FUNC1[f](x)."""
    if f == 0:
        return math.sin(x)
    if f == 1:
        return math.cos(x)
    if f == 2:
        return math.tan(x)
    if f == 3:
        return math.exp(x) if x < _EXP_MAX else math.inf
    if f == 4:
        return math.log(x) if x > 0.0 else (-math.inf if x == 0.0 else math.nan)
    if f == 5:
        return math.sqrt(x) if x >= 0.0 else math.nan
    if f == 6:
        return abs(x)
    if f == 7:
        return math.tanh(x)
    if f == 8:
        return float((x > 0.0) - (x < 0.0))
    return 1.0 if x >= 0.0 else 0.0
