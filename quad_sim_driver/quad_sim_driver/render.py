"""Render the model offscreen to a PNG (the picture in the package README).

    MUJOCO_GL=egl python -m quad_sim_driver.render --out quad_sim_driver/doc/quad_model.png

The legs are posed at four phases of the default trot (hip 0 +- 0.5 rad, knee 0.8 +- 0.5
rad) and held there by a little tension in every cable, so the routing is visible.
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import numpy as np


def render(out: Path, width: int = 640, height: int = 480) -> Path:
    """Write a side view and a three-quarter view side by side to ``out``.

    Raises:
        RuntimeError: if no offscreen OpenGL context can be made (set MUJOCO_GL=egl or osmesa).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import matplotlib.image
    import mujoco

    from quad_sim_driver.plant import PlantConfig, QuadPlant

    plant = QuadPlant(PlantConfig(initial_jitter_rad=0.0))
    phases = np.array([0.0, 0.5, 0.5, 0.0]) * 2 * math.pi + np.array([0.0, 0.0, 0.25, 0.25]) * 2 * math.pi
    q = np.concatenate([[0.5 * math.sin(p), 0.8 + 0.5 * math.sin(p - math.pi / 2)] for p in phases])
    plant.reset(q)
    plant.write(np.full(12, 0.6))
    plant.step(0.05)
    plant.data.qpos[plant._joint_qadr] = q  # show exactly the pose, cables as they settled
    plant.data.qvel[:] = 0.0
    mujoco.mj_forward(plant.model, plant.data)
    try:
        renderer = mujoco.Renderer(plant.model, height, width)
    except Exception as exc:  # mujoco raises several types when no GL platform loads
        raise RuntimeError(f"offscreen rendering failed ({exc}); try MUJOCO_GL=egl or MUJOCO_GL=osmesa") from exc
    options = mujoco.MjvOption()
    options.flags[mujoco.mjtVisFlag.mjVIS_TENDON] = True
    images = []
    for camera in ("side", "three_quarter"):
        renderer.update_scene(plant.data, camera=camera, scene_option=options)
        images.append(renderer.render())
    renderer.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    matplotlib.image.imsave(out, np.concatenate(images, axis=1))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Render the quadruped model offscreen to a PNG.")
    parser.add_argument("--out", type=Path, default=Path("quad_model.png"))
    args = parser.parse_args(argv)
    print(f"wrote {render(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
