"""The manipulation graph: placements are nodes, shared grasps are edges (networkx).

Nodes are object poses on the table (object frame → world): the initial placement as
observed, and each placement type at sampled yaws and table positions. Two nodes are joined
when at least one grasp is feasible in both (:mod:`stableplace.grasping.shared`); the edge
keeps those grasps, best first (pads on faces, then steep). A plan is a shortest path
(fewest pick-and-place steps) from the initial node to any node of the goal type.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from stableplace.errors import StableplaceError
from stableplace.geometry.rotations import rotation_about_z
from stableplace.grasping.candidates import Grasp
from stableplace.grasping.feasibility import FeasibilityConfig, GraspSolution, feasible_grasps
from stableplace.grasping.shared import MIN_PATCH, shared_grasps
from stableplace.regrasp.placements import PlacementType
from stableplace.sim.robot import Scene

INITIAL = 0


class PlanningError(StableplaceError):
    """No plan: no feasible or shared grasp, or no path to the goal type."""


@dataclass
class Node:
    id: int
    type: int                 # placement type id (the initial node: its closest type)
    rotation: np.ndarray
    position: np.ndarray
    feasible: dict[int, GraspSolution] = field(default_factory=dict, repr=False)
    report: str = ""
    #: A tilted release (:mod:`stableplace.regrasp.tilts`): the node's pose is the part
    #: leaned on an edge, and let go there it falls to this rotation (its type at the
    #: node's yaw). Such a node can only be placed into, never picked from.
    settles_to: np.ndarray | None = None
    tilt: float = 0.0                 # radians about the edge (0: a plain placement)
    drop: float = 0.0                 # m above the table its lowest point is let go at
    #: The tilted pose it is one yaw and position of (the planner's id; −1: none).
    release: int = -1

    @property
    def tilted(self) -> bool:
        return self.settles_to is not None

    def to_dict(self) -> dict:
        return {"id": self.id, "type": self.type,
                "rotation": np.round(self.rotation, 8).tolist(),
                "position": np.round(self.position, 8).tolist(),
                "tilt_deg": round(float(np.rad2deg(self.tilt)), 3),
                "drop_m": round(float(self.drop), 4),
                "feasible_grasps": len(self.feasible), "feasibility": self.report}


def sample_nodes(types: list[PlacementType], positions: list, yaws: int,
                 rng: np.random.Generator, first_id: int = 1,
                 centre: np.ndarray | None = None) -> list[Node]:
    """Every type at ``yaws`` evenly spaced yaws (random common offset) at each xy.

    ``centre`` (object frame, default the origin) is the point of the part put at each xy.
    A mesh's frame may lie far from the part (a CAD export in its assembly's frame): yawing
    about the frame's origin would swing the part around the table and out of reach, so
    the planner passes the cloud's centroid.
    """
    centre = np.zeros(3) if centre is None else np.asarray(centre, dtype=float)
    nodes = []
    for placement_type in types:
        offset = rng.uniform(0.0, 2 * np.pi / yaws)
        for xy in positions:
            for k in range(yaws):
                rotation = rotation_about_z(offset + 2 * np.pi * k / yaws) @ \
                    placement_type.rotation
                shift = rotation @ centre
                position = np.array([xy[0] - shift[0], xy[1] - shift[1],
                                     placement_type.height])
                nodes.append(Node(first_id + len(nodes), placement_type.id, rotation, position))
    return nodes


class ManipulationGraph:
    """Nodes with their feasible grasps and the shared-grasp edges between them."""

    def __init__(self, scene: Scene, grasps: list[Grasp],
                 feasibility: FeasibilityConfig | None = None):
        self.scene = scene
        self.grasps = grasps
        self.patches = {g.index: g.patch for g in grasps}
        self.feasibility = feasibility or FeasibilityConfig()
        self.nodes: dict[int, Node] = {}
        self.graph = nx.Graph()

    def add(self, node: Node, rng: np.random.Generator, worth: np.ndarray | None = None,
            limit: int | None = None) -> None:
        """Evaluate a node's grasps (only those in ``worth``, at most ``limit`` of them, drawn
        with ``rng``) and join it to every node it shares a grasp with.

        Adding the same node object again adds the newly checked grasps to its feasible
        ones; another node with an existing id replaces it (the object's actual pose before
        a replan).
        """
        same = self.nodes.get(node.id) is node
        if node.id in self.nodes and not same:
            self.graph.remove_node(node.id)
        if worth is not None and limit is not None and worth.sum() > limit:
            keep = rng.choice(np.flatnonzero(worth), limit, replace=False)
            worth = np.zeros_like(worth)
            worth[keep] = True
        report = feasible_grasps(self.scene, self.grasps, node.rotation, node.position, rng,
                                 self.feasibility, worth=worth)
        if same:
            node.feasible.update(report.solutions)
            node.report = f"{node.report}; {report.summary()}"
        else:
            node.feasible, node.report = report.solutions, report.summary()
        self.nodes[node.id] = node
        self.graph.add_node(node.id, type=node.type, tilted=node.tilted, release=node.release)
        for other in self.nodes.values():
            if other.id == node.id:
                continue
            common = shared_grasps(node.feasible, other.feasible, self.patches)
            if common:
                self.graph.add_edge(node.id, other.id, grasps=common)

    def drop_grasp(self, grasp: int) -> None:
        """Forget grasp index ``grasp`` in every node, and the edges it alone made."""
        for node in self.nodes.values():
            node.feasible.pop(grasp, None)
        for a, b, data in list(self.graph.edges(data=True)):
            data["grasps"] = [g for g in data["grasps"] if g != grasp]
            if not data["grasps"]:
                self.graph.remove_edge(a, b)

    def edge_grasps(self, a: int, b: int) -> list[int]:
        return self.graph.edges[a, b]["grasps"] if self.graph.has_edge(a, b) else []

    def goal_nodes(self, goal_type: int, tilted: bool = False) -> list[int]:
        """Nodes of the goal type; with ``tilted``, its tilted releases too."""
        return [n.id for n in self.nodes.values() if n.type == goal_type and n.id != INITIAL
                and (tilted or not n.tilted)]

    def one_step_goals(self, goal_type: int, start: int = INITIAL) -> list[int]:
        """Goal-type placements (no tilted releases) one shared grasp away from ``start``."""
        return [g for g in self.goal_nodes(goal_type) if self.graph.has_edge(start, g)]

    def shortest_path(self, goal_type: int, start: int = INITIAL,
                      quality: dict[int, float] | None = None,
                      avoid_types: frozenset = frozenset(), tilted: bool = False,
                      avoid_releases: frozenset = frozenset()) -> list[int]:
        """Fewest steps from ``start`` to a goal-type node; raises :class:`PlanningError`
        saying why there is none.

        Among the paths with the fewest steps, the one through the best placements and
        grasps: each edge costs 1 + 0.05·((1 − q_a) + (1 − q_b)) with q the placement
        quality of its nodes' types (``quality``, in [0, 1]; :func:`placement_quality`),
        + 0.05 when its best grasp holds the part at a point or an edge (contact patch
        under :data:`~stableplace.grasping.shared.MIN_PATCH`). The penalty of a whole
        path stays below one step for paths of up to 6 steps, so fewer steps always win.
        Nodes of ``avoid_types`` (but the start and the goal type's) are left out, and so
        are tilted releases, but, with ``tilted``, the goal type's: the part would not stay
        where a next step picks it; of those, the ones of ``avoid_releases``
        (:attr:`Node.release`) are left out too."""
        avoid = set(avoid_types) - {goal_type}

        def usable(data) -> bool:
            if data.get("tilted"):
                return tilted and data["type"] == goal_type \
                    and data["release"] not in avoid_releases
            return data["type"] not in avoid
        graph = self.graph.subgraph(n for n, data in self.graph.nodes(data=True)
                                    if n == start or usable(data))
        if start in self.goal_nodes(goal_type):
            return [start]
        if not self.nodes[start].feasible:
            raise PlanningError(f"no feasible grasp in the initial placement "
                                f"({self.nodes[start].report})")
        goals = self.goal_nodes(goal_type, tilted)
        if not any(self.nodes[g].feasible for g in goals):
            raise PlanningError(f"no feasible grasp in any placement of goal type {goal_type}")
        lengths = nx.single_source_shortest_path_length(graph, start)
        reachable = [g for g in goals if g in lengths]
        if not reachable:
            raise PlanningError(
                f"no shared grasp leads to goal type {goal_type}: {len(lengths) - 1} of "
                f"{len(self.nodes) - 1} placements are reachable from the initial one")
        if quality is None:
            best = min(reachable, key=lambda g: (lengths[g], g))
            return nx.shortest_path(graph, start, best)
        types = nx.get_node_attributes(graph, "type")

        def cost(a, b, data):
            pivots = self.patches.get(data["grasps"][0], MIN_PATCH) < MIN_PATCH
            return 1.0 + 0.05 * ((1.0 - quality.get(types[a], 1.0))
                                 + (1.0 - quality.get(types[b], 1.0)) + pivots)
        distances, paths = nx.single_source_dijkstra(graph, start, weight=cost)
        best = min(reachable, key=lambda g: (distances[g], g))
        return paths[best]
