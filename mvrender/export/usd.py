"""An ExportScene as USD (usd-core's ``pxr``): ``.usda`` (text), ``.usd`` / ``.usdc`` (binary crate).

The stage is Y-up in metres (``metersPerUnit`` 1) with one time code per frame (``timeCodesPerSecond``
= the export's fps; an event between frames has a fractional time code). Under ``/performance``:

- ``Looks/<material>``: UsdPreviewSurface materials (diffuseColor, metallic, roughness; a transmissive
  head gets ``opacity`` 1 - transmission: UsdPreviewSurface has no transmission); a base colour texture
  is a UsdUVTexture of a PNG in ``<stem>.textures/`` beside the file, read at the meshes' ``st``;
- a prim per node, named as ours with ``.`` and ``~`` written ``_``: Xforms with a time-sampled
  ``xformOp:transform``, their meshes as child Mesh prims (one per material);
- the human as a SkelRoot: a Skeleton of our joints and skin bones (bind and rest transforms), a
  SkelAnimation of their local translations and rotations, its meshes bound with four influences each;
- cameras (UsdGeom.Camera, a 36 mm wide aperture and the focal length of our fov), area lights as
  UsdLux RectLights, spots as SphereLights shaped into cones (UsdLux.ShapingAPI);
- the audio beside the file as a UsdMedia.SpatialAudio prim (non-spatial), when there is one.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from mvrender.errors import MvrenderError
from mvrender.export.scene_data import ExportScene, Node, Primitive, matrix_of
from mvrender.fsio import atomic_path

ROOT = "/performance"
APERTURE_MM = 36.0


def check_usd() -> None:
    """MvrenderError when usd-core is not installed (before anything is computed or written)."""
    _pxr()


def _pxr():
    try:
        from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdMedia, UsdShade, UsdSkel, Vt
    except ImportError:
        raise MvrenderError("USD export needs usd-core: pip install 'mvrender[export]'",
                            field="-o") from None
    return Gf, Sdf, Usd, UsdGeom, UsdLux, UsdMedia, UsdShade, UsdSkel, Vt


def prim_name(name: str) -> str:
    """A valid USD prim name for one of ours (``elbow.R~twist0.25`` → ``elbow_R_twist0_25``)."""
    s = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
    return s if s and not s[0].isdigit() else f"_{s}"


def _matrix(Gf, m: np.ndarray):
    """Our column-vector (4, 4) as a Gf.Matrix4d (row vectors: the transpose)."""
    return Gf.Matrix4d(np.asarray(m, dtype=np.float64).T.tolist())


class _Writer:
    def __init__(self, scene: ExportScene, stage, audio: str | None, textures: dict[str, str] | None = None):
        (self.Gf, self.Sdf, self.Usd, self.UsdGeom, self.UsdLux, self.UsdMedia, self.UsdShade, self.UsdSkel,
         self.Vt) = _pxr()
        self.scene, self.stage, self.audio = scene, stage, audio
        self.textures = textures or {}        # material → its base colour image, relative to the stage
        self.paths: dict[int, str] = {}
        self.skeleton_nodes = self._skeleton_nodes()

    def _skeleton_nodes(self) -> set[int]:
        """The nodes a skin's Skeleton holds (its root's subtree), written as joints, not as prims."""
        out: set[int] = set()
        for skin in self.scene.skins:
            out |= set(skin.bind_world)
        return out

    def write(self) -> None:
        s, sc = self.stage, self.scene
        self.UsdGeom.SetStageUpAxis(s, self.UsdGeom.Tokens.y)
        self.UsdGeom.SetStageMetersPerUnit(s, 1.0)
        s.SetTimeCodesPerSecond(sc.fps)
        s.SetFramesPerSecond(sc.fps)
        s.SetStartTimeCode(0)
        s.SetEndTimeCode(max(sc.frame_count - 1, 0))
        root = self.UsdGeom.Xform.Define(s, ROOT)
        s.SetDefaultPrim(root.GetPrim())
        root.GetPrim().SetCustomDataByKey("mvrender", {k: v for k, v in sc.extras.items() if k != "events"})
        self.materials = {name: self._material(name) for name in sc.materials}
        tracks = {tr.node: tr for tr in sc.tracks}
        for i, node in enumerate(sc.nodes):
            if i in self.skeleton_nodes or node.skin is not None:    # in a skin's SkelRoot
                continue
            parent = self.paths.get(node.parent, ROOT) if node.parent is not None else ROOT
            self.paths[i] = self._unique(f"{parent}/{prim_name(node.name)}")
            self._node(i, node, tracks.get(i))
        for skin_index, skin in enumerate(sc.skins):
            self._skin(skin_index, skin, tracks)
        if self.audio is not None:
            a = self.UsdMedia.SpatialAudio.Define(s, f"{ROOT}/audio")
            a.CreateFilePathAttr(self.Sdf.AssetPath(self.audio))
            a.CreateAuralModeAttr(self.UsdMedia.Tokens.nonSpatial)
            a.CreateStartTimeAttr(self.Sdf.TimeCode(0))

    def _unique(self, path: str) -> str:
        out, k = path, 1
        while self.stage.GetPrimAtPath(out):
            out, k = f"{path}_{k}", k + 1
        return out

    def _material(self, name: str):
        m = self.scene.materials[name]
        path = f"{ROOT}/Looks/{prim_name(name)}"
        mat = self.UsdShade.Material.Define(self.stage, path)
        shader = self.UsdShade.Shader.Define(self.stage, f"{path}/surface")
        shader.CreateIdAttr("UsdPreviewSurface")
        f3, f1 = self.Sdf.ValueTypeNames.Color3f, self.Sdf.ValueTypeNames.Float
        diffuse = shader.CreateInput("diffuseColor", f3)
        diffuse.Set(self.Gf.Vec3f(*m.base_color))
        if name in self.textures:
            diffuse.ConnectToSource(self._texture(path, self.textures[name]).ConnectableAPI(), "rgb")
        shader.CreateInput("metallic", f1).Set(float(m.metallic))
        shader.CreateInput("roughness", f1).Set(float(m.roughness))
        if m.transmission > 0:
            shader.CreateInput("opacity", f1).Set(float(1.0 - m.transmission))
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        return mat

    def _texture(self, path: str, file: str):
        """A UsdUVTexture of ``file`` (an sRGB PNG, repeating) read at the mesh's ``st`` primvar."""
        Sdf, UsdShade = self.Sdf, self.UsdShade
        reader = UsdShade.Shader.Define(self.stage, f"{path}/st")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
        reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        tex = UsdShade.Shader.Define(self.stage, f"{path}/base_colour")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
        for wrap in ("wrapS", "wrapT"):
            tex.CreateInput(wrap, Sdf.ValueTypeNames.Token).Set("repeat")
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        return tex

    def _node(self, i: int, node: Node, track) -> None:
        sc, path = self.scene, self.paths[i]
        if node.camera is not None:
            prim = self._camera(path, sc.cameras[node.camera])
        elif node.light is not None:
            prim = self._light(path, sc.lights[node.light], node.extras)
        else:
            prim = self.UsdGeom.Xform.Define(self.stage, path)
        op = prim.AddTransformOp()
        if track is None:
            op.Set(_matrix(self.Gf, node.matrix))
        else:
            for t, tr, q in zip(track.times, track.translation, track.rotation):
                op.Set(_matrix(self.Gf, matrix_of(tr, q)), self.Usd.TimeCode(float(t) * sc.fps))
        if node.extras:
            prim.GetPrim().SetCustomDataByKey("mvrender", _plain(node.extras))
        if node.mesh is not None and node.skin is None:
            mesh = sc.meshes[node.mesh]
            for k, p in enumerate(mesh.primitives):
                self._mesh(f"{path}/{prim_name(mesh.name)}_{k}", p)

    def _mesh(self, path: str, p: Primitive):
        mesh = self.UsdGeom.Mesh.Define(self.stage, path)
        mesh.CreatePointsAttr(self.Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(p.positions, np.float32)))
        mesh.CreateFaceVertexCountsAttr(self.Vt.IntArray.FromNumpy(np.full(len(p.faces), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(self.Vt.IntArray.FromNumpy(p.faces.reshape(-1).astype(np.int32)))
        mesh.CreateNormalsAttr(self.Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(p.normals, np.float32)))
        mesh.SetNormalsInterpolation(self.UsdGeom.Tokens.vertex)
        mesh.CreateSubdivisionSchemeAttr(self.UsdGeom.Tokens.none)
        mesh.CreateDoubleSidedAttr(True)
        if p.uv is not None and p.material in self.textures:     # USD's st has (0, 0) at the bottom left
            st = np.ascontiguousarray(np.column_stack([p.uv[:, 0], 1.0 - p.uv[:, 1]]), np.float32)
            self.UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
                "st", self.Sdf.ValueTypeNames.TexCoord2fArray, self.UsdGeom.Tokens.vertex).Set(
                self.Vt.Vec2fArray.FromNumpy(st))
        lo, hi = p.positions.min(axis=0), p.positions.max(axis=0)
        mesh.CreateExtentAttr(self.Vt.Vec3fArray([self.Gf.Vec3f(*map(float, lo)),
                                                  self.Gf.Vec3f(*map(float, hi))]))
        self.UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(self.materials[p.material])
        return mesh

    def _skin(self, index: int, skin, tracks) -> None:
        """A SkelRoot with the Skeleton (every node of the skin's skeleton, parents first), its
        SkelAnimation and the skinned meshes bound to it."""
        Gf, Vt, UsdSkel, sc = self.Gf, self.Vt, self.UsdSkel, self.scene
        nodes = sorted(skin.bind_world)                 # nodes are added parents first
        tokens: dict[int, str] = {}
        for n in nodes:
            parent = sc.nodes[n].parent
            name = prim_name(sc.nodes[n].name)
            tokens[n] = f"{tokens[parent]}/{name}" if parent in tokens else name
        path = self._unique(f"{ROOT}/{prim_name(skin.name)}")
        UsdSkel.Root.Define(self.stage, path)
        skel = UsdSkel.Skeleton.Define(self.stage, f"{path}/skeleton")
        joints = [tokens[n] for n in nodes]
        skel.CreateJointsAttr(joints)
        bind = {n: skin.bind_world[n] for n in nodes}
        rest = [bind[n] if sc.nodes[n].parent not in bind
                else np.linalg.inv(bind[sc.nodes[n].parent]) @ bind[n] for n in nodes]
        skel.CreateBindTransformsAttr(Vt.Matrix4dArray([_matrix(Gf, bind[n]) for n in nodes]))
        skel.CreateRestTransformsAttr(Vt.Matrix4dArray([_matrix(Gf, m) for m in rest]))
        anim = UsdSkel.Animation.Define(self.stage, f"{path}/animation")
        anim.CreateJointsAttr(joints)
        rows = [tracks[n] for n in nodes]
        tr_attr, rot_attr = anim.CreateTranslationsAttr(), anim.CreateRotationsAttr()
        anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * len(nodes)))
        for k, t in enumerate(rows[0].times):
            code = self.Usd.TimeCode(float(t) * sc.fps)
            moves = np.stack([r.translation[k] for r in rows]).astype(np.float32)
            tr_attr.Set(Vt.Vec3fArray.FromNumpy(moves), code)
            rot_attr.Set(Vt.QuatfArray([Gf.Quatf(float(q[3]), float(q[0]), float(q[1]), float(q[2]))
                                        for q in (r.rotation[k] for r in rows)]), code)
        UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
        order = np.array([nodes.index(n) for n in skin.joints], dtype=np.int32)    # skin joint → Skeleton
        owner = next(n for n in sc.nodes if n.skin == index)
        mesh = sc.meshes[owner.mesh]
        for k, p in enumerate(mesh.primitives):
            m = self._mesh(f"{path}/{prim_name(mesh.name)}_{k}", p)
            binding = UsdSkel.BindingAPI.Apply(m.GetPrim())
            binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
            w = p.weights.astype(np.float32)
            binding.CreateJointIndicesPrimvar(False, 4).Set(Vt.IntArray.FromNumpy(
                np.where(w > 0, order[p.joints.astype(np.int64)], 0).reshape(-1).astype(np.int32)))
            binding.CreateJointWeightsPrimvar(False, 4).Set(Vt.FloatArray.FromNumpy(
                (w / w.sum(axis=1, keepdims=True)).reshape(-1)))
            binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))

    def _camera(self, path: str, cam):
        c = self.UsdGeom.Camera.Define(self.stage, path)
        xfov = 2.0 * math.atan(math.tan(cam.yfov / 2.0) * cam.aspect)
        c.CreateHorizontalApertureAttr(APERTURE_MM)
        c.CreateVerticalApertureAttr(APERTURE_MM / cam.aspect)
        c.CreateFocalLengthAttr(APERTURE_MM / 2.0 / math.tan(xfov / 2.0))
        c.CreateClippingRangeAttr(self.Gf.Vec2f(cam.znear, cam.zfar))
        return c

    def _light(self, path: str, light, extras: dict):
        colour = self.Gf.Vec3f(*light.color)
        if extras.get("kind") == "area":
            rl = self.UsdLux.RectLight.Define(self.stage, path)
            w, h = extras["size"]
            rl.CreateWidthAttr(float(w))
            rl.CreateHeightAttr(float(h))
            rad = np.asarray(extras["radiance"], dtype=np.float64)
            rl.CreateIntensityAttr(float(rad.max()))
            rl.CreateColorAttr(self.Gf.Vec3f(*(rad / max(rad.max(), 1e-12)).tolist()))
            return rl
        sl = self.UsdLux.SphereLight.Define(self.stage, path)
        sl.CreateTreatAsPointAttr(True)
        sl.CreateRadiusAttr(0.0)
        sl.CreateIntensityAttr(float(light.intensity / 683.0))     # W/sr on the axis
        sl.CreateColorAttr(colour)
        shaping = self.UsdLux.ShapingAPI.Apply(sl.GetPrim())
        shaping.CreateShapingConeAngleAttr(float(math.degrees(light.outer_cone)))
        shaping.CreateShapingConeSoftnessAttr(float(1.0 - light.inner_cone / max(light.outer_cone, 1e-9)))
        return sl


def _plain(d: dict) -> dict:
    """``d`` with values USD's custom data takes (numbers, strings, lists of numbers)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, (list, tuple)):
            v = [float(x) for x in np.asarray(v, dtype=np.float64).reshape(-1)]
        elif isinstance(v, (np.floating, np.integer)):
            v = float(v)
        out[k] = v
    return out


def write_usd(scene: ExportScene, output: Path, audio: str | None = None) -> Path:
    """``output`` (.usda, .usd or .usdc), written atomically; ``audio``: the audio file's name beside it.
    The materials' base colour images go into the folder ``<output's stem>.textures`` beside it as sRGB
    PNGs, written whole before the stage is, and replaced as a whole."""
    _pxr()
    from pxr import Usd

    output = Path(output)
    folder = output.with_name(f"{output.stem}.textures")
    images = {name: m.texture for name, m in scene.materials.items() if m.texture is not None}
    textures = {name: f"{folder.name}/{prim_name(name)}.png" for name in images}
    with atomic_path(output) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        _Writer(scene, stage, audio, textures).write()
        stage.GetRootLayer().Save()
        del stage
        if images:
            _write_textures(images, folder)
    return output


def _write_textures(images: dict[str, np.ndarray], folder: Path) -> None:
    """Each linear RGB image (H, W, 3) as ``folder/<material>.png`` (sRGB): into a temp folder beside
    ``folder``, which then takes its place."""
    import shutil
    import tempfile

    from PIL import Image

    from mvrender.scene.textures import srgb

    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".part", dir=folder.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)                 # a folder as any other (mkdtemp makes it private)
        for name, image in images.items():
            Image.fromarray(srgb(image)).save(tmp / f"{prim_name(name)}.png", format="PNG")
        if folder.is_dir():
            shutil.rmtree(folder)
        tmp.rename(folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
