"""The whole flow in a few lines: read → animate → render frames → encode with audio."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvrender.animation.kit import load_kit
from mvrender.animation.motion import compute_motion
from mvrender.animation.perform import frame_times, read_performance
from mvrender.animation.poses import pose_library
from mvrender.animation.profile import load_profile
from mvrender.config import load_config
from mvrender.errors import JobError, MvrenderError
from mvrender.video.jobs import JobSpec, file_hash, run_local, text_hash

OUT_DIR = Path("out")
RING_OUT_S = 1.5


def render_song(*, midi: Path, audio: Path | None, no_audio: bool, audio_offset: float, kit_name: str,
                hands: str | None, config: str, overrides: list[str], output: Path | None,
                frames: tuple[int, int | None] | None, work_dir: Path | None, force: bool, quiet: bool,
                drum_channel: int | None = None, track=None, sequence=None, profile: str = "default") -> Path:
    from mvrender.video.audio import probe_audio

    cfg = load_config(config, overrides)
    prof = load_profile(profile)
    kit = prof.apply(load_kit(kit_name))
    hands = hands or prof.spec.hands
    reading = read_performance(midi, kit, hands, drum_channel=drum_channel, track=track, sequence=sequence)
    name = Path(midi).stem
    output = Path(output) if output is not None else OUT_DIR / f"{name}.mp4"
    if output.suffix.lower() != ".mp4":
        raise MvrenderError(f"the output must be an .mp4 file, got {output.suffix or 'no suffix'}",
                            path=output, field="-o")
    work_dir = Path(work_dir) if work_dir is not None else output.with_name(f"{output.stem}.frames")
    if output.exists() and not force:
        raise JobError("exists; use --force to overwrite it", path=output)
    if audio is not None:
        duration = probe_audio(audio).duration_s + audio_offset
    else:
        duration = reading.performance.duration_s + RING_OUT_S
    if no_audio:
        audio = None
    elif audio is None:
        audio = _synthesised_audio(reading, work_dir, duration)
    times = frame_times(max(duration, 1.0 / cfg.render.fps), cfg.render.fps)
    start, stop = frames if frames is not None else (0, None)
    stop = len(times) if stop is None else min(stop, len(times))
    if start >= stop:
        raise MvrenderError(f"frames {start}:{stop} are outside the song's {len(times)} frames", field="--frames")
    lib = pose_library(kit, prof)
    motion = compute_motion(reading.performance, kit, lib, times[start:stop])
    spec = JobSpec(
        name=name, output=output, work_dir=work_dir, frames=range(start, stop), force=force, quiet=quiet,
        inputs={"midi": file_hash(Path(midi)), "audio": file_hash(audio) if audio else "-",
                "audio_offset": repr(audio_offset), "kit": file_hash(kit.path), "hands": hands,
                "profile": file_hash(prof.path) if prof.path else "-",
                "config": text_hash(cfg.model_dump_json())})
    return run_local(spec, cfg, kit, lib, motion, audio, audio_offset_s=audio_offset if audio else 0.0)


def _synthesised_audio(reading, work_dir: Path, duration: float) -> Path:
    """No audio given: the project's drum synthesiser plays the part, so the video always has sound."""
    from mvrender.video.audio import synthesize, write_wav

    work_dir.mkdir(parents=True, exist_ok=True)
    path = work_dir / "drums.wav"
    samples = synthesize(reading.performance.events, duration)
    write_wav(path, samples, 44100)
    return path


def render_still(*, midi: Path, time_s: float, kit_name: str, hands: str | None, config: str, overrides: list[str],
                 output: Path, drum_channel=None, track=None, sequence=None, profile: str = "default") -> Path:
    from PIL import Image

    from mvrender.video.frames import FrameRenderer
    from mvrender.video.exr import write_exr

    output = Path(output)
    if output.suffix.lower() not in (".png", ".exr"):
        raise MvrenderError(f"a still is .png or .exr, got {output.suffix or 'no suffix'}", path=output, field="-o")
    if not np.isfinite(time_s) or time_s < 0:
        raise MvrenderError(f"{time_s} is not a time >= 0 in seconds", field="--time")
    cfg = load_config(config, overrides)
    prof = load_profile(profile)
    kit = prof.apply(load_kit(kit_name))
    reading = read_performance(midi, kit, hands or prof.spec.hands, drum_channel=drum_channel, track=track,
                               sequence=sequence)
    lib = pose_library(kit, prof)
    motion = compute_motion(reading.performance, kit, lib, np.array([time_s]))
    renderer = FrameRenderer(kit, lib, cfg, motion)
    linear, rgb = renderer.render(0)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(f".{output.name}.part{output.suffix}")
    if output.suffix.lower() == ".exr":
        write_exr(tmp, linear)
    else:
        Image.fromarray(rgb).save(tmp, format="PNG")
    tmp.replace(output)
    return output
