"""The video writer (through imageio-ffmpeg) and probing helpers. The container picks the encoding:

    .mp4   H.264 yuv420p + AAC             (H, W, 3) uint8 RGB frames
    .mov   ProRes 4444 yuva444p10le + PCM  (H, W, 4) uint8 RGBA frames, straight alpha
    .webm  VP9 yuva420p + Opus             (H, W, 4) uint8 RGBA frames, straight alpha

    with VideoWriter("out.mp4", 1280, 720, 24, audio_path="song.wav") as vw:
        for frame in frames:
            vw.write(frame)
    # out.mp4 appears (atomically) only when the block exits cleanly

ffmpeg's own VP9 decoder drops the alpha of a .webm; ``-c:v libvpx-vp9`` before ``-i`` keeps it.

Only the ffmpeg binary bundled with imageio-ffmpeg is used (there is no ffprobe):
probe_video decodes the file to count frames exactly.
"""

from __future__ import annotations

import os
import re
import subprocess
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from mvrender.errors import AudioError, ConfigError, MvrenderError
from mvrender.video import ffmpeg
from mvrender.video.ffmpeg import decode_audio, probe_audio

__all__ = [
    "VideoWriter", "VideoError", "VideoSizeError", "VideoInfo", "probe_video",
    "read_video_frames", "extract_audio", "part_path", "VideoFormat", "video_format", "FORMATS",
    "ALPHA_SUFFIXES",
]


class VideoError(MvrenderError):
    """The video cannot be written or read."""


class VideoSizeError(ConfigError, ValueError):
    """Width/height unusable for the video (must be positive and even)."""


@dataclass(frozen=True)
class VideoFormat:
    """How one container is encoded."""

    name: str
    codec: str
    pix_fmt: str
    channels: int                      # 3: RGB frames in, 4: RGBA (straight alpha)
    audio: tuple[str, ...]             # the audio encoder's arguments ({bitrate} filled in)
    muxer: tuple[str, ...] = ()

    def video_params(self, crf: int, preset: str) -> list[str]:
        if self.codec == "libx264":
            return ["-preset", preset, "-crf", str(crf), *self.muxer]
        if self.codec == "prores_ks":
            return ["-profile:v", "4444", "-vendor", "apl0", *self.muxer]
        return ["-crf", str(crf), "-b:v", "0", "-deadline", "good", "-cpu-used", str(VP9_SPEED[preset]),
                "-row-mt", "1", *self.muxer]


# libvpx's -cpu-used for x264's preset names (0 slowest, 5 the fastest 'good' setting)
VP9_SPEED = {"ultrafast": 5, "superfast": 5, "veryfast": 5, "faster": 4, "fast": 4, "medium": 3,
             "slow": 2, "slower": 1, "veryslow": 0}
FORMATS = {
    ".mp4": VideoFormat("H.264 yuv420p", "libx264", "yuv420p", 3, ("-c:a", "aac", "-b:a", "{bitrate}"),
                        ("-movflags", "+faststart")),
    ".mov": VideoFormat("ProRes 4444", "prores_ks", "yuva444p10le", 4, ("-c:a", "pcm_s16le"),
                        ("-movflags", "+faststart")),
    ".webm": VideoFormat("VP9 yuva420p", "libvpx-vp9", "yuva420p", 4,
                         ("-c:a", "libopus", "-b:a", "{bitrate}")),
}
ALPHA_SUFFIXES = (".mov", ".webm")


def video_format(path: str | os.PathLike) -> VideoFormat:
    """The encoding of ``path``'s container (H.264 for anything that is not .mov or .webm)."""
    return FORMATS.get(Path(path).suffix.lower(), FORMATS[".mp4"])


def part_path(path: str | os.PathLike) -> Path:
    """The temporary name a VideoWriter writes to before the final rename."""
    p = Path(path)
    return p.with_name(f".{p.stem}.part{p.suffix or '.mp4'}")


class _Abort(BaseException):
    """Thrown into imageio's frame generator to make it kill ffmpeg at once."""


def _fps_fraction(fps) -> Fraction:
    if isinstance(fps, Fraction):
        f = fps
    else:
        x = float(fps)
        if not np.isfinite(x):
            raise ValueError(f"fps must be finite, got {fps}")
        f = Fraction(x).limit_denominator(1001)
        for num in (24000, 30000, 48000, 60000, 120000):  # 23.976 -> 24000/1001 etc.
            if abs(x - num / 1001) < 1e-3:
                f = Fraction(num, 1001)
    if f <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return f


class VideoWriter:
    """Context manager that encodes uint8 frames to a video with sound, by container (see above).

    path           : final output; written as ``.<stem>.part.mp4`` (and, with audio, first
                     ``.<stem>.video.part.mp4``) in the same directory and renamed on a
                     clean exit. On any exception (KeyboardInterrupt
                     included) ffmpeg is killed, the part file removed, nothing at `path`.
    width, height  : positive and even -> VideoSizeError (a ConfigError and a ValueError)
                     otherwise
    fps            : frames per second (float, int or Fraction; 23.976 -> 24000/1001)
    audio_path     : optional audio (anything ffmpeg decodes; probed at construction, so a
                     bad file is an AudioError at once), encoded as AAC in a second pass
                     at close: padded with silence or cut to last exactly as long as the
                     video (n_frames / fps: the frames written decide the length).
    crf, preset    : libx264 quality settings (VP9: the same crf, preset → -cpu-used; ProRes: fixed)
    audio_offset_s : > 0: the audio starts that much later (silence first);
                     < 0: that much of the audio's start is skipped
    """

    def __init__(
        self,
        path: str | os.PathLike,
        width: int,
        height: int,
        fps,
        audio_path: str | os.PathLike | None = None,
        crf: int = 18,
        preset: str = "medium",
        audio_offset_s: float = 0.0,
        audio_bitrate: str = "192k",
    ):
        self.path = Path(path)
        self.format = video_format(self.path)
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
                raise VideoSizeError(f"must be a positive integer, got {v!r}",
                                     path=str(self.path), field=name)
            if v % 2:
                raise VideoSizeError(
                    f"{v} is odd; {self.format.name} video needs an even width and height "
                    f"(try {v - 1} or {v + 1})", path=str(self.path), field=name)
        self.width, self.height = int(width), int(height)
        self.fps = _fps_fraction(fps)
        if not (0 <= int(crf) <= 51):
            raise ValueError(f"crf must be in 0..51, got {crf}")
        self.crf = int(crf)
        self.preset = str(preset)
        self.audio_offset_s = float(audio_offset_s)
        if not np.isfinite(self.audio_offset_s):
            raise ValueError("audio_offset_s must be finite")
        self.audio_bitrate = str(audio_bitrate)
        self.audio_path = None
        self.audio_info = None
        if audio_path is not None:
            # decodes the file once: a clear AudioError now rather than a broken ffmpeg later
            self.audio_info = probe_audio(audio_path)
            self.audio_path = os.fspath(audio_path)
        self.part = part_path(self.path)
        self._video_part = self.path.with_name(f".{self.path.stem}.video.part{self.path.suffix or '.mp4'}")
        self.n_frames = 0
        self._gen = None
        self._proc = None
        self._closed = False

    # ------------------------------------------------------------------ command line
    def _audio_filter(self, duration_s: float) -> str:
        """Offset, then pad with silence and cut: the audio lasts exactly duration_s."""
        filters = []
        off = self.audio_offset_s
        sr = self.audio_info.sample_rate
        if round(off * sr) > 0:   # no longer than the video: adelay buffers what it delays
            filters.append(f"adelay=delays={min(round(off * sr), round(duration_s * sr) + 1)}S:all=1")
        elif round(off * sr) < 0:
            filters.append(f"atrim=start_sample={round(-off * sr)}")
            filters.append("asetpts=PTS-STARTPTS")
        filters.append("apad")
        filters.append(f"atrim=end_sample={max(1, round(duration_s * sr))}")
        fade = min(0.005, duration_s / 2)  # no click where the audio is cut
        filters.append(f"afade=t=out:st={duration_s - fade:.6f}:d={fade:.6f}")
        return ",".join(filters)

    def _mux_audio(self) -> None:
        """Second pass: copy the video stream, encode the audio to exactly its length."""
        duration = float(self.n_frames / self.fps)
        cmd = [
            ffmpeg.ffmpeg_exe(), "-y", "-hide_banner", "-nostdin", "-v", "error",
            "-i", str(self._video_part), "-i", str(self.audio_path),
            "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-af", self._audio_filter(duration),
            *(a.format(bitrate=self.audio_bitrate) for a in self.format.audio), *self.format.muxer,
            str(self.part),
        ]
        proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True)
        if proc.returncode != 0:
            lines = [ln.strip() for ln in proc.stderr.decode("utf-8", "replace").splitlines() if ln.strip()]
            reason = lines[-1] if lines else f"exit status {proc.returncode}"
            raise VideoError(f"ffmpeg could not add the audio track: {reason}", path=str(self.path))

    # ------------------------------------------------------------------ context manager
    def __enter__(self) -> "VideoWriter":
        import imageio_ffmpeg

        if self._gen is not None or self._closed:
            raise RuntimeError("a VideoWriter can only be used once")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._remove_part()
        # With audio, frames go to a video-only part file first; close() then muxes the
        # audio, cut to exactly n_frames / fps (ffmpeg's -shortest overshoots by ~0.1 s
        # when frames arrive through a pipe).
        target = self._video_part if self.audio_path is not None else self.part
        fmt = self.format
        self._gen = imageio_ffmpeg.write_frames(
            str(target),
            (self.width, self.height),
            pix_fmt_in="rgba" if fmt.channels == 4 else "rgb24",
            pix_fmt_out=fmt.pix_fmt,
            fps=self.fps,
            quality=None,
            codec=fmt.codec,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=fmt.video_params(self.crf, self.preset),
        )
        self._gen.send(None)  # starts ffmpeg
        frame = getattr(self._gen, "gi_frame", None)
        self._proc = frame.f_locals.get("p") if frame is not None else None
        return self

    def write(self, frame: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 RGB frame ((height, width, 4) RGBA for .mov and .webm)."""
        if self._gen is None or self._closed:
            raise RuntimeError("VideoWriter.write() outside its with-block")
        a = np.asarray(frame)
        shape = (self.height, self.width, self.format.channels)
        if a.shape != shape:
            raise ValueError(f"frame must have shape {shape}, got {a.shape}")
        if a.dtype != np.uint8:
            raise TypeError(f"frame must be uint8, got {a.dtype}")
        try:
            self._gen.send(np.ascontiguousarray(a))
        except (IOError, OSError) as e:
            raise VideoError(f"ffmpeg stopped accepting frames ({str(e).splitlines()[0]})",
                             path=str(self.path)) from None
        self.n_frames += 1

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def close(self) -> Path:
        """Finish the file and move it to `path` (what a clean with-exit does)."""
        if self._closed:
            return self.path
        self._closed = True
        gen, self._gen = self._gen, None
        try:
            if gen is not None:
                gen.close()  # waits for ffmpeg to finish
            rc = self._proc.wait() if self._proc is not None else 0
            if self.n_frames == 0:
                raise VideoError("no frames were written", path=str(self.path))
            if rc != 0:
                raise VideoError(f"ffmpeg failed (exit status {rc}) while encoding",
                                 path=str(self.path))
            first = self._video_part if self.audio_path is not None else self.part
            if not first.is_file() or first.stat().st_size == 0:
                raise VideoError("ffmpeg wrote no output", path=str(self.path))
            if self.audio_path is not None:
                self._mux_audio()
                self._video_part.unlink()
            os.replace(self.part, self.path)
        except BaseException:
            self._remove_part()
            raise
        return self.path

    def abort(self) -> None:
        """Kill ffmpeg and remove the partial file; nothing is left at `path`."""
        if self._closed:
            return
        self._closed = True
        gen, self._gen = self._gen, None
        try:
            if gen is not None:
                try:
                    gen.throw(_Abort())  # imageio kills ffmpeg on a BaseException
                except (_Abort, Exception):
                    pass
            if self._proc is not None:
                if self._proc.poll() is None:
                    self._proc.kill()
                try:
                    self._proc.wait(timeout=10)
                except subprocess.TimeoutExpired:  # pragma: no cover
                    pass
        finally:
            self._remove_part()

    def _remove_part(self) -> None:
        for p in (self.part, self._video_part):
            try:
                p.unlink()
            except FileNotFoundError:
                pass

    def __del__(self):  # a writer dropped without exit: do not leave ffmpeg or a part file
        try:
            if self._gen is not None and not self._closed:
                self.abort()
        except Exception:
            pass


# ---------------------------------------------------------------------- probing


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    fps: float
    n_frames: int            # counted by decoding
    duration_s: float        # n_frames / fps
    has_audio: bool
    audio_duration_s: float  # decoded samples / sample rate (0.0 without audio)
    video_codec: str
    pix_fmt: str
    audio_codec: str | None
    has_alpha: bool = False  # an alpha pixel format (ProRes 4444) or VP9's alpha side channel


def _check_video_file(path) -> str:
    p = os.fspath(path)
    if not os.path.exists(p):
        raise VideoError("video file not found", path=p)
    if not os.path.isfile(p):
        raise VideoError("is not a regular file (video expected)", path=p)
    return p


def probe_video(path: str | os.PathLike) -> VideoInfo:
    """Probe a video with the ffmpeg binary: stream info from ``ffmpeg -i``, the exact
    frame count by decoding to the null muxer, the audio duration by decoding samples."""
    p = _check_video_file(path)
    cmd = [ffmpeg.ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-progress", "pipe:1", "-i", p,
           "-map", "0:v:0", "-fps_mode", "passthrough", "-f", "null", "-"]
    proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True)
    stderr = proc.stderr.decode("utf-8", "replace")
    if proc.returncode != 0:
        raise VideoError(f"cannot read video: {ffmpeg.reason(stderr, p, 'video')}", path=p)
    video = ffmpeg.video_stream(stderr)
    if video is None:
        raise VideoError("contains no video stream", path=p)
    video_codec, pix_fmt, width, height, fps = video
    frames = re.findall(r"^frame=\s*(\d+)", proc.stdout.decode("utf-8", "replace"), re.M)
    if not frames:
        frames = re.findall(r"frame=\s*(\d+)", stderr)
    n_frames = int(frames[-1]) if frames else 0

    audio = ffmpeg.audio_stream(stderr)
    audio_codec = None if audio is None else audio[0]
    audio_duration = 0.0
    if audio is not None:
        sr = audio[1] or 48000
        try:
            audio_duration = decode_audio(p, sample_rate=sr, channels=1).shape[0] / sr
        except AudioError:
            audio_duration = 0.0
    return VideoInfo(
        width=width, height=height, fps=fps, n_frames=n_frames,
        duration_s=(n_frames / fps) if fps else 0.0,
        has_audio=audio is not None, audio_duration_s=audio_duration,
        video_codec=video_codec, pix_fmt=pix_fmt, audio_codec=audio_codec,
        has_alpha=_has_alpha(pix_fmt, stderr),
    )


def _has_alpha(pix_fmt: str, stderr: str) -> bool:
    """An alpha pixel format, or (VP9 in WebM) the ``alpha_mode: 1`` tag on the input's stream."""
    if pix_fmt.startswith(("yuva", "rgba", "argb", "bgra", "abgr", "gbrap", "ya")):
        return True
    i = stderr.find("Output #0")
    return re.search(r"^\s*alpha_mode\s*:\s*1\s*$", stderr if i < 0 else stderr[:i], re.M | re.I) is not None


def read_video_frames(path: str | os.PathLike) -> np.ndarray:
    """All frames of a video as (F, H, W, 3) uint8 RGB (for tests: loads everything)."""
    import imageio_ffmpeg

    p = _check_video_file(path)
    try:
        gen = imageio_ffmpeg.read_frames(p)
        meta = next(gen)
        w, h = meta["size"]
        frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in gen]
    except (IOError, OSError, RuntimeError, StopIteration) as e:
        raise VideoError(f"cannot read video frames ({str(e).splitlines()[0] if str(e) else e!r})",
                         path=p) from None
    if not frames:
        return np.zeros((0, h, w, 3), dtype=np.uint8)
    return np.stack(frames)


def extract_audio(path: str | os.PathLike, sample_rate: int = 44100) -> np.ndarray:
    """The audio track of a video as mono float32 at `sample_rate` (AudioError if none)."""
    return decode_audio(path, sample_rate=sample_rate, channels=1)
