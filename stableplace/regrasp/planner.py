"""Regrasp planning: from the object's pose to a placement of the goal type.

Two levels, because IK for every grasp in every sampled placement costs minutes:

1. Type graph. Stages 1–2 of the feasibility check (approach steep enough, hand box above
   the table) depend on a placement's rotation only up to a yaw, so they are evaluated once
   per placement type (and for the initial pose) for all grasp candidates. Two types are
   joined when some grasp passes them in both: a necessary condition for a shared grasp.
2. Manipulation graph (:mod:`stableplace.regrasp.graph`). Along the shortest type sequences
   from the initial placement to the goal type, each type is instantiated at sampled yaws
   and table positions, and the grasps that can link it to its neighbours in the sequence
   get the full check (IK with restarts, FK check, collisions of the whole arm, approach and
   lift poses). The plan is the shortest node path; its edges are shared grasps only.

All poses are object frame → world; grasps are TCP poses in the object frame
(:mod:`stableplace.grasping.candidates`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import networkx as nx
import numpy as np

from stableplace.geometry.convex_pieces import convex_pieces
from stableplace.geometry.rotations import geodesic_distance, gravity_direction
from stableplace.grasping.approach import piece_surface_points
from stableplace.grasping.candidates import Grasp, GraspConfig, sample_grasps
from stableplace.grasping.feasibility import (
    FeasibilityConfig,
    GraspSolution,
    approach_sweep_mask,
    prefilter,
)
from stableplace.regrasp.graph import INITIAL, ManipulationGraph, Node, PlanningError, sample_nodes
from stableplace.regrasp.placements import PlacementType, closest_type, roll_variants
from stableplace.regrasp.support import Support, com_estimate, support_of
from stableplace.regrasp.tilts import TiltConfig, TiltedPose, tilted_poses
from stableplace.geometry.pose import Pose
from stableplace.sim.robot import Scene

INIT_GROUP = "initial"
#: m: how close the hull of each of the cloud's convex pieces lies to it, when the
#: planning obstacle is made of pieces (``RegraspConfig.convex_pieces``).
PIECE_TOLERANCE = 0.008
#: m from the Panda's shoulder (``panda_link2``, 0.333 m above its base) that its TCP
#: reaches at most: 0.855 m of arm, 0.107 m to the flange, 0.105 m to the TCP.
PANDA_REACH = 1.067
SHOULDER_HEIGHT = 0.333


def check_reach(base: Pose, point) -> None:
    """Raise :class:`PlanningError` when ``point`` (world, the part's centre) lies beyond
    what the Panda's TCP can reach from its ``base`` at all."""
    reach = float(np.linalg.norm(base.to_local(point) - [0.0, 0.0, SHOULDER_HEIGHT]))
    if reach > PANDA_REACH:
        raise PlanningError(f"the part lies {reach:.2f} m from the robot's shoulder, "
                            f"beyond the Panda's reach ({PANDA_REACH} m): move the base")


def placement_quality(placement_type: PlacementType, support: Support,
                      full_tip_deg: float = 10.0) -> float:
    """How good a place to put the part down a type is, in [0, 1]: its score (s_D for
    predicted types; trimesh's pose probability for oracle ones) times
    min(1, tipping angle / ``full_tip_deg``), the tipping angle of its ``support``
    estimated from the cloud (:func:`stableplace.regrasp.support.support_of`). Narrow
    supports are where releases fail; the planner prefers good placements among equally
    short plans."""
    wide = float(np.clip(support.tip_angle / np.deg2rad(full_tip_deg), 0.0, 1.0))
    return float(np.clip(placement_type.score, 0.0, 1.0)) * wide


def node_positions(xy, base_xy, side_positions, base_yaw: float = 0.0
                   ) -> list[tuple[float, float]]:
    """Table xy of the planner's nodes: ``xy`` (where the part lies) and each offset of
    ``side_positions`` from it, (radial, sideways) in metres: radial away from the robot's
    base at ``base_xy``, sideways across that, towards the side of the base's x axis (at
    ``base_yaw`` radians from the world's x axis) that ``xy`` lies on (its +y side when
    on it)."""
    xy, base_xy = np.asarray(xy, float)[:2], np.asarray(base_xy, float)[:2]
    x_axis = np.array([np.cos(base_yaw), np.sin(base_yaw)])
    y_axis = np.array([-x_axis[1], x_axis[0]])
    radial = xy - base_xy
    radial = radial / np.linalg.norm(radial) if np.linalg.norm(radial) > 1e-9 else x_axis
    across = np.array([-radial[1], radial[0]])
    if (across @ y_axis) * (1.0 if (xy - base_xy) @ y_axis >= 0 else -1.0) < 0:
        across = -across
    return [tuple(map(float, xy))] + [tuple(map(float, xy + a * radial + b * across))
                                      for a, b in side_positions]


@dataclass(frozen=True)
class PlannerConfig:
    yaws: int = 6                        # sampled yaws per type and table position
    # xy where placement nodes put the part's centre (its cloud's centroid); () = where
    # it lies at first and the ``side_positions`` from there
    positions: tuple = ()
    #: m (radial, sideways; :func:`node_positions`) from where the part lies at first,
    #: where every type also gets nodes: 15 cm nearer the robot's base, and 10 cm beyond
    #: it and 15 cm further to its side. The arm reaches a part there with other
    #: approaches: on pybullet_data's random objects the initial placement shared grasps
    #: with none of the 24–42 nodes at its own xy
    #: (docs/experiments/2026-12-14-flip-experiments.md).
    side_positions: tuple = ((-0.15, 0.0), (0.10, 0.15))
    max_steps: int = 4
    type_paths: int = 6                  # type sequences tried, shortest first
    grasps_per_node: int = 150           # full checks per node at most (drawn at random)
    type_tolerance_deg: float = 15.0     # "in the goal type": gravity directions this close
    # A body of revolution lying on its side: rolls about its axis tried per type, and how
    # many of them (its own roll first) get nodes (:meth:`RegraspPlanner._roll_variants`).
    rolls: int = 12
    kept_rolls: int = 3
    #: m: > 0 checks the arm against convex pieces of the cloud, each of whose hull lies
    #: this close to it (:func:`convex_pieces`); 0 against the one hull of the cloud,
    #: which fills concavities where the fingers of real grasps go (the 30 mm cube clumps
    #: of pybullet_data's random objects). A regrasp sets :data:`PIECE_TOLERANCE` here
    #: when it simulates the part as pieces too (``RegraspConfig.convex_pieces``, the
    #: default); planning into a concavity of a part simulated as its hull, the fingers
    #: would meet the hull's faces there (docs/regrasp.md).
    obstacle_tolerance: float = 0.0
    #: Tilted releases into the goal type (:mod:`stableplace.regrasp.tilts`); None: off.
    tilts: TiltConfig | None = field(default_factory=TiltConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    feasibility: FeasibilityConfig = field(default_factory=FeasibilityConfig)


@dataclass
class Step:
    """One pick-and-place: pick in ``pick`` with ``grasp``, place as ``place``."""

    pick: Node
    place: Node
    grasp: Grasp
    pick_solution: GraspSolution
    place_solution: GraspSolution

    def to_dict(self) -> dict:
        return {"grasp": self.grasp.to_dict(),
                "pick": {"node": self.pick.id, "type": self.pick.type,
                         "object_rotation": np.round(self.pick.rotation, 8).tolist(),
                         "object_position": np.round(self.pick.position, 8).tolist(),
                         "joints": self.pick_solution.to_dict()},
                "place": {"node": self.place.id, "type": self.place.type,
                          "object_rotation": np.round(self.place.rotation, 8).tolist(),
                          "object_position": np.round(self.place.position, 8).tolist(),
                          "joints": self.place_solution.to_dict(),
                          # A tilted release: let go leaned, the part falls onto its type.
                          "tilt_deg": round(float(np.rad2deg(self.place.tilt)), 3),
                          # ... from this high above the table (0: touching it).
                          "drop_m": round(float(self.place.drop), 4),
                          "falls_to_rotation": None if self.place.settles_to is None
                          else np.round(self.place.settles_to, 8).tolist()}}


@dataclass
class Plan:
    goal_type: int
    steps: list[Step]
    one_step: dict            # {"possible": bool, "reason": str}
    type_sequence: list

    @property
    def tilted_release(self) -> bool:
        """Whether it ends with a tilted release (:mod:`stableplace.regrasp.tilts`)."""
        return bool(self.steps) and self.steps[-1].place.tilted

    def to_dict(self) -> dict:
        steps = [step.to_dict() for step in self.steps]
        # Where the part rests between steps: the place of every step but the last.
        intermediate = [{key: step["place"][key] for key in
                         ("node", "type", "object_rotation", "object_position")}
                        for step in steps[:-1]]
        return {"goal_type": self.goal_type, "one_step": self.one_step,
                "type_sequence": self.type_sequence, "tilted_release": self.tilted_release,
                "steps": steps,
                "intermediate_placements": intermediate}


class RegraspPlanner:
    """Grasp candidates, type graph and manipulation graph of one object.

    Args:
        points: the observed cloud in the object frame (grasps and the planning obstacle,
            its convex hull, come from it: the planner never sees the mesh).
        types: the placement types to plan with (predicted, or an oracle's).
        extra_downs: object-frame gravity directions that get targeted grasp approaches
            too (the initial placement's).
        base: the robot base (``panda_link0`` → world, upright;
            :func:`stableplace.sim.robot.base_pose`); None: the default one.
    """

    def __init__(self, points: np.ndarray, types: list[PlacementType], rng: np.random.Generator,
                 config: PlannerConfig | None = None, extra_downs: np.ndarray | None = None,
                 base: Pose | None = None):
        if not types:
            raise PlanningError("no placement types to plan with")
        self.config = config or PlannerConfig()
        self.types = {t.id: t for t in types}
        self.rng = rng
        self.points = np.asarray(points, dtype=float)
        self.centre = self.points.mean(axis=0)
        self.scene = Scene(base=base)
        pieces = convex_pieces(self.points, self.config.obstacle_tolerance) \
            if self.config.obstacle_tolerance > 0 else self.points
        self.scene.set_obstacle(pieces)
        # Targeted approaches for every type and for the observed initial placement
        # (``extra_downs``, object-frame gravity directions), whose grasps start the plan.
        downs = np.array([t.down for t in types])
        if extra_downs is not None and len(extra_downs):
            downs = np.vstack([downs, np.reshape(extra_downs, (-1, 3))])
        self.grasps = sample_grasps(points, rng, self.config.grasp, downs=downs)
        if not self.grasps:
            raise PlanningError("no antipodal grasp fits the hand on this object")
        self._grasp_poses = np.array([g.pose for g in self.grasps])
        #: Points on the planning obstacle's pieces: stage 0 of the feasibility check
        #: (:func:`approach_sweep_mask`) sweeps the hand against them.
        self._piece_points = piece_surface_points(pieces)
        #: (G,) stage 0 results so far, and which grasps have one: computed for a grasp
        #: the first time it is up for the full check (seconds for all of them at once).
        self._swept = np.ones(len(self.grasps), dtype=bool)
        self._swept_done = np.zeros(len(self.grasps), dtype=bool)
        #: (G,) grasps plans may still use: all but the ones :meth:`avoid_grasp` took.
        self.usable = np.ones(len(self.grasps), dtype=bool)
        self.graph = ManipulationGraph(self.scene, self.grasps, self.config.feasibility)
        own = {t.id: self._prefilter(t.rotation, np.array([0.0, 0.0, t.height]))
               for t in types}
        #: Per type, the (rotation, height, stage 1–2 mask) its nodes are sampled at.
        self.variants = {t.id: self._roll_variants(t, own) for t in types}
        self.masks = {k: np.logical_or.reduce([m for _, _, m in v])
                      for k, v in self.variants.items()}
        self._node_masks: dict[int, np.ndarray] = {}
        self.com = com_estimate(self.points)
        supports = {t.id: support_of(self.points, self.com, t.rotation) for t in types}
        self.quality = {t.id: placement_quality(t, supports[t.id]) for t in types}
        #: Types the cloud says the part cannot rest in (centre of mass outside the
        #: support): never planned through, only started from or aimed at.
        self.cannot_rest = {k for k, support in supports.items() if support.margin < 0}
        #: Types the part kept tipping out of when placed in them (the closed loop says
        #: so, :meth:`avoid`): never planned through again, like ``cannot_rest``.
        self.avoided: set[int] = set()
        #: Tilted releases (:attr:`Node.release`) the part fell elsewhere from, as often.
        self.avoided_releases: set[int] = set()
        self._nodes_of_type: dict[int, list[Node]] = {}
        #: Per (goal type, drop), its tilted releases that get nodes, with their stage 1–2
        #: masks; drop: the height above the table they are let go at (0: touching).
        self._tilted: dict[tuple[int, float], list[tuple[TiltedPose, np.ndarray]]] = {}
        self._tilted_nodes_of_type: dict[tuple[int, float], list[Node]] = {}
        self._next_release = 0                         # Node.release of the next pose
        self._evaluated: dict[int, np.ndarray] = {}
        self._next_id = INITIAL + 1

    def close(self) -> None:
        self.scene.close()

    def add_types(self, types: list[PlacementType]) -> None:
        """Plan with ``types`` too (ids not used yet; e.g. bridges from the cloud's hull,
        :func:`~stableplace.regrasp.placements.hull_bridges`): their stage 1–2 masks,
        quality and support as for the first types. The grasp candidates stay the ones
        sampled, without approaches aimed at the new types; tilted releases already
        chosen stay."""
        types = [t for t in types if t.id not in self.types]
        own = dict(self.masks)
        own.update({t.id: self._prefilter(t.rotation, np.array([0.0, 0.0, t.height]))
                    for t in types})
        self.types.update({t.id: t for t in types})
        for t in types:
            self.variants[t.id] = self._roll_variants(t, own)
            self.masks[t.id] = np.logical_or.reduce([m for _, _, m in self.variants[t.id]])
            support = support_of(self.points, self.com, t.rotation)
            self.quality[t.id] = placement_quality(t, support)
            if support.margin < 0:
                self.cannot_rest.add(t.id)

    def avoid(self, type_id: int) -> None:
        """Plan no more through ``type_id`` (the part tipped over when placed in it: its
        support is narrower than the cloud shows)."""
        self.avoided.add(type_id)

    def avoid_grasp(self, grasp: int) -> None:
        """Plan no more with grasp index ``grasp`` (it failed on the real part before
        the part left the table: the fingers knocked it or it slipped out of them as
        they closed; another plan from where it lies should not take the same grasp, the
        same motion relative to the part, again)."""
        position = next(k for k, g in enumerate(self.grasps) if g.index == grasp)
        self.usable[position] = False
        self.graph.drop_grasp(grasp)

    def avoid_contacts(self, grasp: int) -> list[int]:
        """Plan no more with any grasp on the same two contacts as grasp index ``grasp``
        (the same antipodal pair, closing either way round, at either depth), and return
        their indices: where the fingers squeezed the part out of those contacts, the
        others put the pads on the same spots (a 10 mm T-nut slipped out of the four
        grasps of one pair, one after the other)."""
        contacts = next(g.contacts for g in self.grasps if g.index == grasp)
        same = [g.index for g, usable in zip(self.grasps, self.usable)
                if usable and np.array_equal(g.contacts, contacts)]
        for index in same:
            self.avoid_grasp(index)
        return same

    def avoid_release(self, release: int) -> None:
        """Plan no more with the tilted release ``release`` (:attr:`Node.release`): let
        go there, the part kept falling elsewhere than onto the goal."""
        self.avoided_releases.add(release)

    def _prefilter(self, rotation, position) -> np.ndarray:
        return prefilter(self.grasps, rotation, position, self.config.feasibility,
                         self.usable & self._swept)[0]

    def _approach_clear(self, wanted: np.ndarray) -> np.ndarray:
        """(G,) stage 0 mask (:func:`approach_sweep_mask`), computed now for the grasps
        of ``wanted`` that have none yet; grasps not computed count as clear."""
        todo = np.flatnonzero(wanted & ~self._swept_done)
        if len(todo):
            self._swept[todo] = approach_sweep_mask([self.grasps[k] for k in todo],
                                                    self._piece_points,
                                                    self.config.feasibility)
            self._swept_done[todo] = True
        return self._swept

    def _roll_variants(self, placement_type: PlacementType, own: dict[int, np.ndarray]
                       ) -> list[tuple[np.ndarray, float, np.ndarray]]:
        """The type's own pose and, for a body of revolution lying on its side, the
        ``kept_rolls − 1`` other rolls (of ``rolls``) whose grasps pass stages 1–2 in
        the most other types too (:func:`roll_variants`): the ones that can link it.
        Other types keep their own pose alone."""
        mask = own[placement_type.id]
        poses = roll_variants(placement_type, self.points, self.config.rolls)
        variants = [(placement_type.rotation, placement_type.height, mask)]
        if len(poses) < 2 or self.config.kept_rolls < 2:
            return variants
        others = [m for k, m in own.items() if k != placement_type.id]
        if not others:
            return variants
        elsewhere = np.logical_or.reduce(others)
        scored = []
        for rotation, height in poses[1:]:
            rolled = self._prefilter(rotation, np.array([0.0, 0.0, height]))
            scored.append((int(np.sum(rolled & elsewhere)), rotation, height, rolled))
        scored.sort(key=lambda item: -item[0])
        return variants + [(r, h, m) for shared, r, h, m in
                           scored[:self.config.kept_rolls - 1] if shared > 0]

    def _tilted_variants(self, type_id: int, initial_mask: np.ndarray, drop: float = 0.0
                         ) -> list[tuple[TiltedPose, np.ndarray]]:
        """The type's tilted releases (:func:`tilted_poses`) let go ``drop`` above the
        table whose grasps pass stages 1–2 where the type's own pose lets them not, the
        ``kept`` of them that add most such grasps shared with the other types and the
        initial placement (``initial_mask``, of the first plan that asks) first: the ones
        that can link it."""
        key = (type_id, drop)
        if key not in self._tilted:
            found: list[tuple[TiltedPose, np.ndarray]] = []
            tilts = self.config.tilts
            if tilts is not None and tilts.kept > 0:
                placement_type = self.types[type_id]
                elsewhere = np.logical_or.reduce(
                    [initial_mask] + [m for k, m in self.masks.items() if k != type_id])
                scored = []
                for pose in tilted_poses(placement_type.rotation, placement_type.height,
                                         self.points, self.com, tilts, drop):
                    mask = self._prefilter(pose.rotation, np.array([0.0, 0.0, pose.height]))
                    mask &= pose.fall_clears_the_hand(self._grasp_poses)
                    new = mask & ~self.masks[type_id]
                    scored.append((int(np.sum(new & elsewhere)), int(np.sum(new)), pose, mask))
                scored.sort(key=lambda item: (-item[0], -item[1]))
                found = [(pose, mask) for _, new, pose, mask in scored[:tilts.kept] if new]
            self._tilted[key] = found
        return self._tilted[key]

    def group_masks(self, initial_mask: np.ndarray, goal_type: int | None = None,
                    drop: float = 0.0) -> dict:
        """Stage 1–2 masks of the initial pose and of each type; the goal's with its
        tilted releases let go ``drop`` above the table."""
        masks = {INIT_GROUP: initial_mask, **self.masks}
        if goal_type is not None:
            for _, mask in self._tilted_variants(goal_type, initial_mask, drop):
                masks[goal_type] = masks[goal_type] | mask
        return masks

    # -- types ------------------------------------------------------------------------
    def type_of(self, rotation: np.ndarray) -> tuple[int, float]:
        """Closest placement type of an object rotation and the angle (radians) to it."""
        return closest_type(list(self.types.values()), rotation)

    def in_type(self, rotation: np.ndarray, type_id: int) -> bool:
        angle = self.types[type_id].angle_to(gravity_direction(rotation))
        return bool(angle <= np.deg2rad(self.config.type_tolerance_deg))

    def type_graph(self, initial_mask: np.ndarray, goal_type: int | None = None,
                   drop: float = 0.0) -> nx.Graph:
        """Groups (the initial pose and each type) joined where a grasp passes both; the
        goal type's tilted releases (let go ``drop`` above the table) count as the goal."""
        graph = nx.Graph()
        masks = self.group_masks(initial_mask, goal_type, drop)
        graph.add_nodes_from(masks)
        for (a, ma), (b, mb) in itertools.combinations(masks.items(), 2):
            common = int(np.sum(ma & mb))
            if common:
                graph.add_edge(a, b, grasps=common)
        return graph

    # -- nodes ------------------------------------------------------------------------
    def _positions(self, xy) -> list:
        return list(self.config.positions) or node_positions(
            xy, self.scene.base_position, self.config.side_positions,
            self.scene.base_yaw)

    def _variant_nodes(self, type_id: int, rotation: np.ndarray, height: float,
                       mask: np.ndarray, xy) -> list[Node]:
        """Nodes of one pose of a type (its own, a roll, a tilted release) at the
        type's positions and ``yaws``; their grasps are limited to ``mask``."""
        posed = replace(self.types[type_id], rotation=rotation, height=height)
        added = sample_nodes([posed], self._positions(xy), self.config.yaws, self.rng,
                             first_id=self._next_id, centre=self.centre)
        self._next_id += len(added)
        self._node_masks.update({node.id: mask for node in added})
        return added

    def _nodes(self, type_id: int, xy) -> list[Node]:
        if type_id not in self._nodes_of_type:
            self._nodes_of_type[type_id] = [
                node for rotation, height, mask in self.variants[type_id]
                for node in self._variant_nodes(type_id, rotation, height, mask, xy)]
        return self._nodes_of_type[type_id]

    def _tilted_nodes(self, type_id: int, xy, drop: float = 0.0) -> list[Node]:
        """Nodes of the type's tilted releases let go ``drop`` above the table
        (:meth:`_tilted_variants`, computed by then), at the same positions and yaws as
        its own."""
        key = (type_id, drop)
        if key not in self._tilted_nodes_of_type:
            rest = self.types[type_id].rotation
            nodes = []
            for pose, mask in self._tilted.get(key, []):
                release, self._next_release = self._next_release, self._next_release + 1
                for node in self._variant_nodes(type_id, pose.rotation, pose.height, mask, xy):
                    # node.rotation = yaw · tilted; the fall undoes the tilt, not the yaw.
                    node.settles_to = node.rotation @ pose.rotation.T @ rest
                    node.tilt, node.drop, node.release = pose.tilt, pose.drop, release
                    nodes.append(node)
            self._tilted_nodes_of_type[key] = nodes
        return self._tilted_nodes_of_type[key]

    def _evaluate(self, node: Node, worth: np.ndarray) -> None:
        """Full feasibility checks of the grasps in ``worth`` not yet tried on ``node``
        (at most ``grasps_per_node`` per call; the others count as tried)."""
        if node.id in self._node_masks:        # only grasps its own roll lets through
            worth = worth & self._node_masks[node.id]
        worth = worth & self.usable & self._approach_clear(worth)
        done = self._evaluated.get(node.id)
        if done is None:
            done = np.zeros(len(self.grasps), dtype=bool)
        elif not (worth & ~done).any():
            return
        self.graph.add(node, self.rng, worth=worth & ~done, limit=self.config.grasps_per_node)
        self._evaluated[node.id] = done | worth

    # -- planning ---------------------------------------------------------------------
    def plan(self, rotation: np.ndarray, position: np.ndarray, goal_type: int,
             max_steps: int | None = None) -> Plan:
        """The fewest pick-and-place steps from the object at (rotation, position) to a
        placement of ``goal_type``; raises :class:`PlanningError` saying why there is none.
        An object already in the goal type gets an empty plan.

        Placements only, as the paper plans; when they cannot reach the goal, tilted
        releases into the goal type too (:mod:`stableplace.regrasp.tilts`, unless
        ``PlannerConfig.tilts`` is None): leaned on the table first, then, when those do
        not link it either, let go leaned above it, the lowest of ``drop_heights`` first:
        the less energy the fall has, the less it can roll on past the goal's face.
        ``one_step`` always says whether one plain pick-and-place would do: a task it
        cannot do is a constrained one."""
        if goal_type not in self.types:
            raise PlanningError(f"unknown goal type {goal_type}; types: "
                                f"{', '.join(map(str, sorted(self.types)))}")
        max_steps = self.config.max_steps if max_steps is None else max_steps
        rotation, position = np.asarray(rotation, float), np.asarray(position, float)
        if self.in_type(rotation, goal_type):
            return Plan(goal_type, [], {"possible": True, "reason": "already in goal type"},
                        [INIT_GROUP])
        initial, initial_mask = self._initial(rotation, position)
        try:
            return self._search(initial, initial_mask, goal_type, max_steps, tilted=False)
        except PlanningError as error:
            if self.config.tilts is None or self.config.tilts.kept <= 0:
                raise
            plain = error
        drops = (0.0,) + tuple(sorted(d for d in self.config.tilts.drop_heights if d > 0))
        for drop in drops:
            try:
                return self._search(initial, initial_mask, goal_type, max_steps,
                                    tilted=True, drop=drop)
            except PlanningError as error:
                last = error
        how = "" if len(drops) == 1 else ", touching the table or let go above it"
        raise PlanningError(f"{plain}; with tilted releases into it{how}: {last}")

    def _initial(self, rotation: np.ndarray, position: np.ndarray) -> tuple[Node, np.ndarray]:
        """The object's pose as the graph's initial node (replacing the last one, its
        grasps not yet checked) and its stage 1–2 grasp mask; raises
        :class:`PlanningError` where the arm cannot reach it."""
        check_reach(self.scene.base, position + rotation @ self.centre)
        initial = Node(INITIAL, self.type_of(rotation)[0], rotation, position)
        self._evaluated.pop(INITIAL, None)
        initial_mask = self._prefilter(rotation, position)
        self.graph.add(initial, self.rng, worth=np.zeros(len(self.grasps), dtype=bool))
        self._evaluated[INITIAL] = np.zeros(len(self.grasps), dtype=bool)
        return initial, initial_mask

    def moves_within_type(self, rotation: np.ndarray, position: np.ndarray,
                          apart: tuple[float, float] = (0.01, 10.0)) -> list[Plan]:
        """One-step plans that pick the object at (rotation, position) and place it in its
        own type again, at the type's other yaws and table positions (the planner's
        nodes of that type, but those within ``apart`` = (m, degrees) of where it lies),
        in the nodes' order: a pivot out of reach here can be in reach there
        (:func:`~stableplace.regrasp.pivot_plan.plan_with_pivot`)."""
        rotation, position = np.asarray(rotation, float), np.asarray(position, float)
        initial, initial_mask = self._initial(rotation, position)
        start_type = initial.type
        worth = initial_mask & self.masks[start_type]
        self._evaluate(initial, worth)
        moves = []
        for node in self._nodes(start_type, (position + rotation @ self.centre)[:2]):
            if (np.linalg.norm(node.position[:2] - position[:2]) <= apart[0]
                    and geodesic_distance(node.rotation, rotation) <= np.deg2rad(apart[1])):
                continue
            self._evaluate(node, worth)
            if self.graph.edge_grasps(INITIAL, node.id):
                moves.append(Plan(start_type, self._steps([INITIAL, node.id]),
                                  {"possible": True, "reason": "a move within its type"},
                                  [INIT_GROUP, start_type]))
        return moves

    def _search(self, initial: Node, initial_mask: np.ndarray, goal_type: int,
                max_steps: int, tilted: bool, drop: float = 0.0) -> Plan:
        """Along the shortest type sequences, shortest first (:meth:`plan`); with
        ``tilted``, the goal type's tilted releases let go ``drop`` above the table count
        as the goal."""
        rotation, position = initial.rotation, initial.position
        goal_tilts = goal_type if tilted else None
        groups = self.type_graph(initial_mask, goal_tilts, drop)
        groups.remove_nodes_from((self.cannot_rest | self.avoided) - {goal_type})
        direct = groups.has_edge(INIT_GROUP, goal_type)
        one_step = {"possible": False, "reason": "no plan through placements alone"
                    if tilted else "no grasp candidate is steep enough and clear of the "
                    "table in both the initial and the goal placements"}
        masks = self.group_masks(initial_mask, goal_tilts, drop)
        last_error = PlanningError(
            f"no sequence of placement types links the initial placement to goal type "
            f"{goal_type} (no grasp passes the geometric checks in two consecutive ones)")
        if not nx.has_path(groups, INIT_GROUP, goal_type):
            raise last_error
        paths = itertools.islice(nx.shortest_simple_paths(groups, INIT_GROUP, goal_type),
                                 self.config.type_paths)
        for path in paths:
            if len(path) - 1 > max_steps:
                break
            self._evaluate(initial, masks[path[1]] & initial_mask)
            for k, group in enumerate(path[1:], start=1):
                worth = masks[path[k - 1]] & masks[group]
                if k + 1 < len(path):
                    worth |= masks[path[k + 1]] & masks[group]
                xy = (position + rotation @ self.centre)[:2]
                nodes = self._nodes(group, xy)
                if group == goal_tilts:
                    nodes = nodes + self._tilted_nodes(group, xy, drop)
                for node in nodes:
                    self._evaluate(node, worth & masks[group])
            if not tilted and direct and path == [INIT_GROUP, goal_type]:
                goals = self.graph.one_step_goals(goal_type)
                one_step = {"possible": bool(goals),
                            "reason": f"{len(goals)} goal placements share a grasp with the "
                                      f"initial one" if goals else
                                      "no goal placement shares a feasible grasp with the "
                                      "initial one (IK, collisions)"}
            try:
                nodes = self.graph.shortest_path(goal_type, quality=self.quality,
                                                 avoid_types=frozenset(self.avoided),
                                                 avoid_releases=frozenset(
                                                     self.avoided_releases),
                                                 tilted=tilted)
            except PlanningError as error:
                last_error = error
                continue
            if len(nodes) - 1 > max_steps:
                continue
            return Plan(goal_type, self._steps(nodes), one_step,
                        [INIT_GROUP] + [self.graph.nodes[n].type for n in nodes[1:]])
        raise last_error

    def _steps(self, nodes: list[int]) -> list[Step]:
        steps = []
        for a, b in zip(nodes, nodes[1:]):
            grasp_index = self.graph.edge_grasps(a, b)[0]
            pick, place = self.graph.nodes[a], self.graph.nodes[b]
            steps.append(Step(pick, place, self.grasps_by_index[grasp_index],
                              pick.feasible[grasp_index], place.feasible[grasp_index]))
        return steps

    @property
    def grasps_by_index(self) -> dict[int, Grasp]:
        return {g.index: g for g in self.grasps}
