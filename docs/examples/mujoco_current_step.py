"""A current step on the default catheter in MuJoCo, with coil actuation from catheter_prbm.

Loads the packaged MJCF (``catheter_prbm.descriptions.MJCF_PATH``: the identified PRBM with
torsion joints, z-up world), switches coil set 1's x coil to 0.3 A and coil set 2's y coil to
0.2 A at t = 0.1 s, simulates with :class:`catheter_prbm.mujoco.CoilDrive`, and writes:

- ``mujoco_current_step.png``: the tip's world coordinates against time, with the static
  equilibrium ``Catheter().solve`` gives for those currents (dashed);
- ``mujoco_render.png``: MuJoCo's off-screen rendering of the final pose, above a floor of
  1 cm squares 40 mm below the base (a grey block marks the clamped base; both are added to
  the scene for the picture only).

Run: ``python docs/examples/mujoco_current_step.py [--out DIR] [--duration S]`` (default: the
docs' figures, 6 s of simulated time; about 5 s on one core).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # off-screen rendering without a display

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import mujoco
import numpy as np

from catheter_prbm import Catheter
from catheter_prbm.descriptions import MJCF_PATH
from catheter_prbm.mujoco import CoilDrive

CURRENTS = {"coil1": (0.3, 0.0, 0.0), "coil2": (0.0, 0.2, 0.0)}  # [A]
SWITCH_ON = 0.1  # [s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "figures"))
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time [s]")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    model = mujoco.MjModel.from_xml_path(MJCF_PATH)
    data = mujoco.MjData(model)
    drive = CoilDrive(model)

    def schedule(time: float) -> dict[str, tuple[float, float, float]] | None:
        return CURRENTS if time >= SWITCH_ON else None

    steps = round(args.duration / model.opt.timestep)
    print(f"simulating {args.duration:g} s ({steps} MuJoCo steps) ...", flush=True)
    times, tips = [], []
    for _ in range(steps):
        drive.step(data, schedule)
        times.append(data.time)
        tips.append(data.site("tip").xpos.copy())
    tips_mm = 1e3 * np.array(tips)

    # the static equilibrium of the same model, in the file's world frame
    rest = drive.world_from_package @ Catheter().solve(CURRENTS).tip_position * 1e3
    gap = np.linalg.norm(tips_mm[-1] - rest) * 1e-3
    print(f"tip at {args.duration:g} s: {np.round(tips_mm[-1], 3)} mm; statics {np.round(rest, 3)}")
    print(f"distance to the static equilibrium: {gap:.2e} m")

    figure, axis = plt.subplots(figsize=(7, 4), constrained_layout=True)
    for k, (label, colour) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
        axis.plot(times, tips_mm[:, k], color=colour, label=f"tip {label} (MuJoCo)")
        axis.axhline(rest[k], color=colour, linestyle="--", linewidth=1)
    axis.axvline(SWITCH_ON, color="0.5", linewidth=0.8)
    axis.set_xlabel("time [s]")
    axis.set_ylabel("tip position, world frame [mm]")
    axis.set_title("Current step at 0.1 s: coil1 x 0.3 A, coil2 y 0.2 A (dashed: Catheter.solve)")
    axis.legend(loc="center right")
    figure.savefig(out / "mujoco_current_step.png", dpi=120)
    plt.close(figure)

    scene, pose = _scene_with_floor(data)
    renderer = mujoco.Renderer(scene, 960, 1280)
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(scene, camera)
    camera.lookat[:] = 0.5 * data.site("tip").xpos  # midway between the base and the tip
    camera.distance, camera.azimuth, camera.elevation = 0.11, 120.0, -25.0
    renderer.update_scene(pose, camera)
    plt.imsave(out / "mujoco_render.png", renderer.render())
    renderer.close()
    print(f"wrote {out / 'mujoco_current_step.png'} and {out / 'mujoco_render.png'}")


def _scene_with_floor(data: mujoco.MjData) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The packaged model with a floor of 1 cm squares 40 mm below the base and a block at the
    base, posed as ``data``: for the picture only (no contacts, no mass)."""
    spec = mujoco.MjSpec.from_file(MJCF_PATH)
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.85, 0.85, 0.85],
        rgb2=[0.7, 0.7, 0.7],
        width=256,
        height=256,
    )
    floor = spec.add_material(name="grid", texrepeat=[8, 8])  # 0.16 m: 2 squares per repeat
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.08, 0.08, 0.01],
        pos=[-0.03, 0.0, -0.04],
        material="grid",
        contype=0,
        conaffinity=0,
    )
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.003, 0.004, 0.004],
        pos=[0.003, 0.0, 0.0],
        rgba=[0.4, 0.4, 0.4, 1.0],
        contype=0,
        conaffinity=0,
    )
    scene = spec.compile()
    pose = mujoco.MjData(scene)
    pose.qpos[:] = data.qpos
    mujoco.mj_forward(scene, pose)
    return scene, pose


if __name__ == "__main__":
    main()
