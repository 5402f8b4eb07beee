"""Per-frame scene writes: posed vertices of the moving meshes and the camera, through mi.traverse."""

from __future__ import annotations

import numpy as np

from mvrender.animation.motion import Motion
from mvrender.scene.builder import MovingGroup, SceneParts


class Poser:
    """Poses the moving groups from a Motion: world vertices and normals per group."""

    def __init__(self, parts: SceneParts, motion: Motion):
        self.groups = parts.moving
        joints = {str(n): i for i, n in enumerate(motion.joint_names)}
        kit_parts = {str(n): i for i, n in enumerate(motion.part_names)}
        self._plan: dict[str, list[tuple[str, int, slice]]] = {}
        self._local: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, g in self.groups.items():
            plan, start = [], 0
            for attach, v in zip(g.attach, g.local_vertices):
                kind, target = attach.split(":", 1)
                table = joints if kind == "joint" else kit_parts
                if target not in table:
                    raise KeyError(f"{name}: attach {attach!r} is not in the motion")
                plan.append((kind, table[target], slice(start, start + len(v))))
                start += len(v)
            self._plan[name] = plan
            self._local[name] = (np.concatenate(g.local_vertices), np.concatenate(g.local_normals))

    def pose(self, motion: Motion, frame: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{group: (vertices (V, 3) float32, normals (V, 3) float32)} at one frame of ``motion``."""
        out = {}
        for name, plan in self._plan.items():
            lv, ln = self._local[name]
            v = np.empty_like(lv)
            n = np.empty_like(ln)
            for kind, idx, sl in plan:
                M = (motion.joint_world if kind == "joint" else motion.part_world)[frame, idx].astype(np.float64)
                R, t = M[:3, :3], M[:3, 3]
                v[sl] = lv[sl] @ R.T + t
                n[sl] = ln[sl] @ R.T
            out[name] = (v.astype(np.float32), n.astype(np.float32))
        return out


class SceneUpdater:
    """Writes a frame's state into a loaded Mitsuba scene (never rebuilds it)."""

    def __init__(self, scene, groups: dict[str, MovingGroup]):
        import mitsuba as mi

        self.mi = mi
        self.params = mi.traverse(scene)
        self.groups = list(groups)
        self._camera_key = "camera.to_world"

    def apply(self, posed: dict[str, tuple[np.ndarray, np.ndarray]], camera: np.ndarray | None) -> None:
        mi = self.mi
        p = self.params
        for name, (v, n) in posed.items():
            p[f"{name}.vertex_positions"] = mi.Float(v.ravel())
            p[f"{name}.vertex_normals"] = mi.Float(n.ravel())
        if camera is not None:
            p[self._camera_key] = mi.Transform4f(camera.astype(np.float64).tolist()) if \
                mi.variant() != "scalar_rgb" else mi.ScalarTransform4f(camera.tolist())
        p.update()
