"""The whole flow in a few lines: read → animate → render frames → encode with audio."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvrender.animation.kit import load_kit
from mvrender.animation.motion import compute_motion
from mvrender.animation.perform import frame_times, read_performance
from mvrender.animation.poses import library_path, pose_library
from mvrender.animation.profile import load_profile
from mvrender.config import load_config
from mvrender.errors import JobError, MvrenderError
from mvrender.video.executors import SceneJob
from mvrender.video.jobs import (JobSpec, WorkDirLock, array_hash, file_hash, prepare_work_dir, run_job,
                                 text_hash)

OUT_DIR = Path("out")
RING_OUT_S = 1.5
SAMPLE_RATE = 44100


@dataclass
class RenderPlan:
    """A checked render: what ``render_song`` runs (tests and benchmarks use it to build the same job)."""

    spec: JobSpec
    job: SceneJob
    executor: object
    audio: Path | None          # the user's audio, or None (synthesised drums, or silence with no_audio)
    audio_offset: float
    no_audio: bool
    n_song_frames: int


def render_song(**kw) -> Path:
    """The whole render: every input is checked (MvrenderError, nothing written) before any output.

    The video lasts as long as the audio placed at ``audio_offset`` (or the MIDI plus a ring-out when
    there is no audio), within one frame. Without ``audio`` the drum synthesiser plays the part, unless
    ``no_audio``. Frames are song frames: ``frames=(A, B)`` renders song frames A..B-1, with the audio
    of that stretch. Keywords: those of ``plan_render``."""
    plan = plan_render(**kw)
    return run_plan(plan).output


def run_plan(plan: RenderPlan):
    """Lock the work dir, check its manifest, write the synthesised drums if needed, render, encode."""
    spec, cfg = plan.spec, plan.job.cfg
    with WorkDirLock(spec.work_dir):
        prepare_work_dir(spec)  # refuses to mix frames before anything is written
        if plan.no_audio:
            audio_path, offset = None, 0.0
        elif plan.audio is None:
            audio_path = _synthesised_audio(plan.job.reading, spec.work_dir, plan.n_song_frames / cfg.render.fps)
            offset = 0.0
        else:
            audio_path, offset = plan.audio, plan.audio_offset
        return run_job(spec, plan.job, plan.executor, audio_path=audio_path, audio_offset_s=offset,
                       crf=cfg.output.crf, preset=cfg.output.preset, locked=True)


def plan_render(*, midi: Path, audio: Path | None = None, no_audio: bool = False, audio_offset: float = 0.0,
                kit_name: str = "rock", hands: str | None = None, config: str = "preview",
                overrides: list[str] = (), output: Path | None = None,
                frames: tuple[int, int | None] | None = None, work_dir: Path | None = None, force: bool = False,
                quiet: bool = False, drum_channel: int | None = None, track=None, sequence=None,
                profile: str = "default", resume: bool = True, executor: str = "local",
                workers: int | None = None, threads: int | None = None, address: str | None = None,
                ray_cpus_per_actor: float = 2.0, ray_gpus_per_actor: float = 0.0,
                variant: str | None = None) -> RenderPlan:
    """Read and check every input; build the job. Raises MvrenderError (one line) and writes nothing."""
    from mvrender.resources import data_dir
    from mvrender.scene.stage import load_stage
    from mvrender.video.audio import probe_audio

    cfg = load_config(config, overrides)
    prof = load_profile(profile)
    kit = prof.apply(load_kit(kit_name))
    hands = hands or prof.spec.hands
    stage = load_stage(cfg.stage)  # a bad stage file is an error now, not in a worker
    del stage
    reading = read_performance(midi, kit, hands, drum_channel=drum_channel, track=track, sequence=sequence)
    name = Path(midi).stem
    output = Path(output) if output is not None else OUT_DIR / f"{name}.mp4"
    if output.suffix.lower() != ".mp4":
        raise MvrenderError(f"the output must be an .mp4 file, got {output.suffix or 'no suffix'}",
                            path=output, field="-o")
    work_dir = Path(work_dir) if work_dir is not None else output.with_name(f"{output.stem}.frames")
    if output.exists() and not force:
        raise JobError("exists; use --force to overwrite it", path=output)
    if not np.isfinite(audio_offset):
        raise MvrenderError(f"{audio_offset} is not a number of seconds", field="--audio-offset")
    if audio is not None:
        audio_s = probe_audio(audio).duration_s
        duration = audio_s + audio_offset
        if duration <= 0:
            raise MvrenderError(f"an offset of {audio_offset:g} s leaves none of the {audio_s:.3f} s of audio",
                                path=audio, field="--audio-offset")
    else:
        if audio_offset != 0.0:
            raise MvrenderError("shifts the audio given with --audio; without it the synthesised drums are "
                                "in time with the MIDI", field="--audio-offset")
        duration = reading.performance.duration_s + RING_OUT_S
    fps = cfg.render.fps
    times = frame_times(max(duration, 1.0 / fps), fps)
    start, stop = frames if frames is not None else (0, None)
    stop = len(times) if stop is None else min(stop, len(times))
    if start >= stop:
        raise MvrenderError(f"frames {start}:{stop} are outside the song's {len(times)} frames", field="--frames")
    ex = make_executor(executor, workers=workers, threads=threads, address=address,
                       ray_cpus_per_actor=ray_cpus_per_actor, ray_gpus_per_actor=ray_gpus_per_actor)
    lib = pose_library(kit, prof)
    # The Motion of the whole song (it is cheap): Motion frame i is song frame i, so a frame's pixels
    # (and its sampler seed) do not depend on which stretch of the song a run renders.
    motion = compute_motion(reading.performance, kit, lib, times)
    stage_file = Path(cfg.stage) if Path(cfg.stage).suffix == ".toml" else data_dir("scenes") / f"{cfg.stage}.toml"
    poses_file = library_path(kit, prof.name)
    spec = JobSpec(
        name=name, output=output, work_dir=work_dir, frames=range(start, stop), force=force, quiet=quiet,
        resume=resume,
        inputs={"midi": file_hash(Path(midi)), "kit": file_hash(kit.path), "hands": hands,
                "profile": file_hash(prof.path) if prof.path else "-",
                "poses": file_hash(poses_file) if poses_file.exists() else "-",
                "config": text_hash(cfg.model_dump_json(exclude={"output", "name", "description"})),
                "stage": file_hash(stage_file) if stage_file.exists() else "-",
                # what is played (the note map and the limb assignment included); not the song's length
                "events": array_hash(motion.events)},
        # the audio and the encoder settings do not change a frame: they are recorded, not compared
        recorded={"audio": file_hash(audio) if audio is not None else ("none" if no_audio else "synthesised"),
                  "audio_offset": repr(audio_offset), "output": text_hash(cfg.output.model_dump_json())})
    job = SceneJob(kit=kit, lib=lib, cfg=cfg, motion=motion, variant=variant, reading=reading)
    return RenderPlan(spec=spec, job=job, executor=ex, audio=Path(audio) if audio is not None else None,
                      audio_offset=float(audio_offset), no_audio=bool(no_audio), n_song_frames=len(times))


def make_executor(kind: str, *, workers: int | None = None, threads: int | None = None, address: str | None = None,
                  ray_cpus_per_actor: float = 2.0, ray_gpus_per_actor: float = 0.0):
    """An executor from the command line's words (checked here: a bad value is one line, exit 2)."""
    from mvrender.video.executors import LocalExecutor, RayExecutor, import_ray

    if workers is not None and workers < 1:
        raise MvrenderError(f"needs at least 1, got {workers}", field="--workers")
    if threads is not None and threads < 1:
        raise MvrenderError(f"needs at least 1, got {threads}", field="--threads")
    if kind == "local":
        if address is not None:
            raise MvrenderError("is for --executor ray", field="--address")
        return LocalExecutor(workers=workers, threads=threads)
    if kind == "ray":
        if threads is not None:
            raise MvrenderError("is for --executor local (a Ray actor uses --ray-cpus-per-actor threads)",
                                field="--threads")
        if not ray_cpus_per_actor > 0:
            raise MvrenderError(f"needs a number > 0, got {ray_cpus_per_actor}", field="--ray-cpus-per-actor")
        if not ray_gpus_per_actor >= 0:
            raise MvrenderError(f"needs a number >= 0, got {ray_gpus_per_actor}", field="--ray-gpus-per-actor")
        if address is not None and not _ray_address_ok(address):
            raise MvrenderError(f"expected auto, host:port or ray://host:port, got {address!r}", field="--address")
        import_ray()
        return RayExecutor(address=address, actors=workers, cpus_per_actor=ray_cpus_per_actor,
                           gpus_per_actor=ray_gpus_per_actor)
    raise MvrenderError(f"unknown executor {kind!r} (local, ray)", field="--executor")


def _ray_address_ok(address: str) -> bool:
    if address == "auto":
        return True
    rest = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = rest.rpartition(":")
    return bool(sep and host and port.isdigit() and 0 < int(port) < 65536)


def _synthesised_audio(reading, work_dir: Path, duration: float) -> Path:
    """No audio given: the project's drum synthesiser plays the part, so the video always has sound."""
    from mvrender.video.audio import synthesize, write_wav

    path = work_dir / "drums.wav"
    write_wav(path, synthesize(reading.performance.events, duration, SAMPLE_RATE), SAMPLE_RATE)  # atomic
    return path
