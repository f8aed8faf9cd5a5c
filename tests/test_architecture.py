"""The rooms and arrows of ARCHITECTURE.md, checked on the source.

`violations(root)` reads every module of a checkout (the repository's folders, named
as installed: boards/ = polypod.boards, sim_hal/ = polypod.sim, tools/ = polypod, ...)
and returns each forbidden import: what a room reaches, directly or through the
modules it imports (lazy imports inside functions included), must be in its "may
import" column (`ALLOW`, an allow-list), and the arrows that must never exist are
checked as written. A second test plants forbidden arrows in a temporary copy and sees
the check catch each.
"""
import ast
import functools
import re
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"boards": "polypod.boards", "hal": "polypod.hal", "sim_hal": "polypod.sim",
           "firmware": "polypod.firmware", "tools": "polypod", "tests": "tests"}
HARDWARE = ("dynamixel_sdk", "serial", "smbus2", "mujoco", "matplotlib", "scipy", "imageio", "aiohttp", "plotly",
            "selenium", "mcap", "foxglove", "websockets")
PRODUCT = ("polypod.boards", "polypod.hal", "polypod.sim", "polypod.firmware", "polypod.backends")
HAL_DRIVERS = ("polypod.hal.dynamixel", "polypod.hal.dynamixel_table", "polypod.hal.dynamixel_port",
               "polypod.hal.dynamixel_scan", "polypod.hal.dynamixel_servo", "polypod.hal.mpr121", "polypod.hal.ads1115",
               "polypod.hal.i2c_contacts", "polypod.hal.drivers", "polypod.hal.robot")
CONCRETE = HAL_DRIVERS + ("polypod.hal.loopback", "polypod.sim", "polypod.backends")
DRIVERS = HAL_DRIVERS + ("polypod.boards.servos",)
OURS = ("polypod", "tests")
LAB_CLI = ("polypod.lab", "polypod.cli", "polypod.emulators", "polypod.video", "polypod.record", "polypod.__main__")


def under(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


SHIPPED_ALL = ("polypod",)
# The "may import" column of ARCHITECTURE.md's rooms, as an allow-list of what each room
# may reach (its own room always; a package's __init__ is followed, never an arrow itself).
# The most specific room first. `polypod` alone is the package root (its __version__).
ALLOW = [
    ("polypod.boards", ("polypod.boards",), "the standard library"),
    ("polypod.hal", ("polypod.boards", "polypod.hal"), "`boards`"),
    ("polypod.sim", ("polypod.boards", "polypod.hal", "polypod.sim"), "`boards`, `hal`"),
    ("polypod.firmware", ("polypod.boards", "polypod.hal.interfaces", "polypod.firmware"),
     "`boards`, `hal.interfaces`"),
    ("polypod.backends", ("polypod.boards", "polypod.hal", "polypod.sim", "polypod.backends"),
     "`boards`, `hal`, `sim_hal`"),
    # the physics virtual robot's world is the physics simulator's body and ground (the
    # agreement it is tested for); its servos and chips stay the emulators' own
    ("polypod.emulators.physics_robot", ("polypod.boards", "polypod.hal.loopback", "polypod.hal.interfaces",
                                         "polypod.emulators", "polypod.sim"),
     "`boards`, `hal.loopback`, `sim_hal` (the world: the physics simulator's body and ground)"),
    ("polypod.emulators", ("polypod.boards", "polypod.hal.loopback", "polypod.hal.interfaces", "polypod.emulators"),
     "`boards` (board files), `hal.loopback` (its manual clock)"),
    ("polypod.lab", ("polypod.boards", "polypod.hal", "polypod.sim", "polypod.firmware", "polypod.backends",
                     "polypod.emulators", "polypod.lab", "polypod.video", "polypod.record", "polypod.live_hub"),
     "everything shipped but the command line"),
    ("tests", ("polypod", "tests"), "everything"),
    ("polypod", SHIPPED_ALL, "everything shipped"),      # the command line and tools/*.py
]


def room(name: str):
    return next(entry for entry in ALLOW if under(name, (entry[0],)))


def allowed(source: str, target: str) -> bool:
    prefix, allow, _ = room(source)
    return target == "polypod" or under(target, allow) or under(target, (prefix,))


# (the line of ARCHITECTURE.md it checks, who, what they must not import)
RULES = [
    ("firmware -> a concrete backend", lambda m: under(m, ("polypod.firmware",)), lambda t: under(t, CONCRETE)),
    ("a backend (`hal`, `polypod.sim`) -> firmware", lambda m: under(m, ("polypod.hal", "polypod.sim")),
     lambda t: under(t, ("polypod.firmware",))),
    ("boards -> anything of ours", lambda m: under(m, ("polypod.boards",)),
     lambda t: under(t, OURS) and not under(t, ("polypod.boards",))),
    ("hal -> the simulators", lambda m: under(m, ("polypod.hal",)), lambda t: under(t, ("polypod.sim", "polypod.backends"))),
    ("the product (boards, hal, sim, firmware, backends) -> the lab, the command line or the emulators",
     lambda m: under(m, PRODUCT), lambda t: under(t, LAB_CLI)),
    ("the emulators -> the drivers", lambda m: under(m, ("polypod.emulators",)), lambda t: under(t, DRIVERS)),
    ("the lab -> the command line", lambda m: under(m, ("polypod.lab",)), lambda t: under(t, ("polypod.cli",))),
    ("anything shipped -> tests", lambda m: not under(m, ("tests",)), lambda t: under(t, ("tests",))),
]


def module_names(root: Path) -> dict[str, Path]:
    """Every module of the checkout at `root` under its installed name."""
    out = {}
    for folder, package in FOLDERS.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = list(path.relative_to(root / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join([package, *parts])] = path
    return out


@functools.lru_cache(maxsize=None)
def import_statements(text: str) -> tuple[tuple, tuple]:
    """(every import, the module-level ones) of a source text, each (module, name or None).
    Parsing is most of the check's time: a text is parsed once, however many checkouts
    (the source, the planted copy) hold it, and a planted file is a new text."""
    tree = ast.parse(text)

    def found(nodes):
        out = []
        for node in nodes:
            if isinstance(node, ast.Import):
                out += [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out += [(node.module, a.name) for a in node.names]
        return tuple(out)
    return found(statements(tree.body)), found(tree.body)


def statements(body: list) -> list:
    """Every statement, nested ones too: an import is a statement, so no expression can
    hold one, and walking the statements alone is many times faster than ast.walk."""
    out = []
    for node in body:
        out.append(node)
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            inner = getattr(node, field, None)
            if isinstance(inner, list):
                out += statements(inner)
    return out


def imports(path: Path, modules: dict, module_level_only: bool = False) -> set[str]:
    """What a file imports (`from a import b` is a.b where that is a module of ours)."""
    everywhere, module_level = import_statements(path.read_text())
    out = set()
    for module, name in (module_level if module_level_only else everywhere):
        full = module if name is None else f"{module}.{name}"
        out.add(full if name is None or full in modules else module)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles among our modules (one path per strongly connected group)."""
    index, low, stack, on, found, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph[v]:
                found.append(sorted(group))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def parents(name: str) -> list[str]:
    """Importing a.b.c runs a/__init__ and a.b/__init__ first: not an arrow of its own."""
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def reach(graph: dict[str, set[str]], start: str) -> dict[str, str]:
    """Every module of ours that importing `start` runs, each with the module that
    imports it on the way (a package's __init__ runs before its modules)."""
    via, todo = {}, [start]
    while todo:
        v = todo.pop()
        for w in sorted(graph.get(v, ())) + [p for p in parents(v) if p in graph]:
            if w not in via and w != start:
                via[w] = v
                todo.append(w)
    return via


def path_to(via: dict, start: str, target: str) -> list[str]:
    out = [target]
    while out[-1] != start and out[-1] in via:
        out.append(via[out[-1]])
    return out[::-1]


def violations(root: Path) -> list[str]:
    modules = module_names(root)
    bad, graph = [], {}
    for name, path in modules.items():
        targets = imports(path, modules)
        for rule, who, forbidden in RULES:
            if who(name):
                bad += [f"{name} imports {t}: {rule}" for t in sorted(targets) if forbidden(t)]
        graph[name] = {t for t in targets if t in modules and t != name and t not in parents(name)}
    for name in modules:
        via = reach(graph, name)
        for target in sorted(via):
            if not allowed(name, target) and target not in parents(target) and not _is_package(target, modules):
                prefix, _, column = room(name)
                bad.append(f"{name} reaches {target} (" + " -> ".join(path_to(via, name, target)) + f"): "
                           f"{prefix} may import {column}")
    bad += ["import circle: " + " <-> ".join(c) for c in cycles(graph)]
    return bad


def _is_package(name: str, modules: dict) -> bool:
    """A package's __init__ (polypod.hal, polypod.boards): what it runs is reached and
    checked through its own imports; the package itself is no arrow."""
    return modules[name].name == "__init__.py"


def test_no_forbidden_arrow_in_the_source():
    assert violations(ROOT) == []


def test_every_rule_is_a_line_of_architecture_md():
    text = (ROOT / "ARCHITECTURE.md").read_text()
    arrows = text[text.index("## Arrows that must never exist"):]
    for rule, _, _ in RULES:
        assert rule in arrows, rule
    assert "import circles" in arrows


def test_the_allow_list_is_the_may_import_column_of_architecture_md():
    text = (ROOT / "ARCHITECTURE.md").read_text()
    rooms = text[text.index("## Rooms"):text.index("## Arrows that must never exist")]
    rows = {}                                  # import name -> its "may import" cell
    for line in rooms.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3:
            for name in re.findall(r"\(`(polypod\.\w+)`\)", cells[0]):
                rows[name] = cells[2]
    checked = [prefix for prefix, _, _ in ALLOW if prefix in rows]
    assert len(checked) == 7, rows             # every room of the table but the command line's
    for prefix, _, column in ALLOW:
        if prefix in rows:
            assert rows[prefix].startswith(column), (prefix, rows[prefix])


# (file to plant in, import line planted, what the check must say)
PLANTS = [
    ("firmware/loop.py", "from polypod.hal import dynamixel", "firmware -> a concrete backend"),
    ("firmware/gait.py", "import polypod.sim.terrain", "firmware -> a concrete backend"),
    ("hal/mpr121.py", "from polypod.firmware import gait", "a backend (`hal`, `polypod.sim`) -> firmware"),
    ("sim_hal/counts.py", "from polypod.firmware.contact import ContactRatio", "a backend"),
    ("boards/schema.py", "from polypod.hal import interfaces", "boards -> anything of ours"),
    ("hal/budget.py", "from polypod.sim import clock", "hal -> the simulators"),
    ("hal/interfaces.py", "from polypod.backends import build_hal", "hal -> the simulators"),
    ("firmware/telemetry.py", "from polypod.lab import trials", "the product"),
    ("sim_hal/terrain.py", "import polypod.cli.common", "the product"),
    ("tools/backends.py", "from polypod.emulators import board_file", "the product"),
    ("tools/emulators/mpr121_model.py", "from polypod.boards.servos import MODELS", "the emulators -> the drivers"),
    ("tools/emulators/dynamixel_emulator.py", "from polypod.hal.dynamixel_table import joint_to_ticks",
     "the emulators -> the drivers"),
    ("tools/lab/bench.py", "import tests.conftest", "anything shipped -> tests"),
    ("tools/lab/trials.py", "def _f():\n    from polypod.cli.common import number", "the lab -> the command line"),
    ("firmware/gait.py", "def _f():\n    from polypod.firmware import runtime", "import circle"),
    # holes a deny-list let through, each closed by the allow-list and the reach
    ("firmware/loop.py", "from polypod.hal import budget", "polypod.firmware may import `boards`, `hal.interfaces`"),
    ("firmware/loop.py", "def _f():\n    from polypod.hal import i2c_socket", "polypod.firmware may import"),
    ("tools/video.py", "def _f():\n    from polypod.cli.common import number",
     "polypod.lab.bench_live reaches polypod.cli.common (polypod.lab.bench_live -> polypod.video -> polypod.cli.common)"),
    ("hal/budget.py", "def _f():\n    from polypod.sim import counts", "polypod.hal may import `boards`"),
    ("boards/sensors.py", "def _f():\n    from polypod.hal import interfaces", "polypod.boards may import the standard"),
]


@pytest.fixture(scope="module")
def copy(tmp_path_factory):
    dst = tmp_path_factory.mktemp("checkout")
    for folder in FOLDERS:
        shutil.copytree(ROOT / folder, dst / folder, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(ROOT / "ARCHITECTURE.md", dst / "ARCHITECTURE.md")
    return dst


@pytest.mark.parametrize("where, line, says", PLANTS, ids=[f"{p[0]}:{p[2][:24]}" for p in PLANTS])
def test_a_planted_arrow_fails_the_check(copy, where, line, says):
    path = copy / where
    original = path.read_text()
    try:
        assert violations(copy) == []
        path.write_text(original + "\n\n" + line + "\n")
        found = violations(copy)
        assert any(says in v for v in found), found
    finally:
        path.write_text(original)


SHIPPED = sorted(p for name, p in module_names(ROOT).items() if not under(name, ("tests",)))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_hardware_or_optional_import_at_module_level(path):
    bad = [m for m in imports(path, {}, module_level_only=True) if under(m, HARDWARE)]
    assert not bad, f"{path.name} imports {bad} at module level"


def test_the_firmware_never_writes_into_the_hals_event_queue():
    for path in sorted((ROOT / "firmware").rglob("*.py")):
        tree = ast.parse(path.read_text())
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                 and n.func.attr == "emit" and isinstance(n.func.value, ast.Name) and n.func.value.id == "hal"]
        assert not calls, f"{path.name} calls hal.emit: the firmware keeps its own events"


def test_the_emulators_share_no_code_with_the_drivers_or_the_servo_catalogue():
    # the arrow above, read on the emulators' own files, and the I2C socket client as well:
    # the emulators' I2C server is written from the protocol, not from its client
    modules = module_names(ROOT)
    for path in sorted((ROOT / "tools" / "emulators").glob("*.py")):
        bad = [m for m in imports(path, modules) if under(m, DRIVERS + ("polypod.hal.i2c_socket",))]
        assert not bad, f"{path.name} imports {bad}"


# ------------------------------------------------------------------ the command line talks to devices by verbs
RAW_DEVICE_CALLS = ("read_status", "write_status", "sync_read", "sync_write", "read_byte_data", "write_byte_data",
                    "read_i2c_block_data", "write_i2c_block_data")
REGISTER_NAME = re.compile(r"^(AX|XL|REG|ECR|AFE|MUX|CONFIG)_[A-Z0-9_]+$")


def raw_device_access(text: str) -> list[str]:
    """Register constants and raw addressed transfers in a source text: a port's read or
    write by (id, protocol, address, size[, value]) takes four or more positional
    arguments, an item's by name (`servo.write("led", 1, force)`) three at most."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("polypod"):
            out += [f"line {node.lineno}: imports {a.name}" for a in node.names if REGISTER_NAME.match(a.name)]
        elif isinstance(node, ast.Attribute) and REGISTER_NAME.match(node.attr):
            out.append(f"line {node.lineno}: uses {node.attr}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            attr = node.func.attr
            if attr in RAW_DEVICE_CALLS or (attr in ("read", "write") and len(node.args) >= 4):
                out.append(f"line {node.lineno}: calls .{attr}({len(node.args)} arguments)")
    return out


def test_the_command_line_uses_the_drivers_verbs_not_registers():
    bad = {p.name: found for p in sorted((ROOT / "tools" / "cli").glob("*.py")) if (found := raw_device_access(p.read_text()))}
    assert bad == {}


@pytest.mark.parametrize("line", [
    "from polypod.hal.dynamixel_table import XL_ALERT",
    "def f(port, j):\n    return port.read(j.id, 2, 70, 1)",
    "def f(bus):\n    bus.write_byte_data(0x5A, 0x80, 0x63)",
    "def f(m):\n    return m.AX_GOAL_POSITION",
])
def test_a_planted_register_access_in_the_command_line_is_caught(line):
    assert raw_device_access(line) and not raw_device_access('def f(servo):\n    servo.write("led", 1)')
