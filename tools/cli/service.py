"""`polypod service install`: put the systemd unit, the udev rule, the service user
and the environment file in place, under / or under --root (an SD card image, a test).

What goes where (paths as seen on the robot):
  /etc/systemd/system/polypod.service          the unit, ExecStart = this machine's polypod
  /etc/udev/rules.d/99-polypod-usb-latency.rules  FTDI latency timer 1 ms
  /etc/sysusers.d/polypod.conf                 user polypod in groups dialout and i2c
  /etc/polypod/polypod.env                     POLYPOD_BOARD (and POLYPOD_ARGS)
  /etc/polypod/<board>.toml                    a copy of the board, so it and its
                                               calibration file are edited in /etc
Installing to / also creates the user (systemd-sysusers, else useradd) and reloads
systemd and udev; it never enables or starts the service: that is a human's call.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from polypod.boards.calibration import write_atomic

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
UNIT_NAME = "polypod.service"
RULE_NAME = "99-polypod-usb-latency.rules"
ENV_NAME = "polypod.env"
USER = "polypod"
GROUPS = ("dialout", "i2c")
ETC_POLYPOD = "etc/polypod"
SYSUSERS = f"""# polypod: the unprivileged user polypod.service runs as (serial: dialout, I2C: i2c).
u {USER} - "polypod walking firmware" /var/lib/polypod
""" + "".join(f"m {USER} {g}\n" for g in GROUPS)


class InstallError(ValueError):
    """One line: what failed and how to fix it (polypod.cli prints ValueErrors as one line)."""


def register(sub) -> None:
    p = sub.add_parser("service", help="install the systemd service on the robot",
                       description="The systemd service that walks the robot on boot: `install` writes the unit, "
                                   "the udev rule, the service user and a copy of the board under /etc.")
    ssub = p.add_subparsers(dest="service_command", metavar="ACTION")
    ssub.required = True
    i = ssub.add_parser("install", help="install unit, udev rule, user and environment file",
                        description="Install polypod as a systemd service that walks BOARD on boot "
                                    "(once enabled: sudo systemctl enable --now polypod).")
    i.add_argument("--board", required=True, help="board name or path to a .toml file")
    i.add_argument("--root", default="/", help="install under this directory instead of / (default /)")
    i.add_argument("--exec", dest="exec_path", default=None, metavar="PATH",
                   help="the polypod executable the unit runs (default: polypod on PATH)")
    i.add_argument("--force", action="store_true",
                   help="replace an existing, different board file in /etc/polypod")
    i.set_defaults(func=install_cmd)


def install_cmd(args) -> int:
    from polypod.boards import load_board, resolve
    board_src = resolve(args.board)
    load_board(str(board_src))  # refuse a board that does not load before touching anything
    root = Path(args.root)
    real = root.resolve() == Path("/")
    if real and os.geteuid() != 0:
        raise InstallError("installing to / writes /etc: run it as root (sudo polypod service install ...), "
                           "or give --root DIR")
    exec_path = args.exec_path or this_polypod()
    if not exec_path:
        raise InstallError("polypod is not on PATH; install the package (pip install .) or give --exec PATH")
    exec_path = os.path.abspath(exec_path)
    for path in (exec_path, os.path.realpath(exec_path)):
        for prefix, why in HIDDEN:
            if path.startswith(prefix):
                raise InstallError(f"{exec_path}: the service cannot run a polypod under {prefix} (the unit's "
                                   f"{why} hides it); install it system-wide (e.g. python3 -m venv /opt/polypod) "
                                   "and give --exec /opt/polypod/bin/polypod")
    if real and not os.access(exec_path, os.X_OK):
        raise InstallError(f"{exec_path}: not an executable; give --exec PATH to the polypod command")
    for line in install(board_src, root, exec_path, real=real, force=args.force):
        print(line)
    return 0


# Folders the unit's sandbox hides from the service: an ExecStart there cannot start.
HIDDEN = tuple((prefix, "ProtectHome=yes") for prefix in ("/home/", "/root/", "/run/user/")) + \
    tuple((prefix, "PrivateTmp=yes") for prefix in ("/tmp/", "/var/tmp/"))


def this_polypod() -> str | None:
    """The polypod command: on PATH, else the one that is running (invoked by its
    absolute path), else the one beside this Python (a venv's bin/)."""
    found = shutil.which("polypod")
    if found:
        return found
    argv0 = sys.argv[0]
    if os.path.isabs(argv0) and os.path.basename(argv0) == "polypod" and os.access(argv0, os.X_OK):
        return argv0
    beside = Path(sys.executable).parent / "polypod"
    return str(beside) if os.access(beside, os.X_OK) else None


def install(board_src: Path, root: Path, exec_path: str, real: bool = False, force: bool = False) -> list[str]:
    """Write every file under `root`; with `real`, also create the user and reload. Returns report lines."""
    report = []
    etc = root / ETC_POLYPOD
    etc.mkdir(parents=True, exist_ok=True)

    # The board and its calibration, copied once: later edits happen in /etc/polypod.
    board_dst = etc / board_src.name
    from polypod.boards import calibration_path_for
    if board_src.resolve() != board_dst.resolve():
        new = board_src.read_text(encoding="utf-8")
        if board_dst.exists() and board_dst.read_text(encoding="utf-8") != new and not force:
            report.append(f"kept {board_dst} (it differs from {board_src}; --force replaces it)")
        else:
            write_atomic(board_dst, new)
            report.append(f"wrote {board_dst}")
        cal_src, cal_dst = calibration_path_for(board_src), calibration_path_for(board_dst)
        if cal_src.is_file() and not cal_dst.exists():
            write_atomic(cal_dst, cal_src.read_text(encoding="utf-8"))
            report.append(f"wrote {cal_dst}")
    board_on_robot = "/" + (Path(ETC_POLYPOD) / board_src.name).as_posix()

    env_path = etc / ENV_NAME
    env = env_path.read_text(encoding="utf-8") if env_path.exists() else (DEPLOY / ENV_NAME).read_text(encoding="utf-8")
    write_atomic(env_path, set_env(env, "POLYPOD_BOARD", board_on_robot))
    report.append(f"wrote {env_path} (POLYPOD_BOARD={board_on_robot})")

    unit = (DEPLOY / UNIT_NAME).read_text(encoding="utf-8")
    files = {
        root / "etc/systemd/system" / UNIT_NAME: set_exec(unit, exec_path),
        root / "etc/udev/rules.d" / RULE_NAME: (DEPLOY / RULE_NAME).read_text(encoding="utf-8"),
        root / "etc/sysusers.d" / f"{USER}.conf": SYSUSERS,
    }
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, text)
        report.append(f"wrote {path}")

    if real:
        for cmd in user_commands(root / "etc/sysusers.d" / f"{USER}.conf") + RELOAD:
            _run(cmd)
            report.append("ran " + " ".join(cmd))
    else:
        report.append(f"user {USER}: created at boot by systemd-sysusers, or now: "
                      f"systemd-sysusers --root {root}")
    report.append("next: calibrate (polypod calibrate ... --board " + board_on_robot + "), polypod doctor, "
                  "then sudo systemctl enable --now polypod; logs: journalctl -u polypod -f")
    return report


# Reload so the new unit and rule take effect without a reboot; trigger re-applies the
# rule to an adapter already plugged in.
RELOAD = [["systemctl", "daemon-reload"], ["udevadm", "control", "--reload-rules"],
          ["udevadm", "trigger", "--action=add", "--subsystem-match=usb-serial"]]


def user_commands(sysusers_conf: Path) -> list[list[str]]:
    """The commands that create the user on this machine (real install only)."""
    if shutil.which("systemd-sysusers"):
        return [["systemd-sysusers", str(sysusers_conf)]]
    cmds = [["groupadd", "-f", "--system", g] for g in GROUPS]  # -f: fine if it exists
    if _user_exists(USER):
        return cmds + [["usermod", "-a", "-G", ",".join(GROUPS), USER]]
    return cmds + [["useradd", "--system", "--user-group", "--home-dir", "/var/lib/polypod", "--no-create-home",
                    "--shell", "/usr/sbin/nologin", "--groups", ",".join(GROUPS), USER]]


def _user_exists(name: str) -> bool:
    import pwd
    try:
        pwd.getpwnam(name)
        return True
    except KeyError:
        return False


def _run(cmd: list[str]) -> None:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        raise InstallError(f"{cmd[0]}: command not found; install it or create the user {USER} by hand") from None
    if done.returncode != 0:
        why = (done.stderr or done.stdout).strip().splitlines()
        raise InstallError(f"{' '.join(cmd)} failed ({why[-1] if why else 'exit ' + str(done.returncode)}); "
                           "fix that and run the install again (it is safe to repeat)")


def set_exec(unit: str, exec_path: str) -> str:
    """The unit with ExecStart's program replaced (arguments kept)."""
    out, n = re.subn(r"^ExecStart=\S+", lambda m: "ExecStart=" + exec_path, unit, flags=re.M)
    if n != 1:
        raise InstallError(f"{DEPLOY / UNIT_NAME}: expected one ExecStart= line, found {n}")
    if any(c.isspace() for c in exec_path):
        raise InstallError(f"--exec {exec_path!r}: a path with spaces needs quoting in the unit; use a path without")
    return out


def set_env(text: str, key: str, value: str) -> str:
    """Set KEY=value in an environment file, keeping every other line (comments, POLYPOD_ARGS)."""
    line = f"{key}={value}"
    out, n = re.subn(rf"^{re.escape(key)}=.*$", lambda m: line, text, flags=re.M)
    if n == 0:
        out = text + ("" if text.endswith("\n") or not text else "\n") + line + "\n"
    return out
