"""`--json` on the commands whose output a user pipes: one JSON object on stdout, nothing
else there, the same facts as the text (docs/command-line.md gives each shape). The
servo and scan commands are tested against the emulator in test_servo.py and
test_calibrate.py."""
import json
import re

from polypod import boards
from polypod.cli import main


def as_json(capsys, argv, code=0):
    assert main(argv) == code
    out = capsys.readouterr().out
    return json.loads(out)            # raises on anything but one JSON value


def test_board_list(capsys):
    got = as_json(capsys, ["board", "list", "--json"])
    assert [b["name"] for b in got] == boards.board_names()
    c12 = next(b for b in got if b["name"] == "centipede12")
    assert (c12["modules"], c12["legs"]) == (6, 12) and c12["description"].startswith("The paper's 12-legged robot")


def test_budget_says_what_its_table_says(capsys):
    assert main(["budget", "--board", "centipede12"]) == 0
    text = capsys.readouterr().out
    got = as_json(capsys, ["budget", "--board", "centipede12", "--json"])
    assert got["board"] == "centipede12" and got["rate_hz"] == 100 and got["period_ms"] == 10.0
    assert f"highest loop rate: {got['max_rate_hz']:.0f} Hz" in text
    worst = re.search(r"worst tick: dxl (\S+) ms, i2c (\S+) ms = (\S+) ms", text).groups()
    assert [f"{got['worst_tick_ms'][b]:.2f}" for b in ("dxl", "i2c")] + [f"{got['worst_tick_total_ms']:.2f}"] == \
        list(worst)
    sync = got["transactions"][0]
    # 12 AX-12A goals in one 1.0 sync write: 8 + 12 x 3 bytes (ID, 2-byte position), no reply
    assert (sync["bus"], sync["bytes_out"], sync["bytes_in"], sync["every_ticks"]) == ("dxl", 44, 0, 1)


def test_doctor_without_the_robot(capsys, tmp_path):
    board = tmp_path / "b.toml"
    board.write_text(boards.resolve("centipede8").read_text().replace("/dev/ttyUSB0", str(tmp_path / "none")))
    got = as_json(capsys, ["doctor", "--board", str(board), "--json"], code=1)
    assert got["board"] == "centipede8" and got["ready"] is False
    assert got["problems"] == sum(f["level"] == "FAIL" for f in got["findings"]) >= 1
    missing = next(f for f in got["findings"] if str(tmp_path / "none") in f["what"])
    assert missing["level"] == "FAIL" and "plug in the USB adapter" in missing["fix"]


def test_service_status(tmp_path, monkeypatch, capsys):
    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "systemctl").write_text("#!/bin/sh\nprintf 'LoadState=loaded\\nActiveState=failed\\nSubState=failed\\n"
                                      "NRestarts=4\\nMainPID=0\\nResult=exit-code\\nExecMainStatus=3\\n'\n")
    (bindir / "journalctl").write_text("#!/bin/sh\necho '2026-12-18T14:05:01+0000 vm polypod[80]: summary: 1 cycle, "
                                       "stop: fault: Dynamixel bus dxl: gone'\n")
    for p in bindir.iterdir():
        p.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bindir}:/usr/bin:/bin")
    got = as_json(capsys, ["service", "status", "--json"], code=1)
    assert {k: got[k] for k in ("unit", "installed", "active", "state", "restarts", "result", "exit_status")} == {
        "unit": "polypod.service", "installed": True, "active": False, "state": "failed", "restarts": 4,
        "result": "exit-code", "exit_status": 3}
    assert got["last_stop"] == {"reason": "fault: Dynamixel bus dxl: gone", "at": "2026-12-18T14:05:01+0000"}
