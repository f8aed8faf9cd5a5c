"""`polypod mjcf --out FILE`: the MJCF model the physics simulator builds from a board,
with the terrain patch laid under the robot's start as fixed boxes, for MuJoCo's own
viewer (`python -m mujoco.viewer --mjcf FILE`) and other MuJoCo tools.

The simulator itself is built (sim_hal/physics.py) and its model written back as it
stands at the first tick: the same bodies, joints, actuators and parameters, the
block field as the simulator laid it (no longer a moving mocap body: the patch does
not follow the robot in the viewer), blocks shaded by height, and a keyframe
`settled` with the pose the simulator let the robot settle into.
"""
from __future__ import annotations

from polypod.cli.common import add_board_options, add_force_option, board_inputs, load, number, refuse_overwrite


def register(sub) -> None:
    p = sub.add_parser("mjcf", help="write the physics simulator's MuJoCo model (MJCF) of a board",
                       description="Write the MJCF model the physics simulator builds from a board, with a terrain "
                                   "patch, to open in `python -m mujoco.viewer --mjcf FILE`.")
    add_board_options(p)
    p.add_argument("--terrain", default="rugose:0.32", help="flat | rugose:RG | composite:... | file:PATH (default "
                                                            "rugose:0.32)")
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="terrain seed, 0..4294967295 (default 0)")
    p.add_argument("--out", required=True, metavar="FILE", help="the .xml file to write (- for standard output)")
    add_force_option(p)
    p.set_defaults(func=write_mjcf)


def model_xml(board, terrain: str, seed: int) -> str:
    from polypod.sim.physics import PhysicsSim
    sim = PhysicsSim(board, terrain=terrain, seed=seed)
    mj, m, d = sim._mj, sim.model, sim.data
    spec = mj.MjSpec.from_string(sim.xml)
    ground = spec.body("terrain")
    if ground is not None:
        ground.mocap = False
        ground.pos = d.mocap_pos[m.body_mocapid[mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, "terrain")]]
        depth = None
        for g in ground.geoms:
            gid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_GEOM, g.name)
            g.pos = m.geom_pos[gid]
            depth = 2 * m.geom_size[gid, 2] if depth is None else depth
            top = m.geom_pos[gid, 2] + depth / 2
            s = min(1.0, max(0.0, 0.5 + top / 0.16))
            g.rgba = [0.25 + 0.7 * s, 0.2 + 0.68 * s, 0.15 + 0.55 * s, 1.0]
    spec.body("head").pos = d.qpos[0:3]
    spec.add_key(name="settled", qpos=d.qpos.copy(), ctrl=d.ctrl.copy())
    return spec.to_xml()


def write_mjcf(args) -> int:
    from polypod.boards.files import write_atomic
    board = load(args)
    refuse_overwrite({"--out": args.out}, board_inputs(board), force=args.force)
    write_atomic(args.out, model_xml(board, args.terrain, args.seed))
    if args.out == "-":
        return 0
    print(f"wrote {args.out}; open it with: python -m mujoco.viewer --mjcf {args.out}")
    return 0
