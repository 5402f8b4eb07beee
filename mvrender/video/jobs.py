"""The render job: motion → frames (resumable, atomic) → MP4 with audio.

A job has a work directory (``out/<name>.frames/`` by default) holding ``manifest.json`` (a hash of
every input) and one PNG per finished frame, each written to a temporary name and renamed, so a
killed render leaves only whole frames. Running the same command again skips the frames that are
there; a changed input refuses to mix frames unless ``force``. The MP4 is written under a temporary
name and renamed only when complete.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

import mvrender
from mvrender.animation.kit import Kit
from mvrender.animation.motion import Motion
from mvrender.animation.poses import PoseLibrary
from mvrender.config import Config
from mvrender.errors import JobError


@dataclass(frozen=True)
class JobSpec:
    name: str
    output: Path
    work_dir: Path
    frames: range
    inputs: dict[str, str]          # input name → content hash (midi, audio, kit, config, …)
    force: bool = False
    quiet: bool = False
    keep_frames: bool = True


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


def frame_path(work_dir: Path, index: int) -> Path:
    return work_dir / f"{index:06d}.png"


def prepare_work_dir(spec: JobSpec) -> None:
    """Create the work dir or check that its manifest matches these inputs."""
    manifest = spec.work_dir / "manifest.json"
    wanted = {"mvrender": mvrender.__version__, **spec.inputs}
    if manifest.exists():
        try:
            have = json.loads(manifest.read_text())
        except (OSError, json.JSONDecodeError):
            have = {}
        changed = sorted(k for k in set(have) | set(wanted) if have.get(k) != wanted.get(k))
        if changed and not spec.force:
            raise JobError(f"frames there were rendered from other inputs ({', '.join(changed)} changed); "
                           "use --force to start over or --work-dir for a new job", path=spec.work_dir)
        if changed:
            for p in spec.work_dir.glob("*.png"):
                p.unlink()
    spec.work_dir.mkdir(parents=True, exist_ok=True)
    tmp = manifest.with_name(".manifest.json.part")
    tmp.write_text(json.dumps(wanted, indent=1, sort_keys=True))
    tmp.replace(manifest)


def write_frame(path: Path, rgb: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.part")
    Image.fromarray(rgb).save(tmp, format="PNG", compress_level=1)
    os.replace(tmp, path)


def read_frame(path: Path, shape: tuple[int, int]) -> np.ndarray | None:
    """A finished frame, or None when it is missing or unreadable (then it is rendered again)."""
    try:
        with Image.open(path) as im:
            im.load()
            arr = np.asarray(im.convert("RGB"))
    except (OSError, ValueError):
        return None
    return arr if arr.shape[:2] == shape else None


class Progress:
    """Frames done / total, frames per minute, ETA (tqdm), or nothing when quiet."""

    def __init__(self, total: int, done: int, quiet: bool, desc: str = "render"):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="frame", desc=desc, file=sys.stderr,
                            dynamic_ncols=True, smoothing=0.1,
                            bar_format="{desc}: {n_fmt}/{total_fmt} {bar} {elapsed}<{remaining} {postfix}")
        self.t0 = time.monotonic()
        self.rendered = 0

    def step(self, rendered: bool) -> None:
        if rendered:
            self.rendered += 1
        if self.bar is not None:
            rate = self.rendered / max(time.monotonic() - self.t0, 1e-9) * 60.0
            self.bar.set_postfix_str(f"{rate:.1f} frames/min", refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_local(spec: JobSpec, cfg: Config, kit: Kit, lib: PoseLibrary, motion: Motion, audio_path: Path | None,
              audio_offset_s: float = 0.0, variant: str | None = None) -> Path:
    """Render every frame of ``spec.frames`` in this process and encode the MP4."""
    from mvrender.video.frames import FrameRenderer
    from mvrender.video.mux import VideoWriter

    prepare_work_dir(spec)
    shape = (cfg.render.height, cfg.render.width)
    todo = [i for i in spec.frames if read_frame(frame_path(spec.work_dir, i), shape) is None]
    renderer = FrameRenderer(kit, lib, cfg, motion, variant) if todo else None
    progress = Progress(len(spec.frames), len(spec.frames) - len(todo), spec.quiet)
    done_q: queue.Queue = queue.Queue(maxsize=4)
    error: list[BaseException] = []
    todo_set = set(todo)

    def post_worker():
        # denoise/tonemap happen in the renderer; here: write the frame file (overlaps the next render)
        while True:
            item = done_q.get()
            if item is None:
                return
            i, rgb = item
            try:
                write_frame(frame_path(spec.work_dir, i), rgb)
            except BaseException as exc:  # re-raised in the caller
                error.append(exc)
                return

    writer_thread = threading.Thread(target=post_worker, daemon=True)
    writer_thread.start()
    spec.output.parent.mkdir(parents=True, exist_ok=True)
    try:
        with VideoWriter(spec.output, cfg.render.width, cfg.render.height, cfg.render.fps,
                         audio_path=audio_path, crf=cfg.output.crf, preset=cfg.output.preset,
                         audio_offset_s=audio_offset_s - spec.frames.start / cfg.render.fps) as video:
            for i in spec.frames:
                if error:
                    raise error[0]
                if i in todo_set:
                    _, rgb = renderer.render(i - spec.frames.start)
                    done_q.put((i, rgb))
                else:
                    rgb = read_frame(frame_path(spec.work_dir, i), shape)
                video.write(rgb)
                progress.step(i in todo_set)
            done_q.put(None)
            writer_thread.join()
            if error:
                raise error[0]
    finally:
        if writer_thread.is_alive():
            done_q.put(None)
            writer_thread.join(timeout=30)
        progress.close()
    return spec.output
