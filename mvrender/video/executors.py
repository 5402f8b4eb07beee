"""Where frames render: worker processes on this machine, or actors on a Ray cluster.

Every worker holds one loaded scene (a FrameRenderer: the scene is loaded and the path-tracing kernel
compiled once per worker) and renders single frames on request. The job runner (jobs.py) drives both
kinds through one small interface:

    ex.start(job, max_workers)       # spawn worker processes / create actors (does not wait for them)
    ex.submit(frames)                # frames to render; the smallest pending frame always goes first
    ex.set_horizon(stop)             # start no frame >= stop (bounds the runner's reorder buffer)
    i, img = ex.next_result()        # the next finished frame (completion order): uint8 (H, W, 3),
                                     # (H, W, 4) RGBA with output.alpha, or (uint8, linear) when the
                                     # config writes EXR frames too
    ex.close(kill=False)             # stop every worker

A frame is handed out one at a time, two per worker (one rendering, one waiting) so a worker never idles
between frames. A worker that dies (killed, out of memory, crashed, its node lost) has its in-flight
frames re-queued and is replaced by a new one (which loads the scene again); a frame that has been lost
``max_retries`` + 1 times fails the job. An exception raised inside a worker (a bad scene file, a bug) is
re-raised in the caller with its own type, so an MvrenderError still prints as one line.

Workers build everything from picklable inputs (a SceneJob: the scene plan — kit, skeleton, config,
events, meter —, the Motion of the whole song, and the function that gives the Motion at sub-frame
times); no Mitsuba object crosses a process boundary. Frame ``i`` of the Motion is song frame ``i``,
so a frame's pixels depend only on the inputs and its index, whichever worker renders it, in whatever
order (the sampler seed is ``render.seed * 1_000_003 + i``).
"""

from __future__ import annotations

import heapq
import os
import pickle
import signal
import sys
import time
import traceback
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from mvrender.animation.motion import Motion
from mvrender.config import Config
from mvrender.errors import JobError, MvrenderError
from mvrender.scene.view import ScenePlan

# On one machine a second render process is worth it only to overlap one worker's serial work (the BVH
# rebuild of each sub-frame's scene update, hand-off) with the other's rendering: measured here
# (bench/scaling.py, 2 cores, preview) 2 workers x 1 thread gave 1.07x the frames/min of 1 worker x 2
# threads, while 2 workers x 2 threads (oversubscribed) gave 0.99x. So: 2 workers, the cores split.
LOCAL_WORKERS = 2
# ... but a second worker's start-up (imports, scene load, kernel, ~2-4 s on 2 cores) only pays off on a job
# with enough frames to render.
FRAMES_FOR_A_SECOND_WORKER = 48


@dataclass(frozen=True)
class SceneJob:
    """Everything a worker needs to build its FrameRenderer (all plain, picklable data).

    motion_at : a picklable function from times (T,) s to the Motion there (exact motion-blur
                sub-frames), or None (sub-frames interpolate ``motion``)
    """

    plan: ScenePlan
    motion: Motion               # the frames to render: Motion frame i is song frame first_frame + i
    motion_at: Callable[[np.ndarray], Motion] | None = None
    variant: str | None = None   # None: cuda_ad_rgb when there is a GPU, else llvm_ad_rgb
    first_frame: int = 0

    @property
    def cfg(self) -> Config:
        return self.plan.cfg


def default_local_workers(cores: int | None = None, frames: int | None = None) -> tuple[int, int]:
    """(worker processes, Dr.Jit threads per worker) for this machine and a job of ``frames`` frames:
    2 workers sharing the cores (1 for a short job or a 1-core machine)."""
    cores = machine_cores() if not cores else max(1, int(cores))
    workers = LOCAL_WORKERS if cores >= 2 else 1
    if frames is not None and frames < FRAMES_FOR_A_SECOND_WORKER:
        workers = 1
    return workers, max(1, cores // workers)


def machine_cores() -> int:
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, int(n or 1))


class FrameWorker:
    """What runs inside a worker process or a Ray actor: one loaded scene, frames on request."""

    def __init__(self, job: SceneJob, threads: int | None = None):
        from mvrender.variant import choose_variant
        from mvrender.video.frames import FrameRenderer

        variant = choose_variant(job.variant)
        if threads and not variant.startswith("cuda"):
            import drjit as dr

            dr.set_thread_count(int(threads))
        self.renderer = FrameRenderer(job.plan, job.motion, job.motion_at, variant)
        self.variant = variant
        self.first, self.n_frames = int(job.first_frame), len(job.motion.frame_times)
        out = job.cfg.output
        self.exr = np.float16 if getattr(out, "exr", False) and getattr(out, "exr_half", True) else \
            (np.float32 if getattr(out, "exr", False) else None)

    def render(self, i: int):
        """Song frame i → (H, W, 3) uint8 sRGB (rendered, denoised, tonemapped), (H, W, 4) with straight
        alpha for ``output.alpha``; with ``output.exr`` the pair (sRGB, linear float16/32: (H, W, 3) RGB or
        (H, W, 4) premultiplied RGBA) for the EXR sequence."""
        if not self.first <= i < self.first + self.n_frames:
            last = self.first + self.n_frames - 1
            raise IndexError(f"frame {i} is outside the job's frames {self.first}..{last}")
        lin, rgb = self.renderer.render(int(i) - self.first)
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        return rgb if self.exr is None else (rgb, np.ascontiguousarray(lin, dtype=self.exr))


# --------------------------------------------------------------------------------------------------
# the shared dispatcher: queue, in-flight bookkeeping, re-queue on worker death
# --------------------------------------------------------------------------------------------------


class Executor(Protocol):
    """What the job runner (jobs.run_job) drives; LocalExecutor and RayExecutor implement it."""

    name: str
    per_worker: int                 # frames handed to one worker at a time
    requeued: list[int]             # frames re-queued because their worker died

    def start(self, job: SceneJob, max_workers: int | None = None) -> None:
        """Start workers (no more than ``max_workers``) that load ``job``; does not wait for them."""

    def submit(self, frames) -> None:
        """Queue song frames to render; the smallest pending frame always goes first."""

    def set_horizon(self, stop: int | None) -> None:
        """Start no frame >= ``stop`` (None: no bound)."""

    def next_result(self) -> tuple[int, object]:
        """The next finished frame: (song frame, uint8 (H, W, 3) or (uint8, linear))."""

    def close(self, kill: bool = False) -> None:
        """Stop every worker."""

    @property
    def worker_count(self) -> int:
        """Workers running or starting now (at least 1 once started)."""


class _Dispatcher(ABC):
    """Hands frames to workers (smallest first, at most ``per_worker`` each, none >= the horizon),
    collects results, re-queues the frames of workers that die. Subclasses provide the transport."""

    name = "?"

    def __init__(self, max_retries: int = 2, per_worker: int = 2):
        self.max_retries = int(max_retries)
        self.per_worker = max(1, int(per_worker))
        self.started = False
        self._queue: list[int] = []           # heap of frames waiting
        self._queued: set[int] = set()
        self._inflight: dict[int, list[int]] = {}   # worker key → frames sent to it
        self._usable: set[int] = set()        # worker keys that take frames
        self._horizon: int | None = None
        self._results: deque = deque()
        self._lost: dict[int, int] = {}       # frame → times its worker died with it
        self.requeued: list[int] = []         # every frame re-queued after a worker died (for tests, logs)
        self.rendered = 0
        self.worker_deaths = 0
        self._error: BaseException | None = None

    # -- the interface --------------------------------------------------------------------------
    def submit(self, frames) -> None:
        for i in frames:
            i = int(i)
            if i not in self._queued:
                self._queued.add(i)
                heapq.heappush(self._queue, i)

    def set_horizon(self, stop: int | None) -> None:
        self._horizon = stop

    @property
    def worker_count(self) -> int:
        return len(self._inflight) or getattr(self, "n_workers", 1) or 1

    def next_result(self) -> tuple[int, np.ndarray]:
        """Block until a frame is finished; (song frame index, uint8 image). After a worker raised, the
        frames that finished before are still handed out (so they are kept), then the error is raised."""
        while not self._results:
            if self._error is not None:
                raise self._error
            self._fill()
            if not any(self._inflight.values()):
                if self._queue and self._horizon is not None and self._queue[0] >= self._horizon:
                    raise RuntimeError("next_result(): every queued frame is beyond the horizon")
                if not self._queue:
                    raise RuntimeError("next_result(): no frame is queued or in flight")
                if not self._usable and not self._starting():
                    raise JobError("no worker is left to render the frames")
            for event in self._poll(1.0):
                self._handle(event)
        return self._results.popleft()

    # -- internals ------------------------------------------------------------------------------
    def _fill(self) -> None:
        while self._error is None and self._queue and (self._horizon is None
                                                       or self._queue[0] < self._horizon):
            free = [k for k in self._usable if len(self._inflight[k]) < self.per_worker]
            if not free:
                return
            key = min(free, key=lambda k: (len(self._inflight[k]), k))
            i = heapq.heappop(self._queue)
            self._queued.discard(i)
            self._inflight[key].append(i)
            try:
                self._send(key, i)
            except _WorkerGone:
                self._handle(("died", key, "could not take a frame"))

    def _handle(self, event) -> None:
        kind, key = event[0], event[1]
        if kind == "frame":
            _, _, i, rgb = event
            if i in self._inflight.get(key, ()):
                self._inflight[key].remove(i)
            self.rendered += 1
            self._results.append((i, rgb))
        elif kind == "error":
            _, _, i, exc = event
            if self._error is None:
                self._error = exc
        elif kind == "died":
            self._worker_died(key, event[2])

    def _worker_died(self, key: int, why: str) -> None:
        frames = self._inflight.pop(key, [])
        self._usable.discard(key)
        self.worker_deaths += 1
        if frames:  # a worker renders its frames in the order sent: the first one was being rendered
            i = frames[0]
            self._lost[i] = self._lost.get(i, 0) + 1
            if self._lost[i] > self.max_retries:
                raise JobError(f"frame {i} was lost with its worker {self._lost[i]} times "
                               f"(last: {why}); giving up")
        self.requeued.extend(frames)
        self.submit(frames)
        self._replace(key, why)

    def _starting(self) -> bool:
        """Workers that are starting (and will take frames once they run)."""
        return False

    # -- transport (each executor provides these) --------------------------------------------------
    @abstractmethod
    def _send(self, key: int, i: int) -> None:
        """Hand frame ``i`` to worker ``key``."""

    @abstractmethod
    def _poll(self, timeout: float) -> list:
        """Finished frames and worker deaths that arrived within ``timeout`` seconds."""

    @abstractmethod
    def _replace(self, key: int, why: str) -> None:
        """Start a worker in place of the lost worker ``key``."""


class _WorkerGone(Exception):
    pass


def _portable(exc: BaseException, tb: str) -> BaseException:
    """The exception itself when it survives pickling, else a RuntimeError with its text."""
    if isinstance(exc, KeyboardInterrupt):
        exc = RuntimeError("worker interrupted")
    try:
        pickle.loads(pickle.dumps(exc))
        out = exc
    except Exception:
        out = RuntimeError(f"{type(exc).__name__}: {exc}")
    out.worker_traceback = tb  # type: ignore[attr-defined]
    return out


def _reraise(exc: BaseException, where: str) -> BaseException:
    """An exception from a worker, ready to raise here: MvrenderErrors as they are (one line),
    anything else with the worker's traceback attached as a note."""
    if isinstance(exc, MvrenderError):
        return exc
    tb = getattr(exc, "worker_traceback", "")
    if tb and hasattr(exc, "add_note"):
        exc.add_note(f"raised in {where}:\n{tb}")
    return exc


# --------------------------------------------------------------------------------------------------
# local: worker processes (multiprocessing, 'spawn': drjit is not fork-safe)
# --------------------------------------------------------------------------------------------------


def _die_with_parent(parent_pid: int) -> None:
    """Linux: the kernel SIGKILLs this process when its parent dies (even by SIGKILL)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except Exception:  # pragma: no cover
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _worker_main(conn, job: SceneJob, threads: int | None, parent_pid: int) -> None:
    """A worker process: load the scene once, then render the frames it is sent until told to stop."""
    _die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; the parent decides
    try:
        worker = FrameWorker(job, threads)
        conn.send(("ready", os.getpid(), worker.variant))
    except BaseException as exc:
        _send_quietly(conn, ("error", None, _portable(exc, traceback.format_exc())))
        return
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return  # the parent is gone
        if msg is None:
            return
        try:
            rgb = worker.render(msg)
        except BaseException as exc:
            _send_quietly(conn, ("error", msg, _portable(exc, traceback.format_exc())))
            return
        if not _send_quietly(conn, ("frame", msg, rgb)):
            return


def _send_quietly(conn, msg) -> bool:
    try:
        conn.send(msg)
        return True
    except (BrokenPipeError, EOFError, OSError):
        return False


@dataclass
class _Proc:
    proc: object
    conn: object
    pid: int | None = None
    ready: bool = False
    variant: str | None = None


class LocalExecutor(_Dispatcher):
    """Worker processes on this machine, each with its own loaded scene.

    workers : processes (None: ``default_local_workers()``: 2 on a multi-core machine, 1 for a job of fewer
              than FRAMES_FOR_A_SECOND_WORKER frames to render)
    threads : Dr.Jit threads per worker (None: the machine's cores split among the workers)
    """

    name = "local"

    def __init__(self, workers: int | None = None, threads: int | None = None, *, max_retries: int = 2,
                 per_worker: int = 2):
        super().__init__(max_retries=max_retries, per_worker=per_worker)
        self._auto = not workers
        self._auto_threads = not threads
        self.n_workers = int(workers) if workers else default_local_workers()[0]
        self.threads = int(threads) if threads else max(1, machine_cores() // self.n_workers)
        if self.n_workers < 1 or self.threads < 1:
            raise ValueError("workers and threads must be >= 1")
        self._procs: dict[int, _Proc] = {}
        self._next_key = 0
        self._job: SceneJob | None = None
        self._ctx = None
        self._max_spawns = 0

    def start(self, job: SceneJob, max_workers: int | None = None) -> None:
        import multiprocessing as mp

        if self.started:
            return
        self._ctx = mp.get_context("spawn")
        self._job = job
        n = self.n_workers
        if self._auto and max_workers is not None:
            n = min(n, default_local_workers(frames=max_workers)[0])
        n = max(1, min(n, max_workers or n))
        if self._auto_threads:  # the cores are shared among the workers that actually run
            self.threads = max(1, machine_cores() // n)
        self._max_spawns = n + 2 * (self.max_retries + 1) * n
        self.started = True
        for _ in range(n):
            self._spawn()

    @property
    def pids(self) -> list[int]:
        return [p.proc.pid for p in self._procs.values()]

    def _spawn(self) -> None:
        if self._next_key >= self._max_spawns:
            raise JobError(f"worker processes keep dying ({self.worker_deaths} so far); giving up")
        key = self._next_key
        self._next_key += 1
        parent, child = self._ctx.Pipe(duplex=True)
        p = self._ctx.Process(target=_worker_main, args=(child, self._job, self.threads, os.getpid()),
                              name=f"mvrender-worker-{key}", daemon=True)
        p.start()
        child.close()
        self._procs[key] = _Proc(proc=p, conn=parent)
        self._inflight[key] = []
        self._usable.add(key)

    def _send(self, key: int, i: int) -> None:
        try:
            self._procs[key].conn.send(int(i))
        except (BrokenPipeError, EOFError, OSError):
            raise _WorkerGone() from None

    def _poll(self, timeout: float) -> list:
        from multiprocessing.connection import wait

        waitables = {}
        for key, p in self._procs.items():
            waitables[p.conn] = key
            waitables[p.proc.sentinel] = key
        if not waitables:
            return []
        events, dead = [], []
        for obj in wait(list(waitables), timeout):
            key = waitables[obj]
            if key in dead:
                continue
            p = self._procs[key]
            try:
                while p.conn.poll():
                    events.append(self._decode(key, p.conn.recv()))
            except (EOFError, OSError):
                dead.append(key)
                continue
            if obj is p.proc.sentinel or not p.proc.is_alive():
                dead.append(key)
        for key in dead:
            p = self._procs.pop(key)
            p.proc.join(timeout=5)
            code = p.proc.exitcode
            why = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
            events.append(("died", key, f"worker process {p.proc.pid} ended ({why})"))
        return events

    def _decode(self, key: int, msg) -> tuple:
        kind = msg[0]
        if kind == "ready":
            p = self._procs[key]
            p.ready, p.pid, p.variant = True, msg[1], msg[2]
            return ("ready", key)
        if kind == "frame":
            return ("frame", key, msg[1], msg[2])
        if kind == "error":
            frame = msg[1]
            where = f"worker process {self._procs[key].proc.pid}" + (f" (frame {frame})" if frame is not None
                                                                     else " (loading the scene)")
            return ("error", key, frame, _reraise(msg[2], where))
        return ("ignored", key)

    def _replace(self, key: int, why: str) -> None:
        if self._queue or any(self._inflight.values()):
            self._spawn()

    def close(self, kill: bool = False) -> None:
        procs, self._procs = self._procs, {}
        for p in procs.values():
            if not kill:
                _send_quietly(p.conn, None)
        deadline = time.monotonic() + (10.0 if not kill else 0.0)
        for p in procs.values():
            if kill:
                p.proc.terminate()
            p.proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if p.proc.is_alive():
                p.proc.kill()
                p.proc.join(timeout=5)
            try:
                p.conn.close()
            except OSError:
                pass
        self._usable.clear()
        self._inflight.clear()


# --------------------------------------------------------------------------------------------------
# Ray: actors on a cluster
# --------------------------------------------------------------------------------------------------


class RenderActor:
    """A Ray actor: one FrameWorker. A failure while loading is kept and raised by the first render, so
    the caller sees the real exception (a SceneError stays a SceneError) instead of a dead actor."""

    def __init__(self, job: SceneJob, threads: int | None):
        self._error = None
        self._worker = None
        try:
            self._worker = FrameWorker(job, threads)
        except Exception as exc:
            self._error = _portable(exc, traceback.format_exc())

    def pid(self) -> int:
        return os.getpid()

    def variant(self) -> str | None:
        return self._worker.variant if self._worker is not None else None

    def render(self, i: int) -> np.ndarray:
        if self._error is not None:
            raise self._error
        return self._worker.render(i)


def import_ray():
    try:
        import ray  # noqa: F401
    except ImportError:
        raise JobError("the ray executor needs Ray: pip install 'mvrender[ray]' (ray==2.61.0)",
                       field="--executor") from None
    return ray


def local_ray_env() -> None:
    """Make a Ray instance started by this process listen on 127.0.0.1 only (Ray's single-machine mode;
    it must be set before ``import ray``)."""
    os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


def _loopback_cluster(address: str) -> bool:
    """Whether ``address`` (auto, host:port; not ray://) is a Ray cluster on this machine's 127.0.0.1
    (``ray start --head --node-ip-address=127.0.0.1``): joining it needs Ray's single-machine mode too."""
    if address.startswith("ray://"):
        return False
    if address == "auto":
        current = Path(os.environ.get("RAY_TMPDIR", "/tmp")) / "ray" / "ray_current_cluster"
        try:
            address = current.read_text().strip()
        except OSError:
            return False
    host = address.rpartition(":")[0]
    return host in ("127.0.0.1", "localhost", "::1")


def _loopback_only(ray) -> None:
    """ray was imported before local_ray_env() could act: apply the same setting to the loaded module."""
    try:
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = False
    except Exception:  # pragma: no cover - a Ray without this switch
        pass


def default_runtime_env() -> dict:
    """What a remote cluster gets with the job: this checkout (package + kits, poses, scenes, configs).
    The nodes need the dependencies (mitsuba, drjit, pyoidn, …) installed, like the driver."""
    from mvrender.resources import package_root

    excludes = [".venv", "out", ".git", "tests", "bench", "shared", "demo", "**/__pycache__",
                "*.mp4", "*.png", "*.exr"]
    root = package_root()
    if (root / "data").is_dir():   # an installed wheel: the package carries its data folders
        return {"py_modules": [str(root)], "excludes": excludes}
    return {"working_dir": str(root.parent), "excludes": excludes}


@dataclass
class _ActorSlot:
    handle: object
    refs: dict = field(default_factory=dict)   # ObjectRef → frame (None: the start-up probe)
    pid: int | None = None


class RayExecutor(_Dispatcher):
    """Frames distributed to Ray actors that each hold a loaded scene; results stream back.

    address        : None: use the Ray instance this process is connected to, or start one on this
                     machine (127.0.0.1 only); "auto": the cluster started here by ``ray start``;
                     "ray://host:10001": a remote cluster through Ray Client; "host:6379": a cluster
                     this machine is part of
    actors         : how many (None: as many as the cluster's CPUs (or GPUs) allow)
    cpus_per_actor : Ray CPUs per actor; also the actor's Dr.Jit threads
    gpus_per_actor : Ray GPUs per actor (> 0 for the cuda variant; fractions share a GPU)
    runtime_env    : passed to ray.init for a remote address (None: ``default_runtime_env()``)
    """

    name = "ray"

    def __init__(self, address: str | None = None, actors: int | None = None, cpus_per_actor: float = 2.0,
                 gpus_per_actor: float = 0.0, runtime_env: dict | None = None, *, max_retries: int = 3,
                 per_worker: int = 2, max_restarts: int = 0):
        super().__init__(max_retries=max_retries, per_worker=per_worker)
        if cpus_per_actor <= 0 or gpus_per_actor < 0:
            raise JobError("needs CPUs per actor > 0 and GPUs per actor >= 0", field="--ray-cpus-per-actor")
        self.address = address
        self.n_actors = int(actors) if actors else None
        self.cpus_per_actor = float(cpus_per_actor)
        self.gpus_per_actor = float(gpus_per_actor)
        self.runtime_env = runtime_env
        self.max_restarts = int(max_restarts)
        self._slots: dict[int, _ActorSlot] = {}
        self._ref_owner: dict = {}           # ObjectRef → (actor key, frame)
        self._next_key = 0
        self._owns_ray = False
        self._ray_record = None   # ray_local's record of the instance this executor started
        self._actor_cls = None
        self._job_ref = None
        self._max_actors = 0
        self._ray = None

    # -- setup ----------------------------------------------------------------------------------
    def connect(self):
        loopback = self.address is None or _loopback_cluster(self.address)
        if loopback:
            local_ray_env()
        ray = import_ray()
        self._ray = ray
        if not ray.is_initialized():
            try:
                if loopback:  # a driver on a 127.0.0.1 cluster must not announce the machine's own address
                    _loopback_only(ray)
                if self.address is None:
                    from mvrender.video import ray_local

                    ray_local.stop_leftovers()   # what a render killed with SIGKILL left running
                    # address="local": always a new instance, even when `ray start` runs a cluster here
                    ray.init(address="local", num_cpus=os.cpu_count(), include_dashboard=False,
                             _node_ip_address="127.0.0.1", log_to_driver=False, configure_logging=False)
                    self._ray_record = ray_local.record_instance()
                else:
                    env = self.runtime_env if self.runtime_env is not None else default_runtime_env()
                    ray.init(address=self.address, runtime_env=env or None, log_to_driver=False,
                             configure_logging=False)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                where = self.address or "a local Ray instance"
                raise JobError(f"cannot connect to {where}: {str(exc).splitlines()[0] if str(exc) else exc}",
                               field="--address") from None
            self._owns_ray = True
        return ray

    def cluster_actors(self) -> int:
        res = self._ray.cluster_resources()
        n = int(res.get("CPU", 0) // self.cpus_per_actor)
        if n < 1:
            raise JobError(f"the cluster has {res.get('CPU', 0):g} CPUs; {self.cpus_per_actor:g} per actor"
                           " asked", field="--ray-cpus-per-actor")
        if self.gpus_per_actor > 0:
            n = min(n, int(res.get("GPU", 0) // self.gpus_per_actor))
            if n < 1:
                raise JobError(f"the cluster has {res.get('GPU', 0):g} GPUs; {self.gpus_per_actor:g} per"
                               " actor asked", field="--ray-gpus-per-actor")
        return max(1, n)

    def start(self, job: SceneJob, max_workers: int | None = None) -> None:
        if self.started:
            return
        ray = self.connect()
        if self._owns_ray and self.address is None:  # our own instance: an actor fits on this machine
            self.cpus_per_actor = min(self.cpus_per_actor, float(os.cpu_count() or 1))
        n = self.cluster_actors()
        if self.n_actors:
            n = self.n_actors
        n = max(1, min(n, max_workers or n))
        threads = max(1, int(round(self.cpus_per_actor)))
        self._job_ref = ray.put(job)
        self._actor_cls = ray.remote(RenderActor).options(
            num_cpus=self.cpus_per_actor, num_gpus=self.gpus_per_actor, max_restarts=self.max_restarts,
            max_task_retries=0)
        self._threads = threads
        self._max_actors = n + 2 * (self.max_retries + 1) * n
        self.started = True
        for _ in range(n):
            self._new_actor()

    def _new_actor(self) -> None:
        if self._next_key >= self._max_actors:
            raise JobError(f"Ray actors keep dying ({self.worker_deaths} so far); giving up")
        key = self._next_key
        self._next_key += 1
        slot = _ActorSlot(self._actor_cls.remote(self._job_ref, self._threads))
        self._slots[key] = slot
        self._inflight[key] = []
        # frames go to an actor once it runs: one the cluster cannot place yet holds none (no stall)
        probe = slot.handle.pid.remote()
        slot.refs[probe] = None
        self._ref_owner[probe] = (key, None)

    @property
    def actors(self) -> list:
        """The live actor handles (tests kill one through ``ray.get(actor.pid.remote())``)."""
        return [s.handle for s in self._slots.values()]

    def _starting(self) -> bool:
        return any(None in s.refs.values() for s in self._slots.values())

    def inflight_of(self, actor) -> list[int]:
        for key, s in self._slots.items():
            if s.handle == actor:
                return list(self._inflight.get(key, []))
        return []

    # -- transport ------------------------------------------------------------------------------
    def _send(self, key: int, i: int) -> None:
        slot = self._slots[key]
        ref = slot.handle.render.remote(int(i))
        slot.refs[ref] = i
        self._ref_owner[ref] = (key, i)

    def _poll(self, timeout: float) -> list:
        ray = self._ray
        refs = list(self._ref_owner)
        if not refs:
            return []
        done, rest = ray.wait(refs, num_returns=1, timeout=timeout)
        if done and rest:  # collect whatever else is finished too
            more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
            done = done + more
        events = []
        for ref in done:
            key, i = self._ref_owner.pop(ref)
            slot = self._slots.get(key)
            if slot is not None:
                slot.refs.pop(ref, None)
            if i is None:  # the start-up probe
                try:
                    slot.pid = ray.get(ref)
                    events.append(("ready", key))
                except Exception as exc:  # the actor could not start: as if it died
                    events.append(("lost", key, None, type(exc).__name__, True))
                continue
            try:
                rgb = ray.get(ref)
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None)
                err = cause if isinstance(cause, BaseException) else exc
                events.append(("error", key, i, _reraise(err, f"Ray actor (frame {i})")))
                continue
            except (ray.exceptions.RayActorError, ray.exceptions.ObjectLostError,
                    ray.exceptions.WorkerCrashedError) as exc:
                events.append(("lost", key, i, type(exc).__name__,
                               isinstance(exc, ray.exceptions.ActorDiedError)))
                continue
            events.append(("frame", key, i, rgb))
        return events

    def _handle(self, event) -> None:
        if event[0] == "ready":
            if event[1] in self._slots:
                self._usable.add(event[1])
            return None
        if event[0] != "lost":
            return super()._handle(event)
        _, key, i, why, permanent = event
        if key not in self._slots:
            return  # an actor already replaced: its frames were re-queued then
        if not permanent and self.max_restarts > 0:
            # the actor restarts by itself (max_restarts): only this frame is lost
            if i in self._inflight.get(key, ()):
                self._inflight[key].remove(i)
            self._lost[i] = self._lost.get(i, 0) + 1
            if self._lost[i] > self.max_retries:
                raise JobError(f"frame {i} was lost with its Ray actor {self._lost[i]} times (last: {why}); "
                               "giving up")
            self.requeued.append(i)
            self.submit([i])
            return
        # the actor is gone: every frame it held goes back to the queue, a new actor takes its place
        slot = self._slots.pop(key)
        for ref in slot.refs:
            self._ref_owner.pop(ref, None)
        try:
            self._ray.kill(slot.handle, no_restart=True)
        except Exception:
            pass
        self._worker_died(key, f"Ray actor lost ({why})")

    def _replace(self, key: int, why: str) -> None:
        if self._queue or any(self._inflight.values()):
            self._new_actor()

    def close(self, kill: bool = False) -> None:
        ray = self._ray
        if ray is None:
            return
        for key in list(self._slots):
            slot = self._slots.pop(key)
            try:
                ray.kill(slot.handle, no_restart=True)
            except Exception:
                pass
        self._ref_owner.clear()
        self._usable.clear()
        self._inflight.clear()
        self._job_ref = None
        if self._owns_ray and ray.is_initialized():
            ray.shutdown()
            self._owns_ray = False
            from mvrender.video import ray_local

            ray_local.forget_instance(self._ray_record)
            self._ray_record = None
        self._ray = None


# --------------------------------------------------------------------------------------------------
# from the command line's words
# --------------------------------------------------------------------------------------------------


def make_executor(options) -> Executor:
    """An executor from the command line's words (checked here: a bad value is one line, exit 2).

    options : a ``pipeline.ExecutorOptions`` (kind, workers, threads, address, ray_cpus_per_actor,
              ray_gpus_per_actor)
    """
    kind, workers, threads, address = options.kind, options.workers, options.threads, options.address
    ray_cpus_per_actor, ray_gpus_per_actor = options.ray_cpus_per_actor, options.ray_gpus_per_actor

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
            raise MvrenderError(f"needs a number >= 0, got {ray_gpus_per_actor}",
                                field="--ray-gpus-per-actor")
        if address is not None and not _ray_address_ok(address):
            raise MvrenderError(f"expected auto, host:port or ray://host:port, got {address!r}",
                                field="--address")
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
