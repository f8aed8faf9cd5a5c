"""`polypod live`: a real `polypod run` publishes, a real `polypod live` serves, headless
Chromium shows the contact map and the gamma history growing while the run goes on.
Where the browser cannot be had the test fails saying how to install it."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from polypod.firmware.publish import Publisher
from polypod.firmware.telemetry import read_telemetry

pytestmark = pytest.mark.slow   # the fast subset (-m "not slow") leaves this module out

INSTALL = ("headless Chromium is needed for this test: on Debian run `bash tools/test.sh` once as root "
           "(it apt-get installs chromium and chromium-driver), or apt-get install chromium chromium-driver")


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_live(env, *args):
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "live", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    lines = [proc.stdout.readline()]
    if "token=" in lines[0]:
        lines.append(proc.stdout.readline())
    assert lines[0].startswith("polypod live: http://"), (lines, proc.stderr.read() if proc.poll() is not None else "")
    return proc, lines


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def chromium():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.fail("selenium is missing: pip install '.[test]'")
    binary, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not binary or not driver:
        pytest.fail(INSTALL + f" (found chromium: {binary}, chromedriver: {driver})")
    opts = Options()
    opts.binary_location = binary
    # get() returns at once; the test polls the plots (a loaded machine may take long to
    # parse plotly.js, longer than one WebDriver command may last)
    opts.page_load_strategy = "none"
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1400,1000"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(driver), options=opts)


def wait_for(fn, timeout_s=90.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        value = fn()
        if value:
            return value
        time.sleep(0.2)
    raise AssertionError(f"page did not update within {timeout_s} s")


def live_socket(tmp_path) -> str:
    folder = tmp_path / "live"
    folder.mkdir(mode=0o700)
    return str(folder / "live.sock")


def test_page_shows_the_run_as_it_goes(tmp_path, cli_env):
    http, sock = free_port(), live_socket(tmp_path)
    tel = tmp_path / "run.jsonl"
    live, _ = start_live(cli_env, "--port", str(http), "--from", sock)
    run = subprocess.Popen([sys.executable, "-m", "polypod", "run", "--realtime", "--cycles", "0", "--terrain", "flat",
                            "--live-socket", sock, "--telemetry", str(tel), "--set", "gait.period_s=0.5",
                            "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.2"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=cli_env)
    driver = None
    try:
        driver = chromium()
        from selenium.common.exceptions import TimeoutException
        driver.get(f"http://127.0.0.1:{http}/")
        driver.set_script_timeout(60)

        def js(script):
            try:
                return driver.execute_script(script)
            except TimeoutException:      # a starved renderer: ask again
                return None
        probe = ("try { const g = document.getElementById('gamma').data, c = document.getElementById('contact').data;"
                 "return g && c ? {gamma: g[0].y, cycles: g[0].x, t: c[0].x, z: c[0].z,"
                 " stance: document.getElementById('stance').data[0].z,"
                 " error: JSON.parse(document.body.dataset.trackingError || 'null')} : null;"
                 " } catch (e) { return null; }")
        first = wait_for(lambda: (lambda p: p if p and len(p["cycles"]) >= 2 and p["t"] else None)(js(probe)),
                         timeout_s=240.0)
        later = wait_for(lambda: (lambda p: p if len(p["cycles"]) >= len(first["cycles"]) + 2
                                  and p["t"][-1] > first["t"][-1] + 1.0 else None)(js(probe)))
        legs = read_telemetry(str(tel))[0]["legs"]
        assert len(later["z"]) == len(later["stance"]) == len(legs)       # legs x time, stance beside contact
        assert all(v in (0, 1, None) for row in later["z"] for v in row)
        stance = {v for row in later["stance"] for v in row}
        assert {0, 1} <= stance
        # each joint's tracking error (goal - latest present): the simulator reads every joint
        joints = read_telemetry(str(tel))[0]["joints"]
        assert len(later["error"]) == len(joints) and all(isinstance(e, (int, float)) for e in later["error"])
        # the gamma history on the page is the run's own, cycle by cycle
        gamma_by_cycle = {c["cycle"]: c["gamma"] for c in read_telemetry(str(tel))[1]}
        for k, g in zip(later["cycles"], later["gamma"]):
            assert g == pytest.approx(gamma_by_cycle[k])
    finally:
        if driver is not None:
            driver.quit()
        stop(run)
        stop(live)
    assert run.returncode == 0, run.stderr


def get(url):
    try:
        with urllib.request.urlopen(url, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def test_non_local_address_needs_the_printed_token(cli_env):
    http = free_port()
    live, lines = start_live(cli_env, "--bind", "0.0.0.0", "--port", str(http), "--from", "/nonexistent/live.sock")
    try:
        token = lines[1].split("token:")[1].strip()
        assert len(token) >= 20 and f"?token={token}" in lines[0]
        base = f"http://127.0.0.1:{http}"
        for path in ("/", "/events", "/plotly.min.js", "/?token=wrong", "/?token=%C3%A9", "/?token=%FF"):
            status, body = get(base + path)
            assert status == 401 and b"token required" in body, path
        req = urllib.request.Request(base + "/", headers={"Cookie": "polypod_token=\u00e9".encode().decode("latin-1")})
        try:
            urllib.request.urlopen(req, timeout=10)
            raise AssertionError("a non-ASCII cookie was let in")
        except urllib.error.HTTPError as e:
            assert e.code == 401
        status, body = get(f"{base}/?token={token}")
        assert status == 200 and b"polypod live" in body
        # read-only: no route takes a write
        req = urllib.request.Request(f"{base}/?token={token}", data=b"{}", method="POST")
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(req, timeout=10)
        assert e.value.code == 405
    finally:
        stop(live)


def test_bad_bind_is_one_line(cli_env):
    out = subprocess.run([sys.executable, "-m", "polypod", "live", "--bind", "robot.local"], capture_output=True,
                         text=True, env=cli_env, timeout=60)
    assert out.returncode == 2 and "--bind 'robot.local'" in out.stderr and "Traceback" not in out.stderr


def test_publisher_never_waits_and_serves_each_client_what_it_has_room_for(tmp_path):
    from polypod.firmware import publish
    pub = Publisher(live_socket(tmp_path))
    for k in range(200):                            # nobody connected: nothing to send, nothing waits
        pub.send("state", {"k": k})
    assert (pub.sent, pub.dropped) == (0, 0)
    pub.send("header", {"board": "b", "legs": ["L1"]})
    pub.send("cycle", {"pad": "x" * 70000})         # over a message's size: dropped
    assert pub.dropped == 1
    late = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    late.connect(pub.path)
    late.settimeout(5)
    stalled = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    stalled.connect(pub.path)                       # never reads
    pub.start(100.0)
    assert pub.every_ticks == 20 and pub.due(0) and not pub.due(-1)
    pub.event({"kind": "clamp", "joint": "leg_yaw_1"})
    pub.state(0, {"t_s": 0.0, "gain": float("nan")})
    assert not pub.due(19) and pub.due(20) and pub.clients == 2
    # a page opened mid-run gets the run's header first
    assert json.loads(late.recv(65536)) == {"type": "header", "board": "b", "legs": ["L1"]}
    assert json.loads(late.recv(65536)) == {"type": "state", "t_s": 0.0, "gain": None,
                                            "events": [{"kind": "clamp", "joint": "leg_yaw_1"}]}
    # the stalled client fills its buffer; each message it has no room for is dropped for it
    # alone, and after DROP_CLIENT_AFTER of them in a row it is closed
    t0 = time.monotonic()
    for k in range(1, 5000):
        pub.send("state", {"k": k, "pad": "y" * 50000})
        late.recv(65536)
        if pub.clients == 1:
            break
    assert pub.clients == 1 and time.monotonic() - t0 < 60
    assert pub.dropped >= 1 + publish.DROP_CLIENT_AFTER
    pub.send("state", {"k": -1})
    assert json.loads(late.recv(65536)) == {"type": "state", "k": -1}
    pub.close()
    assert not (tmp_path / "live" / "live.sock").exists()
    assert late.recv(65536) == b""                  # the run ended: the page sees the end
    late.close()
    stalled.close()


def test_live_socket_folder_and_stale_sockets(tmp_path):
    from polypod.firmware.publish import PublishError, default_socket_path
    assert default_socket_path({"RUNTIME_DIRECTORY": "/run/polypod:/run/other"}) == "/run/polypod/live.sock"
    assert default_socket_path({"XDG_RUNTIME_DIR": "/run/user/1000"}) == "/run/user/1000/polypod/live.sock"
    assert default_socket_path({}) == f"/tmp/polypod-{os.getuid()}/live.sock"
    # a folder others may write into: another user could stand in for the run
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    with pytest.raises(PublishError, match="only it can write"):
        Publisher(str(shared / "live.sock"))
    # a socket left by a run that died is replaced; one a run still serves is not taken
    path = live_socket(tmp_path)
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dead.bind(path)
    dead.close()
    first = Publisher(path)
    with pytest.raises(PublishError, match="another run is serving"):
        Publisher(path)
    first.close()
    (tmp_path / "live" / "live.sock").write_text("not a socket")
    with pytest.raises(PublishError, match="not a socket"):
        Publisher(path)


def test_a_run_whose_live_socket_cannot_open_warns_once_and_walks(tmp_path, cli_env):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    out = subprocess.run([sys.executable, "-m", "polypod", "run", "--cycles", "1", "--live-socket",
                          str(shared / "live.sock")], capture_output=True, text=True, env=cli_env, timeout=120)
    assert out.returncode == 0, out.stderr
    warnings = [line for line in (out.stdout + out.stderr).splitlines() if "live state" in line]
    assert len(warnings) == 1 and "walking without live state" in warnings[0]
    assert "summary: 1 cycle" in out.stdout


def test_values_from_the_run_are_shown_as_text_never_as_html(tmp_path, cli_env):
    """A value with markup in it (here a servo's dropped_replies) appears literally on the
    page; no element or script comes of it."""
    http, path = free_port(), live_socket(tmp_path)
    pub = Publisher(path)
    live, _ = start_live(cli_env, "--port", str(http), "--from", path)
    payload = '<img src=x onerror="window.pwned=document.cookie">'
    driver = None
    try:
        pub.send("header", {"board": "b<i>x</i>", "controller": "feedback", "legs": ["L1", "R1"],
                            "joints": ["leg_lift_1"], "rate_hz": 100.0, "backend": "hardware", "terrain": None})
        driver = chromium()
        driver.get(f"http://127.0.0.1:{http}/")

        def shown():
            pub.start(5.0)
            pub.state(0, {"t_s": 1.0, "cycle": 1, "stance": [1, 0], "contact": [1, 0], "goal_deg": [5.0],
                          "present_deg": [4.0], "present_age_s": [0.02], "a_v_deg": 0.0, "a_v_target_deg": 0.0,
                          "ticks": 10, "overruns": 0, "missed_periods": 0,
                          "health": {"servos": {"leg_lift_1": {"voltage_v": 11.9, "dropped_replies": payload,
                                                               "errors": ["<b>overload</b>"]}}}})
            try:
                return driver.execute_script(
                    "const t = document.getElementById('servos');"
                    "return t && t.textContent.includes('onerror') ? {text: t.textContent,"
                    " elements: t.querySelectorAll('img, b, script').length, pwned: window.pwned === undefined,"
                    " run: document.getElementById('run').textContent,"
                    " error: JSON.parse(document.body.dataset.trackingError || 'null')} : null;")
            except Exception:
                return None
        got = wait_for(shown, timeout_s=240.0)
        assert payload in got["text"] and "<b>overload</b>" in got["text"]
        assert got["elements"] == 0 and got["pwned"] is True
        assert "b<i>x</i>" in got["run"]
        assert got["error"] == [1.0]                       # goal 5 - present 4
    finally:
        if driver is not None:
            driver.quit()
        stop(live)
        pub.close()


def test_the_tests_own_runs_never_meet_a_users_default_socket():
    """A user's `polypod run` serves /tmp/polypod-UID/live.sock or $XDG_RUNTIME_DIR/polypod;
    the tests' runs serve in a runtime folder of the tests' own (conftest.py)."""
    import tempfile
    from polypod.firmware.publish import default_socket_path
    path = default_socket_path()
    assert path.startswith(os.path.join(tempfile.gettempdir(), "polypod-tests-runtime-"))
    assert not path.startswith(f"/tmp/polypod-{os.getuid()}/")


def test_a_live_socket_served_by_another_user_is_ignored(monkeypatch):
    """Hostile input 3: a socket another local user made in /tmp/polypod-UID must not feed
    the operator's page: the serving process's user is asked of the kernel (SO_PEERCRED)."""
    import socket as so
    from polypod.cli import live as live_cmd
    assert {0, os.getuid()} <= live_cmd.trusted_uids()
    a, b = so.socketpair(so.AF_UNIX, so.SOCK_SEQPACKET)
    try:
        assert live_cmd.untrusted_peer(a) == ""                       # this user's own run
        monkeypatch.setattr(live_cmd, "trusted_uids", lambda: {os.getuid() + 1})
        why = live_cmd.untrusted_peer(a)
        assert f"served by user ID {os.getuid()} (process {os.getpid()})" in why and "not by you" in why
    finally:
        a.close()
        b.close()


def test_a_full_socket_takes_the_newest_page_and_an_oversized_record_is_said(tmp_path):
    """Hostile input 14: eight clients that connect and wait no longer lock the operator's
    page out of the run (the oldest goes), and a record too large to serve is said once."""
    import logging
    from polypod.firmware import publish

    class Lines(logging.Handler):
        def __init__(self):
            super().__init__()
            self.lines = []

        def emit(self, record):
            self.lines.append(record.getMessage())
    log = logging.getLogger("polypod.test.publish")
    log.setLevel(logging.INFO)     # its own: a command run in-process by an earlier test may have quieted "polypod"
    handler = Lines()
    log.addHandler(handler)
    pub = Publisher(live_socket(tmp_path), log=log)
    idle = []
    for _ in range(publish.MAX_CLIENTS):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        s.connect(pub.path)
        idle.append(s)
    pub.send("header", {"board": "b"})
    pub.state(0, {"t_s": 0.0})                         # accepts the eight
    page = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    page.connect(pub.path)
    page.settimeout(5)
    pub.state(20, {"t_s": 0.2})
    assert pub.clients == publish.MAX_CLIENTS
    assert json.loads(page.recv(65536)) == {"type": "header", "board": "b"}
    assert json.loads(page.recv(65536))["t_s"] == 0.2
    idle[0].settimeout(5)
    assert [m for m in iter(lambda: idle[0].recv(65536), b"")][-1:] != []   # the oldest: served, then closed
    for _ in range(3):
        pub.send("cycle", {"pad": "x" * 70000})
    assert [line for line in handler.lines if "over the 60000 a message carries" in line] == [
        "live state: a cycle record of 70025 bytes is over the 60000 a message carries: not served (the telemetry "
        "and the recording keep it)"]
    pub.close()
    for s in [*idle, page]:
        s.close()


def test_a_request_aiohttp_cannot_parse_is_one_log_line():
    import logging
    from polypod.cli.live import OneLineErrors
    try:
        raise ValueError("Got more than 8190 bytes (9000) when reading Header value is too long.\n" + "x" * 9000)
    except ValueError:
        import sys
        record = logging.LogRecord("aiohttp.server", logging.ERROR, __file__, 1, "Error handling request", (),
                                   sys.exc_info())
    assert OneLineErrors().filter(record)
    text = logging.Formatter().format(record)
    assert "\n" not in text and "Traceback" not in text and len(text) < 300
    assert text.startswith("polypod live: refused a request: ValueError: Got more than 8190 bytes")
