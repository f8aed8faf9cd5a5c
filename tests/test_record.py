"""`polypod run --record FILE.mcap`: real runs on the simulator, their files read back with
the `mcap` reader and a ROS 1 decoder that is not ours (mcap-ros1-support): the channels,
one message a tick and one a cycle, the goals and means the telemetry has, the log; a run
stopped by SIGINT leaves a finished file, a killed one every cycle but the last, and a
disk that fills stops the robot safely with the cycles before it kept."""
import json
import math
import resource
import signal
import subprocess
import sys

import pytest

from polypod.cli import main
from polypod.firmware.telemetry import read_telemetry

TOPICS = {"/joints": "polypod/Joints", "/contacts": "polypod/Contacts", "/loop": "polypod/Loop",
          "/joint_states": "sensor_msgs/JointState", "/robot_description": "std_msgs/String",
          "/tf": "tf2_msgs/TFMessage", "/tf_static": "tf2_msgs/TFMessage",
          "/diagnostics": "diagnostic_msgs/DiagnosticArray", "/cycle": "polypod.Cycle", "/log": "foxglove.Log"}
# centipede12 runs at 100 Hz; with a 0.5 s gait cycle that is 50 ticks a cycle, and each
# 0.2 s ramp 20 ticks
HALF_S_CYCLE = ["--terrain", "flat", "--set", "gait.period_s=0.5", "--set", "loop.ramp_s=0.2",
                "--set", "loop.stop_ramp_s=0.2"]
TICKS_PER_CYCLE, RAMP_TICKS = 50, 20


def polypod(*args, **kw):
    return subprocess.run([sys.executable, "-m", "polypod", *args], capture_output=True, text=True, timeout=300, **kw)


def read_back(path):
    """(summary, metadata by name, decoded messages by topic: [(log_time, message)])."""
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory
    ros1, decoders = DecoderFactory(), {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        by_topic = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                if schema.id not in decoders:
                    decoders[schema.id] = ros1.decoder_for(channel.message_encoding, schema)
                decoded = decoders[schema.id](message.data)
            by_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
    return summary, metadata, by_topic


def read_ros2(path) -> dict:
    """topic -> (ROS 2 type, messages) of a ROS 2 MCAP file, read by rosbags (not ours)."""
    from pathlib import Path

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    out = {}
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, (connection.msgtype, []))[1].append(
                reader.deserialize(raw, connection.msgtype))
    return out


def streamed_cycles(path) -> list[dict]:
    """The /cycle records of a file that was never finished, read record by record up to
    where it was cut (what a stream reader recovers)."""
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader
    cycles, topics = [], {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and topics.get(record.channel_id) == "/cycle":
                    cycles.append(json.loads(record.data))
        except Exception:        # the torn end: a record cut short
            pass
    return cycles


def fields(msg, names) -> list[float]:
    return [getattr(msg, n) for n in names]


@pytest.mark.slow
def test_a_recorded_run_reads_back_tick_by_tick_and_cycle_by_cycle(tmp_path, board12):
    tel, rec = tmp_path / "run.jsonl", tmp_path / "run.mcap"
    out = polypod("run", *HALF_S_CYCLE, "--cycles", "3", "--telemetry", str(tel), "--record", str(rec))
    assert out.returncode == 0, out.stderr
    assert f"recording: 190 ticks and 3 cycle records written to {rec}" in out.stdout
    summary, metadata, msgs = read_back(rec)

    # the channels and their schemas; one message a tick (the ramps' 2 x 20 and 3 cycles x 50
    # ticks), one a cycle; no devices in the simulator, so no diagnostics
    assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} == TOPICS
    counts = {c.topic: summary.statistics.channel_message_counts.get(i, 0) for i, c in summary.channels.items()}
    assert {t: counts[t] for t in ("/joints", "/contacts", "/loop", "/joint_states", "/tf")} == dict.fromkeys(
        ("/joints", "/contacts", "/loop", "/joint_states", "/tf"), 190)
    assert counts["/cycle"] == 3 and counts["/robot_description"] == counts["/tf_static"] == 1
    assert counts["/diagnostics"] == 0

    header, cycles, tel_summary = read_telemetry(str(tel))
    assert metadata["header"]["board"] == "centipede12" and json.loads(metadata["header"]["joints"]) == header["joints"]
    assert json.loads(metadata["summary"]["cycles"]) == 3 and metadata["summary"]["stop_reason"] == "completed"

    # a tick every 10 ms of gait time, on the file's timeline too, from the start-up ramp's
    # first (-0.2 s) to the stop ramp's last (1.5 + 0.19 s)
    joints = msgs["/joints"]
    assert [round(m.t_s, 9) for _, m in joints] == [round(0.01 * k, 9) for k in range(-20, 170)]
    assert all(abs((t - joints[0][0]) - 10_000_000 * k) <= 1 for k, (t, _) in enumerate(joints))
    # the ramps: nothing read (contacts unknown, no present angle, no A_v); the stop ramp ends
    # at the neutral pose
    names, legs = list(board12.joint_names), list(board12.leg_names)
    ramps = list(range(RAMP_TICKS)) + list(range(190 - RAMP_TICKS, 190))
    assert all(fields(msgs["/contacts"][k][1].contact, legs) == [-1] * len(legs) for k in ramps)
    assert all(math.isnan(msgs["/loop"][k][1].a_v_deg) for k in ramps)
    assert all(math.isnan(p) for k in ramps for p in fields(joints[k][1].present_deg, names))
    assert fields(joints[-1][1].goal_deg, names) == [0.0] * len(names)
    assert not any(math.isnan(msgs["/loop"][k][1].a_v_deg) for k in range(RAMP_TICKS, 190 - RAMP_TICKS))

    by_t = {round(m.t_s, 9): k for k, (_, m) in enumerate(joints)}
    for c in cycles:
        # the cycle record's goals are the last tick's goals, rounded as the telemetry rounds them
        last = by_t[round(c["t_s"] - 0.01, 9)]
        assert [round(g, 2) for g in fields(joints[last][1].goal_deg, names)] == c["goal_deg"]
        # its A_v means and count ranges are those of the cycle's 50 ticks
        ticks = range(last - TICKS_PER_CYCLE + 1, last + 1)
        loop = [msgs["/loop"][k][1] for k in ticks]
        assert math.isclose(sum(m.a_v_deg for m in loop) / TICKS_PER_CYCLE, c["a_v_applied_mean_deg"], abs_tol=1e-9)
        assert math.isclose(sum(m.a_v_target_deg for m in loop) / TICKS_PER_CYCLE, c["a_v_deg"], abs_tol=1e-9)
        assert all(math.isnan(m.lateness_ms) for m in loop)          # n/a on the simulator's virtual clock
        seen = [fields(msgs["/contacts"][k][1].counts, legs) for k in ticks]
        assert {leg: [min(s[i] for s in seen), max(s[i] for s in seen)] for i, leg in enumerate(legs)} == c["counts"]
    # the /cycle messages are the telemetry's cycle records
    assert [m for _, m in msgs["/cycle"]] == [{k: v for k, v in c.items() if k != "type"} for c in cycles]

    # the 3D panel's joint states: every URDF joint that moves, the passive ones from the lift servo
    import xml.etree.ElementTree as ET
    urdf = ET.fromstring(msgs["/robot_description"][0][1].data)
    moving = [j.get("name") for j in urdf.iter("joint") if j.get("type") != "fixed"]
    t_ns, states = msgs["/joint_states"][100 + RAMP_TICKS]
    assert sorted(states.name) == sorted(moving) and len(states.position) == len(moving)
    assert states.velocity == states.effort == ()          # not measured: empty, as ROS allows
    position = dict(zip(states.name, states.position))
    present = fields(joints[100 + RAMP_TICKS][1].present_deg, names)
    lift_3 = math.radians(present[names.index("leg_lift_3")])
    assert math.isclose(position["leg_lift_3"], lift_3, abs_tol=1e-12)
    assert abs(lift_3) > 0.1                      # one of the two legs is lifted by the cable at this tick
    assert math.isclose(position["lift_L3"], max(0.0, lift_3), abs_tol=1e-12)
    assert math.isclose(position["lift_R3"], max(0.0, -lift_3), abs_tol=1e-12)
    assert position["knee_L3"] == 0.0 and states.header.stamp.to_nsec() == t_ns == joints[100 + RAMP_TICKS][0]
    # /tf_static: each toe's frame, fixed on its lower leg at the leg's toe, as the URDF says
    static = {t.child_frame_id: t for t in msgs["/tf_static"][0][1].transforms}
    fixed = {j.find("child").get("link"): j for j in urdf.iter("joint") if j.get("type") == "fixed"}
    assert set(static) == set(fixed) == {f"toe_{leg}" for leg in legs}
    toe = static["toe_R2"]
    assert toe.header.frame_id == "lower_R2"
    xyz = [float(v) for v in fixed["toe_R2"].find("origin").get("xyz").split()]
    assert [toe.transform.translation.x, toe.transform.translation.y, toe.transform.translation.z] == xyz
    assert xyz[1] < 0 and xyz[2] < 0                       # a right leg's toe: out to the right, down
    assert toe.transform.rotation.w == 1.0

    # the world -> head transform of every tick, stamped as the tick: the kinematic sim's
    # head on the ground plane, turned about z only, and going somewhere
    tf = [(t_ns, m.transforms[0]) for t_ns, m in msgs["/tf"]]
    assert [t_ns for t_ns, _ in tf] == [t for t, _ in joints]
    assert {(t.header.frame_id, t.child_frame_id) for _, t in tf} == {("world", "head")}
    assert all(t.header.stamp.to_nsec() == t_ns for t_ns, t in tf)
    rot = [t.transform.rotation for _, t in tf]
    assert all(r.x == r.y == 0.0 and math.isclose(r.w ** 2 + r.z ** 2, 1.0) for r in rot)
    assert all(t.transform.translation.z == 0.0 for _, t in tf)
    first, last = tf[0][1].transform.translation, tf[-1][1].transform.translation
    assert math.hypot(last.x - first.x, last.y - first.y) > 0.1

    # the log: the cycle lines, as foxglove.Log at INFO
    lines = [(m["level"], m["message"]) for _, m in msgs["/log"]]
    assert [text.split(":")[0] for level, text in lines if level == 2 and text.startswith("cycle ")] == \
        ["cycle 1", "cycle 2", "cycle 3"]

    # for ROS 2: the same messages, read back by rosbags with ROS 2 Humble's own type definitions
    ros2 = tmp_path / "run.ros2.mcap"
    out = polypod("record", "export", "--ros2", str(rec))
    assert out.returncode == 0 and out.stdout.startswith(f"exported {rec} for ROS 2 into {ros2}: "), out.stderr
    got = read_ros2(ros2)
    assert {t: kind for t, (kind, _) in got.items()} == {
        "/joint_states": "sensor_msgs/msg/JointState", "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage", "/robot_description": "std_msgs/msg/String",
        "/cycle": "std_msgs/msg/String", "/log": "rcl_interfaces/msg/Log"}
    states2 = got["/joint_states"][1]
    assert len(states2) == 190 and list(states2[100 + RAMP_TICKS].name) == list(states.name)
    assert list(states2[100 + RAMP_TICKS].position) == list(states.position)
    stamp = states2[100 + RAMP_TICKS].header.stamp
    assert stamp.sec * 1_000_000_000 + stamp.nanosec == t_ns
    assert got["/tf_static"][1][0].transforms[0].child_frame_id == "toe_L1"
    assert [json.loads(m.data) for m in got["/cycle"][1]] == [m for _, m in msgs["/cycle"]]
    log2 = got["/log"][1]
    assert [m.msg for m in log2] == [text for _, text in lines] and {m.level for m in log2} >= {20}

    # polypod's own picture of it: the robot posed at a tick beside A_v and the contacts
    import imageio.v2 as iio
    pictures = []
    for at in ("0.3", "1.2"):
        png = tmp_path / f"at{at}.png"
        out = polypod("record", "preview", str(rec), "--out", str(png), "--at-s", at)
        assert out.returncode == 0 and out.stdout == f"wrote {png}: {rec} at t = {float(at):.2f} s\n", out.stderr
        pictures.append(iio.imread(png))
    assert pictures[0].shape == pictures[1].shape == (480, 1200, 4)
    left = [p[40:420, 30:570, :3].astype(int) for p in pictures]         # the 3D view: the robot moved
    assert abs(left[0] - left[1]).sum(axis=2).astype(bool).mean() > 0.01


@pytest.mark.slow
def test_sigint_leaves_a_finished_file(tmp_path, cli_env, wait_for_cycles):
    tel, rec = tmp_path / "run.jsonl", tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "polypod", "run", *HALF_S_CYCLE, "--realtime", "--cycles", "0",
                             "--telemetry", str(tel), "--record", str(rec)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=cli_env)
    wait_for_cycles(tel, 2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    summary, metadata, msgs = read_back(rec)
    assert summary is not None and summary.chunk_indexes              # the summary section: a finished file
    assert {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()} == TOPICS
    assert msgs["/tf_static"] and msgs["/joint_states"]                # every message decoded, these among them
    cycles = read_telemetry(str(tel))[1]
    assert metadata["summary"]["stop_reason"] == "SIGINT"
    assert [m for _, m in msgs["/cycle"]] == [{k: v for k, v in c.items() if k != "type"} for c in cycles]
    t = [m.t_s for _, m in msgs["/joints"]]
    assert t == sorted(set(t)) and t[-1] >= cycles[-1]["t_s"] - 0.01   # every tick to the last cycle's end
    assert "SIGINT" in metadata["summary"]["stop_reason"] and "torque off" in out


@pytest.mark.slow
def test_a_run_killed_at_random_moments_is_recovered_whole_to_its_last_cycle(tmp_path, cli_env, wait_for_cycles):
    """SIGKILL at three moments drawn at random (the seed is in the message): in the first
    cycle, and in the middle of later ones. `polypod record recover` writes a finished
    file that an indexed reader opens; every message in it decodes (a decoder not ours), the
    standard types among them; it keeps every cycle but the running one."""
    import random
    import time
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    # (a kill within the first writes of all, before the URDF's chunk is whole, leaves only the
    # header: 0.1 s after the file has its first kilobyte it is whole)
    moments = [(0, rng.uniform(0.1, 0.45)), (1, rng.uniform(0.0, 0.5)), (3, rng.uniform(0.0, 0.5))]
    for k, (after_cycles, extra_s) in enumerate(moments):
        tel, rec = tmp_path / f"run{k}.jsonl", tmp_path / f"run{k}.mcap"
        proc = subprocess.Popen([sys.executable, "-m", "polypod", "run", *HALF_S_CYCLE, "--realtime", "--cycles", "0",
                                 "--telemetry", str(tel), "--record", str(rec)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=cli_env)
        try:
            if after_cycles:
                wait_for_cycles(tel, after_cycles)
            else:         # walking: the first tick is recorded once the start-up ramp has begun
                t_end = time.monotonic() + 60
                while (not rec.exists() or rec.stat().st_size < 1000) and time.monotonic() < t_end:
                    time.sleep(0.01)
            time.sleep(extra_s)
        finally:
            proc.kill()
            proc.wait(timeout=30)
        why = f"seed {seed}, killed {extra_s:.3f} s after cycle {after_cycles}"
        out = polypod("record", "recover", str(rec))
        assert out.returncode == 0, (why, out.stderr)
        fixed = tmp_path / f"run{k}.recovered.mcap"
        assert out.stdout.startswith("recovered ") and str(fixed) in out.stdout, why
        summary, _, msgs = read_back(fixed)                  # indexed: its summary section, then every message
        assert summary is not None and summary.chunk_indexes, why
        assert {"/tf_static", "/robot_description"} <= msgs.keys(), why      # written at the start
        assert {summary.schemas[c.schema_id].name for c in summary.channels.values()} >= \
            {"sensor_msgs/JointState", "tf2_msgs/TFMessage", "diagnostic_msgs/DiagnosticArray"}, why
        cycles = [{kk: v for kk, v in c.items() if kk != "type"} for c in read_telemetry(str(tel))[1]]
        kept = [m for _, m in msgs.get("/cycle", [])]
        # each cycle's chunk is written and fsynced by the writer right after the telemetry's line
        assert len(cycles) - 1 <= len(kept) <= len(cycles) and kept == cycles[:len(kept)], why
        if kept:          # every tick from the start-up ramp's first to the last kept cycle's end
            t = [m.t_s for _, m in msgs["/joints"]]
            assert t == sorted(set(t)) and t[0] == -0.2 and t[-1] >= kept[-1]["t_s"] - 0.01, why
            assert len(msgs["/joint_states"]) == len(msgs["/tf"]) == len(t), why
        else:             # killed in the first cycle: the ticks were in the chunk not yet written
            assert after_cycles == 0, why
    # a whole file is left as it is
    again = polypod("record", "recover", str(fixed), "--out", str(tmp_path / "again.mcap"))
    assert again.returncode == 0 and "is whole" in again.stdout and not (tmp_path / "again.mcap").exists()


@pytest.mark.slow
def test_a_disk_that_fills_stops_the_robot_safely_and_keeps_the_cycles_before(tmp_path):
    tel, rec = tmp_path / "run.jsonl", tmp_path / "run.mcap"

    def small_disk():        # a file may grow to 100 kB: past that, write() fails (EFBIG), as on a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    out = polypod("run", *HALF_S_CYCLE, "--cycles", "40", "--telemetry", str(tel), "--record", str(rec),
                  preexec_fn=small_disk)
    assert out.returncode == 3, out.stderr
    assert f"ERROR: safe stop: recording {rec} cannot be written (File too large)" in out.stderr
    lines = out.stdout.splitlines()
    assert lines[lines.index("stopping (fault): ramp to the neutral pose over 0.2 s") + 1] == "torque off"
    _, cycles, summary = read_telemetry(str(tel))
    assert summary["stop_reason"].startswith(f"fault: recording {rec} cannot be written") and summary["exit_code"] == 3
    assert 0 < len(cycles) < 40
    kept = streamed_cycles(rec)
    assert kept and kept == [{k: v for k, v in c.items() if k != "type"} for c in cycles[:len(kept)]]


def test_one_way_to_each_file(tmp_path, capsys):
    assert main(["run", "--telemetry", str(tmp_path / "run.mcap")]) == 2
    err = capsys.readouterr().err
    assert "--telemetry" in err and "JSON lines" in err and "--record FILE.mcap" in err
    assert main(["run", "--record", str(tmp_path / "run.jsonl")]) == 2
    assert "give a file ending in .mcap" in capsys.readouterr().err
    assert not (tmp_path / "run.jsonl").exists() and not (tmp_path / "run.mcap").exists()


def test_without_the_library_the_error_says_how_to_install_it(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mcap", None)            # `import mcap` now fails as when not installed
    assert main(["run", "--cycles", "1", "--record", str(tmp_path / "run.mcap")]) == 2
    err = capsys.readouterr().err
    assert "pip install" in err and "[foxglove]" in err and "Traceback" not in err


@pytest.mark.parametrize("on_wall_clock", [False, True])
def test_a_writer_behind_is_waited_for_in_a_simulator_and_a_safe_stop_on_the_robot(tmp_path, board12,
                                                                                    monkeypatch, on_wall_clock):
    """A loaded machine's simulator makes the backlog's ten seconds of ticks in a fraction
    of a second: there the loop waits for the writer; on the robot it is a stalled disk."""
    import time
    from types import SimpleNamespace

    from polypod import record
    from polypod.firmware.telemetry import TelemetryError
    monkeypatch.setattr(record, "BACKLOG_S", 0.0)            # the least backlog: 100 ticks
    monkeypatch.setattr(record, "BACKLOG_WAIT_S", 0.05)
    write = record.Recorder._write
    monkeypatch.setattr(record.Recorder, "_write", lambda self, item: (time.sleep(0.002), write(self, item)))
    rec = record.Recorder(str(tmp_path / "run.mcap"), board12, on_wall_clock=on_wall_clock)
    n_j, n_l = len(board12.joints), len(board12.legs)
    latest = SimpleNamespace(rad=[0.0] * n_j, t_s=[0.0] * n_j)
    reading = SimpleNamespace(counts=[10] * n_l, states=[1] * n_l)
    loop = SimpleNamespace(late_s=None, overruns=0, missed=0)
    stopped = None
    try:
        for k in range(400):
            rec.tick(k * 0.01, k * 0.01, [0.0] * n_j, latest, [True] * n_l, reading, 0.0, 0.0, loop)
    except TelemetryError as e:
        stopped = str(e)
    rec.close()
    if on_wall_clock:
        assert stopped and "ticks behind the loop: its disk does not keep up" in stopped
    else:
        assert stopped is None and rec.ticks == 400


def test_the_shipped_foxglove_layout_is_the_paper_boards_and_names_fields_the_recording_has(board12):
    from polypod.record import channels_for
    from polypod.record_views import layout, shipped_layout_path
    with open(shipped_layout_path()) as f:
        shipped = json.load(f)
    assert shipped == layout(board12.leg_names)
    specs = channels_for(board12).specs
    paths = [p["value"] for panel in shipped["configById"].values() for p in panel.get("paths", [])]
    assert len(paths) == 3 + len(board12.leg_names)
    for path in paths:                 # /topic.field[.leg]: each a field of that topic's schema
        topic, field, *leg = path[1:].split(".")
        schema = specs["/" + topic][2]
        if topic == "cycle":
            assert field in json.loads(schema)["properties"]
        else:
            assert f" {field}\n" in schema + "\n" and (not leg or f"int8 {leg[0]}" in schema)
    three_d = shipped["configById"]["3D!polypod"]
    assert three_d["followTf"] == "head" and three_d["layers"]["robot"]["topic"] == "/robot_description"


def test_recover_export_and_preview_refuse_what_is_no_recording_in_one_line(tmp_path, capsys):
    not_mcap, torn, missing = tmp_path / "notes.mcap", tmp_path / "torn.mcap", tmp_path / "missing.mcap"
    not_mcap.write_text("hello\n")
    torn.write_bytes(b"\x89MCAP0\r\n\x01\x10\x00\x00")          # the magic, then a header record cut short
    for argv, said in ((["recover", str(not_mcap)], f"{not_mcap} is not an MCAP file (no MCAP magic"),
                       (["recover", str(torn)], f"{torn} holds no MCAP header: nothing was recorded"),
                       (["recover", str(missing)], f"{missing}: no such file"),
                       (["export", "--ros2", str(torn)], f"{torn} has no summary section (a run cut short): "
                                                         f"polypod record recover {torn} first"),
                       (["preview", str(missing), "--out", str(tmp_path / "p.png")], f"{missing}: no such file")):
        assert main(["record", *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"polypod: error: {said}") and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.mcap", "torn.mcap"]      # nothing written
