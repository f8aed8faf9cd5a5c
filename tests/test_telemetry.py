"""Telemetry's disk waits are not the loop's: a cycle line is written and flushed at once,
its fsync done by the syncer thread; a failed fsync is the next line's fault."""
import errno
import json
import threading

import pytest

from polypod.firmware.telemetry import Telemetry, TelemetryError


class SlowDisk:
    """A telemetry file whose fsync waits until `release` is set (an SD card's flush), or fails."""

    def __init__(self, fail: bool = False):
        self.lines, self.flushed, self.synced = [], 0, 0
        self.fsync_started, self.release = threading.Event(), threading.Event()
        self.fail = fail

    def write(self, line):
        self.lines.append(line)

    def flush(self):
        self.flushed = len(self.lines)

    def fsync(self):
        self.fsync_started.set()
        self.release.wait(10)
        if self.fail:
            raise OSError(errno.EIO, "Input/output error")
        self.synced = self.flushed

    def sync(self):
        self.flush()
        self.fsync()

    def close(self):
        pass


def telemetry_on(disk) -> Telemetry:
    tel = Telemetry(None)
    tel.path, tel._f = "run.jsonl", disk
    return tel


def test_a_cycle_line_is_flushed_at_once_and_its_fsync_waits_in_another_thread():
    disk = SlowDisk()
    tel = telemetry_on(disk)
    tel.write("cycle", {"cycle": 1})             # returns while the disk is still busy
    assert disk.flushed == 1 and disk.fsync_started.wait(10) and disk.synced == 0
    assert json.loads(disk.lines[0]) == {"type": "cycle", "cycle": 1}
    disk.release.set()
    tel.close()                                   # the last pass syncs what was written
    assert disk.synced == 1


def test_the_summary_is_on_the_disk_when_write_returns():
    disk = SlowDisk()
    disk.release.set()
    tel = telemetry_on(disk)
    tel.write("summary", {"exit_code": 0})
    assert disk.synced == 1
    tel.close()


def test_a_failed_fsync_is_a_fault_at_the_next_line_which_goes_to_stderr(capsys):
    disk = SlowDisk(fail=True)
    disk.release.set()
    tel = telemetry_on(disk)
    tel.write("cycle", {"cycle": 1})
    for _ in range(1000):                          # the syncer notes its error
        if tel._syncer.error is not None:
            break
        threading.Event().wait(0.01)
    with pytest.raises(TelemetryError, match=r"telemetry run.jsonl cannot be written \(Input/output error\)"):
        tel.write("cycle", {"cycle": 2})
    assert json.loads(capsys.readouterr().err) == {"type": "cycle", "cycle": 2}
    tel.write("summary", {"exit_code": 3})         # after the fault: stderr, as every later line
    assert json.loads(capsys.readouterr().err)["type"] == "summary"
    assert len(disk.lines) == 1
