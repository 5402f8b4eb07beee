"""The studio's data for the page, without a browser: materials read from BSDFs, node matrices in
three.js's order, edits by dotted keys, plain names for saved files."""

from __future__ import annotations

import numpy as np
import pytest

from mvrender.errors import ConfigError, MvrenderError
from mvrender.scene.materials import MATERIALS
from mvrender.studio.saving import SaveRoots
from mvrender.studio.scene_data import Blob, NodeTable, preview_material
from mvrender.studio.session import set_key


def test_preview_materials_follow_the_bsdfs():
    felt = preview_material(MATERIALS["felt"])
    assert felt == {"colour": [0.62, 0.60, 0.56], "metalness": 0.0, "roughness": 1.0}
    bronze = preview_material(MATERIALS["bronze"])
    n, k = 0.24, 3.55                                       # the red channel's complex IOR
    assert bronze["metalness"] == 1.0
    assert bronze["colour"][0] == pytest.approx(((n - 1) ** 2 + k ** 2) / ((n + 1) ** 2 + k ** 2), abs=1e-4)
    assert bronze["roughness"] == pytest.approx(np.sqrt(0.18), abs=1e-6)
    skin = preview_material(MATERIALS["skin"])             # a blend: 35% of the diffuse lobe
    assert skin["colour"][0] == pytest.approx(0.65 * 0.52 + 0.35 * 0.50, abs=1e-4)
    assert skin["metalness"] == 0.0


def test_node_matrices_are_column_major_with_the_skin_bones_after_the_attach_frames():
    nodes = NodeTable(["joint:a", "part:p"], None)
    joint = np.eye(4)[None, None].repeat(2, axis=0)          # (F=2, J=1, 4, 4)
    joint[1, 0, :3, 3] = (1.0, 2.0, 3.0)
    part = np.eye(4)[None, None].repeat(2, axis=0)
    part[:, 0, :3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]   # 90° about +Z
    m = nodes.matrices(joint, ["a"], part, ["p"])
    assert m.shape == (2, 2, 16) and m.dtype == np.float32
    assert m[1, 0, 12:15].tolist() == [1.0, 2.0, 3.0]        # translation in elements 12..14
    assert m[0, 1, 1] == 1.0 and m[0, 1, 4] == -1.0         # column 0 is R[:, 0] = (0, 1, 0)


def test_blob_arrays_are_aligned_little_endian_slices():
    blob = Blob()
    a = blob.add(np.arange(3, dtype=np.uint16), np.uint16)
    b = blob.add(np.array([1.5, -2.0]), np.float32)
    data = blob.bytes()
    assert a == {"offset": 0, "count": 3, "type": "u16"} and b["offset"] == 8
    assert np.frombuffer(data, "<f4", count=2, offset=b["offset"]).tolist() == [1.5, -2.0]


def test_edits_by_dotted_key_reach_into_tables_and_lists():
    data = {"camera": {"fov": 38.0}, "lights": [{"radiance": 7.0}, {"radiance": 2.0}]}
    set_key(data, "camera.fov", 40.0)
    set_key(data, "lights.1.radiance", 3.0)
    set_key(data, "cues.accent.intensity", 50.0)
    assert data["camera"]["fov"] == 40.0 and data["lights"][1]["radiance"] == 3.0
    assert data["cues"] == {"accent": {"intensity": 50.0}}
    with pytest.raises(ConfigError, match=r"camera\.fov\.x: camera\.fov is not a table"):
        set_key(data, "camera.fov.x", 1.0)


@pytest.mark.parametrize("name", ["../evil", "a/b", "..", ".hidden", "", "x" * 80, "a b", "/etc/passwd"])
def test_a_saved_file_needs_a_plain_name(tmp_path, name):
    with pytest.raises(MvrenderError, match="is not a plain file name"):
        SaveRoots(tmp_path).file("configs", name)


def test_a_plain_name_stays_in_its_folder(tmp_path):
    root = tmp_path.resolve()
    assert SaveRoots(tmp_path).file("configs", "my-look.v2") == root / "configs" / "my-look.v2.toml"
    assert SaveRoots(tmp_path).file("scenes", "club.toml") == root / "scenes" / "club.toml"


def test_the_pages_meshes_are_decimated_close_to_the_renderers_with_their_own_skin_weights():
    """The page draws the larger meshes at PAGE_KEEP of their triangles (a software WebGL's frame time
    goes with them); the decimated skin stays on the body's surface and takes the skin weights of the
    original vertex it sits on."""
    import trimesh
    from scipy.spatial import cKDTree

    from mvrender.animation.skeleton import build_skeleton
    from mvrender.scene.human import HumanBody, human_groups
    from mvrender.studio.scene_data import decimated

    skeleton = build_skeleton((0.0, 0.56, 0.35))
    skin = {g.name: g for g in human_groups(skeleton)}["human_skin"]
    body: HumanBody = skin.body
    v, f = body.rest_vertices[skin.vertex_ids], skin.faces
    dv, dn, df, source = decimated(v, f, 0.4)
    assert 0.3 * len(f) < len(df) <= 0.42 * len(f)
    assert df.max() < len(dv) == len(source) and np.allclose(np.linalg.norm(dn, axis=1), 1.0, atol=1e-5)
    surface, _ = trimesh.sample.sample_surface(trimesh.Trimesh(v, f, process=False), 400_000, seed=1)
    gap = cKDTree(surface).query(dv)[0]        # to the nearest of points ~2 mm apart on the renderer's skin
    assert np.percentile(gap, 99) < 0.0025 and gap.max() < 0.005   # metres (sampling alone: 1.2, 2.3 mm)
    assert np.linalg.norm(dv - v[source], axis=1).max() < 0.025       # weights from a vertex close by
    area = trimesh.Trimesh(dv, df, process=False).area / trimesh.Trimesh(v, f, process=False).area
    assert 0.97 < area < 1.01
