"""The flow every command goes through: a Request → the song read (animation) → its Motion → the scene
(scene) → frames and the MP4 (video).

    req = Request(midi=Path("song.mid"), audio=Path("song.wav"), config="preview")
    song = read_song(req)                    # kit, profile, what is played (events, limbs, meter)
    motion = song.motion(times)              # the animation stage's product (DESIGN.md's Motion)
    renderer = frame_renderer(song, cfg, motion)   # a loaded scene, any frame of that Motion
    render(req)                              # the whole job: checked inputs, frames, mux with audio

The CLI only turns arguments into a Request and prints what these functions return. Every function
raises MvrenderError (one line, exit code 2) for bad input before anything is written.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path

import numpy as np

from mvrender.animation.grid import SongGrid
from mvrender.animation.kit import Kit, load_kit
from mvrender.animation.motion import Motion
from mvrender.animation.perform import MotionSource, Reading, frame_times, read_performance
from mvrender.animation.pose_files import library_file, pose_library
from mvrender.animation.poses import PoseLibrary
from mvrender.animation.profile import Profile, load_profile
from mvrender.config import Config, load_config
from mvrender.errors import JobError, MvrenderError

OUT_DIR = Path("out")
RING_OUT_S = 1.5           # seconds of video after the last hit when there is no audio to follow
SAMPLE_RATE = 44100        # the synthesised drums' sample rate


@dataclass(frozen=True)
class ExecutorOptions:
    """Where frames render: ``kind`` "local" (worker processes here) or "ray" (actors on a cluster)."""

    kind: str = "local"
    workers: int | None = None
    threads: int | None = None
    address: str | None = None
    ray_cpus_per_actor: float = 2.0
    ray_gpus_per_actor: float = 0.0


@dataclass(frozen=True)
class Request:
    """What a user asked for, as the command line says it (names and paths, nothing loaded yet)."""

    midi: Path | None                          # None: transcribe the drums from ``audio`` first
    kit: str | Path = "rock"
    profile: str | Path = "default"
    hands: str | None = None                   # None: the profile's
    drum_channel: int | str | tuple[int, ...] | None = None   # several merged: (10, 11) or "10,11"
    track: str | int | None = None
    sequence: int | None = None
    config: str | Path = "preview"
    overrides: tuple[str, ...] = ()
    audio: Path | None = None
    no_audio: bool = False
    audio_offset: float = 0.0
    output: Path | None = None
    frames: tuple[int, int | None] | None = None
    work_dir: Path | None = None
    force: bool = False
    quiet: bool = False
    resume: bool = True
    executor: ExecutorOptions = field(default_factory=ExecutorOptions)
    variant: str | None = None                 # None: cuda_ad_rgb with a GPU, else llvm_ad_rgb

    def __post_init__(self):
        object.__setattr__(self, "overrides", tuple(self.overrides))

    @classmethod
    def of(cls, **kw) -> "Request":
        """A Request from keywords, ignoring those that are not Request fields (e.g. a parsed argparse
        namespace's ``command``); None values take the field's default (``midi`` stays None: no MIDI)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in kw.items() if k in names and (v is not None or k == "midi")})


# -- stage 0: the drum part from the audio, when there is no MIDI file ------------------------------------
TRANSCRIBED_NAME = "transcribed.mid"     # in a render's work dir: the drums transcribed from its audio


@dataclass(frozen=True)
class Transcribed:
    """A transcription made or found: the MIDI file, whether it was there already, and (when made now)
    the DrumPart with its counts and tempo."""

    midi: Path
    cached: bool
    part: object | None = None          # transcribe.DrumPart


def transcribe(audio: Path, output: Path | None = None, quiet: bool = False) -> Transcribed:
    """``mvrender transcribe``: the drums of ``audio`` as a GM drum part with its beats, written to
    ``output`` (default out/<audio>.mid, a .mid or .midi name). MvrenderError (nothing written) for a
    missing, undecodable or silent file, or an output that cannot be written."""
    from mvrender.transcribe import transcribe_file

    output = Path(output) if output is not None else OUT_DIR / f"{Path(audio).stem}.mid"
    if output.suffix.lower() not in (".mid", ".midi"):
        raise MvrenderError(f"the output must be a .mid file, got {output.suffix or 'no suffix'}",
                            path=output, field="-o")
    check_writable(output, output.parent)
    return Transcribed(midi=output, cached=False, part=transcribe_file(Path(audio), output, quiet=quiet))


def cached_transcription(audio: Path, midi: Path, quiet: bool = False) -> Transcribed:
    """The transcription of ``audio`` at ``midi``: the file there when it was made from these very bytes
    by this method (its text event says so), else made now."""
    from mvrender.transcribe import transcribe_file
    from mvrender.video.ffmpeg import probe_audio

    probe_audio(audio)   # a missing or undecodable file is refused before anything else
    if _is_transcription_of(midi, audio):
        return Transcribed(midi=midi, cached=True)
    return Transcribed(midi=midi, cached=False, part=transcribe_file(audio, midi, quiet=quiet))


def _is_transcription_of(midi: Path, audio: Path) -> bool:
    from mvrender.transcribe import source_text
    from mvrender.transcribe.smf import read_source

    return midi.is_file() and read_source(midi) == source_text(audio)


@contextmanager
def transcription_for_check(audio: Path | None, quiet: bool = False) -> Iterator[Transcribed]:
    """``check --audio A`` without a MIDI file: the transcription a default ``render --audio A`` cached
    (out/<A>.frames/transcribed.mid) when it is of these bytes, else one made in a temporary folder that
    is removed afterwards: check writes nothing."""
    if audio is None:
        raise MvrenderError("no MIDI file given: name one, or give the song's audio with --audio to check "
                            "the drums transcribed from it", field="midi")
    cached = OUT_DIR / f"{Path(audio).stem}.frames" / TRANSCRIBED_NAME
    if Path(audio).is_file() and _is_transcription_of(cached, Path(audio)):
        yield Transcribed(midi=cached, cached=True)
        return
    with tempfile.TemporaryDirectory(prefix="mvrender-check-") as tmp:
        yield cached_transcription(Path(audio), Path(tmp) / f"{Path(audio).stem}.mid", quiet)


def transcribed_request(req: Request) -> tuple[Request, Transcribed]:
    """``render --audio A`` without a MIDI file: the request with ``midi`` set to the drums transcribed
    from A, cached in the render's work dir (``TRANSCRIBED_NAME``; made again when the audio changes), and
    the output and work dir named after the audio. The other inputs, the output and the work dir are
    checked before transcribing."""
    from dataclasses import replace

    if req.audio is None:
        raise MvrenderError("no MIDI file given: name one, or give the song's audio with --audio to "
                            "transcribe its drums", field="midi")
    if req.no_audio:
        raise MvrenderError("without a MIDI file the drums are transcribed from --audio, which --no-audio "
                            "leaves out of the video; render the transcribed MIDI with --no-audio instead",
                            field="--no-audio")
    from mvrender.scene.stage import load_stage

    audio = Path(req.audio)
    cfg = config_of(req)
    kit_and_profile(req)       # a bad kit, profile, config or stage is refused before the transcription
    load_stage(cfg.stage)
    output, work_dir = _output_paths(replace(req, midi=Path(f"{audio.stem}.mid")), cfg)
    check_writable(output, work_dir)
    done = cached_transcription(audio, work_dir / TRANSCRIBED_NAME, quiet=req.quiet)
    return replace(req, midi=done.midi, output=output, work_dir=work_dir), done


# -- stage 1: the song ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Song:
    """The song read for one kit and drummer: what is played, and the stages' inputs derived from it."""

    kit: Kit
    profile: Profile
    hands: str
    reading: Reading

    @cached_property
    def library(self) -> PoseLibrary:
        """The drummer's solved poses on this kit (loaded, or solved once and stored)."""
        return pose_library(self.kit, self.profile)

    @cached_property
    def grid(self) -> SongGrid:
        return SongGrid.from_midi(self.reading.midi)

    @cached_property
    def subject(self):
        """Where the kit, the head and the hands are over the whole song (scene.framing.Subject): what
        the camera rigs frame, the same for a still and for every frame of a render."""
        from mvrender.scene.framing import song_subject, subject_times

        times = subject_times(self.duration_s, [e.time_s for e in self.reading.performance.events])
        return song_subject(self.kit, self.library.skeleton, self.motion(times), self.profile.spec.body.model)

    @property
    def duration_s(self) -> float:
        return self.reading.performance.duration_s

    def motion_at(self) -> MotionSource:
        """The Motion at any times (picklable: render workers compute their sub-frames with it)."""
        return MotionSource(self.reading.performance, self.kit, self.library)

    def motion(self, times: np.ndarray) -> Motion:
        return self.motion_at()(times)


def kit_and_profile(req: Request) -> tuple[Kit, Profile]:
    """The kit as the request's drummer plays it (the profile may mirror or adjust it)."""
    profile = load_profile(req.profile)
    return profile.apply(load_kit(req.kit)), profile


def read_song(req: Request, kit: Kit | None = None, profile: Profile | None = None) -> Song:
    """Read the MIDI file and assign limbs (MidiError / KitError for bad input)."""
    if kit is None or profile is None:
        kit, profile = kit_and_profile(req)
    hands = req.hands or profile.spec.hands
    reading = read_performance(req.midi, kit, hands, drum_channel=req.drum_channel, track=req.track,
                               sequence=req.sequence)
    return Song(kit=kit, profile=profile, hands=hands, reading=reading)


def config_of(req: Request) -> Config:
    return load_config(req.config, req.overrides)


# -- stage 2: the Motion ----------------------------------------------------------------------------------
MAX_FPS = 240.0             # the most frames per second a Motion or a video is sampled at (as render.fps)
MOTION_BYTES_PER_SAMPLE = 4096   # a Motion sample with the stage's temporaries (2.5 KB measured), rounded up


def check_motion_args(fps: float, times_file: Path | None, output: Path) -> None:
    """``mvrender motion``'s own arguments, checked before anything is read or computed."""
    output = Path(output)
    if output.suffix.lower() != ".npz":
        raise MvrenderError(f"a Motion is written as .npz, got {output.suffix or 'no suffix'}", path=output,
                            field="-o")
    if times_file is None and not 1.0 < fps <= MAX_FPS:
        raise MvrenderError(f"{fps:g} is out of range > 1 and <= {MAX_FPS:g} frames per second",
                            field="--fps")


def check_motion_memory(n_samples: int, field: str | None = None, path: Path | None = None,
                        unit: str = "samples") -> None:
    """Refuse a Motion that would not fit in half of the memory available now (before allocating it)."""
    need = n_samples * MOTION_BYTES_PER_SAMPLE
    available = _available_memory()
    if need > available / 2:
        raise MvrenderError(f"{n_samples:,} {unit} would need about {need / 2**30:.1f} GiB of Motion, more "
                            f"than half of the {available / 2**30:.1f} GiB available", path=path, field=field)


def _available_memory() -> int:
    """Bytes of memory available to a new allocation (MemAvailable), or the machine's total."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def motion_times(times_file: Path | None, duration_s: float, fps: float) -> np.ndarray:
    """The times a Motion is sampled at: one per line of ``times_file``, or every frame at ``fps``."""
    if times_file is None:
        check_motion_memory(int(np.ceil(duration_s * fps)), field="--fps")
        return frame_times(duration_s, fps)
    try:
        times = np.loadtxt(times_file, dtype=np.float64, ndmin=1)
    except (OSError, ValueError) as exc:
        raise MvrenderError(f"expected one time in seconds per line ({exc})", path=times_file) from None
    if times.size == 0 or not np.all(np.isfinite(times)) or np.any(times < 0):
        raise MvrenderError("times must be finite seconds >= 0, at least one", path=times_file)
    check_motion_memory(times.size, path=times_file)
    return times


# -- stage 3: the scene, and frames of it -------------------------------------------------------------------
def scene_plan(song: Song, cfg: Config, events: np.ndarray):
    """What the scene of this song is built from (scene.view.ScenePlan)."""
    from mvrender.scene.view import ScenePlan

    return ScenePlan(kit=song.kit, skeleton=song.library.skeleton, cfg=cfg, events=events, grid=song.grid,
                     subject=song.subject, body=song.profile.spec.body, looks=song.profile.spec.looks)


def frame_renderer(song: Song, cfg: Config, motion: Motion, *, exact_subframes: bool = True,
                   variant: str | None = None):
    """A FrameRenderer for frames of ``motion``: motion-blur sub-frames computed exactly from the song
    (``exact_subframes``) or interpolated between ``motion``'s frames."""
    from mvrender.video.frames import FrameRenderer

    return FrameRenderer(scene_plan(song, cfg, motion.events), motion,
                         song.motion_at() if exact_subframes else None, variant)


def still(req: Request, time_s: float, output: Path, report: dict | None = None) -> Path:
    """One frame of the song at ``time_s`` → ``output`` (.png sRGB or .exr linear), written atomically.
    ``report``: a dict to fill with what the frame shows (``still --json``: ``shot_report``)."""
    from mvrender.video.frames import check_still_args, write_still

    cfg = config_of(req)
    song = read_song(req)
    check_still_args(output, time_s)
    motion = song.motion(np.array([float(time_s)]))
    renderer = frame_renderer(song, cfg, motion, variant=req.variant)
    linear, rgb = renderer.render(0)
    path = write_still(output, linear, rgb, exr_half=cfg.output.exr_half)
    if report is not None:
        report.update(shot_report(renderer, motion, float(time_s)))
    return path


def shot_report(renderer, motion: Motion, time_s: float) -> dict:
    """What frame 0 of ``motion`` (at ``time_s``) shows through ``renderer`` (a FrameRenderer): the rig,
    the camera (position, target, fov in degrees across the width), the image boxes of the head, the
    hands and the kit (0..1, x right, y down; None behind the camera) and ``head_visible``, the
    fraction of the head that nothing hides (Mitsuba's rays through the loaded scene)."""
    from mvrender.scene.framing import frame_boxes, head_visible

    staging, cfg = renderer.staging, renderer.cfg
    rig, since, own = staging.shot(time_s)
    origin, target, _, fov = staging.framing.at(time_s, rig, since, own)
    track = staging.camera(np.array([time_s]), np.array([time_s]), motion)
    renderer.scene.apply(motion, 0, track, 0, None)       # the scene exactly at the frame's time
    subject = staging.plan.subject
    head = head_visible(renderer.scene.scene, origin, subject.head, motion.joint("head")[0])
    boxes = frame_boxes(subject, motion, 0, track.to_world[0], float(track.fov[0]), staging.framing.aspect)
    return {"time_s": time_s, "rig": rig, "width": cfg.render.width, "height": cfg.render.height,
            "camera": {"position": [round(float(v), 5) for v in origin],
                       "target": [round(float(v), 5) for v in target], "fov": round(float(fov), 4)},
            "boxes": {k: None if b is None else [round(v, 5) for v in b] for k, b in boxes.items()},
            "head_visible": round(head, 4)}


# -- stage 4: the render job --------------------------------------------------------------------------------
@dataclass
class RenderPlan:
    """A checked render: what ``render`` runs (tests and benchmarks use it to build the same job)."""

    spec: object                # video.jobs.JobSpec
    job: object                 # video.executors.SceneJob
    executor: object            # video.executors.Executor
    song: Song
    audio: Path | None          # the user's audio, or None (synthesised drums, or silence with no_audio)
    audio_offset: float
    no_audio: bool
    n_song_frames: int


def render(req: Request) -> Path:
    """The whole render: every input is checked (MvrenderError, nothing written) before any output.

    The video lasts as long as the audio placed at ``audio_offset`` (or the MIDI plus a ring-out when
    there is no audio), within one frame. Without ``audio`` the drum synthesiser plays the part, unless
    ``no_audio``. Frames are song frames: ``frames=(A, B)`` renders song frames A..B-1, with the audio
    of that stretch."""
    return run_plan(plan_render(req)).output


def plan_render(req: Request) -> RenderPlan:
    """Read and check every input; build the job. Raises MvrenderError (one line) and writes nothing."""
    from mvrender.scene.stage import load_stage
    from mvrender.video.executors import SceneJob, make_executor

    cfg = config_of(req)
    kit, profile = kit_and_profile(req)
    load_stage(cfg.stage)  # a bad stage file is an error now, not in a worker
    song = read_song(req, kit, profile)
    output, work_dir = _output_paths(req, cfg)
    check_writable(output, work_dir)
    fps = cfg.render.fps
    n_frames = _frame_count(max(_video_duration(req, song), 1.0 / fps), fps)
    start, stop = req.frames if req.frames is not None else (0, None)
    stop = n_frames if stop is None else min(stop, n_frames)
    if start >= stop:
        raise MvrenderError(f"frames {start}:{stop} are outside the song's {n_frames} frames",
                            field="--frames")
    check_motion_memory(stop - start, field="--frames" if req.frames is not None else None, unit="frames")
    executor = make_executor(req.executor)
    # The Motion of the frames to render, at the song's frame times (song frame i at i / fps): a frame's
    # pixels (and its sampler seed) do not depend on which stretch of the song a run renders.
    motion = song.motion(np.arange(start, stop, dtype=np.float64) / fps)
    spec = _job_spec(req, song, cfg, motion, output, work_dir, range(start, stop))
    job = SceneJob(plan=scene_plan(song, cfg, motion.events), motion=motion, motion_at=song.motion_at(),
                   variant=req.variant, first_frame=start)
    return RenderPlan(spec=spec, job=job, executor=executor, song=song,
                      audio=Path(req.audio) if req.audio is not None else None,
                      audio_offset=float(req.audio_offset), no_audio=bool(req.no_audio),
                      n_song_frames=n_frames)


def _frame_count(duration_s: float, fps: float) -> int:
    """Frames of a video ``duration_s`` long (as many as ``animation.perform.frame_times`` gives)."""
    return max(1, int(np.ceil(duration_s * fps - 1e-9)))


def check_writable(output: Path, work_dir: Path) -> None:
    """Before any frame is rendered: the work dir is a folder (or can be one) and the video's folder takes
    new files (a file is created there and removed). MvrenderError naming the path otherwise."""
    if work_dir.exists() and not work_dir.is_dir():
        raise MvrenderError("is a file; the work dir must be a folder", path=work_dir, field="--work-dir")
    folder = output.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{output.name}.", suffix=".probe.part"):
            pass
    except (FileExistsError, NotADirectoryError):
        blocker = next(p for p in [folder, *folder.parents] if p.exists())
        raise MvrenderError(f"cannot write there: {blocker} is a file, not a folder", path=output,
                            field="-o") from None
    except OSError as exc:
        raise MvrenderError(f"cannot write there ({exc.strerror or exc})", path=output, field="-o") from None


def _output_paths(req: Request, cfg: Config) -> tuple[Path, Path]:
    """(the video, the work dir), checked: an .mp4 name, or with ``output.alpha`` a .mov (ProRes 4444) or
    .webm (VP9); not an existing file unless ``force``."""
    alpha = cfg.output.alpha
    default = OUT_DIR / f"{Path(req.midi).stem}{'.mov' if alpha else '.mp4'}"
    output = Path(req.output) if req.output is not None else default
    suffix = output.suffix.lower()
    if alpha and suffix == ".mp4":
        raise MvrenderError("an .mp4 (H.264) has no alpha channel; with output.alpha = true write .mov "
                            "(ProRes 4444) or .webm (VP9)", path=output, field="-o")
    if not alpha and suffix in (".mov", ".webm"):
        raise MvrenderError(f"a {suffix} is written with an alpha channel: add --set output.alpha=true, "
                            "or write .mp4", path=output, field="-o")
    if suffix not in (".mp4", ".mov", ".webm"):
        raise MvrenderError(f"the output must be an .mp4 file (.mov or .webm with output.alpha = true), "
                            f"got {output.suffix or 'no suffix'}", path=output, field="-o")
    work_dir = Path(req.work_dir) if req.work_dir is not None else output.with_name(f"{output.stem}.frames")
    if output.exists() and not req.force:
        raise JobError("exists; use --force to overwrite it", path=output)
    return output, work_dir


def _video_duration(req: Request, song: Song) -> float:
    """Seconds of video: the audio as placed by ``audio_offset``, or the part plus a ring-out."""
    from mvrender.video.audio import probe_audio

    offset = req.audio_offset
    if not np.isfinite(offset):
        raise MvrenderError(f"{offset} is not a number of seconds", field="--audio-offset")
    if req.audio is None:
        if offset != 0.0:
            raise MvrenderError("shifts the audio given with --audio; without it the synthesised drums are "
                                "in time with the MIDI", field="--audio-offset")
        return song.duration_s + RING_OUT_S
    audio_s = probe_audio(req.audio).duration_s
    if audio_s + offset <= 0:
        raise MvrenderError(f"an offset of {offset:g} s leaves none of the {audio_s:.3f} s of audio",
                            path=req.audio, field="--audio-offset")
    end = audio_s + offset
    played = [e.time_s for e in song.reading.performance.events]
    lost = sum(t >= end for t in played)
    if lost:
        warnings.warn(f"{req.audio}: the audio ends at {end:.2f} s, {max(played) - end:.2f} s before the "
                      f"last drum hit: the video ends with it, and {lost} of the {len(played)} hits are not "
                      "in it", RuntimeWarning)
    return end


def _job_spec(req: Request, song: Song, cfg: Config, motion: Motion, output: Path, work_dir: Path,
              frames: range):
    """The job's identity: what its frames depend on (compared on resume) and what is only recorded."""
    from mvrender.resources import data_dir
    from mvrender.video.jobs import JobSpec, array_hash, file_hash, text_hash

    stage_file = (Path(cfg.stage) if Path(cfg.stage).suffix == ".toml"
                  else data_dir("scenes") / f"{cfg.stage}.toml")
    poses_file = library_file(song.kit, song.profile)   # the file the library was loaded from or saved to
    heads = [p for p in map(song.kit.front_head_path, song.kit.pieces) if p is not None]
    audio = req.audio
    return JobSpec(
        name=Path(req.midi).stem, output=output, work_dir=work_dir, frames=frames, force=req.force,
        quiet=req.quiet, resume=req.resume,
        inputs={"midi": file_hash(Path(req.midi)), "kit": file_hash(song.kit.path), "hands": song.hands,
                "profile": file_hash(song.profile.path) if song.profile.path else "-",
                "poses": file_hash(poses_file) if poses_file is not None else "-",
                "config": text_hash(cfg.model_dump_json(exclude={"output", "name", "description"})),
                "stage": file_hash(stage_file) if stage_file.exists() else "-",
                # what is played (the note map and the limb assignment included); not the song's length
                "events": array_hash(motion.events),
                # the output settings that change a frame's pixels (named only when on: older work dirs
                # stay valid)
                **({"alpha": "shadow catcher" if cfg.output.floor else "no floor"}
                   if cfg.output.alpha else {}),
                # the images a kit prints on its front heads (the kit file only names them)
                **({"front_heads": text_hash(" ".join(map(file_hash, heads)))} if heads else {})},
        # the audio and the encoder settings do not change a frame: they are recorded, not compared
        recorded={"audio": (file_hash(audio) if audio is not None
                            else ("none" if req.no_audio else "synthesised")),
                  "audio_offset": repr(req.audio_offset), "output": text_hash(cfg.output.model_dump_json())})


def run_plan(plan: RenderPlan):
    """Lock the work dir, check its manifest, write the synthesised drums if needed, render, encode."""
    from mvrender.video.jobs import WorkDirLock, prepare_work_dir, run_job

    spec, cfg = plan.spec, plan.job.cfg
    with WorkDirLock(spec.work_dir):
        prepare_work_dir(spec)  # refuses to mix frames before anything is written
        if plan.no_audio:
            audio_path, offset = None, 0.0
        elif plan.audio is None:
            audio_path = synthesised_audio(plan.song, spec.work_dir / "drums.wav",
                                           plan.n_song_frames / cfg.render.fps)
            offset = 0.0
        else:
            audio_path, offset = plan.audio, plan.audio_offset
        return run_job(spec, plan.job, plan.executor, audio_path=audio_path, audio_offset_s=offset,
                       crf=cfg.output.crf, preset=cfg.output.preset, locked=True)


def synthesised_audio(song: Song, path: Path, duration_s: float) -> Path:
    """No audio given: the project's drum synthesiser plays the part, so the video always has sound."""
    from mvrender.video.audio import synthesize, write_wav

    write_wav(path, synthesize(song.reading.performance.events, duration_s, SAMPLE_RATE), SAMPLE_RATE)
    return path


# -- exports -----------------------------------------------------------------------------------------------
EXPORT_FORMATS = {".glb": "gltf", ".gltf": "gltf", ".bvh": "bvh", ".usd": "usd", ".usda": "usd",
                  ".usdc": "usd"}


@dataclass(frozen=True)
class ExportResult:
    output: Path
    audio: Path | None          # the song's audio written beside it (None with no_audio)
    frames: int
    keys: int                   # key times per animated node (frames and events)
    fps: float


def export(req: Request, fps: float = 60.0) -> ExportResult:
    """The performance as a file for other tools (``req.output``: .glb/.gltf, .bvh, .usd/.usda/.usdc),
    ``fps`` frames a second over the render's length (the audio's, or the part plus a ring-out), keyed
    at every frame and every event; the audio beside it (the user's copied, or the synthesised drums as
    .wav). Every input is checked before anything is written; both files appear whole or not at all."""
    from mvrender.animation.perform import frame_times
    from mvrender.export.scene_data import gather, sample_times
    from mvrender.scene.stage import load_stage

    output = _export_output(req, fps)
    fmt = EXPORT_FORMATS[output.suffix.lower()]
    if fmt == "usd":
        from mvrender.export.usd import check_usd

        check_usd()                                 # usd-core installed, before anything is computed
    cfg = config_of(req)
    load_stage(cfg.stage)
    song = read_song(req)
    duration = _video_duration(req, song)
    check_writable(output, output.parent)
    frames = frame_times(duration, fps)
    check_motion_memory(len(frames) + len(song.reading.performance.events), field="--fps")
    if fmt == "bvh":
        from mvrender.export.bvh import write_bvh

        keys = len(frames)
        motion = song.motion(frames)

        def write(path: Path) -> Path:
            return write_bvh(song.library.skeleton, motion, fps, path)
    else:
        played = np.array([e.time_s for e in song.reading.performance.events], dtype=np.float64)
        times = sample_times(frames, played[played < duration])
        motion = song.motion(times)
        scene = gather(scene_plan(song, cfg, motion.events), motion, fps, duration)
        keys = len(times)
        write = _scene_writer(fmt, scene, _audio_beside(req, output).name if not req.no_audio else None)
    audio = _write_beside(req, song, output, duration, write)
    return ExportResult(output, audio, len(frames), keys, float(fps))


def _export_output(req: Request, fps: float) -> Path:
    if req.output is None:
        raise MvrenderError("an export needs an output file", field="-o")
    output = Path(req.output)
    if output.suffix.lower() not in EXPORT_FORMATS:
        raise MvrenderError(f"exports are written as {', '.join(EXPORT_FORMATS)}, got "
                            f"{output.suffix or 'no suffix'}", path=output, field="-o")
    if not np.isfinite(fps) or not 1.0 <= fps <= MAX_FPS:
        raise MvrenderError(f"{fps:g} is out of range 1..{MAX_FPS:g} frames per second", field="--fps")
    if output.is_dir():
        raise MvrenderError("is a folder, not a file", path=output, field="-o")
    return output


def _scene_writer(fmt: str, scene, audio_name: str | None):
    """``write(path)`` for a glTF or USD file of ``scene``; USD names the audio beside it."""
    if fmt == "gltf":
        from mvrender.export.gltf import write_gltf

        return lambda path: write_gltf(scene, path)
    from mvrender.export.usd import write_usd

    return lambda path: write_usd(scene, path, audio_name)


def _audio_beside(req: Request, output: Path) -> Path:
    """Where an export's audio goes: the output's name with the audio's suffix (.wav when synthesised)."""
    audio = output.with_suffix(Path(req.audio).suffix.lower() if req.audio is not None else ".wav")
    return audio if audio != output else output.with_name(f"{output.stem}.audio{audio.suffix}")


def _write_beside(req: Request, song: Song, output: Path, duration_s: float, write) -> Path | None:
    """Write the export (``write(path)``) and the audio beside it (``output``'s name with the audio's
    suffix): each to a temp file first, both renamed only when both are complete."""
    import shutil

    from mvrender.fsio import atomic_path

    if req.no_audio:
        write(output)
        return None
    audio = _audio_beside(req, output)
    if req.audio is not None and Path(req.audio).resolve() == audio.resolve():
        write(output)                           # the audio is already where it goes
        return audio
    with atomic_path(audio) as tmp_audio:
        if req.audio is None:
            synthesised_audio(song, tmp_audio, duration_s)
        else:
            shutil.copyfile(req.audio, tmp_audio)
        write(output)
    return audio


# -- what was read ---------------------------------------------------------------------------------------
def check_report(song: Song) -> dict:
    """``mvrender check``: tempo, meter, events per type and limb, drops, warnings."""
    midi, asg, perf = song.reading.midi, song.reading.assignment, song.reading.performance
    per_type: dict[str, int] = {}
    per_limb: dict[str, int] = {}
    for e, limb in zip(perf.events, perf.limbs):
        per_type[e.type] = per_type.get(e.type, 0) + 1
        per_limb[limb] = per_limb.get(limb, 0) + 1
    return {
        "file": str(midi.path), "kit": song.kit.name, "duration_s": round(midi.duration_s, 3),
        "tempo_changes": len(midi.tempo_changes),
        "first_bpm": round(midi.tempo_changes[0][1], 2) if midi.tempo_changes else None,
        "time_signatures": [f"{n}/{d}@{t:.2f}s" for t, n, d in midi.time_signatures],
        "drum_channel": midi.drum_channel if len(midi.drum_channels) == 1 else list(midi.drum_channels),
        "track": midi.track, "note_map": midi.note_map_name,
        "events_read": len(midi.events), "events_played": len(perf.events),
        "per_type": dict(sorted(per_type.items())), "per_limb": dict(sorted(per_limb.items())),
        "dropped": [{"index": i, "reason": r} for i, r in asg.dropped],
        "unmapped_notes": {str(k): v for k, v in sorted(midi.unmapped.items())},
        "doubles_removed": midi.doubles_removed, "warnings": list(midi.warnings),
    }


def shot_list(song: Song, cfg: Config) -> list:
    """The auto-director's shots for this song (what ``camera.rig = "auto"`` renders)."""
    from mvrender.animation.motion import event_table
    from mvrender.scene.director import plan_shots
    from mvrender.scene.view import staged_framing

    framing = staged_framing(cfg, song.subject, song.grid)
    return plan_shots(event_table(song.reading.performance), song.grid, song.kit, framing)


def solve_poses(req: Request) -> tuple[Path | None, PoseLibrary]:
    """Solve the drummer's pose library on the kit again (hand edits kept) and store it."""
    kit, profile = kit_and_profile(req)
    lib = pose_library(kit, profile, resolve=True)
    return library_file(kit, profile), lib


def demo_request(*, config: str = "preview", overrides=(), output: Path = Path("out/demo.mp4"),
                 quiet: bool = False) -> Request:
    """The bundled demo song (written and synthesised on first use where the data folder has none)."""
    from mvrender.demo_song import make_demo_assets
    from mvrender.resources import data_dir, generated_dir

    midi, wav = data_dir("demo") / "demo.mid", data_dir("demo") / "demo.wav"
    if not (midi.exists() and wav.exists()):
        midi, wav = make_demo_assets(generated_dir("demo"))
    return Request(midi=midi, audio=wav, kit="rock", hands="optimal", config=config,
                   overrides=tuple(overrides), output=Path(output), force=True, quiet=quiet)
