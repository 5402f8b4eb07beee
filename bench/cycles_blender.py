"""Blender's half of bench/cycles.py, run by Blender's Python (the bpy venv, .ci/ensure-blender):

    python bench/cycles_blender.py JOB.json

JOB: {"file": export.glb, "time_s", "fps", "xfov_deg", "camera": node name, "width", "height",
"max_bounces", "threads", "seed", "renders": [{"spp", "denoise", "out"}…], "report": out.json}.

Imports the glTF export with Blender's importer, puts the stage back as the formats cannot say it (the
area lights from the lights' ``extras``: size and radiance; spot powers from their W/sr; the constant
environment as the world's colour), sets the frame and the camera's horizontal fov, then renders each
job with Cycles on the CPU (fixed seed, no adaptive sampling, OIDN on the colour alone when ``denoise``)
to a linear EXR and reports the wall time and the process's CPU time of each render.
"""

import json
import math
import os
import sys
import time

# this folder holds bench/cycles.py: off the path, or Blender's own "cycles" add-on would import it
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import bpy  # noqa: E402


def stage_lights() -> None:
    """Our lights as Cycles sees them: an area light of the panel's size and radiance (power = radiance ×
    π × area); a spot's power 4π × its axis intensity (W/sr)."""
    for obj in [o for o in bpy.data.objects if o.type == "LIGHT"]:
        kind = obj.get("kind")
        light = obj.data
        if kind == "area":
            sx, sy = obj["size"]
            rad = list(obj["radiance"])
            peak = max(rad) or 1.0
            area = bpy.data.lights.new(obj.name + ".area", type="AREA")
            area.shape, area.size, area.size_y = "RECTANGLE", sx, sy
            area.energy = peak * math.pi * sx * sy
            area.color = [c / peak for c in rad]
            obj.data = area
        elif kind == "spot":
            rgb = list(obj["intensity_w_sr"])
            peak = max(rgb) or 1.0
            light.energy = 4.0 * math.pi * peak
            light.color = [c / peak for c in rgb]
        for attr in ("use_soft_falloff",):       # Cycles' soft falloff is not Mitsuba's point light
            if hasattr(obj.data, attr):
                setattr(obj.data, attr, False)
        obj.data.use_shadow = True


def world(radiance: float) -> None:
    w = bpy.data.worlds.new("environment")
    w.use_nodes = True
    bg = w.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (radiance, radiance, radiance, 1.0)
    bg.inputs["Strength"].default_value = 1.0
    bpy.context.scene.world = w


def setup(job: dict) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    fps = job["fps"]
    scene.render.fps, scene.render.fps_base = int(round(fps)), round(fps) / fps
    bpy.ops.import_scene.gltf(filepath=job["file"])
    stage_lights()
    world(float(scene.get("environment", 0.0)))
    cam = bpy.data.objects[job["camera"]]
    cam.data.sensor_fit, cam.data.lens_unit = "HORIZONTAL", "FOV"
    cam.data.angle = math.radians(job["xfov_deg"])
    scene.camera = cam
    frame = job["time_s"] * fps
    scene.frame_set(int(math.floor(frame)), subframe=frame - math.floor(frame))
    r, c = scene.render, scene.cycles
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = job["width"], job["height"], 100
    r.threads_mode, r.threads = "FIXED", job["threads"]
    r.use_motion_blur = False
    r.image_settings.file_format, r.image_settings.color_depth = "OPEN_EXR", "32"
    r.image_settings.color_mode = "RGB"
    scene.view_settings.view_transform = "Standard"
    c.device = "CPU"
    c.use_adaptive_sampling = False
    c.seed = job["seed"]
    c.max_bounces = job["max_bounces"]
    c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = job["max_bounces"]
    c.denoiser = "OPENIMAGEDENOISE"
    c.denoising_input_passes = "RGB"
    c.denoising_prefilter = "NONE"


def main() -> None:
    with open(sys.argv[1]) as f:
        job = json.load(f)
    setup(job)
    scene = bpy.context.scene
    times, cpu = [], []
    for r in job["renders"]:
        scene.cycles.samples = r["spp"]
        scene.cycles.use_denoising = bool(r["denoise"])
        scene.render.filepath = r["out"]
        t0, c0 = time.perf_counter(), time.process_time()
        bpy.ops.render.render(write_still=True)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        print(f"cycles: {r['spp']} spp{' + OIDN' if r['denoise'] else ''}: {times[-1]:.2f} s", flush=True)
    with open(job["report"], "w") as f:
        json.dump({"times": times, "cpu": cpu, "blender": bpy.app.version_string}, f)


main()
