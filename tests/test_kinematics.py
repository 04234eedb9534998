"""The numpy kinematics of the Panda against PyBullet's, and its batch IK."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stableplace.geometry.rotations import geodesic_distance, pose_matrix
from stableplace.sim.kinematics import panda_arm, rotation_errors
from stableplace.sim.robot import HOME, PANDA_URDF, Scene, base_pose


@pytest.fixture(scope="module")
def scene():
    # A base off the origin and turned: the batch must work in the base frame.
    with Scene(base=base_pose((-0.4, 0.1, 0.0), 0.6)) as s:
        yield s


def test_forward_kinematics_agree_with_pybullet(scene):
    chain = panda_arm(PANDA_URDF)
    assert np.allclose(chain.lower, scene.limits.lower) and np.allclose(chain.upper,
                                                                        scene.limits.upper)
    rng = np.random.default_rng(0)
    configurations = scene.limits.sample_many(rng, 30)
    poses, _ = chain.forward(configurations)
    base = pose_matrix(scene.base.rotation, scene.base.translation)
    for q, pose in zip(configurations, poses):
        rotation, position = scene.forward(q)
        world = base @ pose
        assert np.allclose(world[:3, 3], position, atol=1e-6)
        assert np.allclose(world[:3, :3], rotation, atol=1e-6)


def _forward_naive(chain, q):
    """One configuration and one 4×4 product at a time (Rodrigues per joint), the
    Jacobian's columns from each joint's frame."""
    poses, jacobians = [], []
    for row in q:
        frame, axes, points = np.eye(4), [], []
        for k, angle in enumerate(row):
            frame = frame @ chain.origins[k]
            axes.append(frame[:3, :3] @ chain.axes[k])
            points.append(frame[:3, 3].copy())
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_rotvec(angle * chain.axes[k]).as_matrix()
            frame = frame @ turn
        frame = frame @ chain.tip
        linear = [np.cross(a, frame[:3, 3] - p) for a, p in zip(axes, points)]
        poses.append(frame)
        jacobians.append(np.vstack([np.array(linear).T, np.array(axes).T]))
    return np.array(poses), np.array(jacobians)


def test_batch_forward_kinematics_agree_with_a_joint_by_joint_loop():
    chain = panda_arm(PANDA_URDF)
    q = np.random.default_rng(5).uniform(chain.lower, chain.upper, (20, 7))
    poses, jacobians = chain.forward(q)
    naive_poses, naive_jacobians = _forward_naive(chain, q)
    assert np.allclose(poses, naive_poses, atol=1e-12)
    assert np.allclose(jacobians, naive_jacobians, atol=1e-12)
    # A chain whose axes are not all z, as URDFs other than the Panda's have.
    tilted = Rotation.random(7, random_state=6).apply(np.eye(3)[2])
    other = replace(chain, axes=tilted)
    poses, jacobians = other.forward(q)
    naive_poses, naive_jacobians = _forward_naive(other, q)
    assert np.allclose(poses, naive_poses, atol=1e-12)
    assert np.allclose(jacobians, naive_jacobians, atol=1e-12)


def test_jacobian_agrees_with_finite_differences():
    chain = panda_arm(PANDA_URDF)
    q = np.random.default_rng(1).uniform(chain.lower, chain.upper, (5, 7))
    _, jacobian = chain.forward(q)
    step = 1e-6
    for k in range(7):
        dq = np.zeros(7)
        dq[k] = step
        ahead, _ = chain.forward(q + dq)
        behind, _ = chain.forward(q - dq)
        linear = (ahead[:, :3, 3] - behind[:, :3, 3]) / (2 * step)
        # ω from dR · Rᵀ (skew): the rotation vector of ahead · behindᵀ over the step.
        angular = rotation_errors(ahead[:, :3, :3], behind[:, :3, :3]) / (2 * step)
        assert np.allclose(linear, jacobian[:, :3, k], atol=1e-6)
        assert np.allclose(angular, jacobian[:, 3:, k], atol=1e-6)


def test_rotation_errors_agree_with_scipy_also_near_a_half_turn():
    targets = Rotation.random(500, random_state=2).as_matrix()
    current = Rotation.random(500, random_state=3).as_matrix()
    # Either side of where the axis is taken from scipy (sin θ < 1e-4), and a half turn.
    half_turns = Rotation.from_rotvec([[0.0, 0.0, np.pi - 1e-3], [0.0, np.pi - 2e-4, 0.0],
                                       [np.pi - 5e-5, 0.0, 0.0],
                                       [np.pi / np.sqrt(2), np.pi / np.sqrt(2), 0.0]]
                                      ).as_matrix()
    targets = np.concatenate([targets, half_turns])
    current = np.concatenate([current, np.tile(np.eye(3), (4, 1, 1))])
    expected = Rotation.from_matrix(targets @ current.transpose(0, 2, 1)).as_rotvec()
    assert np.allclose(rotation_errors(targets, current), expected, atol=1e-9)


def test_batch_ik_reaches_reachable_poses_within_the_limits(scene):
    """Targets made by forward kinematics of configurations near HOME are reachable: the
    batch solves nearly all of them, each answer within the limits and, by PyBullet's
    forward kinematics, at the target; unreachable ones come back None."""
    rng = np.random.default_rng(4)
    configurations = np.clip(HOME + rng.uniform(-0.8, 0.8, (60, 7)), scene.limits.lower,
                             scene.limits.upper)
    targets = [scene.forward(q) for q in configurations]
    rotations = np.array([r for r, _ in targets])
    positions = np.array([p for _, p in targets])
    far = positions + np.array([3.0, 0.0, 0.0])          # 3 m further: out of reach
    answers = scene.solve_ik_batch(np.concatenate([rotations, rotations[:5]]),
                                   np.concatenate([positions, far[:5]]), HOME, rng,
                                   restarts=2)
    solved = [q for q in answers[:60] if q is not None]
    assert len(solved) >= 55
    assert all(q is None for q in answers[60:])
    for q, rotation, position in zip(answers[:60], rotations, positions):
        if q is None:
            continue
        assert np.all(q >= scene.limits.lower - 1e-9) and np.all(q <= scene.limits.upper + 1e-9)
        reached_rotation, reached = scene.forward(q)
        assert np.linalg.norm(reached - position) < 1e-4
        assert geodesic_distance(reached_rotation, rotation) < 1e-3
