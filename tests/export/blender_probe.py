"""Run by Blender's Python (the bpy venv, ``.ci/ensure-blender``), not by pytest: import an export the way a
user would (Blender's own glTF, BVH and USD importers with their default axes) and report where named
objects and bones are at given times.

    python blender_probe.py FORMAT FILE FPS QUERY.json OUT.json

QUERY: {"times": [s…], "objects": [name…], "bone_tails": [[armature, bone]…], "meshes": prefix}; OUT:
the scene's frame rate and range, the imported objects' names, and per time the objects' ``matrix_world``
(4×4, Blender's Z-up world), the bones' posed tails (world) and the deformed world vertices of the mesh
objects named ``prefix…``.
"""

import json
import math
import sys

import bpy


def _import(fmt: str, path: str, fps: float) -> float:
    """Import ``path``; the scene's frame rate right after the importer ran. glTF and USD scenes are
    then set to ``fps`` (glTF has no frame rate; Blender's USD importer keeps the scene's)."""
    scene = bpy.context.scene
    if fmt == "gltf":          # glTF has no frame rate: the scene's turns its seconds into frames
        scene.render.fps, scene.render.fps_base = int(round(fps)), round(fps) / fps
        bpy.ops.import_scene.gltf(filepath=path)
    elif fmt == "bvh":
        bpy.ops.import_anim.bvh(filepath=path, global_scale=1.0, frame_start=1, use_fps_scale=False,
                                update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE")
    elif fmt == "usd":         # one time code per frame
        bpy.ops.wm.usd_import(filepath=path, set_frame_range=True)
    else:
        raise SystemExit(f"unknown format {fmt}")
    after = scene.render.fps / scene.render.fps_base
    scene.render.fps, scene.render.fps_base = int(round(fps)), round(fps) / fps
    return after


def _frame_range() -> tuple[float, float]:
    """The first and last key over every action (frames)."""
    lo, hi = math.inf, -math.inf
    for action in bpy.data.actions:
        a, b = action.frame_range
        lo, hi = min(lo, a), max(hi, b)
    return lo, hi


def _evaluated_vertices(prefix: str) -> list:
    """The world vertices (V, 3) of every mesh object whose name starts with ``prefix``, as deformed now
    (the armature's skin applied), concatenated."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    out = []
    for obj in bpy.data.objects:
        if obj.type == "MESH" and obj.name.startswith(prefix):
            ev = obj.evaluated_get(depsgraph)
            m = ev.matrix_world
            out += [list(m @ v.co) for v in ev.data.vertices]
    return out


def main() -> None:
    fmt, path, fps, query, out = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5]
    with open(query) as f:
        q = json.load(f)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    imported_fps = _import(fmt, path, fps)
    scene = bpy.context.scene
    first, last = _frame_range()
    report = {"fps": imported_fps, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
              "key_first": first, "key_last": last, "objects": sorted(o.name for o in bpy.data.objects),
              "cameras": sorted(o.name for o in bpy.data.objects if o.type == "CAMERA"),
              "lights": sorted(o.name for o in bpy.data.objects if o.type == "LIGHT"),
              "images": sorted([im.name, list(im.size)] for im in bpy.data.images if im.size[0] > 0),
              "samples": []}
    start = first if fmt == "bvh" else 0.0   # Blender's BVH importer puts frame 0 of the file at frame 1
    for t in q["times"]:
        frame = start + t * fps
        whole = math.floor(frame)
        scene.frame_set(whole, subframe=frame - whole)
        sample = {"time": t, "objects": {}, "bone_tails": []}
        for name in q.get("objects", []):
            obj = bpy.data.objects.get(name)
            sample["objects"][name] = None if obj is None else [list(r) for r in obj.matrix_world]
        if q.get("meshes"):
            sample["meshes"] = _evaluated_vertices(q["meshes"])
        for arm_name, bone in q.get("bone_tails", []):
            arm = bpy.data.objects[arm_name]
            sample["bone_tails"].append(list(arm.matrix_world @ arm.pose.bones[bone].tail))
        report["samples"].append(sample)
    with open(out, "w") as f:
        json.dump(report, f)


main()
