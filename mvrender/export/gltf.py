"""An ExportScene as glTF 2.0 (pygltflib): ``.glb`` (binary) or ``.gltf`` (JSON, its buffer embedded as a
data URI, so one file holds everything).

Each mesh is a glTF mesh with a primitive per material (metallic-roughness, a base colour texture as an
embedded PNG where ours has one, KHR_materials_transmission for clear heads); every node keeps a name
ours uses (joints ``elbow.R``, parts ``stick.R``,
``cymbal.crash``, cameras ``camera.<shot>.<rig>``, lights ``light.<name>``); the human is a skinned mesh
whose joints are our joints and skin bones; one animation ("performance") holds a linear track of
translations and rotations for every moving node. Lights use KHR_lights_punctual. The song's facts (fps,
length, events, environment radiance) are in the scene's ``extras``.
"""

from __future__ import annotations

import base64
from pathlib import Path

import numpy as np
import pygltflib as g

from mvrender.export.scene_data import ExportScene, Primitive, trs
from mvrender.fsio import atomic_path

FLOAT, UINT16, UINT32 = 5126, 5123, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Blob:
    """The binary buffer being filled and the accessors that view it."""

    def __init__(self, doc: g.GLTF2):
        self.doc, self.data = doc, bytearray()

    def view(self, data: bytes) -> int:
        """A buffer view of raw bytes (an image), 4-aligned."""
        self.data += b"\0" * (-len(self.data) % 4)
        self.doc.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(data)))
        self.data += data
        return len(self.doc.bufferViews) - 1

    def accessor(self, array: np.ndarray, kind: str, component: int, target: int | None = None,
                 bounds: bool = False) -> int:
        """An accessor (and its buffer view) over ``array`` (N, …), written into the buffer 4-aligned."""
        dtype = {FLOAT: np.float32, UINT16: np.uint16, UINT32: np.uint32}[component]
        a = np.ascontiguousarray(array, dtype=dtype)
        self.data += b"\0" * (-len(self.data) % 4)
        view = g.BufferView(buffer=0, byteOffset=len(self.data), byteLength=a.nbytes, target=target)
        self.data += a.tobytes()
        self.doc.bufferViews.append(view)
        rows = a.reshape(len(a), -1)
        acc = g.Accessor(bufferView=len(self.doc.bufferViews) - 1, componentType=component, count=len(a),
                         type=kind)
        if bounds:
            acc.min, acc.max = rows.min(axis=0).tolist(), rows.max(axis=0).tolist()
        self.doc.accessors.append(acc)
        return len(self.doc.accessors) - 1


def unit_normals(n: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit normals (a zero normal becomes +Y: the validator refuses non-unit ones)."""
    n = np.asarray(n, dtype=np.float64)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.where(length > 1e-8, n / np.maximum(length, 1e-12), np.array([0.0, 1.0, 0.0]))
    return out.astype(np.float32)


def document(scene: ExportScene) -> tuple[g.GLTF2, bytes]:
    """The glTF document of ``scene`` and its binary buffer."""
    doc = g.GLTF2(asset=g.Asset(version="2.0", generator="mvrender export"))
    blob = _Blob(doc)
    names = list(scene.materials)
    used = {"KHR_lights_punctual"} if scene.lights else set()
    for name, m in scene.materials.items():
        pbr = g.PbrMetallicRoughness(baseColorFactor=[*m.base_color, 1.0], metallicFactor=m.metallic,
                                     roughnessFactor=m.roughness)
        if m.texture is not None:
            pbr.baseColorFactor = [1.0, 1.0, 1.0, 1.0]
            pbr.baseColorTexture = g.TextureInfo(index=_texture(doc, blob, m.texture))
        mat = g.Material(name=name, pbrMetallicRoughness=pbr, doubleSided=True)
        if m.transmission > 0:
            mat.extensions = {"KHR_materials_transmission": {"transmissionFactor": m.transmission}}
            used.add("KHR_materials_transmission")
        doc.materials.append(mat)
    for mesh in scene.meshes:
        doc.meshes.append(g.Mesh(name=mesh.name, primitives=[
            _primitive(blob, p, names.index(p.material), scene.materials[p.material].texture is not None)
            for p in mesh.primitives]))
    _nodes(doc, scene)
    for skin in scene.skins:
        doc.skins.append(g.Skin(name=skin.name, joints=skin.joints, skeleton=skin.root,
                                inverseBindMatrices=blob.accessor(
                                    np.swapaxes(skin.inverse_bind, 1, 2).reshape(-1, 16), "MAT4", FLOAT)))
    for cam in scene.cameras:
        doc.cameras.append(g.Camera(name=cam.name, type="perspective", extras=cam.extras,
                                    perspective=g.Perspective(aspectRatio=cam.aspect, yfov=cam.yfov,
                                                              znear=cam.znear, zfar=cam.zfar)))
    if scene.lights:
        doc.extensions = {"KHR_lights_punctual": {"lights": [
            {"name": li.name, "type": "spot", "color": list(li.color), "intensity": li.intensity,
             "spot": {"innerConeAngle": li.inner_cone, "outerConeAngle": li.outer_cone}}
            for li in scene.lights]}}
    _animation(doc, blob, scene)
    doc.extensionsUsed = sorted(used)
    doc.scenes = [g.Scene(name="performance", extras=scene.extras,
                          nodes=[i for i, n in enumerate(scene.nodes) if n.parent is None])]
    doc.scene = 0
    data = bytes(blob.data) + b"\0" * (-len(blob.data) % 4)
    doc.buffers = [g.Buffer(byteLength=len(data))]
    return doc, data


def _texture(doc: g.GLTF2, blob: _Blob, linear: np.ndarray) -> int:
    """A texture (an sRGB PNG in the buffer, repeating, mipmapped) of a linear RGB image (H, W, 3)."""
    import io

    from PIL import Image

    from mvrender.scene.textures import srgb

    png = io.BytesIO()
    Image.fromarray(srgb(linear)).save(png, format="PNG", optimize=False)
    view = blob.view(png.getvalue())
    doc.images.append(g.Image(bufferView=view, mimeType="image/png"))
    if not doc.samplers:
        doc.samplers.append(g.Sampler(magFilter=9729, minFilter=9987, wrapS=10497, wrapT=10497))
    doc.textures.append(g.Texture(source=len(doc.images) - 1, sampler=0))
    return len(doc.textures) - 1


def _primitive(blob: _Blob, p: Primitive, material: int, textured: bool) -> g.Primitive:
    """A primitive; its texture coordinates only where its material has a texture."""
    attrs = g.Attributes(POSITION=blob.accessor(p.positions, "VEC3", FLOAT, ARRAY_BUFFER, bounds=True),
                         NORMAL=blob.accessor(unit_normals(p.normals), "VEC3", FLOAT, ARRAY_BUFFER))
    if p.uv is not None and textured:
        attrs.TEXCOORD_0 = blob.accessor(p.uv, "VEC2", FLOAT, ARRAY_BUFFER)
    if p.joints is not None:
        w = p.weights.astype(np.float64)
        attrs.JOINTS_0 = blob.accessor(np.where(w > 0, p.joints, 0), "VEC4", UINT16, ARRAY_BUFFER)
        attrs.WEIGHTS_0 = blob.accessor(w / w.sum(axis=1, keepdims=True), "VEC4", FLOAT, ARRAY_BUFFER)
    return g.Primitive(attributes=attrs, indices=blob.accessor(p.faces.reshape(-1), "SCALAR", UINT32,
                                                               ELEMENT_ARRAY_BUFFER, bounds=True),
                       material=material)


def _nodes(doc: g.GLTF2, scene: ExportScene) -> None:
    for i, n in enumerate(scene.nodes):
        t, q = trs(n.matrix[None])
        node = g.Node(name=n.name, translation=t[0].tolist(), rotation=q[0].tolist(), mesh=n.mesh,
                      camera=n.camera, skin=n.skin, extras=n.extras,
                      children=[k for k, c in enumerate(scene.nodes) if c.parent == i])
        if n.light is not None:
            node.extensions = {"KHR_lights_punctual": {"light": n.light}}
        doc.nodes.append(node)


def _animation(doc: g.GLTF2, blob: _Blob, scene: ExportScene) -> None:
    """One animation, a sampler pair (translation, rotation) per track; tracks with the same times share
    their input accessor."""
    anim = g.Animation(name="performance")
    inputs: dict[bytes, int] = {}
    for tr in scene.tracks:
        key = np.asarray(tr.times, dtype=np.float32).tobytes()
        if key not in inputs:
            inputs[key] = blob.accessor(tr.times, "SCALAR", FLOAT, bounds=True)
        for path, values, kind in (("translation", tr.translation, "VEC3"),
                                   ("rotation", tr.rotation, "VEC4")):
            out = values.astype(np.float64)
            if path == "rotation":
                out = out / np.linalg.norm(out, axis=1, keepdims=True)
            anim.samplers.append(g.AnimationSampler(input=inputs[key], output=blob.accessor(out, kind, FLOAT),
                                                    interpolation="LINEAR"))
            anim.channels.append(g.AnimationChannel(sampler=len(anim.samplers) - 1,
                                                    target=g.AnimationChannelTarget(node=tr.node, path=path)))
    if anim.channels:
        doc.animations.append(anim)


def write_gltf(scene: ExportScene, output: Path) -> Path:
    """``output`` (.glb or .gltf), written atomically."""
    doc, data = document(scene)
    output = Path(output)
    with atomic_path(output) as tmp:
        if output.suffix.lower() == ".glb":
            doc.set_binary_blob(data)
            doc.save_binary(str(tmp))
        else:
            doc.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
            doc.save_json(str(tmp))
    return output
