"""Antipodal grasp candidates on an object's point cloud, in the object frame.

Grasp frame (= the Panda's TCP frame, :mod:`stableplace.sim.robot`): origin midway
between the two contact points (or up to ``GraspConfig.depths`` behind it along the
approach, so that the contacts sit nearer the fingertips), z the approach direction
(from the hand towards the object), y the closing axis (the line through the contacts),
x = y × z. A grasp is the 4×4 pose of that frame in the *object* frame, so it stays
valid wherever the object is placed: its world pose in a placement (R, t) is
T(R, t) · grasp.

Candidates are pairs of cloud points whose outward normals oppose along the line joining
them within a friction cone, not farther apart than the open hand allows, each with several
approach directions perpendicular to the closing axis (both signs of the closing axis: the
hand is symmetric, but while it holds the object the two are different hand poses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stableplace.geometry.pointcloud import estimate_normals

#: Widest grasp: the Panda hand opens 0.08 m; 5 mm a side stays free for pose errors.
MAX_WIDTH = 0.07
HAND_OPENING = 0.08


@dataclass(frozen=True)
class GraspConfig:
    max_width: float = MAX_WIDTH
    min_width: float = 0.004
    friction_deg: float = 15.0     # half-angle of the cone around the contact line
    cloud_points: int = 1500       # the cloud is subsampled to this many points first
    anchors: int = 400             # points tried as the first contact
    pairs: int = 160               # antipodal pairs kept, spread out (diverse_subset)
    #: and at most this many of those that fingers reach only from some approaches
    #: (:func:`outermost`, e.g. the walls of a boss on a plate), spread out likewise.
    #: 0 by default: with 80 (the flip figures of 2026-12-15) the oracle T-nut
    #: flip of the tests drew other nodes and its part came away with the hand on
    #: release (docs/regrasp.md); 80 is what the random objects' 15 of 36 used.
    partial_pairs: int = 0
    approaches: int = 12           # evenly spread approaches per pair and closing sign
    #: How far the contacts lie in front of the TCP, towards the fingertips: the Panda's
    #: pads span about −9 … +6 mm around it, and on flat parts lying on the table only
    #: the fingertips can reach the sides without touching the table.
    depths: tuple[float, ...] = (0.0, 0.005)
    normal_neighbours: int = 16
    probe_points: int = 400        # cloud points the hand model is checked against
    #: m: the hand closed to the grasp's width keeps this far from every cloud point
    #: outside the slab between its pads (:func:`~stableplace.grasping.hand.
    #: fingers_clear_when_closed`, on the whole cloud; 0: not checked). A fingertip that
    #: closes onto another feature of a small part (a 10 mm T-nut's flange corner 0.7 mm
    #: in front of the tip of a grasp across its stem) wedges the part out; 1 mm is of
    #: the order of the aim's errors on the table (the part settles, the tracked re-aim).
    #: Off by default: at 0.5 mm it left the demo T-nut 3827 of 5467 candidates and cost
    #: one of its initial placements its plan (docs/experiments/2026-12-25-small-parts.md).
    closed_margin: float = 0.0


@dataclass(frozen=True)
class Grasp:
    """One candidate: TCP pose in the object frame, opening width and the two contacts."""

    index: int
    pose: np.ndarray       # (4, 4) object frame
    width: float           # metres between the contacts
    contacts: np.ndarray   # (2, 3) object frame
    #: m, the narrower finger's contact patch (:func:`contact_patches`): near 0 where a
    #: pad would touch the part at a point or along an edge only
    patch: float = 0.0

    @property
    def opening(self) -> float:
        """How far the hand opens before closing on this grasp (width + 2 cm, ≤ 8 cm)."""
        from stableplace.grasping.hand import pregrasp_opening
        return float(pregrasp_opening(self.width))

    @property
    def approach(self) -> np.ndarray:
        return self.pose[:3, 2]

    @property
    def closing(self) -> np.ndarray:
        return self.pose[:3, 1]

    def to_dict(self) -> dict:
        return {"index": self.index, "pose": np.round(self.pose, 8).tolist(),
                "width": round(self.width, 6), "contacts": np.round(self.contacts, 8).tolist(),
                "patch": round(self.patch, 6)}


def antipodal_pairs(points: np.ndarray, normals: np.ndarray, rng: np.random.Generator,
                    config: GraspConfig) -> np.ndarray:
    """Index pairs (i, j) of antipodal points: (P, 2), at most ``config.pairs`` that
    fingers reach from any approach (:func:`reachable_all_round`) and
    ``config.partial_pairs`` that they reach only from some (:func:`outermost`).

    With outward normals and d the unit vector from i to j, i is antipodal to j when
    n_i·d ≤ −cos(cone) and n_j·d ≥ cos(cone).
    """
    cosine = np.cos(np.deg2rad(config.friction_deg))
    anchors = rng.choice(len(points), min(config.anchors, len(points)), replace=False)
    delta = points[None, :, :] - points[anchors, None, :]          # (A, N, 3)
    distance = np.linalg.norm(delta, axis=-1)
    direction = delta / np.maximum(distance, 1e-12)[..., None]
    ok = (distance >= config.min_width) & (distance <= config.max_width)
    ok &= np.einsum("ak,ank->an", normals[anchors], direction) <= -cosine
    ok &= np.einsum("nk,ank->an", normals, direction) >= cosine
    first, second = np.nonzero(ok)
    pairs = np.stack([anchors[first], second], axis=1)
    if len(pairs) == 0:
        return pairs.reshape(0, 2)
    pairs = np.unique(np.sort(pairs, axis=1), axis=0)
    all_round = reachable_all_round(points, pairs)
    chosen = pairs[all_round]
    chosen = chosen[diverse_subset(pair_features(points, chosen), config.pairs, rng)]
    if config.partial_pairs <= 0 or all_round.all():
        return chosen
    partial = pairs[~all_round]
    partial = partial[outermost(points, partial, reach_ahead=tip_reach(max(config.depths)))]
    if len(partial) == 0:
        return chosen
    partial = partial[diverse_subset(pair_features(points, partial), config.partial_pairs,
                                     rng)]
    return np.vstack([chosen, partial])


def reachable_all_round(points: np.ndarray, pairs: np.ndarray, pad_radius: float = 0.008,
                        finger_thickness: float = 0.025, margin: float = 0.002,
                        chunk: int = 512) -> np.ndarray:
    """(P,) mask of pairs whose fingers can close from any approach: no cloud point lies
    beyond a contact, along the closing line, within a disc of a pad's size round it.
    Stricter than :func:`outermost`: these pairs give grasps in most placements."""
    keep = np.ones(len(pairs), dtype=bool)
    squared = np.einsum("nk,nk->n", points, points)
    for start in range(0, len(pairs), chunk):
        block = pairs[start:start + chunk]
        a, b = points[block[:, 0]], points[block[:, 1]]
        half = np.linalg.norm(b - a, axis=1) / 2.0
        axis = (b - a) / (2.0 * half[:, None])
        centre = (a + b) / 2.0
        # Coordinates relative to each pair's centre from (N, B) products, not (B, N, 3)
        # differences: along the axis, and squared distance to the centre.
        along = points @ axis.T - np.einsum("bk,bk->b", centre, axis)
        distance2 = squared[:, None] - 2.0 * (points @ centre.T) + \
            np.einsum("bk,bk->b", centre, centre)
        radial2 = distance2 - along * along
        reach = np.abs(along)
        beyond = (reach > half + margin) & (reach < half + finger_thickness) & \
            (radial2 < pad_radius ** 2)
        keep[start:start + chunk] = ~beyond.any(axis=0)
    return keep


def tip_reach(depth: float) -> float:
    """How far the fingertips reach beyond a grasp's contacts along its approach when the
    contacts lie ``depth`` in front of the TCP."""
    from stableplace.grasping.hand import FINGER_LENGTH, FINGER_START, TCP_OFFSET
    return FINGER_START + FINGER_LENGTH - TCP_OFFSET - depth


def outermost(points: np.ndarray, pairs: np.ndarray, reach_ahead: float = 0.0022,
              reach_behind: float = 0.008, half_width: float = 0.008,
              finger_thickness: float = 0.025, margin: float = 0.002, approaches: int = 24,
              chunk: int = 256) -> np.ndarray:
    """(P,) mask of pairs that closing fingers really reach from some approach: for at
    least one of ``approaches`` directions perpendicular to the closing line, no cloud
    point lies beyond a contact, along that line (up to a finger's thickness), within
    the pad's footprint: from ``reach_ahead`` beyond the contacts along the approach
    (where the fingertips end, :func:`tip_reach`; ahead of them the fingers touch
    nothing; the default is that of contacts 5 mm in front of the TCP) to
    ``reach_behind`` back towards the palm, and ``half_width`` to either side. Else the
    fingers stop on that point first (pairs across a bore).

    Why per approach: a pad is a short rectangle, not a disc round the closing line. The
    walls of a boss standing on a plate have the plate a few millimetres below their
    contacts, beyond them along the closing line; a disc of the pad's size dropped those
    pairs although fingers coming from above end above the plate (the flanged block
    bearing lying on its flange had no grasp from above at all).
    """
    keep = np.zeros(len(pairs), dtype=bool)
    for start in range(0, len(pairs), chunk):
        half, axis, rel, along = _along_pairs(points, pairs[start:start + chunk])
        beyond = (np.abs(along) > half[:, None] + margin) & \
            (np.abs(along) < half[:, None] + finger_thickness)
        directions = _perpendicular_circle(axis, approaches)               # (B, A, 3)
        sides = np.cross(axis[:, None, :], directions)
        ahead = np.einsum("pnk,pak->pan", rel, directions)                 # (B, A, N)
        across = np.einsum("pnk,pak->pan", rel, sides)
        blocked = beyond[:, None, :] & (ahead <= reach_ahead) & (ahead >= -reach_behind) \
            & (np.abs(across) <= half_width)
        keep[start:start + chunk] = ~blocked.any(axis=2).all(axis=1)
    return keep


def _along_pairs(points: np.ndarray, block: np.ndarray):
    """For (B, 2) index pairs: half their distance (B,), the unit closing axis (B, 3), every
    point relative to each pair's centre (B, N, 3) and its coordinate along the axis
    (B, N)."""
    a, b = points[block[:, 0]], points[block[:, 1]]
    half = np.linalg.norm(b - a, axis=1) / 2.0
    axis = (b - a) / (2.0 * half[:, None])
    rel = points[None] - ((a + b) / 2.0)[:, None]
    return half, axis, rel, np.einsum("pnk,pk->pn", rel, axis)


def _perpendicular_circle(axes: np.ndarray, count: int) -> np.ndarray:
    """(B, count, 3) unit vectors evenly round each of the (B, 3) unit ``axes``: the
    approach directions (hand → object) of grasps closing along each axis."""
    helper = np.eye(3)[np.argmin(np.abs(axes), axis=1)]
    e1 = np.cross(axes, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(axes, e1)
    angles = 2 * np.pi * np.arange(count) / count
    return np.cos(angles)[None, :, None] * e1[:, None] + np.sin(angles)[None, :, None] * e2[:, None]


def pair_features(points: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """(P, 6) features of contact pairs: centre (in units of the cloud's radius) and the
    sign-free closing axis, so that distances compare where and along what a pair grips."""
    first, second = points[pairs[:, 0]], points[pairs[:, 1]]
    radius = max(float(np.linalg.norm(points - points.mean(axis=0), axis=1).max()), 1e-9)
    axis = second - first
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # a and −a are the same line: pick the sign that makes the largest component positive.
    axis *= np.sign(axis[np.arange(len(axis)), np.argmax(np.abs(axis), axis=1)])[:, None]
    return np.hstack([(first + second) / 2.0 / radius, axis])


def diverse_subset(features: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of ``count`` rows spread out by farthest-point sampling from a random start.

    Plain random subsets miss rare but important pairs (the short end faces of a T-nut,
    the few pairs high enough above the table in some placement).
    """
    if len(features) <= count:
        return np.arange(len(features))
    chosen = [int(rng.integers(len(features)))]
    distance = np.linalg.norm(features - features[chosen[0]], axis=1)
    for _ in range(count - 1):
        chosen.append(int(np.argmax(distance)))
        distance = np.minimum(distance, np.linalg.norm(features - features[chosen[-1]], axis=1))
    return np.array(chosen)


def grasp_frames(center: np.ndarray, closing: np.ndarray, approaches: np.ndarray
                 ) -> np.ndarray:
    """(A, 4, 4) TCP poses at ``center`` with y = ``closing`` and z = each approach
    (unit vectors perpendicular to the closing axis)."""
    y = closing / np.linalg.norm(closing)
    poses = np.tile(np.eye(4), (len(approaches), 1, 1))
    poses[:, :3, 0] = np.cross(y, approaches)
    poses[:, :3, 1] = y
    poses[:, :3, 2] = approaches
    poses[:, :3, 3] = center
    return poses


def approach_directions(closing: np.ndarray, count: int, offset: float,
                        downs: np.ndarray | None = None, fractions=(0.2, 0.35, 0.5, 0.65, 0.8),
                        max_pair_angle_deg: float = 135.0) -> np.ndarray:
    """Unit approaches perpendicular to ``closing``: ``count`` evenly spread ones, plus,
    given the object-frame gravity directions of the placement types (``downs``), targeted
    ones.

    A grasp's approach tilt in a placement is the angle between its object-frame approach
    and that placement's gravity direction u. A grasp shared by two types must be steep
    in both, so the useful approaches lie on the arc between the projections of u_j and u_k
    onto the plane of approaches: a few fractions of each such arc are added, and each
    projection itself (straight down in that type).
    """
    y = closing / np.linalg.norm(closing)
    helper = np.eye(3)[np.argmin(np.abs(y))]
    e1 = np.cross(y, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(y, e1)
    angles = list(offset + 2 * np.pi * np.arange(count) / count)
    if downs is not None:
        flat = [np.arctan2(d @ e2, d @ e1) for d in downs
                if np.linalg.norm(d - (d @ y) * y) > 0.3]
        angles += flat
        for i, a in enumerate(flat):
            for b in flat[i + 1:]:
                gap = (b - a + np.pi) % (2 * np.pi) - np.pi
                if 1e-3 < abs(gap) <= np.deg2rad(max_pair_angle_deg):
                    angles += [a + f * gap for f in fractions]
    angles = np.asarray(angles)
    return np.cos(angles)[:, None] * e1 + np.sin(angles)[:, None] * e2


def contact_patches(grasp_poses: np.ndarray, points: np.ndarray, band: float = 0.0015,
                    half_width: float | None = None, chunk: int = 256) -> np.ndarray:
    """(G,) width of the contact patch of the narrower finger of each grasp (object-frame
    TCP poses), from the cloud ``points``.

    Closing, a pad stops at the outermost points in its footprint (TCP frame: the finger's
    length along z, ``half_width`` to either side in x, by default the pad's
    :data:`~stableplace.grasping.hand.PAD_HALF_WIDTH`); the patch is those within
    ``band`` of it. Its width is √12 times the standard deviation of the patch across
    its narrower principal direction in the pad's plane (the side of a uniform strip):
    ~0 for a point or an edge contact, about which the part pivots however hard it is
    squeezed (random object ``030`` fell out of a 120 N grasp held at two points when
    the hand turned), the face's width for a flat contact.
    """
    from stableplace.grasping.hand import (
        FINGER_LENGTH,
        FINGER_START,
        PAD_HALF_WIDTH,
        TCP_OFFSET,
        points_in_frames,
    )
    half_width = PAD_HALF_WIDTH if half_width is None else half_width
    z_low, z_tip = FINGER_START - TCP_OFFSET, FINGER_START + FINGER_LENGTH - TCP_OFFSET
    widths = np.zeros(len(grasp_poses))
    for start in range(0, len(grasp_poses), chunk):
        poses = grasp_poses[start:start + chunk]
        x, y, z = points_in_frames(poses, points)                      # (B, N) each
        # About 40 % of the (grasp, point) pairs lie in a pad's footprint: the rest is
        # done on those alone, as flat lists in row order (grasp indices ascending).
        inside = np.abs(x) <= half_width
        inside &= z >= z_low
        inside &= z <= z_tip
        grasp = np.nonzero(inside)[0]
        fx, fy, fz = x[inside], y[inside], z[inside]
        narrowest = np.full(len(poses), np.inf)
        for side in (1.0, -1.0):
            outward = side * fy
            under = outward > 0
            g, out = grasp[under], outward[under]
            top = _group_maxima(g, out, len(poses))
            patch = out >= top[g] - band
            narrowest = np.minimum(narrowest, _strip_widths(g[patch], fx[under][patch],
                                                            fz[under][patch], len(poses)))
        widths[start:start + chunk] = narrowest
    return widths


def _group_maxima(group: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """(count,) largest of ``values`` per group (``group``: ascending group indices in
    [0, count)); −inf for empty groups. One ``reduceat`` over the runs of equal indices
    (``np.maximum.at`` took a quarter of the patches' time)."""
    top = np.full(count, -np.inf)
    if len(group):
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        top[group[starts]] = np.maximum.reduceat(values, starts)
    return top


def _strip_widths(group: np.ndarray, x: np.ndarray, z: np.ndarray, count: int
                  ) -> np.ndarray:
    """(count,) √12 × the smaller principal standard deviation of the (x, z) points of
    each group (``group``: each point's group index in [0, count)); 0 for groups of
    fewer than three points."""
    n = np.bincount(group, minlength=count).astype(float)
    safe = np.maximum(n, 1.0)
    mx = np.bincount(group, x, minlength=count) / safe
    mz = np.bincount(group, z, minlength=count) / safe
    dx, dz = x - mx[group], z - mz[group]
    sxx = np.bincount(group, dx * dx, minlength=count) / safe
    szz = np.bincount(group, dz * dz, minlength=count) / safe
    sxz = np.bincount(group, dx * dz, minlength=count) / safe
    smallest = 0.5 * (sxx + szz) - np.sqrt(0.25 * (sxx - szz) ** 2 + sxz ** 2)
    return np.where(n >= 3, np.sqrt(12.0 * np.maximum(smallest, 0.0)), 0.0)


def sample_grasps(points: np.ndarray, rng: np.random.Generator,
                  config: GraspConfig | None = None, downs: np.ndarray | None = None
                  ) -> list[Grasp]:
    """Antipodal grasp candidates from an object-frame cloud (its normals are estimated,
    oriented away from the centroid), pruned by the model of the hand against the
    cloud: the open hand must hold no cloud point, and the contacts must be the outermost
    points under the finger pads (else the fingers would close on something else).

    Args:
        downs: (T, 3) object-frame gravity directions of the placement types the grasps
            are for; adds the targeted approaches of :func:`approach_directions`.
    """
    from threadpoolctl import threadpool_limits
    config = config or GraspConfig()
    # The matrix products here are thin (4 columns) and memory-bound: BLAS threads only
    # contend (on a busy 2-core machine they tripled the CPU time of the hand checks).
    with threadpool_limits(1, user_api="blas"):
        return _sample_grasps(points, rng, config, downs)


def _sample_grasps(points: np.ndarray, rng: np.random.Generator, config: GraspConfig,
                   downs: np.ndarray | None) -> list[Grasp]:
    from stableplace.grasping.hand import (
        fingers_clear_when_closed,
        hand_clear_of_cloud,
        pregrasp_opening,
    )
    points = np.asarray(points, dtype=float)
    dense = points
    if len(points) > config.cloud_points:
        points = points[rng.choice(len(points), config.cloud_points, replace=False)]
    normals = estimate_normals(points, k=config.normal_neighbours)
    poses, widths, contact_list = [], [], []
    for i, j in antipodal_pairs(points, normals, rng, config):
        contacts = points[[i, j]]
        center = contacts.mean(axis=0)
        width = float(np.linalg.norm(contacts[1] - contacts[0]))
        for sign in (1.0, -1.0):
            closing = sign * (contacts[1] - contacts[0])
            offset = rng.uniform(0.0, 2 * np.pi / config.approaches)
            frames = grasp_frames(center, closing,
                                  approach_directions(closing, config.approaches, offset, downs))
            for depth in config.depths:
                shifted = frames.copy()
                shifted[:, :3, 3] -= depth * frames[:, :3, 2]
                poses.append(shifted)
                widths += [width] * len(shifted)
                contact_list += [contacts] * len(shifted)
    if not poses:
        return []
    poses = np.concatenate(poses)
    widths = np.asarray(widths)
    probe = points[rng.choice(len(points), min(len(points), config.probe_points),
                              replace=False)]
    # Closed to the part (+4 mm), the fingers reject most candidates; the pre-grasp
    # opening is checked on the rest only.
    kept = np.flatnonzero(hand_clear_of_cloud(poses, probe, widths + 0.004))
    kept = kept[hand_clear_of_cloud(poses[kept], probe, pregrasp_opening(widths[kept]))]
    if config.closed_margin > 0:
        # The whole cloud: the fingertip's neighbour feature is a few points.
        kept = kept[fingers_clear_when_closed(poses[kept], dense, widths[kept],
                                              config.closed_margin)]
    # The patches from the whole cloud: the subsample leaves a 1 cm face a few points.
    patches = contact_patches(poses[kept], dense)
    return [Grasp(n, poses[k], float(widths[k]), contact_list[k], float(patch))
            for n, (k, patch) in enumerate(zip(kept, patches))]
