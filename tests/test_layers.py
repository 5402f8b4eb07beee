"""The stages' import rules (docs/ARCHITECTURE.md), read from the source: a change that breaks them fails
here rather than in a review."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "mvrender"


def _imports(path: Path) -> list[tuple[str, tuple[str, ...]]]:
    """(module, names) of every ``from mvrender… import names`` / ``import mvrender…`` in a file, at any
    depth (function-level imports count too)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mvrender"):
            out.append((node.module, tuple(a.name for a in node.names)))
        elif isinstance(node, ast.Import):
            out += [(a.name, ()) for a in node.names if a.name.startswith("mvrender")]
    return out


def _modules(folder: str) -> list[Path]:
    return sorted((PACKAGE / folder).glob("*.py"))


@pytest.mark.parametrize("path", _modules("animation"), ids=lambda p: p.name)
def test_animation_imports_no_later_stage(path):
    bad = [m for m, _ in _imports(path)
           if m.startswith(("mvrender.scene", "mvrender.video", "mvrender.pipeline", "mvrender.cli"))]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", _modules("scene"), ids=lambda p: p.name)
def test_scene_imports_neither_video_nor_the_pipeline(path):
    bad = [m for m, _ in _imports(path)
           if m.startswith(("mvrender.video", "mvrender.pipeline", "mvrender.cli"))]
    assert not bad, f"{path.name} imports {bad}"


ALLOWED_FROM_ANIMATION = {"mvrender.animation.motion": {"Motion", "EVENT_DTYPE"},
                          "mvrender.animation.grid": {"SongGrid"}}


@pytest.mark.parametrize("path", _modules("video"), ids=lambda p: p.name)
def test_video_takes_only_the_motion_and_the_song_grid_from_animation(path):
    for module, names in _imports(path):
        if module.startswith(("mvrender.pipeline", "mvrender.cli")):
            pytest.fail(f"{path.name} imports {module}")
        if module.startswith("mvrender.animation"):
            allowed = ALLOWED_FROM_ANIMATION.get(module, set())
            assert set(names) <= allowed, f"{path.name} imports {names} from {module}"


def test_no_module_finds_its_data_by_walking_up_from_its_own_file():
    offenders = [p.relative_to(PACKAGE) for p in PACKAGE.rglob("*.py") if "__file__" in p.read_text()]
    assert not offenders, f"use mvrender.resources.data_dir: {offenders}"


@pytest.mark.parametrize("path", _modules("export"), ids=lambda p: p.name)
def test_export_reads_the_scene_never_video_the_pipeline_or_the_cli(path):
    bad = [m for m, _ in _imports(path)
           if m.startswith(("mvrender.video", "mvrender.pipeline", "mvrender.cli", "mvrender.studio"))]
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", _modules("studio"), ids=lambda p: p.name)
def test_the_studio_is_a_front_end_nothing_below_it_imports(path):
    bad = [m for m, _ in _imports(path) if m.startswith("mvrender.cli")]
    assert not bad, f"{path.name} imports {bad}"


def test_only_the_cli_imports_the_studio():
    offenders = [p.relative_to(PACKAGE) for p in PACKAGE.rglob("*.py")
                 if p.parent.name != "studio" and p.name != "cli.py"
                 and any(m.startswith("mvrender.studio") for m, _ in _imports(p))]
    assert not offenders, f"the studio is a front end: {offenders}"


ALLOWED_FROM_VIDEO_FOR_TRANSCRIPTION = {"mvrender.video.ffmpeg", "mvrender.video.onsets"}


@pytest.mark.parametrize("path", _modules("transcribe"), ids=lambda p: p.name)
def test_transcription_sits_beside_video_and_takes_only_decoding_and_the_onsets(path):
    """transcribe/ turns audio into a MIDI file: from video/ it takes the audio decoding and the onset
    detector; nothing from animation/, scene/, the pipeline or the CLI."""
    for module, _ in _imports(path):
        if module.startswith("mvrender.video"):
            assert module in ALLOWED_FROM_VIDEO_FOR_TRANSCRIPTION, f"{path.name} imports {module}"
        bad = module.startswith(("mvrender.animation", "mvrender.scene", "mvrender.pipeline", "mvrender.cli",
                                 "mvrender.studio", "mvrender.export"))
        assert not bad, f"{path.name} imports {module}"


def test_only_the_pipeline_and_the_cli_import_the_transcription():
    offenders = [p.relative_to(PACKAGE) for p in PACKAGE.rglob("*.py")
                 if p.parent.name != "transcribe" and p.name not in ("cli.py", "pipeline.py")
                 and any(m.startswith("mvrender.transcribe") for m, _ in _imports(p))]
    assert not offenders, f"the transcription is a stage before the song is read: {offenders}"
