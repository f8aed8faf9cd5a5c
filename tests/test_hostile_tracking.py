"""`experiment --hardware --tracking FILE` (hostile input 10): the tracking file is read a
row at a time (a large one no longer takes memory by the gigabyte), and a FIFO, a device
or an oversized file is refused at once instead of hanging the trial."""
import os
import time
import tracemalloc

import pytest

from polypod.lab.trials import MAX_TRACKING_BYTES, track_displacement


def test_a_long_track_is_read_a_row_at_a_time(tmp_path):
    path = tmp_path / "track.csv"
    with open(path, "w") as f:
        f.write("time_s,x_m,y_m\n# the motion-capture's comment line\n")
        for k in range(200_000):                            # 2000 s at 100 Hz: 5 MB
            f.write(f"{k * 0.01:.2f},{0.1 + k * 1e-6:.6f},0.0\n")
    since = time.time() - 60
    tracemalloc.start()
    metres, how = track_displacement(path, since)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert metres == pytest.approx(0.199999, abs=1e-9) and "200000 samples over 1999.99 s" in how
    assert peak < 5 * 2 ** 20, peak                         # the rows were never all held (they were: ~100 MB)


def test_a_fifo_or_a_too_large_file_is_refused_at_once(tmp_path):
    fifo = tmp_path / "track.fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is not a regular file"):
        track_displacement(fifo, 0.0)                      # (an open() would wait for a writer for ever)
    big = tmp_path / "big.csv"
    with open(big, "wb") as f:
        f.truncate(MAX_TRACKING_BYTES + 1)
    with pytest.raises(ValueError, match="MB, more than one trial's track could be"):
        track_displacement(big, 0.0)


def test_with_prompts_auto_a_fifo_tracking_file_is_waited_on_never_opened(tmp_path, monkeypatch):
    import logging
    import threading

    from polypod.lab.trials import OnTheRobot, Stop
    fifo = tmp_path / "track.fifo"
    os.mkfifo(fifo)
    robot = OnTheRobot(logging.getLogger("tests.tracking"), 1, 0, str(fifo), auto=True)
    monkeypatch.setattr(OnTheRobot, "AUTO_WAIT_S", 0.3)
    outcome = []

    def wait():
        try:
            robot._tracked(time.time())
        except Stop:
            outcome.append("stopped")
    t = threading.Thread(target=wait, daemon=True)
    t.start()
    t.join(timeout=20)
    assert outcome == ["stopped"]           # an open() of the FIFO would have waited for a writer for ever
