"""The render job: frames (parallel, resumable, atomic) → a video with audio (MP4, or .mov/.webm with alpha).

A job has a work directory (``out/<name>.frames/`` by default) holding ``manifest.json`` (a hash of every
input a frame's pixels depend on) and one PNG per finished frame (RGBA with ``output.alpha``), each
written to a temporary name and renamed, so a killed render leaves only whole frames. Running the same
command again skips the frames that are there; a changed input refuses to mix frames (naming the input)
unless ``force``. A lock file keeps two renders out of one work directory. The video is written under a
temporary name and renamed only when complete.

The main process does what is serial — receiving frames, writing PNGs (a thread), feeding the encoder
(ffmpeg, its own process) — while the executor's workers render: frames stream back in completion order
and a reorder buffer hands them to the encoder in frame order.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import queue
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

import mvrender
from mvrender.errors import JobError
from mvrender.fsio import atomic_path, write_text_atomic

MANIFEST = "manifest.json"
LOCK = ".lock"
REORDER_BYTES = 1 << 30   # the reorder buffer's budget (see _reorder_window)


@dataclass(frozen=True)
class JobSpec:
    name: str
    output: Path
    work_dir: Path
    frames: range
    inputs: dict[str, str]          # what the frames depend on: name → content hash (midi, kit, config, …)
    force: bool = False
    quiet: bool = False
    resume: bool = True             # False: render every frame again (the manifest must still match)
    recorded: dict[str, str] = field(default_factory=dict)  # kept in the manifest, not compared (audio, …)


def file_hash(path: Path | None) -> str:
    if path is None:
        return "-"
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:20]


def text_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def array_hash(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.data)
    return h.hexdigest()[:20]


def frame_path(work_dir: Path, index: int) -> Path:
    return work_dir / f"{index:06d}.png"


def _temporaries(work_dir: Path) -> list[Path]:
    return [p for p in work_dir.glob(".*") if ".part" in p.name]


class WorkDirLock:
    """An exclusive lock on a work dir (flock: released by the kernel even when the process is killed)."""

    def __init__(self, work_dir: Path):
        self.path = work_dir / LOCK
        self.fd: int | None = None

    def acquire(self) -> None:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise JobError("another render is using this work dir; wait for it or use --work-dir",
                               path=self.path.parent) from None
            raise
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def __enter__(self) -> "WorkDirLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def check_manifest(spec: JobSpec) -> list[str]:
    """The inputs that differ from the manifest in the work dir ([] when it matches or is new).
    Frames with no manifest at all count as a changed input ('manifest')."""
    manifest = spec.work_dir / MANIFEST
    wanted = {"mvrender": mvrender.__version__, **spec.inputs}
    if not manifest.exists():
        has_frames = spec.work_dir.is_dir() and any(spec.work_dir.glob("[0-9]*.png"))
        return ["manifest"] if has_frames else []
    try:
        doc = json.loads(manifest.read_text())
        have = doc.get("inputs", {}) if isinstance(doc, dict) else {}
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        have = {}
    return sorted(k for k in set(have) | set(wanted) if have.get(k) != wanted.get(k))


def prepare_work_dir(spec: JobSpec) -> None:
    """Create the work dir, or check that its manifest matches these inputs (JobError naming the inputs
    that changed; with ``force`` the old frames are deleted instead). Removes temporaries left behind by
    a killed render. Writes the manifest (atomically)."""
    changed = check_manifest(spec)
    if changed and not spec.force:
        what = "frames without a manifest are there" if changed == ["manifest"] else \
            f"frames there were rendered from other inputs ({', '.join(changed)} changed)"
        raise JobError(f"{what}; use --force to start over or --work-dir for a new job", path=spec.work_dir)
    spec.work_dir.mkdir(parents=True, exist_ok=True)
    if changed:
        for p in [*spec.work_dir.glob("[0-9]*.png"), *spec.work_dir.glob("[0-9]*.exr")]:
            p.unlink()
    for p in _temporaries(spec.work_dir):
        try:
            p.unlink()
        except FileNotFoundError:
            pass
    doc = {"inputs": {"mvrender": mvrender.__version__, **spec.inputs}, "recorded": dict(spec.recorded)}
    write_text_atomic(spec.work_dir / MANIFEST, json.dumps(doc, indent=1, sort_keys=True))


def write_frame(path: Path, rgb: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        Image.fromarray(rgb).save(tmp, format="PNG", compress_level=1)


def _mode(channels: int) -> str:
    return "RGBA" if channels == 4 else "RGB"


def read_frame(path: Path, shape: tuple[int, int], channels: int = 3) -> np.ndarray | None:
    """A finished frame, (H, W, channels) uint8 (4: RGBA, straight alpha), or None when it is missing or
    unreadable (then it is rendered again)."""
    try:
        with Image.open(path) as im:
            im.load()
            arr = np.asarray(im.convert(_mode(channels)))
    except (OSError, ValueError, SyntaxError):
        return None
    return arr if arr.shape[:2] == shape else None


def frame_looks_done(path: Path, shape: tuple[int, int], exr: bool = False, channels: int = 3) -> bool:
    """Cheap check at start: the file is there and its PNG header has the right size and mode (RGB, or
    RGBA for 4 channels; the pixels are decoded when the frame is encoded; a frame that fails then is
    rendered again); with ``exr`` its EXR must be there too."""
    if exr and not path.with_suffix(".exr").exists():
        return False
    try:
        with Image.open(path) as im:
            return im.format == "PNG" and (im.height, im.width) == shape and im.mode == _mode(channels)
    except (OSError, ValueError, SyntaxError):
        return False


class FrameStore:
    """Writes finished frames in a thread, so the main loop keeps feeding workers and the encoder.
    With ``exr``, a frame's linear EXR is written before its PNG (a PNG there means the frame is done)."""

    def __init__(self, work_dir: Path, exr: bool = False):
        self.work_dir = work_dir
        self.exr = exr
        self._q: queue.Queue = queue.Queue()
        self.error: BaseException | None = None
        self.written = 0
        self._thread = threading.Thread(target=self._run, name="mvrender-frame-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            if self.error is not None:
                continue
            i, rgb, linear = item
            try:
                if self.exr and linear is not None:
                    from mvrender.video.exr import write_exr_frame

                    write_exr_frame(self.work_dir, i, linear, half=linear.dtype == np.float16)
                write_frame(frame_path(self.work_dir, i), rgb)
                self.written += 1
            except BaseException as exc:  # re-raised in the caller
                self.error = exc

    def put(self, i: int, rgb: np.ndarray, linear: np.ndarray | None = None) -> None:
        self.check()
        self._q.put((i, rgb, linear))

    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Write what is queued (finished frames are kept, even when the job fails), then stop."""
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()
        self.check()


class Progress:
    """Frames done / total, frames per minute, ETA: a bar on a terminal, otherwise a log line every 10%
    (or 30 s); nothing when quiet."""

    def __init__(self, total: int, done: int, quiet: bool, desc: str = "render", stream=None):
        self.total, self.done, self.desc = total, done, desc
        self.stream = stream or sys.stderr
        self.mode = "off" if quiet else ("bar" if getattr(self.stream, "isatty", lambda: False)() else "log")
        self.bar = None
        if self.mode == "bar":
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="frame", desc=desc, file=self.stream,
                            dynamic_ncols=True, smoothing=0.1,
                            bar_format="{desc}: {n_fmt}/{total_fmt} {bar} {elapsed}<{remaining} {postfix}")
        self.t0 = time.monotonic()
        self.rendered = 0
        self._last_log = (-1.0, 0)
        if self.mode == "log" and total:
            print(f"{desc}: {done}/{total} frames already there, {total - done} to render",
                  file=self.stream, flush=True)

    @property
    def rate(self) -> float:
        """Frames rendered per minute in this run."""
        return self.rendered / max(time.monotonic() - self.t0, 1e-9) * 60.0

    def step(self) -> None:
        self.rendered += 1
        self.done += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self.rate:.1f} frames/min", refresh=False)
            self.bar.update(1)
        elif self.mode == "log":
            now = time.monotonic()
            t_last, n_last = self._last_log
            step = max(1, self.total // 10)
            if self.done == self.total or now - t_last >= 30.0 or self.done - n_last >= step:
                self._last_log = (now, self.done)
                left = self.total - self.done
                eta = left / self.rate * 60.0 if self.rate > 0 else float("nan")
                print(f"{self.desc}: {self.done}/{self.total} frames, {self.rate:.1f} frames/min, "
                      f"ETA {_clock(eta)}", file=self.stream, flush=True)

    def undo(self) -> None:
        """A frame counted as done at the start is gone or damaged after all: it is to render again."""
        self.done -= 1
        if self.bar is not None:
            self.bar.update(-1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _clock(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


@dataclass
class JobResult:
    output: Path
    frames: int           # frames in the video
    rendered: int         # rendered by this run
    reused: int           # taken from the work dir
    requeued: list[int]   # frames re-queued because a worker died
    wall_s: float


def run_job(spec: JobSpec, job, executor, audio_path: Path | None = None, audio_offset_s: float = 0.0,
            crf: int = 18, preset: str = "medium", locked: bool = False) -> JobResult:
    """Render the missing frames of ``spec.frames`` on ``executor`` and encode the video (RGBA frames and
    a video with alpha when the config has ``output.alpha``).

    job      : executors.SceneJob (what every worker loads once)
    executor : executors.LocalExecutor or RayExecutor (not started; closed here)
    audio_offset_s : the audio's offset against song time 0 (the clip's start is handled here)
    locked   : the caller holds the work dir's WorkDirLock already
    """
    from mvrender.video.mux import VideoWriter

    t0 = time.monotonic()
    cfg = job.cfg
    shape = (cfg.render.height, cfg.render.width)
    channels = 4 if getattr(cfg.output, "alpha", False) else 3
    lock = WorkDirLock(spec.work_dir)
    if not locked:
        lock.acquire()
    store: FrameStore | None = None
    video: VideoWriter | None = None
    progress: Progress | None = None
    try:
        prepare_work_dir(spec)
        exr = bool(getattr(cfg.output, "exr", False))
        todo = [i for i in spec.frames
                if not (spec.resume and frame_looks_done(frame_path(spec.work_dir, i), shape, exr, channels))]
        progress = Progress(len(spec.frames), len(spec.frames) - len(todo), spec.quiet)
        store = FrameStore(spec.work_dir, exr)
        if todo:
            executor.start(job, max_workers=len(todo))
            executor.submit(todo)
        spec.output.parent.mkdir(parents=True, exist_ok=True)
        reused = 0
        for rgb, from_disk in _frames_in_order(spec, job, executor, store, progress, set(todo),
                                               (*shape, channels)):
            reused += from_disk
            if video is None:  # opened at the first frame: an early failure leaves no temporary at all
                video = VideoWriter(spec.output, cfg.render.width, cfg.render.height, cfg.render.fps,
                                    audio_path=audio_path, crf=crf, preset=preset,
                                    audio_offset_s=audio_offset_s - spec.frames.start / cfg.render.fps)
                video.__enter__()
            video.write(rgb)
        executor.close()
        store.close()            # every frame is on disk before the video appears
        video.close()            # mux, then rename to the final name
        return JobResult(spec.output, len(spec.frames), progress.rendered, reused, list(executor.requeued),
                         time.monotonic() - t0)
    except BaseException:
        _quietly(lambda: executor.close(kill=True))
        if video is not None:
            _quietly(video.abort)
        if store is not None:
            _quietly(store.close)  # keep the frames that were finished
        raise
    finally:
        if progress is not None:
            progress.close()
        lock.release()


def _frames_in_order(spec: JobSpec, job, executor, store: FrameStore, progress: Progress, pending: set[int],
                     shape: tuple[int, int, int]) -> Iterator[tuple[np.ndarray, bool]]:
    """Every frame of ``spec.frames`` in order, as (pixels ``shape`` (H, W, channels), read from the work
    dir): frames in ``pending`` as the
    executor returns them (in completion order: those ahead of the encoder wait in a reorder buffer, and are
    handed to the store), the others read back from their PNG (one that is damaged or gone is rendered
    again)."""
    buffer: dict[int, np.ndarray] = {}
    window = _reorder_window(executor, shape)
    nxt = spec.frames.start
    while nxt < spec.frames.stop:
        store.check()
        from_disk = False
        if nxt in buffer:
            rgb = buffer.pop(nxt)
        elif nxt in pending:
            executor.set_horizon(nxt + window)
            i, img = executor.next_result()
            if i not in pending:  # a duplicate (a frame re-queued after its result came): drop it
                continue
            rgb, linear = img if isinstance(img, tuple) else (img, None)
            pending.discard(i)
            store.put(i, rgb, linear)
            progress.step()
            if i != nxt:
                buffer[i] = rgb
                continue
        else:
            rgb = read_frame(frame_path(spec.work_dir, nxt), shape[:2], shape[2])
            if rgb is None:  # damaged or gone since the start: render it again
                progress.undo()
                executor.start(job, max_workers=1)
                pending.add(nxt)
                executor.submit([nxt])
                continue
            from_disk = True
        yield rgb, from_disk
        nxt += 1


def _reorder_window(executor, shape: tuple[int, int, int]) -> int:
    """How far past the frame the encoder waits for may frames be started: 4x what the workers hold, but
    no more than REORDER_BYTES of frames unless that would leave workers idle (2x what they hold)."""
    per_frame = shape[0] * shape[1] * shape[2]
    inflight = executor.per_worker * max(1, executor.worker_count)
    return int(max(8, 2 * inflight, min(4 * inflight, REORDER_BYTES // per_frame)))


def _quietly(fn) -> None:
    try:
        fn()
    except BaseException:
        pass
