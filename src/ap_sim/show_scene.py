"""Write a top-down picture of a scene's layout with its objects labelled.

Usage::

    python -m ap_sim.show_scene --scene 0 --out layout.png [--objects objects.json]
    python -m ap_sim.show_scene --scene office:3 --out office.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ap_sim.errors import SimError
from ap_sim.ground_truth import STRUCTURAL_CLASSES, export_objects
from ap_sim.loaders import load_scene
from ap_sim.scene import DEFAULT_BODY_RADIUS, Scene


def draw_layout(
    scene: Scene,
    out: str | Path,
    height: float = 1.5,
    radius: float = DEFAULT_BODY_RADIUS,
) -> Path:
    """Draw the free space at ``height``, the rooms and the labelled objects to a PNG.

    Args:
        scene: the scene.
        out: output PNG path.
        height: height of the free-space slice, metres.
        radius: body radius of the free space, metres.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    fs = scene.free_space(height, 0.05, radius)
    lo, hi = scene.bounds
    extent = (
        fs.origin[0],
        fs.origin[0] + fs.free.shape[1] * fs.resolution,
        fs.origin[1],
        fs.origin[1] + fs.free.shape[0] * fs.resolution,
    )
    size = hi[:2] - lo[:2]
    fig, ax = plt.subplots(figsize=(2 + 1.1 * size[0], 1 + 1.1 * size[1]))
    ax.imshow(fs.free, origin="lower", extent=extent, cmap="gray", vmin=-0.6, vmax=1.0,
              interpolation="nearest")
    for room in scene.rooms:
        ax.text(room.box[0, 0] + 0.1, room.box[1, 1] - 0.25, room.name, fontsize=9,
                color="tab:blue", weight="bold")
    cmap = plt.get_cmap("tab20")
    for obj in scene.objects:
        if obj.class_name in STRUCTURAL_CLASSES:
            continue
        (x0, y0, _), (x1, y1, _) = obj.aabb
        color = cmap(obj.class_id % 20)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor=color, lw=1.5))
        ax.text(obj.centroid[0], obj.centroid[1], f"{obj.class_name}\n{obj.id}", fontsize=6,
                ha="center", va="center", color=color)
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    n_obj = sum(o.class_name not in STRUCTURAL_CLASSES for o in scene.objects)
    ax.set_title(f"{scene.name}: free space at {height} m (white), {n_obj} objects")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point.

    Args:
        argv: arguments (default: ``sys.argv[1:]``).

    Returns:
        The exit status.
    """
    parser = argparse.ArgumentParser(prog="python -m ap_sim.show_scene", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="0",
                        help="apartment seed, family:seed (office:3, loft:0, ring:1, ...), "
                             "Replica-format directory or mesh file")
    parser.add_argument("--out", default="layout.png", help="output PNG")
    parser.add_argument("--objects", default=None, help="also write the object table (JSON)")
    parser.add_argument("--height", type=float, default=1.5, help="free-space slice height, m")
    args = parser.parse_args(argv)
    try:
        scene = load_scene(args.scene)
        path = draw_layout(scene, args.out, height=args.height)
        print(f"wrote {path}")
        if args.objects:
            print(f"wrote {export_objects(scene, args.objects)}")
    except SimError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "draw_layout",
    "main",
]
