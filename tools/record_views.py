"""Two ways to look at a recording of `run --record`:

- the Foxglove layout (`polypod record layout`): the 3D panel following the head with
  the robot's URDF from /robot_description, posed by /joint_states and moved by /tf;
  beside it A_v (applied and target) and gamma plotted, and each leg's contact as a
  state strip. Import it in Foxglove (Layouts, Import from file). The package ships the
  paper's board's (`foxglove-layout.json`); other boards get theirs from the command.
- polypod's own picture of the same scene (`polypod record preview`): the recording's
  URDF loaded into MuJoCo, posed and placed by the recording at one tick, each toe
  coloured by its sensed contact (green contact, red none, grey unknown), beside the
  plots of A_v and of the contacts over the whole recording, as one PNG.
"""
from __future__ import annotations

import json
from importlib import resources

SHIPPED_LAYOUT = "foxglove-layout.json"     # centipede12's, in the package beside this module
TOE_MARKER_M = 0.012                        # the radius of a toe's contact marker in the picture


def layout(legs) -> dict:
    """The Foxglove layout for a robot with these legs (the board's names)."""
    plot = {"paths": [{"value": "/loop.a_v_deg", "enabled": True, "timestampMethod": "receiveTime",
                       "label": "A_v applied (deg)"},
                      {"value": "/loop.a_v_target_deg", "enabled": True, "timestampMethod": "receiveTime",
                       "label": "A_v target (deg)"},
                      {"value": "/cycle.gamma", "enabled": True, "timestampMethod": "receiveTime",
                       "label": "gamma (contact ratio)"}],
            "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True, "legendDisplay": "floating",
            "xAxisVal": "timestamp", "title": "A_v and gamma"}
    contacts = {"paths": [{"value": f"/contacts.contact.{leg}", "timestampMethod": "receiveTime", "label": leg}
                          for leg in legs], "isSynced": True, "title": "contact (1) / none (0) / unknown (-1)"}
    three_d = {"followTf": "head", "followMode": "follow-position",
               "cameraState": {"distance": 1.6, "perspective": True, "phi": 55, "thetaOffset": 40, "fovy": 45,
                               "near": 0.01, "far": 500, "target": [0, 0, 0], "targetOffset": [0, 0, 0],
                               "targetOrientation": [0, 0, 0, 1]},
               "scene": {"enableStats": False, "transforms": {"showLabel": False, "axisScale": 0.3}},
               "transforms": {}, "topics": {"/tf": {"visible": True}, "/tf_static": {"visible": True}},
               "layers": {"grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "visible": True,
                                   "frameId": "world", "size": 10, "divisions": 50, "order": 1},
                          "robot": {"layerId": "foxglove.Urdf", "instanceId": "robot", "visible": True,
                                    "sourceType": "topic", "topic": "/robot_description", "label": "polypod",
                                    "order": 2}}}
    return {"configById": {"3D!polypod": three_d, "Plot!polypod": plot, "StateTransitions!polypod": contacts},
            "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": {"first": "3D!polypod", "second": {"first": "Plot!polypod", "second": "StateTransitions!polypod",
                                                          "direction": "column", "splitPercentage": 45},
                       "direction": "row", "splitPercentage": 55}}


def layout_text(legs) -> str:
    return json.dumps(layout(legs), indent=2) + "\n"


def shipped_layout_path() -> str:
    return str(resources.files("polypod") / SHIPPED_LAYOUT)


def _read(path: str) -> dict:
    """What the preview needs of a recording: the URDF, the legs, each tick's joint states,
    head pose, contacts and A_v."""
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory
    out = {"urdf": None, "legs": None, "ticks": []}
    by_ns: dict[int, dict] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, m in reader.iter_decoded_messages(
                topics=["/robot_description", "/joint_states", "/tf", "/contacts", "/loop"]):
            if channel.topic == "/robot_description":
                out["urdf"] = m.data
                continue
            tick = by_ns.setdefault(message.log_time, {})
            if channel.topic == "/joint_states":
                tick["joints"] = dict(zip(m.name, m.position))
            elif channel.topic == "/tf":
                t = m.transforms[0].transform
                tick["pose"] = (t.translation.x, t.translation.y, t.translation.z,
                                t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z)
            elif channel.topic == "/contacts":
                tick["t_s"] = m.t_s
                tick["contact"] = m.contact
            elif channel.topic == "/loop":
                tick["a_v_deg"], tick["a_v_target_deg"] = m.a_v_deg, m.a_v_target_deg
        header = next((m.metadata for m in reader.iter_metadata() if m.name == "header"), {})
    out["legs"] = json.loads(header.get("legs", "[]"))
    out["ticks"] = [by_ns[t] for t in sorted(by_ns) if "t_s" in by_ns[t] and "joints" in by_ns[t]]
    for t in out["ticks"]:
        t["contact"] = [getattr(t["contact"], leg) for leg in out["legs"]]
    if out["urdf"] is None or not out["ticks"] or not out["legs"]:
        raise ValueError(f"{path}: no robot model or no ticks recorded (a recording of polypod run --record has "
                         "both; a killed run's: polypod record recover it first)")
    return out


def preview(path: str, out_path: str, at_s: float | None = None, width: int = 640, height: int = 480) -> float:
    """Draw the PNG; returns the gait time shown (the tick nearest `at_s`, default the last)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco as mj
    import numpy as np

    from polypod.video import offscreen_renderer, toe_marker
    rec = _read(path)
    ticks = rec["ticks"]
    times = np.array([t["t_s"] for t in ticks])
    k = len(ticks) - 1 if at_s is None else int(np.argmin(abs(times - at_s)))
    tick = ticks[k]

    spec = mj.MjSpec.from_string(rec["urdf"])
    spec.compiler.fusestatic = False            # keep the toes' frames (fixed joints) as bodies
    spec.compiler.discardvisual = False
    spec.body("head").add_freejoint()
    spec.worldbody.add_geom(type=mj.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1], rgba=[0.9, 0.9, 0.85, 1])
    model = spec.compile()
    model.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    model.vis.headlight.diffuse[:] = (0.7, 0.7, 0.7)
    model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
    data = mj.MjData(model)
    data.qpos[:7] = tick.get("pose") or (0, 0, 0, 1, 0, 0, 0)
    for name, angle in tick["joints"].items():
        j = mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, name)
        if j >= 0:
            data.qpos[model.jnt_qposadr[j]] = angle
    mj.mj_forward(model, data)
    renderer = offscreen_renderer(mj, model, height, width)
    cam = mj.MjvCamera()
    cam.type = mj.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = data.xpos[mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, "head")] - (0.3, 0, 0)
    cam.distance, cam.azimuth, cam.elevation = 1.2, -70.0, -32.0
    renderer.update_scene(data, camera=cam)
    for leg, state in zip(rec["legs"], tick["contact"]):      # each toe in its sensed contact's colour
        b = mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, f"toe_{leg}")
        if b >= 0:
            toe_marker(mj, renderer.scene, data.xpos[b], TOE_MARKER_M, state)
    image = renderer.render()
    renderer.close()

    fig = plt.figure(figsize=(12, 4.8), dpi=100)
    grid = fig.add_gridspec(2, 2, width_ratios=[1.1, 1])
    ax = fig.add_subplot(grid[:, 0])
    ax.imshow(image)
    ax.set_axis_off()
    ax.set_title(f"{path.rsplit('/', 1)[-1]} at t = {tick['t_s']:.2f} s")
    a_v = fig.add_subplot(grid[0, 1])
    a_v.plot(times, [t.get("a_v_deg", np.nan) for t in ticks], label="A_v applied")
    a_v.plot(times, [t.get("a_v_target_deg", np.nan) for t in ticks], "--", label="A_v target")
    a_v.axvline(tick["t_s"], color="k", lw=0.8)
    a_v.set_ylabel("deg")
    a_v.legend(fontsize=8, loc="upper left")
    strip = fig.add_subplot(grid[1, 1], sharex=a_v)
    states = np.array([t["contact"] for t in ticks], dtype=float).T
    strip.imshow(np.where(states < 0, np.nan, states), aspect="auto", cmap="RdYlGn", vmin=0, vmax=1,
                 extent=(times[0], times[-1], len(rec["legs"]) - 0.5, -0.5), interpolation="nearest")
    strip.set_yticks(range(len(rec["legs"])), rec["legs"], fontsize=7)
    strip.axvline(tick["t_s"], color="k", lw=0.8)
    strip.set_xlabel("gait time (s)")
    strip.set_title("contact: green yes, red no, blank unknown", fontsize=9)
    fig.tight_layout()
    import sys
    fig.savefig(sys.stdout.buffer if out_path == "-" else out_path, format="png")
    plt.close(fig)
    return float(tick["t_s"])
