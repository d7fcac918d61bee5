"""Property-based tests (hypothesis) of the input contract: a mutated scenario document gives exit 2
with one clean line and nothing written, or a run that ends in 0 or 1 with a valid metrics.json --
never an internal error; a random expression compiles or is refused with a ConfigError, and a
compiled one always evaluates to a float, the same in both evaluators."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from deltaftc import cli  # noqa: E402
from deltaftc.errors import ConfigError  # noqa: E402
from deltaftc.resources import SCENARIO_DIR  # noqa: E402
from deltaftc.sim.expr import VARIABLES, compile_expr, eval_program, to_program  # noqa: E402


def base_document() -> dict[str, Any]:
    """paper.toml, cut to a 20 ms episode of one controller on a two-point path (cheap to run)."""
    doc = tomllib.loads((SCENARIO_DIR / "paper.toml").read_text())
    doc["scenario"].update(duration=0.02, controllers=["hinf"])
    doc["trajectory"] = {"mode": "points", "times": [0.0, 0.02], "points": [[0.0, 0.0, -0.42], [0.001, 0.0, -0.42]]}
    doc["faults"]["actuator"][0]["onset"] = 0.01
    return doc


def toml_value(v: Any) -> str:
    """A TOML literal for v (inline tables for dicts; nan/inf as TOML writes them)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in v) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"


def toml_document(doc: dict[str, Any]) -> str:
    """The document as TOML text: top-level tables as [sections], everything below as inline values."""
    lines = []
    for name, table in doc.items():
        if isinstance(table, dict):
            lines.append(f"[{json.dumps(name)}]")
            lines += [f"{json.dumps(str(k))} = {toml_value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"{json.dumps(name)} = {toml_value(table)}")
    return "\n".join(lines) + "\n"


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["", "inf", "nan", "x*", "sin(", "q1/0", "__import__('os')", "stw_tosm", "hinf", "bias"]),
)
values = st.recursive(
    scalars,
    lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=6), c, max_size=3)),
    max_leaves=8,
)


@st.composite
def mutated_documents(draw: Any) -> dict[str, Any]:
    """The base document with one to three mutations: a value replaced, a key removed, an unknown key added."""
    doc = base_document()
    for _ in range(draw(st.integers(1, 3))):
        tables = [k for k, v in doc.items() if isinstance(v, dict)]
        name = draw(st.sampled_from(tables))
        table = doc[name]
        how = draw(st.sampled_from(["replace", "replace", "remove", "add"]))
        if how == "add" or not table:
            table[draw(st.text(min_size=1, max_size=8))] = draw(values)
            continue
        key = draw(st.sampled_from(sorted(table)))
        if how == "remove":
            del table[key]
        else:
            table[key] = draw(values)
    return doc


@pytest.mark.slow
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture], derandomize=True)
@given(doc=mutated_documents())
def test_a_mutated_scenario_is_refused_cleanly_or_runs(tmp_path_factory, capsys, doc):
    d = tmp_path_factory.mktemp("fuzz")
    path, out = d / "s.toml", d / "out"
    path.write_text(toml_document(doc))
    rc = cli.main(["run", str(path), "--out", str(out), "--no-figures", "--no-recording"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc in (cli.EXIT_OK, cli.EXIT_DIVERGED, cli.EXIT_BAD_INPUT), err  # never an internal error
    if rc == cli.EXIT_BAD_INPUT:
        assert len(err) == 1 and len(err[0]) <= cli.MAX_MESSAGE and err[0].isprintable(), err
        assert not out.exists() or not any(out.iterdir())  # nothing written
    else:
        doc_out = json.loads((out / "metrics.json").read_text(), parse_constant=_no_constant)  # strict JSON
        assert doc_out["controllers"]["hinf"]["status"] in ("ok", "diverged", "unrecoverable", "error")


def _no_constant(name: str) -> None:
    raise AssertionError(f"metrics.json holds {name}, which is not JSON")


# ---------------------------------------------------------------------------------- expressions
atoms = st.one_of(
    st.sampled_from(list(VARIABLES) + ["pi", "e", "foo", "__class__"]),
    st.floats(min_value=-1e6, max_value=1e6, allow_nan=False).map(repr),
    st.integers(min_value=0, max_value=10**20).map(str),
    st.sampled_from(["1e308", "1" + "0" * 320, "0", "-0.0"]),
)
functions = st.sampled_from(["sin", "cos", "tan", "exp", "log", "sqrt", "abs", "tanh", "sign", "min", "max", "step",
                             "eval", "open", "getattr"])  # fmt: skip


def _combine(children: Any) -> Any:
    binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**", "%", "//", "<", "and"]), children).map(
        lambda x: f"({x[0]} {x[1]} {x[2]})"
    )
    call = st.tuples(functions, st.lists(children, min_size=0, max_size=3)).map(lambda x: f"{x[0]}({', '.join(x[1])})")
    other = st.one_of(
        children.map(lambda x: f"-{x}"), children.map(lambda x: f"{x}.real"), children.map(lambda x: f"{x}[0]")
    )
    return st.one_of(binary, call, other)


expressions = st.one_of(st.recursive(atoms, _combine, max_leaves=12), st.text(max_size=20))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(text=expressions, seed=st.integers(0, 2**32 - 1))
def test_an_expression_compiles_or_is_refused_and_always_evaluates(text, seed):
    try:
        fn = compile_expr(text)
    except ConfigError as exc:
        assert str(exc) and len(str(exc)) < 2000
        return
    import random

    rng = random.Random(seed)
    env = {v: rng.uniform(-2.0, 2.0) for v in VARIABLES}
    got = fn(env)
    assert isinstance(got, float)
    code, consts = to_program(text)
    ops, args = [op for op, _ in code], [a for _, a in code]
    values = [env[v] for v in VARIABLES]
    again = eval_program(ops, args, consts, 0, len(ops), values, [0.0] * (len(ops) + 1))
    assert (math.isnan(got) and math.isnan(again)) or got == again, text  # one semantics, both evaluators


def test_the_writer_round_trips_the_base_document(tmp_path):
    doc = base_document()
    assert tomllib.loads(toml_document(doc)) == doc
    path = Path(tmp_path / "s.toml")
    path.write_text(toml_document(doc))
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures", "--no-recording"]) == 0
