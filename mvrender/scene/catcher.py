"""Transparent output (``output.alpha``): the stage without its backdrop and rug, and a path tracer whose
camera rays see the floor only as the shadows on it (a shadow catcher).

Mitsuba's film has an alpha channel (``pixel_format = "rgba"``): the share of a pixel's camera rays that
hit a surface. With ``hide_emitters`` the environment and the light panels seen straight on count as
nothing, so only the kit and the drummer are opaque; the environment still lights them.

Mitsuba 3 has no shadow catcher, so ``shadow_catcher`` wraps its ``path`` integrator: a camera ray whose
first hit is the floor (the mesh ``CATCHER_ID``) is not path traced; there the integrator estimates the
direct light reaching the floor from every emitter twice, once ignoring what is in the way (``lit``)
and once counting only what is blocked (``shadowed``), and the floor's shadow is ``shadowed / lit`` of
the pixel. Every other camera ray is path traced in the whole scene, floor included, so the kit and the
drummer keep the light the floor bounces onto them. The frame renderer (video/frames.py) turns the
channels into straight-alpha RGBA.

Channels of a render (after R, G, B, A, premultiplied): ``FLOOR_CHANNELS`` = the share of camera rays
whose first hit is the floor, and the pixel's mean ``lit`` and ``shadowed`` luminance (video/frames.py
``floor_shadow`` for what 2 light samples per floor hit give). Measured on the demo at 640×360, 4 spp, 2
sub-frames, side by side in one process: a transparent frame costs ~0.85× the opaque one with the floor
(``mi.render`` 0.66 s against 0.80 s: the floor's pixels, most of the frame, are not path traced; then
0.21 s against 0.19 s of denoising and tonemapping) and ~0.8× without it.
"""

from __future__ import annotations

from mvrender.scene.shapes import MeshPart, mesh_arrays
from mvrender.scene.stage import Stage, stage_meshes

CATCHER_ID = "shadow_catcher"
FLOOR_CHANNELS = ("catcher.floor", "catcher.lit", "catcher.shadowed")
LIGHT_SAMPLES = 2

_registered: set[str] = set()


def alpha_stage(stage: Stage, floor: bool) -> tuple[Stage, MeshPart | None]:
    """The stage of a transparent frame (no backdrop, no rug, no floor of its own) and the floor that
    catches the shadows (None for ``floor = false``)."""
    part = next((p for p in stage_meshes(stage) if p.name == "stage.floor"), None) if floor else None
    return stage.model_copy(update={"backdrop": None, "rug": None, "floor": None}), part


def catcher_mesh(part: MeshPart):
    """The floor as the Mitsuba mesh ``CATCHER_ID``, with the floor's own material."""
    import mitsuba as mi

    from mvrender.scene.builder import mitsuba_mesh
    from mvrender.scene.materials import MATERIALS

    v, n, f = mesh_arrays(part.mesh)
    return mitsuba_mesh(CATCHER_ID, v, n, f, mi.load_dict(MATERIALS[part.material]))


def alpha_integrator_dict(max_depth: int, floor: bool) -> dict:
    """The integrator of a transparent frame: ``shadow_catcher`` with a floor (registered with Mitsuba
    here, once per variant), else the path tracer with the emitters hidden from the camera."""
    _register()
    return {"type": "shadow_catcher", "max_depth": max_depth, "light_samples": LIGHT_SAMPLES if floor else 0}


def _register() -> None:
    import mitsuba as mi

    if mi.variant() in _registered:
        return
    cls = _catcher_class()
    mi.register_integrator("shadow_catcher", lambda props: cls(props))
    _registered.add(mi.variant())


def _catcher_class():
    """The integrator's class for the current Mitsuba variant."""
    import drjit as dr
    import mitsuba as mi

    class ShadowCatcher(mi.SamplingIntegrator):
        def __init__(self, props):
            super().__init__(props)
            self.n = int(props.get("light_samples", LIGHT_SAMPLES))
            self.path = mi.load_dict({"type": "path", "max_depth": int(props.get("max_depth", 6)),
                                      "hide_emitters": True})

        def aov_names(self):
            return list(FLOOR_CHANNELS)

        def to_string(self):
            return f"ShadowCatcher[light_samples={self.n}, path={self.path}]"

        def sample(self, scene, sampler, ray, medium=None, active=True):
            si = scene.ray_intersect(ray, active)
            # a light panel seen from the camera (either side) is not there: look through it
            through = active & si.is_valid() & si.shape.is_emitter()
            ray = mi.Ray3f(ray)
            ray[through] = si.spawn_ray(ray.d)
            si[through] = scene.ray_intersect(ray, through)
            on_floor = active & si.is_valid() & self._is_floor(scene, si)
            spec, valid, _ = self.path.sample(scene, sampler, ray, medium, active & ~on_floor)
            lit, shadowed = mi.Float(0.0), mi.Float(0.0)
            for _ in range(self.n):
                ds, weight = scene.sample_emitter_direction(si, sampler.next_2d(on_floor), False, on_floor)
                light = dr.select(on_floor & (ds.pdf > 0),
                                  mi.luminance(weight) * dr.maximum(dr.dot(si.n, ds.d), 0.0), 0.0)
                blocked = scene.ray_test(si.spawn_ray_to(ds.p), light > 0)
                lit += light
                shadowed += dr.select(blocked, light, 0.0)
            n = max(self.n, 1)
            return spec, valid, [dr.select(on_floor, 1.0, 0.0), lit / n, shadowed / n]

        @staticmethod
        def _is_floor(scene, si):
            floor = next((s for s in scene.shapes() if s.id() == CATCHER_ID), None)
            if floor is None:
                return mi.Bool(False)
            return si.shape == (mi.ShapePtr(floor) if dr.is_jit_v(mi.Float) else floor)

    return ShadowCatcher
