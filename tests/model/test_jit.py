"""The host's model functions run as plain Python before the model is compiled (replay and
the log tools need no numba) and compiled after: the same bits either way (issue 24)."""

from __future__ import annotations

import numpy as np

from cabs_rig.model import _jit
from cabs_rig.model.kernel import profile_value, road_segment
from cabs_rig.model.lever_control import lever_control_step, new_control
from cabs_rig.model.readout import new_readout, readout_step
from cabs_rig.model.vehicle import vehicle_step


def _host_run(step):
    """A braking stop's host side through ``step(name, *args)``: every output, as floats."""
    r, c = new_readout(), new_control()
    lt, ln = np.array([0.0, 0.2, 3.0]), np.array([0.0, 460.0, 300.0])
    out, v, d, w, f = [], 16.7, 0.0, 55.0, 0.0
    for k in range(3000):
        t = k * 1e-3
        lever = step("profile", t, lt, ln, 3) if k % 2 else step("control", c, 2000.0, f, 1e-3, 0.5, 10.0, 600.0,
                                                                  20000.0)
        seg = step("segment", 0, t, v, np.array([0.0, 1.0]), np.array([-1.0, 8.0]), 2)
        f = 1500.0 + 300.0 * np.sin(t * 7.0)
        v, d, frac = step("vehicle", v, d, f, 180.0, 1e-3, 0.01)
        w = max(0.0, w - 0.02 - 0.01 * np.cos(t * 13.0))
        skid = step("readout", r, t, 1e-3 * frac, v, w, 0.3, 0.5, 0.003)
        out.extend([float(lever), float(seg), v, d, frac, float(skid)])
    return out + [float(x) for x in r] + [float(x) for x in c]


def test_plain_and_compiled_host_functions_agree_to_the_bit():
    fns = {"profile": profile_value, "control": lever_control_step, "segment": road_segment, "vehicle": vehicle_step,
           "readout": readout_step}
    plain = _host_run(lambda name, *a: fns[name].py_func(*a))
    _jit.compile_model()
    compiled = _host_run(lambda name, *a: (getattr(fns[name], "dispatcher", None) or fns[name])(*a))
    assert np.array_equal(np.array(plain), np.array(compiled), equal_nan=True)


def test_a_second_copy_of_the_same_sources_loads_the_first_ones_cache(tmp_path):
    """The model's cache does not depend on where the package is (a new clone, a new virtual
    environment, a reinstall): a second copy of the same sources loads what the first one
    compiled; an edited source compiles afresh."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    pkg = Path(_jit.__file__).resolve().parent.parent
    code = ("import json, sys\n"
            "from cabs_rig.model import _jit, lining\n"
            "mu = lining.kinetic_mu(150.0, 0.45, 0.2)\n"
            "d = lining.kinetic_mu  # the dispatcher, once compiled\n"
            "print(json.dumps([mu, sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values()),\n"
            "                  str(d._cache._cache_path)]))\n")

    def run(copy: str) -> list:
        root = tmp_path / copy
        if not root.exists():
            shutil.copytree(pkg, root / "cabs_rig", ignore=shutil.ignore_patterns("__pycache__", "data"))
            os.symlink(pkg / "data", root / "cabs_rig" / "data")
        env = {**os.environ, "PYTHONPATH": str(root), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
        env.pop("NUMBA_CACHE_LOCATOR_CLASSES", None)
        r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])

    first, second, again = run("a"), run("b"), run("a")
    assert (first[1], first[2]) == (0, 1)  # compiled
    assert (second[1], second[2]) == (1, 0) and second[0] == first[0]  # another folder: loaded
    assert (again[1], again[2]) == (1, 0)
    assert first[3] == second[3] == str(tmp_path / "cache" / "model")
    edited = tmp_path / "b" / "cabs_rig" / "model" / "lining.py"
    edited.write_text(edited.read_text() + "\n# an edit\n")
    assert run("b")[1:3] == [0, 1]  # the sources' hash changed: compiled afresh


def test_a_private_attribute_probe_neither_compiles_nor_imports_numba():
    """pytest's collection probes each object a test module imports (``_mock_name``); a model
    function answered by compiling the whole model (numba imported at every collection)."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from cabs_rig.model import _jit, lining\n"
            "assert getattr(lining.kinetic_mu, '_mock_name', None) is None\n"
            "assert not hasattr(lining.kinetic_mu, '_cache')\n"
            "print('numba' in sys.modules, _jit._COMPILED, lining.kinetic_mu.dispatcher)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["False", "False", "None"]
