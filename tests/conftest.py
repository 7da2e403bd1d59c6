"""Shared fixtures: the packaged config, the paper's studies (run once), the leak guard."""

from __future__ import annotations

import contextlib
import fcntl
import gc
import json
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from cabs_rig.can.mf4 import defer_asammdf

defer_asammdf()  # as the command line does: python-can without asammdf until a test writes MF4 (0.6 s a worker)
from can.interfaces import virtual  # noqa: E402 - after defer_asammdf
from hypothesis import settings  # noqa: E402

from cabs_rig import config  # noqa: E402

# This machine is shared and noisy: no per-example deadline (timing lives in tools/).
settings.register_profile("cabs-rig", deadline=None)
settings.load_profile("cabs-rig")

# A suite started in the background of a script (``pytest ... &``, nohup) has SIGINT ignored,
# and every child inherits that across exec: the tests that stop a ``campaign --dashboard-hold``
# or a ``view`` with SIGINT then waited out their 30 and 60 s timeouts and failed. Python's
# own handler here, as in a foreground start, gives the children the default again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The collector's full passes: a worker holds about 420k long-lived objects (the imports), and
# the recordings and tables the tests read make enough survivors that Python's default
# thresholds ran a full pass 33-46 times a worker, about 0.3 s each (22 s of the suite's CPU,
# measured with gc.callbacks). A full pass at most every 100 middle ones instead: cycles are
# freed later (a test that needs them gone calls gc.collect itself).
gc.set_threshold(700, 10, 100)


def pytest_collection_finish(session: pytest.Session) -> None:
    """What collection made (every test module, and what they import: most of a worker's
    heap) is frozen out of the collector's reach: a full pass, automatic or the product's own
    before a wall-clock run, a replay or doctor's sample (0.6 s each in a worker), then walks
    only what the tests made since. What is frozen is never collected: the imports, which live
    as long as the worker."""
    gc.collect()
    gc.freeze()

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


@contextlib.contextmanager
def made_once(tmp_path_factory: pytest.TempPathFactory, name: str) -> Iterator[tuple[Path, bool]]:
    """``(folder, make)``: a folder the session's workers share (``pytest -n``: each worker is
    a process with its own session fixtures), made by the first that asks, under a lock:
    ``make`` is true for it (it fills the folder inside the ``with``), false for the others,
    who wait for it and then only read. One that fails leaves nothing the next would trust."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # pytest-N/, above every worker's popen-gwK/
    folder, done = root / f"shared-{name}", root / f"shared-{name}.done"
    with open(root / f"shared-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if done.exists():
            yield folder, False
            return
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir()
        yield folder, True
        done.touch()


@pytest.fixture(scope="session")
def base() -> config.Config:
    return config.load(None)


@pytest.fixture(scope="session")
def fast(base: config.Config) -> config.Config:
    """A shorter stop (30 km/h) for the loop's tests."""
    return config.apply_sets(base, ["test.initial_speed_kmh=30"])


@pytest.fixture(scope="session")
def clean_run(fast: config.Config):
    """The 30 km/h stop in lockstep, host and embedded prototype on a fake clock: the
    reference that fault, fuzz and pacing runs are compared with."""
    from nodes import Tap, lockstep

    res, _ = lockstep(fast, recorder=Tap())  # the frames too (the firmware's run is compared with them)
    assert res.exit_code == 0
    return res


@pytest.fixture(scope="session")
def clean(clean_run) -> dict:
    return clean_run.summary


@pytest.fixture(scope="session")
def stop_20kmh(fast: config.Config, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20 km/h stop recorded in lockstep (host and embedded prototype on a fake clock), every
    channel as ``cabs-rig run`` records it: one file a session (:func:`made_once`), only read
    (the API, the MF4 export and the Foxglove layout tests)."""
    from lockstep_recording import record_lockstep

    with made_once(tmp_path_factory, "stop-20kmh") as (folder, make):
        if make:
            record_lockstep(folder / "stop.mcap", config.apply_sets(fast, ["test.initial_speed_kmh=20"]))
    return folder / "stop.mcap"


@pytest.fixture(scope="session")
def firmware_so(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The rig firmware's host build (firmware/, compiled with cc), once a session."""
    from cabs_rig.firmware import build, find_source

    with made_once(tmp_path_factory, "firmware") as (folder, make):
        if make:
            build(find_source(ROOT / "firmware"), folder / "librig_node.so")
    return str(folder / "librig_node.so")


@pytest.fixture(params=["python", "c"])
def rig_node(request: pytest.FixtureRequest) -> str | None:
    """The rig's protocol side under test: the Python prototype's own (None) or the compiled
    reference firmware's (the path of its host build, for ``firmware=``)."""
    return None if request.param == "python" else str(request.getfixturevalue("firmware_so"))


@pytest.fixture
def firmware_of(request: pytest.FixtureRequest):
    """``firmware_of(node)``: None for "python", the firmware's host build for "c" (built on
    first use), for tests that run only some of their cases against the compiled node."""
    def of(node: str) -> str | None:
        return None if node == "python" else str(request.getfixturevalue("firmware_so"))

    return of


@pytest.fixture(scope="session")
def studies(base: config.Config):
    from cabs_rig.sim.findings import run_studies  # imported here: collection stays light (the vcan VM)

    return run_studies(base)


class SharedDask:
    """The session's one Dask cluster (``DaskEngine("local:2")``: the authenticated local cluster
    that ``--dask local:N`` starts), made when a test first asks for it and closed right after
    the last test that uses it (:func:`pytest_runtest_teardown`), then checked gone."""

    engine: Any = None
    last_user: str | None = None

    @classmethod
    def worker_pids(cls) -> set[int]:
        """The cluster's worker processes now (a killed one's replacement included)."""
        if cls.engine is None:
            return set()
        return set(cls.engine.client.run(os.getpid).values())

    @classmethod
    def close(cls) -> None:
        if cls.engine is None:
            return
        engine, cls.engine = cls.engine, None
        pids = set(engine.client.run(os.getpid).values())
        engine.close()
        deadline = time.monotonic() + 30
        while pids & child_pids() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not pids & child_pids(), f"the shared Dask cluster's workers outlived it: {pids & child_pids()}"


@pytest.fixture(scope="session")
def dask_engine() -> Iterator[Any]:
    """The session's Dask cluster (see :class:`SharedDask`); a test that kills one of its
    workers must wait for the replacement (``client.wait_for_workers``) before it ends."""
    pytest.importorskip("distributed")
    pytest.importorskip("cryptography")
    from cabs_rig.sim.engine import DaskEngine

    SharedDask.engine = DaskEngine("local:2")
    yield SharedDask.engine
    SharedDask.close()


#: The files that hold the longest tests (5-22 s each, measured with ``--durations``), run
#: first: on two workers a long test taken last leaves the other worker idle as long.
LONG_FIRST = ("test_readonly.py", "test_newcomer.py", "test_dashboard.py", "test_studies.py",
              "test_dashboard_browser.py", "model/test_jit.py", "test_report.py", "test_lost.py", "test_campaign.py")


@pytest.hookimpl(trylast=True)  # after -k and -m have deselected
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """:data:`LONG_FIRST`'s files first, in that order (every file's tests together and in
    order: its module fixtures are made once), the other files as collected; then the shared
    Dask cluster's last user is known."""
    def rank(item: pytest.Item) -> int:
        path = item.path.as_posix()
        return next((i for i, name in enumerate(LONG_FIRST) if path.endswith("/tests/" + name)), len(LONG_FIRST))

    items.sort(key=rank)  # stable
    users = [it.nodeid for it in items if "dask_engine" in getattr(it, "fixturenames", ())]
    SharedDask.last_user = users[-1] if users else None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    try:
        return (yield)
    finally:
        if item.nodeid == SharedDask.last_user:
            SharedDask.close()  # no later test needs its processes and threads


@pytest.fixture(scope="session")
def paper_out(studies, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``cabs-rig paper --out FOLDER`` once a session (:func:`made_once`; on the session's
    studies): the folder, read by the tests of its figures and findings and of its option's
    spelling."""
    from cabs_rig.cli import main
    from cabs_rig.sim import findings

    with made_once(tmp_path_factory, "paper") as (folder, make):
        if make:
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(findings, "run_studies", lambda base: studies)
                assert main(["paper", "--out", str(folder / "out")]) == 0
    return folder / "out"


def child_pids() -> set[int]:
    """Processes whose parent is this one (zombies too: a child not reaped is a leak).

    Read from each of this process's threads' ``/proc/self/task/TID/children`` (the kernel's own
    list, zombies included): a few files, where scanning every process's ``stat`` on this shared
    machine costs milliseconds twice a test. Without that file (a kernel built without
    ``CONFIG_PROC_CHILDREN``), the scan."""
    try:
        out = set()
        for tid in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{tid}/children", "rb") as f:
                    out.update(int(pid) for pid in f.read().split())
            except FileNotFoundError:
                if os.path.exists(f"/proc/self/task/{tid}"):
                    raise  # the file itself is missing: no such support
        return out
    except FileNotFoundError:
        pass
    me = os.getpid()
    out = set()
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses
        fields = stat[stat.rfind(b")") + 2:].split()
        if int(fields[1]) == me:
            out.add(int(entry))
    return out


def _mp_helper(pid: int) -> bool:
    """multiprocessing's resource tracker or forkserver: started once, they live for the process."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return True  # already gone
    return b"resource_tracker" in cmd or b"forkserver" in cmd


@pytest.fixture(autouse=True)
def no_leaks(request: pytest.FixtureRequest) -> Iterator[None]:
    """Fail a test that leaves a virtual CAN bus open, a thread running or a child process
    unreaped (numba's pool threads are not Python threads).

    python-can keeps every open virtual bus in ``virtual.channels`` until ``shutdown()``
    (its own test suite checks the same). A test marked ``dask_threads`` may leave Dask's
    own daemon threads (its offload pool lives for the process); its cluster's processes
    must still be gone.
    """
    threads_before = set(threading.enumerate())
    with virtual.channels_lock:
        channels_before = {k: len(v) for k, v in virtual.channels.items()}
    children_before = child_pids()
    yield
    with virtual.channels_lock:
        channels_after = {k: len(v) for k, v in virtual.channels.items()}
    new_threads = [t for t in threading.enumerate() if t not in threads_before]
    for t in new_threads:
        t.join(timeout=1.0)  # one that is just finishing is not a leak
    leaked_threads = [t for t in new_threads if t.is_alive()]
    leaked_children = child_pids() - children_before
    assert channels_after == channels_before, f"virtual CAN bus left open: {channels_after}"
    if request.node.get_closest_marker("dask_threads") is not None:
        leaked_threads = [t for t in leaked_threads if not t.daemon]
        leaked_children = {pid for pid in leaked_children if not _mp_helper(pid)} - SharedDask.worker_pids()
    elif leaked_children:  # the session cluster's workers are the session's (a late replacement too)
        leaked_children -= SharedDask.worker_pids()
    assert not leaked_threads, f"thread left running: {leaked_threads}"
    assert not leaked_children, f"child processes left: {sorted(leaked_children)}"



#: The small campaign the report and provenance tests share (two dry stops, one wet).
REPORT_PLAN = """\
campaign: report check
unit: {system: cabs, serial: SN7, operator: tester}
defaults: {initial_speed_kmh: 30, lever_force_n: 460, road: dry}
sections:
  - name: dry
    criteria: {no_lock_above_kmh: 15, adhesion_utilisation_min: 0.9}
    repeat: 2
    stop: {}
  - name: wet
    criteria: {peak_skid_max: 0.3}
    stops: [{road: wet}]
"""


@pytest.fixture(scope="session")
def bus_campaign(tmp_path_factory):
    """REPORT_PLAN on the embedded prototype (fast pace, fake clock): one folder a session
    (:func:`made_once`), read by the report and provenance tests (who tamper with copies of
    it); the campaign as ``Campaign.open`` reads it back, on every worker alike."""
    import io

    from cabs_rig.campaign.plan import load_plan
    from cabs_rig.campaign.runner import Campaign, run_campaign
    from cabs_rig.hil.scheduler import FakeClock
    from nodes import bus_args

    with made_once(tmp_path_factory, "bus-campaign") as (tmp, make):
        if make:
            (tmp / "plan.yaml").write_text(REPORT_PLAN)
            run_campaign(load_plan(tmp / "plan.yaml"), tmp / "c", mode="embedded", bus_args=bus_args(),
                         clock=FakeClock(), pace="fast", out=io.StringIO())
    return Campaign.open(tmp / "c")


@pytest.fixture(autouse=True)
def preflight_says_yes(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """The one-second preflight before a real interface is armed measures this machine, which
    is shared and would refuse now and then (exit 2): in-process tests get a "yes" (and save the
    second). tests/test_doctor.py injects its own verdicts and checks the real one on a fake
    clock; a test marked ``real_preflight`` keeps the real one."""
    if request.node.get_closest_marker("real_preflight"):
        return
    import cabs_rig.hil.doctor as doctor

    monkeypatch.setattr(doctor, "short_preflight",
                        lambda cfg, seconds=1.0: doctor.Short("yes", "injected by tests/conftest.py", []))


@pytest.fixture(scope="session")
def r78_offline(tmp_path_factory):
    """The shipped r78_abs plan offline (``cabs-rig campaign r78_abs --offline --json``), run
    once a session (:func:`made_once`): its folder, exit code, stdout and stderr. Read by the
    threshold test and the shipped plan's PDF test (issue 21)."""
    import io
    from types import SimpleNamespace

    from cabs_rig.cli import main

    with made_once(tmp_path_factory, "r78-offline") as (tmp, make):
        if make:
            out, err = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main(["campaign", "r78_abs", "--offline", "-o", str(tmp / "c"), "--json"])
            (tmp / "result.json").write_text(json.dumps({"code": code, "out": out.getvalue(), "err": err.getvalue()}))
    said = json.loads((tmp / "result.json").read_text())
    return SimpleNamespace(folder=tmp / "c", **said)
