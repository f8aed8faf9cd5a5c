"""`polypod bench`: the live page's cost to the loop, and the cost of a video frame.

The loop runs for real at the board's rate (the wall clock, a backend that costs
nothing) three times: no publisher, publishing with the page closed (nobody connected
to the live socket), publishing with the page open (a real `polypod live` and a reader
on its event stream). Lateness p99 is the worst cycle's; missed periods are the run's.
"""
from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

WALK_CYCLES = 2


def _free_port(kind) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _walk(board, path: str | None) -> tuple[float, int, int]:
    from polypod.firmware.publish import Publisher
    from polypod.firmware.runtime import Firmware
    from polypod.firmware.telemetry import Telemetry
    from polypod.hal.interfaces import MonotonicClock
    from polypod.lab.bench import _quiet, ideal_loopback
    hal = ideal_loopback(board, MonotonicClock())
    pub = Publisher(path) if path else None
    res = Firmware(board, hal, telemetry=Telemetry(None, pub), log=_quiet()).run(WALK_CYCLES)
    if pub is not None:
        pub.close()
    p99 = max(c["loop"]["lateness_ms"]["p99"] for c in res.cycles)
    return p99, res.summary["missed_periods"], pub.sent if pub else 0


def _reader(url: str, got: list, stop: threading.Event) -> None:
    with urllib.request.urlopen(url, timeout=30) as r:
        for line in r:
            if line.startswith(b"data:"):
                got.append(len(line))
            if stop.is_set():
                return


def loop_with_page(board) -> list[str]:
    """Lines: lateness p99 and missed periods with no publisher, page closed, page open."""
    from polypod import boards
    b = boards.load_board(board.path, ["gait.period_s=3", "loop.ramp_s=0.5", "loop.stop_ramp_s=0.5"])
    folder = tempfile.mkdtemp(prefix="polypod-bench-")
    path = os.path.join(folder, "live.sock")
    off = _walk(b, None)
    closed = _walk(b, path)
    http = _free_port(socket.SOCK_STREAM)
    live = subprocess.Popen([sys.executable, "-m", "polypod", "live", "--port", str(http), "--from", path],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        live.stdout.readline()
        got, stop = [], threading.Event()
        t = threading.Thread(target=_reader, args=(f"http://127.0.0.1:{http}/events", got, stop), daemon=True)
        t.start()
        time.sleep(0.5)
        opened = _walk(b, path)
        stop.set()
    finally:
        live.terminate()
        live.wait(timeout=20)
        os.rmdir(folder)
    rows = [("no publisher", off), ("page closed", closed), ("page open", opened)]
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    out = [f"loop at {b.loop.rate_hz:g} Hz on the wall clock, {WALK_CYCLES} cycles of {b.gait.period_s:g} s each "
           f"(machine load average {load}: lateness is the machine's as much as ours):"]
    out += [f"  {name:<13} lateness p99 {p99:6.3f} ms, missed periods {missed}, messages {sent}"
            for name, (p99, missed, sent) in rows]
    out.append(f"  page open: the reader got {len(got)} messages")
    return out


def publish_cost_us() -> float:
    """us per state message of a 12-legged snapshot (JSON + send to one page)."""
    from polypod.firmware.publish import Publisher
    folder = tempfile.mkdtemp(prefix="polypod-bench-")
    pub = Publisher(os.path.join(folder, "live.sock"))
    page = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    page.connect(pub.path)
    page.setblocking(False)
    snap = {"t_s": 12.34, "cycle": 3, "stance": [1, 0] * 6, "contact": [1, 0] * 6, "goal_deg": [12.34] * 24,
            "present_deg": [12.3] * 24, "a_v_deg": 30.0, "a_v_target_deg": 30.0, "ticks": 1234, "overruns": 0,
            "missed_periods": 0, "health": {}}
    n = 2000
    t0 = time.perf_counter()
    for k in range(n):
        pub.state(k, dict(snap))
        try:
            page.recv(65536)
        except BlockingIOError:
            pass
    cost_us = (time.perf_counter() - t0) / n * 1e6
    page.close()
    pub.close()
    os.rmdir(folder)
    return cost_us


def video_frame_ms(board, backend: str, size=(640, 360)) -> float:
    """ms of wall time per frame (draw + caption + encode) of a short walk."""
    import tempfile
    os.environ.setdefault("MUJOCO_GL", "egl")
    from polypod.backends import build_hal
    from polypod.firmware.runtime import Firmware
    from polypod.firmware.telemetry import Telemetry
    from polypod.lab.bench import _quiet
    from polypod.video import recorder_for
    from polypod.sim.terrain import make_terrain
    hal = build_hal(board, backend, terrain=make_terrain("rugose:0.32", seed=1), seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        rec = recorder_for(hal, os.path.join(tmp, "walk.mp4"), None, 30.0, size)
        Firmware(board, hal, telemetry=rec.attach(hal, Telemetry(None)), log=_quiet()).run(1)
        rec.close()
    return rec.render_s / rec.frames * 1e3


def run(board_name: str) -> list[str]:
    from polypod import boards
    board = boards.load_board(board_name)
    out = loop_with_page(board)
    out.append(f"state message (JSON + non-blocking send to one page, and its read): {publish_cost_us():.1f} us, "
               f"every {round(board.loop.rate_hz / 5.0)} ticks")
    try:
        short = boards.load_board(board_name, ["gait.period_s=2", "loop.ramp_s=0.5", "loop.stop_ramp_s=0.5"])
        for backend in ("physics", "kinematic"):
            out.append(f"video frame 640x360 ({backend}): {video_frame_ms(short, backend):.1f} ms "
                       f"(draw + caption + H.264 encode)")
    except (ValueError, ImportError) as e:
        out.append(f"video frame: not measured ({e})")
    return out
