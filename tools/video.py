"""Video of a simulated walk (`polypod run --video FILE`, `--snapshot PNG`).

Frames are taken from outside the firmware, so a run with a video gives exactly the
telemetry of a run without: the recorder wraps the HAL's clock (a frame is drawn when
the simulated time crosses the next frame time: frames at the video's rate, never at
every physics step), its contacts (it keeps the reading the firmware got, to colour
each toe by its sensed state; it never reads a sensor itself) and the telemetry (the
caption's cycle, gamma and A_v come from the cycle records).

Physics simulator: MuJoCo's own offscreen renderer (EGL or OSMesa, chosen by
MUJOCO_GL), a camera following the robot from the side and above, terrain blocks
shaded by height. Kinematic simulator: a 2D animation (top view and side view) drawn
with matplotlib from the simulator's own poses. Encoding: imageio with its ffmpeg
package (`pip install 'polypod[video]'`). Everything optional is imported here,
inside functions.
"""
from __future__ import annotations

import math
import os
import sys
import time

from polypod.hal.interfaces import CONTACT, NO_CONTACT


def _video_hint() -> str:
    from polypod import install_hint
    return f"video needs imageio and its ffmpeg package: {install_hint('video')}"


GL_HINT = ("offscreen rendering failed ({err}); install EGL (Debian: apt-get install libegl1 libegl-mesa0 "
           "libgl1-mesa-dri libopengl0) and set MUJOCO_GL=egl, or OSMesa (libosmesa6) with MUJOCO_GL=osmesa")
TOE_RGBA = {CONTACT: (0.1, 0.8, 0.2, 1.0), NO_CONTACT: (0.9, 0.15, 0.1, 1.0)}
UNKNOWN_RGBA = (0.6, 0.6, 0.6, 1.0)


def parse_size(text: str) -> tuple[int, int]:
    """'640x360' -> (640, 360); even numbers (the H.264 encoder's 4:2:0 chroma needs them)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--video-size {text!r}: give WIDTHxHEIGHT, e.g. 640x360") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
        raise ValueError(f"--video-size {text!r}: width and height must be even, 16..4096")
    return w, h


class _ClockTap:
    def __init__(self, clock, recorder: "Recorder"):
        self._clock, self._rec = clock, recorder

    def now_s(self) -> float:
        return self._clock.now_s()

    def sleep_until(self, deadline_s: float) -> float | None:
        late_s = self._clock.sleep_until(deadline_s)
        self._rec.tick(self._clock.now_s())
        return late_s

    def __getattr__(self, name):          # spend(), realtime, ...
        return getattr(self._clock, name)


class _ContactsTap:
    def __init__(self, contacts, recorder: "Recorder"):
        self._contacts, self._rec = contacts, recorder

    def read(self):
        reading = self._contacts.read()
        self._rec.states = reading.states
        return reading

    def __getattr__(self, name):
        return getattr(self._contacts, name)


class _TelemetryTap:
    def __init__(self, telemetry, recorder: "Recorder"):
        self._tel, self._rec = telemetry, recorder

    def write(self, kind: str, record: dict) -> None:
        self._tel.write(kind, record)
        if kind == "cycle":
            self._rec.cycle_done(record)

    def close(self) -> None:
        self._tel.close()

    def __getattr__(self, name):           # publisher, path
        return getattr(self._tel, name)


class Recorder:
    """Draws frames of a simulated run into a video file and/or a PNG snapshot.

    `attach(hal, telemetry)` wraps the HAL's clock and contacts and returns the
    telemetry to give the firmware; `close()` finishes the files.
    """

    def __init__(self, painter, video_path: str | None, snapshot_path: str | None, fps: float,
                 a_v_start_deg: float | None = None):
        self.painter, self.video_path, self.snapshot_path = painter, video_path, snapshot_path
        self.fps = float(fps)
        self.states: list[int] = []
        self.caption = {"cycle": 0, "gamma": None, "a_v_deg": a_v_start_deg}
        self.frames = 0
        self.t_s = 0.0
        self._next_t = 0.0
        self._snapshot = None
        self._writer = _writer(video_path, fps) if video_path else None
        self.render_s = 0.0   # wall time spent drawing and encoding (polypod bench)

    def attach(self, hal, telemetry):
        hal.clock = _ClockTap(hal.clock, self)
        hal.contacts = _ContactsTap(hal.contacts, self)
        return _TelemetryTap(telemetry, self)

    def tick(self, t_s: float) -> None:
        self.t_s = t_s
        while self._writer is not None and t_s + 1e-9 >= self._next_t:
            self._emit(self.draw(t_s))
            self._next_t = (self.frames) / self.fps

    def cycle_done(self, rec: dict) -> None:
        self.caption = {"cycle": rec["cycle"], "gamma": rec["gamma"], "a_v_deg": rec["a_v_next_deg"]}
        if self.snapshot_path:
            self._snapshot = self.draw(rec["t_s"])

    def draw(self, t_s: float):
        t0 = time.perf_counter()
        frame = _caption(self.painter.frame(self.states), self._caption_text(t_s))
        self.render_s += time.perf_counter() - t0
        return frame

    def _caption_text(self, t_s: float) -> str:
        c = self.caption
        gamma = "n/a" if c["gamma"] is None else f"{c['gamma']:.3f}"
        a_v = "n/a" if c["a_v_deg"] is None else f"{c['a_v_deg']:.1f} deg"
        return f"cycle {c['cycle']}   t {t_s:6.2f} s   gamma (last cycle) {gamma}   A_v {a_v}"

    def _emit(self, frame) -> None:
        t0 = time.perf_counter()
        self._writer.append_data(frame)
        self.render_s += time.perf_counter() - t0
        self.frames += 1

    def close(self) -> list[str]:
        """Finish the files; returns the paths written."""
        out = []
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            out.append(self.video_path)
        if self.snapshot_path:
            import imageio.v2 as iio
            # no cycle completed (a stop in the first): the last pose
            image = self._snapshot if self._snapshot is not None else self.draw(self.t_s)
            if self.snapshot_path == "-":
                sys.stdout.buffer.write(iio.imwrite("<bytes>", image, extension=".png"))
                sys.stdout.buffer.flush()
            else:
                iio.imwrite(self.snapshot_path, image)
                out.append(self.snapshot_path)
        self.painter.close()
        return out


def _writer(path: str, fps: float):
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the encoder binary; imageio alone has none)
    except ImportError:
        raise ValueError(_video_hint()) from None
    # macro_block_size=2: keep the size asked for (even), never rescale to multiples of 16
    return iio.get_writer(path, fps=fps, codec="libx264", pixelformat="yuv420p", quality=7, macro_block_size=2)


_FONTS: dict = {}


def _caption(frame, text: str):
    """The frame with a caption band along its top (Pillow comes with imageio)."""
    import numpy as np
    from PIL import Image, ImageDraw, ImageFont
    img = Image.fromarray(np.ascontiguousarray(frame[:, :, :3]))
    draw = ImageDraw.Draw(img)
    size = max(10, img.height // 24)
    font = _FONTS.get(size) or _FONTS.setdefault(size, ImageFont.load_default(size=size))
    draw.rectangle((0, 0, img.width, size + 8), fill=(0, 0, 0))
    draw.text((6, 3), text, fill=(255, 255, 255), font=font)
    return np.asarray(img)


# ---------------------------------------------------------------- physics
class MujocoPainter:
    """Frames of a PhysicsSim from MuJoCo's offscreen renderer. Colours live in the
    model's geom_rgba, which the physics never reads."""

    def __init__(self, sim, width: int, height: int):
        import numpy as np
        mj = sim._mj
        self.np, self.mj, self.sim = np, mj, sim
        m = sim.model
        m.vis.quality.offsamples = 0        # no multisampling: software GL pays for every sample
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, height)
        self.renderer = offscreen_renderer(mj, m, height, width)
        for flag in (mj.mjtRndFlag.mjRND_SHADOW, mj.mjtRndFlag.mjRND_REFLECTION, mj.mjtRndFlag.mjRND_SKYBOX):
            self.renderer.scene.flags[flag] = False
        m.vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
        m.vis.headlight.diffuse[:] = (0.75, 0.75, 0.75)
        names = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
        self.blocks = np.array([g for g, n in enumerate(names) if n.startswith("blk_")], dtype=int)
        self.toes = np.array([names.index(f"toe_{leg.name}") for leg in sim.board.legs])
        robot = [g for g, n in enumerate(names) if m.geom_bodyid[g] != 0 and not n.startswith("blk_")]
        m.geom_rgba[robot] = (0.25, 0.4, 0.75, 1.0)
        self.toe_radius_m = 2.5 * float(m.geom_size[self.toes[0], 0])
        self.cam = mj.MjvCamera()
        self.cam.type = mj.mjtCamera.mjCAMERA_FREE
        length = sim.board.modules * sim.board.geometry.segment_length_m
        self.cam.distance = 0.9 * length + 0.25
        self.cam.azimuth, self.cam.elevation = -70.0, -32.0
        self._z = None

    def frame(self, states):
        np, m, d = self.np, self.sim.model, self.sim.data
        if len(self.blocks):
            top = d.geom_xpos[self.blocks, 2] + m.geom_size[self.blocks, 2]
            s = np.clip(0.5 + top / 0.16, 0.0, 1.0)[:, None]        # +-8 cm from dark to light
            m.geom_rgba[self.blocks, :3] = (1 - s) * (0.25, 0.2, 0.15) + s * (0.95, 0.88, 0.7)
        x, y = self.sim.odometry_m()
        z = float(d.xpos[self.sim._modules, 2].mean())
        self._z = z if self._z is None else 0.9 * self._z + 0.1 * z      # no bobbing camera
        self.cam.lookat[:] = (x, y, self._z)
        self.renderer.update_scene(d, camera=self.cam)
        self._toe_markers(states)
        return self.renderer.render()

    def _toe_markers(self, states) -> None:
        """A sphere over each toe in its sensed contact colour, added to the scene only."""
        for k, g in enumerate(self.toes):
            toe_marker(self.mj, self.renderer.scene, self.sim.data.geom_xpos[g], self.toe_radius_m,
                       states[k] if k < len(states or ()) else None)

    def close(self) -> None:
        self.renderer.close()


def offscreen_renderer(mj, model, height: int, width: int):
    """MuJoCo's offscreen renderer, or the one line that says which GL to install."""
    try:
        return mj.Renderer(model, height, width)
    except Exception as e:   # noqa: BLE001  (GL errors come as several types, all mean the same here)
        raise ValueError(GL_HINT.format(err=str(e).splitlines()[0] if str(e) else type(e).__name__)) from None


def toe_marker(mj, scene, pos, radius_m: float, state) -> None:
    """A sphere at `pos` in a toe's sensed contact colour, added to the scene only (none
    once the scene is full)."""
    import numpy as np
    if scene.ngeom >= scene.maxgeom:
        return
    mj.mjv_initGeom(scene.geoms[scene.ngeom], mj.mjtGeom.mjGEOM_SPHERE, np.array([radius_m, 0.0, 0.0]), pos,
                    np.eye(3).ravel(), np.array(TOE_RGBA.get(state, UNKNOWN_RGBA), dtype=np.float32))
    scene.ngeom += 1


# ---------------------------------------------------------------- kinematic
class KinematicPainter:
    """Top view and side view of a KinematicSim, drawn with matplotlib (Agg); the
    artists are made once and given new data each frame."""

    def __init__(self, sim, width: int, height: int):
        try:
            import matplotlib
        except ImportError:
            from polypod import install_hint
            raise ValueError(f"the kinematic animation needs matplotlib: {install_hint('plot,video')}") from None
        matplotlib.use("Agg")
        import numpy as np
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
        self.np, self.sim = np, sim
        self.fig = Figure(figsize=(width / 100, height / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        top, side = self.top, self.side = self.fig.subplots(2, 1, gridspec_kw={"height_ratios": [2, 1]})
        self.fig.subplots_adjust(left=0.08, right=0.98, top=0.86, bottom=0.13, hspace=0.4)
        g = sim.board.geometry
        self.half_m = 0.5 * sim.board.modules * g.segment_length_m + g.leg_pivot_lateral_m + g.h_l1_m + g.h_l2_m + 0.05
        self.rough = not getattr(sim.terrain, "is_flat", False)
        self.ground_img = top.imshow(np.zeros((2, 2)), origin="lower", cmap="copper", vmin=-0.08, vmax=0.08,
                                     interpolation="nearest", extent=(0, 1, 0, 1)) if self.rough else None
        (self.spine,) = top.plot([], [], "-o", color="#1f3b73", lw=3, ms=4)
        self.legs = top.add_collection(LineCollection([], colors="#1f3b73", linewidths=1))
        self.toes_top = top.scatter([], [], s=30, zorder=3, edgecolors="black", linewidths=0.5)
        top.set_aspect("equal")
        top.set_title("top view (toes: green contact, red none, as sensed)", fontsize=8)
        (self.ground_line,) = side.step([], [], where="mid", color="#8a6d3b")
        self.toes_side = side.scatter([], [], s=20, zorder=3, edgecolors="black", linewidths=0.5)
        side.set_ylim(-0.1, 0.12)
        side.set_title("side view: toe heights, ground along the body line (m)", fontsize=8)
        for ax in (top, side):
            ax.tick_params(labelsize=7)
            ax.set_xlim(-self.half_m, self.half_m)
        top.set_ylim(-self.half_m / 2, self.half_m / 2)
        side.set_xlabel("m from the body centre", fontsize=7)
        # axes, ticks and titles stay: draw them once, then only the moving artists (blitting)
        self.moving = [(top, a) for a in (self.ground_img, self.legs, self.spine, self.toes_top) if a is not None]
        self.moving += [(side, self.ground_line), (side, self.toes_side)]
        for _, a in self.moving:
            a.set_animated(True)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def pivots(self):
        """World (x, y) of each module's leg pivot, from the pose and the present body yaws."""
        sim, g = self.sim, self.sim.board.geometry
        c, s = math.cos(sim.heading_rad), math.sin(sim.heading_rad)
        out, jx, jy, alpha = [], 0.0, 0.0, 0.0
        for i in range(sim.board.modules):
            if i:
                alpha += sim.present[4 * i]
            u, v = math.cos(alpha), math.sin(alpha)
            px, py = jx - g.d_l_m * u, jy - g.d_l_m * v
            out.append((sim.x_m + c * px - s * py, sim.y_m + s * px + c * py))
            jx -= g.segment_length_m * u
            jy -= g.segment_length_m * v
        return out

    def frame(self, states):
        """Everything relative to the body centre: the view follows the robot."""
        np, sim = self.np, self.sim
        cx, cy = sim.odometry_m()
        toes = np.array(sim.truth().toe_m) - (cx, cy, 0.0)
        h, n = self.half_m, sim.board.modules
        terrain = sim.terrain
        if self.rough:
            heights, x0, y0 = terrain.heights_m(cx - h, cx + h, cy - h / 2, cy + h / 2)
            b, (nx, ny) = terrain.block_m, heights.shape
            self.ground_img.set_data(heights.T)
            self.ground_img.set_extent((x0 - cx, x0 - cx + nx * b, y0 - cy, y0 - cy + ny * b))
        piv = np.array(self.pivots()) - (cx, cy)
        self.spine.set_data(piv[:, 0], piv[:, 1])
        self.legs.set_segments([[piv[k % n], toes[k, :2]] for k in range(2 * n)])
        colours = [TOE_RGBA.get(st, UNKNOWN_RGBA) for st in (states or [None] * 2 * n)]
        self.toes_top.set_offsets(toes[:, :2])
        self.toes_top.set_facecolors(colours)
        xs = np.linspace(-h, h, 120)
        self.ground_line.set_data(xs, [terrain.height_m(cx + x, cy) for x in xs])
        self.toes_side.set_offsets(toes[:, [0, 2]])
        self.toes_side.set_facecolors(colours)
        self.canvas.restore_region(self.background)
        for ax, artist in self.moving:
            ax.draw_artist(artist)
        return np.array(self.canvas.buffer_rgba())[:, :, :3]

    def close(self) -> None:
        pass


def prepare(args) -> None:
    """Before the simulator exists: check the options and pick the offscreen GL
    (MuJoCo reads MUJOCO_GL when it is imported)."""
    if not (args.video or args.snapshot):
        return
    if args.hardware:
        raise ValueError("--video and --snapshot render a simulator; drop them with --hardware")
    parse_size(args.video_size)
    os.environ.setdefault("MUJOCO_GL", "egl")


def start(args, hal, telemetry, a_v_start_deg: float):
    """(recorder or None, the telemetry to give the firmware)."""
    if not (args.video or args.snapshot):
        return None, telemetry
    rec = recorder_for(hal, args.video, args.snapshot, args.video_fps, parse_size(args.video_size), a_v_start_deg)
    return rec, rec.attach(hal, telemetry)


def recorder_for(hal, video_path: str | None, snapshot_path: str | None, fps: float, size: tuple[int, int],
                 a_v_start_deg: float | None = None) -> Recorder:
    """The recorder for this simulator; one-line errors for a missing extra or renderer."""
    if video_path:
        _writer_check()
    try:
        import imageio  # noqa: F401  (PNG snapshot)
    except ImportError:
        raise ValueError(_video_hint()) from None
    from polypod.sim.kinematic import KinematicSim
    width, height = size
    if isinstance(hal, KinematicSim):
        painter = KinematicPainter(hal, width, height)
    else:
        painter = MujocoPainter(hal, width, height)
    return Recorder(painter, video_path, snapshot_path, fps, a_v_start_deg)


def _writer_check() -> None:
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except ImportError:
        raise ValueError(_video_hint()) from None
    except RuntimeError as e:
        raise ValueError(f"{_video_hint()} ({e})") from None
