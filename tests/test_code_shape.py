"""The code stays one a researcher reads in an afternoon: no function over 60 lines, in the
package and the two processes. (Files are split by meaning, not by size: there is no cap
on a file's length.)"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
FILES = sorted(p for d in ("agreeswarm", "world_server", "module_node")
               for p in (ROOT / d).rglob("*.py"))
MAX_FUNCTION = 60


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(ROOT)) for p in FILES])
def test_functions_stay_short(path):
    text = path.read_text()
    long = [(node.name, node.end_lineno - node.lineno + 1)
            for node in ast.walk(ast.parse(text))
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION]
    assert not long, f"{path.name}: functions over {MAX_FUNCTION} lines: {long}"


def test_every_subpackage_is_installed():
    """pyproject.toml lists each package by hand: a new one left out would be missing from
    a wheel (an editable install hides that)."""
    import tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])
    found = {".".join(init.parent.relative_to(ROOT).parts)
             for init in (ROOT / "agreeswarm").rglob("__init__.py")}
    found |= {"agreeswarm." + ".".join(init.parent.relative_to(ROOT).parts)  # installed under
              for d in ("world_server", "module_node")  # agreeswarm
              for init in (ROOT / d).rglob("__init__.py")}
    assert found <= listed, f"not in pyproject.toml's packages: {sorted(found - listed)}"
