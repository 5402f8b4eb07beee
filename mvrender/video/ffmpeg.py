"""The ffmpeg binary bundled with imageio-ffmpeg: audio probing and decoding, and reading ffmpeg's output.

Everything that reads a media file goes through ``ffmpeg_exe()``; there is no ffprobe. Stream facts are
parsed from the ``Stream #0:N: Audio: …`` / ``Video: …`` lines ffmpeg prints about its input, exact lengths
by decoding, and a failed run becomes a one-line reason (:func:`reason`) for the caller's error.

probe_audio(path) -> AudioInfo                    exact duration (decodes and counts samples)
decode_audio(path, sample_rate=44100, channels=1) float32, (N,) for mono else (N, C)
"""

from __future__ import annotations

import os
import re
import subprocess
import tempfile
from dataclasses import dataclass

import numpy as np

from mvrender.errors import AudioError

__all__ = ["AudioInfo", "probe_audio", "decode_audio", "ffmpeg_exe"]


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary bundled with imageio-ffmpeg."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


# ---------------------------------------------------------------------- ffmpeg's output


def reason(stderr: str, path: str, stream: str = "audio") -> str:
    """The most useful one-line reason from ffmpeg's stderr; ``stream`` names what a ``-map`` that
    matched nothing was looking for ("audio" → "contains no audio stream")."""
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    if any("matches no streams" in ln for ln in lines):
        return f"contains no {stream} stream"
    bad = [
        ln
        for ln in lines
        if not ln.startswith(("Input #", "Output #", "Stream #", "Duration:", "Metadata:", "size="))
        and not ln.startswith("[out#")
    ]
    text = bad[-1] if bad else (lines[-1] if lines else "ffmpeg failed")
    # ffmpeg prefixes messages with the file name ("demo.wav: Invalid data ..."); drop it.
    for prefix in (path + ":", os.path.basename(path) + ":"):
        if text.startswith(prefix):
            text = text[len(prefix):].strip()
    text = re.sub(r"^\[[^\]]*\]\s*", "", text)  # "[wav @ 0x...] ..." -> "..."
    text = re.sub(r"^(Error opening input files?|Error opening input):\s*", "", text)
    return text or "ffmpeg failed"


_STREAM_RE = re.compile(r"Stream #\d+:\d+[^:]*: (?P<kind>Audio|Video): (?P<rest>.*)")

_CHANNEL_LAYOUTS = {
    "mono": 1, "stereo": 2, "downmix": 2, "quad": 4, "hexagonal": 6, "octagonal": 8,
    "hexadecagonal": 16, "cube": 8,
}


def stream_line(stderr: str, kind: str) -> str | None:
    """What follows ``<kind>:`` ("Audio" or "Video") on the first such stream line of input #0
    (the lines ffmpeg prints about its outputs are not looked at)."""
    i = stderr.find("Output #0")
    for line in (stderr if i < 0 else stderr[:i]).splitlines():
        m = _STREAM_RE.search(line)
        if m and m.group("kind") == kind:
            return m.group("rest")
    return None


def split_top(s: str) -> list[str]:
    """Split an ffmpeg stream description at commas outside parentheses."""
    out, depth, cur = [], 0, []
    for ch in s:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        if ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _codec(rest: str) -> str:
    words = rest.split(",")[0].split()
    return words[0] if words else "unknown"


def _parse_channels(text: str) -> int:
    text = text.strip()
    m = re.match(r"(\d+)\s+channels", text)
    if m:
        return int(m.group(1))
    base = text.split("(")[0].strip()
    if base in _CHANNEL_LAYOUTS:
        return _CHANNEL_LAYOUTS[base]
    m = re.fullmatch(r"(\d+)\.(\d+)(?:\.(\d+))?", base)
    if m:
        return sum(int(g) for g in m.groups() if g)
    return 0


def audio_stream(stderr: str) -> tuple[str, int, int] | None:
    """(codec, sample_rate, channels) of the first audio stream of input #0; 0 for what is not stated."""
    rest = stream_line(stderr, "Audio")
    if rest is None:
        return None
    sr_m = re.search(r"(\d+) Hz", rest)
    sr = int(sr_m.group(1)) if sr_m else 0
    channels = 0
    if sr_m:
        after = rest[sr_m.end():].split(",")
        if len(after) > 1:
            channels = _parse_channels(after[1])
    return _codec(rest), sr, channels


def _exact_fps(x: float) -> float:
    for num in (24000, 30000, 48000, 60000, 120000):
        if abs(x - num / 1001) < 0.006:
            return num / 1001
    return x


def video_stream(stderr: str) -> tuple[str, str, int, int, float] | None:
    """(codec, pix_fmt, width, height, fps) of the first video stream of input #0 (fps from ``fps``,
    else ``tbr``; 23.976 → 24000/1001 exactly)."""
    rest = stream_line(stderr, "Video")
    if rest is None:
        return None
    parts = split_top(rest)
    pix_fmt = parts[1].split("(")[0].strip() if len(parts) > 1 else "unknown"
    width = height = 0
    fps = 0.0
    for part in parts:
        m = re.match(r"(\d+)x(\d+)", part)
        if m and not width:
            width, height = int(m.group(1)), int(m.group(2))
        m = re.match(r"([\d.]+)(k?) fps", part)
        if m:
            fps = float(m.group(1)) * (1000.0 if m.group(2) else 1.0)
        m = re.match(r"([\d.]+)(k?) tbr", part)
        if m and not fps:
            fps = float(m.group(1)) * (1000.0 if m.group(2) else 1.0)
    return _codec(rest), pix_fmt, width, height, _exact_fps(fps)


# ---------------------------------------------------------------------- audio files


@dataclass(frozen=True)
class AudioInfo:
    """What probe_audio found. duration_s is exact (decoded samples / sample_rate)."""

    duration_s: float
    sample_rate: int
    channels: int
    codec: str
    n_samples: int = 0


def _check_audio_file(path: str | os.PathLike) -> str:
    p = os.fspath(path)
    if not os.path.exists(p):
        raise AudioError("audio file not found", path=p)
    if os.path.isdir(p):
        raise AudioError("is a directory, not an audio file", path=p)
    if not os.path.isfile(p):
        raise AudioError("is not a regular file (audio file expected)", path=p)
    if os.path.getsize(p) == 0:
        raise AudioError("is empty (0 bytes), not an audio file", path=p)
    return p


def _count_decoded_bytes(cmd: list[str], p: str) -> tuple[int, int, str]:
    """Run ffmpeg writing raw samples to its stdout and count them: (bytes, exit status, stderr).
    stderr goes to a temporary file, so a long decode cannot block on a full pipe."""
    n_bytes = 0
    with tempfile.TemporaryFile() as err:
        try:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err)
        except OSError as e:  # pragma: no cover - ffmpeg missing
            raise AudioError(f"cannot run ffmpeg ({e})", path=p) from None
        assert proc.stdout is not None
        try:
            while True:
                chunk = proc.stdout.read(1 << 20)
                if not chunk:
                    break
                n_bytes += len(chunk)
        finally:
            proc.stdout.close()
            rc = proc.wait()
        err.seek(0)
        return n_bytes, rc, err.read().decode("utf-8", "replace")


def probe_audio(path: str | os.PathLike) -> AudioInfo:
    """Probe an audio file with ffmpeg: duration (exact: decodes and counts samples),
    sample rate, channel count, codec. Raises AudioError (one line, naming the file)
    if it is missing, a directory, or ffmpeg cannot decode any audio from it."""
    p = _check_audio_file(path)
    cmd = [
        ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-i", p,
        "-map", "0:a:0", "-vn", "-sn", "-dn", "-ac", "1", "-c:a", "pcm_s16le", "-f", "s16le", "pipe:1",
    ]
    n_bytes, rc, stderr = _count_decoded_bytes(cmd, p)
    if rc != 0:
        raise AudioError(f"cannot decode audio: {reason(stderr, p)}", path=p)
    stream = audio_stream(stderr)
    if stream is None:
        raise AudioError("contains no audio stream", path=p)
    codec, sr, channels = stream
    if sr <= 0:
        raise AudioError("cannot determine the audio sample rate", path=p)
    n_samples = n_bytes // 2
    if n_samples == 0:
        raise AudioError("no audio samples could be decoded", path=p)
    return AudioInfo(
        duration_s=n_samples / sr, sample_rate=sr, channels=max(channels, 1), codec=codec,
        n_samples=n_samples,
    )


def decode_audio(path: str | os.PathLike, sample_rate: int = 44100, channels: int = 1) -> np.ndarray:
    """Decode (and resample) an audio file to float32 through an ffmpeg pipe.

    Returns shape (N,) for channels == 1, else (N, channels). AudioError on failure.
    """
    p = _check_audio_file(path)
    if int(sample_rate) <= 0 or int(channels) <= 0:
        raise ValueError("sample_rate and channels must be positive")
    cmd = [
        ffmpeg_exe(), "-hide_banner", "-nostdin", "-nostats", "-v", "error", "-i", p,
        "-map", "0:a:0", "-vn", "-sn", "-dn", "-ac", str(int(channels)), "-ar", str(int(sample_rate)),
        "-c:a", "pcm_f32le", "-f", "f32le", "pipe:1",
    ]
    try:
        proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True)
    except OSError as e:  # pragma: no cover
        raise AudioError(f"cannot run ffmpeg ({e})", path=p) from None
    if proc.returncode != 0:
        raise AudioError(f"cannot decode audio: {reason(proc.stderr.decode('utf-8', 'replace'), p)}", path=p)
    data = np.frombuffer(proc.stdout, dtype="<f4")
    n = data.size // int(channels)
    if n == 0:
        raise AudioError("no audio samples could be decoded", path=p)
    data = data[: n * int(channels)].astype(np.float32)
    return data if channels == 1 else data.reshape(n, int(channels))
