"""Per-frame scene writes through mi.traverse: posed vertices of the moving meshes, the camera (pose, fov,
focus distance) and the light cues. Scalars are written as opaque values, so a changing value never
compiles a new kernel."""

from __future__ import annotations

import numpy as np

from mvrender.animation.motion import Motion
from mvrender.scene.builder import MovingGroup, SceneParts


class Poser:
    """Poses the moving groups from a Motion: world vertices and normals per group (rigid pieces moved by
    their joints or kit parts; the human's regions skinned)."""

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
        self.skinned = parts.skinned
        self._bodies = {id(g.body): (g.body, [joints[n] for n in g.body.skeleton.names])
                        for g in parts.skinned.values()}

    def pose(self, motion: Motion, frame: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """{group: (vertices (V, 3) float32, normals (V, 3) float32)} at one frame of ``motion``."""
        out = {}
        for name, plan in self._plan.items():
            lv, ln = self._local[name]
            v = np.empty_like(lv)
            n = np.empty_like(ln)
            for kind, idx, sl in plan:
                M = (motion.joint_world if kind == "joint"
                     else motion.part_world)[frame, idx].astype(np.float64)
                R, t = M[:3, :3], M[:3, 3]
                v[sl] = lv[sl] @ R.T + t
                n[sl] = ln[sl] @ R.T
            out[name] = (v.astype(np.float32), n.astype(np.float32))
        posed = {key: body.pose(motion.joint_world[frame, order])
                 for key, (body, order) in self._bodies.items()}   # each skinned body once per frame
        for name, g in self.skinned.items():
            v, n = posed[id(g.body)]
            out[name] = (v[g.vertex_ids], n[g.vertex_ids])
        return out


class SceneUpdater:
    """Writes a frame's state into a loaded Mitsuba scene (never rebuilds it)."""

    def __init__(self, scene, groups: dict[str, MovingGroup]):
        import drjit as dr
        import mitsuba as mi

        self.mi, self.dr = mi, dr
        self.params = mi.traverse(scene)
        self.groups = list(groups)
        self._camera_key = "camera.to_world"
        self._scalar = mi.variant().startswith("scalar")
        # a flat float buffer: mi.Float is one number in scalar_rgb, where buffers are ArrayXf
        self._buffer = mi.Float if not self._scalar else dr.scalar.ArrayXf
        self._last: dict[str, object] = {}

    def apply(self, posed: dict[str, tuple[np.ndarray, np.ndarray]], camera: np.ndarray | None,
              fov: float | None = None, focus_distance: float | None = None,
              lights: dict[str, tuple[np.ndarray, float]] | None = None) -> None:
        """posed: {group: (vertices, normals)}; camera: (4, 4) to_world; fov: degrees (x); focus_distance:
        metres (thin lens only); lights: {emitter id: (rgb intensity, sampling weight)}."""
        mi = self.mi
        p = self.params
        buffer = self._buffer
        for name, (v, n) in posed.items():
            p[f"{name}.vertex_positions"] = buffer(v.ravel())
            p[f"{name}.vertex_normals"] = buffer(n.ravel())
        if camera is not None:
            p[self._camera_key] = mi.Transform4f(camera.astype(np.float64).tolist()) if \
                not self._scalar else mi.ScalarTransform4f(camera.tolist())
        if fov is not None:
            self._scalar_write("camera.x_fov", float(fov))
        if focus_distance is not None and "camera.focus_distance" in p:
            self._scalar_write("camera.focus_distance", float(focus_distance))
        for name, (rgb, weight) in (lights or {}).items():
            key = f"{name}.intensity.value"
            value = tuple(float(c) for c in rgb)
            if self._last.get(key) != value:
                p[key] = mi.Color3f(*value) if self._scalar else self.dr.opaque(mi.Color3f, value)
                self._last[key] = value
            wkey = f"{name}.sampling_weight"
            if wkey in p and self._last.get(wkey) != weight:
                p[wkey] = float(weight)
                self._last[wkey] = float(weight)
        p.update()

    def _scalar_write(self, key: str, value: float) -> None:
        if self._last.get(key) == value:
            return
        self.params[key] = value if self._scalar else self.dr.opaque(self.mi.Float, value)
        self._last[key] = value


def interpolate_motion(motion: Motion, times: np.ndarray) -> Motion:
    """The Motion's joint and part transforms at other ``times`` (T,) inside its frame range: rotations
    by quaternion slerp, translations linearly between the neighbouring frames (clamped at the ends).
    A fallback for sub-frame times when the Performance is not at hand; sites are interpolated linearly."""
    ft = np.asarray(motion.frame_times, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    if len(ft) == 1:
        j = np.zeros(len(times), int)
        return Motion(times, motion.joint_names, motion.joint_world[j], motion.part_names,
                      motion.part_world[j], motion.site_names, motion.site_world[j], motion.events)
    j = np.clip(np.searchsorted(ft, times, side="right") - 1, 0, len(ft) - 2)
    u = np.clip((times - ft[j]) / (ft[j + 1] - ft[j]), 0.0, 1.0)

    def lerp_world(world: np.ndarray) -> np.ndarray:
        a, b = world[j].astype(np.float64), world[j + 1].astype(np.float64)
        out = a.copy()
        uu = u[:, None, None]
        out[..., :3, 3] = (1 - uu) * a[..., :3, 3] + uu * b[..., :3, 3]
        out[..., :3, :3] = _slerp_rotations(a[..., :3, :3], b[..., :3, :3], u)
        return out.astype(np.float32)

    site = (1 - u[:, None, None]) * motion.site_world[j] + u[:, None, None] * motion.site_world[j + 1]
    return Motion(times, motion.joint_names, lerp_world(motion.joint_world), motion.part_names,
                  lerp_world(motion.part_world), motion.site_names, site.astype(np.float32), motion.events)


def _slerp_rotations(ra: np.ndarray, rb: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(T, N, 3, 3) rotations between ra and rb at fractions u (T,)."""
    from scipy.spatial.transform import Rotation

    shape = ra.shape[:-2]
    qa = Rotation.from_matrix(ra.reshape(-1, 3, 3)).as_quat().reshape(*shape, 4)
    qb = Rotation.from_matrix(rb.reshape(-1, 3, 3)).as_quat().reshape(*shape, 4)
    dot = np.sum(qa * qb, axis=-1, keepdims=True)
    qb = np.where(dot < 0, -qb, qb)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    uu = u.reshape((-1,) + (1,) * (qa.ndim - 1))
    small = theta < 1e-5
    s = np.sin(theta)
    wa = np.where(small, 1 - uu, np.sin((1 - uu) * theta) / np.where(small, 1.0, s))
    wb = np.where(small, uu, np.sin(uu * theta) / np.where(small, 1.0, s))
    q = wa * qa + wb * qb
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(*shape, 3, 3)
