"""Pivoting on the table: turning a part about one of its edges while the fingers hold it
loosely enough that it turns between them (after Hou, Jia and Mason's pivoting with a
two-finger gripper). Pure geometry and statics from the observed cloud; the simulated
execution is :mod:`stableplace.regrasp.pivot_execute`.

The primitive: the part rests in a placement; the hand grips it from above across a
horizontal *closing axis* a, near the end away from a support edge parallel to a. Its TCP
then follows the arc the grasp line follows when the part rolls about a on the table:
first about that support edge (the *pivot*), up over the balance (the centre of mass
passes over the edge), then about the next edges of the part's profile, down onto the
target face. Two parts (:func:`plan_pivot`):

* *firm*: up to the face where the part first goes over its balance (a flat part: onto its
  end), the hand grips firmly and turns with the part (its approach tilts by the same
  angle about a);
* *loose*: the grip drops into :func:`grip_force_window` and the hand turns back to its
  start orientation while the part rolls on: the part turns in the fingers (the pads slip
  in torsion), driven by the table's force at the edge.

Why not the hand keeping its orientation throughout: lifting a part from lying down, the
table's force at the edge has a moment about the closing axis *against* the turn until
the part has turned by atan(1/μ_table) (μ_table = 0.25 here: 76°), so
gravity alone must turn the part in the fingers, and its moment vanishes towards
vertical (:func:`lift_force_limit`): the part stalls. Nothing joins hand and part but the
pads' friction; whether the part turns is a matter of the grip force.

Rolling model: the part's profile is its convex hull projected onto the plane
perpendicular to a (world). Turning by +φ about +a lowers the side t = a × z; the part
rolls without slipping, so the contact vertex stays where it touched the table until the
next vertex of the profile comes down, which becomes the pivot (:func:`roll_contacts`).
Every angle at which a new vertex touches is a face of the profile lying on the table: a
candidate target (a flip of a flat part: 180°, through its end face at 90°).

Frames: object frame = the cloud's; world z up, table z = 0; poses 4×4 object → world;
TCP poses of ``panda_grasptarget`` (z approach, y closing axis) in the world.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from stableplace.errors import StableplaceError
from stableplace.geometry.rotations import pose_matrix
from stableplace.grasping.candidates import HAND_OPENING, Grasp, contact_patches
from stableplace.grasping.hand import (
    FINGER_LENGTH,
    FINGER_START,
    PAD_HALF_WIDTH,
    TCP_OFFSET,
    finger_hull,
    hand_clear_of_cloud,
    hand_lowest_height,
)
from stableplace.regrasp.support import SUPPORT_BAND

UP = np.array([0.0, 0.0, 1.0])
#: kg/m³ of the parts' assumed material (steel): the cloud gives a volume, not a mass.
DENSITY = 7850.0
#: m: torsional friction per newton of grip, per pad: Bullet's combined spinning friction
#: of a pad on a part, spin_pad·μ_part + spin_part·μ_pad = 0.03·0.5 + 2e-4·2.0
#: (:data:`stableplace.sim.robot.FINGER_SPINNING_FRICTION`).
PAD_TORSION = 0.03 * 0.5 + 2e-4 * 2.0
#: Pad–part lateral friction coefficient (Bullet multiplies the two: 2.0·0.5).
PAD_FRICTION = 1.0
#: Part–table friction coefficient (0.5·0.5).
TABLE_FRICTION = 0.25
#: m the hand model opens beyond the grip width in the checks (the hand itself opens
#: 2 cm wider, up to its 8 cm: ``Grasp.opening``), and the least it must open beyond it.
OPEN_MARGIN = 0.004
MIN_OPEN_MARGIN = 0.002


class PivotError(StableplaceError):
    """No pivot of the requested kind for this cloud and placement."""


@dataclass(frozen=True)
class PivotConfig:
    #: degrees between consecutive TCP poses of the hand path
    step_deg: float = 2.0
    #: m from the end of the part away from the pivot to the grasp's closing line
    end_offset: float = 0.010
    #: m, closer to the far end, tried in turn by :func:`candidate_pivots` where the hand
    #: at ``end_offset`` fails a check: a part stood on its end lifts a grasp near its
    #: far end higher above the table (a 42 mm tapping screw stood onto its head put the
    #: palm into the table gripped 10 mm from its tip, not 5 mm from it)
    closer_end_offsets: tuple = (0.005,)
    #: m the fingertips keep above the table when the hand grips the part lying down
    tip_clearance: float = 0.003
    #: m the whole hand keeps above the table along the path
    table_margin: float = 0.001
    #: m, half the pads' width across the part (the slab of points the fingers squeeze)
    pad_half_width: float = PAD_HALF_WIDTH
    #: m beyond the fingers' depth whose points also set the hand's opening
    finger_margin: float = 0.001
    #: grip force chosen at this fraction of the way from the window's low end to its
    #: high end (log scale). At the low end: measured, the turn stalls well below the
    #: high end on a flanged block bearing (0.6 N turns it, 0.9 N does not, the window
    #: says 1.9 N), and a grip below the low end only lets the part fall onto its target
    #: face a little early
    force_fraction: float = 0.0
    #: N, the Panda hand's continuous grip force
    max_force: float = 70.0
    #: N per finger while the hand turns with the part (no slip in the fingers)
    firm_force: float = 20.0
    #: m the hand rises above the rolling arc over the last ``landing_deg`` of the turn
    landing_rise: float = 0.002
    landing_deg: float = 15.0
    #: Tip-overs (:func:`plan_tip`): degrees past the balance where the hand lets go, and
    #: the closing line's distance from the far end as a fraction of the part's length
    #: across the axis, where that is less than ``end_offset``.
    release_margin_deg: float = 15.0
    tip_end_fraction: float = 0.25
    #: N per finger of a tip-over's grip. The part turns in the pads behind the hand,
    #: and below its balance at the release it falls back: the 10 mm T-nut standing on
    #: its flange did so at 20 N (47° turned for 61°), lying on its side at 40 N and
    #: 60 N (48° and 18° for 58°; the grip itself knocked it); 30 N tipped both over
    #: (docs/experiments/2026-12-25-small-parts.md).
    tip_force: float = 30.0


@dataclass(frozen=True)
class RollContact:
    """One pivot of a roll: the part turns about the line through ``vertex`` (object frame)
    along the axis from cumulative angle ``start`` to ``end`` (radians); its centre of mass
    passes over that line at ``balance`` (None when it does not within the interval)."""

    vertex: np.ndarray
    start: float
    end: float
    balance: float | None


@dataclass(frozen=True)
class PivotPlan:
    """A planned pivot: the hand grips with ``grasp`` (object frame, in the start
    placement) and moves its TCP through ``tcp_path`` ((K, 4, 4) world) while the part
    turns by ``angles`` ((K,) radians, cumulative) about the world axis ``axis``,
    rolling over ``contacts``; ``poses`` ((K, 4, 4)) are the part's planned world poses."""

    axis: np.ndarray                     # (3,) world, horizontal, unit
    angle: float                         # radians, the whole turn
    grasp: Grasp
    start_pose: np.ndarray               # (4, 4) object → world
    contacts: list[RollContact]
    angles: np.ndarray
    poses: np.ndarray
    tcp_path: np.ndarray
    grip_force: float                    # N per finger
    #: N: (holds the part, lets it turn) in the loose part (:func:`grip_force_window`)
    force_window: tuple[float, float]
    mass: float                          # kg, estimated
    end_pose: np.ndarray                 # (4, 4) the planned final pose
    #: (C, 2, 3) world segment of each contact line where it lies on the table (the
    #: cloud's points on the table at that contact's start, their extent along the axis)
    edges: np.ndarray
    #: (K,) radians the hand has turned about the axis at each pose, and (K,) N the grip
    #: force there: firm while the hand turns with the part, ``grip_force`` after
    hand_angles: np.ndarray
    grip_forces: np.ndarray
    #: radians: where the hand lets go of a tip-over (:func:`plan_tip`; ``angles`` end
    #: there and the part falls the rest of ``angle`` onto its face by itself), or None
    #: for a pivot the hand follows to the end
    release_angle: float | None = None

    @property
    def pivot_edge(self) -> np.ndarray:
        """(2, 3) world endpoints of the first pivot: the support edge on the table."""
        return self.edges[0]

    def moved(self, motion: np.ndarray) -> PivotPlan:
        """The same pivot of the part moved by the world rigid motion ``motion`` (4×4; a
        turn about the vertical and a shift along the table, as the part settles or is
        tracked a little off its planned start): every world quantity moved with it."""
        motion = np.asarray(motion, dtype=float)
        rotation = motion[:3, :3]
        edges = self.edges @ rotation.T + motion[:3, 3]
        return replace(self, axis=rotation @ self.axis, start_pose=motion @ self.start_pose,
                       poses=motion @ self.poses, tcp_path=motion @ self.tcp_path,
                       end_pose=motion @ self.end_pose, edges=edges)

    def to_dict(self) -> dict:
        return {"axis": np.round(self.axis, 8).tolist(),
                "angle_deg": round(float(np.rad2deg(self.angle)), 4),
                "grasp": self.grasp.to_dict(),
                "start_pose": np.round(self.start_pose, 8).tolist(),
                "end_pose": np.round(self.end_pose, 8).tolist(),
                "edges": np.round(self.edges, 8).tolist(),
                "contacts": [{"vertex": np.round(c.vertex, 8).tolist(),
                              "start_deg": round(float(np.rad2deg(c.start)), 4),
                              "end_deg": round(float(np.rad2deg(c.end)), 4),
                              "balance_deg": None if c.balance is None
                              else round(float(np.rad2deg(c.balance)), 4)}
                             for c in self.contacts],
                "angles_deg": np.round(np.rad2deg(self.angles), 4).tolist(),
                "tcp_path": np.round(self.tcp_path, 8).tolist(),
                "grip_width": round(self.grasp.width, 6),
                "grip_force": round(self.grip_force, 4),
                "hand_angles_deg": np.round(np.rad2deg(self.hand_angles), 4).tolist(),
                "grip_forces": np.round(self.grip_forces, 4).tolist(),
                "force_window": [round(f, 4) for f in self.force_window],
                "mass_kg": round(self.mass, 6),
                "release_deg": None if self.release_angle is None
                else round(float(np.rad2deg(self.release_angle)), 4)}


def axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """3×3 rotation by ``angle`` radians about ``axis`` (normalised here)."""
    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def profile_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, t): the unit horizontal world axis and t = a × z, the side that a turn by +φ
    about +a lowers."""
    axis = np.asarray(axis, dtype=float)
    axis = axis - (axis @ UP) * UP
    norm = np.linalg.norm(axis)
    if norm < 1e-9:
        raise PivotError("a pivot axis must be horizontal")
    axis = axis / norm
    return axis, np.cross(axis, UP)


def roll_contacts(points: np.ndarray, com: np.ndarray, rotation: np.ndarray,
                  axis: np.ndarray, angle: float) -> list[RollContact]:
    """The pivots of a roll by ``angle`` (radians, > 0) about the world ``axis`` of the
    cloud ``points`` ((N, 3), object frame) placed with ``rotation`` (object → world).

    The profile is the 2-D hull of the points in the (t, z) plane (:func:`profile_frame`);
    the first pivot is the +t end of its underside. About a pivot c, a vertex q
    with (ds, dz) = q − c (ds ≥ 0) touches the table after a further atan2(dz, ds): the
    first to do so is the next pivot (of several touching at once, the farthest from c).
    ``balance``: where the centre of mass passes over the pivot's vertical.
    """
    a, t = profile_frame(axis)
    rotation = np.asarray(rotation, dtype=float)
    world = np.asarray(points, dtype=float) @ rotation.T
    uv = np.stack([world @ t, world[:, 2]], axis=1)
    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError) as error:
        raise PivotError("the cloud's profile across the pivot axis spans no area") from error
    profile = uv[hull.vertices]
    com_uv = np.array([(rotation @ com) @ t, (rotation @ com)[2]])
    # From the lowest vertex: turns by ~0 carry the pivot along the flat underside to its
    # +t end (those empty contacts are dropped), so the roll starts where it really does.
    current = int(np.argmin(profile[:, 1]))
    done, contacts = 0.0, []
    while done < angle - 1e-9:
        # Relative to the pivot, turned by what is done so far.
        rel = _turn_2d(profile - profile[current], done)
        ds, dz = rel[:, 0], rel[:, 1]
        needed = np.where((ds > 1e-7) | (dz > 1e-7), np.arctan2(dz, ds), np.inf)
        needed[current] = np.inf
        needed[(ds < -1e-7)] = np.inf
        step = float(np.min(needed))
        touching = np.flatnonzero(needed <= step + 1e-6)
        end = min(angle, done + step)
        com_rel = _turn_2d((com_uv - profile[current])[None], done)[0]
        # The centre of mass is over the pivot where its turned ds crosses 0.
        cross = done + float(np.arctan2(-com_rel[0], com_rel[1])) if com_rel[1] > 0 else None
        balance = cross if cross is not None and done - 1e-9 <= cross <= end + 1e-9 else None
        if end > done + 1e-9 or not np.isfinite(step):
            contacts.append(RollContact(np.asarray(points[hull.vertices[current]], dtype=float),
                                        done, end, balance))
        if not np.isfinite(step):
            break
        next_vertex = touching[np.argmax(np.hypot(ds[touching], dz[touching]))]
        done, current = end, int(next_vertex)
    return contacts


def _turn_2d(uv: np.ndarray, angle: float) -> np.ndarray:
    """(t, z) coordinates turned by +angle about +a: (s, z) ↦ (s cos + z sin, −s sin +
    z cos), which lowers +t (a rotation about +y with t = x)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([uv[:, 0] * c + uv[:, 1] * s, -uv[:, 0] * s + uv[:, 1] * c], axis=1)


def roll_poses(start_pose: np.ndarray, contacts: list[RollContact], axis: np.ndarray,
               angles: np.ndarray) -> np.ndarray:
    """(K, 4, 4) world poses of the part rolled to each cumulative angle of ``angles``
    (sorted, radians), from ``start_pose`` (4×4) over ``contacts``: at a contact's start
    its vertex's world point is fixed, and the part turns about the line through it."""
    a, _ = profile_frame(axis)
    poses = np.empty((len(angles), 4, 4))
    pose = np.asarray(start_pose, dtype=float).copy()
    base_angle = 0.0
    k = 0
    for contact in contacts:
        pivot = pose[:3, :3] @ contact.vertex + pose[:3, 3]
        anchor = pose.copy()
        while k < len(angles) and angles[k] <= contact.end + 1e-12:
            poses[k] = _turned(anchor, a, angles[k] - base_angle, pivot)
            k += 1
        pose = _turned(anchor, a, contact.end - base_angle, pivot)
        base_angle = contact.end
    while k < len(angles):                       # past the last contact: no more turn
        poses[k] = pose
        k += 1
    return poses


def _turned(pose: np.ndarray, axis: np.ndarray, angle: float, pivot: np.ndarray
            ) -> np.ndarray:
    """A 4×4 pose turned by ``angle`` about the world line through ``pivot`` along
    ``axis``."""
    rotation = axis_rotation(axis, angle)
    out = np.eye(4)
    out[:3, :3] = rotation @ pose[:3, :3]
    out[:3, 3] = rotation @ (pose[:3, 3] - pivot) + pivot
    return out


def roll_poses_naive(start_pose, contacts, axis, angles) -> np.ndarray:
    """Reference twin of :func:`roll_poses`: each pose rebuilt by composing one small turn
    after another (0.05° each) about the pivot line of the contact that angle lies in."""
    a, _ = profile_frame(axis)
    out = []
    for target in angles:
        pose = np.asarray(start_pose, dtype=float).copy()
        done = 0.0
        for contact in contacts:
            pivot = pose[:3, :3] @ contact.vertex + pose[:3, 3]
            stop = min(target, contact.end)
            while done < stop - 1e-12:
                delta = min(np.deg2rad(0.05), stop - done)
                pose = _turned(pose, a, delta, pivot)
                done += delta
            if done >= target - 1e-12:
                break
        out.append(pose)
    return np.array(out)


def mass_estimate(points: np.ndarray, density: float = DENSITY) -> float:
    """kg: the volume of the cloud's convex hull times ``density`` (an upper bound for a
    part with hollows)."""
    try:
        return float(ConvexHull(points).volume * density)
    except (QhullError, ValueError):
        return 0.0


def lift_force_limit(mass: float, lever: float, pad_torsion: float = PAD_TORSION,
                     gravity: float = 9.81) -> float:
    """N per finger: the largest grip with which gravity alone turns a part lying down in
    the fingers of a hand that lifts its end keeping its orientation (the sketch this
    module does *not* follow, kept for the docs' comparison).

    Below atan(1/μ_table) from vertical (76°) the table's force at the pivot has a moment
    about the closing axis against the turn, so gravity turns the part alone: its moment
    m·g·``lever``·cos φ (``lever``: the horizontal distance from the closing line to the
    centre of mass, lying down) must beat the pads' torsion 2·k·F. It vanishes towards
    vertical: with any grip the part stalls at cos φ = 2kF / (m·g·lever) (a key gripped
    at 0.23 N stopped at 36°, this predicts 37°).
    """
    return mass * gravity * lever / (2.0 * pad_torsion)


def grip_force_window(mass: float, lever: float, reach: float,
                      pad_torsion: float = PAD_TORSION, pad_friction: float = PAD_FRICTION,
                      table_friction: float = TABLE_FRICTION, gravity: float = 9.81
                      ) -> tuple[float, float]:
    """N per finger: (low, high) grip forces for the loose part of a pivot, where the part
    stands on the pivot edge past its balance and the hand turns back while it rolls on.

    ``lever``: the distance from the closing line to that pivot edge; ``reach``: the
    largest horizontal distance of the centre of mass from it on the way down (the
    distance between them). Statics about the closing line and about the edge:

    * turn (high): the table's friction at the edge, μ_t·N with N ≥ m·g (the weight on the
      edge; the hand's push through the pads, which adds up to μ_t·2·μ·F, left out), at
      ``lever`` from the closing line, must beat the pads' torsion 2·k·F:
      F < μ_t·m·g·lever / (2k). Measured, it is no sure bound either way (a key turns up
      to 3× above it, a flanged block bearing stalls at half of it): grip near ``low``;
    * hold (low): the pads' friction 2·μ·F at ``lever`` from the edge must keep the part
      from falling ahead of the hand, whose weight has at most the moment m·g·reach about
      the edge:  F > m·g·reach / (2μ·lever).

    Empty (low ≥ high) when reach ≥ μ·μ_t·lever² / k.
    """
    weight = mass * gravity
    return (weight * reach / (2.0 * pad_friction * lever),
            table_friction * weight * lever / (2.0 * pad_torsion))


def choose_force(window: tuple[float, float], config: PivotConfig) -> float:
    """A grip force inside ``window``: ``force_fraction`` of the way up, in log scale."""
    low, high = window
    if not 0 < low <= high:
        raise PivotError(f"no grip force turns the part in the fingers yet holds it "
                         f"({low:.3g} N to hold, {high:.3g} N to turn)")
    force = float(np.exp(np.log(low) + config.force_fraction * (np.log(high) - np.log(low))))
    return min(force, config.max_force)


def pivot_grasp(points: np.ndarray, rotation: np.ndarray, height: float, axis: np.ndarray,
                config: PivotConfig, hand_turned: bool = False) -> Grasp:
    """The top-down grasp of a pivot about the world ``axis``: closing along the axis,
    approach straight down, its closing line ``end_offset`` from the end of the part
    opposite the pivot (the −t end), open to the points under the whole fingers (their
    depth plus ``finger_margin`` either side of that line) and centred on them; the TCP as
    low as the fingertips' clearance allows, but not below the squeezed slab's (the pads'
    strip's) middle. Returned in the object frame of the placement (``rotation``, origin
    ``height`` above the table). ``hand_turned``: the hand turned by 180° about its
    approach (closing along −axis: the same grasp for the fingers, another configuration
    for the wrist). Raises :class:`PivotError` where no point lies under the pads or the
    grip and ``MIN_OPEN_MARGIN`` are wider than the hand opens."""
    a, t = profile_frame(axis)
    rotation = np.asarray(rotation, dtype=float)
    world = np.asarray(points, dtype=float) @ rotation.T + [0.0, 0.0, height]
    s = world @ t
    line = s.min() + config.end_offset
    slab = world[np.abs(s - line) <= config.pad_half_width]
    if len(slab) < 3:
        raise PivotError("no points under the pads at the grasp")
    # The hand opens to the widest part under its whole fingers, not only under the
    # pads: a flanged block bearing's end, 1 mm wider than the pads' strip, was in the
    # fingers of every pivot.
    under = world[np.abs(s - line) <= _finger_half_depth() + config.finger_margin] @ a
    along = np.concatenate([slab @ a, under])
    width = float(np.ptp(along))
    if width + MIN_OPEN_MARGIN > HAND_OPENING:
        raise PivotError(f"the grip ({1000 * width:.0f} mm) is wider than the hand opens")
    middle = 0.5 * (slab[:, 2].min() + slab[:, 2].max())
    tip = FINGER_START + FINGER_LENGTH - TCP_OFFSET          # tips beyond the TCP
    tcp_height = max(middle, tip + config.tip_clearance)
    centre = line * t + 0.5 * (along.min() + along.max()) * a
    centre[2] = tcp_height
    tcp_world = np.eye(4)
    tcp_world[:3, 0] = np.cross(a, -UP)
    tcp_world[:3, 1] = a
    tcp_world[:3, 2] = -UP
    tcp_world[:3, 3] = centre
    pose = np.linalg.inv(pose_matrix(rotation, [0.0, 0.0, height])) @ tcp_world
    contacts_world = np.stack([centre + (along.min() - centre @ a) * a,
                               centre + (along.max() - centre @ a) * a])
    contacts_world[:, 2] = middle
    contacts = (contacts_world - [0.0, 0.0, height]) @ rotation
    patch = float(contact_patches(pose[None], np.asarray(points, dtype=float))[0])
    if hand_turned:
        return Grasp(-1, pose @ np.diag([-1.0, -1.0, 1.0, 1.0]), width, contacts[::-1], patch)
    return Grasp(-1, pose, width, contacts, patch)


def _finger_half_depth() -> float:
    """m, half the fingers' depth across the closing direction (TCP x), at their root."""
    return float(np.abs(finger_hull()[0][:, 0]).max())


def plan_pivot(points: np.ndarray, com: np.ndarray, rotation: np.ndarray, height: float,
               axis: np.ndarray, angle: float, xy=(0.0, 0.0),
               config: PivotConfig | None = None, hand_turned: bool = False) -> PivotPlan:
    """A pivot of the part in the placement (``rotation``, ``height``; object origin at
    ``xy``) about the world ``axis`` by ``angle`` radians.

    Checks: the hand (open to the grip width) holds no cloud point and keeps
    ``table_margin`` above the table at every pose of the path, the first pivot carries
    the part over its balance, the grip-force window is not empty. Raises
    :class:`PivotError` naming the first check that fails. ``hand_turned``: the hand
    turned by 180° about its approach (closing along −axis), the same grasp for the
    fingers, another configuration for the arm's wrist.
    """
    config = config or PivotConfig()
    points = np.asarray(points, dtype=float)
    a, t = profile_frame(axis)
    if angle <= 0:
        raise PivotError("a pivot turns by a positive angle")
    grasp = pivot_grasp(points, rotation, height, a, config, hand_turned)
    contacts = roll_contacts(points, com, rotation, a, angle)
    over = [c for c in contacts if c.balance is not None]
    if not over and contacts[-1].end < angle - 1e-9:
        raise PivotError("the turn never carries the centre of mass over a pivot edge")
    count = max(2, int(np.ceil(np.rad2deg(angle) / config.step_deg)) + 1)
    angles = np.linspace(0.0, angle, count)
    start = pose_matrix(rotation, [xy[0], xy[1], height])
    poses = roll_poses(start, contacts, a, angles)
    # Until the first pivot's face comes down the hand turns with the part (a firm grip);
    # from there it turns back to its start orientation while the part rolls on, so the
    # part turns in the fingers only where the table's force drives it (past the balance).
    firm_until = min(angle, over[0].end if over else angle)
    hand_angles = np.where(angles <= firm_until + 1e-9, angles,
                           firm_until * (angle - angles) / max(angle - firm_until, 1e-9))
    tcp_path = hand_path(start, grasp, poses, a, hand_angles)
    # The loose grip lets the part slide up between the pads while the hand pushes it
    # round (a key's fingertips grazed the table as it landed): the hand rises by
    # ``landing_rise`` over the last ``landing_deg`` of the turn. Not earlier: the push
    # presses the edge onto the table, whose friction turns the part (rising over the
    # whole loose part, a key turned back with the hand).
    landing = np.deg2rad(config.landing_deg)
    share = np.clip((angles - max(firm_until, angle - landing)) / landing, 0.0, 1.0)
    tcp_path[:, 2, 3] += config.landing_rise * share
    _check_hand(points, grasp, poses, tcp_path, angles, config)
    mass = mass_estimate(points)
    loose = [c for c in contacts if c.start >= firm_until - 1e-9 and c.end > c.start]
    if loose:
        lever = _profile_distance(grasp.contacts.mean(axis=0), loose[0].vertex, rotation, a)
        reach = _profile_distance(com, loose[0].vertex, rotation, a)
        window = grip_force_window(mass, lever, reach)
        force = choose_force(window, config)
    else:                        # the hand turns with the part all the way
        window, force = (config.firm_force, config.firm_force), config.firm_force
    edges = np.array([contact_edge(points, roll_poses(start, contacts, a, [c.start])[0], c, a)
                      for c in contacts])
    forces = np.where(angles <= firm_until + 1e-9, config.firm_force, force)
    return PivotPlan(a, float(angle), grasp, start, contacts, angles, poses, tcp_path, force,
                     window, mass, poses[-1], edges, hand_angles, forces)


def _check_hand(points: np.ndarray, grasp: Grasp, poses: np.ndarray, tcp_path: np.ndarray,
                angles: np.ndarray, config: PivotConfig) -> None:
    """Raise :class:`PivotError` where the hand (open to the grip width) holds a cloud
    point or comes nearer the table than ``table_margin`` at some pose of the path."""
    in_hand = np.linalg.inv(poses) @ tcp_path           # grasps in the object frame
    clear = hand_clear_of_cloud(in_hand, points,
                                min(grasp.width + OPEN_MARGIN, HAND_OPENING))
    if not clear.all():
        bad = int(np.argmin(clear))
        raise PivotError(f"the hand runs into the part {np.rad2deg(angles[bad]):.0f}° into "
                         "the pivot")
    lowest = np.array([hand_lowest_height(in_hand[k:k + 1], poses[k, :3, :3], poses[k, :3, 3],
                                          grasp.width)[0] for k in range(len(poses))])
    if lowest.min() < config.table_margin:
        bad = int(np.argmin(lowest))
        raise PivotError(f"the hand reaches the table {np.rad2deg(angles[bad]):.0f}° into "
                         "the pivot")


def plan_tip(points: np.ndarray, com: np.ndarray, rotation: np.ndarray, height: float,
             axis: np.ndarray, angle: float, xy=(0.0, 0.0),
             config: PivotConfig | None = None, hand_turned: bool = False) -> PivotPlan:
    """A tip-over: the pivot of :func:`plan_pivot` onto the face the roll reaches at
    ``angle`` (radians; the first face past the first balance), but the hand grips firmly
    and turns with the part only to ``release_margin_deg`` past that balance, then lets
    go: the part falls the rest of the way about its pivot edge by itself.

    For parts too small for the turned hand: a 10 mm part turned to its face by the hand
    brings the fingertips to the table 72–90° into the turn, while its balance lies at
    about 45°. The closing line lies ``tip_end_fraction`` of the part's length across the
    axis from its far end where that is less than ``end_offset`` (10 mm from the far end
    of a 10 mm part is its pivot edge). The fall from the balance onto the face cannot
    carry the part over the face's far edge: it would need to rise again by what it fell,
    and the landing takes most of that energy (restitution 0.05).

    Checks: those of :func:`plan_pivot` along the firm path, a balance before ``angle``
    with the release before the face. Raises :class:`PivotError`. The plan's ``angles``
    end at the release; ``angle`` and ``end_pose`` are the face's.
    """
    config = config or PivotConfig()
    points = np.asarray(points, dtype=float)
    rotation = np.asarray(rotation, dtype=float)
    a, t = profile_frame(axis)
    contacts = roll_contacts(points, com, rotation, a, angle)
    over = next((c for c in contacts if c.balance is not None), None)
    if over is None:
        raise PivotError("the turn never carries the centre of mass over a pivot edge")
    release = over.balance + np.deg2rad(config.release_margin_deg)
    if release >= angle - np.deg2rad(config.step_deg):
        raise PivotError("the part reaches its face before the hand could let go past "
                         "the balance")
    length = float(np.ptp(points @ rotation.T @ t))
    config = replace(config, end_offset=min(config.end_offset,
                                            config.tip_end_fraction * length))
    grasp = pivot_grasp(points, rotation, height, a, config, hand_turned)
    count = max(2, int(np.ceil(np.rad2deg(release) / config.step_deg)) + 1)
    angles = np.linspace(0.0, release, count)
    start = pose_matrix(rotation, [xy[0], xy[1], height])
    poses = roll_poses(start, contacts, a, angles)
    tcp_path = hand_path(start, grasp, poses, a, angles)
    _check_hand(points, grasp, poses, tcp_path, angles, config)
    end_pose = roll_poses(start, contacts, a, np.array([angle]))[0]
    edges = np.array([contact_edge(points, roll_poses(start, contacts, a, [c.start])[0], c, a)
                      for c in contacts])
    forces = np.full(count, config.tip_force)
    return PivotPlan(a, float(angle), grasp, start, contacts, angles, poses, tcp_path,
                     config.tip_force, (config.tip_force, config.tip_force),
                     mass_estimate(points), end_pose, edges, angles.copy(), forces,
                     release_angle=float(release))


def hand_path(start: np.ndarray, grasp: Grasp, poses: np.ndarray, axis: np.ndarray,
              hand_angles: np.ndarray) -> np.ndarray:
    """(K, 4, 4) world TCP poses: the hand turned by ``hand_angles`` (K,) radians about
    ``axis`` from its start pose (``start`` @ ``grasp.pose``), its closing line through
    the middle of the contacts moving with the part's ``poses`` (K, 4, 4). The part turns
    in the fingers about that line; the TCP keeps its offset from it in the hand."""
    tcp_start = start @ grasp.pose
    point = grasp.contacts.mean(axis=0)
    offset = tcp_start[:3, 3] - (start[:3, :3] @ point + start[:3, 3])
    path = np.empty((len(poses), 4, 4))
    for k, (pose, turn) in enumerate(zip(poses, hand_angles)):
        rotation = axis_rotation(axis, turn)
        path[k] = np.eye(4)
        path[k, :3, :3] = rotation @ tcp_start[:3, :3]
        path[k, :3, 3] = pose[:3, :3] @ point + pose[:3, 3] + rotation @ offset
    return path


def _profile_distance(p: np.ndarray, q: np.ndarray, rotation: np.ndarray,
                      axis: np.ndarray) -> float:
    """m: distance between two object-frame points across the world ``axis`` (the
    distance of the lines through them along it) with the part placed with ``rotation``."""
    d = np.asarray(rotation) @ (np.asarray(p) - np.asarray(q))
    return float(np.linalg.norm(d - (d @ axis) * axis))


def contact_edge(points: np.ndarray, pose: np.ndarray, contact: RollContact,
                 axis: np.ndarray) -> np.ndarray:
    """(2, 3) world segment of a contact line with the part at ``pose`` (4×4): through
    the contact vertex along ``axis``, as long as the cloud's points within the support
    band of the line reach."""
    world = np.asarray(points, dtype=float) @ pose[:3, :3].T + pose[:3, 3]
    vertex = pose[:3, :3] @ contact.vertex + pose[:3, 3]
    off = world - vertex
    across = off - np.outer(off @ axis, axis)
    near = np.linalg.norm(across, axis=1) <= SUPPORT_BAND
    along = off[near] @ axis
    return np.stack([vertex + along.min() * axis, vertex + along.max() * axis])


def pivot_axes(points: np.ndarray, rotation: np.ndarray, min_length: float = 0.004,
               merge_deg: float = 10.0) -> np.ndarray:
    """(E, 3) distinct horizontal world axes to pivot about from the placement
    ``rotation``: the directions of the support polygon's edges at least ``min_length``
    long (both senses), near-parallel ones (within ``merge_deg``) merged, longest first.
    A rounded end gives many short edges; they are no edge to stand on."""
    world = np.asarray(points, dtype=float) @ np.asarray(rotation).T
    low = world[world[:, 2] <= world[:, 2].min() + SUPPORT_BAND]
    try:
        hull = ConvexHull(low[:, :2])
    except (QhullError, ValueError):
        return np.zeros((0, 3))
    edges = [(low[j, :2] - low[i, :2]) for i, j in hull.simplices]
    edges = sorted((e for e in edges if np.linalg.norm(e) >= min_length),
                   key=lambda e: -np.linalg.norm(e))
    axes: list[np.ndarray] = []
    for edge in edges:
        d = np.array([*edge / np.linalg.norm(edge), 0.0])
        # Across an edge too: a rounded end has no straight edge, the part pivots about
        # its end point (a key with round ends, about the axis across its width).
        for direction in (d, np.cross(UP, d)):
            if all(abs(direction @ other) < np.cos(np.deg2rad(merge_deg)) for other in axes):
                axes += [direction, -direction]
    return np.array(axes).reshape(-1, 3)


def candidate_pivots(points: np.ndarray, com: np.ndarray, rotation: np.ndarray,
                     height: float, xy=(0.0, 0.0), max_angle: float = np.pi,
                     min_tip_deg: float = 2.0, config: PivotConfig | None = None
                     ) -> list[PivotPlan]:
    """Every pivot of the placement (``rotation``, ``height``, origin at ``xy``) that
    passes :func:`plan_pivot`'s checks: about each axis of :func:`pivot_axes`, onto each
    face of the roll (a contact's end) up to ``max_angle`` on which the cloud rests with
    a tipping angle of at least ``min_tip_deg`` (:func:`~stableplace.regrasp.support.
    support_of`), with the hand either way round about its approach, gripped
    ``end_offset`` from the far end or, where that fails, at the first of
    ``closer_end_offsets`` that passes; where the hand
    cannot follow the turn onto the first such face past the first balance, the tip-over
    onto it (:func:`plan_tip`). Sorted by axis, then angle; no IK (the arm's reach is the
    executor's)."""
    from stableplace.regrasp.support import support_of
    config = config or PivotConfig()
    offsets = [config] + [replace(config, end_offset=o) for o in config.closer_end_offsets]
    plans = []
    for axis in pivot_axes(points, rotation):
        try:
            contacts = roll_contacts(points, com, rotation, axis, max_angle)
        except PivotError:
            continue
        ends = [c.end for c in contacts if c.end > np.deg2rad(5.0) and c.end > c.start]
        # A noisy cloud's profile rolls over many short edges onto one face: of stops
        # within 5° of each other only the last is that face.
        ends = [e for e in ends if not any(e < f <= e + np.deg2rad(5.0) for f in ends)]
        # A tip-over (plan_tip) lands on the first face the part rests on past its first
        # balance: the fall goes no further.
        balanced = [c.end for c in contacts if c.balance is not None]
        tip_face = None
        for end in ends:
            turned = axis_rotation(axis, end) @ np.asarray(rotation)
            if support_of(points, com, turned).tip_angle < np.deg2rad(min_tip_deg):
                continue
            first_face = tip_face is None and bool(balanced) and end >= balanced[0] - 1e-9
            if first_face:
                tip_face = end
            for hand_turned in (False, True):
                plan = _first_plan(plan_pivot, offsets, points, com, rotation, height, axis,
                                   end, xy, hand_turned)
                if plan is None and first_face:
                    # too small for the turned hand: let go past the balance
                    plan = _first_plan(plan_tip, offsets, points, com, rotation, height,
                                       axis, end, xy, hand_turned)
                if plan is not None:
                    plans.append(plan)
    return plans


def _first_plan(planner, configs: list[PivotConfig], *args) -> PivotPlan | None:
    """``planner(*args[:-1], config, args[-1])`` (:func:`plan_pivot` or
    :func:`plan_tip`) with the first of ``configs`` that passes its checks, or None."""
    for config in configs:
        try:
            return planner(*args[:-1], config, args[-1])
        except PivotError:
            continue
    return None
