import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the tests run the checkout, installed or not


@pytest.fixture
def board12():
    import boards
    return boards.load_board("centipede12")


@pytest.fixture
def board8():
    import boards
    return boards.load_board("centipede8")


@pytest.fixture
def write_board(tmp_path):
    """Write a variant of a shipped board: edit(text) -> text; returns the new path."""
    import boards

    def make(edit, name="centipede12", filename="variant.toml"):
        text = (boards.BOARDS_DIR / f"{name}.toml").read_text()
        path = tmp_path / filename
        path.write_text(edit(text))
        return path
    return make


@pytest.fixture
def cli_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env
