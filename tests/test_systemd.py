"""The robot's job under a real systemd: a Debian 12 root (debootstrap --variant=minbase,
cached), booted with systemd-nspawn, the checkout installed into a venv of the
container's own python3, the virtual robot as a second service (`service install
--virtual`) and the shipped unit walking it. The test changes nothing in the unit:
what it runs is what `polypod service install` writes.

Checked: READY, cycles in the journal, the watchdog fed, real-time scheduling granted,
the live socket readable by the group and by no one else, `systemctl stop` = the safe
stop and exit 0, Restart= after the adapter is pulled, the start limit for a robot
that keeps faulting, `service status` and `uninstall`, and the exposure
`systemd-analyze security` gives (printed; no worse than the unit's first version, 1.0).

Needs root (debootstrap, nspawn); tools/test.sh installs debootstrap and
systemd-container. The root is cached in ~/.cache/polypod-tests (POLYPOD_TEST_CACHE).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

CHECKOUT = Path(__file__).resolve().parents[1]
CACHE = Path(os.environ.get("POLYPOD_TEST_CACHE", Path.home() / ".cache" / "polypod-tests"))
PACKAGES = ["systemd", "systemd-sysv", "udev", "dbus", "python3", "python3-venv"]
BASE = CACHE / ("bookworm-" + "-".join(PACKAGES))
EXPOSURE_BEFORE = 1.0          # `systemd-analyze security` of the unit as first shipped (systemd 252)
# A board file name with every character systemd quotes or expands: the install must escape it.
BOARD_NAME = "my bot $HOME %h 'q\" `x`.toml"
EXEC_LINK = "/opt/polypod tools %h $X/polypod"


def _need_host():
    if os.geteuid() != 0:
        pytest.skip("needs root: debootstrap and systemd-nspawn build and boot the container")
    missing = [t for t in ("debootstrap", "systemd-nspawn", "nsenter") if not shutil.which(t)]
    if missing:
        pytest.fail(f"{', '.join(missing)} not found: run `bash tools/test.sh` as root once (it apt-get installs "
                    "debootstrap and systemd-container), or apt-get install debootstrap systemd-container")


def _base_root() -> Path:
    """The Debian root, built once (about a minute) and kept."""
    if (BASE / "usr/bin/python3").exists() and (BASE / "lib/systemd/systemd").exists():
        return BASE
    CACHE.mkdir(parents=True, exist_ok=True)
    building = CACHE / f".building-{os.getpid()}"
    shutil.rmtree(building, ignore_errors=True)
    done = subprocess.run(["debootstrap", "--variant=minbase", "--include=" + ",".join(PACKAGES), "bookworm",
                           str(building)], capture_output=True, text=True, timeout=1200)
    if done.returncode != 0:
        shutil.rmtree(building, ignore_errors=True)
        pytest.fail(f"debootstrap failed: {done.stdout[-2000:]} {done.stderr[-2000:]}")
    shutil.rmtree(BASE, ignore_errors=True)
    os.rename(building, BASE)
    return BASE


def _wheels(into: Path) -> None:
    """The checkout and what it, the live page and the physics virtual robot need, as wheels for the
    container's pip."""
    into.mkdir(parents=True)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "-w", str(into), f"{CHECKOUT}[live,physics]"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]


class Container:
    def __init__(self, root: Path, log: Path):
        self.root = root
        self.log = open(log, "w")
        # --rlimit: the hard limits a booted machine's PID 1 has (a container's systemd,
        # without CAP_SYS_RESOURCE, cannot raise its own to what the unit grants)
        self.proc = subprocess.Popen(["systemd-nspawn", "-q", "-D", str(root), "-b", "--register=no", "--keep-unit",
                                      "--private-network", "--console=read-only", "--rlimit=RTPRIO=99",
                                      "--rlimit=MEMLOCK=infinity"],
                                     stdin=subprocess.DEVNULL, stdout=self.log, stderr=subprocess.STDOUT)
        self.leader = None
        self.log_path = log
        try:
            self._boot()
        except BaseException:
            self.close()              # a container that did not come up is stopped, never left running
            raise

    def _boot(self) -> None:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and self.leader is None:
            assert self.proc.poll() is None, Path(self.log_path).read_text()[-3000:]
            self.leader = self._init()
            time.sleep(0.2)
        assert self.leader, "systemd-nspawn started no container"
        # On a machine that never ran a container, systemd inside can take a while to open
        # its bus: until then `systemctl` answers nothing on stdout (it cannot connect) and
        # says why on stderr. Ask again until it names a state.
        t_end = time.monotonic() + 240
        while True:
            done = self.sh("systemctl is-system-running --wait", check=False, timeout=180)
            state = done.stdout.strip()
            if state or time.monotonic() > t_end:
                break
            time.sleep(1.0)
        assert state in ("running", "degraded"), (
            state, done.stderr[-1000:], self.sh("systemctl --failed", check=False).stdout,
            Path(self.log_path).read_text(errors="replace")[-3000:])

    def _init(self) -> int | None:
        """The container's PID 1 (systemd), once nspawn's own children have handed over to it."""
        for child in Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split():
            try:
                if Path(f"/proc/{child}/comm").read_text().strip() == "systemd":
                    return int(child)
            except OSError:
                pass
        return None

    def run(self, *argv, check=True, timeout=120, user=None) -> subprocess.CompletedProcess:
        prefix = ["runuser", "-u", user, "--"] if user else []
        done = subprocess.run(["nsenter", "-t", str(self.leader), "-a", *prefix, *argv], capture_output=True,
                              text=True, timeout=timeout)
        if check:
            assert done.returncode == 0, (argv, done.stdout[-3000:], done.stderr[-3000:])
        return done

    def start(self, unit: str) -> None:
        """systemctl start; on failure the assertion carries the unit's journal."""
        done = self.run("systemctl", "start", unit, check=False, timeout=180)
        assert done.returncode == 0, (done.stderr, self.run("journalctl", "-u", unit, "-u", "polypod-virtual",
                                                            "--no-pager", "-n", "60").stdout)

    def sh(self, script: str, **kw) -> subprocess.CompletedProcess:
        return self.run("sh", "-c", script, **kw)

    def show(self, unit: str, *props) -> dict[str, str]:
        out = self.run("systemctl", "show", unit, "--property=" + ",".join(props)).stdout
        return dict(line.split("=", 1) for line in out.splitlines() if "=" in line)

    def journal(self, unit: str, since: str = "") -> str:
        cmd = ["journalctl", "-u", unit, "-o", "cat", "--no-pager"] + (["--cursor", since] if since else [])
        return self.run(*cmd).stdout

    def cursor(self) -> str:
        out = self.run("journalctl", "-n", "0", "--show-cursor", "--no-pager").stdout
        return out.strip().rsplit("cursor: ", 1)[-1]

    def wait_journal(self, unit: str, pattern: str, since: str = "", timeout_s: float = 90) -> str:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            text = self.journal(unit, since)
            if re.search(pattern, text):
                return text
            time.sleep(0.5)
        raise AssertionError(f"{unit}: no {pattern!r} in the journal within {timeout_s} s:\n{text[-3000:]}")

    def wait_state(self, unit: str, key: str, want: str, timeout_s: float = 90) -> dict:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            props = self.show(unit, key, "ActiveState", "SubState", "Result", "NRestarts")
            if props.get(key) == want:
                return props
            time.sleep(0.5)
        raise AssertionError(f"{unit}: {key} is not {want} within {timeout_s} s: {props}\n"
                             f"{self.journal(unit)[-3000:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)       # nspawn asks the container's systemd to power off
            try:
                self.proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                if self.leader:
                    os.kill(self.leader, signal.SIGKILL)    # the container's init: its whole PID namespace goes
                self.proc.kill()
                self.proc.wait()
        if not self.log.closed:
            self.log.close()


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    """A booted container with polypod installed as a service over the virtual robot."""
    _need_host()
    base = _base_root()
    tmp = tmp_path_factory.mktemp("systemd")
    root = tmp / "root"
    subprocess.run(["cp", "-a", "--reflink=auto", str(base), str(root)], check=True, timeout=600)
    _wheels(root / "opt/wheels")
    try:
        ct = Container(root, tmp / "console.log")     # (stopped by itself if it does not come up)
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    try:
        ct.sh("python3 -m venv /opt/polypod && /opt/polypod/bin/pip install -q --no-index --find-links /opt/wheels "
              "'polypod[live,physics]'", timeout=600)
        ct.run("mkdir", "-p", os.path.dirname(EXEC_LINK))
        ct.run("ln", "-s", "/opt/polypod/bin/polypod", EXEC_LINK)
        ct.run("/opt/polypod/bin/polypod", "board", "copy", "centipede12", "/root/" + BOARD_NAME)
        done = ct.run(EXEC_LINK, "service", "install", "--board", "/root/" + BOARD_NAME, "--virtual",
                      "--exec", EXEC_LINK)
        ct.install_report = done.stdout
        yield ct
    finally:
        ct.close()
        shutil.rmtree(root, ignore_errors=True)


def test_install_works_where_no_udevd_runs_and_escapes_what_it_writes(robot):
    report = robot.install_report
    assert "udevd is not running here" in report and "ran systemctl daemon-reload" in report
    assert robot.run("systemd-analyze", "verify", "polypod.service", "polypod-virtual.service").returncode == 0
    # systemd reads back exactly the program and the board that were given, quotes and all
    exec_start = robot.show("polypod.service", "ExecStart")["ExecStart"]
    assert f"path={EXEC_LINK} ;" in exec_start, exec_start
    env = robot.run("systemctl", "show-environment").stdout   # the manager's own: not the unit's
    assert "POLYPOD_BOARD" not in env


def test_the_service_walks_feeds_the_watchdog_and_runs_real_time(robot):
    start = robot.cursor()
    robot.start("polypod.service")                                  # Type=notify: returns after READY=1
    props = robot.show("polypod.service", "ActiveState", "SubState", "StatusText", "MainPID", "NRestarts")
    assert (props["ActiveState"], props["SubState"], props["StatusText"]) == ("active", "running", "walking")
    assert robot.show("polypod-virtual.service", "ActiveState")["ActiveState"] == "active"
    text = robot.wait_journal("polypod.service", r"cycle 2: gamma", since=start)
    board = f"/run/polypod-virtual/{BOARD_NAME}"
    assert "run: centipede12 on the hardware" in text and "cycle 1: gamma" in text
    assert "real-time: SCHED_FIFO priority 50, memory " in text, text
    # LimitMEMLOCK=infinity raises the hard limit, which takes CAP_SYS_RESOURCE in the
    # container's systemd: where the host's sandbox withholds it, the one warning says so
    hard_memlock = robot.run("sh", "-c", "ulimit -H -l").stdout.strip()
    if hard_memlock == "unlimited":
        assert "memory locked" in text
    else:
        print(f"container's hard RLIMIT_MEMLOCK is {hard_memlock} kB: memory locking checked as refused")
        assert "memory not locked" in text and "LimitMEMLOCK=infinity" in text
    assert "late p99 n/a" not in text                                  # the wall clock: lateness is measured
    pid = props["MainPID"]
    assert robot.show("polypod.service", "MainPID")["MainPID"] == pid, robot.journal("polypod.service")
    cmdline = robot.run("cat", f"/proc/{pid}/cmdline").stdout.split("\0")
    assert cmdline[cmdline.index("--board") + 1] == board            # the env file's quoting, read by systemd
    policy = robot.run("/opt/polypod/bin/python", "-c", f"import os; print(os.sched_getscheduler({pid}))").stdout
    assert int(policy) == os.SCHED_FIFO
    fed = robot.show("polypod.service", "WatchdogTimestampMonotonic")["WatchdogTimestampMonotonic"]
    time.sleep(2.5)                                                    # WatchdogSec=2: fed every second
    again = robot.show("polypod.service", "WatchdogTimestampMonotonic", "ActiveState", "NRestarts")
    assert int(again["WatchdogTimestampMonotonic"]) > int(fed) and again["ActiveState"] == "active"
    assert again["NRestarts"] == "0"


def test_the_live_state_reaches_the_group_and_no_one_else(robot):
    robot.sh("id pilot >/dev/null 2>&1 || useradd --create-home --groups polypod pilot")
    robot.run("systemd-run", "--unit=live-page", "--uid=pilot", "/opt/polypod/bin/polypod", "live",
              "--port", "8080")
    read = ("import json, time, urllib.request\n"
            "for _ in range(60):\n"
            "    try:\n"
            "        r = urllib.request.urlopen('http://127.0.0.1:8080/events', timeout=20)\n"
            "        break\n"
            "    except OSError: time.sleep(0.5)\n"
            "header = None\n"       # in the backlog, or pushed once `polypod live` has reached the run
            "for line in r:\n"
            "    if line.startswith(b'data:'):\n"
            "        msg = json.loads(line[5:])\n"
            "        header = header or (msg['header'] if msg['type'] == 'hello' else\n"
            "                            msg if msg['type'] == 'header' else None)\n"
            "        if header and msg['type'] == 'state': break\n"
            "print(json.dumps({'header': header, 'state': msg['type']}))\n")
    seen = json.loads(robot.run("/opt/polypod/bin/python", "-c", read, timeout=120).stdout)
    assert seen["header"]["board"] == "centipede12" and seen["header"]["backend"] == "hardware"
    assert seen["state"] == "state"
    mode = robot.run("stat", "-c", "%U %G %a", "/run/polypod", "/run/polypod/live.sock").stdout.split("\n")
    assert mode[:2] == ["polypod polypod 750", "polypod polypod 660"]
    # another local user can neither read the run nor stand in for it
    probe = ("import socket\n"
             "s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)\n"
             "for op in (lambda: s.connect('/run/polypod/live.sock'), lambda: s.bind('/run/polypod/fake.sock')):\n"
             "    try: op(); print('allowed')\n"
             "    except PermissionError: print('refused')\n")
    assert robot.run("/opt/polypod/bin/python", "-c", probe, user="nobody").stdout.split() == ["refused", "refused"]
    robot.run("systemctl", "stop", "live-page")


def test_systemctl_stop_is_the_safe_stop_and_a_clean_exit(robot):
    start = robot.cursor()
    robot.run("systemctl", "stop", "polypod.service", timeout=60)
    text = robot.journal("polypod.service", since=start)
    assert "stopping (SIGINT): ramp to the neutral pose" in text and "torque off" in text, text
    assert re.search(r"summary: .* stop: SIGINT", text), text
    props = robot.show("polypod.service", "ActiveState", "Result", "ExecMainStatus")
    assert (props["ActiveState"], props["Result"], props["ExecMainStatus"]) == ("inactive", "success", "0")
    status = robot.run("/opt/polypod/bin/polypod", "service", "status", check=False)
    assert status.returncode == 1 and "polypod.service: inactive (dead)" in status.stdout
    assert "last stop: SIGINT (at " in status.stdout and "(the virtual robot" in status.stdout


def test_the_adapter_pulled_is_a_safe_stop_and_systemd_restarts_it(robot):
    robot.start("polypod.service")
    start = robot.cursor()
    robot.wait_journal("polypod.service", r"cycle 1: gamma", since=start)
    restarts = int(robot.show("polypod.service", "NRestarts")["NRestarts"])
    robot.run("systemctl", "stop", "polypod-virtual.service")        # the USB adapter pulled out
    text = robot.wait_journal("polypod.service", r"ERROR: safe stop: ", since=start)
    # Restart=on-failure: systemd starts it again (and Wants= brings the virtual robot back)
    props = robot.wait_state("polypod.service", "NRestarts", str(restarts + 1), timeout_s=60)
    robot.wait_state("polypod.service", "SubState", "running", timeout_s=90)
    robot.wait_journal("polypod.service", r"cycle 1: gamma(?s:.*)Started|Started(?s:.*)cycle 1: gamma", since=start)
    assert "exit" in text or "safe stop" in text, props


def test_a_robot_that_keeps_faulting_hits_the_start_limit(robot):
    robot.run("systemctl", "stop", "polypod.service", "polypod-virtual.service", timeout=60)
    # the adapter stays out: the virtual robot's start is skipped (a runtime drop-in, gone at reboot)
    robot.sh("mkdir -p /run/systemd/system/polypod-virtual.service.d && printf '[Unit]\\n"
             "ConditionPathExists=/the-adapter-is-plugged-in\\n' > /run/systemd/system/polypod-virtual.service.d/"
             "out.conf && systemctl daemon-reload")
    start = robot.cursor()
    try:
        robot.run("systemctl", "start", "polypod.service", check=False, timeout=120)
        # StartLimitBurst=5 in StartLimitIntervalSec=60: the fifth failure is the last start
        text = robot.wait_journal("polypod.service", "Start request repeated too quickly", since=start,
                                  timeout_s=120)
        props = robot.show("polypod.service", "ActiveState", "NRestarts")
        assert props["ActiveState"] == "failed" and text.count("polypod: error: bus dxl serial device") == 5, text
        time.sleep(5)                                                  # RestartSec=3: no sixth try
        assert robot.show("polypod.service", "NRestarts") == {"NRestarts": props["NRestarts"]}
    finally:
        robot.sh("rm -r /run/systemd/system/polypod-virtual.service.d && systemctl daemon-reload")
        robot.run("systemctl", "reset-failed", "polypod.service", check=False)


def test_the_exposure_is_no_worse_than_before(robot):
    out = robot.run("systemd-analyze", "security", "--no-pager", "polypod.service").stdout
    m = re.search(r"Overall exposure level for polypod\.service: (\d+\.\d+)", out)
    assert m, out[-2000:]
    exposure = float(m.group(1))
    print(f"systemd-analyze security polypod.service: exposure {exposure} (first version {EXPOSURE_BEFORE})")
    assert exposure <= EXPOSURE_BEFORE, out


def test_the_service_walks_the_virtual_robot_in_physics(robot):
    robot.run("systemctl", "stop", "polypod.service", "polypod-virtual.service", timeout=60)
    done = robot.run(EXEC_LINK, "service", "install", "--board", "/root/" + BOARD_NAME, "--virtual", "--physics",
                     "--terrain", "flat", "--exec", EXEC_LINK)
    assert done.returncode == 0
    assert "--physics --terrain flat" in robot.run("cat", "/etc/polypod/virtual.env").stdout
    start = robot.cursor()
    robot.start("polypod.service")                                  # Wants= starts the virtual robot first
    robot.wait_journal("polypod-virtual.service", r"in physics on flat", since=start)
    virtual_pid = robot.show("polypod-virtual.service", "MainPID")["MainPID"]
    policy = robot.run("/opt/polypod/bin/python", "-c",
                       f"import os; print(os.sched_getscheduler({virtual_pid}), os.sched_getparam({virtual_pid}))")
    assert policy.stdout.split()[0] == str(os.SCHED_FIFO) and "sched_priority=40" in policy.stdout, policy.stdout
    # the virtual motion capture reaches the firmware: each cycle has its displacement
    text = robot.wait_journal("polypod.service", r"cycle 1: gamma", since=start, timeout_s=120)
    assert re.search(r"cycle 1: gamma [0-9.]+, A_v [0-9.]+ deg -> [0-9.]+ deg, displacement \+0\.\d+ BL", text), text
    robot.run("systemctl", "stop", "polypod.service", timeout=60)   # the walk ends: its track is written
    t_end = time.monotonic() + 10
    while robot.run("test", "-s", "/run/polypod-virtual/tracking.csv", check=False).returncode and \
            time.monotonic() < t_end:
        time.sleep(0.2)
    rows = robot.run("cat", "/run/polypod-virtual/tracking.csv").stdout.splitlines()[2:]
    x = [float(r.split(",")[1]) for r in rows]
    assert x[-1] - x[0] > 0.2, rows[-3:]             # a gait cycle on flat ground: about 0.4 m
    assert "cannot keep up" not in robot.journal("polypod-virtual.service", since=start)


def test_uninstall_keeps_the_board_unless_purged(robot):
    out = robot.run("/opt/polypod/bin/polypod", "service", "uninstall").stdout
    assert "removed /etc/systemd/system/polypod.service" in out and "kept /etc/polypod" in out
    assert robot.run("test", "-e", "/etc/polypod/" + BOARD_NAME, check=False).returncode == 0
    assert robot.show("polypod.service", "LoadState")["LoadState"] == "not-found"
    robot.run("/opt/polypod/bin/polypod", "service", "uninstall", "--purge")
    assert robot.run("test", "-e", "/etc/polypod", check=False).returncode == 1
