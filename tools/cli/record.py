"""`polypod record`: what a user does with a recording of `run --record` after the run.

  recover FILE       a file cut short (the process killed, the power lost) has no summary
                     section, so indexed readers (PlotJuggler, Foxglove, `mcap info`)
                     refuse it: every record up to the cut is read and written to a new,
                     finished file. The writer fsyncs a chunk at each cycle's end, so what
                     a cut loses is the running cycle at most.
  export --ros2 FILE the standard messages of a recording as a ROS 2 user's tools read them
                     (`ros2 bag`, rosbags): the `ros2` profile, CDR encoding, ROS 2 type
                     names; the polypod channels without a ROS type travel as text
                     (/cycle as std_msgs/String of its JSON, /log as rcl_interfaces/Log).
"""
from __future__ import annotations

import json
import os
import sys

from polypod.boards.files import STDOUT, Stream
from polypod.cli.common import add_force_option, refuse_overwrite

LOG_LEVELS = {1: 10, 2: 20, 3: 30, 4: 40, 5: 50}       # foxglove.Log's levels -> rcl_interfaces/Log's


def register(sub) -> None:
    p = sub.add_parser("record", help="recover a recording cut short, or export one for ROS 2",
                       description="Work on a recording of `polypod run --record`: finish one a killed run left "
                                   "without its summary (recover), or write its standard messages for ROS 2 "
                                   "(export --ros2).")
    verbs = p.add_subparsers(dest="verb", metavar="VERB")
    verbs.required = True
    r = verbs.add_parser("recover", help="write a finished copy of a recording cut short (a killed run's)")
    r.add_argument("file", metavar="FILE.mcap", help="the recording a run killed or cut short left")
    r.add_argument("--out", metavar="FILE", help="the finished file (default: FILE with .recovered.mcap)")
    add_force_option(r)
    r.set_defaults(func=recover)
    e = verbs.add_parser("export", help="write a recording's standard messages as a ROS 2 MCAP file")
    e.add_argument("--ros2", required=True, metavar="FILE.mcap", help="the recording to export")
    e.add_argument("--out", metavar="FILE", help="the ROS 2 file (default: FILE with .ros2.mcap)")
    add_force_option(e)
    e.set_defaults(func=export_ros2)
    v = verbs.add_parser("preview", help="polypod's own picture of a recording: the robot at one tick, A_v, contacts")
    v.add_argument("file", metavar="FILE.mcap", help="a recording of polypod run --record")
    v.add_argument("--out", required=True, metavar="PNG", help="the picture (- for standard output)")
    v.add_argument("--at-s", type=float, default=None, metavar="T", help="the gait time shown (default: the last tick)")
    add_force_option(v)
    v.set_defaults(func=preview)
    lay = verbs.add_parser("layout", help="the Foxglove layout of a board's recordings and live runs")
    lay.add_argument("--board", default="centipede12", help="board name or .toml path (default centipede12)")
    lay.add_argument("--out", required=True, metavar="FILE.json", help="the layout file (- for standard output)")
    add_force_option(lay)
    lay.set_defaults(func=write_layout)


def _torn():
    """What reading a file cut short raises, in the mcap library and below it."""
    import struct

    from mcap.exceptions import McapError
    return McapError, EOFError, ValueError, OSError, struct.error


def _whole(path: str) -> bool:
    """Whether an MCAP file is finished: its footer and summary section are at its end (an
    indexed reader seeks there first). Not an MCAP file at all: the one-line error."""
    from mcap.reader import make_reader
    if not os.path.isfile(path):
        raise ValueError(f"{path}: no such file; give a recording of polypod run --record")
    with open(path, "rb") as f:
        if f.read(8)[:5] != b"\x89MCAP":
            raise ValueError(f"{path} is not an MCAP file (no MCAP magic at its start); give a file of run --record")
        f.seek(0)
        try:
            return make_reader(f).get_summary() is not None
        except _torn():
            return False


def recover(args) -> int:
    """Every whole record of the file, those inside chunks included, copied as it is read
    (a long recording is never held in memory) up to the first cut short or damaged."""
    from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    from polypod.record import require
    require()
    out = args.out or _beside(args.file, ".recovered.mcap")
    refuse_overwrite({"--out": out}, {"recording": args.file}, force=args.force)
    if _whole(args.file):
        print(f"{args.file} is whole (it has its summary section): nothing to recover")
        return 0
    schemas, channels, messages, cut = {}, {}, 0, False
    with open(args.file, "rb") as src:
        records = StreamReader(src).records
        try:
            header = next(records)
        except (*_torn(), StopIteration):
            header = None
        if not isinstance(header, Header):
            raise ValueError(f"{args.file} holds no MCAP header: nothing was recorded before the cut")
        f = Stream(out, binary=True)
        try:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile=header.profile, library=header.library)
            try:
                for r in records:
                    if isinstance(r, Schema):
                        schemas[r.id] = w.register_schema(r.name, r.encoding, r.data)
                    elif isinstance(r, Channel) and (r.schema_id in schemas or r.schema_id == 0):
                        channels[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                            schemas.get(r.schema_id, 0), r.metadata)
                    elif isinstance(r, Message) and r.channel_id in channels:
                        w.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
                        messages += 1
                    elif isinstance(r, Metadata):
                        w.add_metadata(r.name, r.metadata)
                    elif isinstance(r, Attachment):
                        w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
            except _torn():                    # the torn end
                cut = True
            w.finish()
            f.sync()
        finally:
            f.close()
    where = "its last record cut short" if cut else "without its summary section"
    print(f"recovered {messages} messages on {len(channels)} channels of {args.file} ({where}) into {out}",
          file=sys.stderr if out == STDOUT else sys.stdout)
    return 0


def export_ros2(args) -> int:
    try:
        from mcap.reader import make_reader
        from mcap_ros1.decoder import DecoderFactory
        from mcap_ros2.writer import Writer
    except ImportError:
        from polypod import install_hint
        raise ValueError(f"export --ros2 needs the mcap, mcap-ros1-support and mcap-ros2-support packages: "
                         f"{install_hint('ros2')}") from None
    from polypod.record import ROS2_TYPES, msg_definition
    src = args.ros2
    out = args.out or _beside(src, ".ros2.mcap")
    refuse_overwrite({"--out": out}, {"recording": src}, force=args.force)
    if not _whole(src):
        raise ValueError(f"{src} has no summary section (a run cut short): polypod record recover {src} first, "
                         "then export the recovered file")
    written: dict[str, int] = {}
    ros1 = DecoderFactory()
    with open(src, "rb") as f:
        o = Stream(out, binary=True)
        try:
            w = Writer(o)
            types = {topic: w.register_msgdef(name, msg_definition(text, *used)) for topic, (name, text, used)
                     in ROS2_TYPES.items()}
            for schema, channel, message in make_reader(f).iter_messages(topics=list(ROS2_TYPES)):
                decoded = json.loads(message.data) if channel.message_encoding == "json" else \
                    ros1.decoder_for(channel.message_encoding, schema)(message.data)
                w.write_message(channel.topic, types[channel.topic], _convert(channel.topic, decoded),
                                message.log_time, message.publish_time)
                written[channel.topic] = written.get(channel.topic, 0) + 1
            w.finish()
            o.sync()
        finally:
            o.close()
    what = ", ".join(f"{n} {topic}" for topic, n in written.items())
    print(f"exported {src} for ROS 2 into {out}: {what}", file=sys.stderr if out == STDOUT else sys.stdout)
    return 0


def preview(args) -> int:
    from polypod.record import require
    from polypod.record_views import preview as draw
    require()
    try:
        import matplotlib  # noqa: F401
        import mcap_ros1  # noqa: F401
        import mujoco  # noqa: F401
    except ImportError as e:
        from polypod import install_hint
        raise ValueError(f"record preview needs {e.name} (MuJoCo draws the robot, matplotlib the plots): "
                         f"{install_hint('physics,plot,ros2')}") from None
    refuse_overwrite({"--out": args.out}, {"recording": args.file}, force=args.force)
    if not _whole(args.file):
        raise ValueError(f"{args.file} has no summary section (a run cut short): polypod record recover "
                         f"{args.file} first, then preview the recovered file")
    t_s = draw(args.file, args.out, args.at_s)
    if args.out != STDOUT:
        print(f"wrote {args.out}: {args.file} at t = {t_s:.2f} s")
    return 0


def write_layout(args) -> int:
    from polypod import boards
    from polypod.boards.files import write_atomic
    from polypod.record_views import layout_text
    board = boards.load_board(args.board)
    refuse_overwrite({"--out": args.out}, {}, force=args.force)
    write_atomic(args.out, layout_text(board.leg_names))
    if args.out != STDOUT:
        print(f"wrote {args.out}: import it in Foxglove (Layouts, Import from file)")
    return 0


def _beside(path: str, suffix: str) -> str:
    stem = path[:-5] if path.endswith(".mcap") else path
    return stem + suffix


def _stamp(t) -> dict:
    sec, nsec = divmod(t.to_nsec(), 1_000_000_000)
    return {"sec": sec, "nanosec": nsec}


def _header(h) -> dict:
    return {"stamp": _stamp(h.stamp), "frame_id": h.frame_id}


def _convert(topic: str, m) -> dict:
    """A decoded ROS 1 (or JSON) message of a recording as its ROS 2 type's fields."""
    if topic == "/joint_states":
        return {"header": _header(m.header), "name": list(m.name), "position": list(m.position),
                "velocity": list(m.velocity), "effort": list(m.effort)}
    if topic in ("/tf", "/tf_static"):
        return {"transforms": [{"header": _header(t.header), "child_frame_id": t.child_frame_id, "transform": {
            "translation": {k: getattr(t.transform.translation, k) for k in "xyz"},
            "rotation": {k: getattr(t.transform.rotation, k) for k in "xyzw"}}} for t in m.transforms]}
    if topic == "/diagnostics":
        return {"header": _header(m.header), "status": [
            {"level": s.level, "name": s.name, "message": s.message, "hardware_id": s.hardware_id,
             "values": [{"key": v.key, "value": v.value} for v in s.values]} for s in m.status]}
    if topic == "/robot_description":
        return {"data": m.data}
    if topic == "/cycle":
        return {"data": json.dumps(m, separators=(",", ":"))}
    return {"stamp": {"sec": m["timestamp"]["sec"], "nanosec": m["timestamp"]["nsec"]},       # /log
            "level": LOG_LEVELS.get(m["level"], 0), "name": m["name"], "msg": m["message"], "file": m["file"],
            "function": "", "line": m["line"]}
