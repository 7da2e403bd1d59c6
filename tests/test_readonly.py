"""Every command on a read-only install and home (a container started ``--read-only``, a
systemd service with ``ProtectSystem=strict``, the vcan VM's 9p mount): numba's cache
folder and the installed package are bind-mounted read-only in a private mount namespace,
and each command must work with its outputs on a writable path.

``run`` compiles the rig's cycle with nowhere to cache it, and must say so once. Whether a
compiled function may cache is decided in one place for all of them (``_jit.compile_model``
makes every dispatcher, the stop kernel's and the parallel batch's included, with the same
options), so one more line checks that every dispatcher it makes there has caching off,
without compiling any (a cold compile of the stop kernel and the batch cost 17.6 s of CPU
here: ``paper`` compiled them cold until now, which tested numba's own compiler twice more,
not our decision). ``sim``, ``sweep``, ``prototype`` and ``paper`` run as the warning tells the
user to: with ``NUMBA_CACHE_DIR`` naming a writable folder (this session's own cache), and
must then say nothing of it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import cabs_rig
from cabs_rig.model import _jit

PKG = Path(cabs_rig.__file__).resolve().parent
OLD = Path(__file__).resolve().parent / "data" / "recording-0.1.0-lockstep.mcap"


#: Every model module imported, every dispatcher made as ``compile_model`` makes them (none
#: compiled): how many there are, and how many of them would cache.
DISPATCHERS = """\
import importlib, json, pkgutil
import cabs_rig.model as model
from cabs_rig.model import _jit
for info in pkgutil.walk_packages(model.__path__, model.__name__ + "."):
    importlib.import_module(info.name)
_jit.compile_model()
made = [j.dispatcher for j in _jit._ALL] + [f.dispatcher for f in _jit._HOST.values()]
print(json.dumps([len(made), sum(type(d._cache).__name__ != "NullCache" for d in made)]))
"""


def _can_unshare() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount --make-rprivate / && mount -t tmpfs none /mnt"],
                       capture_output=True)
    return r.returncode == 0


pytestmark = pytest.mark.skipif(not _can_unshare(), reason="needs root and mount namespaces (unshare -m)")


def test_every_command_works_read_only(tmp_path):
    cache = tmp_path / "home" / ".cache"
    cache.mkdir(parents=True)
    out = tmp_path / "out"
    out.mkdir()
    py = sys.executable
    (tmp_path / "dispatchers.py").write_text(DISPATCHERS)
    ok, why = _jit.writable(_jit.CACHE_DIR)
    if not ok:
        pytest.skip(f"this session's numba cache {_jit.CACHE_DIR} is not writable ({why})")
    warm = f"NUMBA_CACHE_DIR={_jit.CACHE_DIR} "  # what the warning advises (see the docstring)
    commands = {
        "run": f"{py} -m cabs_rig.cli run --json -o {out}/run.mcap --set test.initial_speed_kmh=20 "
               f"loop.max_missed_streak=100000",
        "sim": f"{warm}{py} -m cabs_rig.cli sim --json",
        "sweep": f"{warm}{py} -m cabs_rig.cli sweep --param brakes.p1_ratio=3.0,3.5 --json",
        "prototype": f"{warm}{py} -m cabs_rig.cli prototype --duration 0.3",
        "replay": f"{py} -m cabs_rig.cli replay {OLD}",
        "info": f"{py} -m cabs_rig.cli info {OLD}",
        "plot": f"{py} -m cabs_rig.cli plot {OLD} -o {out}/plot.png",
        "export": f"{py} -m cabs_rig.cli export {OLD} -o {out}/frames.asc",
        "recover": f"{py} -m cabs_rig.cli recover {OLD} -o {out}/copy.mcap",
        "paper": f"{warm}{py} -m cabs_rig.cli paper --out {out}/paper",
        "dispatchers": f"{py} {tmp_path}/dispatchers.py",
        "runs": f"{py} -m cabs_rig.cli runs {out}",  # last: every file it lists is whole
    }
    lines = ["set -u", "mount --make-rprivate /",
             f"mount --bind {PKG} {PKG} && mount -o remount,bind,ro {PKG}",
             f"mount --bind {cache} {cache} && mount -o remount,bind,ro {cache}",
             f"touch {PKG}/probe 2>/dev/null && echo 'package folder writable' && exit 99",
             f"touch {cache}/probe 2>/dev/null && echo 'cache folder writable' && exit 99",
             f"cd {out}"]
    # one after the other: side by side, eleven processes on this 2-core machine starved the
    # other worker's wall-clock tests (a dashboard's 30 s start timed out); runs last
    lines += [f"{cmd} >{out}/{name}.out 2>{out}/{name}.err; echo {name} $? >> {out}/codes"
              for name, cmd in commands.items()]
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(HOME=str(tmp_path / "home"), XDG_CACHE_HOME=str(cache), PYTHONDONTWRITEBYTECODE="1")
    r = subprocess.run(["unshare", "-m", "sh", "-c", "\n".join(lines)], env=env, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    codes = dict(line.split() for line in (out / "codes").read_text().splitlines())
    for name in commands:
        err = (out / f"{name}.err").read_text()
        assert codes[name] == "0", f"{name}: {err}"
        assert "Traceback" not in err and "no locator available" not in err, f"{name}: {err}"
    # the commands that compile the model with nowhere to cache it say so, once
    for name in ("run", "dispatchers"):
        err = (out / f"{name}.err").read_text()
        assert err.count("is not writable") == 1 and "compiling the model without a cache" in err, f"{name}: {err}"
    made, caching = json.loads((out / "dispatchers.out").read_text())
    assert made >= 20 and caching == 0, (made, caching)  # every one of them, none caching
    # given a writable NUMBA_CACHE_DIR, and needing no compiled code (replay and the log tools: issue 24), not a word
    for name in ("sim", "sweep", "prototype", "paper", "replay", "info"):
        assert "is not writable" not in (out / f"{name}.err").read_text(), name
    assert not list(cache.iterdir())  # nothing could be (or was) written there
    assert (out / "run.mcap").stat().st_size > 10_000 and (out / "paper" / "findings.md").exists()
