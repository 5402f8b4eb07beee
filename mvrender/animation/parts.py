"""The kit's moving parts over the frames, and the Motion's sites (points that ride on joints and parts).

Every moving part's world transform is linear in one or two numbers per frame (a swing's cosine and
sine, a lift), so a part is kept as :class:`Linear` and one matrix product writes all its frames:
cymbals swing after their hits, the hi-hat top rides on the pedal's openness, footboards and beaters
follow the feet. Metres, degrees, right-handed, +Y up, the drummer faces -Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mvrender.animation.kinematics import transform_points
from mvrender.animation.kit import (
    BEATER_LENGTH,
    BEATER_RADIUS,
    BEATER_REST_DEG,
    FOOT_BALL_ON_BOARD,
    FOOTBOARD_DOWN_DEG,
    FOOTBOARD_UP_DEG,
    Kit,
    rigid,
)
from mvrender.animation.poses import FOOT_LIFT
from mvrender.animation.secondary import cymbal_angles, struck_angles
from mvrender.animation.skeleton import Skeleton


@dataclass(frozen=True)
class Linear:
    """A part's world transforms over T frames, linear in a few values per frame:
    ``M(t) = K[0] + sum_b v[t, b] K[b + 1]``, i.e. ``[1, v[t]] @ K`` — one matrix product writes every
    frame.

    K : (B + 1, 4, 4) transforms (metres); V : (T, B + 1) float32, [1, v_1 … v_B] per frame
    """

    K: np.ndarray
    V: np.ndarray

    def entries(self, out: np.ndarray) -> None:
        """The transforms' 16 entries (row-major) per frame into ``out`` (T, 16) float32 (rows may be
        strided)."""
        np.matmul(self.V, self.K.reshape(len(self.K), 16).astype(np.float32), out=out)

    def point(self, local: np.ndarray, out: np.ndarray, shift=(0.0, 0.0, 0.0)) -> None:
        """Where a point (3,) fixed in the part lies (plus a world ``shift``), into ``out`` (T, 3)
        float32."""
        k = self.K[:, :3, :3] @ local + self.K[:, :3, 3]
        k[0] += shift
        np.matmul(self.V, k.astype(np.float32), out=out)


def _values(*rows: np.ndarray) -> np.ndarray:
    """(T, B + 1) float32 [1, rows…] from B rows (T,)."""
    V = np.empty((len(rows[0]), len(rows) + 1), dtype=np.float32)
    V[:, 0] = 1.0
    for b, row in enumerate(rows, start=1):
        V[:, b] = row
    return V


def swung(rest: np.ndarray, deg: np.ndarray) -> Linear:
    """``rest @ Rx(deg)``: a (4, 4) rest transform turned (T,) degrees about its local +X."""
    rad = np.radians(deg)
    K = np.zeros((3, 4, 4))
    K[0] = rest
    K[0, :3, 1:3] = 0.0
    K[1, :3, 1], K[1, :3, 2] = rest[:3, 1], rest[:3, 2]      # × cos
    K[2, :3, 1], K[2, :3, 2] = rest[:3, 2], -rest[:3, 1]     # × sin
    return Linear(K, _values(np.cos(rad), np.sin(rad)))


def lifted(rest: np.ndarray, lift: np.ndarray) -> Linear:
    """A (4, 4) rest transform moved (T,) metres along its local +Y."""
    K = np.zeros((2, 4, 4))
    K[0] = rest
    K[1, :3, 3] = rest[:3, 1]
    return Linear(K, _values(lift))


def pedal_level(h: np.ndarray, lib_board_fraction: float) -> np.ndarray:
    """Foot stroke height h (0 DOWN … 1 UP) → pedal position b (0 pressed … 1 at rest)."""
    return np.clip(h / lib_board_fraction, 0.0, 1.0)


def board_fraction() -> float:
    """Fraction of the foot's DOWN→UP travel at which the ball of the foot meets the resting board."""
    travel = FOOT_BALL_ON_BOARD * (math.sin(math.radians(FOOTBOARD_UP_DEG))
                                   - math.sin(math.radians(FOOTBOARD_DOWN_DEG)))
    return travel / (travel + FOOT_LIFT)


def hit_sites(kit: Kit) -> dict[str, tuple[str | None, np.ndarray]]:
    """For each event type: the moving part its hit point rides on (or None) and the point in that part
    (3,) metres (for None: the world point)."""
    out = {}
    for t in kit.events:
        piece = kit.events[t].piece
        kind = kit.pieces[piece].kind
        local = kit.hit_local(t)
        if kind == "cymbal":
            out[t] = (f"cymbal.{piece}", local)
        elif kind == "hihat" and set(kit.events[t].limbs) & {"L", "R"}:
            if t == "HIHATOPEN":
                local = local - np.array([0.0, kit.pieces[piece].open_gap, 0.0])
            out[t] = ("hihat.top", local)
        else:
            out[t] = (None, kit.hit_point(t))
    return out


def cymbal_swing(kit: Kit, ev_times: np.ndarray, ev_vel: np.ndarray, ev_piece: np.ndarray):
    """The swing of every cymbal after its events (``ev_*`` (N,), sorted by time: times s, velocities 0..1,
    pieces): a function (part name ``cymbal.<piece>``, times (T,) s) → angles (T,) degrees about the
    cymbal's local X (:func:`mvrender.animation.secondary.cymbal_angles`)."""
    hits: dict[str, tuple] = {}

    def angles(part: str, t: np.ndarray) -> np.ndarray:
        if part not in hits:
            piece = part.split(".", 1)[1]
            sel = ev_piece == piece
            eta, amax, beta = kit.cymbal_params(piece)
            hits[part] = (ev_times[sel], ev_vel[sel], eta, amax, beta,
                          struck_angles(ev_times[sel], ev_vel[sel], eta, amax, beta))
        times, vel, eta, amax, beta, struck = hits[part]
        return cymbal_angles(times, vel, t, eta, amax, beta, struck)

    return angles


def struck_parts(rest_parts: dict[str, np.ndarray], times: np.ndarray, swing,
                 hat_open: np.ndarray | None) -> dict[str, Linear]:
    """The parts the hands move: every cymbal swinging after its events (``swing``: :func:`cymbal_swing`),
    and the hi-hat top lifted by ``hat_open`` (T,) metres."""
    moving: dict[str, Linear] = {}
    for name, m in rest_parts.items():
        if name.startswith("cymbal."):
            moving[name] = swung(m, swing(name, times))
        elif name == "hihat.top":
            moving[name] = lifted(m, hat_open)
    return moving


def pedal_parts(kit: Kit, rest_parts: dict[str, np.ndarray], pedal_h: dict[str, np.ndarray], frac: float,
                T: int) -> dict[str, Linear]:
    """Footboards and beaters of every pedal, from its foot stroke level ``pedal_h`` (T,) (0 pressed …
    1 UP; a pedal missing there stays at rest); ``frac``: :func:`board_fraction`."""
    moving: dict[str, Linear] = {}
    for pname, pedal in kit.spec.pedals.items():
        h = pedal_h.get(pname)
        b = pedal_level(h, frac) if h is not None else np.ones(T)
        m = rest_parts[f"footboard.{pname}"]
        ang = FOOTBOARD_DOWN_DEG + (FOOTBOARD_UP_DEG - FOOTBOARD_DOWN_DEG) * b
        moving[f"footboard.{pname}"] = swung(rigid(np.eye(3), m[:3, 3]), ang)
        if f"beater.{pname}" in rest_parts:
            contact = kit.beater_contact_angle()
            moving[f"beater.{pname}"] = swung(rigid(np.eye(3), rest_parts[f"beater.{pname}"][:3, 3]),
                                              contact + (BEATER_REST_DEG - contact) * b)
    return moving


def part_world(rest_parts: dict[str, np.ndarray], moving: dict[str, Linear], sk: Skeleton,
               joint_world: np.ndarray) -> tuple[list[str], np.ndarray]:
    """(P,) part names — the kit's, sorted, then the two sticks — and their world transforms
    (T, P, 4, 4) float32; a stick is its grip joint's transform."""
    T = len(joint_world)
    part_names = [*sorted(rest_parts), "stick.L", "stick.R"]   # sorted: "beater.…" to "hihat.…"
    out = np.empty((T, len(part_names), 4, 4), dtype=np.float32)
    for i, name in enumerate(part_names[:len(rest_parts)]):
        moving[name].entries(out=out[:, i].reshape(T, 16))
    for side in ("L", "R"):
        out[:, part_names.index(f"stick.{side}")] = joint_world[:, sk.index(f"grip.{side}")]
    return part_names, out


def site_world(kit: Kit, sk: Skeleton, joint_world: np.ndarray, moving: dict[str, Linear],
               sites: dict[str, tuple[str | None, np.ndarray]]) -> tuple[list[str], np.ndarray]:
    """(S,) site names, sorted, and their world positions (T, S, 3) float32: stick tips and feet per
    side, the face of each beater, and every event type's hit point (``sites``: :func:`hit_sites`)."""
    T = len(joint_world)
    beaters = {pname: "R" if pedal.foot == "RF" else "L" for pname, pedal in kit.spec.pedals.items()
               if f"beater.{pname}" in moving}
    site_names = sorted({*(f"{s}.{side}" for s in ("stick_tip", "foot") for side in ("L", "R")),
                         *(f"beater.{side}" for side in beaters.values()), *(f"hit.{t}" for t in sites)})
    site_of = {name: i for i, name in enumerate(site_names)}
    out = np.empty((T, len(site_names), 3), dtype=np.float32)
    tip = np.zeros((16, 3), dtype=np.float32)    # a grip's 16 entries → its stick tip: origin − tip · Y
    tip[[3, 7, 11], [0, 1, 2]] = 1.0
    tip[[1, 5, 9], [0, 1, 2]] = -sk.proportions.stick_tip
    for side in ("L", "R"):
        grip = joint_world[:, sk.index(f"grip.{side}")].reshape(T, 16)
        np.matmul(grip, tip, out=out[:, site_of[f"stick_tip.{side}"]])
        out[:, site_of[f"foot.{side}"]] = joint_world[:, sk.index(f"toe.{side}"), :3, 3]
    for pname, side in beaters.items():   # the face of the beater's head: BEATER_RADIUS to -Z of its centre
        moving[f"beater.{pname}"].point(np.array([0.0, BEATER_LENGTH, 0.0]),
                                        out[:, site_of[f"beater.{side}"]], shift=(0.0, 0.0, -BEATER_RADIUS))
    for t, (name, local) in sites.items():
        if name is None:
            out[:, site_of[f"hit.{t}"]] = local
        else:
            moving[name].point(local, out=out[:, site_of[f"hit.{t}"]])
    return site_names, out


def hit_points_at(sites: dict[str, tuple[str | None, np.ndarray]], rest_parts: dict[str, np.ndarray],
                  event_type: str, hat_open_at, swing, t: np.ndarray) -> np.ndarray:
    """(N, 3) world hit points of ``event_type`` at times ``t`` (N,) s, float64, where they ride on the
    moving parts: a cymbal swung by ``swing`` (:func:`cymbal_swing`; at a hit, as the hits before left
    it), the hi-hat top lifted by ``hat_open_at(t)`` metres."""
    part, local = sites[event_type]
    if part is None:
        return np.repeat(local[None], len(t), axis=0)
    m = rest_parts[part]
    if part == "hihat.top":
        return transform_points(m, local)[None] + hat_open_at(t)[:, None] * m[:3, 1]
    rad = np.radians(swing(part, t))        # rest @ Rx(angle), as :func:`swung`
    c, s = np.cos(rad), np.sin(rad)
    x, y, z = local
    turned = np.stack([np.full_like(c, x), c * y - s * z, s * y + c * z], axis=-1)
    return turned @ m[:3, :3].T + m[:3, 3]
