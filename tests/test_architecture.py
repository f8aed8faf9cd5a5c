"""The arrows of ARCHITECTURE.md, and lazy hardware imports, checked on the source."""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HARDWARE = ("dynamixel_sdk", "serial", "smbus2", "mujoco", "matplotlib")
BACKENDS = ("polypod.hal.dynamixel", "polypod.hal.mpr121", "polypod.hal.robot", "polypod.backends", "polypod.sim")
LAB_AND_CLI = ("polypod.cli", "polypod.lab", "polypod.emulators", "tests")


def imports(path: Path, module_level_only: bool = False):
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level_only else ast.walk(tree)
    for node in nodes:
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def files(folder):
    return sorted((ROOT / folder).rglob("*.py"))


def starts(name, prefixes):
    return any(name == p or name.startswith(p + ".") for p in prefixes)


@pytest.mark.parametrize("path", files("firmware"), ids=lambda p: p.name)
def test_firmware_imports_no_backend(path):
    bad = [m for m in imports(path) if starts(m, BACKENDS + LAB_AND_CLI)]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", files("hal") + files("sim_hal"), ids=lambda p: p.name)
def test_backends_import_no_firmware_or_tools(path):
    bad = [m for m in imports(path) if starts(m, ("polypod.firmware",) + LAB_AND_CLI)]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", files("boards"), ids=lambda p: p.name)
def test_boards_import_nothing_of_ours(path):
    bad = [m for m in imports(path) if starts(m, ("polypod.firmware", "polypod.hal", "polypod.sim") + LAB_AND_CLI)]
    assert not bad


@pytest.mark.parametrize("path", sum((files(f) for f in ("boards", "hal", "firmware", "sim_hal", "tools")), []),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_hardware_import_at_module_level(path):
    bad = [m for m in imports(path, module_level_only=True) if starts(m, HARDWARE)]
    assert not bad, f"{path.name} imports {bad} at module level"
