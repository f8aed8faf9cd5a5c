"""The systemd side: notifications on a real AF_UNIX datagram socket, the unit file
(parsed and checked by systemd-analyze verify), the udev rule, and the install."""
from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from polypod import boards
from polypod.cli import main
from polypod.cli import service as service_cmd
from polypod.cli.sdnotify import Notifier

DEPLOY = service_cmd.DEPLOY


# ---------------------------------------------------------------- helpers
@pytest.fixture
def notify_socket(tmp_path, monkeypatch):
    """A bound datagram socket standing in for systemd's; NOTIFY_SOCKET points at it."""
    path = tmp_path / "notify.sock"
    assert len(str(path)) < 100  # sun_path limit
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.setblocking(False)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    monkeypatch.delenv("WATCHDOG_USEC", raising=False)
    yield sock
    sock.close()


def received(sock) -> list[str]:
    out = []
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def run_cli(module, argv: list[str]) -> int:
    """Parse argv with only `module` registered, as polypod.cli does, and run the handler."""
    parser = argparse.ArgumentParser(prog="polypod")
    module.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def parse_unit(text: str) -> dict[str, list[tuple[str, str]]]:
    """systemd's unit syntax: [Section], Key=Value, repeated keys allowed, '#' comments."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for line in text.splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), [])
            continue
        key, _, value = line.partition("=")
        current.append((key.strip(), value.strip()))
    return sections


def values(section, key) -> list[str]:
    return [v for k, v in section if k == key]


# ---------------------------------------------------------------- notifications
def test_ready_status_watchdog_stopping_reach_the_socket(notify_socket, monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    clock = FakeClock()
    n = Notifier.from_env(clock=clock)
    assert n.enabled and n.watchdog_interval_s == 2.0 and n.feed_interval_s == 1.0
    n.ready()
    n.status("walking\ncycle 3")
    n.watchdog()
    n.stopping()
    assert received(notify_socket) == ["READY=1", "STATUS=walking cycle 3", "WATCHDOG=1", "STOPPING=1"]


def test_watchdog_is_fed_once_per_half_interval(notify_socket, monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    clock = FakeClock()
    n = Notifier.from_env(clock=clock)
    fed = []
    for _ in range(300):          # a 100 Hz loop for 3 s
        n.watchdog()
        fed += received(notify_socket)
        clock.t += 0.01
    assert fed == ["WATCHDOG=1"] * len(fed)
    assert 3 <= len(fed) <= 4     # at 0, 1, 2 (and 3) s: not 300


def test_abstract_socket_address(monkeypatch):
    name = f"polypod-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(5)
    try:
        n = Notifier.from_env({"NOTIFY_SOCKET": "@" + name})
        n.ready()
        assert sock.recv(100) == b"READY=1"
    finally:
        sock.close()


def test_no_notify_socket_is_a_no_op():
    n = Notifier.from_env({})
    assert not n.enabled and n.feed_interval_s is None
    assert n.send("READY=1") is False
    n.ready(), n.watchdog(), n.status("x"), n.stopping()  # nothing to raise


def test_watchdog_for_another_pid_is_not_ours(notify_socket, monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    n = Notifier.from_env()
    n.watchdog()
    assert n.feed_interval_s is None and received(notify_socket) == []
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = Notifier.from_env()
    n.watchdog()
    assert received(notify_socket) == ["WATCHDOG=1"]


def test_a_vanished_socket_never_raises(tmp_path):
    n = Notifier(str(tmp_path / "gone.sock"), 2_000_000)
    assert n.send("READY=1") is False
    n.watchdog()
    assert "gone.sock" in n.last_error


def _firmware_run(board, notifier, late: bool) -> list[str]:
    from polypod.firmware.runtime import Firmware
    from polypod.hal.loopback import LoopbackHal, ManualClock

    class LateClock(ManualClock):
        """Every sleep wakes 1.5 periods after its deadline: the loop misses every deadline."""
        def sleep_until(self, deadline_s):
            self.t = max(self.t, deadline_s + 1.5 * board.loop.period_s)

    hal = LoopbackHal(board, clock=LateClock() if late else ManualClock())
    notifier.clock = hal.clock.now_s  # the loop's virtual time paces the feeding
    Firmware(board, hal, notifier=notifier).run(cycles=1)
    return hal


def test_firmware_notifies_ready_feeds_watchdog_and_stops(notify_socket, monkeypatch, board8):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    _firmware_run(board8, Notifier.from_env(), late=False)
    msgs = received(notify_socket)
    assert msgs[0] == "READY=1" and msgs[-1] == "STOPPING=1"
    assert any(m.startswith("STATUS=") for m in msgs)
    feeds = msgs.count("WATCHDOG=1")
    assert 4 <= feeds <= 8  # one 6 s cycle fed every 1 s of loop time


def test_firmware_starves_the_watchdog_when_it_misses_deadlines(notify_socket, monkeypatch, board8):
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    _firmware_run(board8, Notifier.from_env(), late=True)
    msgs = received(notify_socket)
    assert "READY=1" in msgs and msgs[-1] == "STOPPING=1"
    assert "WATCHDOG=1" not in msgs


@pytest.mark.slow
def test_the_service_process_notifies_and_stops_on_sigint(tmp_path, cli_env):
    """What systemd sees: the real `polypod run` process (simulated robot, so no
    hardware), READY=1, WATCHDOG=1 while walking, then KillSignal=SIGINT: STOPPING=1
    and a clean exit (the unit's Restart=on-failure does not restart it)."""
    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(60)
    env = dict(cli_env, NOTIFY_SOCKET=str(path), WATCHDOG_USEC="200000")
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "run", "--board", "centipede8", "--terrain", "flat",
                             "--cycles", "0"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            cwd=Path(__file__).resolve().parents[1])
    try:
        seen = []
        while "WATCHDOG=1" not in seen:
            seen.append(sock.recv(4096).decode())
        assert seen[0] == "READY=1"
        proc.send_signal(signal.SIGINT)
        while seen[-1] != "STOPPING=1":
            seen.append(sock.recv(4096).decode())
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
        sock.close()


# ---------------------------------------------------------------- unit, rule, env
def test_unit_file_has_the_required_settings():
    unit = parse_unit((DEPLOY / "polypod.service").read_text())
    s = unit["Service"]
    one = {k: v for k, v in s}
    assert one["Type"] == "notify"
    assert float(one["WatchdogSec"]) > 0
    assert one["Restart"] == "on-failure"
    assert one["User"] == "polypod" and one["User"] != "root"
    assert {"dialout", "i2c"} <= set(one["SupplementaryGroups"].split())
    assert one["EnvironmentFile"] == "/etc/polypod/polypod.env"
    argv = one["ExecStart"].split()
    assert argv[1:3] == ["run", "--hardware"]
    assert argv[argv.index("--board") + 1] == "${POLYPOD_BOARD}"
    assert argv[argv.index("--cycles") + 1] == "0"
    assert one["NotifyAccess"] == "main"
    for key, want in {"NoNewPrivileges": "yes", "ProtectSystem": "strict", "ProtectHome": "yes",
                      "PrivateTmp": "yes", "DevicePolicy": "closed", "RestrictAddressFamilies": "AF_UNIX"}.items():
        assert one[key] == want, key
    # the devices the firmware needs stay reachable
    assert "PrivateDevices" not in one
    assert {"char-ttyUSB rw", "char-i2c rw"} <= set(values(s, "DeviceAllow"))
    assert one.get("StandardOutput", "journal") == "journal"
    assert values(unit["Install"], "WantedBy") == ["multi-user.target"]


def test_env_file_names_a_board_that_loads():
    env = dict(line.split("=", 1) for line in (DEPLOY / "polypod.env").read_text().splitlines()
               if line and not line.startswith("#"))
    assert boards.load_board(env["POLYPOD_BOARD"]).name == env["POLYPOD_BOARD"]
    assert "POLYPOD_ARGS" in env


def test_udev_rule_sets_ftdi_latency_to_1_ms():
    rules = [line for line in (DEPLOY / "99-polypod-usb-latency.rules").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert len(rules) == 1
    pairs = re.findall(r'\s*([A-Z]+(?:\{\w+\})?)(==|=)"([^"]*)"\s*(?:,|$)', rules[0])
    assert "".join(f'{k}{op}"{v}", ' for k, op, v in pairs)[:-2] == rules[0].strip()  # nothing unparsed
    assert pairs == [("ACTION", "==", "add"), ("SUBSYSTEM", "==", "usb-serial"), ("DRIVER", "==", "ftdi_sio"),
                     ("ATTR{latency_timer}", "=", "1")]


# ---------------------------------------------------------------- install
@pytest.fixture
def fake_polypod() -> Path:
    """An executable outside /tmp (the unit's PrivateTmp=yes hides /tmp: install refuses it)."""
    import tempfile
    with tempfile.TemporaryDirectory(dir="/dev/shm", prefix="polypod-test-") as d:
        exe = Path(d) / "bin" / "polypod"
        exe.parent.mkdir()
        exe.write_text("#!/bin/sh\nexit 0\n")
        exe.chmod(0o755)
        yield exe


def test_install_into_a_root_and_systemd_analyze_verify(tmp_path, fake_polypod, capsys):
    root = tmp_path / "root"
    assert run_cli(service_cmd, ["service", "install", "--board", "centipede8", "--root", str(root),
                                 "--exec", str(fake_polypod)]) == 0
    unit_path = root / "etc/systemd/system/polypod.service"
    unit = parse_unit(unit_path.read_text())
    assert dict(unit["Service"])["ExecStart"].split()[0] == str(fake_polypod)
    assert (root / "etc/udev/rules.d/99-polypod-usb-latency.rules").read_text() == \
        (DEPLOY / "99-polypod-usb-latency.rules").read_text()
    env = (root / "etc/polypod/polypod.env").read_text()
    assert "POLYPOD_BOARD=/etc/polypod/centipede8.toml\n" in env
    assert boards.load_board(str(root / "etc/polypod/centipede8.toml")).name == "centipede8"
    assert stat.S_IMODE(unit_path.stat().st_mode) == 0o644
    # The installed unit (ExecStart = an existing executable) passes systemd's own check,
    # with no warnings either (an unknown key would be a warning on stderr, rc 0).
    done = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr.strip() == "", done.stderr
    assert "sysusers" in capsys.readouterr().out


def test_sysusers_file_creates_the_user_in_its_groups(tmp_path, fake_polypod):
    root = tmp_path / "root"
    service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod))
    done = subprocess.run(["systemd-sysusers", "--root", str(root)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    passwd = {line.split(":")[0]: line.split(":") for line in (root / "etc/passwd").read_text().splitlines()}
    groups = {line.split(":")[0]: line.split(":") for line in (root / "etc/group").read_text().splitlines()}
    assert passwd["polypod"][5] == "/var/lib/polypod" and passwd["polypod"][6].endswith("nologin")
    assert int(passwd["polypod"][2]) < 1000  # a system user
    for g in ("dialout", "i2c"):
        assert "polypod" in groups[g][3].split(",")


def test_reinstall_keeps_a_hand_edited_board_and_env(tmp_path, fake_polypod):
    root = tmp_path / "root"
    src = boards.resolve("centipede8")
    service_cmd.install(src, root, str(fake_polypod))
    board_copy = root / "etc/polypod/centipede8.toml"
    board_copy.write_text(board_copy.read_text().replace("rate_hz = 100.0", "rate_hz = 50.0"))
    env = root / "etc/polypod/polypod.env"
    env.write_text(env.read_text().replace("POLYPOD_ARGS=", "POLYPOD_ARGS=--log-level debug"))
    report = service_cmd.install(src, root, str(fake_polypod))
    assert "rate_hz = 50.0" in board_copy.read_text()
    assert any(line.startswith("kept") for line in report)
    assert "POLYPOD_ARGS=--log-level debug" in env.read_text()
    service_cmd.install(src, root, str(fake_polypod), force=True)
    assert "rate_hz = 100.0" in board_copy.read_text()


def test_install_copies_the_calibration_beside_the_board(tmp_path, fake_polypod):
    src = tmp_path / "mybot.toml"
    src.write_text(boards.resolve("centipede8").read_text())
    boards.calibration_path_for(src).write_text(boards.format_calibration({"leg_yaw_2": 3.0}, {"L1": 60}, {}))
    root = tmp_path / "root"
    service_cmd.install(src, root, str(fake_polypod))
    b = boards.load_board(str(root / "etc/polypod/mybot.toml"))
    assert b.legs[0].threshold_counts == 60 and b.calibration_path.endswith("mybot.calibration.toml")


def _fake_bin(tmp_path, names, fail=()):
    """Real executables that log their argv: the install runs them as it would the real ones."""
    bindir, log = tmp_path / "fakebin", tmp_path / "calls.log"
    bindir.mkdir(exist_ok=True)
    for name in names:
        p = bindir / name
        p.write_text(f'#!/bin/sh\necho "{name} $*" >> {log}\n' + ("echo 'boom: no such group' >&2\nexit 9\n"
                                                                   if name in fail else "exit 0\n"))
        p.chmod(0o755)
    return bindir, log


def test_real_install_creates_the_user_and_reloads(tmp_path, fake_polypod, monkeypatch):
    bindir, log = _fake_bin(tmp_path, ["systemd-sysusers", "systemctl", "udevadm"])
    monkeypatch.setenv("PATH", str(bindir))
    monkeypatch.setattr(service_cmd, "systemd_running", lambda: True)
    root = tmp_path / "root"
    service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod), real=True)
    calls = log.read_text().splitlines()
    assert calls[0] == f"systemd-sysusers {root}/etc/sysusers.d/polypod.conf"
    assert calls[1:] == ["systemctl daemon-reload", "udevadm control --ping", "udevadm control --reload-rules",
                         "udevadm trigger --action=add --subsystem-match=usb-serial"]


def test_where_neither_systemd_nor_udevd_runs_the_install_says_when_it_takes_effect(tmp_path, fake_polypod,
                                                                                    monkeypatch):
    """A container or an image being built: nothing to reload, and the install still succeeds."""
    bindir, log = _fake_bin(tmp_path, ["systemd-sysusers", "systemctl", "udevadm"], fail=("udevadm",))
    monkeypatch.setenv("PATH", str(bindir))
    monkeypatch.setattr(service_cmd, "systemd_running", lambda: False)
    report = service_cmd.install(boards.resolve("centipede8"), tmp_path / "root", str(fake_polypod), real=True)
    calls = log.read_text().splitlines()
    assert calls[1:] == ["udevadm control --ping"]                 # asked, found none, reloaded nothing
    assert any("systemd is not running here" in line and "next boot" in line for line in report)
    assert any("udevd is not running here" in line for line in report)


def test_real_install_falls_back_to_useradd(tmp_path, fake_polypod, monkeypatch):
    bindir, log = _fake_bin(tmp_path, ["groupadd", "useradd", "usermod", "systemctl", "udevadm"])
    monkeypatch.setenv("PATH", str(bindir))
    monkeypatch.setattr(service_cmd, "systemd_running", lambda: True)
    monkeypatch.setattr(service_cmd, "_user_exists", lambda name: False)
    service_cmd.install(boards.resolve("centipede8"), tmp_path / "root", str(fake_polypod), real=True)
    calls = log.read_text().splitlines()
    assert "groupadd -f --system i2c" in calls
    useradd = next(c for c in calls if c.startswith("useradd"))
    assert "--system" in useradd and "--groups dialout,i2c polypod" in useradd


def test_a_failing_command_is_one_line(tmp_path, fake_polypod, monkeypatch):
    bindir, _ = _fake_bin(tmp_path, ["systemd-sysusers", "systemctl", "udevadm"], fail=("systemd-sysusers",))
    monkeypatch.setenv("PATH", str(bindir))
    with pytest.raises(service_cmd.InstallError) as e:
        service_cmd.install(boards.resolve("centipede8"), tmp_path / "root", str(fake_polypod), real=True)
    assert "systemd-sysusers" in str(e.value) and "boom" in str(e.value) and "\n" not in str(e.value)


def test_installing_to_slash_needs_root_or_a_root_dir(monkeypatch, fake_polypod):
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    with pytest.raises(service_cmd.InstallError, match="--root"):
        run_cli(service_cmd, ["service", "install", "--board", "centipede8", "--exec", str(fake_polypod)])


def test_a_polypod_in_a_home_folder_is_refused(tmp_path):
    with pytest.raises(service_cmd.InstallError, match="ProtectHome|home folder"):
        run_cli(service_cmd, ["service", "install", "--board", "centipede8", "--root", str(tmp_path / "r"),
                              "--exec", "/home/pi/.local/bin/polypod"])
    assert not (tmp_path / "r").exists()


def test_a_bad_board_is_refused_before_any_file(tmp_path, fake_polypod):
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot]\nname = 'x'\n")
    root = tmp_path / "root"
    with pytest.raises(boards.BoardError):
        run_cli(service_cmd, ["service", "install", "--board", str(bad), "--root", str(root),
                              "--exec", str(fake_polypod)])
    assert not root.exists()



@pytest.mark.parametrize("where", ["/tmp/venv/bin/polypod", "/var/tmp/polypod/bin/polypod"])
def test_a_polypod_under_tmp_is_refused_naming_private_tmp(tmp_path, where):
    with pytest.raises(service_cmd.InstallError, match="PrivateTmp=yes") as e:
        run_cli(service_cmd, ["service", "install", "--board", "centipede8", "--root", str(tmp_path / "r"),
                              "--exec", where])
    assert where in str(e.value) and "\n" not in str(e.value) and not (tmp_path / "r").exists()


@pytest.mark.slow
def test_invoked_by_its_absolute_path_with_polypod_not_on_path_the_unit_runs_it(tmp_path, cli_env):
    polypod = Path(sys.executable).parent / "polypod"          # this venv's console script
    env = {**cli_env, "PATH": "/usr/bin:/bin"}                  # no venv on PATH
    assert subprocess.run(["sh", "-c", "command -v polypod"], env=env, capture_output=True).returncode != 0
    r = subprocess.run([str(polypod), "service", "install", "--board", "centipede8", "--root", str(tmp_path / "r")],
                       env=env, capture_output=True, text=True, timeout=60)
    if str(polypod.resolve()).startswith(tuple(prefix for prefix, _ in service_cmd.HIDDEN)):
        # a checkout under /tmp or /home: found, and refused for the sandbox, not "not on PATH"
        assert r.returncode == 2 and f"{polypod}: the service cannot run" in r.stderr, r.stderr
        return
    assert r.returncode == 0, r.stderr
    unit = (tmp_path / "r/etc/systemd/system/polypod.service").read_text()
    assert f"ExecStart={polypod} " in unit


# ---------------------------------------------------------------- quoting, the root, virtual, uninstall, status
def test_values_are_quoted_and_escaped_by_systemds_rules():
    assert service_cmd.unit_program("--exec", "/opt/polypod/bin/polypod") == "/opt/polypod/bin/polypod"
    # specifier %h would be expanded by systemd (a variable is not, in the program); a quote would end it
    assert service_cmd.unit_program("--exec", '/opt/a b%h$X"q\\z') == '"/opt/a b%%h$X\\"q\\\\z"'
    assert service_cmd.env_value("board", "/etc/polypod/c12.toml") == "/etc/polypod/c12.toml"
    assert service_cmd.env_value("board", '/etc/my bot $HOME "q" `x` \\.toml') == \
        '"/etc/my bot \\$HOME \\"q\\" \\`x\\` \\\\.toml"'
    for bad in ("/etc/polypod/a\nPOLYPOD_ARGS=--fake", "/opt/x\r/polypod", "/opt/\x7f"):
        with pytest.raises(service_cmd.InstallError, match="control characters"):
            service_cmd.env_value("board file", bad)


def test_an_exec_path_systemd_would_expand_is_escaped_and_verifies(tmp_path):
    import tempfile
    with tempfile.TemporaryDirectory(dir="/dev/shm", prefix="polypod test %h $X ") as d:
        exe = Path(d) / "polypod"
        exe.write_text("#!/bin/sh\nexit 0\n")
        exe.chmod(0o755)
        root = tmp_path / "root"
        service_cmd.install(boards.resolve("centipede8"), root, str(exe))
        unit_path = root / "etc/systemd/system/polypod.service"
        assert f'ExecStart="{d.replace("%", "%%")}/polypod" run --hardware' in unit_path.read_text()
        done = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit_path)], capture_output=True,
                              text=True)
        assert done.returncode == 0 and done.stderr.strip() == "", done.stderr   # it found the program


def test_a_board_name_with_a_newline_is_refused_before_any_file(tmp_path, fake_polypod):
    src = tmp_path / "bad\nPOLYPOD_ARGS=--set x.toml"
    src.write_text(boards.resolve("centipede8").read_text())
    root = tmp_path / "root"
    with pytest.raises(service_cmd.InstallError, match="control characters"):
        service_cmd.install(src, root, str(fake_polypod))
    assert not root.exists()


def test_nothing_is_written_through_a_link_out_of_the_root(tmp_path, fake_polypod):
    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    (root / "etc/systemd").symlink_to(outside)            # a link in the image pointing at the host
    with pytest.raises(service_cmd.InstallError, match="outside --root"):
        service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod))
    assert list(outside.iterdir()) == []


def test_virtual_adds_the_emulator_unit_and_a_drop_in(tmp_path, fake_polypod):
    root = tmp_path / "root"
    service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod), virtual=True)
    units = root / "etc/systemd/system"
    virtual = parse_unit((units / "polypod-virtual.service").read_text())
    argv = dict(virtual["Service"])["ExecStart"].split()
    assert argv[:2] == [str(fake_polypod), "emulate"] and argv[argv.index("--dir") + 1] == "/run/polypod-virtual"
    dropin = parse_unit((units / "polypod.service.d/virtual.conf").read_text())
    assert values(dropin["Service"], "DeviceAllow") == ["char-pts rw"]
    assert values(dropin["Unit"], "Wants") == ["polypod-virtual.service"]
    env = (root / "etc/polypod/virtual.env").read_text()
    assert "POLYPOD_VIRTUAL_BOARD=/etc/polypod/centipede8.toml\n" in env
    assert "POLYPOD_BOARD=/run/polypod-virtual/centipede8.toml\n" in env
    done = subprocess.run(["systemd-analyze", "verify", "--man=no", str(units / "polypod-virtual.service")],
                          capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr.strip() == "", done.stderr


def test_uninstall_removes_what_install_wrote_and_keeps_the_board(tmp_path, fake_polypod):
    root = tmp_path / "root"
    service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod), virtual=True)
    report = service_cmd.uninstall(root, virtual_only=True)
    assert not (root / "etc/systemd/system/polypod-virtual.service").exists()
    assert not (root / "etc/systemd/system/polypod.service.d").exists()
    assert (root / "etc/systemd/system/polypod.service").exists() and len(report) == 3
    report = service_cmd.uninstall(root)
    left = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    assert left == ["etc/polypod/centipede8.toml", "etc/polypod/polypod.env"]
    assert any(line.startswith("kept") and "--purge" in line for line in report)
    service_cmd.uninstall(root, purge=True)
    assert [p for p in root.rglob("*") if p.is_file()] == []


def test_status_reads_systemd_and_the_last_stop_from_the_journal(tmp_path, monkeypatch):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "systemctl").write_text("#!/bin/sh\nprintf 'LoadState=loaded\\nActiveState=failed\\nSubState=failed\\n"
                                      "NRestarts=4\\nMainPID=0\\nResult=exit-code\\nExecMainStatus=3\\n'\n")
    (bindir / "journalctl").write_text(
        "#!/bin/sh\necho '2026-12-18T14:00:00+0000 vm polypod[70]: summary: 3 cycles, stop: SIGINT'\n"
        "echo '2026-12-18T14:05:00+0000 vm polypod[80]: ERROR: safe stop: Dynamixel bus dxl: gone'\n"
        "echo '2026-12-18T14:05:01+0000 vm polypod[80]: summary: 1 cycle, mean speed n/a (hardware), "
        "stop: fault: Dynamixel bus dxl: gone'\n")
    for p in bindir.iterdir():
        p.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}:/usr/bin:/bin")
    lines, active = service_cmd.status()
    assert not active
    assert lines[0] == "polypod.service: failed (failed), result exit-code, last exit status 3, 4 automatic restarts"
    assert lines[-1] == "last stop: fault: Dynamixel bus dxl: gone (at 2026-12-18T14:05:01+0000)"


@pytest.mark.parametrize("name", ["polypod.env", "virtual.env", "mybot.calibration.toml"])
def test_a_board_named_like_a_file_of_etc_polypod_is_refused(tmp_path, fake_polypod, capsys, name):
    board = tmp_path / name
    board.write_text(boards.resolve("centipede8").read_text())
    root = tmp_path / "root"
    assert main(["service", "install", "--board", str(board), "--root", str(root), "--exec", str(fake_polypod)]) == 2
    err = capsys.readouterr().err
    assert "must be a NAME.toml file" in err and err.count("\n") == 1 and not root.exists()


def test_an_empty_root_is_refused(fake_polypod, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["service", "install", "--board", "centipede8", "--root", "", "--exec", str(fake_polypod)]) == 2
    assert main(["service", "uninstall", "--root", ""]) == 2
    assert "--root ''" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_purge_never_crosses_into_another_file_system(tmp_path, fake_polypod, monkeypatch):
    """A folder mounted inside /etc/polypod (a USB stick with the lab's boards, say) is
    left whole: the purge stays on /etc's file system, as rm --one-file-system does."""
    root = tmp_path / "root"
    service_cmd.install(boards.resolve("centipede8"), root, str(fake_polypod))
    mounted = root / "etc/polypod/lab"
    (mounted / "boards").mkdir(parents=True)
    (mounted / "boards" / "precious.toml").write_text("# the lab's\n")
    (root / "etc/polypod/old").mkdir()
    (root / "etc/polypod/old/x.toml").write_text("")
    real = service_cmd.device_of
    monkeypatch.setattr(service_cmd, "device_of",
                        lambda p: real(p) + 1 if Path(p) == mounted or mounted in Path(p).parents else real(p))
    report = service_cmd.uninstall(root, purge=True)
    assert (mounted / "boards" / "precious.toml").read_text() == "# the lab's\n"
    assert not (root / "etc/polypod/polypod.env").exists() and not (root / "etc/polypod/old").exists()
    assert any("left" in line and str(mounted) in line and "another file system is mounted" in line for line in report)


def test_status_cuts_a_huge_journal_line_and_never_waits_on_a_hung_journalctl(tmp_path, monkeypatch):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "systemctl").write_text("#!/bin/sh\nprintf 'LoadState=loaded\\nActiveState=active\\nSubState=running\\n'\n")
    (bindir / "journalctl").write_text(
        "#!/bin/sh\nprintf '2026-12-18T14:05:01+0000 vm polypod[80]: summary: 1 cycle, stop: fault: '\n"
        "head -c 2000000 /dev/zero | tr '\\000' x\necho\n")            # a 2 MB reason
    for p in bindir.iterdir():
        p.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}:/usr/bin:/bin")
    lines, _ = service_cmd.status()
    assert len(lines[-1]) < 400 and lines[-1].endswith("(2000007 characters, see journalctl) (at 2026-12-18T14:05:01+0000)")   # "fault: " and the x's
    (bindir / "journalctl").write_text("#!/bin/sh\nsleep 60\n")
    monkeypatch.setattr(service_cmd, "COMMAND_TIMEOUT_S", 0.5)
    with pytest.raises(service_cmd.InstallError, match="did not finish within 0.5 s"):
        service_cmd.status()


def test_an_env_file_that_links_out_of_the_root_is_never_read_into_it(tmp_path, fake_polypod, capsys):
    outside = tmp_path / "host.env"
    outside.write_text("SECRET=the host's\n")
    root = tmp_path / "root"
    (root / "etc/polypod").mkdir(parents=True)
    (root / "etc/polypod/polypod.env").symlink_to(outside)
    assert main(["service", "install", "--board", "centipede8", "--root", str(root), "--exec", str(fake_polypod)]) == 2
    assert "a link leads to" in capsys.readouterr().err
    assert not any("SECRET" in p.read_text() for p in root.rglob("*") if p.is_file() and not p.is_symlink())
    assert outside.read_text() == "SECRET=the host's\n"
