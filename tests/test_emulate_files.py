"""`polypod emulate --dir DIR` writes only its own files there: never over the user's
board, never through a link (issue: it rewrote a board in place and wrote outside)."""
import os
import subprocess
import sys

import pytest

from polypod import boards
from polypod.emulators.robot import COPY_MARK, VirtualRobot


@pytest.fixture
def mybot(tmp_path):
    path = tmp_path / "mybot.toml"
    path.write_text(boards.resolve("centipede8").read_text())
    return path


@pytest.mark.slow
def test_the_users_board_beside_the_copy_is_never_rewritten(mybot, cli_env):
    before = mybot.read_text()
    out = subprocess.run([sys.executable, "-m", "polypod", "emulate", "--board", str(mybot), "--dir",
                          str(mybot.parent)], capture_output=True, text=True, env=cli_env, timeout=60,
                         stdin=subprocess.DEVNULL)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert f"{mybot} exists and polypod emulate did not write it" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert mybot.read_text() == before


@pytest.mark.parametrize("dangling", [False, True])
def test_no_file_is_written_through_a_link(tmp_path, mybot, dangling):
    outside = tmp_path / "outside.toml"
    if not dangling:
        outside.write_text("precious\n")
    emu_dir = tmp_path / "emu"
    emu_dir.mkdir()
    (emu_dir / "mybot.toml").symlink_to(outside)
    with pytest.raises(ValueError, match="is a link: polypod emulate writes only its own files"):
        with VirtualRobot(boards.load_board(str(mybot)), emu_dir):
            pass
    assert (outside.read_text() == "precious\n") if not dangling else not outside.exists()


def test_a_calibration_link_is_left_alone_and_its_own_copy_is_rewritten(tmp_path, mybot):
    emu_dir = tmp_path / "emu"
    emu_dir.mkdir()
    outside = tmp_path / "elsewhere.toml"
    (emu_dir / "mybot.calibration.toml").symlink_to(outside)        # dangling: nothing may be created there
    board = boards.load_board(str(mybot))
    with VirtualRobot(board, emu_dir) as robot:
        first_port = robot.port
    assert not outside.exists()
    copy = (emu_dir / "mybot.toml").read_text()
    assert copy.startswith(COPY_MARK) and first_port in copy
    with VirtualRobot(board, emu_dir) as robot:                      # its own copy: rewritten at each start
        assert robot.port in (emu_dir / "mybot.toml").read_text()
    assert not any(name.endswith(".tmp") for name in os.listdir(emu_dir))


def test_a_users_file_named_like_the_socket_is_never_removed(tmp_path, mybot):
    emu_dir = tmp_path / "emu"
    emu_dir.mkdir()
    mine = emu_dir / "i2c.sock"
    mine.write_text("my notes\n")
    with pytest.raises(ValueError, match="is not an emulator's socket .is it yours.."):
        with VirtualRobot(boards.load_board(str(mybot)), emu_dir):
            pass
    assert mine.read_text() == "my notes\n"


def test_a_second_emulator_in_the_folder_is_refused_and_the_first_keeps_serving(tmp_path, mybot):
    from polypod.hal.i2c_socket import SocketI2CBus
    board = boards.load_board(str(mybot))
    emu_dir = tmp_path / "emu"
    with VirtualRobot(board, emu_dir) as first:
        with pytest.raises(ValueError, match="another polypod emulate serves this folder"):
            with VirtualRobot(board, emu_dir):
                pass
        bus = SocketI2CBus(str(first.socket_path))              # the first one's socket is still there, served
        try:
            assert bus.read_byte_data(0x5A, 0x5D) == 0x24
        finally:
            bus.close()
    assert not (emu_dir / "i2c.sock").exists()                 # its own, removed at its stop


def test_a_crashed_emulators_socket_is_taken_over(tmp_path, mybot):
    import socket
    emu_dir = tmp_path / "emu"
    emu_dir.mkdir()
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(emu_dir / "i2c.sock"))                      # bound, never listening: nobody serves it
    stale.close()
    with VirtualRobot(boards.load_board(str(mybot)), emu_dir) as robot:
        assert robot.socket_path.exists()
