"""`polypod live`: a real `polypod run` publishes, a real `polypod live` serves, headless
Chromium shows the contact map and the gamma history growing while the run goes on.
Where the browser cannot be had the test fails saying how to install it."""
import json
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


def test_page_shows_the_run_as_it_goes(tmp_path, cli_env):
    http, udp = free_port(), free_port(socket.SOCK_DGRAM)
    tel = tmp_path / "run.jsonl"
    live, _ = start_live(cli_env, "--port", str(http), "--from-port", str(udp))
    run = subprocess.Popen([sys.executable, "-m", "polypod", "run", "--realtime", "--cycles", "0", "--terrain", "flat",
                            "--live-port", str(udp), "--telemetry", str(tel), "--set", "gait.period_s=0.5",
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
                 " stance: document.getElementById('stance').data[0].z} : null; } catch (e) { return null; }")
        first = wait_for(lambda: (lambda p: p if p and len(p["cycles"]) >= 2 and p["t"] else None)(js(probe)),
                         timeout_s=240.0)
        later = wait_for(lambda: (lambda p: p if len(p["cycles"]) >= len(first["cycles"]) + 2
                                  and p["t"][-1] > first["t"][-1] + 1.0 else None)(js(probe)))
        legs = read_telemetry(str(tel))[0]["legs"]
        assert len(later["z"]) == len(later["stance"]) == len(legs)       # legs x time, stance beside contact
        assert all(v in (0, 1, None) for row in later["z"] for v in row)
        stance = {v for row in later["stance"] for v in row}
        assert {0, 1} <= stance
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
    live, lines = start_live(cli_env, "--bind", "0.0.0.0", "--port", str(http), "--from-port",
                             str(free_port(socket.SOCK_DGRAM)))
    try:
        token = lines[1].split("token:")[1].strip()
        assert len(token) >= 20 and f"?token={token}" in lines[0]
        base = f"http://127.0.0.1:{http}"
        for path in ("/", "/events", "/plotly.min.js", "/?token=wrong"):
            status, body = get(base + path)
            assert status == 403 and b"token required" in body, path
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


def test_publisher_never_waits_and_drops_when_nobody_listens():
    port = free_port(socket.SOCK_DGRAM)          # nobody listens there
    pub = Publisher(port)
    for k in range(2000):
        pub.send("state", {"k": k, "pad": "x" * 1000})
    assert pub.sent + pub.dropped == 2000
    too_big = Publisher(port)
    too_big.send("cycle", {"pad": "x" * 70000})
    assert (too_big.sent, too_big.dropped) == (0, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(5)
        pub = Publisher(rx.getsockname()[1], state_hz=5.0)
        pub.start(100.0)
        assert pub.every_ticks == 20 and pub.due(0) and not pub.due(-1)
        pub.event({"kind": "clamp", "joint": "leg_yaw_1"})
        pub.state(0, {"t_s": 0.0, "gain": float("nan")})
        assert not pub.due(19) and pub.due(20)
        msg = json.loads(rx.recv(65536))
        assert msg == {"type": "state", "t_s": 0.0, "gain": None, "events": [{"kind": "clamp", "joint": "leg_yaw_1"}]}
