"""The package's layout: no import circles, imports only downward in the order data flows,
modules of a readable size, and text that speaks of the product only.

Imports are read with `ast` from every module of the package (controllers/ and observers/ as
deltaftc.controllers and deltaftc.observers), at module level and inside functions alike;
``importlib.import_module("deltaftc....")`` with a literal name counts as an import, imports
under ``if TYPE_CHECKING:`` do not (they never run) -- except for circles: no circle either
where they are counted (a type one module names of another is a concept they share).
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# folder -> the package name it is installed as (pyproject's package-dir)
PACKAGE_DIRS = {
    "deltaftc": "deltaftc",
    "controllers": "deltaftc.controllers",
    "observers": "deltaftc.observers",
    "models": "deltaftc.models",
    "scenarios": "deltaftc.scenarios",
}

# The order data flows, lowest first: a module may import from its own layer and the layers
# below it, never from a layer above.  Each module belongs to the layer of its longest
# matching prefix.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    (
        "foundations",
        (
            "deltaftc.errors",
            "deltaftc.memo",
            "deltaftc.config",
            "deltaftc.record",
            "deltaftc.resources",
            "deltaftc._jit",
            "deltaftc.streams",
            "deltaftc.plugins",
            "deltaftc.models",
            "deltaftc.scenarios",
        ),
    ),
    # the interface controllers and observers implement is written in the model's terms
    ("model", ("deltaftc.model", "deltaftc.interface")),
    ("plant and fault diagnosis", ("deltaftc.sim", "deltaftc.fdi", "deltaftc.controllers", "deltaftc.observers")),
    ("scenario", ("deltaftc.scenario",)),
    ("engine", ("deltaftc.engine",)),
    ("analysis", ("deltaftc.analysis",)),
    ("viz", ("deltaftc.viz",)),
    ("campaign", ("deltaftc.campaign",)),
    # measured operating points: frequency sweeps, gains solved for a bandwidth, effort-performance fronts
    ("comparison", ("deltaftc.compare",)),
    # the testbed opened to other methods: a Gymnasium environment, labelled datasets
    ("gym and datasets", ("deltaftc.gym", "deltaftc.dataset")),
    ("bench", ("deltaftc.bench",)),
    ("user interfaces", ("deltaftc.api", "deltaftc.cli", "deltaftc.__main__", "deltaftc")),
]

MAX_LINES = 700
# module (path relative to the repository) -> why it may be longer than MAX_LINES
LONG_MODULES: dict[str, str] = {}

# Words about the process that made the code, not about the product.
PROCESS_WORDS = [
    (re.compile(r"\bissues?\b", re.I), "'issue'"),
    (re.compile(r"\bstop\s+#?\d+\b(?!\.\d)", re.I), "'stop N'"),
    (re.compile(r"(?:^|[\s(\[])#\d{1,5}\b(?!\s*;)"), "a '#N' reference"),  # not a CSS colour "#222;"
    (re.compile(r"\b(?:PR|pull request|ticket)\s*#?\d+", re.I), "a PR/ticket number"),
    (re.compile(r"\bthe brief\b", re.I), "'the brief'"),
]
TEXT_GLOBS = (
    "deltaftc/**/*.py",
    "controllers/**/*.py",
    "observers/**/*.py",
    "tools/**/*.py",
    "tests/**/*.py",
    "docs/**/*.md",
    "*.md",
    "models/**/*.md",
    "models/**/*.toml",
    "scenarios/**/*.md",
    "scenarios/**/*.toml",
    "controllers/**/*.md",
    "observers/**/*.md",
    "pyproject.toml",
)


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported project module
    line: int
    in_function: bool
    type_only: bool = False  # under ``if TYPE_CHECKING:``


def _modules() -> dict[str, Path]:
    """Module name -> file, for every module of the package."""
    out = {}
    for folder, pkg in PACKAGE_DIRS.items():
        for f in sorted((ROOT / folder).rglob("*.py")):
            if "__pycache__" in f.parts:
                continue
            parts = list(f.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([pkg, *parts])] = f
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The project module an imported name lands in (longest existing module prefix)."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in MODULES:
            return cand
    return None


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imports_of(module: str, path: Path) -> list[Import]:
    tree = ast.parse(path.read_text(), str(path))
    found: list[Import] = []
    type_only = False

    def add(name: str, node: ast.AST, in_fn: bool) -> None:
        target = _resolve(name)
        if target is not None and target != module:
            found.append(Import(module, target, node.lineno, in_fn, type_only))

    def visit(node: ast.AST, in_fn: bool) -> None:
        nonlocal type_only
        if isinstance(node, ast.If) and _is_type_checking(node) and not type_only:
            type_only = True
            for child in node.body:
                visit(child, in_fn)
            type_only = False
            for child in node.orelse:
                visit(child, in_fn)
            return
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name, node, in_fn)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import (the package uses absolute imports)"
            base = node.module or ""
            for a in node.names:
                add(f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base, node, in_fn)
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute | ast.Name)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            add(node.args[0].value, node, in_fn)
        inner = in_fn or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        for child in ast.iter_child_nodes(node):
            visit(child, inner)

    visit(tree, False)
    return found


TYPED_IMPORTS = list(dict.fromkeys(imp for m, p in MODULES.items() for imp in _imports_of(m, p)))
IMPORTS = [i for i in TYPED_IMPORTS if not i.type_only]  # the imports that run


def _where(imp: Import) -> str:
    rel = MODULES[imp.source].relative_to(ROOT)
    where = " (inside a function)" if imp.in_function else ""
    return f"{rel}:{imp.line} {imp.source} -> {imp.target}" + where + (" (TYPE_CHECKING)" if imp.type_only else "")


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            strong(v)
    return out


def layer_of(module: str) -> int:
    best, layer = -1, None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and len(p) > best:
                best, layer = len(p), i
    assert layer is not None, f"module {module} is in no layer of LAYERS"
    return layer


# ------------------------------------------------------------------------------------------
# the checks themselves
# ------------------------------------------------------------------------------------------
def test_the_scanner_sees_the_package():
    assert {"deltaftc.record", "deltaftc.engine.episode", "deltaftc.controllers.hinf", "deltaftc.cli"} <= set(MODULES)
    edges = {(i.source, i.target) for i in IMPORTS}
    assert ("deltaftc.engine.episode", "deltaftc.record") in edges
    assert ("deltaftc.scenario.feasibility", "deltaftc.scenario.trajectory") in edges
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert layer_of("deltaftc.sim.plant") < layer_of("deltaftc.scenario.planning") < layer_of("deltaftc.cli.run")
    assert layer_of("deltaftc.record") == 0 and layer_of("deltaftc") == len(LAYERS) - 1


def _circles(imports: list[Import]) -> list[str]:
    """The import circles among `imports`, each with the imports that make it (empty: none)."""
    edges: dict[str, set[str]] = {}
    for imp in imports:
        edges.setdefault(imp.source, set()).add(imp.target)
    lines = []
    for comp in _cycles(edges):
        members = set(comp)
        lines.append("circle: " + ", ".join(comp))
        lines += [f"    {_where(i)}" for i in imports if i.source in members and i.target in members]
    return lines


def test_no_import_circles():
    lines = _circles(IMPORTS)
    assert not lines, "import circles among the project's modules:\n" + "\n".join(lines)


def test_no_import_circles_counting_type_only_imports():
    """Imports under ``if TYPE_CHECKING:`` counted too: a type two modules share lives in a module
    both import (e.g. `deltaftc.viz.video.viewstate`), not in one of them."""
    assert any(i.type_only for i in TYPED_IMPORTS)  # the scanner sees them
    lines = _circles(TYPED_IMPORTS)
    assert not lines, "import circles among the project's modules (with TYPE_CHECKING imports):\n" + "\n".join(lines)


def test_imports_only_go_down_the_data_flow():
    upward = [i for i in IMPORTS if layer_of(i.target) > layer_of(i.source)]
    lines = [f"{_where(i)}: {LAYERS[layer_of(i.source)][0]} imports {LAYERS[layer_of(i.target)][0]}" for i in upward]
    assert not upward, "imports against the data flow:\n" + "\n".join(lines)


def _python_files() -> list[Path]:
    files = set(MODULES.values())
    for folder in ("tools", "tests"):
        files |= {f for f in (ROOT / folder).rglob("*.py") if "__pycache__" not in f.parts}
    return sorted(files)


def test_modules_are_of_a_readable_size():
    assert all((ROOT / m).is_file() and r.strip() for m, r in LONG_MODULES.items())
    long = {}
    for f in _python_files():
        n = len(f.read_text().splitlines())
        rel = str(f.relative_to(ROOT))
        if n > MAX_LINES and rel not in LONG_MODULES:
            long[rel] = n
    assert not long, f"modules over {MAX_LINES} lines (split them by concept): " + ", ".join(
        f"{k} ({v})" for k, v in sorted(long.items(), key=lambda kv: -kv[1])
    )


def _text_files() -> list[Path]:
    files: set[Path] = set()
    for g in TEXT_GLOBS:
        files |= {f for f in ROOT.glob(g) if f.is_file() and ".venv" not in f.parts and "__pycache__" not in f.parts}
    files.discard(Path(__file__).resolve())
    return sorted(files)


@pytest.mark.parametrize("pattern, what", PROCESS_WORDS, ids=[w for _, w in PROCESS_WORDS])
def test_text_speaks_of_the_product_only(pattern, what):
    hits = []
    for f in _text_files():
        for k, line in enumerate(f.read_text().splitlines(), 1):
            if pattern.search(line):
                hits.append(f"{f.relative_to(ROOT)}:{k}: {line.strip()[:110]}")
    assert not hits, f"{what} in {len(hits)} line(s):\n" + "\n".join(hits)


def test_the_process_word_patterns():
    def words(s: str) -> list[str]:
        return [w for p, w in PROCESS_WORDS if p.search(s)]

    assert words("see issue 9") == ["'issue'"]
    assert words("(stop 3)") == ["'stop N'"]
    assert words("fixed in #12") == ["a '#N' reference"]
    assert words('color="#1f77b4", ms=3  # 1 mm; body { color: #222; }') == []
    assert words("the full stop 3.5 s after; an issuer") == []
