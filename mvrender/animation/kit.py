"""The drum kit model (paper section 2.4, extended): pieces, geometry, event types, hand parameters.

A kit is data (``kits/<name>.toml``), loaded once into a frozen :class:`Kit`. Geometry is in metres,
right-handed, +Y up; the drummer sits near the origin and faces -Z, so the drummer's right is +X.

Piece frame: origin at the centre of the playing surface (top head of a drum, batter head of the kick,
the top face of a cymbal at its centre), local +Y the surface normal (pointing at the player),
local +Z pointing from the piece towards the drummer (within the surface plane).
"""

from __future__ import annotations

import math
from functools import cached_property
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import pydantic

from mvrender.errors import KitError
from mvrender.resources import data_dir
from mvrender.tomlio import Frozen, read_toml, validate

PieceKind = Literal["kick", "snare", "tom", "floortom", "hihat", "cymbal", "cowbell"]
Zone = Literal["centre", "rim", "bell", "bow", "edge"]
LimbName = Literal["L", "R", "LF", "RF"]
Vec3 = tuple[float, float, float]
Finish = Literal["lacquer", "sparkle", "wood", "wrap", "traditional", "brilliant"]
DRUM_FINISHES = ("lacquer", "sparkle", "wood", "wrap")
CYMBAL_FINISHES = ("traditional", "brilliant")
HeadKind = Literal["coated", "clear", "black"]


class Piece(Frozen):
    kind: PieceKind
    diameter: float = pydantic.Field(gt=0.05, lt=1.2, description="metres")
    depth: float = pydantic.Field(0.0, ge=0.0, lt=1.0, description="shell depth, metres (drums)")
    position: Vec3 = pydantic.Field(description="centre of the playing surface, metres")
    tilt: tuple[float, float] = pydantic.Field(
        (0.0, 0.0), description="degrees: [towards the drummer, towards the drummer's right]")
    material: str = "lacquer.red"
    stand: bool = True
    mesh: str | None = pydantic.Field(None, description="optional mesh file (OBJ/PLY/GLB) for the piece")
    # cymbals
    eta: float | None = pydantic.Field(None, gt=0.0, lt=1.0, description="vibration decay per second")
    alpha_max: float | None = pydantic.Field(None, ge=0.0, le=45.0, description="degrees")
    beta: float | None = pydantic.Field(None, gt=0.0, description="rad/s")
    open_gap: float = pydantic.Field(0.018, ge=0.0, lt=0.1, description="hi-hat: top lift when open, m")
    # the look (not the geometry: a pose library does not depend on it)
    finish: Finish | None = pydantic.Field(
        None, description="drums: lacquer, sparkle, wood, wrap; cymbals: traditional, brilliant; "
                           "replaces material")
    colour: str | None = pydantic.Field(None, pattern=r"^#[0-9a-fA-F]{6}$",
                                        description='the finish colour, "#rrggbb" (sRGB)')
    bell: Literal["smooth", "hammered"] = "smooth"
    head: HeadKind | None = pydantic.Field(None, description="drums: the batter head (default coated)")
    reso_head: HeadKind | None = pydantic.Field(
        None, description="drums: the resonant head (default black on a kick, clear on a tom, else coated)")
    front_head: str | None = pydantic.Field(
        None, description="kick: an image (PNG with alpha) on the front head, relative to the kit file")

    LOOK_FIELDS: ClassVar[frozenset[str]] = frozenset({"finish", "colour", "bell", "head", "reso_head",
                                                       "front_head"})


class EventSpec(Frozen):
    piece: str
    zone: Zone = "centre"
    hand: Literal[-1, 1] = 1
    min_time_gap: float = pydantic.Field(0.15, gt=0.0, lt=5.0, description="seconds")
    el: float = pydantic.Field(0.5, ge=0.0, le=1.0, description="elasticity")
    limbs: tuple[LimbName, ...] = ("L", "R")
    stick_angle: float | None = pydantic.Field(None, ge=-30.0, le=60.0, description="degrees to the surface")


class Params(Frozen):
    delta: float = pydantic.Field(0.10, gt=0.0, lt=1.0, description="seconds between stroke key frames")
    a: float = pydantic.Field(0.5, gt=0.0, lt=1.0, description="fraction of a gap spent travelling")
    rho: float = pydantic.Field(0.02, gt=0.0, lt=1.0, description="pair-preference decay per second")
    eta: float = pydantic.Field(0.02, gt=0.0, lt=1.0, description="cymbal vibration decay per second")
    alpha_max: float = pydantic.Field(6.0, ge=0.0, le=45.0, description="cymbal amplitude, degrees")
    beta: float = pydantic.Field(18.0, gt=0.0, description="cymbal angular frequency, rad/s")
    double_pedal: bool = False


class Throne(Frozen):
    position: tuple[float, float] = (0.0, 0.12)
    height: float = pydantic.Field(0.55, gt=0.3, lt=0.9)


class Pedal(Frozen):
    """A foot pedal: footboard hinged at the heel; for the kick also a beater on an axle."""

    piece: str
    foot: Literal["LF", "RF"]
    x: float


class KitFile(Frozen):
    name: str
    description: str = ""
    note_map: str = "notemap-gm.toml"
    params: Params = Params()
    throne: Throne = Throne()
    pieces: dict[str, Piece]
    events: dict[str, EventSpec]
    aliases: dict[str, str] = {}
    notes: dict[str, str] = pydantic.Field({}, description="note number → event type overrides")
    pairs: dict[str, float] = pydantic.Field({}, description='"A B" → [-1, 1]: -1 A left/B right')
    pedals: dict[str, Pedal] = {}
    mirror_of: str | None = None


ZONE_RADIUS = {"centre": 0.22, "rim": 0.98, "bell": 0.12, "bow": 0.62, "edge": 0.92}
DEFAULT_STICK_ANGLE = {"centre": 14.0, "rim": 6.0, "bell": 28.0, "bow": 12.0, "edge": 4.0}
BEATER_LENGTH = 0.21        # axle to beater-head centre, metres
BEATER_AXLE_HEIGHT = 0.12   # metres above the floor
BEATER_AXLE_GAP = 0.10      # axle distance in front of the kick batter head, metres
BEATER_RADIUS = 0.03
FOOTBOARD_LENGTH = 0.30
FOOTBOARD_UP_DEG = 24.0      # footboard angle to the floor at rest
FOOTBOARD_DOWN_DEG = 10.0    # pressed
FOOT_BALL_ON_BOARD = 0.21   # metres from the heel hinge to where the ball of the foot presses
FOOT_SOLE = 0.03            # metres from the board surface to the toe joint (sole thickness)
BEATER_REST_DEG = 32.0       # beater tilted back towards the drummer at rest
CYMBAL_KINDS = ("cymbal", "hihat")
DRUM_KINDS = ("kick", "snare", "tom", "floortom")
CYMBAL_THICKNESS = 0.002


def cymbal_top(diameter: float, r: float | np.ndarray) -> float | np.ndarray:
    """Height (local Y, metres) of a cymbal's top surface at radius ``r``: a bell, then a drooping bow.

    The profile that both the meshes and the hit points use: a cos² bell of radius 0.2·R and height
    0.06·R, then a straight bow falling 0.07 m per metre towards the edge.
    """
    radius = 0.5 * diameter
    rb, hb = 0.2 * radius, 0.06 * radius
    r = np.asarray(r, dtype=np.float64)
    bell = hb * np.cos(0.5 * np.pi * np.minimum(r, rb) / rb) ** 2
    out = np.where(r < rb, bell, -0.07 * (r - rb))
    return float(out) if out.ndim == 0 else out


def kit_file(kit_path: Path, name: str, field: str, *, shipped: bool = False) -> Path:
    """A file a kit names (its note map, a mesh, an image), which must lie in the kit file's folder: an
    absolute path, a ``..`` or a link that leads out of it is refused (KitError naming the kit and the
    field), so a kit from someone else cannot make mvrender open any file. ``shipped``: a plain file name
    missing there is taken from mvrender's own kits/ (a user's copy of a shipped kit keeps working)."""
    folder = Path(kit_path).resolve().parent
    relative = Path(name)
    full = (folder / relative).resolve()
    if relative.is_absolute() or ".." in relative.parts or not full.is_relative_to(folder):
        raise KitError(f"{name!r} must be a file in the kit's own folder ({folder}), not a path out of it",
                       path=kit_path, field=field)
    if shipped and not full.exists() and len(relative.parts) == 1 and (data_dir("kits") / relative).is_file():
        return data_dir("kits") / relative
    return full


def _check_image(path: Path, kit_path: Path, field: str) -> None:
    """KitError (naming the kit file and ``field``) unless ``path`` is an image Pillow can decode."""
    from PIL import Image, UnidentifiedImageError

    if not path.is_file():
        raise KitError(f"image {str(path)!r} not found", path=kit_path, field=field)
    try:
        with Image.open(path) as im:
            im.load()
    except (OSError, UnidentifiedImageError, ValueError, Image.DecompressionBombError) as exc:
        raise KitError(f"cannot read the image {str(path)!r}: {exc}", path=kit_path, field=field) from None


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def rotation_x(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rotation_z(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def rotation_y(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


class Kit:
    """A validated kit with its derived geometry (piece frames, hit points, pedals)."""

    def __init__(self, spec: KitFile, path: Path, note_map: dict[int, str], td11: dict[int, str]):
        self.spec = spec
        self.path = path
        self.name = spec.name
        self.params = spec.params
        self.pieces = spec.pieces
        self.events = spec.events
        self.aliases = spec.aliases
        self._hits: dict[str, np.ndarray] = {}
        self._gm, self._td11 = dict(note_map), dict(td11)
        self._check(note_map, td11)

    # ---- validation across tables -------------------------------------------------------------
    def _check(self, gm: dict[int, str], td11: dict[int, str]) -> None:
        p = self.path
        for t, ev in self.events.items():
            if ev.piece not in self.pieces:
                raise KitError(f"piece {ev.piece!r} is not defined (pieces: {', '.join(self.pieces)})",
                               path=p, field=f"events.{t}.piece")
            if not t.isupper():
                raise KitError("event type names are upper case", path=p, field=f"events.{t}")
        for a, target in self.aliases.items():
            if target not in self.events:
                raise KitError(f"alias target {target!r} is not an event type of this kit",
                               path=p, field=f"aliases.{a}")
        for key, value in self.spec.pairs.items():
            parts = key.split()
            if len(parts) != 2 or any(x not in self.events for x in parts):
                raise KitError(f"expected two event types of this kit separated by a space, got {key!r}",
                               path=p, field=f"pairs.{key}")
            if not -1.0 <= value <= 1.0:
                raise KitError(f"{value} is out of range -1..1", path=p, field=f"pairs.{key}")
        for name, pedal in self.spec.pedals.items():
            if pedal.piece not in self.pieces:
                raise KitError(f"piece {pedal.piece!r} is not defined", path=p, field=f"pedals.{name}.piece")
        for name, pc in self.pieces.items():
            self._check_look(name, pc)
        merged = dict(gm)
        for k, v in self.spec.notes.items():
            if not k.isdigit() or not 0 <= int(k) <= 127:
                raise KitError(f"note numbers are 0..127, got {k!r}", path=p, field=f"notes.{k}")
            merged[int(k)] = v
        self.note_map = {n: self.resolve(t) for n, t in merged.items() if self.resolve(t)}
        self.td11 = {n: self.resolve(t) for n, t in td11.items() if self.resolve(t)}

    def _check_look(self, name: str, pc: Piece) -> None:
        """Finish, colour, bell and heads fit the piece's kind; a front-head image is there and readable."""
        drum, cymbal = pc.kind in DRUM_KINDS, pc.kind in CYMBAL_KINDS
        field = f"pieces.{name}"
        if pc.finish is not None and not (drum and pc.finish in DRUM_FINISHES
                                          or cymbal and pc.finish in CYMBAL_FINISHES):
            allowed = DRUM_FINISHES if drum else CYMBAL_FINISHES if cymbal else ()
            raise KitError(f"{pc.finish!r} is not a finish of a {pc.kind} "
                           f"(allowed: {', '.join(allowed) if allowed else 'none, use material'})",
                           path=self.path, field=f"{field}.finish")
        if pc.colour is not None and pc.finish not in DRUM_FINISHES:
            raise KitError("a colour needs a drum finish (finish = lacquer, sparkle, wood or wrap)",
                           path=self.path, field=f"{field}.colour")
        if pc.bell != "smooth" and not cymbal:
            raise KitError(f"only cymbals have a bell, not a {pc.kind}", path=self.path,
                           field=f"{field}.bell")
        for key in ("head", "reso_head"):
            if getattr(pc, key) is not None and not drum:
                raise KitError(f"only drums have heads, not a {pc.kind}", path=self.path,
                               field=f"{field}.{key}")
        if pc.front_head is not None:
            if pc.kind != "kick":
                raise KitError("only a kick has a front head", path=self.path, field=f"{field}.front_head")
            _check_image(self.front_head_path(name), self.path, f"{field}.front_head")

    def front_head_path(self, name: str) -> Path | None:
        """The image on piece ``name``'s front head (``front_head``, relative to the kit file), or None."""
        image = self.pieces[name].front_head
        if image is None:
            return None
        return kit_file(self.path, image, f"pieces.{name}.front_head", shipped=True)

    def mesh_path(self, name: str) -> Path | None:
        """Piece ``name``'s mesh file (``mesh``, in the kit file's folder), or None."""
        mesh = self.pieces[name].mesh
        return None if mesh is None else kit_file(self.path, mesh, f"pieces.{name}.mesh")

    def resolve(self, event_type: str) -> str | None:
        """The kit's event type for a paper event type (through aliases), or None if unplayable."""
        seen = set()
        while event_type not in self.events:
            if event_type in seen or event_type not in self.aliases:
                return None
            seen.add(event_type)
            event_type = self.aliases[event_type]
        return event_type

    # ---- hand parameters ----------------------------------------------------------------------
    def pair(self, a: str, b: str) -> float:
        """pair(a, b) ∈ [-1, 1]: -1 a left and b right, +1 a right and b left, 0 don't care."""
        v = self.spec.pairs.get(f"{a} {b}")
        if v is not None:
            return v
        v = self.spec.pairs.get(f"{b} {a}")
        if v is not None:
            return -v
        ha, hb = self.events[a].hand, self.events[b].hand
        return 0.0 if ha == hb else (1.0 if ha > hb else -1.0) * 0.5

    # ---- geometry -----------------------------------------------------------------------------
    def piece_rotation(self, name: str) -> np.ndarray:
        """(3, 3): piece frame → world. Columns: local X, Y (surface normal), Z (towards drummer)."""
        pc = self.pieces[name]
        if pc.kind == "kick":  # batter head faces the drummer: local Y → +Z, local Z → -Y (down)
            return rotation_x(90.0)
        return rotation_y(self._yaw_to_drummer(pc)) @ rotation_x(pc.tilt[0]) @ rotation_z(-pc.tilt[1])

    def _yaw_to_drummer(self, pc: Piece) -> float:
        """Degrees about +Y that turn the piece's +Z towards the drummer's chest."""
        chest = np.array([self.spec.throne.position[0], 0.0, self.spec.throne.position[1]])
        d = chest - np.array(pc.position)
        return math.degrees(math.atan2(d[0], d[2]))

    def piece_world(self, name: str) -> np.ndarray:
        """(4, 4) rest transform of the piece frame."""
        return rigid(self.piece_rotation(name), np.array(self.pieces[name].position))

    def hit_local(self, event_type: str) -> np.ndarray:
        """(3,) hit point in the piece frame, rest kit (hi-hat closed unless HIHATOPEN)."""
        ev = self.events[event_type]
        pc = self.pieces[ev.piece]
        m = self.piece_world(ev.piece)
        if pc.kind == "kick":
            return m[:3, :3].T @ (self.kick_contact(ev.piece) - m[:3, 3])
        if set(ev.limbs) <= {"LF", "RF"}:  # a pedal played by the foot itself (hi-hat pedal)
            pedal = self.pedal_name_of_piece(ev.piece)
            if pedal is not None:
                return m[:3, :3].T @ (self.footboard_point(pedal, FOOTBOARD_DOWN_DEG) - m[:3, 3])
        r = 0.5 * pc.diameter * ZONE_RADIUS[ev.zone]
        y = cymbal_top(pc.diameter, r) if pc.kind in CYMBAL_KINDS else 0.0
        if pc.kind == "hihat" and event_type == "HIHATOPEN":
            y += pc.open_gap
        return np.array([0.0, y, r])

    def kick_contact(self, piece: str) -> np.ndarray:
        """(3,) world point where the beater touches the kick's batter head."""
        pedal = self.pedal_of_piece(piece)
        x = pedal.x if pedal else self.pieces[piece].position[0]
        axle = self.beater_axle(piece)
        reach = BEATER_AXLE_GAP - BEATER_RADIUS
        y = axle[1] + math.sqrt(BEATER_LENGTH**2 - reach**2)
        return np.array([x, y, self.pieces[piece].position[2]])

    def beater_axle(self, piece: str) -> np.ndarray:
        pedal = self.pedal_of_piece(piece)
        x = pedal.x if pedal else self.pieces[piece].position[0]
        return np.array([x, BEATER_AXLE_HEIGHT, self.pieces[piece].position[2] + BEATER_AXLE_GAP])

    def beater_contact_angle(self) -> float:
        """Degrees about +X of the beater frame at contact (0 = shaft straight up, - towards the head)."""
        return -math.degrees(math.asin((BEATER_AXLE_GAP - BEATER_RADIUS) / BEATER_LENGTH))

    def footboard_hinge(self, pedal_name: str) -> np.ndarray:
        """(3,) world heel hinge of a pedal's footboard; the board runs towards -Z from here."""
        pedal = self.spec.pedals[pedal_name]
        pc = self.pieces[pedal.piece]
        front = pc.position[2] + (BEATER_AXLE_GAP if pc.kind == "kick" else 0.06)
        return np.array([pedal.x, 0.035, front + FOOTBOARD_LENGTH + 0.02])

    def footboard_point(self, pedal_name: str, board_deg: float, lift: float = 0.0) -> np.ndarray:
        """(3,) world point where the ball of the foot presses the footboard at ``board_deg``."""
        R = rotation_x(board_deg)
        return self.footboard_hinge(pedal_name) + R @ np.array([0.0, FOOT_SOLE + lift, -FOOT_BALL_ON_BOARD])

    def pedal_name_of_piece(self, piece: str) -> str | None:
        for name, pedal in self.spec.pedals.items():
            if pedal.piece == piece:
                return name
        return None

    def pedal_of_piece(self, piece: str) -> Pedal | None:
        for pedal in self.spec.pedals.values():
            if pedal.piece == piece:
                return pedal
        return None

    def rest_parts(self) -> dict[str, np.ndarray]:
        """Moving kit parts and their rest world transforms (4, 4).

        cymbal.<piece> : the piece frame of a cymbal (it swings about an axis through the origin)
        hihat.top      : the hi-hat piece frame, closed (open lifts it by ``open_gap`` along local +Y)
        beater.<pedal> : origin on the axle, shaft along local +Y, head centre at (0, BEATER_LENGTH, 0);
                         rest angle BEATER_REST_DEG about +X (contact: beater_contact_angle())
        footboard.<pedal> : origin at the heel hinge, board along local -Z, at FOOTBOARD_UP_DEG about +X
        """
        parts: dict[str, np.ndarray] = {}
        for name, pc in self.pieces.items():
            if pc.kind == "cymbal":
                parts[f"cymbal.{name}"] = self.piece_world(name)
            elif pc.kind == "hihat":
                parts["hihat.top"] = self.piece_world(name)
        for pname, pedal in self.spec.pedals.items():
            if self.pieces[pedal.piece].kind == "kick":
                parts[f"beater.{pname}"] = rigid(rotation_x(BEATER_REST_DEG), self.beater_axle(pedal.piece))
            parts[f"footboard.{pname}"] = rigid(rotation_x(FOOTBOARD_UP_DEG), self.footboard_hinge(pname))
        return parts

    def hit_point(self, event_type: str) -> np.ndarray:
        """(3,) world hit point of an event type, rest kit, metres."""
        if event_type not in self._hits:
            m = self.piece_world(self.events[event_type].piece)
            self._hits[event_type] = m[:3, :3] @ self.hit_local(event_type) + m[:3, 3]
        return self._hits[event_type].copy()

    def hit_normal(self, event_type: str) -> np.ndarray:
        return self.piece_rotation(self.events[event_type].piece)[:, 1].copy()

    def stick_angle(self, event_type: str) -> float:
        ev = self.events[event_type]
        return ev.stick_angle if ev.stick_angle is not None else DEFAULT_STICK_ANGLE[ev.zone]

    def piece_of(self, event_type: str) -> str:
        return self.events[event_type].piece

    def cymbal_params(self, piece: str) -> tuple[float, float, float]:
        pc, pr = self.pieces[piece], self.params
        return (pc.eta or pr.eta, pc.alpha_max if pc.alpha_max is not None else pr.alpha_max,
                pc.beta or pr.beta)

    def pedal_for(self, foot: str) -> tuple[str, Pedal] | None:
        for name, pedal in self.spec.pedals.items():
            if pedal.foot == foot:
                return name, pedal
        return None

    @cached_property
    def event_types(self) -> tuple[str, ...]:
        return tuple(self.events)


def load_kit(name_or_path: str | Path) -> Kit:
    """Load ``kits/<name>.toml`` (or a path) and its note map; every problem is a KitError.

    A kit with ``mirror_of = "<kit>"`` is that kit mirrored left ↔ right (a left-handed set-up): every
    position and sideways tilt mirrored in X, hands and feet swapped, preferred hands and pair values
    negated. Its own keys (name, description, …) then override the mirrored ones.
    """
    path = kit_path(name_or_path)
    data = read_toml(path, KitError)
    if "mirror_of" in data:
        base_name = data["mirror_of"]
        if not isinstance(base_name, str):
            raise KitError(f"{base_name!r} is not a kit name", path=path, field="mirror_of")
        base_file = base_name if base_name.endswith(".toml") else f"{base_name}.toml"
        base_path = kit_file(path, base_file, "mirror_of", shipped=True)
        if not base_path.is_file():
            known = sorted(p.stem for p in data_dir("kits").glob("*.toml") if not p.stem.startswith("note"))
            raise KitError(f"no such kit {base_name!r} beside this one (known kits: {', '.join(known)})",
                           path=path, field="mirror_of")
        base = read_toml(base_path, KitError)
        if "mirror_of" in base:
            raise KitError("a mirrored kit cannot mirror another mirrored kit", path=path, field="mirror_of")
        mirrored = mirror_kit_data(base)
        for key, value in data.items():
            mirrored[key] = value
        data = mirrored
    spec = validate(data, KitFile, path, KitError)
    from mvrender.animation.midi import load_note_map  # the note map lives with the MIDI reader

    maps = load_note_map(kit_file(path, spec.note_map, "note_map", shipped=True))
    return Kit(spec, path, dict(maps.gm), dict(maps.td11))


def kit_path(name_or_path: str | Path, relative_to: Path | None = None) -> Path:
    path = Path(name_or_path)
    if path.suffix == ".toml":
        return path if path.is_absolute() or relative_to is None else relative_to / path
    path = (relative_to or data_dir("kits")) / f"{name_or_path}.toml"
    if not path.exists():
        known = sorted(p.stem for p in data_dir("kits").glob("*.toml") if not p.stem.startswith("notemap"))
        raise KitError(f"no such kit (known kits: {', '.join(known)})", path=path)
    return path


_SWAP = {"L": "R", "R": "L", "LF": "RF", "RF": "LF"}


def mirror_kit_data(data: dict) -> dict:
    """The raw kit table mirrored left ↔ right (X → −X)."""
    import copy

    d = copy.deepcopy(data)
    for pc in d.get("pieces", {}).values():
        if "position" in pc:
            pc["position"] = [-pc["position"][0], *pc["position"][1:]]
        if "tilt" in pc:
            pc["tilt"] = [pc["tilt"][0], -pc["tilt"][1]]
    if "throne" in d and "position" in d["throne"]:
        d["throne"]["position"] = [-d["throne"]["position"][0], d["throne"]["position"][1]]
    for pedal in d.get("pedals", {}).values():
        if "x" in pedal:
            pedal["x"] = -pedal["x"]
        if "foot" in pedal:
            pedal["foot"] = _SWAP.get(pedal["foot"], pedal["foot"])
    for ev in d.get("events", {}).values():
        ev["hand"] = -ev.get("hand", 1)
        if "limbs" in ev:
            ev["limbs"] = [_SWAP.get(x, x) for x in ev["limbs"]]
        else:
            ev["limbs"] = ["R", "L"]
    d["pairs"] = {k: -v for k, v in d.get("pairs", {}).items()}
    return d
