"""One studio session: the song read once, its Motion in chunks, the camera of any rig, the config and
stage being edited, and draft stills of the current view.

    studio = Studio.open(req)                       # the song, its pose library, its audio
    studio.info()                                   # what the page shows: timeline, rigs, config, lights
    studio.chunk(i)                                 # (T, N, 16) float32 node matrices of chunk i
    studio.camera_chunk(i, "auto")                  # (T, 10) float32 camera of a rig over chunk i
    studio.apply({"camera.fov": 40})                # the edits validated (ConfigError) and used
    studio.render_view(t, position, target, fov)    # a draft path-traced PNG of that view (draft.py)

Times are seconds of the song; a chunk is CHUNK_S seconds sampled at PAGE_FPS.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from functools import cached_property
from io import BytesIO
from pathlib import Path

import numpy as np

from mvrender import pipeline
from mvrender.config import RIG_NAMES, Config, ConfigError, tuples, validate_config
from mvrender.errors import MvrenderError, SceneError
from mvrender.scene.builder import collect_parts
from mvrender.scene.stage import Stage, load_stage
from mvrender.studio.pose_bench import PoseBench
from mvrender.studio.saving import stage_toml
from mvrender.studio.scene_data import scene_payload
from mvrender.tomlio import validate

PAGE_FPS = 60.0            # samples per second of the Motion the page interpolates
CHUNK_S = 4.0              # seconds of Motion per request
PAGE_DETAIL = 0.3          # the page's mesh detail, at most the config's render.detail (57k triangles
                           # with the rock kit and the human, against 131k at the renderer's 1.0)
PAGE_KEEP = 0.4            # and its larger meshes decimated to this share of their triangles
DRAFT = {"width": 480, "height": 270, "spp": 8, "detail": 0.5}   # "Render this frame": a draft still


def set_key(data: dict, dotted: str, value) -> None:
    """``data[a][b]… = value`` for ``a.b…`` (a list index where the node is a list); ConfigError for a
    key that does not lead through tables."""
    keys = dotted.split(".")
    node = data
    for i, k in enumerate(keys[:-1]):
        if isinstance(node, list) and k.isdigit() and int(k) < len(node):
            node = node[int(k)]
            continue
        if not isinstance(node, dict):
            raise ConfigError(f"{'.'.join(keys[:i])} is not a table", field=dotted)
        node = node.setdefault(k, {})
    if isinstance(node, list) and keys[-1].isdigit() and int(keys[-1]) < len(node):
        node[int(keys[-1])] = value
    elif isinstance(node, dict):
        node[keys[-1]] = value
    else:
        raise ConfigError(f"{'.'.join(keys[:-1])} is not a table", field=dotted)


class Studio:
    """The state behind one page. Thread-safe: the server's threads share it."""

    def __init__(self, req: pipeline.Request, song: pipeline.Song, cfg: Config, work: Path):
        self.req, self.song, self.cfg, self.work = req, song, cfg, work
        self.stage = load_stage(cfg.stage)
        self.lock = threading.RLock()
        self.render_lock = threading.Lock()
        self._chunks: dict[int, bytes] = {}
        self._cameras: dict[tuple[int, str], bytes] = {}
        self._cues: dict[int, bytes] = {}
        self._stagings: dict[str, object] = {}
        self._draft: tuple[str, object] | None = None      # (the look it was loaded for, DraftRenderer)
        self.poses = PoseBench(song)
        self.audio = self._audio()
        self.duration_s = self._duration()

    @classmethod
    def open(cls, req: pipeline.Request) -> "Studio":
        """Read and check everything the page needs (MvrenderError, nothing written) and compute what
        every request uses: the pose library, the subject the rigs frame."""
        cfg = pipeline.config_of(req)
        kit, profile = pipeline.kit_and_profile(req)
        load_stage(cfg.stage)
        song = pipeline.read_song(req, kit, profile)
        if req.audio is not None:
            from mvrender.video.ffmpeg import probe_audio

            probe_audio(req.audio)
        song.library, song.subject, song.grid   # once, before threads share the Song
        return cls(req, song, cfg, Path(tempfile.mkdtemp(prefix="mvrender-studio-")))

    def close(self) -> None:
        shutil.rmtree(self.work, ignore_errors=True)

    # -- audio and time ----------------------------------------------------------------------------
    def _audio(self) -> Path:
        """The page's audio as WAV in the session's own folder: the user's file decoded, or the drum
        synthesiser playing the part (with a ring-out) when there is none."""
        from mvrender.video.audio import write_wav

        path = self.work / "audio.wav"
        if self.req.audio is None:
            return pipeline.synthesised_audio(self.song, path, self.song.duration_s + pipeline.RING_OUT_S)
        from mvrender.video.ffmpeg import decode_audio

        write_wav(path, decode_audio(self.req.audio, pipeline.SAMPLE_RATE, 2), pipeline.SAMPLE_RATE)
        return path

    def _duration(self) -> float:
        import wave

        with wave.open(str(self.audio), "rb") as w:
            return w.getnframes() / float(w.getframerate())

    @cached_property
    def audio_bytes(self) -> bytes:
        return self.audio.read_bytes()

    def motion_changed(self) -> None:
        """Forget the chunks and cameras computed so far (the pose library changed)."""
        with self.lock:
            self._chunks.clear()
            self._cameras.clear()
            self._stagings.clear()

    @property
    def n_chunks(self) -> int:
        return max(1, int(np.ceil(self.duration_s / CHUNK_S - 1e-9)))

    def chunk_times(self, i: int) -> np.ndarray:
        """(T,) seconds of chunk ``i``: every 1/PAGE_FPS from i·CHUNK_S, the chunk's end included."""
        if not 0 <= i < self.n_chunks:
            raise MvrenderError(f"chunk {i} is outside 0..{self.n_chunks - 1}", field="chunk")
        n = int(round(CHUNK_S * PAGE_FPS))
        return i * CHUNK_S + np.arange(n + 1, dtype=np.float64) / PAGE_FPS

    # -- the page's scene and Motion ------------------------------------------------------------------
    @cached_property
    def scene(self) -> tuple[dict, bytes, object]:
        """(manifest, blob, nodes): the renderer's meshes for the page (scene_data.scene_payload)."""
        sk = self.song.library.skeleton
        spec = self.song.profile.spec
        parts = collect_parts(self.song.kit, sk, self.stage, min(PAGE_DETAIL, self.cfg.render.detail),
                              body=spec.body.model, looks=spec.looks)
        return scene_payload(parts, PAGE_KEEP)

    def chunk(self, i: int) -> bytes:
        """Chunk ``i`` of the song as float32 bytes: (T, N, 16) node matrices (scene_data.NodeTable)."""
        times = self.chunk_times(i)
        with self.lock:
            if i not in self._chunks:
                nodes = self.scene[2]
                self._chunks[i] = nodes.of_motion(self.song.motion(times)).tobytes()
            return self._chunks[i]

    def camera_chunk(self, i: int, rig: str) -> bytes:
        """The camera of ``rig`` ("auto": the director's cuts; "path": the keys) over chunk ``i`` as
        float32 bytes (T, 10): position (3), view direction (3), up (3), fov (degrees across the width)."""
        times = self.chunk_times(i)
        with self.lock:
            key = (i, rig)
            if key not in self._cameras:
                staging = self.staging(rig)
                track = staging.camera(times, times, self.song.motion(times))
                M = track.to_world
                out = np.concatenate([M[:, :3, 3], M[:, :3, 2], M[:, :3, 1], track.fov[:, None]], axis=1)
                self._cameras[key] = out.astype(np.float32).tobytes()
            return self._cameras[key]

    def cue_chunk(self, i: int) -> bytes:
        """The music-driven cue spots (``info()["cues"]``, in that order) over chunk ``i`` as float32
        bytes (T, S, 3): each spot's RGB intensity (``scene.lights.LightCues.at``, as the render writes)."""
        times = self.chunk_times(i)
        with self.lock:
            if i not in self._cues:
                cues = self.staging("auto").cues
                out = np.zeros((len(times), len(cues.spots), 3), dtype=np.float32)
                for k, t in enumerate(times):
                    at = cues.at(float(t))
                    for s, spot in enumerate(cues.spots):
                        out[k, s] = at[spot.name][0]
                self._cues[i] = out.tobytes()
            return self._cues[i]

    def staging(self, rig: str):
        """The Staging (scene.view) of the current config with ``camera.rig = rig``."""
        from mvrender.scene.view import Staging

        allowed = (*RIG_NAMES, "auto") + (("path",) if self.cfg.camera.path else ())
        if rig not in allowed:
            raise ConfigError(f"{rig!r} is not allowed (allowed: {', '.join(allowed)})", field="camera.rig")
        with self.lock:
            if rig not in self._stagings:
                cfg = self.cfg.model_copy(update={"camera": self.cfg.camera.model_copy(update={"rig": rig})})
                self._stagings[rig] = Staging(pipeline.scene_plan(self.song, cfg, self._events))
            return self._stagings[rig]

    @cached_property
    def _events(self) -> np.ndarray:
        return self.song.motion(np.zeros(1)).events

    # -- what the page shows -------------------------------------------------------------------------
    def info(self) -> dict:
        """The song, the timeline and everything editable, as JSON-ready data."""
        grid, perf = self.song.grid, self.song.reading.performance
        shots = self.staging("auto").shots
        return {
            "song": Path(self.req.midi).name, "kit": self.song.kit.name, "profile": self.song.profile.name,
            "duration_s": self.duration_s, "fps": PAGE_FPS, "chunk_s": CHUNK_S, "n_chunks": self.n_chunks,
            "nodes": len(self.scene[0]["nodes"]),
            "events": [{"t": round(e.time_s, 4), "type": e.type, "limb": limb}
                       for e, limb in zip(perf.events, perf.limbs)],
            "bars": [round(float(t), 4) for t in grid.downbeats if t <= self.duration_s + 1e-6],
            "shots": [{"start_s": round(s.start_s, 4), "rig": s.rig, "why": s.reason} for s in shots],
            "rigs": [*RIG_NAMES, "auto"] + (["path"] if self.cfg.camera.path else []),
            "config": self.cfg.model_dump(mode="json", exclude_none=True),
            "config_name": self.cfg.name,
            "stage": self.stage.model_dump(mode="json", exclude_none=True),
            "cues": [{"name": s.name, "position": list(s.position), "target": list(s.target), "cone": s.cone}
                     for s in self.staging("auto").cues.spots],
            "poses": self.poses.entries(),
            "draft": DRAFT,
        }

    # -- edits ---------------------------------------------------------------------------------------
    def edited_config(self, edits: dict, where: str) -> Config:
        """The current config with ``edits`` ({dotted key: JSON value}) validated as a whole
        (ConfigError naming ``where`` and the key)."""
        data = self.cfg.model_dump(mode="json", exclude_none=True)
        for key, value in edits.items():
            try:
                set_key(data, str(key), value)
            except ConfigError as exc:
                raise ConfigError(str(exc), path=where) from None
        return validate_config(data, where)

    def edited_stage(self, edits: dict, where: str) -> Stage:
        data = self.stage.model_dump(mode="json", exclude_none=True)
        for key, value in edits.items():
            set_key(data, str(key), value)
        return validate(tuples(data), Stage, where, SceneError)

    def apply(self, config_edits: dict, stage_edits: dict | None = None) -> None:
        """Use the edited config and stage from now on (both validated first; nothing changes when one
        is refused)."""
        cfg = self.edited_config(config_edits, "config")
        stage = self.edited_stage(stage_edits or {}, "stage") if stage_edits else self.stage
        with self.lock:
            self.cfg, self.stage = cfg, stage
            self._cameras.clear()
            self._cues.clear()
            self._stagings.clear()

    # -- "Render this frame" -----------------------------------------------------------------------------
    def render_view(self, time_s: float, position, target, fov: float) -> tuple[bytes, float]:
        """(PNG bytes, seconds taken) of a draft path-traced still at ``time_s`` seen from ``position``
        towards ``target`` (metres) with ``fov`` degrees across the width: the edited config's look at
        DRAFT's size and samples, no motion blur, opaque. The loaded scene is kept for the next click
        while the look stays the same (draft.DraftRenderer)."""
        from PIL import Image

        from mvrender.studio.draft import DraftRenderer

        if not (np.isfinite(time_s) and 0 <= time_s <= self.duration_s + 1.0):
            raise MvrenderError(f"{time_s} is not a time in 0..{self.duration_s:.2f} s", field="time")
        if not (np.isfinite(fov) and 1.0 <= fov <= 179.0):
            raise MvrenderError(f"{fov} is out of range 1..179 degrees", field="fov")
        cfg = self.edited_config({"render.width": DRAFT["width"], "render.height": DRAFT["height"],
                                  "render.spp": DRAFT["spp"], "render.detail": DRAFT["detail"],
                                  "render.motion_blur": 0.0, "output.alpha": False, "output.floor": True},
                                 "render")
        start = time.perf_counter()
        with self.render_lock:
            cfg = self._staged(cfg)
            look = cfg.model_dump_json(exclude={"name": True, "description": True,
                                                "camera": {"rig", "path", "director"}})
            if self._draft is None or self._draft[0] != look:
                self._draft = (look, DraftRenderer(self.song, cfg, self.req.variant))
            rgb = self._draft[1].render(time_s, position, target, fov)
        buf = BytesIO()
        Image.fromarray(rgb).save(buf, format="PNG")
        return buf.getvalue(), time.perf_counter() - start

    def _staged(self, cfg: Config) -> Config:
        """``cfg`` rendering the stage being edited: its file when unchanged, else the edited stage
        written into the session's own folder."""
        if self.stage == load_stage(cfg.stage):
            return cfg
        path = self.work / f"stage-{abs(hash(self.stage))}.toml"
        if not path.exists():
            from mvrender.fsio import write_text_atomic

            write_text_atomic(path, stage_toml(self.stage))
        return cfg.model_copy(update={"stage": str(path)})

