"""Regrasp planning from an object-only point cloud, and its Python entry point
:func:`plan_regrasp` (``stableplace.plan_regrasp``).

The cloud lies in the table frame (z up, table z = 0, as ``stableplace observe`` writes
it); the planner's object frame is the cloud's own frame: the part is observed at the
identity pose. ``table_from_input`` (input → table, 4×4 or :class:`Pose`), when the
cloud came from another frame (a segmented scene), maps the robot's base given in the
input frame onto the table and gives every pose of the plan in both frames. The planner
sees the cloud only; executing in simulation needs the true mesh and its pose at
observation, which are used only after the plan is made.

>>> import numpy as np
>>> from stableplace.regrasp.cloud_plan import base_in_table
>>> base = base_in_table((-0.5, 0.0, 0.0, 90.0))
>>> np.round(base.rotation[:, 0], 6).tolist(), base.translation.tolist()
([0.0, 1.0, 0.0], [-0.5, 0.0, 0.0])
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.pose import Pose
from stableplace.regrasp.placements import PlacementType, oracle_types
from stableplace.sim.robot import ARM_JOINT_NAMES, BASE_POSITION, base_pose, base_yaw

#: m / radians: a pose file's rotation this far from orthonormal is refused.
RIGID_TOLERANCE = 1e-5


def read_pose_file(path) -> Pose:
    """A rigid pose from a JSON file: :meth:`Pose.to_dict`'s output (``quaternion_xyzw``
    and ``translation``, or its ``matrix``) or a bare ``{"matrix": 4×4}``; a one-line
    :class:`StableplaceError` when unreadable or not rigid."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
        pose = Pose.from_dict(data)
        matrix = np.asarray(data["matrix"], dtype=float) if "matrix" in data else pose.matrix
    except OSError as error:
        raise StableplaceError(f"{path}: cannot read the pose file ({error.strerror})") \
            from None
    except (ValueError, KeyError, TypeError, AttributeError):
        raise StableplaceError(f"{path}: not a pose file (JSON with quaternion_xyzw and "
                               "translation, or a 4x4 matrix)") from None
    if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
        raise StableplaceError(f"{path}: the pose is not a finite 4x4 matrix")
    rotation = matrix[:3, :3]
    if np.abs(rotation.T @ rotation - np.eye(3)).max() > RIGID_TOLERANCE \
            or np.linalg.det(rotation) <= 0 \
            or np.abs(matrix[3] - [0.0, 0.0, 0.0, 1.0]).max() > RIGID_TOLERANCE:
        raise StableplaceError(f"{path}: the pose is not rigid (its rotation is not "
                               "orthonormal with determinant 1, or its last row is not "
                               "0 0 0 1)")
    return pose


def base_in_table(base=None, table_from_input: Pose | None = None) -> Pose:
    """The robot base (``panda_link0`` → table), upright on the table.

    ``base``: None (the default, :data:`~stableplace.sim.robot.BASE_POSITION`, yaw 0 in
    the table frame), (x, y, z, yaw in degrees) or a :class:`Pose`, both in the input
    frame. Through ``table_from_input`` its position maps onto the table and its yaw is
    that of its x axis projected onto the table plane: the base is assumed to stand
    upright on the table's normal.
    """
    if base is None:
        return base_pose(BASE_POSITION, 0.0)
    if not isinstance(base, Pose):
        x, y, z, yaw = (float(v) for v in base)
        base = base_pose((x, y, z), np.deg2rad(yaw))
    if table_from_input is not None:
        base = table_from_input @ base
    return base_pose(base.translation, base_yaw(base))


def types_in_cloud_frame(types: list[PlacementType], mesh_pose: Pose) -> list[PlacementType]:
    """Placement types of a mesh (its frame) in the cloud's frame, where the mesh lay at
    ``mesh_pose`` (mesh → cloud frame): what the true mesh's types (``--placements
    oracle``) are in the frame the planner uses."""
    out = []
    for t in types:
        rotation = t.rotation @ mesh_pose.rotation.T
        shift = rotation @ mesh_pose.translation
        out.append(replace(t, rotation=rotation, height=float(t.height - shift[2]),
                           symmetric=tuple(mesh_pose.rotation @ d for d in t.symmetric),
                           axis=None if t.axis is None else mesh_pose.rotation @ t.axis))
    return out


def regrasp_cloud(cloud, goal="flip", base=None, seed: int = 0, noises: int = 1024,
                  placements: str = "predicted", mesh=None, mesh_pose: Pose | None = None,
                  segment: bool = False, near=None, hint: str = "segment=True",
                  table_from_input: Pose | None = None, execute: bool = False,
                  gui: bool = False, convex_pieces: bool = True,
                  tilted_releases: bool = True, config=None) -> dict:
    """Plan (and, with ``execute``, run in PyBullet) a regrasp from an object-only cloud
    in the table frame; the plan JSON (docs/plan-format.md).

    With ``segment``, ``cloud`` is a scene, cut down to its object first (``near``: a
    point near it, input frame) and the segmentation's table frame replaces
    ``table_from_input``; without it, a cloud that still holds a table is refused, the
    error naming ``hint`` (:func:`stableplace.predict.api.object_cloud`).
    ``mesh`` (a :class:`RigidObject`) and ``mesh_pose`` (mesh → input frame at
    observation) stand for the real part: ``execute`` and ``placements="oracle"`` need
    them, the planner never sees them. ``config``: a :class:`~stableplace.regrasp.task.
    RegraspConfig` instead of the one ``noises``, ``convex_pieces`` and
    ``tilted_releases`` make."""
    from stableplace.regrasp.task import (
        RegraspConfig,
        check_goal,
        check_placement_source,
        placement_types,
        run_regrasp,
    )
    check_placement_source(placements)
    check_goal(goal)
    if (mesh is None) != (mesh_pose is None):
        raise StableplaceError("--mesh and --mesh-pose go together (the true part and its "
                               "pose at observation)")
    if execute and mesh is None:
        raise StableplaceError("--execute with a cloud needs --mesh FILE and --mesh-pose "
                               "POSE.json (the true part and its pose at observation)")
    if placements == "oracle" and mesh is None:
        raise StableplaceError("--placements oracle with a cloud needs --mesh and "
                               "--mesh-pose (the true part's stable poses)")
    from stableplace.predict.api import object_cloud
    # A scene is cut down to its object (its table frame replaces ``table_from_input``);
    # an object cloud that still holds a table is refused, naming ``hint``.
    cloud, found = object_cloud(cloud, segment, near, hint)
    if segment:
        table_from_input = found
    base = base_in_table(base, table_from_input)
    # The mesh at observation, mesh → table frame = the planner's object frame.
    in_table = None if mesh_pose is None else (
        mesh_pose if table_from_input is None else table_from_input @ mesh_pose)
    identity = Pose.identity()
    if placements == "oracle":
        types = types_in_cloud_frame(oracle_types(mesh), in_table)
    else:
        types = placement_types("predicted", None, cloud, identity, noises=noises, seed=seed)
    return run_regrasp(mesh, np.asarray(cloud.points), types, identity, goal,
                       np.random.default_rng(seed), execute=execute, gui=gui,
                       config=config or RegraspConfig(noises=noises,
                                                      convex_pieces=convex_pieces,
                                                      tilted_releases=tilted_releases),
                       base=base, table_from_input=table_from_input, mesh_pose=in_table)


@dataclass(frozen=True)
class PlannedStep:
    """One pick-and-place of a :class:`RegraspPlan`, table frame.

    Attributes:
        grasp: (4, 4) TCP pose in the object frame.
        pick, place: (4, 4) object poses (object frame → table) picked and placed.
        phases: phase name → (K, 7) joint waypoints, radians, in the order of
            :data:`~stableplace.regrasp.trajectory.PHASES` (empty when the plan has no
            trajectories).
        tcp_end: phase name → (4, 4) TCP pose at the phase's end.
    """

    grasp: np.ndarray
    pick: np.ndarray
    place: np.ndarray
    phases: dict
    tcp_end: dict


@dataclass(frozen=True)
class RegraspPlan:
    """What :func:`plan_regrasp` returns.

    Attributes:
        ok: a plan was found (with its joint paths).
        reason: why not ("" when ``ok``).
        joint_names: the 7 arm joints the waypoints are for (``panda_joint1`` …).
        base: (4, 4) robot base ``panda_link0`` → table.
        steps: the pick-and-places, in order.
        data: the plan JSON as a dict (docs/plan-format.md).
    """

    ok: bool
    reason: str
    joint_names: tuple
    base: np.ndarray
    steps: tuple
    data: dict

    def to_json(self) -> str:
        return json.dumps(self.data, indent=1)

    @classmethod
    def from_dict(cls, data: dict) -> RegraspPlan:
        """From a plan JSON (a ``plan.json`` read back, format 2)."""
        return _as_plan(data)


def _as_plan(data: dict) -> RegraspPlan:
    plan = data.get("plan")
    steps = []
    for step in (plan or {}).get("steps", []):
        phases = step.get("phases") or []
        steps.append(PlannedStep(
            grasp=np.array(step["grasp"]["pose"]),
            pick=Pose(step["pick"]["object_rotation"], step["pick"]["object_position"]).matrix,
            place=Pose(step["place"]["object_rotation"],
                       step["place"]["object_position"]).matrix,
            phases={p["name"]: np.array(p["waypoints"]) for p in phases},
            tcp_end={p["name"]: np.array(p["tcp_end"]["table"]["matrix"]) for p in phases}))
    reason = data.get("reason", "") or (plan or {}).get("trajectory_reason", "")
    ok = plan is not None and not reason
    robot = data.get("robot") or {}
    base = np.array(robot["base"]["table"]["matrix"]) if robot else np.full((4, 4), np.nan)
    return RegraspPlan(ok, reason, ARM_JOINT_NAMES, base, tuple(steps), data)


def plan_regrasp(points, goal="flip", base=None, seed: int = 0, noises: int = 1024,
                 segment: bool = False, near=None, table_from_input=None,
                 convex_pieces: bool = True, tilted_releases: bool = True,
                 config=None) -> RegraspPlan:
    """Plan a regrasp with the Panda from a cloud; nothing is simulated.

    Args:
        points: the part's cloud in the table frame (z up, table z = 0), or with
            ``segment`` a scene (table and objects) in any frame: an (N, 3) array, a
            :class:`PointCloud` or anything with ``.points``. An object cloud that still
            holds a table plane is refused
            (:class:`~stableplace.predict.api.TablePlaneError`).
        segment: cut the object out of the scene first
            (:func:`stableplace.perception.segment.segment`); its ``table_from_input``
            replaces the argument's.
        near: with ``segment``, a point (3,) near the object to pick, input frame.
        goal: ``"flip"`` (the type farthest from the one it rests in) or a predicted
            type id.
        base: the robot base in the input frame: None (x = −0.5 m, yaw 0), (x, y, z,
            yaw in degrees) or a :class:`Pose` (:func:`base_in_table`).
        seed: seeds the prediction and the planner.
        noises: orientations generated by G.
        table_from_input: input → table (4×4 or Pose), when the cloud's input frame
            is not the table's; the plan then gives its poses in both.
        config: a :class:`~stableplace.regrasp.task.RegraspConfig` instead of the one
            ``noises``, ``convex_pieces`` and ``tilted_releases`` make.

    Returns:
        A :class:`RegraspPlan`; no plan is not an error, its ``reason`` says why.
    """
    if table_from_input is not None and not isinstance(table_from_input, Pose):
        table_from_input = Pose.from_matrix(table_from_input)
    data = regrasp_cloud(points, goal=goal, base=base, seed=seed, noises=noises,
                         segment=segment, near=near, table_from_input=table_from_input,
                         convex_pieces=convex_pieces,
                         tilted_releases=tilted_releases, config=config)
    return _as_plan(data)

