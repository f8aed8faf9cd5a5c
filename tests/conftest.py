"""The tests run the installed `polypod` (plain or editable install), never the folders
of the checkout by path: what they test is what a user gets."""
import os
import shutil
import tempfile

import pytest

_RUNTIME = {}


def pytest_configure(config):
    """The tests never share a user's default paths: every run they start (in this process
    or a child) serves its live state on a socket of the tests' own runtime folder, so a
    `polypod run` or the service on the same machine neither meets them nor is met."""
    runtime = tempfile.mkdtemp(prefix="polypod-tests-runtime-")      # 0700, this user's
    _RUNTIME["saved"] = {k: os.environ.get(k) for k in ("XDG_RUNTIME_DIR", "RUNTIME_DIRECTORY")}
    _RUNTIME["path"] = runtime
    os.environ["XDG_RUNTIME_DIR"] = runtime
    os.environ.pop("RUNTIME_DIRECTORY", None)


def pytest_unconfigure(config):
    for k, v in _RUNTIME.get("saved", {}).items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    shutil.rmtree(_RUNTIME.get("path", ""), ignore_errors=True)


@pytest.fixture
def board12():
    from polypod import boards
    return boards.load_board("centipede12")


@pytest.fixture
def board8():
    from polypod import boards
    return boards.load_board("centipede8")


@pytest.fixture
def wait_for_cycles():
    """wait_for_cycles(telemetry_path, n): until a run in another process has written n cycles."""
    import time

    from polypod.firmware.telemetry import read_telemetry

    def wait(tel, n, timeout_s=120):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if tel.exists() and len(read_telemetry(str(tel))[1]) >= n:
                return
            time.sleep(0.05)
        raise AssertionError(f"fewer than {n} cycles in {tel} after {timeout_s} s")
    return wait


@pytest.fixture
def write_board(tmp_path):
    """Write a variant of a shipped board: edit(text) -> text; returns the new path."""
    from polypod import boards

    def make(edit, name="centipede12", filename="variant.toml"):
        text = (boards.BOARDS_DIR / f"{name}.toml").read_text()
        path = tmp_path / filename
        path.write_text(edit(text))
        return path
    return make


@pytest.fixture
def cli_env():
    """The environment for a `polypod` child process: the test's own, so the child runs
    the same installed package."""
    return dict(os.environ)
