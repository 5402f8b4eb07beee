"""The job runner: manifest, lock, resume, reorder, errors (fast, with a fake executor), and the real thing:
worker processes, SIGKILL at a random moment then resume, Ctrl-C, a worker killed mid-job (slow)."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from mvrender.config import load_config
from mvrender.errors import JobError
from mvrender.video.executors import _Dispatcher, default_local_workers
from mvrender.video.jobs import (
    JobSpec,
    Progress,
    WorkDirLock,
    check_manifest,
    frame_path,
    prepare_work_dir,
    read_frame,
    run_job,
    write_frame,
)
from mvrender.video.mux import probe_video, read_video_frames

REPO = Path(__file__).resolve().parents[2]
DEMO_MID = REPO / "demo" / "demo.mid"
DEMO_WAV = REPO / "demo" / "demo.wav"
TINY = ["--set", "render.width=64", "--set", "render.height=36", "--set", "render.spp=2",
        "--set", "render.detail=0.5", "--set", "render.fps=24", "--quiet"]
W, H = 64, 36


# ----------------------------------------------------------------------------------------------------------
# a fake executor: the real dispatcher (queue, horizon, re-queue) over a transport that "renders" instantly
# ----------------------------------------------------------------------------------------------------------


def fake_image(i: int) -> np.ndarray:
    img = np.zeros((H, W, 3), np.uint8)
    img[...] = (8 * i) % 250
    img[:, :, 2] = 255 - (8 * i) % 250
    return img


class FakeExecutor(_Dispatcher):
    """Completes frames in a random order; can lose a worker with a frame, fail or interrupt at a frame."""

    name = "fake"

    def __init__(self, workers=2, seed=0, die_with=None, fail_at=None, interrupt_at=None, forbid=False,
                 max_retries=2, always_die=()):
        super().__init__(max_retries=max_retries)
        self.n_workers = workers
        self.rng = random.Random(seed)
        self.die_with, self.fail_at, self.interrupt_at, self.forbid = (set(die_with or ()), fail_at,
                                                                       interrupt_at, forbid)
        self.always_die = set(always_die)
        self.exr = False
        self.sent: list[tuple[int, int, int | None]] = []    # (worker, frame, horizon)
        self._out: list[tuple[int, int]] = []
        self._keys = 0
        self.closed = None

    def start(self, job, max_workers=None):
        if self.forbid:
            raise AssertionError("nothing should render")
        if self.started:
            return
        self.started = True
        for _ in range(min(self.n_workers, max_workers or self.n_workers)):
            self._add()

    def _add(self):
        self._inflight[self._keys] = []
        self._usable.add(self._keys)
        self._keys += 1

    def _send(self, key, i):
        self.sent.append((key, i, self._horizon))
        self._out.append((key, i))

    def _poll(self, timeout):
        # a random worker finishes its oldest frame (each worker renders in the order it was sent frames)
        key = self.rng.choice(sorted({k for k, _ in self._out}))
        key, i = self._out.pop(next(n for n, (k, _) in enumerate(self._out) if k == key))
        if key not in self._usable:
            return []
        if i in self.die_with or i in self.always_die:
            self.die_with.discard(i)
            self._out = [(k, j) for k, j in self._out if k != key]
            return [("died", key, "test")]
        if i == self.interrupt_at:
            raise KeyboardInterrupt
        if i == self.fail_at:
            return [("error", key, i, ValueError(f"boom at {i}"))]
        img = fake_image(i)
        return [("frame", key, i, (img, img.astype(np.float16) / 255) if self.exr else img)]

    def _replace(self, key, why):
        self._add()

    def close(self, kill=False):
        self.closed = "kill" if kill else "clean"


def spec_for(tmp_path, frames=range(0, 20), **kw) -> JobSpec:
    inputs = kw.pop("inputs", {"midi": "m1", "config": "c1"})
    return JobSpec(name="t", output=tmp_path / "t.mp4", work_dir=tmp_path / "t.frames", frames=frames,
                   inputs=inputs, quiet=True, **kw)


JOB = SimpleNamespace(cfg=load_config("preview", [f"render.width={W}", f"render.height={H}",
                                                  "render.fps=24"]))


def temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if ".part" in p.name]


def test_frames_arrive_out_of_order_and_are_encoded_in_order(tmp_path):
    spec = spec_for(tmp_path)
    ex = FakeExecutor(workers=3, seed=1)
    res = run_job(spec, JOB, ex, crf=0, preset="ultrafast")
    assert res.frames == 20 and res.rendered == 20 and res.reused == 0 and ex.closed == "clean"
    for i in spec.frames:  # every frame on disk, lossless
        assert np.array_equal(read_frame(frame_path(spec.work_dir, i), (H, W)), fake_image(i))
    video = read_video_frames(spec.output)
    assert len(video) == 20
    levels = video[..., 0].reshape(20, -1).mean(axis=1)
    np.testing.assert_allclose(levels, [fake_image(i)[0, 0, 0] for i in range(20)], atol=3)
    assert not temporaries(tmp_path)
    # results came back out of order, yet no frame was started past the horizon
    order = [i for _, i, _ in ex.sent]
    assert sorted(order) == list(range(20))
    assert all(h is None or i < h for _, i, h in ex.sent)


def test_the_reorder_window_bounds_how_far_ahead_frames_start(tmp_path):
    spec = spec_for(tmp_path, frames=range(0, 60))
    ex = FakeExecutor(workers=2, seed=3)
    run_job(spec, JOB, ex, preset="ultrafast")
    horizons = [h for _, _, h in ex.sent]
    assert all(h is not None and h <= 60 + 16 for h in horizons)
    # smallest pending frame first: the frames were handed out in order
    assert [i for _, i, _ in ex.sent] == list(range(60))


def test_progress_counts_a_damaged_frame_that_is_rendered_again_once(tmp_path, capsys):
    import re
    from dataclasses import replace

    spec = spec_for(tmp_path)
    run_job(spec, JOB, FakeExecutor(seed=2), preset="ultrafast")
    spec.output.unlink()
    p = frame_path(spec.work_dir, 7)
    p.write_bytes(p.read_bytes()[:60])   # its header still looks fine: counted as done at the start
    capsys.readouterr()
    run_job(replace(spec, quiet=False), JOB, FakeExecutor(seed=4), preset="ultrafast")
    err = capsys.readouterr().err
    counts = [(int(a), int(b)) for a, b in re.findall(r"(\d+)/(\d+) frames", err)]
    assert counts[-1] == (20, 20) and all(a <= b for a, b in counts), err
    assert "ETA -" not in err


def test_resume_reuses_every_frame_and_a_damaged_frame_is_rendered_again(tmp_path):
    spec = spec_for(tmp_path)
    run_job(spec, JOB, FakeExecutor(seed=2), preset="ultrafast")
    spec.output.unlink()
    res = run_job(spec, JOB, FakeExecutor(forbid=True), preset="ultrafast")
    assert res.reused == 20 and res.rendered == 0 and probe_video(spec.output).n_frames == 20
    # a frame whose header is fine but whose pixels are not: noticed while encoding, rendered again
    p = frame_path(spec.work_dir, 7)
    p.write_bytes(p.read_bytes()[:60])
    spec.output.unlink()
    ex = FakeExecutor(seed=4)
    res = run_job(spec, JOB, ex, preset="ultrafast")
    assert [i for _, i, _ in ex.sent] == [7] and res.rendered == 1 and res.reused == 19
    assert np.array_equal(read_frame(p, (H, W)), fake_image(7))
    # a missing frame is rendered at the start
    frame_path(spec.work_dir, 3).unlink()
    spec.output.unlink()
    ex = FakeExecutor(seed=5)
    run_job(spec, JOB, ex, preset="ultrafast")
    assert [i for _, i, _ in ex.sent] == [3]


def test_no_resume_renders_everything_again(tmp_path):
    spec = spec_for(tmp_path)
    run_job(spec, JOB, FakeExecutor(), preset="ultrafast")
    spec.output.unlink()
    ex = FakeExecutor()
    run_job(spec_for(tmp_path, resume=False), JOB, ex, preset="ultrafast")
    assert len(ex.sent) == 20


def test_a_changed_input_refuses_to_mix_frames_and_names_it(tmp_path):
    spec = spec_for(tmp_path)
    run_job(spec, JOB, FakeExecutor(), preset="ultrafast")
    other = spec_for(tmp_path, inputs={"midi": "m2", "config": "c1"})
    with pytest.raises(JobError, match=r"midi changed.*--force"):
        prepare_work_dir(other)
    assert len(list(spec.work_dir.glob("*.png"))) == 20
    # the audio and the encoder settings are recorded, not compared: the frames do not depend on them
    prepare_work_dir(spec_for(tmp_path, recorded={"audio": "other"}))
    assert json.loads((spec.work_dir / "manifest.json").read_text())["recorded"] == {"audio": "other"}
    # --force starts over
    forced = spec_for(tmp_path, inputs={"midi": "m2", "config": "c1"}, force=True)
    prepare_work_dir(forced)
    assert not list(spec.work_dir.glob("*.png")) and check_manifest(forced) == []


def test_frames_without_a_manifest_are_not_trusted(tmp_path):
    spec = spec_for(tmp_path)
    spec.work_dir.mkdir()
    write_frame(frame_path(spec.work_dir, 0), fake_image(0))
    with pytest.raises(JobError, match="without a manifest"):
        prepare_work_dir(spec)


def test_temporaries_of_a_killed_run_are_removed(tmp_path):
    spec = spec_for(tmp_path)
    prepare_work_dir(spec)
    for name in (".000004.png.part", ".manifest.json.part", ".drums.wav.123.abcd.part"):
        (spec.work_dir / name).write_bytes(b"half")
    prepare_work_dir(spec)
    assert not temporaries(tmp_path)


def test_the_atomic_writers_temporaries_are_swept(tmp_path):
    """Frames, EXRs and the manifest are written through fsio.atomic_path: what a kill leaves of one has a
    name the next run removes."""
    from mvrender.fsio import temp_path_for

    spec = spec_for(tmp_path)
    prepare_work_dir(spec)
    for name in ("000003.png", "000003.exr", "manifest.json"):
        temp_path_for(spec.work_dir / name).write_bytes(b"half")
    write_frame(frame_path(spec.work_dir, 4), fake_image(4))
    prepare_work_dir(spec)
    assert not temporaries(tmp_path)
    assert sorted(p.name for p in spec.work_dir.iterdir()) == ["000004.png", "manifest.json"]


def test_one_render_per_work_dir(tmp_path):
    spec = spec_for(tmp_path)
    with WorkDirLock(spec.work_dir):
        with pytest.raises(JobError, match="another render"):
            run_job(spec, JOB, FakeExecutor(forbid=True))
    run_job(spec, JOB, FakeExecutor(), preset="ultrafast")  # released


@pytest.mark.parametrize("how", ["error", "interrupt"])
def test_a_failure_keeps_finished_frames_and_leaves_no_temporary(tmp_path, how):
    spec = spec_for(tmp_path, frames=range(0, 30))
    ex = FakeExecutor(workers=1, seed=0, **({"fail_at": 12} if how == "error" else {"interrupt_at": 12}))
    with pytest.raises(ValueError if how == "error" else KeyboardInterrupt):
        run_job(spec, JOB, ex, preset="ultrafast")
    assert ex.closed == "kill"
    assert not spec.output.exists() and not temporaries(tmp_path)
    kept = sorted(int(p.stem) for p in spec.work_dir.glob("*.png"))
    assert kept and 12 not in kept
    for i in kept:
        assert np.array_equal(read_frame(frame_path(spec.work_dir, i), (H, W)), fake_image(i))
    # the same job again renders only what is missing
    ex = FakeExecutor(seed=1)
    res = run_job(spec, JOB, ex, preset="ultrafast")
    assert sorted(i for _, i, _ in ex.sent) == sorted(set(range(30)) - set(kept))
    assert res.reused == len(kept) and probe_video(spec.output).n_frames == 30


def test_a_dead_worker_has_its_frames_requeued(tmp_path):
    spec = spec_for(tmp_path)
    ex = FakeExecutor(workers=2, seed=7, die_with={5, 11})
    res = run_job(spec, JOB, ex, preset="ultrafast")
    assert 5 in res.requeued and 11 in res.requeued and ex.worker_deaths == 2
    assert sorted(int(p.stem) for p in spec.work_dir.glob("*.png")) == list(range(20))
    for i in spec.frames:
        assert np.array_equal(read_frame(frame_path(spec.work_dir, i), (H, W)), fake_image(i))


def test_a_frame_that_keeps_killing_workers_fails_the_job(tmp_path):
    ex = FakeExecutor(workers=1, max_retries=1, always_die={4})
    with pytest.raises(JobError, match="frame 4 was lost with its worker 2 times"):
        run_job(spec_for(tmp_path), JOB, ex, preset="ultrafast")
    assert not temporaries(tmp_path) and not (tmp_path / "t.mp4").exists()


def test_exr_frames_are_written_with_the_pngs(tmp_path):
    from mvrender.video.exr import read_exr

    job = SimpleNamespace(cfg=load_config("preview", [f"render.width={W}", f"render.height={H}",
                                                      "render.fps=24", "output.exr=true"]))
    spec = spec_for(tmp_path, frames=range(0, 6))
    ex = FakeExecutor()
    ex.exr = True
    run_job(spec, job, ex, preset="ultrafast")
    for i in spec.frames:
        np.testing.assert_allclose(read_exr(spec.work_dir / f"{i:06d}.exr"), fake_image(i) / 255, atol=2e-3)
    (spec.work_dir / "000002.exr").unlink()  # a frame without its EXR is not done
    spec.output.unlink()
    ex = FakeExecutor()
    ex.exr = True
    run_job(spec, job, ex, preset="ultrafast")
    assert [i for _, i, _ in ex.sent] == [2] and (spec.work_dir / "000002.exr").exists()


def test_progress_log_lines(capsys):
    import io

    out = io.StringIO()
    p = Progress(total=40, done=10, quiet=False, stream=out)
    for _ in range(30):
        p.step()
    p.close()
    lines = out.getvalue().splitlines()
    assert lines[0] == "render: 10/40 frames already there, 30 to render"
    assert (lines[-1].startswith("render: 40/40 frames,") and "frames/min" in lines[-1]
            and "ETA 0:00" in lines[-1])
    assert len(lines) < 12
    quiet = io.StringIO()
    q = Progress(total=5, done=0, quiet=True, stream=quiet)
    q.step()
    assert quiet.getvalue() == ""


def test_default_workers_follow_the_machine_and_the_job():
    assert default_local_workers(1) == (1, 1)
    assert default_local_workers(2) == (2, 1)
    assert default_local_workers(16) == (2, 8)
    assert default_local_workers(16, frames=10) == (1, 16)
    assert default_local_workers(16, frames=7200) == (2, 8)


# ----------------------------------------------------------------------------------------------------------
# the real thing: worker processes, a real scene, the CLI as a user runs it
# ----------------------------------------------------------------------------------------------------------


def mvrender(*args, timeout=600, **kw):
    return subprocess.run([sys.executable, "-m", "mvrender", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, timeout=timeout, **kw)


def pngs(work_dir: Path) -> dict[int, np.ndarray]:
    return {int(p.stem): np.asarray(Image.open(p).convert("RGB"))
            for p in sorted(work_dir.glob("[0-9]*.png"))}


def assert_same_frames(a: dict, b: dict):
    assert sorted(a) == sorted(b)
    for i in a:
        assert np.array_equal(a[i], b[i]), f"frame {i} differs"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of frames 0:40 with one worker."""
    d = tmp_path_factory.mktemp("ref")
    out = d / "ref.mp4"
    t0 = time.monotonic()
    r = mvrender("render", DEMO_MID, "--audio", DEMO_WAV, "-o", out, "--frames", "0:40", "--workers", "1",
                 *TINY)
    assert r.returncode == 0, r.stderr
    return SimpleNamespace(out=out, frames=pngs(d / "ref.frames"), video=read_video_frames(out),
                           wall_s=time.monotonic() - t0)


def _alive_in_group(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except ProcessLookupError:
        return False


@pytest.mark.slow
def test_sigkill_at_random_moments_then_resume_gives_the_same_video(tmp_path, reference):
    """SIGKILL the whole render (every process of it) at random moments; the same command again finishes
    a video identical in frame count and content to an uninterrupted run."""
    seed = int(os.environ.get("MVRENDER_KILL_SEED", "6"))
    rng = random.Random(seed)
    out = tmp_path / "k.mp4"
    cmd = [sys.executable, "-m", "mvrender", "render", str(DEMO_MID), "--audio", str(DEMO_WAV),
           "-o", str(out), "--frames", "0:40", "--workers", "2", *TINY]
    frames_dir = tmp_path / "k.frames"

    def done() -> int:
        return len(list(frames_dir.glob("[0-9]*.png"))) if frames_dir.exists() else 0

    # one kill at a random moment of the start-up, then two once a random number of frames are finished
    plans = [("time", rng.uniform(0.2, 3.0)), ("frames", rng.randint(1, 18)), ("frames", rng.randint(19, 38))]
    kills = 0
    for kind, when in plans:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                start_new_session=True)
        t0 = time.monotonic()
        while proc.poll() is None and time.monotonic() - t0 < 120:
            if (kind == "time" and time.monotonic() - t0 >= when) or (kind == "frames" and done() >= when):
                time.sleep(rng.uniform(0.0, 0.05))
                os.killpg(proc.pid, signal.SIGKILL)
                kills += 1
                break
            time.sleep(0.002)
        proc.wait()
        deadline = time.monotonic() + 10
        while _alive_in_group(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive_in_group(proc.pid), "a process of the killed render survived"
        if out.exists():  # it finished before the kill: then it is whole (the rename is the last step)
            assert proc.returncode == 0 and probe_video(out).n_frames == 40
            break
        print(f"seed {seed}: killed ({kind} {when:.4g}) with {done()} frames done")
    assert kills >= 1, f"seed {seed}: every run finished before its kill"
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert_same_frames(pngs(tmp_path / "k.frames"), reference.frames)
    video = read_video_frames(out)
    assert video.shape == reference.video.shape
    assert np.array_equal(video, reference.video)
    assert probe_video(out).n_frames == 40
    assert not temporaries(tmp_path)


@pytest.mark.slow
def test_ctrl_c_stops_cleanly(tmp_path, reference):
    out = tmp_path / "c.mp4"
    cmd = [sys.executable, "-m", "mvrender", "render", str(DEMO_MID), "--audio", str(DEMO_WAV),
           "-o", str(out), "--frames", "0:40", *TINY]
    # as from a terminal: SIGINT at its default even when this suite runs where it is ignored (a
    # background job of a non-interactive shell), which Python would otherwise inherit
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    frames = tmp_path / "c.frames"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:  # wait for some frames, then Ctrl-C
        if frames.exists() and len(list(frames.glob("[0-9]*.png"))) >= 5:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "finished before the interrupt"
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole foreground group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    deadline = time.monotonic() + 10
    while _alive_in_group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive_in_group(proc.pid), "a worker outlived the interrupt"
    assert not out.exists() and not temporaries(tmp_path)
    kept = pngs(frames)
    assert len(kept) >= 5
    for i, img in kept.items():
        assert np.array_equal(img, reference.frames[i])


@pytest.mark.slow
def test_any_stretch_of_the_song_gives_the_same_pixels(tmp_path, reference):
    """Frame numbering is global: a later stretch alone, 2 workers of 1 thread, equals the same frames of
    the reference (1 worker, every core); with the kill test's resumed runs this covers any split."""
    out = tmp_path / "s.mp4"
    r = mvrender("render", DEMO_MID, "--audio", DEMO_WAV, "-o", out, "--frames", "29:40", "--workers", "2",
                 "--threads", "1", *TINY)
    assert r.returncode == 0, r.stderr
    assert probe_video(out).n_frames == 11
    assert_same_frames(pngs(tmp_path / "s.frames"), {i: reference.frames[i] for i in range(29, 40)})


def _job():
    """The SceneJob the CLI builds for TINY renders of the demo with its audio (frames are song frames)."""
    import tempfile

    from mvrender.pipeline import Request, plan_render

    overrides = [a for a in TINY if a.startswith("render.")]
    plan = plan_render(Request(midi=DEMO_MID, audio=DEMO_WAV, overrides=overrides, force=True,
                       output=Path(tempfile.gettempdir()) / "mvrender-unused.mp4"))
    return plan.job


@pytest.mark.slow
def test_a_killed_worker_process_is_replaced_and_its_frames_requeued(tmp_path, reference):
    from mvrender.video.executors import LocalExecutor

    ex = LocalExecutor(workers=2, threads=1)
    spec = JobSpec(name="w", output=tmp_path / "w.mp4", work_dir=tmp_path / "w.frames", frames=range(0, 24),
                   inputs={"x": "1"}, quiet=True)
    killed = []

    def killer():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if ex.rendered >= 4 and ex._procs:
                key = min(ex._procs)
                if ex._inflight.get(key):
                    killed.append(ex._procs[key].proc.pid)
                    os.kill(killed[-1], signal.SIGKILL)
                    return
            time.sleep(0.005)

    t = threading.Thread(target=killer)
    t.start()
    res = run_job(spec, _job(), ex, audio_path=DEMO_WAV)
    t.join()
    assert killed and res.requeued, "the kill did not hit a worker holding frames"
    assert ex.worker_deaths == 1
    assert_same_frames(pngs(spec.work_dir), {i: reference.frames[i] for i in range(24)})
    assert probe_video(spec.output).n_frames == 24


@pytest.mark.slow
def test_an_exception_in_a_worker_is_raised_here(tmp_path):
    """A worker's MvrenderError stays one (one line, exit 2); any other exception carries the worker's
    traceback; either way no temporary is left and finished frames stay."""
    from dataclasses import replace

    from mvrender.errors import SceneError
    from mvrender.video.executors import LocalExecutor

    job = _job()
    broken = replace(job, plan=replace(job.plan, cfg=job.cfg.model_copy(update={"stage": "no-such-stage"})))
    spec = JobSpec(name="e", output=tmp_path / "e.mp4", work_dir=tmp_path / "e.frames", frames=range(0, 4),
                   inputs={"x": "1"}, quiet=True)
    with pytest.raises(SceneError, match="no-such-stage"):
        run_job(spec, broken, LocalExecutor(workers=1, threads=1))
    assert not spec.output.exists() and not temporaries(tmp_path)
    n = len(job.motion.frame_times)
    spec = JobSpec(name="e", output=tmp_path / "e.mp4", work_dir=tmp_path / "e.frames",
                   frames=range(n - 2, n + 1), inputs={"x": "1"}, quiet=True)
    with pytest.raises(IndexError) as info:
        run_job(spec, job, LocalExecutor(workers=1, threads=1))
    assert "raised in worker process" in "\n".join(getattr(info.value, "__notes__", []))
    assert not spec.output.exists() and not temporaries(tmp_path)
    assert sorted(int(p.stem) for p in spec.work_dir.glob("*.png")) == [n - 2, n - 1]


def test_bad_executor_flags_are_one_line_errors(tmp_path, capsys):
    from mvrender.cli import main

    for args, needle in ((["--workers", "0"], "--workers"), (["--address", "auto"], "--address"),
                         (["--executor", "ray", "--address", "nowhere"], "--address"),
                         (["--executor", "ray", "--ray-cpus-per-actor", "0"], "--ray-cpus-per-actor"),
                         (["--threads", "0"], "--threads"), (["--audio-offset", "0.5"], "--audio-offset")):
        rc = main(["render", str(DEMO_MID), "-o", str(tmp_path / "x.mp4"), *TINY, *args])
        err = capsys.readouterr().err
        assert rc == 2, (args, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, (args, err)
        assert not (tmp_path / "x.mp4").exists() and not (tmp_path / "x.frames").exists()


def test_which_ray_addresses_are_this_machines_loopback_cluster(tmp_path, monkeypatch):
    from mvrender.video.executors import _loopback_cluster

    assert _loopback_cluster("127.0.0.1:6379") and _loopback_cluster("localhost:6379")
    assert not _loopback_cluster("10.0.0.5:6379") and not _loopback_cluster("ray://127.0.0.1:10001")
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
    assert not _loopback_cluster("auto")  # no cluster started here
    (tmp_path / "ray").mkdir()
    (tmp_path / "ray" / "ray_current_cluster").write_text("127.0.0.1:6379\n")
    assert _loopback_cluster("auto")
    (tmp_path / "ray" / "ray_current_cluster").write_text("192.0.2.7:6379\n")
    assert not _loopback_cluster("auto")
