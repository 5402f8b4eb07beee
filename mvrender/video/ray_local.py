"""The Ray instance a render starts on this machine, and what a killed render left of one.

``ray.init(address="local")`` starts Ray's processes (GCS server, raylet, agents, workers) as children of
the render. A render killed with SIGKILL cannot stop them: they keep running, one of them listening on
127.0.0.1. So a render that starts its own instance records the instance's processes (pid and start time,
from /proc) in the cache (``resources.cache_dir() / "ray"``), removes the record when it shuts Ray down,
and before starting a new instance stops the processes of every record whose render is gone.
"""

from __future__ import annotations

import json
import os
import signal
import time
import warnings
from pathlib import Path

from mvrender.fsio import write_text_atomic
from mvrender.resources import cache_dir


def _records_dir() -> Path:
    return cache_dir() / "ray"


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of a live process, or None."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()   # after "pid (comm) "
    if fields[0] == "Z":
        return None
    return int(fields[1]), int(fields[19])


def _descendants(roots: set[int]) -> set[int]:
    """Every live process below ``roots`` (the roots excluded)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and (st := _stat(int(entry.name))) is not None:
            children.setdefault(st[0], []).append(int(entry.name))
    found, todo = set(), list(roots)
    while todo:
        for c in children.get(todo.pop(), ()):
            if c not in found:
                found.add(c)
                todo.append(c)
    return found


def record_instance() -> Path | None:
    """Record this process's Ray processes (call right after ``ray.init`` started a local instance)."""
    me = os.getpid()
    procs = [[pid, st[1]] for pid in sorted(_descendants({me})) if (st := _stat(pid)) is not None]
    if not procs or _stat(me) is None:
        return None
    path = _records_dir() / f"{me}-{_stat(me)[1]}.json"
    try:
        write_text_atomic(path, json.dumps({"driver": [me, _stat(me)[1]], "processes": procs}))
    except OSError:
        return None
    return path


def forget_instance(path: Path | None) -> None:
    if path is not None:
        path.unlink(missing_ok=True)


def stop_leftovers(grace_s: float = 3.0) -> list[int]:
    """Stop the Ray processes of every recorded instance whose render is no longer running; the pids."""
    folder = _records_dir()
    if not folder.is_dir():
        return []
    stopped: list[int] = []
    for record in folder.glob("*.json"):
        try:
            doc = json.loads(record.read_text())
            driver_pid, driver_start = doc["driver"]
            procs = {int(p): int(s) for p, s in doc["processes"]}
        except (OSError, ValueError, KeyError, TypeError):
            record.unlink(missing_ok=True)
            continue
        driver = _stat(driver_pid)
        if driver is not None and driver[1] == driver_start:
            continue   # that render is still running
        alive = {p for p, start in procs.items() if (st := _stat(p)) is not None and st[1] == start}
        victims = alive | _descendants(alive)
        stopped += _terminate(victims, grace_s)
        record.unlink(missing_ok=True)
    if stopped:
        warnings.warn(f"mvrender: stopped {len(stopped)} Ray processes that a killed render had left running "
                      f"(pids {', '.join(map(str, sorted(stopped)))})", RuntimeWarning)
    return stopped


def _terminate(pids: set[int], grace_s: float) -> list[int]:
    """SIGTERM, then SIGKILL what is still there after ``grace_s``; the pids signalled."""
    sent = []
    for pid in pids:
        try:
            os.kill(pid, signal.SIGTERM)
            sent.append(pid)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace_s
    while time.monotonic() < deadline and any(_stat(p) is not None for p in sent):
        time.sleep(0.05)
    for pid in sent:
        if _stat(pid) is not None:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    return sent
