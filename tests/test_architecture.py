"""The house's structure: no import circle, no writes into frozen values, one place
that builds the physics (contact included)."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "shelljax"


def _modules() -> dict[str, ast.Module]:
    out = {}
    for f in PKG.rglob("*.py"):
        rel = f.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = ast.parse(f.read_text(), str(f))
    return out


def _imports(name: str, tree: ast.Module, known: set[str], is_pkg: bool) -> set[str]:
    """Modules of the package that ``name`` imports, at any depth (in functions too)."""
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            for alias in node.names:
                sub = f"{mod}.{alias.name}"
                out.add(sub if sub in known else mod)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m in known and m != name}


def test_no_import_circle():
    mods = _modules()
    known = set(mods)
    pkgs = {m for m in mods if (PKG.parent / m.replace(".", "/") / "__init__.py").exists()}
    graph = {m: _imports(m, t, known, m in pkgs) for m, t in mods.items()}
    # a package's __init__ re-exporting its submodules is not a circle; a submodule
    # importing its own package (or an ancestor) back would be
    for m in graph:
        graph[m] = {d for d in graph[m] if not (m in pkgs and d.startswith(m + "."))}
    state: dict[str, int] = {}

    def visit(m, stack):
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d) :] + [d]
                raise AssertionError("import circle: " + " -> ".join(cycle))
            if d not in state:
                visit(d, stack + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_nothing_writes_into_an_objects_dict():
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "__dict__":
                raise AssertionError(f"{name}:{node.lineno} touches __dict__")


def test_contact_is_built_in_exactly_one_place():
    calls = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                f = node.func
                fname = f.id if isinstance(f, ast.Name) else getattr(f, "attr", None)
                if fname == "ContactSolver":
                    calls.append(name)
    assert set(calls) == {"shelljax.model"}, calls
