"""The package's imports go only down its layers, and form no circle: each file can be
read knowing only what it imports, and what lies below it. The graph is built from the
sources: every import, also those inside a function, and every module named in a string
(a ``python -m`` command line, the subcommands' modules, the zygote's entry), so a
circle or an upward tie that Python tolerates at run time, or that a subprocess hides,
fails here."""
import ast
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).parent.parent
# where each installed package's files are (pyproject.toml's package-dir)
PACKAGES = {"agreeswarm": ROOT / "agreeswarm", "agreeswarm.world_server": ROOT / "world_server",
            "agreeswarm.module_node": ROOT / "module_node"}
# The layers, lowest first: a module imports its own layer's and those below, never above.
# version, exits and args are leaves (they import nothing of the package): every layer
# reads them. ``agreeswarm`` alone is the package's face (RunConfig, simulate), the
# engine's. A string that names a module (``-m agreeswarm.cli.world``, ``module:function``)
# ties its holder to it as an import does.
LAYERS = [
    ("leaves", ["agreeswarm.version", "agreeswarm.exits", "agreeswarm.args"]),
    ("rules", ["agreeswarm.rules"]),
    ("wire", ["agreeswarm.bus"]),
    ("files", ["agreeswarm.files"]),
    ("engine", ["agreeswarm.engine", "agreeswarm"]),
    ("processes", ["agreeswarm.world_server", "agreeswarm.module_node"]),
    ("swarm", ["agreeswarm.swarm"]),
    ("cli", ["agreeswarm.cli"]),
]
# a whole string that names a module, or a module's name (an entry point's)
NAMED = re.compile(r"^(agreeswarm(?:\.\w+)+)(?::(\w+))?$")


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
    """The modules of ``known`` that module ``name`` imports, or names in a string."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = NAMED.match(node.value)
            targets = [m.group(1)] if m else []
        elif isinstance(node, ast.Import):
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


def layer_of(name: str) -> int | None:
    """The index in LAYERS of module ``name``: its longest listed prefix (``agreeswarm``,
    the face, only itself); None for a module no layer holds."""
    best = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if (name == p or (p != "agreeswarm" and name.startswith(p + "."))) and \
                    (best is None or len(p) > len(best[1])):
                best = (i, p)
    return None if best is None else best[0]


def upward(graph: dict[str, set[str]]) -> list[str]:
    """Every import that climbs: "a (layer) -> b (layer)"."""
    return [f"{a} ({LAYERS[layer_of(a)][0]}) -> {b} ({LAYERS[layer_of(b)][0]})"
            for a in sorted(graph) for b in sorted(graph[a]) if layer_of(b) > layer_of(a)]


def named_in_strings(path: Path) -> list[tuple[str, str | None]]:
    """(module, name) for every whole string of ``path`` that names one."""
    return [(m.group(1), m.group(2)) for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)
            for m in [NAMED.match(node.value)] if m]


def run_with_m(path: Path) -> list[str]:
    """The modules that ``path``'s command lines run: the string after a "-m" in a list."""
    return [b.value for node in ast.walk(ast.parse(path.read_text()))
            if isinstance(node, ast.List)
            for a, b in zip(node.elts, node.elts[1:])
            if isinstance(a, ast.Constant) and a.value == "-m" and isinstance(b, ast.Constant)
            and isinstance(b.value, str) and NAMED.match(b.value)]


def entry_points() -> list[str]:
    """pyproject.toml's ``module:function`` strings: the scripts and entry points."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [*project["scripts"].values(),
            *(v for group in project["entry-points"].values() for v in group.values())]


def defines(path: Path, name: str) -> bool:
    """Module ``path`` binds ``name`` at its top (a def, a class, an assignment, an import)."""
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and node.name == name:
            return True
        if isinstance(node, (ast.Import, ast.ImportFrom)) and \
                name in {(a.asname or a.name).split(".")[0] for a in node.names}:
            return True
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and name in {
                t.id for t in (node.targets if isinstance(node, ast.Assign) else [node.target])
                if isinstance(t, ast.Name)}:
            return True
    return False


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
    inside functions, `from package import module`, and modules named in strings), and
    the checks below find what they must."""
    mods = modules()
    g = {n: imports(n, p, set(mods)) for n, p in mods.items()}
    assert "agreeswarm.exits" in g["agreeswarm.cli"]
    assert "agreeswarm.engine.engine" in g["agreeswarm.engine.sim"]
    assert "agreeswarm.bus.kinds" in g["agreeswarm.bus.endpoint"]  # from . import kinds as K
    assert "agreeswarm.cli.launcher" in g["agreeswarm.cli.run"]  # inside cmd_run
    assert "agreeswarm.world_server.server" in g["agreeswarm.cli.parts"]  # inside cmd_world
    assert "agreeswarm.cli.parts" in g["agreeswarm.cli.module"]
    assert "agreeswarm.module_node.inbox" in g["agreeswarm.module_node.node"]
    assert "agreeswarm.cli.world" in g["agreeswarm.cli.launcher"]  # -m agreeswarm.cli.world
    assert "agreeswarm.cli.router" in g["agreeswarm.cli.hosts"]  # -m agreeswarm.cli.router
    assert "agreeswarm.cli.run" in g["agreeswarm.cli.experiments.scaling"]  # swarm run
    assert "agreeswarm.cli.watch.command" in g["agreeswarm.cli"]  # SUBCOMMAND_MODULES
    toy = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert circles(toy) == [["a", "b", "c"]]
    climb = {"agreeswarm.rules.lattice": {"agreeswarm.cli.parts"}, "agreeswarm.cli.parts":
             {"agreeswarm.rules.lattice", "agreeswarm.exits"}, "agreeswarm.exits": set()}
    assert upward(climb) == ["agreeswarm.rules.lattice (rules) -> agreeswarm.cli.parts (cli)"]
    assert layer_of("agreeswarm") == layer_of("agreeswarm.engine.sim")
    assert layer_of("agreeswarm.new_flat_file") is None


def test_no_import_circles():
    mods = modules()
    graph = {n: imports(n, p, set(mods)) for n, p in mods.items()}
    found = circles(graph)
    described = ["; ".join(f"{a} -> {', '.join(sorted(graph[a] & set(c)))}" for a in c)
                 for c in found]
    assert not found, "import circles:\n" + "\n".join(described)


def test_every_module_has_a_layer():
    """A new file goes into a layer's folder: agreeswarm/'s top holds the face and the
    leaves alone."""
    homeless = sorted(n for n in modules() if layer_of(n) is None)
    assert not homeless, f"in no layer of LAYERS (put each in a layer's folder): {homeless}"


def test_imports_go_only_down_the_layers():
    mods = modules()
    graph = {n: imports(n, p, set(mods)) for n, p in mods.items()}
    climbs = upward(graph)
    assert not climbs, "imports that run back up a layer:\n" + "\n".join(climbs)


def test_every_module_named_in_a_string_is_there():
    """The modules that strings name (``-m`` command lines, entry points, the subcommands)
    exist, in the package, its tests and benchmarks: a move that left one behind would
    fail only when that process starts. (This file's own toy names are not looked at.)"""
    known = modules()
    where = [p for d in ("agreeswarm", "world_server", "module_node", "tests", "benchmarks",
                         "examples") for p in (ROOT / d).rglob("*.py")
             if p != Path(__file__)]
    named = [(p, m, f) for p in where for m, f in named_in_strings(p)]
    named += [(ROOT / "pyproject.toml", *NAMED.match(e).groups()) for e in entry_points()]
    missing = [f"{p.relative_to(ROOT)}: {m}" + (f":{f}" if f else "") for p, m, f in named
               if m not in known or (f and not defines(known[m], f))]
    # python -m PACKAGE runs its __main__
    missing += [f"{p.relative_to(ROOT)}: -m {m}" for p in where for m in run_with_m(p)
                if known.get(m, Path()).name == "__init__.py" and f"{m}.__main__" not in known]
    assert len(entry_points()) >= 2 and not missing, f"named, not there: {missing}"


def test_every_import_of_the_package_is_there():
    """Every ``import agreeswarm...`` and ``from agreeswarm... import`` in the package, its
    tests, benchmarks and examples names a module that exists: a stale one (a file a merge
    left behind, say) would fail only when it runs."""
    known = modules()
    stale = []
    for d in ("agreeswarm", "world_server", "module_node", "tests", "benchmarks", "examples"):
        for p in (ROOT / d).rglob("*.py"):
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    names = [node.module]
                else:
                    continue
                stale += [f"{p.relative_to(ROOT)}: {n}" for n in names
                          if n.split(".")[0] == "agreeswarm" and n not in known]
    assert not stale, f"imports of modules that are not there: {stale}"


def test_every_file_the_docs_name_is_there():
    """The README, MODEL.md and docs/ name source files by their paths (a move that left
    one behind would send a reader nowhere)."""
    texts = [ROOT / "README.md", ROOT / "MODEL.md", *(ROOT / "docs").glob("*.md")]
    path = re.compile(r"(?:agreeswarm|world_server|module_node|benchmarks|tests)/[\w/]+\.py")
    missing = sorted({f"{t.relative_to(ROOT)}: {m}" for t in texts
                      for m in path.findall(t.read_text()) if not (ROOT / m).exists()})
    assert not missing, f"named in the docs, not there: {missing}"


def test_the_wire_loads_without_numba_or_the_engine():
    """zenoh-cli's decoder (the entry point agreeswarm.bus:zenoh_cli_decoder) and every
    process that needs only the wire load no Numba: the package's face imports its
    names when first asked for."""
    import subprocess
    import sys
    code = ("import sys, agreeswarm.bus; "
            "print(sorted(m for m in ('numba', 'agreeswarm.engine', 'agreeswarm.rules.config') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]", out
    face = subprocess.run([sys.executable, "-c", "from agreeswarm import CONDITIONS, RunConfig, "
                           "simulate, load_run, RunResult, ConfigError; print(CONDITIONS[0])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    assert face == "dgaps"


def test_the_command_line_parses_and_refuses_without_numba_or_the_engine():
    """Every parser of the command line, RunConfig, the scheme table, and a bad argument's
    refusal load no Numba (nor the engine, a process's code, Zenoh or matplotlib): a
    process started for a usage error or --help exits in a fraction of a second. Nor
    does swarm run's launcher, which runs no rule itself."""
    import subprocess
    import sys
    heavy = ("numba", "agreeswarm.engine.engine", "agreeswarm.rules.agreement",
             "agreeswarm.rules.exchange", "agreeswarm.world_server.server",
             "agreeswarm.module_node.node", "zenoh", "matplotlib")
    code = ("import contextlib, io, sys\n"
            "from agreeswarm.rules.config import RunConfig\n"
            "from agreeswarm.rules import schemes\n"
            "from agreeswarm.cli import build_parser, launcher, main\n"
            "RunConfig(); schemes.names(); schemes.scheme('flood'); build_parser()\n"
            "codes = []\n"
            "for argv in sys.argv[1:]:\n"
            "    with contextlib.redirect_stdout(io.StringIO()), "
            "contextlib.redirect_stderr(io.StringIO()):\n"
            "        try:\n"
            "            codes.append(main(argv.split()))\n"
            "        except SystemExit as e:\n"
            "            codes.append(e.code)\n"
            f"print(codes, sorted(m for m in {heavy!r} if m in sys.modules))")
    bad = ["run --bogus", "run --help", "--help", "sim --help", "world --help",
           "reproduce --help", "eval --help", "render --help", "watch --help",
           "run --modules 7", "run --listen nowhere", "world --connect tcp/127.0.0.1:1 "
           "--listen tcp/127.0.0.1:2", "module --id -1", "sim --episodes 0"]
    out = subprocess.run([sys.executable, "-c", code, *bad], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == f"{[2, 0, 0, 0, 0, 0, 0, 0, 0, 2, 2, 2, 2, 2]} []", out
    # the scheme table still hands a module its exchange's class, imported when asked
    from agreeswarm.rules import exchange, schemes
    assert schemes.scheme("flood").fam.protocol is exchange.Flood
    assert schemes.scheme("pairwise").fam.protocol is exchange.Rounds
