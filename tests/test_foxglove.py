"""`polypod live --foxglove`: a real `polypod run --realtime` serves its live socket, a real
`polypod live --foxglove` serves the run over the Foxglove WebSocket protocol, and a
WebSocket client (the `websockets` package, speaking the protocol as Foxglove does)
subscribes and receives the channels of an MCAP recording, decoded with a ROS 1 decoder
that is not ours; the cycle records it gets are the run's telemetry lines. Then the
official ws-protocol client (Node.js, tests/foxglove_client, `npm ci` by tools/test.sh),
which offers the protocol's published name foxglove.websocket.v1, subscribes and decodes
with the Foxglove app's own ROS 1 libraries."""
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest

from polypod.cli import main
from polypod.firmware.telemetry import read_telemetry

SUBPROTOCOL = "foxglove.sdk.v1"          # the protocol's name as foxglove-sdk's server speaks it
MESSAGE_DATA = 0x01                      # binary opcode: subscription id (u32), log time (u64), payload
TOPICS = {"/joints": ("polypod/Joints", "ros1"), "/contacts": ("polypod/Contacts", "ros1"),
          "/loop": ("polypod/Loop", "ros1"), "/joint_states": ("sensor_msgs/JointState", "ros1"),
          "/robot_description": ("std_msgs/String", "ros1"), "/tf": ("tf2_msgs/TFMessage", "ros1"),
          "/tf_static": ("tf2_msgs/TFMessage", "ros1"), "/diagnostics": ("diagnostic_msgs/DiagnosticArray", "ros1"),
          "/cycle": ("polypod.Cycle", "json"),
          "/log": ("foxglove.Log", "json")}
OFFICIAL_CLIENT = os.path.join(os.path.dirname(__file__), "foxglove_client")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc, sig=signal.SIGTERM) -> str:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=30)[0] or ""
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0] or ""


def decoder(channel: dict):
    from mcap.records import Schema
    from mcap_ros1.decoder import DecoderFactory
    if channel["encoding"] == "json":
        return json.loads
    schema = Schema(id=1, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                    data=channel["schema"].encode())
    return DecoderFactory().decoder_for(channel["encoding"], schema)


@pytest.mark.slow
def test_a_foxglove_client_subscribes_and_receives_the_run(tmp_path, cli_env, board12):
    from websockets.sync.client import connect
    port, folder, tel = free_port(), tmp_path / "live", tmp_path / "run.jsonl"
    folder.mkdir(mode=0o700)
    sock = str(folder / "live.sock")
    live = subprocess.Popen([sys.executable, "-m", "polypod", "live", "--foxglove", "--foxglove-port", str(port),
                             "--from", sock], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=cli_env)
    run = subprocess.Popen([sys.executable, "-m", "polypod", "run", "--realtime", "--cycles", "0", "--terrain", "flat",
                            "--set", "gait.period_s=0.5", "--set", "loop.ramp_s=0.2", "--set", "loop.stop_ramp_s=0.2",
                            "--live-socket", sock, "--telemetry", str(tel)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=cli_env)
    try:
        first = live.stdout.readline()
        assert first.startswith(f"polypod live: ws://127.0.0.1:{port} for Foxglove (read-only"), first
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None, open_timeout=30) as ws:
            channels = {}
            t_end = time.monotonic() + 120
            while not TOPICS.keys() <= channels.keys() and time.monotonic() < t_end:
                msg = ws.recv(timeout=120)
                if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
            assert {t: (channels[t]["schemaName"], channels[t]["encoding"]) for t in TOPICS} == TOPICS
            # the per-tick schemas name every joint of the board
            assert all(f"float64 {name}" in channels["/joints"]["schema"] for name in board12.joint_names)

            wanted = ("/joints", "/joint_states", "/cycle", "/robot_description", "/tf")
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": k, "channelId": channels[t]["id"]} for k, t in enumerate(wanted)]}))
            got = {t: [] for t in wanted}
            t_end = time.monotonic() + 120
            while (len(got["/cycle"]) < 3 or not got["/robot_description"]) and time.monotonic() < t_end:
                msg = ws.recv(timeout=120)
                if isinstance(msg, bytes) and msg[0] == MESSAGE_DATA:
                    sub, _ = struct.unpack_from("<IQ", msg, 1)
                    got[wanted[sub]].append(decoder(channels[wanted[sub]])(msg[13:]))
        assert os.path.isdir(os.path.join(OFFICIAL_CLIENT, "node_modules")), \
            f"the official Foxglove client is not installed: npm ci --prefix {OFFICIAL_CLIENT}"
        official = subprocess.run(["node", os.path.join(OFFICIAL_CLIENT, "client.mjs"), f"ws://127.0.0.1:{port}", "1",
                                   "/joint_states", "/tf", "/tf_static", "/cycle"],
                                  capture_output=True, text=True, timeout=150)
    finally:
        stop(run, signal.SIGINT)
        out = stop(live)
    assert "Traceback" not in out, out

    # the goals and present angles of each joint, by name, in gait time order
    joints = got["/joints"]
    assert len(joints) >= 3 and [m.t_s for m in joints] == sorted(m.t_s for m in joints)
    assert all(hasattr(m.goal_deg, n) and hasattr(m.present_deg, n) for m in joints for n in board12.joint_names)
    # the cycle records that came are the run's telemetry lines
    cycles = {c["cycle"]: {k: v for k, v in c.items() if k != "type"} for c in read_telemetry(str(tel))[1]}
    numbers = [c["cycle"] for c in got["/cycle"]]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert got["/cycle"] == [cycles[n] for n in numbers]
    # the robot's model for the 3D panel, and a position for each of its moving joints
    urdf = ET.fromstring(got["/robot_description"][0].data)
    assert urdf.get("name") == "polypod_centipede12"
    moving = sorted(j.get("name") for j in urdf.iter("joint") if j.get("type") != "fixed")
    assert got["/joint_states"] and all(sorted(m.name) == moving for m in got["/joint_states"])
    # and where the robot is: world -> head, from the simulator's pose in the live state
    assert got["/tf"] and {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id)
                           for m in got["/tf"]} == {("world", "head")}

    # the official client, offering foxglove.websocket.v1 only, got what it asked for, decoded
    assert official.returncode == 0, official.stderr
    assert "open: foxglove.websocket.v1" in official.stderr
    seen = [json.loads(line) for line in official.stdout.splitlines()]
    by_topic = {}
    for m in seen:
        by_topic.setdefault(m["topic"], []).append(m["message"])
    assert {m["topic"]: m["schemaName"] for m in seen} == {
        "/joint_states": "sensor_msgs/JointState", "/tf": "tf2_msgs/TFMessage", "/tf_static": "tf2_msgs/TFMessage",
        "/cycle": "polypod.Cycle"}
    assert all(sorted(m["name"]) == moving and len(m["position"]) == len(moving) for m in by_topic["/joint_states"])
    assert by_topic["/tf"][0]["transforms"][0]["child_frame_id"] == "head"
    toes = {t["child_frame_id"] for t in by_topic["/tf_static"][0]["transforms"]}
    assert toes == {f"toe_{leg}" for leg in board12.leg_names}
    assert all(c == cycles[c["cycle"]] for c in by_topic["/cycle"])


def test_without_the_library_the_error_says_how_to_install_it(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)        # `import foxglove` now fails as when not installed
    assert main(["live", "--foxglove"]) == 2
    err = capsys.readouterr().err
    assert "pip install" in err and "[foxglove]" in err and "Traceback" not in err


def test_a_port_in_use_is_one_line(capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["live", "--foxglove", "--foxglove-port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"cannot serve Foxglove on 127.0.0.1:{port}" in err and "--foxglove-port" in err
    assert main(["live", "--foxglove", "--foxglove-port", "0"]) == 2         # out of its stated range
    assert "1 to 65535" in capsys.readouterr().err


def test_a_record_that_does_not_fit_the_header_is_dropped_and_said(board12):
    import logging

    import foxglove
    from polypod.cli.live import FoxgloveBridge
    said = []
    handler = logging.Handler()
    handler.emit = lambda rec: said.append(rec.getMessage())
    logging.getLogger("polypod.live").addHandler(handler)
    try:
        bridge = FoxgloveBridge(foxglove.Context())
        joints, legs = list(board12.joint_names), list(board12.leg_names)
        header = {"type": "header", "board": "centipede12", "board_path": None, "controller": "feedback",
                  "legs": legs, "joints": joints, "rate_hz": 100.0}
        bridge.put(json.dumps(header))
        assert set(bridge.out) == set(TOPICS)
        state = {"type": "state", "t_s": 1.0, "cycle": 1, "stance": [1] * 12, "contact": [1] * 12,
                 "goal_deg": [0.0] * 23, "present_deg": [None] * 24, "a_v_deg": 0.0, "a_v_target_deg": 0.0,
                 "ticks": 1, "overruns": 0, "missed_periods": 0}         # one goal short
        bridge.put(json.dumps(state))
        assert len(said) == 1 and "a state record does not fit the run's header" in said[0]
        # a header of a board that cannot be read, without the lift joints the channels need: no
        # channels (the old ones closed), said, nothing raised
        bridge.put(json.dumps({**header, "board": "other", "joints": joints[:3]}))
        assert bridge.channels is None and bridge.out == {}
        assert said[1].startswith("polypod live: no robot model for the 3D panel: board other cannot be read")
        # a header whose board_path is no text: the board's name serves, the run is shown (hostile input 14)
        bridge.put(json.dumps({**header, "board_path": 5}))
        assert set(bridge.out) == set(TOPICS) and bridge.channels is not None
    finally:
        logging.getLogger("polypod.live").removeHandler(handler)


def test_the_robots_health_goes_out_as_diagnostics_once_a_second(board12, monkeypatch):
    import foxglove
    from mcap.records import Schema
    from mcap_ros1.decoder import DecoderFactory

    from polypod.cli.live import FoxgloveBridge
    bridge = FoxgloveBridge(foxglove.Context())
    joints, legs = list(board12.joint_names), list(board12.leg_names)
    bridge.put(json.dumps({"type": "header", "board": "centipede12", "board_path": None, "controller": "feedback",
                           "legs": legs, "joints": joints, "rate_hz": 100.0}))
    sent = []
    monkeypatch.setattr(bridge, "_send", lambda topic, t_ns, data: sent.append((topic, data)))
    health = {"servos": {"leg_lift_1": {"id": 14, "voltage_v": 11.9, "temperature_c": 41, "errors": ["overheat"],
                                        "error_bits": 4, "dropped_replies": 2}},
              "chips": {"a": {"faulted": False, "errors": 0, "unknown_ticks": 3}}, "counters": {"late_replies": 7}}
    state = {"type": "state", "t_s": 1.0, "cycle": 1, "stance": [1] * 12, "contact": [1] * 12,
             "goal_deg": [0.0] * 24, "present_deg": [None] * 24, "a_v_deg": 0.0, "a_v_target_deg": 0.0,
             "ticks": 1, "overruns": 0, "missed_periods": 0, "health": health}
    bridge.put(json.dumps(state))
    bridge.put(json.dumps({**state, "t_s": 1.01}))              # within the second: no second array
    arrays = [data for topic, data in sent if topic == "/diagnostics"]
    assert len(arrays) == 1
    name, encoding, text, _ = bridge.channels.specs["/diagnostics"]
    decode = DecoderFactory().decoder_for("ros1", Schema(id=1, name=name, encoding=encoding, data=text.encode()))
    status = {s.name: s for s in decode(arrays[0]).status}
    lift = status["servo leg_lift_1"]
    assert (lift.level, lift.message, lift.hardware_id) == (2, "overheat", "dynamixel ID 14")   # ERROR
    assert {v.key: v.value for v in lift.values} == {"voltage_v": "11.9", "temperature_c": "41", "error_bits": "4",
                                                     "dropped_replies": "2"}
    assert status["contact chip a"].level == 0
    assert {v.key: v.value for v in status["buses"].values} == {"late_replies": "7"}
