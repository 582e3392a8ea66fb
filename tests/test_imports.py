"""The package's imports form no circle: each file can be read knowing only what it
imports. The graph is built from the sources (every import, also those inside a
function), so a circle that Python tolerates at run time fails here."""
import ast
from pathlib import Path

ROOT = Path(__file__).parent.parent
# where each installed package's files are (pyproject.toml's package-dir)
PACKAGES = {"agreeswarm": ROOT / "agreeswarm", "agreeswarm.world_server": ROOT / "world_server",
            "agreeswarm.module_node": ROOT / "module_node"}


def modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (a package by its __init__)."""
    out = {}
    for pkg, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([pkg, *parts])] = path
    return out


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that module ``name`` imports."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            # `from a import b` imports the module a.b when there is one, else a
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]
        else:
            continue
        found.update(t for t in targets if t in known and t != name)
    return found


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_is_read_from_the_sources():
    """A guard on the reader itself: it sees the imports it must (relative, absolute,
    inside functions, and `from package import module`)."""
    mods = modules()
    g = {n: imports(n, p, set(mods)) for n, p in mods.items()}
    assert "agreeswarm.exits" in g["agreeswarm.cli"]
    assert "agreeswarm.engine.engine" in g["agreeswarm.engine.sim"]
    assert "agreeswarm.bus.kinds" in g["agreeswarm.bus.endpoint"]  # from . import kinds as K
    assert "agreeswarm.cli.launcher" in g["agreeswarm.cli.run"]  # inside cmd_run
    assert "agreeswarm.cli.parts" in g["agreeswarm.cli.module"]
    assert "agreeswarm.module_node.inbox" in g["agreeswarm.module_node.node"]
    toy = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(toy) == [["a", "b", "c"]]


def test_no_import_circles():
    mods = modules()
    graph = {n: imports(n, p, set(mods)) for n, p in mods.items()}
    found = circles(graph)
    described = ["; ".join(f"{a} -> {', '.join(sorted(graph[a] & set(c)))}" for a in c)
                 for c in found]
    assert not found, "import circles:\n" + "\n".join(described)
