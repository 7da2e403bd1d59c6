"""The dashboard without a browser: the rows and events made from the loop's records, the
writer's feed (never waits, drops and counts, keeps the events), the server's guards (its
own files only, the Host header, the WebSocket Origin, watch-only), the history a late
client gets, a slow client that loses updates while another keeps its 10 Hz, a run whose
recording is the same with a dashboard as without, a campaign's progress on the stream."""

from __future__ import annotations

import asyncio
import base64
import http.client
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import aiohttp
import pytest

from cabs_rig.dashboard.feed import Feed
from cabs_rig.dashboard.process import Dashboard, exposure_warning
from cabs_rig.dashboard.series import COLUMNS, SeriesBuilder
from cabs_rig.dashboard.server import FILES, State, host_allowed, origin_allowed, parse_bind
from cabs_rig.errors import UsageError

T0 = 1_800_000_000 * 10**9  # ns since the epoch


def cycle(b: SeriesBuilder, k: int, *, late_us: float = 0.0, phase: str = "running", **inp) -> None:
    t = T0 + k * 1_000_000
    b.record("/host/input", t, {"k": k, "e2e_errors": 0, "malformed": 0, "fault_bits": 0, "meas_bad": [], **inp})
    b.record("/host/state", t, {"k": k, "phase": phase, "vehicle_speed_m_s": 10.0, "skid_ratio": 0.1,
                                "lever_force_cmd_n": 300.0})
    b.record("/loop/timing", t, {"k": k, "lateness_us": late_us, "missed": 0})


# ---- rows and events --------------------------------------------------------------------
def test_rows_come_at_100_hz_with_the_largest_lateness_between_them():
    b = SeriesBuilder(wheel_radius_m=0.25, rate_hz=1000.0)
    for k in range(30):
        cycle(b, k, late_us=900.0 if k == 13 else 5.0, wheel_speed_rad_s=40.0, cbd_temp_c=30.0)
    rows, _ = b.take()
    assert [round((r[0] - T0 / 1e9) * 1e3) for r in rows] == [0, 10, 20]
    i = {k: n + 1 for n, (k, _, _) in enumerate(COLUMNS)}
    assert rows[1][i["vehicle_kmh"]] == 36.0 and rows[1][i["wheel_kmh"]] == 36.0  # 40 rad/s x 0.25 m
    assert rows[2][i["lateness_us"]] == 900.0  # cycle 13's, not lost between rows
    assert rows[1][i["lateness_us"]] == 5.0
    assert len(rows[0]) == 1 + len(COLUMNS)


def test_a_slow_measurement_is_held_for_a_while_then_shown_as_none():
    b = SeriesBuilder(0.25)
    cycle(b, 0, disc1_temp_c=80.0)
    for k in range(1, 400):
        cycle(b, k)
    rows, _ = b.take()
    col = 1 + [k for k, _, _ in COLUMNS].index("disc1_temp_c")
    assert rows[20][col] == 80.0  # 0.2 s after its frame
    assert rows[30][col] is None  # 0.3 s: stale, not drawn as if measured


def test_receive_anomalies_are_events_once_per_burst():
    b = SeriesBuilder(0.25)
    errors = 0
    for k in range(2000):
        if k in (100, 101, 102, 1500):  # a burst of three, then one more after a quiet second
            errors += 1
        cycle(b, k, e2e_errors=errors, fault_bits=4 if 1700 <= k < 1800 else 0,
              meas_bad=["pressure1_bar"] if k == 1900 else [])
    b.record("/supervisor/events", T0 + 2000 * 10**6, {"phase": "safe", "event": "running -> safe: x", "reason": 4})
    _, events = b.take()
    faults = [e["text"] for e in events if e["kind"] == "fault"]
    assert faults == ["E2E error on the rig's frames (1 so far)", "E2E error on the rig's frames (4 so far)",
                      "rig fault bits 0x4", "measurement not usable: pressure1_bar"]
    assert events[-1]["kind"] == "phase" and b.phase == "safe"


def test_odd_records_cost_nothing():
    b = SeriesBuilder(None)
    for topic, msg in (("/host/state", {"k": "x"}), ("/host/state", None), ("/loop/timing", {"lateness_us": "?"}),
                       ("/host/input", {"e2e_errors": "many"}), ("/host/state", {"k": 0, "vehicle_speed_m_s": "nan"})):
        b.record(topic, T0, msg)
    rows, _ = b.take()
    assert rows == [[T0 / 1e9, None, None, None, None, None, None, None, None, None, None, None, 0.0]]


# ---- the feed ---------------------------------------------------------------------------
def test_the_feed_never_waits_drops_rows_and_keeps_events(tmp_path):
    path = str(tmp_path / "feed.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    feed = Feed(path, source="r.mcap", metadata={"test_id": "T1"}, config_yaml=b"wheel: {radius_m: 0.25}\n")
    k = 0
    t = time.monotonic()
    while feed.dropped == 0 and k < 200_000:  # nobody reads: the queue fills
        cycle(feed.builder, k)
        if k % 50 == 0:
            feed.builder.record("/supervisor/events", T0, {"phase": "running", "event": f"note {k}"})
            feed.send(now=t + k)
        k += 1
    assert feed.dropped == 1 and feed.alive
    assert time.monotonic() - t < 30
    got = []
    server.setblocking(False)
    while True:
        try:
            got.append(json.loads(server.recv(1 << 20)))
        except BlockingIOError:
            break
    feed.send(final=True)
    got.append(json.loads(server.recv(1 << 20)))
    assert got[0]["start"] == {"path": "r.mcap", "metadata": {"test_id": "T1"}, "pace": "realtime"}
    assert "start" not in got[1]
    notes = [e["text"] for m in got for e in m["events"]]
    assert notes == [f"note {i}" for i in range(0, k, 50)]  # the dropped datagram's event came in the next
    assert got[-1]["dropped"] == 1 and got[-1]["final"]
    assert all(len(m["rows"]) <= 400 for m in got)
    feed.close()
    server.close()


@pytest.mark.parametrize("pace", ["paced", "fast", "realtime", None])
def test_the_pace_and_slips_go_from_the_feed_to_the_page_with_the_words_for_it(tmp_path, pace):
    """Issue 25: paced and fast runs are "behind schedule" in ms with slips; realtime keeps "lateness" in us."""
    path = str(tmp_path / "feed.sock")
    server = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    server.bind(path)
    meta = {"test_id": "T1"} | ({"pace": pace} if pace else {})
    feed = Feed(path, source="r.mcap", metadata=meta, config_yaml=None)
    for k in range(20):
        cycle(feed.builder, k, late_us=900_000.0)
    feed.builder.record("/loop/timing", T0, {"k": 20, "lateness_us": 1.0, "missed": 0, "slips": 3})
    feed.close()  # sends the final datagram
    msg = json.loads(server.recv(1 << 20))
    server.close()
    assert msg["start"]["pace"] == (pace or "realtime") and msg["slips"] == 3
    state = State()
    state.ingest(msg)
    hello, update = state.hello(), state.update()
    for m in (hello, update):
        assert m["pace"] == (pace or "realtime") and m["slips"] == 3
        words = m["timing"]
        if pace in ("paced", "fast"):
            assert words["behind"] and words["unit"] == "ms" and words["scale"] == 1e-3
            assert "behind schedule" in words["title"] + words["stat"]
            assert "lateness" not in words["title"] + words["stat"]
        else:
            assert not words["behind"] and words["unit"] == "us" and "lateness" in words["stat"]
    bad = State()  # a hostile or garbled pace is realtime's words, never text from the feed
    bad.ingest({"source": "x", "start": {"path": "x", "metadata": {"pace": "<b>"}, "pace": ["paced"]},
                "slips": "7"})
    assert bad.hello()["pace"] == "realtime" and bad.hello()["slips"] is None


def test_a_feed_without_a_server_is_dead_and_quiet(tmp_path):
    feed = Feed(str(tmp_path / "none.sock"), source="x", metadata={}, config_yaml=None)
    assert not feed.alive
    feed.record("/host/state", T0, {"k": 0})
    feed.send(final=True)
    feed.close()


# ---- the server's guards ----------------------------------------------------------------
@pytest.mark.parametrize(("host", "bind", "ok"), [
    ("127.0.0.1:8765", "127.0.0.1", True), ("localhost:8765", "127.0.0.1", True), ("[::1]:8765", "127.0.0.1", True),
    ("LOCALHOST:8765", "127.0.0.1", True), ("127.0.0.1:8766", "127.0.0.1", False), ("127.0.0.1", "127.0.0.1", False),
    ("evil.example:8765", "127.0.0.1", False), ("192.168.1.5:8765", "127.0.0.1", False), ("", "127.0.0.1", False),
    ("192.168.1.5:8765", "192.168.1.5", True), ("evil.example:8765", "192.168.1.5", False),
    ("10.0.0.7:8765", "0.0.0.0", True), ("rebind.evil.example:8765", "0.0.0.0", False),
    (f"{socket.gethostname()}:8765", "0.0.0.0", True), ("[::1", "127.0.0.1", False), ("a:b:c", "127.0.0.1", False),
])
def test_the_host_header_must_name_this_server(host, bind, ok):
    assert host_allowed(host, bind, 8765) is ok


def test_the_origin_must_be_this_server():
    assert origin_allowed(None, "127.0.0.1:8765", "127.0.0.1", 8765)  # not a browser
    assert origin_allowed("http://127.0.0.1:8765", "127.0.0.1:8765", "127.0.0.1", 8765)
    assert not origin_allowed("http://evil.example:8765", "127.0.0.1:8765", "127.0.0.1", 8765)
    assert not origin_allowed("http://localhost:8765", "127.0.0.1:8765", "127.0.0.1", 8765)  # another origin
    assert not origin_allowed("null", "127.0.0.1:8765", "127.0.0.1", 8765)
    assert not origin_allowed("https://127.0.0.1:8765", "127.0.0.1:8765", "127.0.0.1", 8765)


def test_bind_specs_and_the_warning_beyond_loopback():
    assert parse_bind("8765") == ("127.0.0.1", 8765)
    assert parse_bind("0.0.0.0:80") == ("0.0.0.0", 80)
    assert parse_bind("[::1]:0") == ("::1", 0)
    for bad in ("", "x", "host:", ":80", "1.2.3.4:99999", "[::1]"):
        with pytest.raises(ValueError, match="PORT|port"):
            parse_bind(bad)
    with pytest.raises(UsageError, match="^--dashboard 'nope'"):
        Dashboard("nope")
    assert exposure_warning("127.0.0.1", 1) is None and exposure_warning("localhost", 1) is None
    assert "anyone on every network" in exposure_warning("0.0.0.0", 8765)
    assert "anyone who can reach 192.168.1.5" in exposure_warning("192.168.1.5", 8765)


@pytest.fixture
def dash():
    with open(os.devnull, "w") as quiet:
        d = Dashboard("127.0.0.1:0", status=quiet).start()
        try:
            yield d
        finally:
            d.close(linger_s=0)


class Got:
    def __init__(self, r: http.client.HTTPResponse) -> None:
        self.status, self.headers, self.body = r.status, dict(r.getheaders()), r.read()


def get(d: Dashboard, path: str, host: str | None = None, method: str = "GET") -> Got:
    c = http.client.HTTPConnection("127.0.0.1", d.port, timeout=10)
    try:
        c.putrequest(method, path, skip_host=True)
        c.putheader("Host", host if host is not None else f"127.0.0.1:{d.port}")
        c.endheaders()
        return Got(c.getresponse())
    finally:
        c.close()


def test_the_server_serves_its_own_files_and_nothing_else(dash):
    for path in FILES:
        r = get(dash, path)
        assert r.status == 200, path
        assert "default-src 'self'" in r.headers["Content-Security-Policy"]
        assert r.headers["X-Frame-Options"] == "DENY" and r.body
    assert b"uPlot" in get(dash, "/uPlot.iife.min.js").body
    assert b"MIT License" in get(dash, "/LICENSE-uPlot.txt").body
    for path in ("/index.html", "/../pyproject.toml", "/%2e%2e/setup.py", "/data/dashboard/app.js", "/etc/passwd",
                 "/static/app.js", "/app.js/../../x", "/ws/../app.py", "/__init__.py"):
        assert get(dash, path).status == 404, path
    assert get(dash, "/", method="POST").status == 405  # watch-only: nothing takes a command
    assert get(dash, "/", host=f"evil.example:{dash.port}").status == 421  # DNS rebinding
    assert get(dash, "/", host="").status == 421


def ws_handshake(port: int, origin: str | None, rcvbuf: int | None = None) -> tuple[socket.socket, bytes]:
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    lines = ["GET /ws HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    if origin:
        lines.append(f"Origin: {origin}")
    s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        got = s.recv(1)
        if not got:
            break
        head += got
    return s, head


def test_a_websocket_from_another_origin_is_refused(dash):
    s, head = ws_handshake(dash.port, "http://evil.example")
    assert head.startswith(b"HTTP/1.1 403")
    s.close()
    s, head = ws_handshake(dash.port, f"http://127.0.0.1:{dash.port}")
    assert head.startswith(b"HTTP/1.1 101")
    s.close()


def send_feed(d: Dashboard, msg: dict) -> None:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.sendto(json.dumps(msg).encode(), d.feed_socket)
    s.close()


async def collect(url: str, seconds: float, first_only: bool = False,
                  until: Callable[[list[dict]], bool] | None = None) -> list[dict]:
    """The page's messages for ``seconds`` (the first only; or until ``until(messages)``)."""
    out = []
    async with aiohttp.ClientSession() as s, s.ws_connect(url) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                m = await ws.receive(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                break
            if m.type != aiohttp.WSMsgType.TEXT:
                break
            out.append(json.loads(m.data))
            if first_only or (until is not None and until(out)):
                break
            await ws.send_str("arm")  # ignored: the page can only watch
    return out


@pytest.mark.realtime  # about 10 Hz to the reading client over 6 s of wall clock
def test_a_late_client_gets_the_history_and_a_slow_one_loses_updates_alone(dash):
    ev = [{"t": 1.0, "phase": "armed", "kind": "phase", "text": "idle -> armed"},
          {"t": 2.0, "phase": "running", "kind": "phase", "text": "armed -> running"}]
    send_feed(dash, {"source": "a.mcap", "start": {"path": "a.mcap", "metadata": {}}, "rows": [[1.0] + [0.0] * 12],
                     "events": ev, "phase": "running", "missed": 0, "cycles": 2000, "dropped": 0})
    time.sleep(0.3)
    url = f"ws://127.0.0.1:{dash.port}/ws"
    hello = asyncio.run(collect(url, 10, first_only=True))[0]
    assert hello["type"] == "hello" and hello["phase"] == "running"
    assert [p["phase"] for p in hello["phases"]] == ["armed", "running"]
    assert [e["text"] for e in hello["events"]] == ["idle -> armed", "armed -> running"]
    assert hello["rows"] == [[1.0] + [0.0] * 12] and len(hello["columns"]) == 12

    # a client that never reads, behind a small receive window, while big updates go out
    slow, head = ws_handshake(dash.port, None, rcvbuf=4096)
    assert head.startswith(b"HTTP/1.1 101")
    row = [1234.567] * 12  # big updates (about 190 kB each), to fill the slow one's socket soon

    async def feed_and_watch() -> list[dict]:
        async def feed() -> None:
            t = 2.0
            for _ in range(240):  # 6 s of 40 datagrams a second, 400 rows each
                send_feed(dash, {"source": "a.mcap", "rows": [[t + i * 0.001, *row] for i in range(400)],
                                 "events": [], "phase": "running", "missed": 0, "cycles": 0, "dropped": 0})
                t += 0.4
                await asyncio.sleep(0.025)
        feeder = asyncio.create_task(feed())
        got = await collect(url, 6.0)
        await feeder
        return got

    got = asyncio.run(feed_and_watch())
    seqs = [m["seq"] for m in got if m["type"] == "update"]
    assert len(seqs) >= 30  # about 10 Hz for the client that reads, whatever the slow one does
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # and it lost none
    slow.close()
    time.sleep(0.5)
    stats = dash.close(linger_s=0)
    assert stats["dropped"] > 0, stats  # the slow one's, counted
    assert stats["browsers"] == 3 and stats["bad_datagrams"] == 0


# ---- beside a run and a campaign --------------------------------------------------------
def channel_counts(path: Path) -> dict[str, int]:
    from cabs_rig.recording.reader import open_recording

    return open_recording(path).channels()


def test_a_recording_is_the_same_with_a_dashboard_as_without(tmp_path, monkeypatch, capsys):
    from cabs_rig.cli import main

    monkeypatch.chdir(tmp_path)
    out = {}
    for name, extra in (("plain", []), ("dash", ["--dashboard", "0"])):
        # in this process (the writer and the dashboard are children all the same)
        code = main(["run", "--pace", "fast", "--json", "-o", str(tmp_path / f"{name}.mcap"),
                     "--set", "test.initial_speed_kmh=30", *extra])
        r = capsys.readouterr()
        assert code == 0, r.err
        out[name] = json.loads(r.out)
    a, b = out["plain"], out["dash"]
    assert b["dashboard"]["datagrams"] > 5 and b["dashboard"]["bad_datagrams"] == 0
    assert b["dashboard"]["url"].startswith("http://127.0.0.1:")
    for key in ("stop_distance_m", "stop_time_s", "peak_skid_ratio", "exit_reason"):
        assert a[key] == b[key], key
    assert a["recording"]["records_sent"] == b["recording"]["records_sent"]
    assert channel_counts(tmp_path / "plain.mcap") == channel_counts(tmp_path / "dash.mcap")


def test_a_port_in_use_is_a_one_line_error_before_anything_moves(tmp_path, monkeypatch, capsys):
    from cabs_rig.cli import main

    monkeypatch.chdir(tmp_path)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        code = main(["run", "-o", str(tmp_path / "x.mcap"), "--dashboard", str(port)])  # in this process
    finally:
        s.close()
    assert code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith(f"error: dashboard: cannot serve on 127.0.0.1:{port}")
    assert not (tmp_path / "x.mcap").exists()


TWO_STOPS = """\
campaign: two dry stops
unit: {system: cabs, serial: SN7}
sections:
  - {name: dry, repeat: 2, criteria: {no_lock_above_kmh: 15}, stop: {road: dry, initial_speed_kmh: 30}}
"""


def test_a_campaign_shows_its_progress_and_verdicts(tmp_path):
    plan = tmp_path / "plan.yaml"
    plan.write_text(TWO_STOPS)
    proc = subprocess.Popen([sys.executable, "-m", "cabs_rig", "campaign", str(plan), "--pace", "fast", "-o",
                             str(tmp_path / "c"), "--dashboard", "0", "--dashboard-hold"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        assert proc.stderr is not None
        url = None
        while url is None:
            line = proc.stderr.readline()
            assert line, "no dashboard URL"
            if line.startswith("dashboard: http"):
                url = line.split()[1]
        while "still at" not in line:  # the campaign is over, the page still served
            line = proc.stderr.readline()
            assert line, "the campaign ended without holding the page"
        # campaign.json is read every 0.5 s: at most 2 s, until the campaign's end is shown
        got = asyncio.run(collect(url.replace("http", "ws") + "ws", 2.0, until=lambda ms: any(
            (m.get("campaign") or {}).get("counts", {}).get("done") == 2 for m in ms)))
    finally:
        proc.send_signal(2)
        proc.communicate(timeout=60)
    hello = got[0]
    c = [m["campaign"] for m in got if m.get("campaign")][-1]
    assert c["title"] == "two dry stops" and c["verdict"] == "pass" and c["counts"]["done"] == 2
    assert [s["verdicts"]["no_lock_above_kmh"]["result"] for s in c["stops"]] == ["pass", "pass"]
    assert [p["phase"] for p in hello["phases"]].count("done") == 2  # both stops' phases, in order
    assert len(hello["events"]) >= 8


@pytest.mark.parametrize(("argv", "words"), [
    (["view", "nothere.mcap"], "error: cannot read nothere.mcap"),
    (["view", "x.mcap", "--bind", "x"], "error: --bind 'x': give [HOST:]PORT"),
    (["view", "x.mcap", "--window", "0"], "error: --window 0: give seconds above 0"),
    (["run", "--dashboard", "99999"], "error: --dashboard '99999': the port must be 0..65535"),
    (["campaign", "r78_abs.yaml", "--offline", "--dashboard", "a:b"], "error: --dashboard 'a:b'"),
])
def test_bad_dashboard_options_are_one_line_errors(argv, words, tmp_path, monkeypatch, capsys):
    from cabs_rig.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(words), err
    assert list(tmp_path.iterdir()) == []  # nothing made


@pytest.mark.parametrize("held_s", [None, 0.3, 5.0])
def test_close_lingers_only_what_a_hold_has_not_given(tmp_path, monkeypatch, held_s):
    # the last update's linger (a campaign: two of its 0.5 s polls) counts from the hold's start:
    # after a hold (--dashboard-hold, then Ctrl-C) the page has been served all along
    import cabs_rig.dashboard.process as process

    slept = []
    with open(os.devnull, "w") as quiet:
        d = Dashboard("127.0.0.1:0", status=quiet, campaign=tmp_path / "campaign.json").start()
        try:
            if held_s is not None:
                d.held_since = time.monotonic() - held_s
            monkeypatch.setattr(process.time, "sleep", slept.append)
        finally:
            d.close(linger_s=0.3)
    want = 2 * process.CAMPAIGN_POLL_S - (held_s or 0.0)
    assert slept and slept[0] == pytest.approx(max(0.0, want), abs=0.05), slept  # (then Popen.wait's own)
