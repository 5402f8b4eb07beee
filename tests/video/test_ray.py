"""The Ray executor on a real local Ray cluster bound to 127.0.0.1: same pixels as the local executor, and a
killed actor's frames are re-queued (every frame exactly once)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # Ray's single-machine mode: 127.0.0.1 only
ray = pytest.importorskip("ray")

from mvrender.video.jobs import JobSpec, run_job  # noqa: E402
from mvrender.video.mux import probe_video, read_video_frames  # noqa: E402
from tests.video.test_jobs import DEMO_MID, DEMO_WAV, REPO, TINY, _job, assert_same_frames, pngs, temporaries  # noqa: E402,E501

pytestmark = pytest.mark.slow
N = 24


@pytest.fixture(scope="module")
def cluster():
    started = not ray.is_initialized()
    if started:
        # address="local": a new instance even if a `ray start` cluster runs on this machine
        ray.init(address="local", num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
                 log_to_driver=False, configure_logging=False)
    assert {n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]} == {"127.0.0.1"}
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def job():
    return _job()


@pytest.fixture(scope="module")
def local_run(tmp_path_factory, job):
    from mvrender.video.executors import LocalExecutor

    d = tmp_path_factory.mktemp("local")
    spec = JobSpec(name="l", output=d / "l.mp4", work_dir=d / "l.frames", frames=range(0, N),
                   inputs={"x": "1"}, quiet=True)
    run_job(spec, job, LocalExecutor(workers=2), audio_path=DEMO_WAV)
    return pngs(spec.work_dir), read_video_frames(spec.output)


def test_ray_frames_equal_local_frames(cluster, tmp_path, job, local_run):
    from mvrender.video.executors import RayExecutor

    spec = JobSpec(name="r", output=tmp_path / "r.mp4", work_dir=tmp_path / "r.frames", frames=range(0, N),
                   inputs={"x": "1"}, quiet=True)
    ex = RayExecutor(actors=3, cpus_per_actor=1)  # the cluster has 2 CPUs: the third actor never starts
    res = run_job(spec, job, ex, audio_path=DEMO_WAV)
    assert res.rendered == N and not res.requeued  # ... and held no frame, so nothing waited for it
    frames, video = local_run
    assert_same_frames(pngs(spec.work_dir), frames)  # bit-identical (box filter; see PERF/README)
    assert np.array_equal(read_video_frames(spec.output), video)
    assert not temporaries(tmp_path)
    assert not ex.actors  # the actors were let go; the cluster is the caller's


def test_a_killed_actor_has_its_frames_requeued(cluster, tmp_path, job, local_run):
    from mvrender.video.executors import RayExecutor

    spec = JobSpec(name="k", output=tmp_path / "k.mp4", work_dir=tmp_path / "k.frames", frames=range(0, N),
                   inputs={"x": "1"}, quiet=True)
    ex = RayExecutor(actors=2, cpus_per_actor=1)
    killed = []

    def killer():
        deadline = time.monotonic() + 120
        pids = {}
        while time.monotonic() < deadline and not killed:
            actors = ex.actors
            if len(actors) == 2 and not pids:  # (an actor answers after the frames it already holds)
                pids = {a: ray.get(a.pid.remote(), timeout=60) for a in actors}
            if pids and ex.rendered >= 4:
                for actor, pid in pids.items():
                    held = ex.inflight_of(actor)
                    if held:
                        os.kill(pid, signal.SIGKILL)
                        killed.append((pid, held))
                        return
            time.sleep(0.002)

    t = threading.Thread(target=killer)
    t.start()
    written = []
    import mvrender.video.jobs as jobs

    real_write = jobs.write_frame

    def counting_write(path, rgb):
        written.append(int(path.stem))
        real_write(path, rgb)

    jobs.write_frame = counting_write
    try:
        res = run_job(spec, job, ex, audio_path=DEMO_WAV)
    finally:
        jobs.write_frame = real_write
        t.join()
    assert killed, "no actor held a frame when we looked"
    assert res.requeued, f"killed actor {killed[0][0]} holding {killed[0][1]}, yet nothing was re-queued"
    assert ex.worker_deaths >= 1
    assert sorted(written) == list(range(N))  # every frame exactly once
    assert probe_video(spec.output).n_frames == N
    frames, video = local_run
    assert_same_frames(pngs(spec.work_dir), frames)
    assert np.array_equal(read_video_frames(spec.output), video)


def test_cli_executor_ray_starts_a_loopback_instance(tmp_path, local_run):
    """`--executor ray` with no --address: mvrender starts (and stops) a Ray instance on 127.0.0.1."""
    out = tmp_path / "c.mp4"
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
    r = subprocess.run([sys.executable, "-m", "mvrender", "render", str(DEMO_MID), "--audio", str(DEMO_WAV),
                        "-o", str(out), "--frames", f"0:{N}", "--executor", "ray", "--workers", "2",
                        "--ray-cpus-per-actor", "1", *TINY], capture_output=True, text=True, cwd=REPO,
                       timeout=600, env=env)
    assert r.returncode == 0, r.stderr
    assert_same_frames(pngs(tmp_path / "c.frames"), local_run[0])
    assert probe_video(out).n_frames == N


def test_leftovers_of_a_dead_render_are_stopped_and_named(tmp_path, monkeypatch):
    """A record whose render is gone: its processes still running are stopped (SIGTERM), named in one
    warning, and the record removed; a record of a render still running is left alone."""
    import json

    from mvrender.video import ray_local

    monkeypatch.setenv("MVRENDER_CACHE_DIR", str(tmp_path))
    folder = tmp_path / "ray"
    folder.mkdir()
    gone = subprocess.Popen(["true"])
    gone.wait()
    leftover = subprocess.Popen(["sleep", "600"])
    try:
        start = ray_local._stat(leftover.pid)[1]
        (folder / "dead.json").write_text(json.dumps({"driver": [gone.pid, 1],
                                                      "processes": [[leftover.pid, start]]}))
        me = [os.getpid(), ray_local._stat(os.getpid())[1]]
        (folder / "live.json").write_text(json.dumps({"driver": me, "processes": [[leftover.pid, start]]}))
        with pytest.warns(RuntimeWarning, match=f"stopped 1 Ray processes .*pids {leftover.pid}"):
            assert ray_local.stop_leftovers(grace_s=5.0) == [leftover.pid]
        assert leftover.wait(timeout=10) == -signal.SIGTERM
        assert sorted(p.name for p in folder.iterdir()) == ["live.json"]
    finally:
        leftover.kill()


def test_ray_processes_a_sigkilled_render_left_are_stopped_by_the_next_run(tmp_path):
    """SIGKILL cannot let a render stop its Ray instance; the next render that starts one stops them."""
    import json

    from mvrender.video import ray_local

    cache = tmp_path / "cache"
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "MVRENDER_CACHE_DIR": str(cache)}
    cmd = [sys.executable, "-m", "mvrender", "render", str(DEMO_MID), "-o", str(tmp_path / "k.mp4"),
           "--executor", "ray", "--workers", "1", "--ray-cpus-per-actor", "1", *TINY]
    proc = subprocess.Popen([*cmd, "--frames", "0:300"], cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    while not list((tmp_path / "k.frames").glob("0*.png")):   # Ray is up and an actor renders
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the render did not start"
        time.sleep(0.2)
    records = list((cache / "ray").glob("*.json"))
    assert len(records) == 1
    procs = json.loads(records[0].read_text())["processes"]
    os.kill(proc.pid, signal.SIGKILL)   # only the render itself: its Ray processes are left running
    proc.wait(timeout=30)
    time.sleep(1.0)
    def alive(pids):
        return [p for p, start in pids if (st := ray_local._stat(p)) is not None and st[1] == start]

    left = alive(procs)
    assert left, "nothing was left running to test the clean-up on"
    r = subprocess.run([*cmd, "--frames", "0:2", "--force"], cwd=REPO, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    # Ray's own processes may notice the dead driver and exit by themselves before the next run looks
    # (seen under load): then there is nothing to stop and nothing to say, so what the run says is not
    # asserted here but in test_leftovers_of_a_dead_render_are_stopped_and_named, without a race
    assert not [p for p in left if ray_local._stat(p) is not None]
    assert not list((cache / "ray").glob("*.json"))   # the second run's own record went with its Ray
