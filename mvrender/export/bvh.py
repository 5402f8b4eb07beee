"""The drummer's skeleton and its motion as BVH (Biovision hierarchy): one frame per line at the export's
frame rate.

Every joint of ``animation/skeleton.py`` is a JOINT with its rest offset (metres, +Y up, the drummer
faces -Z); in the rest pose every joint frame is aligned with the world's, as ours are. Channels are
``Xrotation Zrotation Yrotation`` (degrees), the order our angles compose in (``Rx @ Rz @ Ry``), and the
root also has ``Xposition Yposition Zposition``: its world position (its OFFSET is zero, so readers that add
the offset and readers that do not agree).
A leaf ends in an End Site: the stick tip for the grips (so a BVH reader's grip bone ends at the tip),
a short segment along the bone for the others. BVH has no kit, meshes, cameras or keys between frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mvrender.animation.motion import Motion
from mvrender.animation.skeleton import Skeleton
from mvrender.fsio import atomic_path

END_SITE = {"head": (0.0, 0.12, 0.0), "toe": (0.0, 0.0, -0.04)}


def local_angles(skeleton: Skeleton, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """(root positions (F, 3) metres, angles (F, J, 3) degrees as (rx, rz, ry) per joint in skeleton
    order) such that ``parent_world @ translate(offset) @ Rx @ Rz @ Ry`` gives the Motion's joints."""
    names = list(motion.joint_names)
    world = motion.joint_world.astype(np.float64)
    F = len(world)
    angles = np.empty((F, len(skeleton.joints), 3))
    for j, joint in enumerate(skeleton.joints):
        w = world[:, names.index(joint.name), :3, :3]
        if joint.parent is not None:
            w = np.swapaxes(world[:, names.index(joint.parent), :3, :3], 1, 2) @ w
        angles[:, j] = Rotation.from_matrix(w).as_euler("XZY", degrees=True)
    return world[:, names.index(skeleton.joints[0].name), :3, 3], angles


def _end_site(skeleton: Skeleton, name: str) -> tuple[float, float, float]:
    if name.startswith("grip."):
        return (0.0, -skeleton.proportions.stick_tip, 0.0)
    return END_SITE.get(name.split(".")[0], (0.0, -0.05, 0.0))


def hierarchy(skeleton: Skeleton) -> list[str]:
    """The HIERARCHY section's lines."""
    lines = ["HIERARCHY"]

    def joint(i: int, depth: int) -> None:
        j = skeleton.joints[i]
        pad = "  " * depth
        root = j.parent is None
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {j.name}")
        lines.append(f"{pad}{{")
        offset = (0.0, 0.0, 0.0) if root else j.offset   # the root's place is all in its channels
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:.6f}' for v in offset)}")
        channels = "Xposition Yposition Zposition " if root else ""
        lines.append(f"{pad}  CHANNELS {6 if root else 3} {channels}Xrotation Zrotation Yrotation")
        children = [k for k, c in enumerate(skeleton.joints) if c.parent == j.name]
        for k in children:
            joint(k, depth + 1)
        if not children:
            end = _end_site(skeleton, j.name)
            lines.extend([f"{pad}  End Site", f"{pad}  {{",
                          f"{pad}    OFFSET {' '.join(f'{v:.6f}' for v in end)}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(0, 0)
    return lines


def write_bvh(skeleton: Skeleton, motion: Motion, fps: float, output: Path) -> Path:
    """``motion`` (sampled at the frames, 1 / ``fps`` apart) as a BVH file, written atomically."""
    if any(j.parent is None for j in skeleton.joints[1:]):
        raise ValueError("a BVH holds one skeleton with one root")
    root, angles = local_angles(skeleton, motion)
    rows = np.concatenate([root, angles[:, :, [0, 1, 2]].reshape(len(root), -1)], axis=1)
    lines = hierarchy(skeleton) + ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {1.0 / fps:.8f}"]
    body = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in rows)
    with atomic_path(output) as tmp:
        tmp.write_text("\n".join(lines) + "\n" + body + "\n")
    return Path(output)
