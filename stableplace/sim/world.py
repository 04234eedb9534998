"""A small wrapper around one PyBullet client: a table plane and rigid objects on it.

Each :class:`World` owns its own DIRECT (or GUI) client, so several worlds can live in one
process and nothing depends on PyBullet's module-level default client. Poses go in and
come out in the *object* frame of :class:`~stableplace.objects.rigid.RigidObject`;
PyBullet itself tracks the centre-of-mass frame, and the conversion lives here only.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import numpy as np


@contextlib.contextmanager
def quiet_output(descriptors=(1, 2)):
    """Silence what PyBullet's C code prints on stdout and stderr (its build time, argv[0]):
    it would spoil --json output and one-line error messages."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(fd) for fd in descriptors]
    with open(os.devnull, "w") as devnull:
        for fd in descriptors:
            os.dup2(devnull.fileno(), fd)
        try:
            yield
        finally:
            for fd, copy in zip(descriptors, saved):
                os.dup2(copy, fd)
                os.close(copy)


with quiet_output():
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

from stableplace.geometry.rotations import matrix_to_quat, pose_matrix
from stableplace.objects.rigid import RigidObject


@dataclass(frozen=True)
class PhysicsConfig:
    """Physical parameters shared by drops, stability checks and regrasping.

    The defaults model small steel parts on a wooden table. Rolling friction stands in
    for the deformation of real contacts; without it a cylinder on its side never stops.
    """

    timestep: float = 1.0 / 480.0
    solver_iterations: int = 50
    gravity: float = 9.81
    lateral_friction: float = 0.5
    rolling_friction: float = 2e-4
    spinning_friction: float = 2e-4
    restitution: float = 0.05
    linear_damping: float = 0.04
    angular_damping: float = 0.04
    #: Bullet's default margin (about 1 mm here) lifts resting parts visibly off the table
    #: and, with 1/240 s steps, lets small hexagonal nuts jitter forever; 0.1 mm and
    #: 1/480 s steps fix both (docs/dataset.md).
    collision_margin: float = 1e-4


@dataclass(frozen=True)
class Body:
    """An object loaded in a world: its PyBullet id and its centre-of-mass frame."""

    uid: int
    obj: RigidObject
    com_in_object: np.ndarray  # 4×4 pose of the COM (principal-axes) frame in the object frame
    object_in_com: np.ndarray  # its inverse


def _principal_frame(obj: RigidObject) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (right-handed) and principal moments of the object's inertia."""
    moments, axes = np.linalg.eigh(obj.inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    return axes, np.maximum(moments, 1e-12)


class World:
    """A table (the plane z = 0) and rigid objects, in its own PyBullet client."""

    def __init__(self, physics: PhysicsConfig | None = None, gui: bool = False):
        self.physics = physics or PhysicsConfig()
        with quiet_output():
            self.client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self.client.setPhysicsEngineParameter(
            fixedTimeStep=self.physics.timestep,
            numSolverIterations=self.physics.solver_iterations,
            deterministicOverlappingPairs=1,
        )
        self.client.setGravity(0.0, 0.0, -self.physics.gravity)
        plane_shape = self.client.createCollisionShape(pybullet.GEOM_PLANE)
        self.plane = self.client.createMultiBody(0.0, plane_shape)
        self._apply_surface(self.plane)
        self.sim_time = 0.0
        #: Called as ``on_step(time)`` after every physics step (``time``: the simulated
        #: seconds then), when set. For observers that only read states (a recording of an
        #: execution): stepping or changing anything from it would change the simulation.
        self.on_step = None

    # -- lifetime ---------------------------------------------------------------------
    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- bodies -----------------------------------------------------------------------
    def _apply_surface(self, uid: int) -> None:
        p = self.physics
        self.client.changeDynamics(
            uid, -1, lateralFriction=p.lateral_friction, rollingFriction=p.rolling_friction,
            spinningFriction=p.spinning_friction, restitution=p.restitution,
            linearDamping=p.linear_damping, angularDamping=p.angular_damping,
            collisionMargin=p.collision_margin)

    def add_object(self, obj: RigidObject, visual: bool = False,
                   collision: str = "hull") -> Body:
        """Load ``obj`` with its convex hull as collision shape and its mesh's mass properties.

        The hull is exact for contact with a plane; centre of mass and inertia come from the
        real (non-convex) mesh, which PyBullet cannot compute by itself.

        Args:
            visual: also give it the real mesh as visual shape, which simulated cameras
                need (they would otherwise see the hull).
            collision: ``"hull"``, or ``"pieces"``: a compound of the hulls of convex pieces
                of the mesh (:func:`~stableplace.geometry.convex_pieces.mesh_pieces`), for
                contacts other than with a plane (fingers in a concavity of the part).
        """
        if collision not in ("hull", "pieces"):
            raise ValueError(f"unknown collision shape {collision!r}: 'hull' or 'pieces'")
        axes, moments = _principal_frame(obj)
        com_in_object = pose_matrix(axes, obj.com)
        if collision == "pieces":
            shape = self._compound_of_pieces(obj)
        else:
            shape = self.client.createCollisionShape(
                pybullet.GEOM_MESH, vertices=obj.hull.vertices.tolist())
        visual_shape = -1
        if visual:
            visual_shape = self.client.createVisualShape(
                pybullet.GEOM_MESH, vertices=obj.mesh.vertices.tolist(),
                indices=obj.mesh.faces.ravel().tolist(), rgbaColor=[0.6, 0.65, 0.75, 1.0])
        uid = self.client.createMultiBody(
            baseMass=obj.mass,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual_shape,
            baseInertialFramePosition=obj.com.tolist(),
            baseInertialFrameOrientation=matrix_to_quat(axes).tolist(),
            basePosition=[0.0, 0.0, 1.0],
        )
        self.client.changeDynamics(uid, -1, localInertiaDiagonal=moments.tolist())
        self._apply_surface(uid)
        return Body(uid, obj, com_in_object, np.linalg.inv(com_in_object))

    def _compound_of_pieces(self, obj: RigidObject) -> int:
        """A compound collision shape of the hulls of the mesh's convex pieces. PyBullet
        takes several convex hulls as one shape only from a mesh file with one object
        per hull, so they go through a temporary OBJ file."""
        import tempfile

        import trimesh

        from stableplace.geometry.convex_pieces import mesh_pieces
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "pieces.obj")
            with open(path, "w") as out:
                first = 1
                for k, vertices in enumerate(mesh_pieces(obj.mesh)):
                    hull = trimesh.convex.convex_hull(vertices)
                    out.write(f"o piece{k}\n")
                    out.writelines(f"v {x:.9f} {y:.9f} {z:.9f}\n" for x, y, z in hull.vertices)
                    out.writelines(f"f {a + first} {b + first} {c + first}\n"
                                   for a, b, c in hull.faces)
                    first += len(hull.vertices)
            return self.client.createCollisionShape(pybullet.GEOM_MESH, fileName=path)

    def remove(self, body: Body) -> None:
        self.client.removeBody(body.uid)

    # -- state ------------------------------------------------------------------------
    def set_pose(self, body: Body, rotation: np.ndarray, position: np.ndarray) -> None:
        """Place the object frame at (rotation, position) and zero its velocity."""
        com_pose = pose_matrix(rotation, position) @ body.com_in_object
        self.client.resetBasePositionAndOrientation(
            body.uid, com_pose[:3, 3].tolist(), matrix_to_quat(com_pose[:3, :3]).tolist())
        self.client.resetBaseVelocity(body.uid, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    def pose(self, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """(rotation, position) of the object frame in the world."""
        return self.object_pose(body, *self.com_state(body))

    def com_state(self, body: Body) -> tuple[tuple, tuple]:
        """Raw (position, xyzw quaternion) of the centre-of-mass frame: cheap to poll."""
        return self.client.getBasePositionAndOrientation(body.uid)

    def object_pose(self, body: Body, com_position, com_quat) -> tuple[np.ndarray, np.ndarray]:
        """Object-frame pose from a centre-of-mass state of :meth:`com_state`."""
        # PyBullet's own conversion: scipy's costs more than the 4 physics steps between
        # two rest checks.
        rotation = np.reshape(self.client.getMatrixFromQuaternion(com_quat), (3, 3))
        object_pose = pose_matrix(rotation, com_position) @ body.object_in_com
        return object_pose[:3, :3], object_pose[:3, 3]

    def com_position(self, body: Body) -> np.ndarray:
        return np.asarray(self.client.getBasePositionAndOrientation(body.uid)[0])

    def speed(self, body: Body) -> tuple[float, float]:
        """Linear speed of the centre of mass (m/s) and angular speed (rad/s)."""
        linear, angular = self.client.getBaseVelocity(body.uid)
        return float(np.linalg.norm(linear)), float(np.linalg.norm(angular))

    def touches_table(self, body: Body) -> bool:
        return len(self.client.getContactPoints(body.uid, self.plane)) > 0

    def step(self, count: int = 1) -> None:
        for k in range(count):
            self.client.stepSimulation()
            if self.on_step is not None:
                self.on_step(self.sim_time + (k + 1) * self.physics.timestep)
        # Added once per call, as always: sim_time must not depend on whether anyone observes.
        self.sim_time += count * self.physics.timestep


def lowest_point_height(obj: RigidObject, rotation: np.ndarray) -> float:
    """Height of the lowest hull vertex above the object origin for a given rotation."""
    return float(np.min(obj.hull.vertices @ np.asarray(rotation).T, axis=0)[2])


def resting_position(obj: RigidObject, rotation: np.ndarray, xy=(0.0, 0.0),
                     clearance: float = 0.0) -> np.ndarray:
    """Object-frame origin that puts the rotated object's lowest point at z = clearance."""
    return np.array([xy[0], xy[1], clearance - lowest_point_height(obj, rotation)])
