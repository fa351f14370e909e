"""The import graph: no module-level cycle, and no room imports a later one (docs/ARCHITECTURE.md).

Imports inside functions count too: a lazy import hides a cycle from Python, not from the design.
"""
import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Data flows scene -> sequence -> denoiser outputs -> metrics -> report; harness wires them together.
ROOMS = ("core", "scenes", "renderer", "denoisers", "metrics", "reports", "harness")
PREFIX = "denoisebench."


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _project(name: str) -> str | None:
    """`name` without the package prefix if it is one of ours, else None."""
    if name.startswith(PREFIX):
        name = name[len(PREFIX):]
    return name if name.split(".")[0] in ROOMS else None


def import_graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for room in ROOMS for p in (REPO / room).rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for mod, path in modules.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - node.level + 1]
                    stem = ".".join(base + ([node.module] if node.module else []))
                else:
                    stem = node.module or ""
                # `from pkg import mod` names a module when one exists by that name.
                targets = [f"{stem}.{a.name}" if f"{_project(stem) or stem}.{a.name}" in modules else stem
                           for a in node.names]
            for t in targets:
                t = _project(t)
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != mod:
                    graph[mod].add(t)
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_cycle():
    cycle = _cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_no_room_imports_a_later_room():
    rank = {r: i for i, r in enumerate(ROOMS)}
    bad = sorted(f"{m} imports {t}" for m, ts in import_graph().items() for t in ts
                 if rank[t.split(".")[0]] > rank[m.split(".")[0]])
    assert not bad, "\n".join(bad)


def test_the_walker_sees_a_cycle_and_lazy_imports():
    # A control: the checks above must be able to fail.
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    g = import_graph()
    assert "renderer.variant" in g["renderer.render"] or any(t.startswith("renderer.") for t in g["renderer.api"])


def room_edges() -> set[tuple[str, str]]:
    return {(m.split(".")[0], t.split(".")[0]) for m, ts in import_graph().items() for t in ts
            if m.split(".")[0] != t.split(".")[0]}


def test_architecture_doc_shows_the_room_graph_as_it_stands():
    doc = (REPO / "docs" / "ARCHITECTURE.md").read_text()
    block = doc.split("<!-- room-graph -->")[1].split("<!-- /room-graph -->")[0]
    shown = {tuple(x.strip() for x in line.strip("` ").split("imports")) for line in block.splitlines()
             if "imports" in line}
    listed = {(a, b) for a, bs in shown for b in bs.split(", ")} if shown else set()
    assert listed == room_edges(), "docs/ARCHITECTURE.md's room graph differs from the code; it should read:\n" + \
        "\n".join(f"{a} imports {', '.join(sorted(b for x, b in room_edges() if x == a))}"
                  for a in ROOMS if any(x == a for x, _ in room_edges()))


# The lazy imports docs/ARCHITECTURE.md ("Imports") justifies by a measured start-up cost.
LAZY_LIBRARIES = {"colour", "arch", "distributed", "dask", "scipy", "skimage", "mitsuba", "drjit", "pyopencl",
                  "torch", "pycvvdp", "pyoidn", "playwright"}
LAZY_MODULES = {"reports/__init__.py", "harness/sweep.py", "harness/options.py"}  # and every harness/cmd_*.py


def test_imports_inside_functions_are_only_the_documented_lazy_ones():
    found = []
    for room in ROOMS:
        for path in (REPO / room).rglob("*.py"):
            rel = path.relative_to(REPO).as_posix()
            if rel in LAZY_MODULES or (rel.startswith("harness/cmd_") and rel.endswith(".py")):
                continue
            tree = ast.parse(path.read_text(), str(path))
            for fn in ast.walk(tree):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import):
                        names = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom):
                        names = ["." * node.level + (node.module or "")]
                    else:
                        continue
                    bad = [n for n in names if n.startswith(".") or n.split(".")[0] not in LAZY_LIBRARIES]
                    found += [f"{rel}:{node.lineno}: {n}" for n in bad]
    assert not found, "imports inside functions that belong at the top (docs/ARCHITECTURE.md, Imports):\n" + \
        "\n".join(found)


def _literals(path: Path):
    """(line, text) of every string literal of a Python module except docstrings, or of a JS file."""
    src = path.read_text()
    if path.suffix == ".js":
        for m in re.finditer(r'"(?:[^"\\\n]|\\.)*"|\'(?:[^\'\\\n]|\\.)*\'', src):
            yield src.count("\n", 0, m.start()) + 1, m.group(0)
        return
    tree = ast.parse(src, str(path))
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docs.add(id(first.value))
        elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            docs.add(id(node.value))  # an attribute docstring
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def test_no_method_names_in_generic_code():
    """harness/, metrics/ and reports/ name no registered denoiser outside harness/defaults.py: what a
    method is (baseline, block grid, published ratio) it declares itself (docs/PLUGINS.md)."""
    from denoisebench.denoisers import registry

    names = registry.names()
    word = re.compile(r"(?<![\w\-.])(" + "|".join(map(re.escape, names)) + r")(?![\w\-])")
    home = REPO / "harness" / "defaults.py"
    found = []
    for room in ("harness", "metrics", "reports"):
        for path in sorted((REPO / room).rglob("*")):
            if path.suffix not in (".py", ".js") or path == home or "__pycache__" in path.parts:
                continue
            for line, text in _literals(path):
                for m in word.finditer(text):
                    found.append(f"{path.relative_to(REPO)}:{line}: {m.group(1)!r} in {text[:60]!r}")
    assert not found, "\n".join(found)
