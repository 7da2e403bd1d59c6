"""Run a campaign end to end: offline, on the embedded prototype, or on the rig.

The campaign folder holds ``campaign.json`` (the plan and its hash, the unit, every stop's
status, conditions, recording, metrics and verdicts; rewritten atomically after every
stop, so a crash loses at most the stop under way) and ``stops/``: each stop's trace
(``NN-name.npz``, what its metrics were read from) and, on a bus, its MCAP recording.
``--resume`` checks the plan's hash and goes on at the first stop not done; a stop that
was interrupted is run again (a new recording beside the old), never counted.

Safe to kill and to share:

- A campaign holds an exclusive lock (``flock``) on ``.campaign.lock`` in its folder for as
  long as it runs; a second one is refused (exit 2) naming who holds it.
- Each attempt at a stop is written to ``campaign.json`` (``running``, with its recording's
  and trace's names) before the stop is armed; a session that was killed leaves it
  ``running``, and the next load lists it ``aborted`` with its file kept and named. Every
  session records its process, ``ended`` and its exit code (a killed one: ``aborted``).
- ``campaign.json`` is written to a unique temporary file (``O_EXCL``: never through a
  symlink) in the folder, fsynced, renamed over the old one, and the folder fsynced; it is
  checked against ``data/campaign.schema.json`` on every load (a wrong shape: exit 2).
- A stop whose recording was lost (the writer died, the disk filled, the file vanished)
  is ``recording_lost``: not done, its verdicts not measured, run again on resume; the
  campaign ends with exit 10.

Before a bus campaign the plan runs offline (the prediction, shown beside the measurement
in the report); on a real interface a stop whose prediction passes a rig limit (wheel
speed, lever force, pressure, temperature) refuses the plan before anything moves.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import signal
import socket
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from cabs_rig import __version__
from cabs_rig.campaign.calibration import calibration_rows, check_before_arming
from cabs_rig.campaign.criteria import PASSING, campaign_summary, relative_verdicts, verdicts
from cabs_rig.campaign.metrics import metrics
from cabs_rig.campaign.offline import OfflineRig, Outcome
from cabs_rig.campaign.options import CampaignOptions
from cabs_rig.campaign.plan import Plan, Stop, same_system
from cabs_rig.campaign.provenance import (
    add_deviation,
    campaign_provenance,
    check_resume,
    declared_source,
    effective_pace,
    new_chain,
    seal_stop,
    session_fields,
)
from cabs_rig.config import resolved as config_rows
from cabs_rig.contract import Reason
from cabs_rig.errors import EnvironmentFault, Interrupted, RigError, UsageError, is_environment, signals_deferred
from cabs_rig.hil.options import SessionOptions

__all__ = ["CAMPAIGN_FILE", "Campaign", "CampaignOptions", "limit_problems", "predict", "run_campaign"]

CAMPAIGN_FILE = "campaign.json"
LOCK_FILE = ".campaign.lock"  # hidden: no record of the campaign (verify skips it)
SCHEMA_NAME = "campaign.schema.json"
FORMAT = 1
KMH = 1 / 3.6
TMP_PREFIX = ".campaign.json."
#: a stop's status, and the attempts' (``running`` while under way, ``aborted``: its session was killed)
STATUSES = ("pending", "done", "failed", "interrupted", "recording_lost")


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``path`` so that a crash leaves the old file or the new one, never half.

    The new text goes to a temporary file of a unique name in the same folder (created
    with ``O_EXCL``, so a symlink planted at a guessable name is never followed), is
    fsynced, renamed over ``path``, and the folder is fsynced (the rename itself durable).
    Raises :class:`EnvironmentFault` (exit 11) when the disk or the folder refuses it."""
    from cabs_rig.recording.channels import json_ready

    text = json.dumps(json_ready(data), indent=1, allow_nan=False) + "\n"  # strict JSON
    tmp = None
    try:
        fd, name = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=".tmp", dir=path.parent)
        tmp = Path(name)
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        tmp = None
        _fsync_folder(path.parent)
    except OSError as err:
        if is_environment(err):
            raise EnvironmentFault.of(err, path) from err
        raise
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                tmp.unlink()


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def check_shape(data: Any, where: str) -> None:
    """Check a ``campaign.json`` against ``data/campaign.schema.json``; raises
    :class:`UsageError` (exit 2) in one line naming the first place that is wrong."""
    import jsonschema

    from cabs_rig.config import default_config_path

    schema = json.loads((default_config_path().parent / SCHEMA_NAME).read_text())
    err = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(data))
    if err is not None:
        at = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err.absolute_path) or " (top level)"
        raise UsageError(f"{where}: {CAMPAIGN_FILE} has the wrong shape at {at.lstrip('.')}: {err.message[:200]}")


class FolderLock:
    """An exclusive ``flock`` on a campaign folder's ``campaign.lock``, held until
    :meth:`release` (or the process ends: the kernel drops it, even after SIGKILL). The
    file says who holds it (process, host, since when, the command)."""

    def __init__(self, folder: Path) -> None:
        self.path = folder / LOCK_FILE
        self.fd = -1

    def acquire(self, what: str) -> FolderLock:
        """Take the lock or raise :class:`UsageError` (exit 2) naming its holder."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as err:
            if is_environment(err):
                raise EnvironmentFault.of(err, self.path, "cannot lock") from err
            raise UsageError(f"{what} {self.path.parent}: cannot lock it ({err.strerror or err})") from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            holder = b""
            with contextlib.suppress(OSError):
                holder = os.pread(fd, 1000, 0)
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise EnvironmentFault.of(err, self.path, "cannot lock") from err
            who = holder.decode(errors="replace").strip() or "another process"
            raise UsageError(f"{what} {self.path.parent}: the campaign is in use by {who}; wait for it to end, "
                             f"or stop it (it saves every stop)") from None
        self.fd = fd
        me = (f"pid {os.getpid()} on {socket.gethostname()} since {_utc()} "
              f"({' '.join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:200]})")
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, me.encode() + b"\n", 0)
        return self

    def release(self) -> None:
        if self.fd >= 0:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, 0)
            os.close(self.fd)  # closing drops the flock
            self.fd = -1


def stop_record(stop: Stop) -> dict[str, Any]:
    return {"name": stop.name, "section": stop.section, "index": stop.index, "key": stop.key, "status": "pending",
            "conditions": stop.conditions(), "criteria": stop.criteria, "recording": None, "trace": None,
            "metrics": None, "verdicts": None, "prediction": None, "times": None, "temps_after": None,
            "reason": None, "attempts": []}


def outcome_metrics(stop: Stop, outcome: Outcome) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """A stop's metrics and verdicts (None when it gave no trace)."""
    if outcome.trace is None or outcome.status != "done":
        return None, None
    m = metrics(outcome.trace)
    return m, verdicts(stop.criteria, m, stop.rules, predicted=outcome.predicted)


def limit_problems(stop: Stop, outcome: Outcome) -> list[str]:
    """Where a stop's prediction passes one of the rig's own limits."""
    lim = stop.cfg.data["rig"]["limits"]
    tr = outcome.trace
    out: list[str] = []
    if tr is None:
        return out
    w = float(max(tr.wheel_rad_s.max(initial=0.0), tr.v0_m_s / tr.radius_m))
    if w > lim["max_wheel_speed_rad_s"]:
        out.append(f"wheel speed {w:.1f} rad/s over rig.limits.max_wheel_speed_rad_s "
                   f"({lim['max_wheel_speed_rad_s']:g})")
    lever = float(tr.lever_n.max(initial=0.0))
    if lever > lim["max_lever_force_n"]:
        out.append(f"lever force {lever:.0f} N over rig.limits.max_lever_force_n ({lim['max_lever_force_n']:g} N)")
    p = float(max(tr.p1_bar.max(initial=0.0), tr.p2_bar.max(initial=0.0)))
    if p > lim["max_pressure_bar"]:
        out.append(f"caliper pressure {p:.0f} bar over rig.limits.max_pressure_bar ({lim['max_pressure_bar']:g} bar)")
    d = float(max(tr.disc1_c.max(initial=-1e9), tr.disc2_c.max(initial=-1e9)))
    if d > lim["max_disc_temp_c"]:
        out.append(f"disc temperature {d:.0f} C over rig.limits.max_disc_temp_c ({lim['max_disc_temp_c']:g} C)")
    c = float(tr.cbd_c.max(initial=-1e9))
    if c > lim["max_cbd_temp_c"]:
        out.append(f"CBD temperature {c:.0f} C over rig.limits.max_cbd_temp_c ({lim['max_cbd_temp_c']:g} C)")
    return out


def predict(plan: Plan, stops: list[Stop], temps_c: dict[str, float | None] | None = None,
            progress: Callable[[str], None] | None = None) -> list[tuple[Stop, Outcome]]:
    """The plan's stops offline, in order, the heat carried: the prediction."""
    rig = OfflineRig(plan.unit_cfg, temps_c)
    out: list[tuple[Stop, Outcome]] = []
    for s in stops:
        o = rig.run(s)
        out.append((s, o))
        if progress is not None:
            progress(f"predicted {s.key}: {o.status}")
    return out


@dataclass
class Campaign:
    """A campaign folder and its ``campaign.json`` (see the module docstring)."""

    folder: Path
    data: dict[str, Any]
    #: called with the campaign and the stop's record after each stop is stored and saved
    #: (``campaign --db``: the results database adds it as it lands)
    on_stored: Callable[[Campaign, dict[str, Any]], None] | None = field(default=None, repr=False, compare=False)

    @property
    def path(self) -> Path:
        return self.folder / CAMPAIGN_FILE

    def save(self) -> None:
        self.data["updated_utc"] = _utc()
        write_json_atomic(self.path, self.data)

    @classmethod
    def open(cls, folder: Path, what: str = "--resume") -> Campaign:
        """Read ``folder``'s ``campaign.json`` and check its shape (the shipped schema);
        ``what`` names the caller in the one-line error (exit 2)."""
        path = folder / CAMPAIGN_FILE
        try:
            data = json.loads(path.read_text())
        except OSError as err:
            raise UsageError(f"{what} {folder}: no {CAMPAIGN_FILE} there ({err.strerror or err})") from err
        except (ValueError, RecursionError) as err:
            raise UsageError(f"{what} {folder}: {CAMPAIGN_FILE} is not valid JSON ({str(err)[:200]})") from err
        if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("stops"), list):
            raise UsageError(f"{what} {folder}: {CAMPAIGN_FILE} is not a cabs-rig campaign (format {FORMAT})")
        check_shape(data, f"{what} {folder}")
        return cls(folder, data)

    def close_what_was_killed(self, plan: Plan | None = None) -> list[str]:
        """Under the lock, before a session: a session that never recorded its end was
        killed (or the machine lost power), and its attempt under way is ``aborted``
        (its recording kept and named). Returns the files so listed; our own stale
        temporary files are removed."""
        named = []
        for sess in self.data["sessions"]:
            if not sess.get("ended_utc"):
                sess.update(ended_utc=None, exit_code=None,
                            ended="aborted: the session ended without saying so (killed, or the power lost)")
        for st in self.data["stops"]:
            hit = False
            for a in st["attempts"]:
                if a.get("status") == "running":
                    a.update(status="aborted", ended_utc=None,
                             reason="its session ended during this attempt (killed, or the power lost)")
                    kept = [a[k] for k in ("recording", "trace") if a.get(k) and (self.folder / a[k]).exists()]
                    named += kept
                    # the stop's record describes its latest attempt: these files (sealed below)
                    st.update(recording=a.get("recording") if a.get("recording") in kept else None,
                              trace=a.get("trace") if a.get("trace") in kept else None)
                    hit = True
            if hit:  # its files as they are now, in the chain
                reseal(self, st, next((s.cfg.hash() for s in plan.stops if s.key == st["key"]), None) if plan else None)
        for stale in self.folder.glob(TMP_PREFIX + "*.tmp"):
            with contextlib.suppress(OSError):
                stale.unlink()
        return named

    def stop(self, key: str) -> dict[str, Any]:
        for s in self.data["stops"]:
            if s["key"] == key:
                return s  # type: ignore[no-any-return]
        raise KeyError(key)

    def summarise(self) -> None:
        """The campaign's verdict and counts from its stops (the rule: criteria.campaign_summary)."""
        self.data.update(campaign_summary(self.data))


def _new_campaign(folder: Path, plan: Plan, mode: str, interface: str, pace: str | None,
                  operator: str | None, serial: str | None) -> Campaign:
    unit = {"serial": serial or plan.unit.get("serial"), "operator": operator or plan.unit.get("operator"),
            "system": plan.unit_cfg.get("system"), "config_hash": plan.unit_cfg.hash(),
            "rig_config_hash": plan.unit_cfg.rig_hash(), "config": plan.unit.get("config")}
    data = {"format": FORMAT, "campaign": plan.title, "source": plan.source, "note": plan.note,
            "plan_path": str(plan.path.resolve()), "plan": plan.tree, "plan_hash": plan.hash,
            "software_version": __version__, "unit": unit, "mode": mode, "interface": interface,
            "pace": effective_pace(mode, pace), "data_source": declared_source(mode),
            "started_utc": _utc(), "provenance": campaign_provenance(plan.unit_cfg.hash(), plan.hash),
            "config": config_rows(plan.unit_cfg), "calibration": calibration_rows(plan.unit_cfg),
            "deviations": [], "sessions": [], "stops": [stop_record(s) for s in plan.stops], **plan.derived()}
    new_chain(data)
    c = Campaign(folder, data)
    c.summarise()
    return c


def run_campaign(plan: Plan, folder: Path, options: CampaignOptions | None = None,
                 **flat: Any) -> tuple[Campaign, int]:
    """Run (or resume) ``plan`` into ``folder`` with ``options``
    (:class:`~cabs_rig.campaign.options.CampaignOptions`, or the same as flat keywords:
    ``mode=``, ``bus_args=``, ``resume=``, ``pace=``, ``operator=``, ``serial=``, ``out=``, ...;
    see :meth:`~cabs_rig.campaign.options.CampaignOptions.of`). ``mode`` is ``offline``,
    ``embedded`` or ``rig``. Returns the campaign and the exit code: 0 when every stop ran
    and every verdict passed (offline: predicted pass), 1 otherwise (or a stop gave no
    result), 10 when a stop's recording was lost, the exit code of the table when a fault,
    a signal or a crash stopped it. The folder is locked while it runs (a second campaign
    on it: exit 2). A real rig refuses a plan whose prediction passes a rig limit, and an
    empty unit serial or operator (exit 2); the overrides (``allow_mixed``,
    ``allow_expired_calibration``, ``deviations``) are each listed as a deviation in
    ``campaign.json`` (sealed) and named in each stop's recording."""
    if options is None:
        options = CampaignOptions.of(**flat)
    elif flat:
        raise TypeError(f"run_campaign: give the options object or flat keywords, not both ({', '.join(flat)})")
    if options.hooks.out is None:
        options = replace(options, hooks=replace(options.hooks, out=sys.stderr))
    what = "--resume" if options.resume else "campaign"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "stops").mkdir(exist_ok=True)
    except OSError as err:
        if is_environment(err):
            raise EnvironmentFault.of(err, folder, "cannot create") from err
        raise UsageError(f"cannot create {folder}: {err.strerror or err}") from err
    lock = FolderLock(folder).acquire(what)
    try:
        return _run_locked(plan, folder, options)
    finally:
        lock.release()


def _open_campaign(plan: Plan, folder: Path, opts: CampaignOptions, say: Callable[[str], None]) -> Campaign:
    """The campaign to run: the folder's (a resume: checked, what was killed closed) or a new one."""
    mode = opts.mode
    if not opts.resume:
        if (folder / CAMPAIGN_FILE).exists():
            raise UsageError(f"{folder} holds a campaign already: --resume {folder} goes on with it, or give "
                             f"another -o folder")
        bus_args = opts.session.bus.args
        return _new_campaign(folder, plan, mode, "" if bus_args is None else str(getattr(bus_args, "interface", "")),
                             _pace_given(opts), opts.unit.operator, opts.unit.serial)
    allow_mixed = opts.rules.allow_mixed
    camp = Campaign.open(folder)
    if camp.data["plan_hash"] != plan.hash and not allow_mixed:
        raise UsageError(f"--resume {folder}: the plan (or a config file it layers, or --set) changed since the "
                         f"campaign began: hash {plan.hash}, campaign.json has {camp.data['plan_hash']}; "
                         f"--allow-mixed resumes anyway (the report lists it as a deviation)")
    check_resume(camp, plan, allow_mixed, folder)
    if camp.data["mode"] != mode:
        raise UsageError(f"--resume {folder}: the campaign ran {camp.data['mode']}, not {mode}")
    named = camp.close_what_was_killed(plan)
    if named:
        say(f"a killed session left {', '.join(named)}: listed as aborted attempts")
    keys = {s.key for s in plan.stops}
    if {s["key"] for s in camp.data["stops"]} != keys:
        raise UsageError(f"--resume {folder}: {CAMPAIGN_FILE}'s stops are not the plan's")
    return camp


def _pace_given(opts: CampaignOptions) -> str | None:
    """The ``--pace`` given (None: the mode's default)."""
    pace = opts.session.pace.pace
    return None if pace is None else str(getattr(pace, "value", pace))


def _begin_session(plan: Plan, camp: Campaign, opts: CampaignOptions,
                   todo: list[Stop]) -> tuple[dict[str, Any], dict[str, float | None] | None]:
    """This session's record (saved) and where the rig was left: the temperatures after
    the last stop done before the first to run (a resume; offline and embedded only)."""
    records = {s["key"]: s for s in camp.data["stops"]}
    temps = None
    done_before = [records[s.key] for s in plan.stops if records[s.key]["status"] == "done"
                   and (not todo or s.index < todo[0].index)]
    if done_before and opts.mode != "rig":
        temps = done_before[-1].get("temps_after")
    session: dict[str, Any] = {"started_utc": _utc(), "mode": opts.mode, "first_stop": todo[0].key if todo else None,
                               "pid": os.getpid(),
                               **session_fields(opts.unit.operator or camp.data["unit"].get("operator"))}
    deviations = list(opts.rules.deviations)
    if deviations:
        session["deviations"] = deviations
        for d in deviations:
            add_deviation(camp.data, d)
    camp.data["sessions"].append(session)
    camp.save()
    return session, temps


def _run_locked(plan: Plan, folder: Path, opts: CampaignOptions) -> tuple[Campaign, int]:
    out = opts.hooks.out

    def say(text: str) -> None:
        print(text, file=out, flush=True)

    camp = _open_campaign(plan, folder, opts, say)
    if opts.mode == "rig":  # an armed real rig: who and what is tested, and calibrations in date
        for dev in check_before_arming(plan.unit_cfg, camp.data["unit"], opts.rules.allow_expired_calibration):
            add_deviation(camp.data, dev)
    camp.on_stored = opts.hooks.on_stored
    records = {s["key"]: s for s in camp.data["stops"]}
    todo = [s for s in plan.stops if records[s.key]["status"] != "done"]
    session, temps = _begin_session(plan, camp, opts, todo)
    if not todo:
        say(f"campaign {plan.title}: every stop is done")
        session.update(ended_utc=_utc(), exit_code=0, ended="done: nothing to run")
        camp.summarise()
        camp.save()
        return camp, 0 if camp.data["verdict"] in PASSING else 1
    try:
        if opts.mode == "offline":
            code = _run_offline(plan, camp, todo, temps, say, opts.session.hooks.install_signals)
        else:
            _predict(plan, camp, todo, temps, say, refuse=opts.rules.check_limits or opts.mode == "rig")
            todo, refit = same_system(todo)  # one session, one brake system (a k_measurement section: the original)
            if refit or todo[0].kind == "k_measurement":
                say(f"this session: {len(todo)} stops with the {todo[0].cfg.get('system')} brake fitted (RigInfo "
                    f"must say {todo[0].cfg.get('system')}; refit it if it does not)")
            code = _run_bus(plan, camp, todo, temps, say, opts)
            if refit and code == 0:
                say(f"stopped: {refit}")
    except BaseException as err:
        # what ran is saved; the stop under way stays as it was (pending or interrupted), its attempt ended
        _crashed(camp, plan, session, err, say)
        raise
    with signals_deferred() as late:  # the session is over: its record is written whatever comes now
        camp.summarise()
        names = {int(r): r.name.lower() for r in Reason}
        ended = "done" if code == 0 else f"stopped: {names.get(code, code)}"
        if code == 0 and camp.data["verdict"] not in PASSING:
            code = 1
        session.update(ended_utc=_utc(), exit_code=code, ended=ended)  # the process's exit code
        camp.data["exit_code"] = code
        camp.save()
    if late:
        say(f"note: {', '.join(signal.Signals(n).name for n in late)} came after the session had ended")
    return camp, code


def _crashed(camp: Campaign, plan: Plan, session: dict[str, Any], err: BaseException,
             say: Callable[[str], None]) -> None:
    """Record a session that an exception ended; a failure to save then never hides ``err``."""
    err = Interrupted.within(err) or err  # a signal wrapped by the code it cut is still a signal
    code = err.exit_code if isinstance(err, (RigError, Interrupted)) else int(Reason.INTERNAL)
    kind = "refused" if isinstance(err, UsageError) else "interrupted" if isinstance(err, Interrupted) else "crash"
    text = str(err) if isinstance(err, (RigError, Interrupted)) else f"{type(err).__name__}: {err}"
    session.update(ended_utc=_utc(), exit_code=code, ended=f"{kind}: {text}"[:500])
    try:
        for st in camp.data["stops"]:
            if any(a.get("status") == "running" for a in st["attempts"]):
                for a in st["attempts"]:
                    if a.get("status") == "running":
                        a.update(status="aborted", ended_utc=_utc(), reason=f"{kind}: {text}"[:500], exit_code=code)
                reseal(camp, st, next((s.cfg.hash() for s in plan.stops if s.key == st["key"]), None))
        with signals_deferred():
            camp.summarise()
            camp.save()
    except Exception as save_err:  # noqa: BLE001 - the first error is the one to report
        say(f"warning: {camp.path} not updated after the error ({save_err}); it holds every stop saved before")


def _predict(plan: Plan, camp: Campaign, todo: list[Stop], temps: dict[str, float | None] | None,
             say: Callable[[str], None], *, refuse: bool) -> None:
    """Before a bus campaign: every stop's plan against the rig's limits, and the prediction
    (the same plan offline; ``refuse``: a stop whose prediction passes a rig limit refuses
    the plan before anything moves)."""
    from cabs_rig.hil.limits import check_plan

    records = {s["key"]: s for s in camp.data["stops"]}
    for s in todo:
        try:
            check_plan(s.cfg)
        except UsageError as err:
            raise UsageError(f"stop {s.key}: {err}") from err
    say(f"predicting {len(todo)} stops offline ...")
    t0 = time.monotonic()
    prediction = predict(plan, todo, temps)
    problems = []
    for s, o in prediction:
        m, v = outcome_metrics(s, o)
        records[s.key]["prediction"] = {"status": o.status, "metrics": m, "verdicts": v, "reason": o.reason}
        problems += [f"stop {s.key}: {p}" for p in limit_problems(s, o)]
    camp.save()
    say(f"  prediction: {sum(o.status == 'done' for _, o in prediction)} of {len(prediction)} stops brake, "
        f"{time.monotonic() - t0:.1f} s; predicted verdicts:")
    for s, _ in prediction:
        pv = records[s.key]["prediction"]["verdicts"] or {}
        say(f"    {s.key:24s} " + (", ".join(f"{k} {v['result']}" for k, v in pv.items()) or "-"))
    if problems and refuse:
        raise UsageError(f"refused before arming: the prediction passes a rig limit: {problems[0]}"
                         + "".join(f"\n  and: {p}" for p in problems[1:]))


def begin_attempt(camp: Campaign, stop: Stop, recording: str | None) -> dict[str, Any]:
    """Write the attempt at ``stop`` about to start (``running``, with its recording's and
    its trace's names) to ``campaign.json``, before it is armed; returns it."""
    rec = camp.stop(stop.key)
    n = len(rec["attempts"])
    trace = f"stops/{stop.key}.npz" if n == 0 else f"stops/{stop.key}-{n}.npz"
    attempt = {"status": "running", "recording": recording, "trace": trace, "reason": None, "exit_code": None,
               "session": len(camp.data["sessions"]) - 1, "started_utc": _utc(), "ended_utc": None}
    rec["attempts"].append(attempt)
    if recording is not None:
        rec["recording"] = recording
    camp.save()  # sealed when it ends (_store), or when it is found aborted (reseal)
    return attempt


def reseal(camp: Campaign, rec: dict[str, Any], config_hash: str | None = None) -> None:
    """Seal a stop record changed outside :func:`_store` (an attempt begun or aborted), so
    that the chain holds it as it is (:func:`~cabs_rig.campaign.provenance.seal_stop`)."""
    prov = rec.get("provenance") or {}
    seal_stop(camp, rec, config_hash or str(prov.get("config_hash") or ""), rec.get("summary") or {},
              (prov.get("rig") or {}).get("serial"))


def _store(camp: Campaign, stop: Stop, outcome: Outcome, say: Callable[[str], None],
           attempt: dict[str, Any] | None = None) -> None:
    rec = camp.stop(stop.key)
    if attempt is None:
        attempt = begin_attempt(camp, stop, outcome.recording)
    m, v = outcome_metrics(stop, outcome)
    trace_name = None
    failed: EnvironmentFault | None = None
    if outcome.trace is not None:
        trace_name = attempt["trace"]
        try:
            outcome.trace.save(camp.folder / trace_name)
        except OSError as err:  # the disk: the stop is recorded as it ended, then the campaign ends (exit 11)
            if not is_environment(err):
                raise
            failed = EnvironmentFault.of(err, camp.folder / trace_name)
            trace_name = None
            (camp.folder / attempt["trace"]).unlink(missing_ok=True)
    attempt.update(status=outcome.status, recording=outcome.recording, trace=trace_name, reason=outcome.reason,
                   exit_code=outcome.exit_code, ended_utc=_utc())
    rec.update(status=outcome.status, recording=outcome.recording, trace=trace_name, metrics=m, verdicts=v,
               times=outcome.times, temps_after=outcome.temps_after, reason=outcome.reason,
               summary={k: outcome.summary.get(k) for k in ("stop_distance_m", "stop_time_s", "peak_skid_ratio",
                                                            "wheel_locked", "stop_note", "exit_reason", "exit_text",
                                                            "lever_force_n", "prearm", "ibt_c", "data_source",
                                                            "rig_info")
                        if k in outcome.summary})
    if outcome.status != "done":
        rec["metrics"] = rec["verdicts"] = None
    relative_verdicts(camp.data)  # the fade criteria against the baseline, before the record is sealed
    seal_stop(camp, rec, stop.cfg.hash(), outcome.summary, (stop.cfg.data.get("lab") or {}).get("rig_serial"))
    camp.save()
    say(_progress_line(camp, stop, rec))
    if camp.on_stored is not None:
        camp.on_stored(camp, rec)
    if failed is not None:
        raise failed


#: The metrics a progress line shows, where measured: (key, format).
_PROGRESS_FIGURES = (("stop_distance_m", "{:.2f} m"), ("mfdd_m_s2", "MFDD {:.2f} m/s^2"),
                     ("adhesion_utilisation", "eps {:.3f}"), ("max_disc_temp_c", "disc {:.0f} C"))


def _progress_line(camp: Campaign, stop: Stop, rec: dict[str, Any]) -> str:
    n = len(camp.data["stops"])
    head = f"[{stop.index}/{n}] {stop.key}: {rec['status']}"
    m = rec.get("metrics")
    if not m:
        return head + (f" ({rec['reason']})" if rec.get("reason") else "")
    parts = [form.format(m[k]) for k, form in _PROGRESS_FIGURES if m.get(k) is not None]
    v = rec.get("verdicts") or {}
    bad = [k for k, x in v.items() if x["result"] != "pass"]
    verdict = "all pass" if v and not bad else ", ".join(f"{k} {v[k]['result']}" for k in bad) if bad else ""
    return head + ", " + ", ".join(parts) + (f"; {verdict}" if verdict else "")


def _run_offline(plan: Plan, camp: Campaign, todo: list[Stop], temps: dict[str, float | None] | None,
                 say: Callable[[str], None], install_signals: bool) -> int:
    rig = OfflineRig(plan.unit_cfg, temps)
    caught = {"signal": 0}

    def on_signal(signum: int, frame: Any) -> None:
        caught["signal"] = int(Reason.SIGINT if signum == signal.SIGINT else Reason.SIGTERM)

    def signalled() -> int:
        return caught["signal"]

    old = {}
    if install_signals:
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for stop in todo:
            if signalled():
                return signalled()
            attempt = begin_attempt(camp, stop, None)
            outcome = rig.run(stop)
            sig = signalled()
            if sig:
                # the stop ran while the signal came: it is not counted, and runs again on --resume
                outcome = Outcome("interrupted", outcome.summary, None, "SIGINT" if sig == Reason.SIGINT else "SIGTERM",
                                  sig, outcome.times, outcome.temps_after)
                _store(camp, stop, outcome, say, attempt)
                return sig
            _store(camp, stop, outcome, say, attempt)
            if outcome.status == "interrupted":  # the rig's protection faulted it (offline.py): the campaign ends
                return outcome.exit_code
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def _run_bus(plan: Plan, camp: Campaign, todo: list[Stop], temps: dict[str, float | None] | None,
             say: Callable[[str], None], opts: CampaignOptions) -> int:
    from cabs_rig.campaign.session import CampaignSequencer, run_session

    recordings = FolderRecordings(plan, camp, opts, say)
    stops = CampaignSequencer(todo, recordings.open, recordings.ended, opts.hooks.on_host_cycle)
    code = run_session(stops, _bus_session(plan, opts, temps))
    return code or (int(Reason.RECORDING_LOST) if recordings.lost else 0)


def _bus_session(plan: Plan, opts: CampaignOptions, temps: dict[str, float | None] | None) -> SessionOptions:
    """The campaign's session on the bus: the embedded prototype (the plan's unit, warm as
    the rig was left) or the rig, paced by default on the embedded prototype, its status
    line on the campaign's stream."""
    from cabs_rig.hil.scheduler import Pace

    s = opts.session
    embedded = opts.mode == "embedded"
    pace = Pace(s.pace.pace) if s.pace.pace else Pace.PACED if embedded else Pace.REALTIME
    warm = {k: v for k, v in (temps or {}).items() if v is not None}
    return replace(s, bus=replace(s.bus, embed_prototype=embedded), pace=replace(s.pace, pace=pace),
                   prototype=replace(s.prototype, cfg=plan.unit_cfg, temps_c=warm),
                   hooks=replace(s.hooks, status=opts.hooks.out))


class FolderRecordings:
    """Each stop's MCAP recording in the campaign folder: named in ``campaign.json`` first,
    then made (:meth:`open`); closed, checked and the stop stored when it ends
    (:meth:`ended`). The recorder itself is the sequencer's
    (:class:`~cabs_rig.campaign.session.CampaignSequencer`); this holds its file and attempt."""

    def __init__(self, plan: Plan, camp: Campaign, opts: CampaignOptions, say: Callable[[str], None]) -> None:
        self.plan = plan
        self.camp = camp
        self.mode = opts.mode
        self.pace = _pace_given(opts)
        self.feed = opts.hooks.feed
        self.say = say
        self.lost: list[str] = []  # the stops whose recording was lost
        self.path: Path | None = None  # the recording under way's file
        self.attempt: dict[str, Any] | None = None  # and its attempt in campaign.json
        sessions = camp.data["sessions"]
        self.deviations = sessions[-1].get("deviations") or [] if sessions else []

    def open(self, stop: Stop, target: Any) -> Any:
        """Make and start ``stop``'s recorder (the buses are open)."""
        from cabs_rig.can.codec import default_dbc_path
        from cabs_rig.outputs import claim
        from cabs_rig.recording.layout import attachments, make_metadata
        from cabs_rig.recording.recorder import Recorder

        camp, mode, unit = self.camp, self.mode, self.camp.data["unit"]
        # named in campaign.json first, then made: a kill in between leaves no file unnamed
        path = _free_name(camp.folder / "stops" / f"{stop.key}.mcap")
        attempt = begin_attempt(camp, stop, str(path.relative_to(camp.folder)))
        path = claim(path)
        meta = make_metadata(config_hash=stop.cfg.hash(), interface=target.describe(), start_time_ns=time.time_ns(),
                             test_id=f"{self.plan.title} / {stop.key}", unit_serial=unit.get("serial"),
                             operator=unit.get("operator"),
                             extra={"prototype": "embedded" if mode == "embedded" else "none",
                                    "campaign": self.plan.title, "plan_hash": self.plan.hash, "stop": stop.key,
                                    "pace": effective_pace(mode, self.pace), "data_source": declared_source(mode),
                                    **({"deviations": "; ".join(self.deviations)} if self.deviations else {})})
        dbc = default_dbc_path().read_bytes()
        rec = Recorder(path, metadata=meta, dbc=dbc, attachments=attachments(stop.cfg.data, dbc), feed=self.feed)
        try:
            rec.start()
        except BaseException:
            path.unlink(missing_ok=True)
            attempt["recording"] = camp.stop(stop.key)["recording"] = None
            raise
        self.path, self.attempt = path, attempt
        return rec

    def ended(self, stop: Stop, outcome: Outcome, rec: Any) -> bool:
        """``stop`` ended: its recorder closed (a lost recording: the stop not done), the
        stop stored; whether the session goes on."""
        if rec is not None:
            stats = rec.close()
            assert self.path is not None
            outcome.recording = str(self.path.relative_to(self.camp.folder))
            if stats.lost is not None:
                # what ran is not proven by any file: not done, not measured, run again on resume
                outcome.status = "recording_lost"
                outcome.reason = f"recording lost: {stats.loss_line()}"
                self.lost.append(stop.key)
                self.say(f"error: {stop.key}: {outcome.reason}")
        attempt, self.attempt, self.path = self.attempt, None, None
        _store(self.camp, stop, outcome, self.say, attempt)
        return outcome.status not in ("interrupted",)


def _free_name(path: Path) -> Path:
    """``path``, or ``stem-1.ext``, ``stem-2.ext``, ...: the first name not taken (the
    folder is locked: nobody else takes it before :func:`~cabs_rig.outputs.claim`)."""
    for i in range(10_000):
        p = path if i == 0 else path.with_name(f"{path.stem}-{i}{path.suffix}")
        if not (p.exists() or p.is_symlink()):
            return p
    raise UsageError(f"no free name beside {path}")
