"""The firmware: lifecycle and the fixed-rate `read -> update -> write` loop.

    configure -> activate (ramp from the present pose to the gait's first pose)
              -> run (one tick per period on absolute deadlines)
              -> deactivate (ramp to the neutral pose, torque off)

Per tick: read contacts and present angles; sample the gait at the tick's time with
the blended A_v; accumulate the contact ratio; check tracking; write the goals. At
each half cycle the contact slot closes; at the end of each update window the
controller picks the next A_v; at each cycle end one telemetry line is written.
A stop request (SIGINT/SIGTERM via the CLI) finishes the tick, then stops safely;
a HAL fault or tracking fault stops safely with a log line. The gait time of tick k
is k T: the goals of a tick are the gait at that tick's deadline.
"""
from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

from polypod import __version__
from polypod.boards import is_shipped
from polypod.firmware.contact import MIN_VALID_SHARE, ContactRatio
from polypod.firmware.controllers import AmplitudeController, make_controller
from polypod.firmware.gait import AmplitudeBlend, Gait
from polypod.firmware.loop import FixedRate, RateFault
from polypod.firmware.realtime import QuietCollector
from polypod.firmware.safety import TrackingFault, TrackingMonitor
from polypod.firmware.telemetry import SCHEMA_VERSION, CycleRecord, Telemetry, TelemetryError
from polypod.hal.interfaces import HalConfigError, HalError, HalFault

EXIT_OK, EXIT_FAULT = 0, 3
OVERRUN_WARN_EVERY_S = 5.0  # throttle: at most one overrun warning per this long
# A run that stalled this long at once (a device blocking the loop), or missed this share
# of its deadlines, did not walk as the gait says: not a clean end, whatever stopped it.
MAX_STALL_S = 0.5
MAX_MISSED_SHARE = 0.05
# While walking: a tick that skipped MAX_STALL_S, or this share of the deadlines of the
# last RATE_WINDOW_S missed (the loop at half its rate or less), stops the robot safely
# (it no longer walks the gait); only a loop that keeps its rate feeds the supervisor's
# watchdog. Half, not less: a loaded machine at normal priority misses a few periods in a
# burst and walks on (docs/performance.md, "Real time (2026-12-18)").
RATE_WINDOW_S = 2.0
RATE_STOP_SHARE = 0.5


class _NullNotifier:
    def ready(self): pass
    def watchdog(self): pass
    def stopping(self): pass
    def status(self, text): pass


@dataclass
class RunResult:
    """Cycle records (all of them for a bounded run; the last `KEEP_LAST_CYCLES` of a run
    until stopped, so a robot walking for days keeps flat memory: the telemetry file
    has them all), the summary, why it stopped."""

    cycles: list[dict] | deque = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    stop_reason: str = "completed"
    exit_code: int = EXIT_OK
    completed: int = 0                 # cycles walked
    _sums: dict = field(default_factory=lambda: {"disp": [0.0, 0], "gamma": [0.0, 0], "a_v": [0.0, 0]})

    def add(self, rec: dict) -> None:
        self.cycles.append(rec)
        self.completed += 1
        for key, value in (("disp", rec["displacement_bl"]), ("gamma", rec["gamma"]), ("a_v", rec["a_v_deg"])):
            if value is not None:
                self._sums[key][0] += value
                self._sums[key][1] += 1

    def mean(self, key: str) -> float | None:
        total, n = self._sums[key]
        return total / n if n else None


KEEP_LAST_CYCLES = 100


def smoothstep(x: float) -> float:
    """0 -> 1 with zero slope at both ends (ramps start and end without a jolt)."""
    x = min(1.0, max(0.0, x))
    return 0.5 - 0.5 * math.cos(math.pi * x)


class Firmware:
    def __init__(self, board, hal, controller: AmplitudeController | None = None, telemetry: Telemetry | None = None,
                 notifier=None, log: logging.Logger | None = None, run_info: dict | None = None,
                 hooks: Hooks | None = None):
        self.board, self.hal = board, hal
        self.hooks = hooks or Hooks()
        self.gait = self.hooks.gait or Gait(board)
        self.controller = controller or make_controller(board)
        self.telemetry = telemetry or Telemetry(None)
        self.notifier = notifier or _NullNotifier()
        self.log = log or logging.getLogger("polypod")
        self.run_info = run_info or {}
        self.dt = board.loop.period_s
        self.n_legs = len(board.legs)
        self.slots_per_update = int(round(2 * board.controller.update_every_cycles))
        self.contact = ContactRatio(self.n_legs, board.safety.stuck_transitions, self.slots_per_update)
        self.monitor = TrackingMonitor(board)
        self.stalls = 0
        self.loop: FixedRate | None = None     # exists from activation on
        self.final_goals: list[float] = []
        self._sent: list[float] | None = None   # the last goals written (a stop ramps from them)
        self._stop_reason: str | None = None
        self._last_warn = -math.inf
        self._warned_overruns = 0
        self.collector = QuietCollector()      # the garbage collector out of the ticks (realtime.py)
        self.latest = _LatestPresent(len(board.joints))
        self.publisher = getattr(self.telemetry, "publisher", None)   # live state (publish.py)

    # ------------------------------------------------------------ control
    def request_stop(self, reason: str = "stop requested") -> None:
        """Safe to call from a signal handler: the running tick finishes first."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def run(self, cycles: float | None = None) -> RunResult:
        """Configure, activate, walk `cycles` gait cycles (None or 0: until stopped), stop safely.

        A stop request is honoured in every phase: before torque on nothing moves; during
        the start-up ramp the stop ramp starts from the last goals written. Any exception
        while the robot is configured, moving or stopping is a fault: safe stop, exit 3."""
        hal = self.hal
        result = RunResult() if cycles else RunResult(cycles=deque(maxlen=KEEP_LAST_CYCLES))
        configured = False
        try:
            self.telemetry.write("header", self._header())
            self._configure()
            configured = True
            if not self._stop_reason:
                hal.activate()
                self.collector.start()     # its full collection costs ms: before the first deadline
                self.loop = FixedRate(hal.clock, self.dt, RATE_WINDOW_S)
                self.loop.start()
                self._ramp_in()
            if not self._stop_reason:
                self.notifier.ready()
                self.notifier.status("walking")
                self._walk(cycles, result)
        except HalConfigError as e:
            if not configured:
                # misconfiguration (device missing, permission, model mismatch): nothing moved,
                # so no safe-stop sequence; the caller prints the one line
                self.telemetry.close()
                raise
            self._fault(result, e)
        except (HalError, TrackingFault, TelemetryError, RateFault) as e:
            self._fault(result, e)
        except Exception as e:      # a backend's or a library's own error: still a safe stop
            self.log.debug("unexpected error", exc_info=True)
            self._fault(result, HalFault(f"unexpected {type(e).__name__}: {e}", "firmware"))
        finally:
            if result.exit_code == EXIT_OK and self._stop_reason:
                result.stop_reason = self._stop_reason
            late = self.loop.kept_rate(MAX_STALL_S, MAX_MISSED_SHARE) if self.loop is not None else None
            if result.exit_code == EXIT_OK and late:
                result.stop_reason = f"{result.stop_reason}, but {late}"
                result.exit_code = EXIT_FAULT
                self.log.error("%s", late)
            self.notifier.stopping()
            why = self._stop_reason or ("fault" if result.exit_code else "done")
            if configured:
                self._shutdown(why)
            self.collector.stop()
            result.summary = self._summary(result)
            try:
                self.telemetry.write("summary", result.summary)
            except TelemetryError as e:        # the disk filled at the very end: still a fault
                self._fault(result, e)
                result.summary = self._summary(result)
                self.telemetry.write("summary", result.summary)   # to stderr now
            self.telemetry.close()
        return result

    def _configure(self) -> None:
        try:
            self.hal.configure()
        except BaseException:
            self._close_quietly()      # whatever configure opened is released; nothing moved
            raise

    def _fault(self, result: RunResult, e: Exception) -> None:
        result.stop_reason = f"fault: {e}"
        result.exit_code = EXIT_FAULT
        hint = f" ({self.hooks.tracking_hint})" if isinstance(e, TrackingFault) and self.hooks.tracking_hint else ""
        self.log.error("safe stop: %s%s", e, hint)
        self.telemetry.write("event", {"kind": "fault", "message": str(e),
                                       "source": getattr(e, "source", getattr(e, "joint", ""))})

    def _send(self, goals: list[float]) -> None:
        """Every goal write goes through here: a stop ramps from what was last sent."""
        self.hal.joints.write(goals)
        self._sent = goals

    # ------------------------------------------------------------ phases
    def _present_pose(self, fallback: list[float]) -> list[float]:
        """Present angles of every joint; backends that read round-robin need a few ticks."""
        pose: list[float | None] = [None] * len(fallback)
        for _ in range(len(fallback) + 1):
            if self._stop_reason:
                break
            for k, p in enumerate(self.hal.joints.read()):
                if p is not None:
                    pose[k] = p
            if all(p is not None for p in pose):
                break
            self.hal.clock.sleep_until(self.hal.clock.now_s() + self.dt)
        missing = [self.board.joints[k].name for k, p in enumerate(pose) if p is None]
        if missing:
            self.log.warning("no present angle for %s: ramping from the first gait pose", ", ".join(missing))
        return [fallback[k] if p is None else p for k, p in enumerate(pose)]

    def _ramp(self, start: list[float], end: list[float], duration_s: float, ramp_in: bool = False) -> None:
        """Smooth move from `start` to `end`; the ramp-in ends at a stop request. A recording
        has its ticks: the ramp-in's up to one tick before gait time 0, the stop's after the
        last tick recorded."""
        steps = max(1, math.ceil(duration_s / self.dt))
        rec = self.hooks.recorder
        for i in range(1, steps + 1):
            if ramp_in and self._stop_reason:
                return
            s = smoothstep(i / steps)
            goals = [a + (b - a) * s for a, b in zip(start, end)]
            self._send(goals)
            if rec is not None:
                rec.ramp(goals, self.loop, self.hal.head_pose(), (i - steps - 1) * self.dt if ramp_in else None)
            self.loop.wait()

    def _ramp_in(self) -> None:
        a0 = self.controller.initial_rad()
        first, _ = self.gait.targets(0.0, a0)
        start = self._present_pose(first)
        self._ramp(start, first, self.board.loop.ramp_s, ramp_in=True)

    def _walk(self, cycles: float | None, result: RunResult) -> None:
        """Tick until `cycles` gait cycles closed (None: until stopped) or a stop request."""
        hal, loop = self.hal, self.loop
        a_v = self.controller.initial_rad()
        w = _Walk(goals=[0.0] * len(self.board.joints), prev_goals=[0.0] * len(self.board.joints),
                  stance=[False] * self.n_legs, a_v=a_v,
                  blend=AmplitudeBlend(self.gait.omega_rad_s, a_v, 0.0, a_v), k0=loop.k, last_k=loop.k,
                  odo0=hal.odometry_m(), cyc=_CycleAccumulator(self.n_legs))
        self.gait.sample(0.0, a_v, w.prev_goals, w.stance)
        if self.publisher is not None:
            self.publisher.start(self.board.loop.rate_hz)
        target_cycles = cycles if cycles else math.inf
        half_s = self.gait.period_s / 2.0
        closed: list[dict] = []     # cycle records, written once this tick's goals are out
        while True:
            t_g = (loop.k - w.k0) * self.dt
            reading, present = hal.read()
            now_s = hal.clock.now_s()
            self.latest.update(present, now_s)
            a_applied = w.blend.step((loop.k - w.last_k) * self.dt)
            w.last_k = loop.k
            done = False
            while w.closed < int(t_g // half_s) and not done:    # a half cycle ended before this tick
                rec = self._close_half_cycle(w, t_g, now_s)
                if rec is not None:
                    closed.append(rec)
                    done = result.completed + len(closed) >= target_cycles
            if done or self._stop_reason:
                self._publish_cycles(closed, result)
                return
            try:
                self._tick(w, t_g, now_s, reading, present, a_applied)
            finally:          # the goals are out (or the tick failed): the cycle's lines, the collection
                self._publish_cycles(closed, result)
            skipped = loop.wait()
            losing = loop.losing_rate(MAX_STALL_S, RATE_STOP_SHARE)
            if losing:
                raise RateFault(f"the loop cannot keep its {self.board.loop.rate_hz:g} Hz: {losing}; a device is "
                                "blocking it (an I2C bus or a USB adapter that hangs?): check the devices and their "
                                "cables (polypod doctor)")
            if skipped:
                self._warn_overrun(t_g)
            else:
                self.notifier.watchdog()          # fed only while the loop keeps its rate

    def _close_half_cycle(self, w: "_Walk", t_g: float, now_s: float) -> dict | None:
        """Close the contact slot; at an update window's end the controller picks the next
        A_v; at a cycle's end its record is made and returned (None otherwise)."""
        self.contact.close_slot()
        w.closed += 1
        if w.closed % self.slots_per_update == 0:
            gamma = None if w.sensor_fault_in_window else self.contact.update_gamma()
            # no gamma (every sensor faulty or in fault): hold the target A_v; otherwise the
            # controller is told the A_v that was in force while gamma was measured
            if gamma is not None:
                w.a_v = self.controller.update(gamma, w.win_sum / w.win_n if w.win_n else w.a_v)
            w.blend.set_target(w.a_v)
            w.sensor_fault_in_window = False
            w.win_sum, w.win_n = 0.0, 0
        if w.closed % 2:
            return None
        odo = self.hal.odometry_m()
        rec = self._cycle_record(w.closed // 2, t_g, w.cyc, w.a_v, w.odo0, odo, w.prev_goals, now_s)
        w.odo0 = odo
        w.cyc = _CycleAccumulator(self.n_legs)
        return rec

    def _publish_cycles(self, records: list[dict], result: RunResult) -> None:
        """The closed cycles' records to the result, the telemetry and the log; then the
        garbage collector's turn. Empties `records`."""
        if not records:
            return
        for rec in records:
            result.add(rec)
            self.telemetry.write("cycle", rec)
            self._log_cycle(rec)
        records.clear()
        self.collector.collect()

    def _tick(self, w: "_Walk", t_g: float, now_s: float, reading, present, a_applied: float) -> None:
        """One tick's update and write: the gait at the tick's time, the contact ratio, the
        observers, the tracking check, the goals, the HAL's events, the live state."""
        hal, hooks, pub = self.hal, self.hooks, self.publisher
        self.gait.sample(t_g, a_applied, w.goals, w.stance)
        if reading.sensor_fault:
            w.sensor_fault_in_window = True
        self.contact.add(w.stance, reading.states, (t_g % self.gait.period_s) / self.gait.period_s)
        if hooks.probe is not None:
            hooks.probe(t_g, w.stance, reading, w.goals)
        w.cyc.add(reading.counts, w.blend.target_rad, a_applied)
        w.win_sum, w.win_n = w.win_sum + a_applied, w.win_n + 1
        try:
            self.monitor.check(now_s, w.prev_goals, present)
        except TrackingFault as e:
            if hooks.stop_on_tracking:
                raise
            self.stalls += 1
            # the firmware's own event, after what the HAL reported so far this tick
            self._record_events(w.cyc, hal.drain_events(), pub)
            self._record_events(w.cyc, [{"kind": "stall", "joint": e.joint, "message": str(e)}], pub)
            self.monitor.reset()
        self._send(w.goals)
        if hooks.recorder is not None:     # after the write: its copies (and each second the health) can wait
            hooks.recorder.tick(t_g, now_s, w.goals, self.latest, w.stance, reading, a_applied, w.blend.target_rad,
                                self.loop, hal.head_pose(), hal.health)
        w.goals, w.prev_goals = w.prev_goals, w.goals
        self._record_events(w.cyc, hal.drain_events(), pub)
        if pub is not None and pub.due(self.loop.k):
            pub.state(self.loop.k, self._live_state(t_g, w.closed, w.stance, reading, w.prev_goals, now_s, w.blend))

    def _shutdown(self, why: str) -> None:
        """Ramp from the last goals sent to neutral if the bus still works, then torque
        off, then close; never raises. Nothing sent since torque on: the servos hold
        where they were, so torque goes off with no ramp."""
        hal = self.hal
        try:
            if self.loop is not None and self._sent is not None:
                self.final_goals = list(self._sent)
                self.log.info("stopping (%s): ramp to the neutral pose over %.1f s", why, self.board.loop.stop_ramp_s)
                self._ramp(self.final_goals, [0.0] * len(self.final_goals), self.board.loop.stop_ramp_s)
                self.final_goals = [0.0] * len(self.final_goals)
            elif self.loop is not None:
                self.log.info("stopping (%s): nothing moved yet", why)
            else:
                self.log.info("stopping (%s) before torque on: nothing moved", why)
        except Exception as e:
            self.log.error("stop ramp aborted (%s): torque off now", e)
        if self.loop is None:
            self._close_quietly()
            return
        self._close_quietly(hal.deactivate)
        self.log.info("torque off")

    def _close_quietly(self, *first) -> None:
        for step in (*first, self.hal.close):
            try:
                step()
            except Exception as e:
                self.log.error("%s failed: %s", step.__name__, e)

    # ------------------------------------------------------------ records
    def _record_events(self, cyc, events: list[dict], pub=None) -> None:
        for ev in events:
            cyc.events.append(ev)
            self.log.warning("%s", _event_line(ev))
            if pub is not None:
                pub.event(ev)

    def _warn_overrun(self, t_g: float) -> None:
        now = self.hal.clock.now_s()   # the HAL's clock: virtual time in a simulator
        if now - self._last_warn >= OVERRUN_WARN_EVERY_S:
            self.log.warning("loop overrun at t=%.2f s: %d periods skipped so far (%d overruns)",
                             t_g, self.loop.missed, self.loop.overruns)
            self._last_warn = now

    def _header(self) -> dict:
        b = self.board
        # a shipped board is its name and hash; its path would only say where the package is installed
        return {"schema": SCHEMA_VERSION, "polypod": __version__, "board": b.name,
                "board_path": None if is_shipped(b) else b.path,
                "board_sha256": b.board_sha256, "calibration_sha256": b.calibration_sha256 or None,
                "controller": self.controller.name, "rate_hz": b.loop.rate_hz, "period_s": b.gait.period_s,
                "legs": list(b.leg_names), "joints": list(b.joint_names),
                "simulated": self.hal.is_simulated, **self.run_info}

    def _cycle_record(self, cycle, t_g, cyc, a_v_next, odo0, odo, goals, now_s) -> dict:
        summ = self.contact.cycle_summary()
        legs = self.board.leg_names
        disp = None
        if odo is not None and odo0 is not None:
            disp = (odo[0] - odo0[0]) / self.board.body_length_m
        deg = math.degrees
        return CycleRecord(
            cycle=cycle,
            t_s=round(t_g, 6),
            gamma=summ["gamma"],
            contact_valid_share=None if summ["valid_share"] is None else round(summ["valid_share"], 3),
            a_v_deg=deg(cyc.mean_target()),
            a_v_applied_mean_deg=deg(cyc.mean_applied()),
            a_v_next_deg=deg(a_v_next),
            displacement_bl=disp,
            x_m=None if odo is None else odo[0],
            per_leg=dict(zip(legs, summ["per_leg"])),
            faulty_legs=[legs[k] for k in summ["faulty"]],
            contact_map=dict(zip(legs, summ["contact_map"])),
            counts={legs[k]: [cyc.cmin[k], cyc.cmax[k]] for k in range(self.n_legs)},
            goal_deg=[round(deg(g), 2) for g in goals],
            present_deg=self.latest.degrees(),
            present_age_s=self.latest.ages_s(now_s),
            loop=self.loop.window_stats(),
            events=cyc.events,
            health=self.hal.health(),
        ).as_dict()

    def _live_state(self, t_g, closed, stance, reading, goals, now_s, blend) -> dict:
        deg, loop = math.degrees, self.loop
        return {"t_s": round(t_g, 3), "cycle": closed // 2 + 1, "stance": [int(s) for s in stance],
                "contact": list(reading.states), "counts": list(reading.counts),
                "lateness_ms": None if loop.late_s is None else round(1e3 * loop.late_s, 3),
                "goal_deg": [round(deg(g), 2) for g in goals],
                "present_deg": self.latest.degrees(), "present_age_s": self.latest.ages_s(now_s),
                "a_v_deg": deg(blend.value_rad), "a_v_target_deg": deg(blend.target_rad),
                "ticks": loop.ticks, "overruns": loop.overruns, "missed_periods": loop.missed,
                "pose": _rounded(self.hal.head_pose()), "health": self.hal.health()}

    def _log_cycle(self, rec: dict) -> None:
        g = "n/a" if rec["gamma"] is None else f"{rec['gamma']:.3f}"
        share = rec["contact_valid_share"]
        if rec["gamma"] is None and share is not None and share < MIN_VALID_SHARE:
            g += f" (only {100 * share:.0f} % of contact samples valid, {100 * MIN_VALID_SHARE:.0f} % needed)"
        d = "" if rec["displacement_bl"] is None else f", displacement {rec['displacement_bl']:+.3f} BL"
        p99 = rec["loop"]["lateness_ms"]["p99"]
        late = "n/a (virtual clock)" if p99 is None else f"{p99:.2f} ms"
        self.log.info("cycle %d: gamma %s, A_v %.1f deg -> %.1f deg%s, late p99 %s, missed %d",
                      rec["cycle"], g, rec["a_v_deg"], rec["a_v_next_deg"], d, late, rec["loop"]["missed_periods"])

    def _summary(self, result: RunResult) -> dict:
        loop = self.loop
        return {
            "cycles": result.completed,
            "speed_blc_mean": result.mean("disp"),
            "gamma_mean": result.mean("gamma"),
            "a_v_deg_mean": result.mean("a_v"),
            "stop_reason": result.stop_reason,
            "exit_code": result.exit_code,
            "ticks": loop.ticks if loop else 0,
            "overruns": loop.overruns if loop else 0,
            "missed_periods": loop.missed if loop else 0,
            "stalls": self.stalls,
            "first_tick_unix_s": loop.first_tick_unix_s if loop else None,
            "final_goal_deg": [round(math.degrees(g), 3) for g in self.final_goals],
        }


@dataclass
class Hooks:
    """How a caller other than the robot's service watches or bends a run (the lab's
    studies and experiments, a recording); the service uses the defaults, which cost one
    comparison a tick each."""

    # probe(t_s, stance, reading, goals): every walking tick, after the goals are computed
    # and before they are written
    probe: Callable | None = None
    # recorder.tick(t_s, now_s, goals, latest, stance, reading, a_v, a_v_target, loop, pose, health):
    # every walking tick (`run --record`, tools/record.py); raises TelemetryError when its file
    # cannot be written (a safe stop); recorder.ramp(goals, loop, pose, t_s): every ramp tick
    recorder: object | None = None
    # False only in simulated experiments: a joint jammed against a block is counted (event
    # "stall") and the walk goes on, as the paper's robot walked on
    stop_on_tracking: bool = True
    tracking_hint: str = ""            # said after a tracking fault's stop line (the caller's remedy)
    gait: Gait | None = None           # another gait than the board's (a study's coordination shift)


@dataclass
class _Walk:
    """What the walk carries from tick to tick."""

    goals: list[float]                 # this tick's, filled by the gait
    prev_goals: list[float]            # the last tick's, written
    stance: list[bool]                 # the ideal stance of each leg now
    a_v: float                         # the controller's target A_v (rad)
    blend: AmplitudeBlend              # the A_v applied, blended toward the target
    k0: int                            # the loop's tick when the walk began
    last_k: int                        # the loop's tick at the last step of the blend
    odo0: tuple | None                 # odometry at the cycle's start (simulators)
    cyc: "_CycleAccumulator"
    closed: int = 0                    # half cycles closed
    sensor_fault_in_window: bool = False
    win_sum: float = 0.0               # the applied A_v summed over the update window
    win_n: int = 0


class _LatestPresent:
    """Each joint's latest present angle and when it was read: a backend that reads
    round-robin reports one joint a tick, and the records show every joint."""

    def __init__(self, n_joints: int):
        self.rad: list[float | None] = [None] * n_joints
        self.t_s: list[float | None] = [None] * n_joints

    def update(self, present, now_s: float) -> None:
        for k, p in enumerate(present):
            if p is not None:
                self.rad[k] = p
                self.t_s[k] = now_s

    def degrees(self) -> list[float | None]:
        return [None if p is None else round(math.degrees(p), 2) for p in self.rad]

    def ages_s(self, now_s: float) -> list[float | None]:
        return [None if t is None else round(now_s - t, 3) for t in self.t_s]


class _CycleAccumulator:
    """Per-cycle raw counts range, A_v means and HAL events."""

    def __init__(self, n_legs: int):
        self.cmin = [None] * n_legs
        self.cmax = [None] * n_legs
        self.sum_target = self.sum_applied = 0.0
        self.n = 0
        self.events: list[dict] = []

    def add(self, counts, target: float, applied: float) -> None:
        self.n += 1
        self.sum_target += target
        self.sum_applied += applied
        cmin, cmax = self.cmin, self.cmax
        for k, c in enumerate(counts):
            if c is None:
                continue
            if cmin[k] is None or c < cmin[k]:
                cmin[k] = c
            if cmax[k] is None or c > cmax[k]:
                cmax[k] = c

    def mean_target(self) -> float:
        return self.sum_target / self.n if self.n else 0.0

    def mean_applied(self) -> float:
        return self.sum_applied / self.n if self.n else 0.0


def _rounded(pose) -> list | None:
    """A head pose for the live state: millimetres and four decimals of the quaternion."""
    return None if pose is None else [round(v, 3) for v in pose[:3]] + [round(v, 4) for v in pose[3:]]


def _event_line(ev: dict) -> str:
    rest = " ".join(f"{k}={v}" for k, v in ev.items() if k != "kind")
    return f"{ev.get('kind', 'event')}: {rest}"
