"""The firmware lifecycle and the controller loop on a backend with no world."""
import json
import math

import pytest

from polypod.firmware.controllers import Feedback, OpenLoop, make_controller
from polypod.firmware.gait import Gait
from polypod.firmware.runtime import EXIT_FAULT, Firmware, Hooks
from polypod.firmware.telemetry import Telemetry, read_telemetry
from polypod.hal.interfaces import CONTACT, NO_CONTACT, UNKNOWN, HalFault
from polypod.hal.loopback import LoopbackHal


def ideal(board, drop=()):
    """The ideal contact pattern, with the legs in `drop` never touching. The gait's
    time starts when the start-up ramp ends (ramp_s on the loopback clock)."""
    g = Gait(board)

    def pattern(t):
        _, stance = g.targets(t - board.loop.ramp_s, 0.0)
        return [NO_CONTACT if k in drop else (CONTACT if s else NO_CONTACT) for k, s in enumerate(stance)]
    return pattern


def quiet():
    import logging
    log = logging.getLogger("polypod.test")
    log.setLevel(logging.CRITICAL)
    return log


def test_feedback_law_by_hand(board12):
    fb = Feedback(board12)          # K_p 90 deg, gamma_0 1, cap 50 deg
    assert math.degrees(fb.update(0.8, 0.0)) == pytest.approx(18.0)
    assert math.degrees(fb.update(0.2, 0.0)) == pytest.approx(50.0)     # 72 deg clipped to the cap
    assert fb.update(1.0, 0.3) == 0.0
    fb2 = Feedback(board12, gamma_0=0.7)
    assert fb2.update(0.9, 0.2) == 0.0                                   # negative clipped at 0
    assert fb.update(None, 0.25) == 0.25                                 # no gamma: hold


def test_controller_specs(board12):
    assert isinstance(make_controller(board12), Feedback)
    c = make_controller(board12, "open:20")
    assert isinstance(c, OpenLoop) and math.degrees(c.update(0.1, 0.0)) == pytest.approx(20)
    for bad in ("open:70", "open:x", "pid", "feedback:3"):
        with pytest.raises(ValueError):
            make_controller(board12, bad)


def test_lifecycle_and_a_v_updates_once_per_cycle(board12, tmp_path):
    # 3 of 12 legs never touch: gamma = 9/12 -> A_v = 90 (1 - 0.75) = 22.5 deg
    hal = LoopbackHal(board12, pattern=ideal(board12, drop=(0, 4, 9)))
    tel = tmp_path / "t.jsonl"
    res = Firmware(board12, hal, telemetry=Telemetry(str(tel)), log=quiet()).run(3)
    assert hal.lifecycle == ["configure", "activate", "deactivate", "close"]
    assert res.exit_code == 0 and res.stop_reason == "completed"
    g = [c["gamma"] for c in res.cycles]
    assert g == pytest.approx([0.75, 0.75, 0.75], abs=0.01)
    assert res.cycles[0]["a_v_deg"] == pytest.approx(0.0)
    assert res.cycles[0]["a_v_next_deg"] == pytest.approx(22.5, abs=1)
    assert res.cycles[1]["a_v_deg"] == pytest.approx(22.5, abs=1)
    assert res.cycles[0]["per_leg"]["L1"] == 0.0 and res.cycles[0]["per_leg"]["L2"] == pytest.approx(1.0, abs=0.02)
    header, cycles, summary = read_telemetry(str(tel))
    assert header["board"] == "centipede12" and header["board_sha256"] == board12.board_sha256
    assert [c["cycle"] for c in cycles] == [1, 2, 3]
    assert summary["cycles"] == 3 and summary["exit_code"] == 0
    # the contact map of L1 (never touches) and L2 (ideal: stance half the cycle)
    assert set(cycles[0]["contact_map"]["L1"]) == {"0"}
    assert cycles[0]["contact_map"]["L2"].count("1") == pytest.approx(24, abs=1)


def test_last_pose_is_neutral_and_ramp_starts_at_present(board12):
    hal = LoopbackHal(board12)
    hal.joints.present = [0.2] * 24            # wherever the robot was left
    written = []
    real_write = hal.joints.write
    hal.joints.write = lambda g: (written.append(list(g)), real_write(g))
    Firmware(board12, hal, log=quiet()).run(1)
    first_gait, _ = Gait(board12).targets(0.0, 0.0)
    # the first ramp step is close to the present pose, the ramp ends on the gait's first pose
    assert max(abs(a - 0.2) for a in written[0]) < 0.01
    n_ramp = round(board12.loop.ramp_s * board12.loop.rate_hz)
    assert written[n_ramp - 1] == pytest.approx(first_gait)
    assert written[-1] == pytest.approx([0.0] * 24)       # stop ramp ends at neutral


def test_sensor_fault_holds_a_v(board12):
    hal = LoopbackHal(board12, pattern=ideal(board12, drop=(0, 1, 2, 3, 4, 5)))  # gamma 0.5
    fw = Firmware(board12, hal, log=quiet())
    period_ticks = round(board12.gait.period_s * board12.loop.rate_hz)
    calls = {"n": 0}
    real = hal.contacts.read

    def read():
        calls["n"] += 1
        r = real()
        if calls["n"] > 1.5 * period_ticks:           # from mid cycle 2: the chip fails
            hal.sensor_fault = "chip a: 5 I2C errors"
            r.states = [UNKNOWN] * 12
            r.sensor_fault = hal.sensor_fault
        return r
    hal.contacts.read = read
    res = fw.run(3)
    a = [c["a_v_next_deg"] for c in res.cycles]
    assert a[0] == pytest.approx(45.0, abs=1)      # 90 (1 - 0.5)
    assert a[1] == a[0] and a[2] == a[0]           # held while the sensor is in fault
    assert res.cycles[2]["gamma"] is None


def test_hal_fault_stops_safely(board12, tmp_path):
    hal = LoopbackHal(board12)
    n = {"w": 0}
    real = hal.joints.write

    def write(g):
        n["w"] += 1
        if n["w"] == 1000:
            raise HalFault("leg_lift_3 (id 34) silent for 0.50 s", source="leg_lift_3")
        real(g)
    hal.joints.write = write
    tel = tmp_path / "t.jsonl"
    res = Firmware(board12, hal, telemetry=Telemetry(str(tel)), log=quiet()).run(5)
    assert res.exit_code == EXIT_FAULT and "leg_lift_3" in res.stop_reason
    assert hal.lifecycle[-2:] == ["deactivate", "close"]
    assert len(res.cycles) == 1                    # cycle 1 (ticks 200..799) completed before
    lines = [json.loads(x) for x in tel.read_text().splitlines()]
    assert [x["type"] for x in lines] == ["header", "cycle", "event", "summary"]
    assert lines[2]["source"] == "leg_lift_3"


def test_tracking_fault_stops_safely(board12):
    hal = LoopbackHal(board12)
    real = hal.joints.write

    def stuck_write(g):
        real(g)
        hal.joints.present[6] = 0.0                # leg_yaw_2 never moves
    hal.joints.write = stuck_write
    res = Firmware(board12, hal, log=quiet()).run(3)
    assert res.exit_code == EXIT_FAULT
    assert "tracking fault: leg_yaw_2" in res.stop_reason


def test_stop_request_finishes_tick_then_stops(board12):
    hal = LoopbackHal(board12)
    fw = Firmware(board12, hal, log=quiet())
    real = hal.contacts.read
    n = {"r": 0}

    def read():
        n["r"] += 1
        if n["r"] == 700:
            fw.request_stop("SIGTERM")
        return real()
    hal.contacts.read = read
    res = fw.run(None)
    assert res.exit_code == 0 and res.stop_reason == "SIGTERM"
    assert len(res.cycles) == 1 and hal.lifecycle[-1] == "close"


def test_overrun_skips_periods_and_gait_time_follows_deadlines(board12):
    hal = LoopbackHal(board12)
    real = hal.joints.write
    n = {"w": 0}

    def slow_write(g):
        n["w"] += 1
        real(g)
        if n["w"] == 500:
            hal.clock.t += 0.045                   # one tick takes 45 ms: 4 periods skipped
    hal.joints.write = slow_write
    res = Firmware(board12, hal, log=quiet()).run(2)
    assert res.summary["missed_periods"] == 4 and res.summary["overruns"] == 1
    assert res.cycles[0]["loop"]["missed_periods"] == 4
    assert res.cycles[1]["t_s"] == pytest.approx(12.0)


def test_overrun_warnings_are_throttled_on_the_hal_clock(board12):
    # every tick takes 15 ms of the loopback's clock at 100 Hz: each one overruns. The
    # 2 cycles walk 12 s of that clock in far less wall time; one warning per 5 s of HAL
    # time is 3 (at 0, 5 and 10 s of walking), where the wall clock would allow only 1.
    import logging

    class Count(logging.Handler):
        lines: list = []

        def emit(self, record):
            if "loop overrun" in record.getMessage():
                self.lines.append(record.getMessage())
    log = logging.getLogger("polypod.test.overrun")
    log.setLevel(logging.WARNING)
    log.propagate = False
    counter = Count()
    log.addHandler(counter)
    res = Firmware(board12, LoopbackHal(board12, write_s=0.015), log=log).run(2)
    assert res.summary["overruns"] > 500
    assert len(counter.lines) == 3


@pytest.mark.slow
def test_a_run_until_stopped_keeps_flat_memory_and_full_summary():
    from polypod import boards
    from polypod.firmware.runtime import KEEP_LAST_CYCLES
    board = boards.load_board("centipede8", ["gait.period_s=0.5", "loop.ramp_s=0.1", "loop.stop_ramp_s=0.1"])
    hal = LoopbackHal(board, pattern=ideal(board, drop=(0,)))   # L1's toe never reads contact
    fw = Firmware(board, hal, make_controller(board, "open:10"), log=quiet())

    class StopAt:
        def write(self, kind, record):
            if kind == "cycle" and record["cycle"] == KEEP_LAST_CYCLES + 30:
                fw.request_stop("enough")

        def close(self):
            pass
    fw.telemetry = StopAt()
    res = fw.run(None)
    assert res.summary["cycles"] == KEEP_LAST_CYCLES + 30
    assert len(res.cycles) == KEEP_LAST_CYCLES and res.cycles[0]["cycle"] == 31
    # L1 is found stuck within 4 cycles (8 transitions) and left out: gamma is the 7 good legs'
    assert res.cycles[-1]["faulty_legs"] == ["L1"] and res.cycles[-1]["gamma"] == pytest.approx(1.0, abs=0.02)
    assert 0.99 < res.summary["gamma_mean"] < 1.0
    assert res.summary["a_v_deg_mean"] == pytest.approx(10.0)


def test_probe_sees_every_walking_tick_with_the_gait_of_its_time(board12):
    # 1 cycle of 6 s at 100 Hz: ticks t = 0, 0.01, ..., 5.99 s walk (600); the tick at
    # 6.00 s closes the cycle and ends the run before its goals are made
    seen = []
    hal = LoopbackHal(board12, ideal(board12))
    fw = Firmware(board12, hal, OpenLoop(board12, math.radians(20.0)), log=quiet(),
                  hooks=Hooks(probe=lambda t, stance, reading, goals: seen.append((t, list(stance), list(goals)))))
    fw.run(1)
    assert len(seen) == 600
    g = Gait(board12)
    for t, stance, goals in (seen[0], seen[137], seen[-1]):
        want_goals, want_stance = g.targets(t, math.radians(20.0))
        assert stance == want_stance
        assert goals == pytest.approx(want_goals, abs=1e-12)
    assert seen[137][0] == pytest.approx(1.37)


def test_a_run_whose_loop_kept_missing_deadlines_is_not_a_clean_completion(board8):
    """A loop that misses deadlines now and then, too few at once to stop it (each 16th
    tick 35 ms late: 3 of 19 deadlines, under the half that stops a walk), walked its
    cycles but not quite the gait: said, and exit 3."""
    from polypod.firmware.runtime import EXIT_FAULT, Firmware
    from polypod.hal.loopback import LoopbackHal, ManualClock

    class WallLike(ManualClock):
        """Reports lateness as a wall clock does."""
        n = 0

        def sleep_until(self, deadline_s):
            if deadline_s > 3.0:
                self.n += 1
                if self.n % 16 == 0:
                    self.t = deadline_s + 0.035      # off the 10 ms grid: 3 deadlines pass, not 2 or 4
                    return 0.035
            self.t = max(self.t, deadline_s)
            return 0.0
    fw = Firmware(board8, LoopbackHal(board8, clock=WallLike()))
    result = fw.run(1)
    assert result.completed == 1 and result.exit_code == EXIT_FAULT
    assert result.stop_reason.startswith("completed, but the loop missed ")
    assert "the longest stall 0.03 s: it did not keep its rate" in result.stop_reason


def test_a_stall_of_a_second_stops_the_walk_at_once(board8):
    """A device that blocks the loop for a second (a stalled I2C server, say): a safe stop
    at the tick it ends, exit 3."""
    from polypod.hal.loopback import ManualClock

    class WallLike(ManualClock):
        stalled = False

        def sleep_until(self, deadline_s):
            if not self.stalled and deadline_s > 3.0:
                self.stalled = True
                self.t = deadline_s + 1.005
                return 1.005
            self.t = max(self.t, deadline_s)
            return 0.0
    hal = LoopbackHal(board8, clock=WallLike())
    result = Firmware(board8, hal, log=quiet()).run(1)
    assert result.completed == 0 and result.exit_code == EXIT_FAULT
    assert "the loop cannot keep its 100 Hz: one tick took 1.00 s (100 periods)" in result.stop_reason
    assert hal.lifecycle[-2:] == ["deactivate", "close"]


class WallClock:
    """A clock that reports how late it woke (as the robot's does), moved by the test."""

    def __init__(self):
        self.t = 100.0

    def now_s(self):
        return self.t

    def sleep_until(self, deadline_s):
        late = max(0.0, self.t - deadline_s)
        self.t = max(self.t, deadline_s)
        return late


class Notifier:
    def __init__(self):
        self.fed, self.ready_at = 0, None

    def ready(self):
        self.ready_at = self.fed

    def watchdog(self):
        self.fed += 1

    def stopping(self):
        pass

    def status(self, text):
        pass


def test_a_hanging_bus_stops_the_robot_and_starves_the_watchdog(board12):
    """The third hostile campaign's I2C bus that hangs mid-walk: each read then blocks
    for 100 ms, so the loop walks at a tenth of its rate. It stops safely within the rate
    window, and no tick of the hanging bus feeds the watchdog."""
    hal = LoopbackHal(board12, clock=WallClock())
    real, n = hal.contacts.read, {"reads": 0, "fed_at_hang": None}
    notifier = Notifier()

    def hanging_read():
        n["reads"] += 1
        if n["reads"] > 700:                          # a few seconds into the walk
            if n["fed_at_hang"] is None:
                n["fed_at_hang"] = notifier.fed
            hal.clock.t += 0.1                        # the transfer's timeout, every tick
        return real()
    hal.contacts.read = hanging_read
    res = Firmware(board12, hal, log=quiet(), notifier=notifier).run(0)
    assert res.exit_code == EXIT_FAULT
    assert "the loop cannot keep its 100 Hz: it missed" in res.stop_reason and "polypod doctor" in res.stop_reason
    assert n["reads"] - 700 <= 12                     # 10 periods missed a tick: half of 200 within 10 ticks
    assert notifier.fed == n["fed_at_hang"]           # not one feed once the bus hung
    assert hal.lifecycle[-2:] == ["deactivate", "close"]


def test_a_cycle_line_is_written_after_the_goals_of_the_tick_that_closes_the_cycle(board12):
    # the telemetry line, the log line and the collection wait for the tick's goals:
    # the fsync behind them must never delay a write to the servos
    order = []
    hal = LoopbackHal(board12)
    real = hal.joints.write

    def write(goals):
        order.append(("goals", hal.clock.now_s()))
        real(goals)
    hal.joints.write = write

    class Lines(Telemetry):
        def write(self, kind, record):
            order.append((kind, hal.clock.now_s()))
    res = Firmware(board12, hal, telemetry=Lines(None), log=quiet()).run(2)
    assert res.exit_code == 0 and len(res.cycles) == 2
    first = next(k for k, (kind, _) in enumerate(order) if kind == "cycle")
    kind, t_s = order[first - 1]
    assert kind == "goals" and t_s == order[first][1]      # the same tick's goals, before it
    assert order[first + 1][0] == "goals" and order[first + 1][1] > t_s
