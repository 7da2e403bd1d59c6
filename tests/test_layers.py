"""The import rules of the README's layer table, checked on the source: what each package
may import of cabs-rig (imports inside functions included), and that the light commands
stay light."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "src" / "cabs_rig"

#: package (or top-level module) -> the cabs_rig packages and modules it may import
ALLOWED: dict[str, set[str]] = {
    "contract": set(),
    "errors": {"contract"},
    # the child processes' helpers (spawn, CPU affinity, the wire's framing, finalizers): nothing of cabs-rig
    "children": set(),
    "model": {"contract", "model"},
    "config": {"config", "contract", "errors"},
    "params": {"config", "model", "contract"},
    "summary": {"config", "params", "contract"},
    "outputs": {"errors"},
    "can": {"can", "contract", "errors"},
    "recording": {"recording", "can", "contract", "errors", "children"},
    "sim": {"sim", "model", "config", "params", "summary", "contract", "errors", "outputs"},
    "hil": {"hil", "model", "can", "config", "params", "summary", "contract", "errors"},
    "logtools": {"logtools", "recording", "can", "config", "contract", "errors", "outputs", "model.lock"},
    "campaign": {"campaign", "sim", "hil", "model", "config", "params", "summary", "can", "recording", "logtools",
                 "contract", "errors", "outputs", "children", "__init__"},
    "dashboard": {"dashboard", "recording", "logtools", "contract", "errors", "children"},
    # generates the firmware's codec from the DBC and builds its host library (firmware/)
    "firmware": {"can", "contract", "errors"},
    "commands": {"*"},
    "cli": {"commands", "contract", "errors", "__init__", "can.mf4"},
    "__main__": {"cli"},
    "__init__": {"api"},
    # the public Python API: reading (recording, logtools, campaign folders) and simulating (sim)
    "api": {"logtools", "recording", "sim", "config", "contract", "errors"},
    "results": {"results", "api", "logtools", "recording", "config", "contract", "errors", "outputs",
                "campaign.provenance"},
}
#: modules allowed more than their package: replay re-runs the host and the model
EXTRA: dict[str, set[str]] = {
    "logtools.replay": {"hil", "sim", "model", "params"},
    # playback keeps its own deadlines on the loop's clock (the Clock protocol)
    "logtools.player": {"hil.scheduler"},
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__" and len(parts) > 1:
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """The cabs_rig modules ``path`` imports, as dotted names below ``cabs_rig``."""
    tree = ast.parse(path.read_text())
    me = _module_name(path).split(".")
    package = me if path.name == "__init__.py" else me[:-1]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("cabs_rig."):
                    out.add(a.name[len("cabs_rig."):])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1] if node.level > 1 else package
                mod = ".".join([*base, *(node.module.split(".") if node.module else [])])
            elif node.module and (node.module == "cabs_rig" or node.module.startswith("cabs_rig.")):
                mod = node.module[len("cabs_rig."):] if node.module != "cabs_rig" else ""
            else:
                continue
            if mod:
                out.add(mod)
            else:  # from cabs_rig import x: x is a module or a name of the package
                out.update(a.name for a in node.names)
    return out


def _allowed(module: str, target: str) -> bool:
    top = module.split(".")[0]
    rules = ALLOWED[top] | EXTRA.get(module, set())
    if "*" in rules:
        return True
    if target == "__version__":
        return True
    return any(target == r or target.startswith(r + ".") for r in rules)


FILES = sorted(SRC.rglob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=[_module_name(p) for p in FILES])
def test_each_module_imports_only_what_its_layer_may(path):
    module = _module_name(path)
    assert module.split(".")[0] in ALLOWED, f"{module}: a package the layer table does not know"
    bad = sorted(t for t in _imports(path) if not _allowed(module, t))
    assert not bad, f"{module} imports {bad}"


def test_model_imports_nothing_of_the_edges():
    for path in (SRC / "model").glob("*.py"):
        for t in _imports(path):
            assert not t.startswith(("can", "recording", "hil", "sim", "logtools", "config")), (path.name, t)


#: What reading a recording must not import (issue 24): python-can (whose package imports
#: asammdf), cantools (whose package imports python-can), numba, matplotlib.
HEAVY = ("can", "cantools", "asammdf", "numba", "matplotlib")


def test_reading_a_recording_imports_neither_can_cantools_asammdf_numba_nor_matplotlib(tmp_path):
    """info, runs and replay (the host re-run from /host/input, the codec from the recorded
    DBC) in one process: none of the heavy packages gets imported."""
    rec = Path(__file__).resolve().parent / "data" / "recording-0.2.0-premove.mcap"
    code = ("import contextlib, io, json, sys\n"
            "from cabs_rig import cli\n"
            "codes = []\n"
            f"for argv in (['info', {str(rec)!r}], ['runs', {str(rec.parent)!r}],\n"
            f"             ['replay', {str(rec)!r}, '--json']):\n"
            "    with contextlib.redirect_stdout(io.StringIO()):\n"
            "        codes.append(cli.main(argv))\n"
            f"print(json.dumps([codes, [m for m in {HEAVY!r} if m in sys.modules]]))\n")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}  # a cold codec-plan cache: built (cantools), then used
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert [codes for codes, _ in runs] == [[0, 0, 0], [0, 0, 0]], out.stderr[-2000:]
    assert "cantools" in runs[0][1]  # the first reader of this DBC parsed it
    assert runs[1][1] == [], runs[1][1]  # every later one: the cached plan
    assert list((tmp_path / "cabs-rig" / "codec").glob("plan*.json"))


def test_reading_a_recording_imports_no_numba():
    code = ("import sys; import cabs_rig.logtools.summary, cabs_rig.logtools.source, cabs_rig.contract; "
            "print('numba' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"], out


def test_the_reading_api_imports_no_numba():
    code = ("import sys, cabs_rig; cabs_rig.open_recording, cabs_rig.load_campaign; import cabs_rig.results.db; "
            "print('numba' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"], out


def _strings_in_code(path: Path) -> list[str]:
    """Every string constant of ``path`` but the docstrings."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    return [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and id(n) not in docs]


def test_the_recording_names_nothing_of_the_dashboard():
    """Issue 23: the arrow points one way. No module of recording/ imports dashboard/ (not
    even inside a function), nor names it in a string (an importlib edge in disguise): the
    dashboard's feed is one of the writer's sinks, named by the dashboard itself."""
    for path in (SRC / "recording").glob("*.py"):
        assert not [t for t in _imports(path) if t.split(".")[0] == "dashboard"], path.name
        assert not [t for t in _strings_in_code(path) if "cabs_rig.dashboard" in t], path.name
    assert "dashboard" not in ALLOWED["recording"] and not any(
        m.startswith("recording") and any(t.startswith("dashboard") for t in ts) for m, ts in EXTRA.items())
