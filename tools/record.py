"""A run's channels in MCAP (`polypod run --record FILE.mcap`) and, the same channels,
for `polypod live --foxglove`: every tick and every cycle, as Foxglove and PlotJuggler read them.

Channels (topic, schema, what; a per-tick channel is defined by ROS 1 message text made
from the board, so every joint and leg is a named field, e.g. /joints.goal_deg.leg_lift_3):
  /joints             polypod/Joints             per tick: goal_deg, present_deg (each joint's
                                                 latest present angle), present_age_s (its age)
  /contacts           polypod/Contacts           per tick: counts (NaN: not read), contact (1
                                                 contact, 0 none, -1 unknown), stance (1: the gait's)
  /loop               polypod/Loop               per tick: a_v_deg (applied), a_v_target_deg,
                                                 lateness_ms (NaN on a virtual clock), overruns,
                                                 missed_periods (totals)
  /joint_states       foxglove_msgs/JointStates  per tick: every URDF joint's angle (rad), the
                                                 present one (the goal until one is read), which
                                                 drives the model in Foxglove's 3D panel
  /robot_description  std_msgs/String            the URDF (sim_hal/urdf.py), once
  /tf                 tf2_msgs/TFMessage         per tick where the body's pose is known (both
                                                 simulators; on the robot a motion-capture feed,
                                                 `run --hardware --mocap`): world -> head, so the
                                                 robot walks through the world in the 3D panel
  /cycle              polypod.Cycle (JSON)       per cycle: the telemetry's cycle record
  /log                foxglove.Log (JSON)        the run's log lines: events, faults, cycle lines
The telemetry's header and summary are the file's metadata "header" and "summary" (each
value as JSON text). Message times: the Unix time of the first walking tick plus the
tick's gait time t_s, so the file's timeline is the gait's.

The loop's cost is `tick`, called by the firmware beside its probe: one copy of the tick's
values into a queue. A writer thread encodes and writes them while the loop sleeps (the
loop thread alone runs at real-time priority), so the tick compute grows by microseconds
(`polypod bench` measures it). At each cycle end the chunk in progress is written and
fsynced, as the telemetry's lines are: a crash loses at most the running cycle, and a stop
writes the summary section. A write that fails is a TelemetryError at the next tick: the
firmware stops safely, and the file keeps every chunk written before (`mcap recover` reads
it). Writer: the `mcap` library (its own errors reach us, where a writer that only logs
them would let the robot walk on unrecorded); live server: `foxglove-sdk`.
"""
from __future__ import annotations

import json
import logging
import math
import os
import queue
import struct
import threading
import time

from polypod.firmware.realtime import normal_scheduling
from polypod.firmware.telemetry import TelemetryError, _clean

NAN = math.nan
DEG_PER_RAD = 180.0 / math.pi
SEPARATOR = "=" * 80           # between a ROS 1 message definition and the types it uses
BACKLOG_S = 10.0               # ticks the writer may fall behind, in seconds of the loop (the robot's: wall time)
BACKLOG_BYTES = 64 << 20       # and in bytes, for a large robot at a high rate: its encoded messages
BACKLOG_WAIT_S = 1.0           # then the robot's loop waits this long for it before it stops safely
HEALTH_PERIOD_S = 1.0          # /diagnostics this often: the servos' health is read about once a second
LEVELS = {logging.DEBUG: 1, logging.INFO: 2, logging.WARNING: 3, logging.ERROR: 4, logging.CRITICAL: 5}


def install_hint() -> str:
    from polypod import install_hint as hint
    return f"MCAP recording and Foxglove need the mcap and foxglove-sdk packages: {hint('foxglove')}"


def require() -> None:
    """The MCAP writer is installed, or the one-line error that says how to install it."""
    try:
        import mcap.writer  # noqa: F401
    except ImportError:
        raise ValueError(install_hint()) from None


def _fields(ros_type: str, names) -> str:
    return "\n".join(f"{ros_type} {n}" for n in names)


def msg_definition(main: str, *used: tuple[str, str]) -> str:
    return main + "".join(f"\n{SEPARATOR}\nMSG: {name}\n{text}" for name, text in used)


WORLD, HEAD = "world", "head"        # the /tf frames: the terrain's, and the URDF's root link


def _ros_string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack("<I", len(data)) + data


# the standard messages' definitions: (type, its text) of each type used, ROS 1's; ROS 2's
# (`polypod record export --ros2`) differ only in the header and the quaternion's defaults
HEADER = ("std_msgs/Header", "uint32 seq\ntime stamp\nstring frame_id")
JOINT_STATE = "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort"
TF_MESSAGE = "geometry_msgs/TransformStamped[] transforms"
TRANSFORM_STAMPED = ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\n"
                                                        "geometry_msgs/Transform transform")
TRANSFORM = (("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation"),
             ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z"))
QUATERNION = ("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w")
DIAGNOSTIC_ARRAY = "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status"
DIAGNOSTIC_TYPES = (("diagnostic_msgs/DiagnosticStatus", "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n"
                     "byte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values"),
                    ("diagnostic_msgs/KeyValue", "string key\nstring value"))
TF_SPEC = ("tf2_msgs/TFMessage", "ros1msg", msg_definition(TF_MESSAGE, TRANSFORM_STAMPED, HEADER, *TRANSFORM,
                                                           QUATERNION), "ros1")
ROS2_TIME = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec")
ROS2_HEADER = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id")
ROS2_TRANSFORM = [TRANSFORM_STAMPED, ROS2_HEADER, ROS2_TIME, *TRANSFORM,
                  ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1")]
# topic -> (ROS 2 type, its definition, the types it uses)
ROS2_TYPES = {
    "/joint_states": ("sensor_msgs/msg/JointState", JOINT_STATE, [ROS2_HEADER, ROS2_TIME]),
    "/tf": ("tf2_msgs/msg/TFMessage", TF_MESSAGE, ROS2_TRANSFORM),
    "/tf_static": ("tf2_msgs/msg/TFMessage", TF_MESSAGE, ROS2_TRANSFORM),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTIC_ARRAY,
                     [ROS2_HEADER, ROS2_TIME, *DIAGNOSTIC_TYPES]),
    "/robot_description": ("std_msgs/msg/String", "string data", []),
    "/cycle": ("std_msgs/msg/String", "string data", []),
    "/log": ("rcl_interfaces/msg/Log", "byte DEBUG=10\nbyte INFO=20\nbyte WARN=30\nbyte ERROR=40\nbyte FATAL=50\n"
             "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\nstring function\n"
             "uint32 line", [ROS2_TIME]),
}
_STAMP = struct.Struct("<IIII")      # a header: seq, stamp (sec, nsec), its frame_id's length
_POSE = struct.Struct("<7d")         # translation, rotation (x y z w)
OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels


def _header(t_ns: int, frame: str = "") -> bytes:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return _STAMP.pack(0, sec, nsec, len(frame)) + frame.encode()


def _transforms(t_ns: int, transforms) -> bytes:
    """tf2_msgs/TFMessage of (parent, child, translation, rotation x y z w) frames."""
    out = [struct.pack("<I", len(transforms))]
    for parent, child, xyz, xyzw in transforms:
        out += [_header(t_ns, parent), _ros_string(child), _POSE.pack(*xyz, *xyzw)]
    return b"".join(out)


def _fixed_joints(urdf: str) -> list:
    """(parent, child, xyz, quaternion x y z w) of each fixed joint of a URDF."""
    import xml.etree.ElementTree as ET
    out = []
    for j in ET.fromstring(urdf).iter("joint"):
        if j.get("type") == "fixed":
            origin = j.find("origin")
            xyz, rpy = ([float(v) for v in ((origin.get(key) if origin is not None else None) or "0 0 0").split()]
                        for key in ("xyz", "rpy"))
            out.append((j.find("parent").get("link"), j.find("child").get("link"), xyz, _quaternion(*rpy)))
    return out


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of URDF's fixed-axis roll, pitch, yaw (radians)."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def diagnostic_statuses(health: dict) -> list:
    """(level, name, message, hardware_id, [(key, value)]) of every servo, every contact
    chip and the buses' counters in a HAL's health; [] for a HAL without devices."""
    out = []
    for joint, h in health.get("servos", {}).items():
        values = [(k, "" if h.get(k) is None else str(h[k]))
                  for k in ("voltage_v", "temperature_c", "error_bits", "dropped_replies")]
        if h.get("errors"):
            level, message = ERROR, ", ".join(h["errors"])
        elif h.get("voltage_v") is None:
            level, message = STALE, "not read yet"
        else:
            level, message = OK, "ok"
        out.append((level, f"servo {joint}", message, f"dynamixel ID {h['id']}" if "id" in h else joint, values))
    for chip, h in health.get("chips", {}).items():
        level = ERROR if h.get("faulted") else OK
        out.append((level, f"contact chip {chip}", "faulted" if level else "ok", chip,
                    [(k, str(h.get(k))) for k in ("errors", "unknown_ticks")]))
    if out and health.get("counters"):
        out.append((OK, "buses", "counters since the start", "",
                    [(k, str(v)) for k, v in sorted(health["counters"].items())]))
    return out


LOG_SCHEMA = {   # foxglove.Log, as Foxglove publishes it in JSON Schema
    "title": "foxglove.Log", "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                                       "nsec": {"type": "integer", "minimum": 0}}},
        "level": {"type": "integer", "oneOf": [{"title": t, "const": i} for i, t in
                                               enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))]},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0}}}


def _cycle_schema(legs) -> dict:
    """The cycle record (firmware/telemetry.py's CycleRecord) as JSON Schema, the fields the
    plot panels offer: numbers, lists, tables; per_leg by leg, the one table of numbers."""
    from dataclasses import fields
    from polypod.firmware.telemetry import CycleRecord
    num = {"type": ["number", "null"]}
    kinds = {"dict": {"type": "object"}, "list": {"type": "array"}}
    props = {f.name: kinds.get(str(f.type), num) for f in fields(CycleRecord)}
    props["per_leg"] = {"type": "object", "properties": {leg: num for leg in legs}}
    return {"title": "polypod.Cycle", "type": "object", "properties": props}


class Channels:
    """Every channel of a run of a board with these joints and legs (the board's order):
    its schema and the encoder of its messages; `urdf`, the robot's model, or None."""

    def __init__(self, joints, legs, urdf: str | None):
        joints, legs = list(joints), list(legs)
        self.joint_names, self.leg_names = joints, legs
        self.n_joints, self.n_legs = len(joints), len(legs)
        self.urdf = urdf
        per_joint, per_leg, leg_states = "polypod/PerJoint", "polypod/LegCounts", "polypod/LegStates"
        # topic -> (schema name, schema encoding, schema text, message encoding)
        self.specs = {
            "/joints": ("polypod/Joints", "ros1msg", msg_definition(
                f"float64 t_s\n{per_joint} goal_deg\n{per_joint} present_deg\n{per_joint} present_age_s",
                (per_joint, _fields("float64", joints))), "ros1"),
            "/contacts": ("polypod/Contacts", "ros1msg", msg_definition(
                f"float64 t_s\n{per_leg} counts\n{leg_states} contact\n{leg_states} stance",
                (per_leg, _fields("float64", legs)), (leg_states, _fields("int8", legs))), "ros1"),
            "/loop": ("polypod/Loop", "ros1msg", "float64 t_s\nfloat64 a_v_deg\nfloat64 a_v_target_deg\n"
                      "float64 lateness_ms\nuint32 overruns\nuint32 missed_periods", "ros1"),
            "/joint_states": ("sensor_msgs/JointState", "ros1msg", msg_definition(JOINT_STATE, HEADER), "ros1"),
            "/robot_description": ("std_msgs/String", "ros1msg", "string data", "ros1"),
            "/tf": TF_SPEC,
            "/tf_static": TF_SPEC,
            "/diagnostics": ("diagnostic_msgs/DiagnosticArray", "ros1msg",
                             msg_definition(DIAGNOSTIC_ARRAY, HEADER, *DIAGNOSTIC_TYPES), "ros1"),
            "/cycle": ("polypod.Cycle", "jsonschema", json.dumps(_cycle_schema(legs)), "json"),
            "/log": ("foxglove.Log", "jsonschema", json.dumps(LOG_SCHEMA), "json"),
        }
        if urdf is None:
            del self.specs["/robot_description"], self.specs["/tf_static"]
        self._joints = struct.Struct(f"<{1 + 3 * self.n_joints}d")
        self._contacts = struct.Struct(f"<{1 + self.n_legs}d{2 * self.n_legs}b")
        self._loop = struct.Struct("<4d2I")
        # the URDF's joints: the board's, then each leg's passive pivot and knee, which a
        # publisher fills from the lift servo (sim_hal/urdf.py): lift_Li = max(0, leg_lift_i),
        # lift_Ri = max(0, -leg_lift_i), knees 0
        self._lifts = [(f"lift_{leg}", joints.index(f"leg_lift_{leg[1:]}"), 1.0 if leg[0] == "L" else -1.0)
                       for leg in legs]
        names = joints + [n for n, _, _ in self._lifts] + [f"knee_{leg}" for leg in legs]
        # a JointState: the header, the names (the same every tick, encoded once), the
        # positions; no velocities or efforts (empty arrays, as ROS allows)
        self._names = struct.pack("<I", len(names)) + b"".join(_ros_string(n) for n in names)
        self._positions = struct.Struct(f"<I{len(names)}dII")
        self.static_transforms = _fixed_joints(urdf) if urdf else []

    # ------------------------------------------------------------ encoders
    def joints(self, t_s: float, goal_deg, present_deg, present_age_s) -> bytes:
        return self._joints.pack(t_s, *goal_deg, *present_deg, *present_age_s)

    def contacts(self, t_s: float, counts, contact, stance) -> bytes:
        return self._contacts.pack(t_s, *counts, *contact, *stance)

    def loop(self, t_s: float, a_v_deg: float, a_v_target_deg: float, lateness_ms: float, overruns: int,
             missed: int) -> bytes:
        return self._loop.pack(t_s, a_v_deg, a_v_target_deg, lateness_ms, overruns, missed)

    def joint_states(self, t_ns: int, angles_rad) -> bytes:
        """sensor_msgs/JointState of the URDF joints from the board's joints' angles (radians)."""
        values = list(angles_rad) + [max(0.0, sign * angles_rad[k]) for _, k, sign in self._lifts] \
            + [0.0] * self.n_legs
        return _header(t_ns) + self._names + self._positions.pack(len(values), *values, 0, 0)

    @staticmethod
    def tf(t_ns: int, pose) -> bytes:
        """The world-to-head transform of a head pose (x, y, z, qw, qx, qy, qz)."""
        x, y, z, qw, qx, qy, qz = pose
        return _transforms(t_ns, [(WORLD, HEAD, (x, y, z), (qx, qy, qz, qw))])

    def tf_static(self, t_ns: int) -> bytes:
        """The URDF's fixed joints (each toe's frame on its lower leg), for /tf_static."""
        return _transforms(t_ns, self.static_transforms)

    @staticmethod
    def diagnostics(t_ns: int, health: dict) -> bytes | None:
        """diagnostic_msgs/DiagnosticArray of a HAL's health (`Hal.health()`), or None if it
        has no device (a simulator)."""
        statuses = diagnostic_statuses(health)
        if not statuses:
            return None
        out = [_header(t_ns), struct.pack("<I", len(statuses))]
        for level, name, message, hardware_id, values in statuses:
            out += [struct.pack("<b", level), _ros_string(name), _ros_string(message), _ros_string(hardware_id),
                    struct.pack("<I", len(values))]
            out += [_ros_string(k) + _ros_string(v) for k, v in values]
        return b"".join(out)

    def robot_description(self) -> bytes:
        return _ros_string(self.urdf)

    @staticmethod
    def cycle(record: dict) -> bytes:
        return json.dumps(_clean(record), separators=(",", ":")).encode()

    @staticmethod
    def log(t_ns: int, levelno: int, message: str, name: str = "polypod") -> bytes:
        return json.dumps({"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
                           "level": LEVELS.get(levelno, 0), "message": message, "name": name,
                           "file": "", "line": 0}).encode()


def channels_for(board) -> Channels:
    from polypod.sim.urdf import build_urdf
    return Channels(board.joint_names, board.leg_names, build_urdf(board))


def _degrees(values_rad) -> list[float]:
    return [NAN if v is None else v * DEG_PER_RAD for v in values_rad]


class Recorder:
    """Writes a run into an MCAP file. The firmware calls `tick` each walking tick; `attach`
    wraps the telemetry (cycle records, header, summary) and the log; `close` finishes."""

    def __init__(self, path: str, board, on_wall_clock: bool = True):
        """`on_wall_clock`: the loop keeps real time (the robot), so a writer that falls
        behind is a disk that does not keep up, a safe stop; on a virtual clock the loop
        waits for the writer instead (a simulator makes ten seconds of ticks in a fraction
        of one on a loaded machine)."""
        require()
        self.on_wall_clock = on_wall_clock
        from mcap.writer import CompressionType, Writer
        self.path = str(path)
        self.channels = channels_for(board)
        from polypod.boards.files import Stream
        try:
            self._f = Stream(self.path, binary=True)
        except OSError as e:
            raise ValueError(f"--record {self.path} cannot be written ({e.strerror}); give another path") from None
        from polypod import __version__
        self._writer = Writer(self._f, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"polypod {__version__}")
        self._ids = {}
        for topic, (name, schema_encoding, text, encoding) in self.channels.specs.items():
            schema_id = self._writer.register_schema(name, schema_encoding, text.encode())
            self._ids[topic] = self._writer.register_channel(topic, encoding, schema_id)
        self.error: str | None = None      # the first write that failed, said once
        self._raised = False
        self.ticks = 0
        self._base_ns: int | None = None   # Unix time of gait time 0
        self._last_ns, self._last_t_s = 0, 0.0
        self._dt_s = 1.0 / board.loop.rate_hz
        self._health_t_s = -math.inf
        tick_bytes = len(self.channels.joints(0.0, *[[0.0] * len(board.joints)] * 3)) + len(
            self.channels.joint_states(0, [0.0] * len(board.joints))) + 1000      # the rest: a few hundred
        self._max_backlog = max(100, min(round(BACKLOG_S * board.loop.rate_hz), BACKLOG_BYTES // tick_bytes))
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._handler: _LogTap | None = None
        self._thread = threading.Thread(target=self._write_all, name="polypod-record", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ the loop's side
    def tick(self, t_s, now_s, goals, latest, stance, reading, a_v_rad, a_v_target_rad, loop, pose=None,
             health=None) -> None:
        """One walking tick: its values are copied and queued (microseconds); a write that
        failed before is raised here, once, as the TelemetryError the firmware stops on.
        `health`: the HAL's health reader, asked once every HEALTH_PERIOD_S of the run."""
        if self.error is not None and not self._raised:
            self._raised = True
            raise TelemetryError(self.error, self.path)
        self._put(t_s, now_s, goals[:], latest.rad[:], latest.t_s[:], list(reading.counts), list(reading.states),
                  stance[:], a_v_rad, a_v_target_rad, loop, pose)
        if health is not None and t_s >= self._health_t_s + HEALTH_PERIOD_S:
            self._health_t_s = t_s
            self._queue.put(("health", self._last_ns, health()))
        if self._queue.qsize() > self._max_backlog:
            self._catch_up()

    def ramp(self, goals, loop, pose=None, t_s: float | None = None) -> None:
        """A tick of a start-up (`t_s` before the walk's 0) or stop ramp (None: a tick after
        the last recorded): the goals; nothing was read. Never raises (a stop ramps in the
        firmware's fault path too)."""
        if self.error is not None:
            return
        t_s = self._last_t_s + self._dt_s if t_s is None else t_s
        n, m = self.channels.n_joints, self.channels.n_legs
        self._put(t_s, 0.0, goals[:], [None] * n, [None] * n, [None] * m, [-1] * m, [False] * m, NAN, NAN, loop,
                  pose)

    def _put(self, t_s, now_s, goals, present, read_at, counts, states, stance, a_v, a_t, loop, pose) -> None:
        if self._base_ns is None:
            self._base_ns = time.time_ns() - round(t_s * 1e9)
        self._last_ns, self._last_t_s = self._base_ns + round(t_s * 1e9), t_s
        self.ticks += 1
        self._queue.put(("tick", self._last_ns, t_s, now_s, goals, present, read_at, counts, states, stance,
                         a_v, a_t, loop.late_s, loop.overruns, loop.missed, pose))

    def _catch_up(self) -> None:
        """The writer fell behind: on a virtual clock wait for it while it writes; on the
        robot (a stalled disk) wait a little, then stop safely."""
        t_end = time.monotonic() + BACKLOG_WAIT_S
        while self._queue.qsize() > self._max_backlog // 2 and self.error is None and self._thread.is_alive() \
                and (not self.on_wall_clock or time.monotonic() < t_end):
            time.sleep(0.001)
        if self._queue.qsize() > self._max_backlog // 2 and self.error is None:
            self.error = (f"recording {self.path} falls {self._queue.qsize()} ticks behind the loop: its disk does "
                          "not keep up; record to a faster disk or give --record another path")
        if self.error is not None and not self._raised:
            self._raised = True
            raise TelemetryError(self.error, self.path)

    def attach(self, telemetry, log: logging.Logger):
        """The telemetry to give the firmware (its records reach the file too); the run's
        log lines go to /log from now until `close`."""
        self._handler = _LogTap(self)
        log.addHandler(self._handler)
        self._log = log
        return _TelemetryTap(telemetry, self)

    def record(self, kind: str, record: dict) -> None:
        """A telemetry record: never raises (it is written in the firmware's fault path too)."""
        if kind in ("header", "summary"):
            self._queue.put((kind, 0, record))
        elif kind == "cycle" and self._base_ns is not None:
            self._queue.put(("cycle", self._base_ns + round(record["t_s"] * 1e9), record))

    def log_line(self, levelno: int, message: str) -> None:
        t_ns = self._last_ns if self._base_ns is not None else time.time_ns()
        self._queue.put(("log", t_ns, levelno, message))

    def close(self) -> str | None:
        """Finish the file (its summary section); the error that stopped the recording, or None."""
        if self._handler is not None:
            self._log.removeHandler(self._handler)
            self._handler = None
        self._queue.put(("stop",))
        self._thread.join()
        return None if self._raised else self.error

    # ------------------------------------------------------------ the writer thread
    def _write_all(self) -> None:
        normal_scheduling()     # never at the loop's real-time priority
        while True:
            item = self._queue.get()
            if item[0] == "stop":
                break
            if self.error is not None:
                continue                   # failed: what the loop still sends is dropped
            try:
                self._write(item)
            except Exception as e:         # OSError (disk full, file size limit, I/O error) above all
                self._failed(e)
        self._finish()

    def _write(self, item) -> None:
        w, ids, ch = self._writer, self._ids, self.channels
        kind, t_ns = item[0], item[1]
        if kind == "tick":
            _, _, t_s, now_s, goals, present, read_at, counts, states, stance, a_v, a_t, late_s, over, missed, pose = item
            w.add_message(ids["/joints"], t_ns, ch.joints(t_s, _degrees(goals), _degrees(present),
                                                          [NAN if r is None else now_s - r for r in read_at]), t_ns)
            w.add_message(ids["/contacts"], t_ns, ch.contacts(t_s, [NAN if c is None else c for c in counts],
                                                              states, stance), t_ns)
            w.add_message(ids["/loop"], t_ns, ch.loop(t_s, a_v * DEG_PER_RAD, a_t * DEG_PER_RAD,
                                                      NAN if late_s is None else 1e3 * late_s, over, missed), t_ns)
            angles = [g if p is None else p for g, p in zip(goals, present)]
            w.add_message(ids["/joint_states"], t_ns, ch.joint_states(t_ns, angles), t_ns)
            if pose is not None:
                w.add_message(ids["/tf"], t_ns, ch.tf(t_ns, pose), t_ns)
        elif kind == "health":
            data = ch.diagnostics(t_ns, item[2])
            if data is not None:
                w.add_message(ids["/diagnostics"], t_ns, data, t_ns)
        elif kind == "cycle":
            w.add_message(ids["/cycle"], t_ns, ch.cycle(item[2]), t_ns)
            self._sync()
        elif kind == "log":
            w.add_message(ids["/log"], t_ns, ch.log(t_ns, item[2], item[3]), t_ns)
        elif kind == "header":
            w.add_metadata("header", _metadata(item[2]))
            now = time.time_ns()
            w.add_message(ids["/robot_description"], now, ch.robot_description(), now)
            w.add_message(ids["/tf_static"], now, ch.tf_static(now), now)
            self._sync()
        elif kind == "summary":
            w.add_metadata("summary", _metadata(item[2]))

    def _sync(self) -> None:
        """Everything so far into the file and onto the disk (the chunk in progress ends)."""
        self._writer.flush()
        self._f.sync()

    def _failed(self, e: Exception) -> None:
        why = getattr(e, "strerror", None) or e
        self.error = (f"recording {self.path} cannot be written ({why}): free space on its disk or give "
                      "--record another path")
        try:
            self._f.close()                # what is buffered may fail again: the chunks before stay
        except OSError:
            pass

    def _finish(self) -> None:
        if self.error is not None:
            return
        try:
            self._writer.finish()
            self._f.sync()
            self._f.close()
        except Exception as e:
            self._failed(e)


def _metadata(record: dict) -> dict[str, str]:
    return {k: v if isinstance(v, str) else json.dumps(_clean(v)) for k, v in record.items()}


class _TelemetryTap:
    def __init__(self, telemetry, recorder: Recorder):
        self._tel, self._rec = telemetry, recorder

    def write(self, kind: str, record: dict) -> None:
        self._rec.record(kind, record)
        self._tel.write(kind, record)

    def close(self) -> None:
        self._tel.close()

    def __getattr__(self, name):           # publisher, path, failed
        return getattr(self._tel, name)


class _LogTap(logging.Handler):
    def __init__(self, recorder: Recorder):
        super().__init__()
        self._rec = recorder

    def emit(self, rec: logging.LogRecord) -> None:
        try:
            self._rec.log_line(rec.levelno, rec.getMessage())
        except Exception:
            self.handleError(rec)
