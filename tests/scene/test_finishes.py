"""Finishes from the kit file: the fields validate (one line, exit 2), they reach the scene's materials as
the kit files say, the textures go to the cache, and a real render shows the front head's logo."""

from __future__ import annotations

import re
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from mvrender.animation.kit import load_kit
from mvrender.animation.pose_files import library_key
from mvrender.cli import main
from mvrender.resources import data_dir
from mvrender.scene.finishes import generated_bsdf
from mvrender.scene.kit_meshes import kit_meshes
from mvrender.scene.materials import MATERIALS
from mvrender.scene.shapes import UVMap, lathe, mesh_arrays
from mvrender.scene.stage import load_stage

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
LOOK_KEYS = ("finish", "colour", "bell", "head", "reso_head", "front_head")


@pytest.fixture(autouse=True)
def _cache(tmp_path_factory, monkeypatch):
    """Textures go to a fresh cache dir, never into the repository."""
    monkeypatch.setenv("MVRENDER_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))


def _kit_file(tmp_path: Path, edit=None, name: str = "rock") -> Path:
    """kits/<name>.toml (with ``edit(text) -> text``) in tmp_path, with its note map and logos."""
    src = data_dir("kits")
    text = (src / f"{name}.toml").read_text()
    path = tmp_path / f"{name}.toml"
    path.write_text(edit(text) if edit else text)
    for extra in ["notemap-gm.toml", *(p.name for p in src.glob("logo-*.png"))]:
        (tmp_path / extra).write_bytes((src / extra).read_bytes())
    return path


def _sub(old: str, new: str):
    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def _error_line(capsys, monkeypatch, kit: Path) -> str:
    monkeypatch.setattr(warnings, "formatwarning", warnings.formatwarning)  # main() sets its own
    rc = main(["check", str(DEMO_MID), "--kit", str(kit)])
    out, err = capsys.readouterr()
    assert rc == 2, (rc, out, err)
    assert len(err.splitlines()) == 1, err
    return err.strip().removeprefix("mvrender: error: ")


# ------------------------------------------------------------------------------------------ the kit fields
@pytest.mark.parametrize("old, new, field, says", [
    ('finish = "sparkle"', 'finish = "glitter"', "pieces.kick.finish", "'lacquer'"),
    ('colour = "#a8121c"', 'colour = "red"', "pieces.kick.colour", "#"),
    ('finish = "traditional"', 'finish = "wood"', "pieces.hihat.finish", "traditional, brilliant"),
    ('[pieces.crash]\nkind = "cymbal"', '[pieces.crash]\nkind = "cymbal"\nhead = "clear"',
     "pieces.crash.head", "only drums"),
    ('[pieces.snare]\nkind = "snare"', '[pieces.snare]\nkind = "snare"\nbell = "hammered"',
     "pieces.snare.bell", "only cymbals"),
    ('[pieces.snare]\nkind = "snare"', '[pieces.snare]\nkind = "snare"\nfront_head = "logo-rock.png"',
     "pieces.snare.front_head", "only a kick"),
    ('[pieces.crash]\nkind = "cymbal"', '[pieces.crash]\nkind = "cymbal"\ncolour = "#ffffff"',
     "pieces.crash.colour", "needs a drum finish"),
])
def test_a_bad_look_field_is_one_line_naming_the_kit_file_and_the_field(tmp_path, capsys, monkeypatch,
                                                                      old, new, field, says):
    kit = _kit_file(tmp_path, _sub(old, new))
    line = _error_line(capsys, monkeypatch, kit)
    assert line.startswith(f"{kit}: {field}: "), line
    assert says in line, line


@pytest.mark.parametrize("image", ["missing.png", "broken.png"])
def test_a_missing_or_unreadable_front_head_image_is_one_line_exit_2(tmp_path, capsys, monkeypatch, image):
    kit = _kit_file(tmp_path, _sub('front_head = "logo-rock.png"', f'front_head = "{image}"'))
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    line = _error_line(capsys, monkeypatch, kit)
    assert line.startswith(f"{kit}: pieces.kick.front_head: "), line
    assert image in line and ("not found" if image == "missing.png" else "cannot read") in line


def test_the_front_head_image_is_found_beside_the_kit_file(tmp_path):
    kit = load_kit(_kit_file(tmp_path))
    assert kit.front_head_path("kick") == tmp_path / "logo-rock.png"


def _without_look(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if line.split("=")[0].strip() not in LOOK_KEYS)


def test_the_look_is_not_part_of_the_pose_librarys_key(tmp_path):
    """Changing a finish never solves the poses again (nor did adding the finishes change the shipped
    libraries' keys)."""
    from mvrender.animation.skeleton import Proportions

    plain = load_kit(_kit_file(tmp_path, _without_look))
    (tmp_path / "blue").mkdir()
    other = load_kit(_kit_file(tmp_path / "blue", _sub('colour = "#a8121c"', 'colour = "#1040c0"')))
    keys = {library_key(k, Proportions(), 0.2, {}) for k in (load_kit("rock"), plain, other)}
    assert len(keys) == 1


def test_a_render_job_is_identified_by_its_front_head_images_too(tmp_path):
    """A resumed job must not mix frames of two logos: the images are in the job's inputs."""
    from mvrender.pipeline import Request, plan_render
    from mvrender.video.jobs import file_hash, text_hash

    plan = plan_render(Request(midi=DEMO_MID, kit="rock", output=tmp_path / "a.mp4", frames=(0, 1)))
    assert plan.spec.inputs["front_heads"] == text_hash(file_hash(data_dir("kits") / "logo-rock.png"))
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------ the scene
def _materials(kit) -> dict[str, str]:
    return {p.name: p.material for p in kit_meshes(kit, detail=0.5)}


def _look(kit_name: str) -> dict:
    return tomllib.loads((data_dir("kits") / f"{kit_name}.toml").read_text())["pieces"]


@pytest.mark.parametrize("kit_name", ["rock", "jazz", "metal"])
def test_each_kits_finishes_reach_its_meshes_as_its_file_says(kit_name):
    kit = load_kit(kit_name)
    mats = _materials(kit)
    for name, pc in _look(kit_name).items():
        if pc["kind"] in ("kick", "snare", "tom", "floortom"):
            if "finish" in pc:
                assert mats[f"{name}.shell"] == f"finish.{pc['finish']}.{pc['colour'][1:].lower()}"
            head = pc.get("head", "coated")
            assert mats[f"{name}.head.batter"] == {"coated": "head.coated", "clear": "head.clear"}[head]
            if "front_head" in pc:
                base = pc.get("reso_head", "black")
                assert re.fullmatch(rf"head\.logo\.[0-9a-f]{{16}}\.{base}", mats[f"{name}.head.reso"])
        elif pc["kind"] in ("cymbal", "hihat"):
            part = f"{name}.cymbal" if pc["kind"] == "cymbal" else f"{name}.top"
            assert mats[part] == f"cymbal.{pc['finish']}.{pc.get('bell', 'smooth')}"


def test_the_four_kits_look_different_and_the_lefty_kit_looks_like_rock():
    looks = {k: frozenset(_materials(load_kit(k)).values()) for k in ("rock", "jazz", "metal", "rock-lefty")}
    assert looks["rock"] == looks["rock-lefty"]
    shells = {k: {m for m in v if m.startswith("finish.")} for k, v in looks.items()}
    assert shells["rock"] and shells["jazz"] and shells["metal"]
    assert len({frozenset(s) for s in (shells["rock"], shells["jazz"], shells["metal"])}) == 3
    cymbals = {k: {m for m in v if m.startswith("cymbal.")} for k, v in looks.items()}
    assert cymbals["jazz"] == {"cymbal.traditional.hammered"}
    assert cymbals["metal"] == {"cymbal.brilliant.smooth"}


def test_the_generated_bsdfs_differ_as_the_finishes_do():
    sparkle, wood, wrap = (generated_bsdf(f"finish.{f}.a8121c") for f in ("sparkle", "wood", "wrap"))
    assert sparkle["type"] == "blendbsdf" and sparkle["bsdf_1"]["type"] == "normalmap"   # tilted flakes
    assert wood["diffuse_reflectance"]["type"] == "bitmap" and wrap["diffuse_reflectance"]["type"] == "bitmap"
    assert wood["diffuse_reflectance"]["filename"] != wrap["diffuse_reflectance"]["filename"]
    lacquer = generated_bsdf("finish.lacquer.808080")    # sRGB 128 is linear 0.2158
    assert lacquer["diffuse_reflectance"]["value"] == pytest.approx([0.2158] * 3, abs=1e-4)
    trad, brill = generated_bsdf("cymbal.traditional.smooth"), generated_bsdf("cymbal.brilliant.smooth")
    assert trad["type"] == brill["type"] == "roughconductor"
    assert trad["alpha_v"] > brill["alpha_v"] and trad["alpha_u"] != brill["alpha_u"]
    hammered = generated_bsdf("cymbal.traditional.hammered")
    assert hammered["type"] == "normalmap" and hammered["bsdf"] == trad
    assert "finish.sparkle.a8121c" in MATERIALS and "finish.sparkle.nothex" not in MATERIALS


def test_the_textures_are_made_in_the_cache_and_load_in_mitsuba(tmp_path):
    mi = pytest.importorskip("mitsuba")
    from mvrender.variant import choose_variant

    choose_variant(None)   # the variant renders use (a scalar one left set would break later tests)
    before = set(REPO.rglob("*.png"))
    names = {m for m in _materials(load_kit("jazz")).values() if m not in dict.keys(MATERIALS)}
    assert any(n.startswith("head.logo.") for n in names)
    for name in names:
        mi.load_dict(MATERIALS[name])
    cache = Path(__import__("os").environ["MVRENDER_CACHE_DIR"]) / "textures"
    assert len(list(cache.glob("*.png"))) >= 5      # wood, logo + alpha, lathe bands, hammer marks
    assert set(REPO.rglob("*.png")) == before


def test_a_kit_without_finishes_keeps_todays_materials_and_needs_no_uvs(tmp_path):
    plain = load_kit(_kit_file(tmp_path, _without_look))
    parts = kit_meshes(plain, detail=0.5)
    mats = {p.name: p.material for p in parts}
    assert mats["kick.shell"] == "lacquer.red" and mats["kick.head.reso"] == "lacquer.black"
    assert mats["tom1.head.reso"] == "head.clear" and mats["crash.cymbal"] == "bronze"
    assert all(p.uv is None for p in parts)


def test_uv_seams_are_split_so_no_face_spans_the_wrap():
    tube = lathe([(0.2, 0.0), (0.21, 0.0), (0.21, 0.3), (0.2, 0.3)], 24)
    pos, nrm, faces = mesh_arrays(tube)
    for kind, k in (("cylinder", 0), ("polar", 1)):
        p2, n2, f2, uv = UVMap(kind, np.eye(4), 0.3, 3 if kind == "cylinder" else 1).apply(pos, nrm, faces)
        period = 3.0 if kind == "cylinder" else 1.0
        w = uv[f2, k]
        assert (w.max(axis=1) - w.min(axis=1)).max() < 0.5 * period / 3
        assert len(p2) > len(pos) and np.allclose(p2[f2], pos[faces])   # same triangles, new seam copies


# ------------------------------------------------------------------------------------------ the stage
def test_the_club_stage_has_a_curtain_coloured_rim_lights_and_spots():
    club = load_stage("club")
    assert club.backdrop.folds > 0 and club.backdrop.material in MATERIALS
    colours = [np.asarray(light.colour) for light in club.lights]
    saturated = {int(np.argmax(c)) for c in colours if c.max() > 3 * c.min()}
    assert saturated >= {0, 2}     # a magenta (red-led) and a blue rim light
    assert club.spots
    from mvrender.config import load_config

    assert load_config("preview", ["stage=club"]).stage == "club"


# ------------------------------------------------------------------------------------------ a real render
def _render_front(kit_name: str, size=(192, 108)):
    """A tiny render of the shipped kit's front head (the kit's shipped pose library): (linear (H, W, 3),
    camera to_world (4, 4), x fov in degrees, the kit)."""
    from mvrender.config import load_config
    from mvrender.pipeline import Request, frame_renderer, read_song

    song = read_song(Request(midi=DEMO_MID, kit=kit_name))
    cfg = load_config(REPO / "tests" / "golden" / "golden.toml",   # the front rig, moved to face the kick
                      [f"render.width={size[0]}", f"render.height={size[1]}", "render.spp=4",
                       "camera.rig='front'", "camera.position=[0.1, 0.5, -2.7]",
                       "camera.target=[0.08, 0.32, -0.9]"])
    renderer = frame_renderer(song, cfg, song.motion(np.array([2.0])), variant="llvm_ad_rgb")
    linear, _ = renderer.render(0)
    params = renderer.mi.traverse(renderer.scene.scene)
    to_world = np.array(params["camera.to_world"].matrix, dtype=np.float64).reshape(4, 4)
    fov = float(np.asarray(params["camera.x_fov"]).ravel()[0])
    return np.asarray(linear)[..., :3], to_world, fov, song.kit


def _project(p, to_world, fov_x, w, h) -> np.ndarray:
    """Pixel (x, y) of world point ``p`` (Mitsuba's camera: local +Z forward, +X to the image's left)."""
    c = np.linalg.inv(to_world) @ np.append(p, 1.0)
    tx = np.tan(np.radians(fov_x) / 2)
    return np.array([(0.5 - 0.5 * c[0] / c[2] / tx) * w, (0.5 - 0.5 * c[1] / c[2] / (tx * h / w)) * h])


@pytest.mark.slow
def test_a_front_render_shows_the_logo_on_the_front_head():
    """rock's front head is black with kits/logo-rock.png on it: a red disc (~0.44 of the head's radius)
    behind a white band. The red of the logo is on the head, around its centre."""
    img, to_world, fov, kit = _render_front("rock")
    h, w, _ = img.shape
    pc, T = kit.pieces["kick"], kit.piece_world("kick")
    centre, edge = (T[:3, :3] @ np.array(p) + T[:3, 3]
                    for p in ([0.0, -pc.depth, 0.0], [0.5 * pc.diameter, -pc.depth, 0.0]))
    c_px, e_px = (_project(p, to_world, fov, w, h) for p in (centre, edge))
    radius = float(np.linalg.norm(e_px - c_px))
    assert radius > 8, radius                                   # the head is in the picture
    ys, xs = np.mgrid[0:h, 0:w]
    on_head = np.hypot(xs + 0.5 - c_px[0], ys + 0.5 - c_px[1]) < 0.8 * radius
    red = (img[..., 0] > 3.0 * img[..., 1]) & (img[..., 0] > 3.0 * img[..., 2]) & (img[..., 0] > 0.01)
    logo = red & on_head
    assert logo.sum() >= 0.25 * np.pi * (0.44 * radius) ** 2, (logo.sum(), radius)
    assert np.hypot(xs[logo].mean() + 0.5 - c_px[0], ys[logo].mean() + 0.5 - c_px[1]) < 0.2 * radius
    grey = img.mean(axis=-1)
    white = (img.min(axis=-1) > 0.6 * img.max(axis=-1)) & (grey > 0.3 * grey[on_head].max())
    assert (white & on_head).sum() >= 4                          # ... with the white band across it
