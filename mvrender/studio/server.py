"""``mvrender studio``: a local HTTP server (stdlib ``ThreadingHTTPServer``) for the studio page.

GET  /                      the page (static/index.html); /static/<file>: its scripts, styles, three.js
GET  /api/info              the song, timeline, rigs, config, stage and poses (JSON)
GET  /api/scene.json|.bin   the meshes (scene_data.scene_payload)
GET  /api/chunk/<i>         Motion chunk i: (T, N, 16) float32 node matrices
GET  /api/camera/<i>?rig=R  the camera of rig R over chunk i: (T, 10) float32
GET  /api/cues/<i>          the cue spots' intensities over chunk i: (T, S, 3) float32
GET  /api/audio.wav         the song's audio (byte ranges, so the page can seek)
POST /api/apply | /api/save the edited config and stage: used, or written (configs/, scenes/)
POST /api/pose/{eval,follow,loop,save,revert}   the pose editor (pose_bench.PoseBench)
POST /api/render            a draft path-traced PNG of a time and a camera

Safe by default: it binds 127.0.0.1 unless told otherwise, answers only requests whose Host is this
server, serves only the files shipped in ``static/``, reads request bodies as JSON data (never as code)
and writes only through saving.py. A refused value is a 400 with its one-line message.
"""

from __future__ import annotations

import json
import mimetypes
import re
import sys
import traceback
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib.resources import files
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from mvrender.errors import MvrenderError
from mvrender.studio.saving import SaveRoots, inside, save_config, save_stage
from mvrender.studio.session import Studio

MAX_BODY = 4 * 2**20       # bytes of a request body
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def static_files() -> dict[str, bytes]:
    """{relative path: bytes} of every file shipped in the package's static/ folder."""
    out: dict[str, bytes] = {}

    def walk(node, prefix: str) -> None:
        for child in node.iterdir():
            if child.is_dir():
                walk(child, f"{prefix}{child.name}/")
            elif child.is_file():
                out[f"{prefix}{child.name}"] = child.read_bytes()

    walk(files("mvrender.studio") / "static", "")
    return out


class StudioServer(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, address, studio: Studio | None, roots: SaveRoots):
        self.studio, self.roots = studio, roots
        self.static = static_files()
        super().__init__(address, Handler)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        return f"http://{'[' + host + ']' if ':' in host else host}:{port}/"


class Handler(BaseHTTPRequestHandler):
    server: StudioServer
    protocol_version = "HTTP/1.1"

    def log_message(self, fmt, *args):   # quiet: errors are reported in the answers
        pass

    # -- plumbing -------------------------------------------------------------------------------------
    def _send(self, code: int, body: bytes, ctype: str, extra: dict | None = None) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if self.command != "HEAD":
            self.wfile.write(body)

    def _json(self, data, code: int = 200) -> None:
        self._send(code, json.dumps(data).encode(), "application/json")

    def _error(self, code: int, message: str) -> None:
        self._json({"error": message}, code)

    def _host_ok(self) -> bool:
        """The Host header names this server (a page of another site cannot drive it through a name of
        its own); any name when the user asked for every address (``--host 0.0.0.0``)."""
        bound = self.server.server_address[0]
        host = (self.headers.get("Host") or "").rsplit(":", 1)[0].strip("[]")
        return host in LOOPBACK or host == bound or bound in ("0.0.0.0", "::")

    def _body(self) -> dict:
        n = int(self.headers.get("Content-Length") or 0)
        if n > MAX_BODY:
            raise MvrenderError(f"a request body of {n} bytes is over {MAX_BODY}", field="body")
        try:
            data = json.loads(self.rfile.read(n) or b"{}")
        except (ValueError, UnicodeDecodeError) as exc:
            raise MvrenderError(f"not JSON ({exc})", field="body") from None
        if not isinstance(data, dict):
            raise MvrenderError("expected a JSON object", field="body")
        return data

    def _guarded(self, route) -> None:
        if not self._host_ok():
            return self._error(403, "refused: requests must come to this server by its loopback name")
        try:
            route()
        except MvrenderError as exc:
            self._error(400, str(exc))
        except (BrokenPipeError, ConnectionResetError):
            pass
        except Exception as exc:   # a bug: the page shows it, the terminal gets the traceback
            traceback.print_exc(file=sys.stderr)
            self._error(500, f"internal error: {type(exc).__name__}: {exc}")

    def do_GET(self):
        self._guarded(self._get)

    do_HEAD = do_GET

    def do_POST(self):
        self._guarded(self._post)

    # -- GET ------------------------------------------------------------------------------------------
    def _get(self) -> None:
        url = urlsplit(self.path)
        path, query = url.path, parse_qs(url.query)
        studio = self.server.studio
        if path in ("/", "/index.html"):
            return self._static("index.html")
        if path.startswith("/static/"):
            return self._static(path[len("/static/"):])
        if path == "/api/info":
            return self._json(studio.info())
        if path == "/api/scene.json":
            return self._json(studio.scene[0])
        if path == "/api/scene.bin":
            return self._send(200, studio.scene[1], "application/octet-stream")
        if path == "/api/audio.wav":
            return self._audio()
        m = re.fullmatch(r"/api/(chunk|camera|cues)/(\d{1,6})", path)
        if m:
            i, kind = int(m.group(2)), m.group(1)
            data = (studio.chunk(i) if kind == "chunk" else studio.cue_chunk(i) if kind == "cues"
                    else studio.camera_chunk(i, query.get("rig", ["auto"])[0]))
            return self._send(200, data, "application/octet-stream")
        self._error(404, f"no such page: {path}")

    def _static(self, name: str) -> None:
        data = self.server.static.get(name)
        if data is None:     # only the shipped files: "../" and anything else is not one of them
            return self._error(404, f"no such file: {name}")
        ctype = {".js": "text/javascript", ".css": "text/css", ".html": "text/html"}.get(
            Path(name).suffix, mimetypes.guess_type(name)[0] or "application/octet-stream")
        self._send(200, data, f"{ctype}; charset=utf-8" if ctype.startswith("text/") else ctype)

    def _audio(self) -> None:
        """The WAV, whole or the byte range asked for (206), so the audio element can seek."""
        data = self.server.studio.audio_bytes
        m = re.fullmatch(r"bytes=(\d*)-(\d*)", self.headers.get("Range") or "")
        if not m or (not m.group(1) and not m.group(2)):
            return self._send(200, data, "audio/wav", {"Accept-Ranges": "bytes"})
        n = len(data)
        if m.group(1):
            start, end = int(m.group(1)), min(int(m.group(2) or n - 1), n - 1)
        else:
            start, end = max(0, n - int(m.group(2))), n - 1
        if start >= n or start > end:
            return self._send(416, b"", "audio/wav", {"Content-Range": f"bytes */{n}"})
        self._send(206, data[start:end + 1], "audio/wav",
                   {"Accept-Ranges": "bytes", "Content-Range": f"bytes {start}-{end}/{n}"})

    # -- POST -----------------------------------------------------------------------------------------
    def _post(self) -> None:
        path = urlsplit(self.path).path
        routes = {"/api/apply": self._apply, "/api/save": self._save, "/api/render": self._render,
                  "/api/pose/eval": self._pose_eval, "/api/pose/follow": self._pose_follow,
                  "/api/pose/loop": self._pose_loop, "/api/pose/save": self._pose_save,
                  "/api/pose/revert": self._pose_revert}
        if path not in routes:
            return self._error(404, f"no such action: {path}")
        routes[path](self._body())

    def _apply(self, body: dict) -> None:
        self.server.studio.apply(_table(body, "config"), _table(body, "stage"))
        self._json(self.server.studio.info())

    def _save(self, body: dict) -> None:
        """Write the stage (when edited and named) and the config; both validated before either is
        written."""
        studio, roots = self.server.studio, self.server.roots
        config_path = roots.file("configs", str(body.get("name", "")))
        edits = dict(_table(body, "config"))
        stage_edits, stage_path = _table(body, "stage"), None
        if stage_edits:
            stage_path = roots.file("scenes", str(body.get("stage_name") or body.get("name", "")))
            stage = studio.edited_stage(stage_edits, roots.shown(stage_path))
            edits["stage"] = roots.shown(stage_path)
        cfg = studio.edited_config(edits, roots.shown(config_path))
        written = []
        if stage_path is not None:
            written.append(str(save_stage(roots, stage_path.stem, stage)))
        written.append(str(save_config(roots, config_path.stem, cfg)))
        self._json({"written": written, "render": f"mvrender render {studio.req.midi} --config "
                                                  f"{roots.shown(config_path)}"})

    def _render(self, body: dict) -> None:
        png, seconds = self.server.studio.render_view(
            _number(body, "time"), _vector(body, "position"), _vector(body, "target"), _number(body, "fov"))
        self._send(200, png, "image/png", {"X-Render-Seconds": f"{seconds:.3f}"})

    def _pose_args(self, body: dict) -> tuple[str, str, str]:
        return str(body.get("table", "")), str(body.get("limb", "")), str(body.get("type", ""))

    def _pose_eval(self, body: dict) -> None:
        studio = self.server.studio
        self._json(studio.poses.evaluate(studio.scene[2], *self._pose_args(body), body.get("angles")))

    def _pose_follow(self, body: dict) -> None:
        angles = self.server.studio.poses.follow(*self._pose_args(body), body.get("angles"),
                                                 body.get("target"))
        self._json({"angles": angles.round(4).tolist()})

    def _pose_loop(self, body: dict) -> None:
        studio = self.server.studio
        _, limb, t = self._pose_args(body)
        frames = studio.poses.loop(studio.scene[2], limb, t, body.get("down"), body.get("up"))
        self._send(200, frames.astype("<f4").tobytes(), "application/octet-stream")

    def _pose_save(self, body: dict) -> None:
        self._pose_write(lambda poses: poses.save(*self._pose_args(body), body.get("angles")))

    def _pose_revert(self, body: dict) -> None:
        self._pose_write(lambda poses: poses.revert(*self._pose_args(body)))

    def _pose_write(self, write) -> None:
        """A pose file change, only into the pose folders; the Motion is computed again after it."""
        studio, roots = self.server.studio, self.server.roots
        from mvrender.animation.pose_files import library_file

        current = library_file(studio.song.kit, studio.song.profile)
        if current is not None:
            inside(current, roots.pose_folders)
        path = write(studio.poses)
        studio.motion_changed()
        self._json({"written": str(path), "poses": studio.poses.entries()})


def _table(body: dict, key: str) -> dict:
    value = body.get(key) or {}
    if not isinstance(value, dict):
        raise MvrenderError("expected a JSON object of {key: value} edits", field=key)
    return value


def _number(body: dict, key: str) -> float:
    value = body.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MvrenderError(f"{value!r} is not a number", field=key)
    return float(value)


def _vector(body: dict, key: str) -> list[float]:
    value = body.get(key)
    if not (isinstance(value, list) and len(value) == 3
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise MvrenderError(f"{value!r} is not [x, y, z] metres", field=key)
    return [float(v) for v in value]


def serve(req, host: str = "127.0.0.1", port: int = 8765, save_dir: Path | None = None,
          announce=print) -> None:
    """Serve the studio page of ``req`` (a pipeline.Request) until Ctrl-C (KeyboardInterrupt).

    The address and the save dir are checked and the port taken first, then the song read
    (Studio.open); any problem is an MvrenderError before anything is served. ``announce`` gets the
    line with the URL (port 0: the one the system chose)."""
    if not 0 <= port <= 65535:
        raise MvrenderError(f"{port} is not a TCP port (0..65535)", field="--port")
    if save_dir is not None and Path(save_dir).exists() and not Path(save_dir).is_dir():
        raise MvrenderError("is a file; the save dir must be a folder", path=save_dir, field="--save-dir")
    try:
        server = StudioServer((host, port), None, SaveRoots(save_dir or Path.cwd()))
    except OSError as exc:
        raise MvrenderError(f"cannot listen on {host}:{port} ({exc.strerror or exc})",
                            field="--port") from None
    try:
        server.studio = Studio.open(req)
        announce(f"mvrender studio: {server.url}  (Ctrl-C stops it)")
        server.serve_forever(poll_interval=0.25)
    finally:
        server.server_close()
        if server.studio is not None:
            server.studio.close()
