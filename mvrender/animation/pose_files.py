"""The pose library on disk: ``<profile>.<kit>.toml`` files, readable and editable by hand (degrees per
joint), loaded when they were solved for exactly the same inputs, else solved again and stored.

Each pose entry holds its joint angles and ``solved``, a short hash of the angles the solver wrote. An
entry whose angles no longer match that hash was edited by hand: it is used as it is and kept when the
library is solved again. A file records ``key``, a hash of everything the solve depends on (kit geometry
and events, body, grips, stroke height, solver version).

Where: the shipped ``poses/`` folder (``resources.data_dir``), and a copy under the user cache dir
(``resources.cache_dir() / "poses"``) for libraries solved where the shipped folder is not writable (an
installed wheel). A library is read from the first of the two whose key matches and written to the
shipped folder when it can be, else to the cache.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path

import numpy as np
import tomli_w

from mvrender.animation.kinematics import forward_kinematics
from mvrender.animation.kit import Kit, Piece
from mvrender.animation.poses import (
    STROKE_HEIGHT,
    Pose,
    PoseLibrary,
    assemble_library,
    base_angles,
    chain_of,
    skeleton_for,
    solve_library,
    solve_pose,
)
from mvrender.animation.skeleton import Proportions
from mvrender.errors import KitError
from mvrender.fsio import write_text_atomic
from mvrender.resources import cache_dir, data_dir, is_writable

SOLVER_VERSION = "5"
LIMBS = ("L", "R", "LF", "RF")


def library_key(kit: Kit, proportions: Proportions, stroke_height: float, grips: dict[str, str]) -> str:
    """Hash of everything a solve depends on: kit geometry and events, body, grips, stroke height, solver
    (not the pieces' finishes and heads)."""
    h = hashlib.sha256()
    h.update(kit.spec.model_dump_json(include={"pieces", "events", "pedals", "throne"},
                                      exclude={"pieces": {"__all__": Piece.LOOK_FIELDS}}).encode())
    h.update(repr((proportions, stroke_height, sorted(grips.items()), SOLVER_VERSION)).encode())
    return h.hexdigest()[:16]


def _angles_hash(angles: list[list[float]]) -> str:
    return hashlib.sha256(repr([[round(x, 5) for x in row] for row in angles]).encode()).hexdigest()[:10]


def library_path(kit: Kit, profile: str, directory: Path | None = None) -> Path:
    """The shipped file of (kit, profile) (or the one in ``directory``)."""
    return (directory or data_dir("poses")) / f"{profile}.{kit.name}.toml"


def cached_library_path(kit: Kit, profile: str, key: str) -> Path:
    """The user cache's file of (kit, profile) solved for ``key``: named by content, so two kits of one name
    (a user's copy of a shipped kit with a piece moved) each keep their own library."""
    return cache_dir() / "poses" / f"{profile}.{kit.name}.{key}.toml"


def is_shipped(kit: Kit, profile) -> bool:
    """Whether the kit's and the profile's files are the ones in mvrender's own data folders."""
    def inside(path, folder: str) -> bool:
        return path is not None and Path(path).resolve().parent == data_dir(folder).resolve()
    shipped_profile = profile is None or profile.path is None or inside(profile.path, "poses")
    return inside(kit.path, "kits") and shipped_profile


def _places(kit: Kit, profile, key: str, directory: Path | None) -> list[Path]:
    """Where a library is looked for, in order: an explicit ``directory`` only; else the shipped file (for
    the shipped kits and profiles), then the cache's file for this content."""
    name = _profile_terms(profile)[0]
    if directory is not None:
        return [library_path(kit, name, directory)]
    cached = cached_library_path(kit, name, key)
    return [library_path(kit, name), cached] if is_shipped(kit, profile) else [cached]


def _target(kit: Kit, profile, places: list[Path], directory: Path | None, resolve: bool) -> Path:
    """Where a solved library is written: ``directory``; the shipped file only for ``poses solve`` of a
    shipped kit and profile in a writable checkout; else the cache (a render never rewrites shipped files)."""
    if directory is not None:
        return places[0]
    if resolve and is_shipped(kit, profile) and is_writable(places[0].parent):
        return places[0]
    return places[-1]


def save_library(lib: PoseLibrary, kit: Kit, path: Path, key: str, profile: str = "default") -> None:
    doc: dict = {"kit": kit.name, "profile": profile, "key": key,
                 "note": ("solved by `mvrender poses solve`; angles in degrees (rx, rz, ry) per joint. "
                          "Edit any entry's angles by hand: the edit is used and kept when re-solving.")}
    for name, table in (("down", lib.down), ("up", lib.up)):
        doc[name] = {}
        for (limb, t), pose in sorted(table.items()):
            rows = [[round(float(x), 5) for x in pose.angles[k]] for k in range(len(pose.angles))]
            entry = {j: rows[k] for k, j in enumerate(chain_of(limb))}
            entry["error_mm"] = round(pose.error * 1000.0, 4)
            entry["solved"] = "edited" if pose.edited else _angles_hash(rows)
            doc[name][f"{limb}.{t}"] = entry
    doc["head"] = {t: {"neck": [round(float(x), 4) for x in a[0]], "head": [round(float(x), 4) for x in a[1]]}
                   for t, a in sorted(lib.head.items())}
    write_text_atomic(path, _dump(doc))


def _dump(doc: dict) -> str:
    """TOML with one line per joint, so a pose is easy to read and edit by hand."""
    lines = []
    for k, v in doc.items():
        if not isinstance(v, dict):
            lines.append(f"{k} = {tomli_w.dumps({'v': v})[4:].strip()}")
    for section, table in doc.items():
        if not isinstance(table, dict):
            continue
        for key, entry in table.items():
            lines.append(f'\n[{section}."{key}"]')
            for name, value in entry.items():
                if isinstance(value, list):
                    value = "[" + ", ".join(f"{x:.5f}".rstrip("0").rstrip(".") if x else "0.0"
                                            for x in value) + "]"
                else:
                    value = tomli_w.dumps({"v": value})[4:].strip()
                lines.append(f'"{name}" = {value}' if "." in name else f"{name} = {value}")
    return "\n".join(lines) + "\n"


def read_library_file(path: Path) -> tuple[dict | None, dict[tuple[str, str, str], np.ndarray]]:
    """(the document or None, hand-edited poses in it)."""
    if not path.exists():
        return None, {}
    try:
        doc = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as exc:
        raise KitError(f"cannot read the pose library: {exc}", path=path) from None
    edited = {}
    for name in ("down", "up"):
        for k, entry in doc.get(name, {}).items():
            limb, _, t = k.partition(".")
            if limb not in LIMBS:
                raise KitError(f"unknown limb {limb!r} (L, R, LF, RF)", path=path, field=f"{name}.{k}")
            try:
                rows = [[float(x) for x in entry[j]] for j in chain_of(limb)]
            except (KeyError, TypeError, ValueError) as exc:
                raise KitError(f"expected [rx, rz, ry] degrees for every joint of {limb} ({exc})",
                               path=path, field=f"{name}.{k}") from None
            if any(len(r) != 3 for r in rows):
                raise KitError("expected three angles [rx, rz, ry] per joint", path=path, field=f"{name}.{k}")
            if entry.get("solved") == "edited" or entry.get("solved") != _angles_hash(rows):
                edited[(name, limb, t)] = np.array(rows)
    return doc, edited


def load_library(kit: Kit, path: Path, key: str, proportions: Proportions | None,
                 grips: dict[str, str] | None = None) -> PoseLibrary | None:
    """The stored library if it was solved for exactly these inputs, else None."""
    doc, _ = read_library_file(path)
    if doc is None or doc.get("key") != key:
        return None
    try:
        tables: dict[str, dict] = {"down": {}, "up": {}}
        for name, table in tables.items():
            for k, entry in doc[name].items():
                limb, t = k.split(".", 1)
                angles = np.array([entry[j] for j in chain_of(limb)], dtype=np.float64)
                table[(limb, t)] = Pose(angles=angles, error=entry["error_mm"] / 1000.0,
                                        edited=entry.get("solved") == "edited")
        head = {t: np.array([entry["neck"], entry["head"]], dtype=np.float64)
                for t, entry in doc["head"].items()}
    except (KeyError, ValueError, TypeError):
        return None
    return assemble_library(kit, proportions, grips, tables["down"], tables["up"], head)


def library_file(kit: Kit, profile=None, directory: Path | None = None) -> Path | None:
    """The file the library of (kit, profile) is loaded from now (its key matches), or None."""
    name, proportions, grips, height = _profile_terms(profile)
    key = library_key(kit, proportions, height, grips)
    for path in _places(kit, profile, key, directory):
        doc, _ = read_library_file(path)
        if doc is not None and doc.get("key") == key:
            return path
    return None


def pose_library(kit: Kit, profile=None, directory: Path | None = None, *,
                 resolve: bool = False) -> PoseLibrary:
    """The pose library for (kit, profile): loaded from its file, or solved (keeping hand edits) and saved.

    profile: a Profile (see profile.py), or None for the default body, matched grip, default stroke height.
    """
    name, proportions, grips, height = _profile_terms(profile)
    key = library_key(kit, proportions, height, grips)
    places = _places(kit, profile, key, directory)
    if not resolve:
        for path in places:
            lib = load_library(kit, path, key, proportions, grips)
            if lib is not None:
                return lib
    check_reach(kit, proportions, grips)
    target = _target(kit, profile, places, directory, resolve)
    edits_from = next((p for p in [target, *places] if p.exists()), target)   # hand edits are kept
    _, edited = read_library_file(edits_from)
    lib = solve_library(kit, proportions, height, grips, keep=edited)
    _check_contact(kit, lib)
    try:
        save_library(lib, kit, target, key, name)
    except OSError:
        return lib  # nowhere to write: it still renders, and solves again next time
    # the poses as stored (5 decimals): this run moves exactly as every later run that loads them
    return load_library(kit, target, key, proportions, grips) or lib


REACH_SLACK = 0.25       # metres the torso can lean and the clavicle lift towards a piece
CONTACT_TOLERANCE = 2e-3   # metres: a solved DOWN pose whose stick tip or foot misses by more is refused


def check_reach(kit: Kit, proportions: Proportions | None, grips: dict[str, str] | None) -> None:
    """Before solving: every piece a hand plays is within an arm and a stick of that shoulder (KitError
    naming the piece, its distance and the reach otherwise)."""
    sk = skeleton_for(kit, proportions, grips)
    p = sk.proportions
    world = forward_kinematics(sk.parents, sk.offsets, base_angles(sk)[None])[0]
    reach = p.upper_arm + p.forearm + p.hand + p.stick_tip + REACH_SLACK
    for t, ev in kit.events.items():
        for limb in (h for h in ev.limbs if h in ("L", "R")):
            shoulder = world[sk.index(f"shoulder.{limb}"), :3, 3]
            d = float(np.linalg.norm(kit.hit_point(t) - shoulder))
            if d > reach:
                raise KitError(f"{ev.piece} is out of reach: its {t} hit point is {d:.2f} m from the "
                               f"{'left' if limb == 'L' else 'right'} shoulder, and an arm with its stick "
                               f"reaches {reach:.2f} m", path=kit.path, field=f"pieces.{ev.piece}.position")


def _check_contact(kit: Kit, lib: PoseLibrary) -> None:
    """After solving: no DOWN pose misses its hit point by more than CONTACT_TOLERANCE (KitError)."""
    (limb, t), pose = max(lib.down.items(), key=lambda kv: kv[1].error)
    if pose.error > CONTACT_TOLERANCE:
        piece = kit.events[t].piece
        raise KitError(f"{piece} is out of reach: the best {limb} pose for {t} misses its hit point by "
                       f"{pose.error * 1000:.0f} mm (at most {CONTACT_TOLERANCE * 1000:.0f} mm)",
                       path=kit.path, field=f"pieces.{piece}.position")


def _profile_terms(profile) -> tuple[str, Proportions, dict[str, str], float]:
    """(name, body proportions, grips, stroke height) of a Profile, or the defaults for None."""
    if profile is None:
        return "default", Proportions(), {"L": "matched", "R": "matched"}, STROKE_HEIGHT
    return profile.name, profile.proportions, profile.grips, profile.spec.stroke_height


def edit_pose(kit: Kit, profile, table: str, limb: str, event_type: str, angles: np.ndarray) -> Path:
    """Write one pose of (kit, profile)'s library file as a hand edit: ``angles`` (C, 3) degrees for the
    limb's chain (``chain_of(limb)``), marked ``solved = "edited"`` so a later solve keeps it. The library
    is solved and stored first if it has no file yet. Returns the file (written atomically)."""
    path = library_file(kit, profile)
    if path is None:
        pose_library(kit, profile)
        path = library_file(kit, profile)
    if path is None:
        raise KitError("the pose library could not be stored anywhere (no writable poses folder)")
    rows = [[round(float(x), 5) for x in row] for row in np.asarray(angles, dtype=np.float64)]
    _rewrite_entry(path, table, limb, event_type, rows, "edited")
    return path


def revert_pose(kit: Kit, profile, table: str, limb: str, event_type: str) -> Path:
    """Undo a hand edit: the pose of (table, limb, event type) solved again (``poses.solve_pose``, as a
    full solve would) and stored in the library's file, no longer marked as edited. Returns the file."""
    path = library_file(kit, profile)
    if path is None:
        pose_library(kit, profile)
        path = library_file(kit, profile)
    doc, _ = read_library_file(path)
    _entry(doc, path, table, limb, event_type)
    _, proportions, grips, height = _profile_terms(profile)
    down, up = solve_pose(kit, limb, event_type, proportions, height, grips)
    pose = down if table == "down" else up
    rows = [[round(float(x), 5) for x in row] for row in pose.angles]
    _rewrite_entry(path, table, limb, event_type, rows, _angles_hash(rows), error_mm=pose.error * 1000.0)
    return path


def _entry(doc: dict | None, path: Path, table: str, limb: str, event_type: str) -> dict:
    key = f"{limb}.{event_type}"
    if doc is None or table not in ("down", "up") or key not in doc.get(table, {}):
        raise KitError(f"no pose {key} in the {table} table", path=path, field=f"{table}.{key}")
    return doc[table][key]


def _rewrite_entry(path: Path, table: str, limb: str, event_type: str, rows: list[list[float]],
                   solved: str, error_mm: float | None = None) -> None:
    """The file at ``path`` again with one entry's angles ``rows``, its ``solved`` mark (and its contact
    error, mm)."""
    doc, _ = read_library_file(path)
    entry = _entry(doc, path, table, limb, event_type)
    chain = chain_of(limb)
    if len(rows) != len(chain) or any(len(r) != 3 for r in rows):
        raise KitError(f"expected {len(chain)} rows of [rx, rz, ry] degrees ({', '.join(chain)})",
                       path=path, field=f"{table}.{limb}.{event_type}")
    for joint, row in zip(chain, rows):
        entry[joint] = row
    entry["solved"] = solved
    if error_mm is not None:
        entry["error_mm"] = round(float(error_mm), 4)
    write_text_atomic(path, _dump(doc))
