"""Safe arithmetic expressions for fault and disturbance functions (never Python ``eval``).

An expression such as ``"20*q1**2 + 15*qd1 + 14*cos(q1)"`` is parsed with :mod:`ast`,
checked against a whitelist (numbers, the declared variable names, + - * / ** and unary
minus, a few math functions), and compiled into a tree of small Python closures.
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable, Mapping

from deltaftc.errors import ConfigError

Env = Mapping[str, float]
Fn = Callable[[Env], float]

VARIABLES = ("t", "q1", "q2", "q3", "qd1", "qd2", "qd3", "tau1", "tau2", "tau3")
FUNCTIONS: dict[str, Callable[..., float]] = {
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "exp": math.exp,
    "log": math.log,
    "sqrt": math.sqrt,
    "abs": abs,
    "tanh": math.tanh,
    "sign": lambda x: float(x > 0) - float(x < 0),
    "min": min,
    "max": max,
    "step": lambda x: 1.0 if x >= 0 else 0.0,
}
CONSTANTS = {"pi": math.pi, "e": math.e}
_BINOPS = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
}
_MAX_LEN = 500


def compile_expr(text: str, where: str = "expression", variables: tuple[str, ...] = VARIABLES) -> Fn:
    """Compile ``text`` into ``f(env) -> float``; raise ConfigError naming ``where`` on bad input."""
    if not isinstance(text, str):
        raise ConfigError(f"{where}: expected an expression string, got {text!r}")
    if len(text) > _MAX_LEN:
        raise ConfigError(f"{where}: expression longer than {_MAX_LEN} characters")
    try:
        tree = ast.parse(text.strip() or "0", mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{where}: bad syntax in {text!r}: {exc.msg}") from None

    def build(node: ast.AST) -> Fn:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            v = float(node.value)
            return lambda env: v
        if isinstance(node, ast.Name):
            name = node.id
            if name in CONSTANTS:
                v = CONSTANTS[name]
                return lambda env: v
            if name in variables:
                return lambda env: env[name]
            raise ConfigError(
                f"{where}: unknown name {name!r} in {text!r} (allowed: {', '.join(variables)}, "
                f"{', '.join(CONSTANTS)}; functions {', '.join(FUNCTIONS)})"
            )
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            op, a, b = _BINOPS[type(node.op)], build(node.left), build(node.right)
            return lambda env: op(a(env), b(env))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            a = build(node.operand)
            if isinstance(node.op, ast.USub):
                return lambda env: -a(env)
            return a
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            fname = node.func.id
            if fname not in FUNCTIONS:
                raise ConfigError(f"{where}: unknown function {fname!r} in {text!r} (allowed: {', '.join(FUNCTIONS)})")
            f, args = FUNCTIONS[fname], [build(a) for a in node.args]
            if not args:
                raise ConfigError(f"{where}: function {fname!r} needs an argument in {text!r}")
            if len(args) == 1:
                a0 = args[0]
                return lambda env: float(f(a0(env)))
            return lambda env: float(f(*(a(env) for a in args)))
        what = {
            "Attribute": "attribute access",
            "Call": "method call",
            "Subscript": "indexing",
            "Lambda": "lambda",
        }.get(type(node).__name__, type(node).__name__)
        raise ConfigError(
            f"{where}: unsupported syntax ({what}) in {text!r}: only numbers, variables, + - * / ** and functions"
        )

    fn = build(tree.body)
    probe = {v: 0.1 for v in variables}
    try:
        fn(probe)
    except (ValueError, ZeroDivisionError, OverflowError, TypeError):
        pass  # domain errors at the probe point are not syntax errors
    return fn


# -- the same expressions as a postfix program, for the compiled engine (deltaftc.engine.kernel) ----------
# op codes: one (op, arg) pair per instruction; a stack machine evaluates them with the operations
# `compile_expr` performs (min/max of several arguments fold left, as Python's min/max do).
OP_CONST, OP_VAR, OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_POW, OP_NEG, OP_MIN, OP_MAX = range(10)
OP_FUNC = 16  # + index in FUNC1
FUNC1 = ("sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh", "sign", "step")
_BINCODE = {ast.Add: OP_ADD, ast.Sub: OP_SUB, ast.Mult: OP_MUL, ast.Div: OP_DIV, ast.Pow: OP_POW}


def to_program(text: str, variables: tuple[str, ...] = VARIABLES) -> tuple[list[tuple[int, int]], list[float]]:
    """``text`` (already accepted by `compile_expr`) as ``(instructions, constants)``."""
    code: list[tuple[int, int]] = []
    consts: list[float] = []

    def const(v: float) -> None:
        code.append((OP_CONST, len(consts)))
        consts.append(float(v))

    def emit(node: ast.AST) -> None:
        if isinstance(node, ast.Constant):
            const(node.value)
        elif isinstance(node, ast.Name):
            if node.id in CONSTANTS:
                const(CONSTANTS[node.id])
            else:
                code.append((OP_VAR, variables.index(node.id)))
        elif isinstance(node, ast.BinOp):
            emit(node.left)
            emit(node.right)
            code.append((_BINCODE[type(node.op)], 0))
        elif isinstance(node, ast.UnaryOp):
            emit(node.operand)
            if isinstance(node.op, ast.USub):
                code.append((OP_NEG, 0))
        elif isinstance(node, ast.Call):
            name = node.func.id  # type: ignore[attr-defined]
            if name in ("min", "max"):
                emit(node.args[0])
                for a in node.args[1:]:
                    emit(a)
                    code.append((OP_MIN if name == "min" else OP_MAX, 0))
            else:
                if len(node.args) != 1:
                    raise ConfigError(f"function {name!r} takes one argument in {text!r}")
                emit(node.args[0])
                code.append((OP_FUNC + FUNC1.index(name), 0))
        else:  # pragma: no cover - compile_expr rejected it already
            raise ConfigError(f"unsupported syntax in {text!r}")

    emit(ast.parse(text.strip() or "0", mode="eval").body)
    return code, consts
