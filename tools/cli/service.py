"""`polypod service install | uninstall | status`: the systemd service on the robot.

`install` puts the unit, the udev rule, the service user and the environment file in
place, under / or under --root (an SD card image, a test). Paths as seen on the robot:
  /etc/systemd/system/polypod.service          the unit, ExecStart = this machine's polypod
  /etc/udev/rules.d/99-polypod-usb-latency.rules  FTDI latency timer 1 ms
  /etc/sysusers.d/polypod.conf                 user polypod in groups dialout and i2c
  /etc/polypod/polypod.env                     POLYPOD_BOARD (and POLYPOD_ARGS)
  /etc/polypod/<board>.toml                    a copy of the board, so it and its
                                               calibration file are edited in /etc
With --virtual, also the virtual robot as a second unit and a drop-in pointing the
first at it (polypod-virtual.service, polypod.service.d/virtual.conf, virtual.env).
Installing to / also creates the user and reloads systemd and udev where they run (a
container or an image being built has neither: the files take effect at boot); it
never enables or starts the service: that is a human's call.

Every value written into the unit or an environment file is quoted and escaped by
systemd's own rules (or refused: control characters), and every file goes inside
--root, never through a link out of it.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from polypod.boards.files import write_atomic

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"
UNIT_NAME = "polypod.service"
VIRTUAL_UNIT = "polypod-virtual.service"
VIRTUAL_DROPIN = "polypod.service.d/virtual.conf"
RULE_NAME = "99-polypod-usb-latency.rules"
ENV_NAME = "polypod.env"
VIRTUAL_ENV = "virtual.env"
VIRTUAL_DIR = "/run/polypod-virtual"          # the virtual unit's RuntimeDirectory
USER = "polypod"
GROUPS = ("dialout", "i2c")
ETC_POLYPOD = "etc/polypod"
UNITS_DIR = "etc/systemd/system"
SYSUSERS = f"""# polypod: the unprivileged user polypod.service runs as (serial: dialout, I2C: i2c).
u {USER} - "polypod walking firmware" /var/lib/polypod
""" + "".join(f"m {USER} {g}\n" for g in GROUPS)


class InstallError(ValueError):
    """One line: what failed and how to fix it (polypod.cli prints ValueErrors as one line)."""


def register(sub) -> None:
    p = sub.add_parser("service", help="install, remove or inspect the systemd service on the robot",
                       description="The systemd service that walks the robot on boot: `install` writes the unit, "
                                   "the udev rule, the service user and a copy of the board under /etc; "
                                   "`uninstall` removes them; `status` says whether it runs and why it last stopped.")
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
    i.add_argument("--virtual", action="store_true",
                   help="also install the virtual robot (polypod emulate of BOARD) as polypod-virtual.service and "
                        "point polypod.service at it: the whole service path before the robot is wired")
    i.add_argument("--physics", nargs="*", default=None, metavar="FIELD=VALUE",
                   help="with --virtual: the virtual robot walks in physics (polypod emulate --physics; the "
                        "'physics' extra), FIELD=VALUE items as emulate takes them")
    i.add_argument("--terrain", default=None, metavar="SPEC",
                   help="with --virtual --physics: the virtual robot's ground (default flat)")
    i.set_defaults(func=install_cmd)
    u = ssub.add_parser("uninstall", help="remove what install wrote (keeps /etc/polypod unless --purge)",
                        description="Stop and disable the service, remove its unit, drop-ins, udev rule and "
                                    "sysusers file. The board, its calibration and polypod.env in /etc/polypod "
                                    "stay unless --purge; the user polypod stays (files may belong to it).")
    u.add_argument("--root", default="/", help="remove under this directory instead of / (default /)")
    u.add_argument("--virtual", action="store_true", help="remove only the virtual robot and its drop-in")
    u.add_argument("--purge", action="store_true", help="also remove /etc/polypod (board, calibration, env)")
    u.set_defaults(func=uninstall_cmd)
    s = ssub.add_parser("status", help="is the service running, on which board, why did it last stop",
                        description="Whether polypod.service is active, its board, its restarts and the last stop "
                                    "reason from the journal. Exit 0 when active, 1 when not.")
    from polypod.cli.common import add_json_option
    add_json_option(s, "unit, installed, active, state, restarts, board, last_stop")
    s.set_defaults(func=status_cmd)


# ---------------------------------------------------------------- systemd's quoting
def _refuse_control(what: str, text: str) -> None:
    from polypod.boards.schema import control_character
    bad = control_character(text)
    if bad:
        raise InstallError(f"{what} {text!r}: control characters ({bad}) cannot be written into a systemd file; "
                           "rename it without them")


PLAIN = re.compile(r"[A-Za-z0-9/._+@:=,-]+")     # needs no quoting in a unit or an environment file


def unit_program(what: str, text: str) -> str:
    """`text` as the program of a unit's ExecStart=: specifiers (%) escaped (systemd
    expands no variables in the program itself, so `$` stays), quoted when it holds
    anything but plain path characters."""
    _refuse_control(what, text)
    if PLAIN.fullmatch(text):
        return text
    return '"' + text.replace("%", "%%").replace("\\", "\\\\").replace('"', '\\"') + '"'


def env_value(what: str, text: str) -> str:
    """`text` as an EnvironmentFile= value: as it is when plain, else in double quotes
    with \\ " ` $ escaped."""
    _refuse_control(what, text)
    if PLAIN.fullmatch(text):
        return text
    return '"' + re.sub(r'([\\"`$])', r"\\\1", text) + '"'


def set_exec(unit: str, exec_path: str) -> str:
    """The unit with ExecStart's program replaced (arguments kept)."""
    out, n = re.subn(r"^ExecStart=\S+", lambda m: "ExecStart=" + unit_program("--exec", exec_path), unit, flags=re.M)
    if n != 1:
        raise InstallError(f"{DEPLOY}: expected one ExecStart= line in a unit, found {n}")
    return out


def set_env(text: str, key: str, value: str) -> str:
    """Set KEY=value in an environment file, keeping every other line (comments, POLYPOD_ARGS)."""
    line = f"{key}={value}"
    out, n = re.subn(rf"^{re.escape(key)}=.*$", lambda m: line, text, flags=re.M)
    if n == 0:
        out = text + ("" if text.endswith("\n") or not text else "\n") + line + "\n"
    return out


# ---------------------------------------------------------------- files inside the root
def inside(root: Path, rel: str) -> Path:
    """root/rel, refused when a link on the way, or the file itself as a link, leads out of
    the root (nothing outside it is read into the image, nor written)."""
    path = root / rel
    real_root = root.resolve()
    for real in (path.parent.resolve(), *([path.resolve()] if path.is_symlink() else [])):
        if real != real_root and real_root not in real.parents:
            raise InstallError(f"{path}: a link leads to {real}, outside --root {root}; remove the link "
                               "or give another --root")
    return path


def _write(root: Path, rel: str, text: str, report: list[str]) -> Path:
    path = inside(root, rel)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, text)         # a new file renamed into place: never written through a link
    report.append(f"wrote {path}")
    return path


# ---------------------------------------------------------------- install
def install_cmd(args) -> int:
    from polypod.boards import load_board, resolve
    board_src = resolve(args.board)
    load_board(str(board_src))  # refuse a board that does not load before touching anything
    if board_src.suffix != ".toml" or board_src.name.endswith(".calibration.toml"):
        # /etc/polypod also holds polypod.env, virtual.env and the calibration: a board by one
        # of those names would be written over (or over it), and the unit could not start
        raise InstallError(f"{board_src}: the board copied to {ETC_POLYPOD} must be a NAME.toml file (not a "
                           f".calibration.toml, nor {ENV_NAME} or {VIRTUAL_ENV}): rename it, e.g. mybot.toml")
    if not args.root:
        raise InstallError("--root '': give the folder to install into (/ for this machine)")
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
    if (args.physics is not None or args.terrain) and not args.virtual:
        raise InstallError("--physics and --terrain are options of the virtual robot: add --virtual")
    if args.terrain and args.physics is None:
        raise InstallError("--terrain is the physics virtual robot's ground: add --physics")
    physics = None if args.physics is None else \
        " ".join(["--physics", *args.physics] + (["--terrain", args.terrain] if args.terrain else []))
    for line in install(board_src, root, exec_path, real=real, force=args.force, virtual=args.virtual,
                        virtual_args=physics or ""):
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


def install(board_src: Path, root: Path, exec_path: str, real: bool = False, force: bool = False,
            virtual: bool = False, virtual_args: str = "") -> list[str]:
    """Write every file under `root`; with `real`, also create the user and reload. Returns report lines."""
    from polypod.boards import calibration_path_for
    report: list[str] = []
    board_on_robot = "/" + (Path(ETC_POLYPOD) / board_src.name).as_posix()
    board_word = env_value("board file", board_on_robot)       # refused here, before any file is written
    unit = set_exec((DEPLOY / UNIT_NAME).read_text(encoding="utf-8"), exec_path)

    # The board and its calibration, copied once: later edits happen in /etc/polypod.
    board_dst = inside(root, f"{ETC_POLYPOD}/{board_src.name}")
    board_dst.parent.mkdir(parents=True, exist_ok=True)
    if board_src.resolve() != board_dst.resolve():
        new = board_src.read_text(encoding="utf-8")
        if board_dst.exists() and board_dst.read_text(encoding="utf-8") != new and not force:
            report.append(f"kept {board_dst} (it differs from {board_src}; --force replaces it)")
        else:
            _write(root, f"{ETC_POLYPOD}/{board_src.name}", new, report)
        cal_src, cal_dst = calibration_path_for(board_src), calibration_path_for(board_dst)
        if cal_src.is_file() and not cal_dst.exists():
            _write(root, f"{ETC_POLYPOD}/{cal_dst.name}", cal_src.read_text(encoding="utf-8"), report)

    env_path = inside(root, f"{ETC_POLYPOD}/{ENV_NAME}")
    env = env_path.read_text(encoding="utf-8") if env_path.exists() else (DEPLOY / ENV_NAME).read_text(encoding="utf-8")
    _write(root, f"{ETC_POLYPOD}/{ENV_NAME}", set_env(env, "POLYPOD_BOARD", board_word), report)
    report[-1] += f" (POLYPOD_BOARD={board_on_robot})"
    _write(root, f"{UNITS_DIR}/{UNIT_NAME}", unit, report)
    _write(root, f"etc/udev/rules.d/{RULE_NAME}", (DEPLOY / RULE_NAME).read_text(encoding="utf-8"), report)
    _write(root, f"etc/sysusers.d/{USER}.conf", SYSUSERS, report)
    if virtual:
        virtual_board = f"{VIRTUAL_DIR}/{board_src.name}"
        _write(root, f"{ETC_POLYPOD}/{VIRTUAL_ENV}",
               "# written by polypod service install --virtual: the virtual robot's board and its copy\n"
               f"POLYPOD_VIRTUAL_BOARD={board_word}\nPOLYPOD_BOARD={env_value('board file', virtual_board)}\n"
               f"POLYPOD_VIRTUAL_ARGS={env_value('virtual robot options', virtual_args)}\n"
               f"POLYPOD_MOCAP={env_value('motion capture', f'--mocap {VIRTUAL_DIR}/pose' if virtual_args else '')}\n",
               report)
        _write(root, f"{UNITS_DIR}/{VIRTUAL_UNIT}",
               set_exec((DEPLOY / VIRTUAL_UNIT).read_text(encoding="utf-8"), exec_path), report)
        _write(root, f"{UNITS_DIR}/{VIRTUAL_DROPIN}", (DEPLOY / "polypod-virtual.conf").read_text(encoding="utf-8"),
               report)

    if real:
        for cmd in user_commands(root / "etc/sysusers.d" / f"{USER}.conf"):
            _run(cmd)
            report.append("ran " + " ".join(cmd))
        report += reload_lines()
    else:
        report.append(f"user {USER}: created at boot by systemd-sysusers, or now: "
                      f"systemd-sysusers --root {root}")
    start = "sudo systemctl start polypod (it starts the virtual robot too)" if virtual else \
        "sudo systemctl enable --now polypod"
    report.append("next: calibrate (polypod calibrate ... --board " + board_on_robot + "), polypod doctor, "
                  f"then {start}; logs: journalctl -u polypod -f; live: polypod live (as root or a member of "
                  f"group {USER})")
    return report


def systemd_running() -> bool:
    return os.path.isdir("/run/systemd/system")      # sd_booted(3)


def udevd_running() -> bool:
    try:
        return subprocess.run(["udevadm", "control", "--ping"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def reload_lines() -> list[str]:
    """Reload systemd and udev where they run; say when the files take effect where not."""
    lines = []
    if systemd_running():
        _run(["systemctl", "daemon-reload"])
        lines.append("ran systemctl daemon-reload")
    else:
        lines.append("systemd is not running here (a container or an image being built): the unit takes effect "
                     "at the next boot")
    if udevd_running():
        # trigger re-applies the rule to an adapter already plugged in
        for cmd in (["udevadm", "control", "--reload-rules"],
                    ["udevadm", "trigger", "--action=add", "--subsystem-match=usb-serial"]):
            _run(cmd)
            lines.append("ran " + " ".join(cmd))
    else:
        lines.append("udevd is not running here: the udev rule takes effect when it starts (at the next boot), or "
                     "plug the adapter in again then")
    return lines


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


COMMAND_TIMEOUT_S = 30        # systemctl, journalctl, useradd: a hung one is said, not waited on for ever
SHOWN_CHARS = 300             # a reason quoted from the journal: one line an operator can read


def _run(cmd: list[str], check: bool = True) -> subprocess.CompletedProcess:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=COMMAND_TIMEOUT_S, errors="replace")
    except FileNotFoundError:
        raise InstallError(f"{cmd[0]}: command not found; install it or create the user {USER} by hand") from None
    except subprocess.TimeoutExpired:
        raise InstallError(f"{' '.join(cmd)} did not finish within {COMMAND_TIMEOUT_S} s: is systemd (or the journal) "
                           "hung? Try it by hand") from None
    if check and done.returncode != 0:
        why = (done.stderr or done.stdout).strip().splitlines()
        raise InstallError(f"{' '.join(cmd)} failed ({why[-1] if why else 'exit ' + str(done.returncode)}); "
                           "fix that and run the install again (it is safe to repeat)")
    return done


# ---------------------------------------------------------------- uninstall
def uninstall_cmd(args) -> int:
    if not args.root:
        raise InstallError("--root '': give the folder to remove from (/ for this machine)")
    root = Path(args.root)
    real = root.resolve() == Path("/")
    if real and os.geteuid() != 0:
        raise InstallError("uninstalling from / removes files in /etc: run it as root, or give --root DIR")
    for line in uninstall(root, real=real, virtual_only=args.virtual, purge=args.purge):
        print(line)
    return 0


def device_of(path) -> int:
    return os.lstat(path).st_dev


def remove_tree(top: Path) -> list[Path]:
    """Remove `top` and what is under it on its own file system, never following a link;
    a folder with another file system mounted on it is left whole (rm --one-file-system).
    Returns the mount points left (the folders above them stay too)."""
    dev, left, walked = device_of(top), [], []
    for folder, dirs, files in os.walk(top, topdown=True):
        walked.append(Path(folder))
        for d in list(dirs):
            path = Path(folder, d)
            if path.is_symlink():
                dirs.remove(d)
                files.append(d)                  # the link itself goes, never what it points at
            elif device_of(path) != dev:
                dirs.remove(d)
                left.append(path)
        for name in files:
            os.unlink(Path(folder, name))
    for folder in reversed(walked):              # deepest first
        if not any(folder.iterdir()):
            folder.rmdir()
    return left


def uninstall(root: Path, real: bool = False, virtual_only: bool = False, purge: bool = False) -> list[str]:
    report: list[str] = []
    virtual = [f"{UNITS_DIR}/{VIRTUAL_UNIT}", f"{UNITS_DIR}/{VIRTUAL_DROPIN}", f"{ETC_POLYPOD}/{VIRTUAL_ENV}"]
    files = virtual if virtual_only else virtual + [f"{UNITS_DIR}/{UNIT_NAME}", f"etc/udev/rules.d/{RULE_NAME}",
                                                    f"etc/sysusers.d/{USER}.conf"]
    if real and systemd_running():
        units = [VIRTUAL_UNIT] if virtual_only else [UNIT_NAME, VIRTUAL_UNIT]
        # a stop is the safe stop (KillSignal=SIGINT): ramp to neutral, torque off
        _run(["systemctl", "disable", "--now", *units], check=False)
        report.append("ran systemctl disable --now " + " ".join(units))
    for rel in files:
        path = inside(root, rel)
        if os.path.lexists(path):
            path.unlink()
            report.append(f"removed {path}")
    dropins = inside(root, f"{UNITS_DIR}/{UNIT_NAME}.d")
    if dropins.is_dir() and not dropins.is_symlink() and not any(dropins.iterdir()):
        dropins.rmdir()
    etc = inside(root, ETC_POLYPOD)
    if purge and not virtual_only and etc.is_dir() and not etc.is_symlink():
        left = remove_tree(etc)
        report.append(f"removed {etc} (board, calibration, environment)" if not left else
                      f"emptied {etc} but left " + ", ".join(map(str, left)) + ": another file system is mounted "
                      "there (unmount it, then --purge again)")
    elif etc.is_dir() and not virtual_only:
        report.append(f"kept {etc} (your board, calibration and polypod.env; --purge removes them)")
    if real:
        report += reload_lines()
    if not virtual_only:
        report.append(f"kept the user {USER} (files may belong to it): userdel {USER} removes it")
    return report


# ---------------------------------------------------------------- status
def status_cmd(args) -> int:
    if args.json:
        from polypod.cli.common import print_json
        record = status_record()
        print_json(record)
        return 0 if record["active"] else 1
    lines, active = status()
    for line in lines:
        print(line)
    return 0 if active else 1


def _env_board(path: Path) -> str | None:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return None
    m = re.search(r'^POLYPOD_BOARD=(.*)$', text, flags=re.M)
    if not m:
        return None
    value = m.group(1).strip()
    if len(value) >= 2 and value[0] == value[-1] == '"':
        value = re.sub(r'\\(.)', r"\1", value[1:-1])
    return value


def status_record() -> dict:
    """The service's state (`service status --json`): unit, installed, active, state,
    substate, since, main_pid, restarts, result, exit_status, board, virtual, last_stop
    (reason and at, or none and why)."""
    if not shutil.which("systemctl"):
        raise InstallError("systemctl not found: the service runs under systemd")
    props = {}
    done = _run(["systemctl", "show", UNIT_NAME, "--property=LoadState,ActiveState,SubState,NRestarts,MainPID,"
                 "Result,ExecMainStatus,ActiveEnterTimestamp"], check=False)
    for line in done.stdout.splitlines():
        key, _, value = line.partition("=")
        props[key] = value
    if props.get("LoadState") != "loaded":
        return {"unit": UNIT_NAME, "installed": False, "active": False}
    virtual = Path("/", ETC_POLYPOD, VIRTUAL_ENV)
    number = lambda key: int(props[key]) if props.get(key, "").isdigit() else None
    return {"unit": UNIT_NAME, "installed": True, "active": props.get("ActiveState") == "active",
            "state": props.get("ActiveState"), "substate": props.get("SubState"),
            "since": props.get("ActiveEnterTimestamp") or None, "main_pid": number("MainPID"),
            "restarts": number("NRestarts") or 0, "result": props.get("Result"), "exit_status": number("ExecMainStatus"),
            "board": _env_board(virtual) or _env_board(Path("/", ETC_POLYPOD, ENV_NAME)),
            "virtual": virtual.exists(), "last_stop": last_stop()}


def status() -> tuple[list[str], bool]:
    """Lines for the operator and whether the service is active."""
    r = status_record()
    if not r["installed"]:
        return [f"{UNIT_NAME}: not installed (sudo polypod service install --board B)"], False
    state = f"{r['state']} ({r['substate']})"
    if r["active"]:
        state += f" since {r['since']}, main PID {r['main_pid']}"
    else:
        state += f", result {r['result']}, last exit status {r['exit_status']}"
    lines = [f"{UNIT_NAME}: {state}, {r['restarts']} automatic restarts",
             f"board: {r['board'] or 'not set in /etc/polypod/polypod.env'}"
             + (" (the virtual robot, polypod-virtual.service)" if r["virtual"] else "")]
    stop = r["last_stop"]
    lines.append("last stop: " + (f"{stop['reason']} (at {stop['at']})" if stop["reason"] else stop["none"]))
    return lines, r["active"]


def last_stop() -> dict:
    """The stop reason of the last run that ended and when, from its summary line in the
    journal; or why there is none."""
    done = _run(["journalctl", "-u", UNIT_NAME, "-o", "short-iso", "--no-pager", "-n", "2000"], check=False)
    when, reason = None, None
    for line in done.stdout.splitlines():
        m = re.match(r"(\S+) \S+ \S+: summary: .*, stop: (.*)$", line)
        if m:
            when, reason = m.groups()
    if reason is None:
        return {"reason": None, "at": None, "none": "none in the journal (journalctl -u polypod)"
                if done.returncode == 0 else
                f"the journal cannot be read ({_clip((done.stderr or '').strip()) or 'journalctl failed'})"}
    return {"reason": _clip(reason), "at": when}


def _clip(text: str) -> str:
    """A journal text for one line: control characters escaped, a long one cut, saying so."""
    from polypod.boards.schema import one_line
    n = len(text)
    text = one_line(text[:SHOWN_CHARS])
    return text if n <= SHOWN_CHARS else text + f"... ({n} characters, see journalctl)"
