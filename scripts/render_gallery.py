#!/usr/bin/env python3
"""Render the scenario gallery: each scene's camera view at q0 and at its first reference.

The images are what sim_bridge renders (the same scene builder and camera renderer), laid
out as one PNG, one column per scene. Run from the repository with the venv's Python::

    MUJOCO_GL=egl python scripts/render_gallery.py [--out resource/scenarios/gallery.png]
"""

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SCENES = ("paper", "tilted", "wide_camera", "small_far")


def main(argv=None):
    """Render the gallery and write it as one PNG."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=os.path.join(ROOT, "resource", "scenarios",
                                                      "gallery.png"))
    args = parser.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from clhbvs_ros.core.scenario import load_scenario
    from sim_bridge.physics import CameraRenderer
    from sim_bridge.scene import build_scene

    fig, axes = plt.subplots(2, len(SCENES), figsize=(3.2 * len(SCENES), 5.0))
    for col, name in enumerate(SCENES):
        sc = load_scenario(os.path.join(ROOT, "config", "scenarios", f"{name}.yaml"))
        width, height = sc.image_size
        renderer = CameraRenderer(build_scene(sc), width, height)
        first = sc.sequence[0]
        for row, (label, q) in enumerate((("q0", sc.q0), (first, sc.references[first]))):
            ax = axes[row][col]
            ax.imshow(renderer.render(q))
            ax.set_title(f"{name}: {label}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        renderer.close()
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=60)
    print(f"render_gallery: wrote {args.out} ({os.path.getsize(args.out)} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
