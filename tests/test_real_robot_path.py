"""The real-robot path through files, and the exported plan a robot stack replays.

One module-scoped run carries the T-nut tests, the real-robot path through files: camera
frames of a scene (``observe --frames``), ``fuse``, then ``regrasp scene.ply --segment
--execute --mesh t_nut --mesh-pose pose.json`` (the demo T-nut; tens of seconds). Its
joint paths are replayed in a fresh PyBullet world that knows nothing of the planner;
``predict --segment`` of the same scene gives the placement types of the clean
observation, and they hold in simulation, while ``predict`` without ``--segment``
refuses the scene. The cheaper properties (the same plan with and
without ``--execute``, the base moved and turned, a base out of reach) use a small box.
"""

import json
import subprocess
import sys

import numpy as np
import pybullet
import pybullet_data
import pytest
import trimesh
from typer.testing import CliRunner

import stableplace
from stableplace import cli
from stableplace.errors import StableplaceError
from stableplace.geometry.pointcloud import PointCloud, as_point_cloud
from stableplace.geometry.pose import Pose
from stableplace.geometry.rotations import geodesic_distance, rotation_about_z
from stableplace.objects.catalog import make_part
from stableplace.objects.rigid import RigidObject
from stableplace.observation import observe
from stableplace.grasping.candidates import GraspConfig
from stableplace.regrasp.cloud_plan import (
    RegraspPlan,
    base_in_table,
    read_pose_file,
    regrasp_cloud,
)
from stableplace.regrasp.planner import node_positions
from stableplace.regrasp.planner import PlannerConfig
from stableplace.regrasp.task import RegraspConfig

from plans import check_regrasp_record

PHASES = ["transit", "approach", "grasp", "lift", "carry", "place", "release", "retreat"]


def invoke(*args):
    """A command of the CLI, run in this process (typer's test runner)."""
    return CliRunner().invoke(cli.app, [str(a) for a in args])


@pytest.fixture(scope="module")
def t_nut_run(tmp_path_factory):
    """The demo T-nut beside a pin on a table 0.75 m high in a turned world, seen by the
    simulated cameras as a camera folder (``observe --frames``, with sensor noise), fused
    (``fuse``) and regrasped from the scene cloud alone (``regrasp --segment``), then
    executed against the true mesh at the pose ``observe --pose-out`` wrote."""
    root = tmp_path_factory.mktemp("plan_export")
    frames, scene, pose_file, out = (root / "frames", root / "scene.ply", root / "pose.json",
                                     root / "plan.json")
    assert invoke("observe", "t_nut", "--frames", frames, "--depth-noise", "--beside",
                  "cylindrical_pin", "--table-pose", "0.3,-0.2,0.75,4,-3,35",
                  "--pose-out", pose_file).exit_code == 0
    assert invoke("fuse", frames, "-o", scene).exit_code == 0
    result = invoke("regrasp", scene, "--segment", "--execute", "--mesh", "t_nut",
                    "--mesh-pose", pose_file, "-o", out)
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    table_from_input = Pose.from_dict(data["frames"]["table_from_input"])
    # The mesh at observation in the planner's (table) frame.
    pose = table_from_input @ read_pose_file(pose_file)
    return {"data": data, "pose": pose, "stdout": result.output,
            "table_from_input": table_from_input, "root": root}


@pytest.mark.slow
def test_a_segmented_scene_is_planned_from_alone_and_the_demo_t_nut_flips(t_nut_run):
    data = t_nut_run["data"]
    assert data["format"] == "stableplace-regrasp-plan/2"
    assert "step plan" in t_nut_run["stdout"]
    check_regrasp_record(data)
    # The object frame is the cloud's: the part was observed at the identity pose.
    first = data["plan"]["steps"][0]["pick"]
    np.testing.assert_allclose(first["object_rotation"], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(first["object_position"], np.zeros(3), atol=1e-9)
    assert data["success"], data["reason"]
    robot = data["robot"]
    assert robot["joint_names"] == [f"panda_joint{k}" for k in range(1, 8)]
    assert robot["finger_joint_names"] == ["panda_finger_joint1", "panda_finger_joint2"]
    np.testing.assert_allclose(robot["base"]["table"]["matrix"],
                               Pose(np.eye(3), (-0.5, 0, 0)).matrix, atol=1e-9)
    assert robot["base"]["table"]["yaw_deg"] == 0.0
    # The same base in the robot's (input) frame, through the segmentation's table frame.
    np.testing.assert_allclose(
        (t_nut_run["table_from_input"].inverse() @ Pose(np.eye(3), (-0.5, 0, 0))).matrix,
        robot["base"]["input"]["matrix"], atol=1e-6)


def _replay_world(robot: dict):
    client = pybullet.connect(pybullet.DIRECT)
    pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    base = Pose.from_dict(robot["base"]["table"])
    panda = pybullet.loadURDF(robot["urdf"], base.translation.tolist(),
                              base.quaternion_xyzw.tolist(), useFixedBase=True,
                              physicsClientId=client)
    table = pybullet.loadURDF("plane.urdf", physicsClientId=client)
    names = {pybullet.getJointInfo(panda, j, physicsClientId=client)[1].decode(): j
             for j in range(pybullet.getNumJoints(panda, physicsClientId=client))}
    links = {pybullet.getJointInfo(panda, j, physicsClientId=client)[12].decode(): j
             for j in range(pybullet.getNumJoints(panda, physicsClientId=client))}
    return client, panda, table, names, links


@pytest.mark.slow
def test_the_exported_joint_paths_replay_without_the_planner(t_nut_run):
    """In a fresh world: the Panda at the plan's base, the table, the true T-nut where
    each phase has it (its pose at observation carried along with the planned object
    pose); the waypoints interpolated at the stated step."""
    data = t_nut_run["data"]
    robot, plan = data["robot"], data["plan"]
    step_size = plan["max_joint_step_rad"]
    lower, upper = (np.array(robot["joint_limits"][k]) for k in ("lower", "upper"))
    client, panda, table, names, links = _replay_world(robot)
    try:
        arm = [names[n] for n in robot["joint_names"]]
        fingers = [names[n] for n in robot["finger_joint_names"]]
        tcp_link = links[robot["tcp_link"]]
        part = make_part("t_nut", 0, "test")
        shape = pybullet.createCollisionShape(pybullet.GEOM_MESH,
                                              vertices=part.mesh.vertices.tolist(),
                                              indices=part.mesh.faces.ravel().tolist(),
                                              physicsClientId=client)
        # Concave: its convex pieces would do as well; the whole mesh as one static shape.
        body = pybullet.createMultiBody(0.0, shape, physicsClientId=client)
        at_observation = t_nut_run["pose"].matrix          # mesh → cloud frame
        previous = np.array([0.0, -0.4, 0.0, -2.3, 0.0, 1.9, 0.785])     # HOME
        for step in plan["steps"]:
            grasp = np.array(step["grasp"]["pose"])
            assert [p["name"] for p in step["phases"]] == PHASES == plan["phases_order"]
            for phase in step["phases"]:
                waypoints = np.array(phase["waypoints"])
                assert waypoints.shape[1] == 7
                np.testing.assert_allclose(waypoints[0], previous, atol=1e-6)
                assert np.all(np.abs(np.diff(waypoints, axis=0)) <= step_size + 2e-6)
                # Replay by linear interpolation at the stated step, twice as fine.
                dense = [waypoints[0]] + [a + (b - a) * t for a, b in zip(waypoints,
                                                                            waypoints[1:])
                                          for t in (0.5, 1.0)]
                opening = phase["gripper"]["opening_after_m"]
                for joint in fingers:
                    pybullet.resetJointState(panda, joint, opening / 2, physicsClientId=client)
                end_object = np.array(phase["object_end"]["table"]["matrix"])
                for q in dense:
                    assert np.all(q >= lower - 1e-9) and np.all(q <= upper + 1e-9)
                    for joint, value in zip(arm, q):
                        pybullet.resetJointState(panda, joint, value, physicsClientId=client)
                    state = pybullet.getLinkState(panda, tcp_link,
                                                  computeForwardKinematics=True,
                                                  physicsClientId=client)
                    tcp = Pose.from_quaternion(state[5], state[4]).matrix
                    obj = tcp @ np.linalg.inv(grasp) if phase["object_attached"] \
                        else end_object
                    mesh = Pose.from_matrix(obj @ at_observation)
                    pybullet.resetBasePositionAndOrientation(
                        body, mesh.translation.tolist(), mesh.quaternion_xyzw.tolist(),
                        physicsClientId=client)
                    for point in pybullet.getClosestPoints(panda, table, 0.0,
                                                           physicsClientId=client):
                        assert point[3] <= 0, (phase["name"], point[3], point[8], point[5])   # link0 stands on it
                    if phase["name"] not in ("grasp", "release") and not \
                            phase["object_attached"]:
                        hits = pybullet.getClosestPoints(panda, body, -0.001,
                                                         physicsClientId=client)
                        assert not hits, (phase["name"], [h[3] for h in hits])
                stated = Pose.from_dict(phase["tcp_end"]["table"])
                reached = Pose.from_matrix(tcp)
                assert np.linalg.norm(reached.translation - stated.translation) <= 1e-3
                assert geodesic_distance(reached.rotation, stated.rotation) <= np.deg2rad(1)
                np.testing.assert_allclose(stated.matrix,
                                           phase["tcp_end"]["table"]["matrix"], atol=1e-8)
                assert phase["collision"] is None, (phase["name"], phase["collision"])
                previous = waypoints[-1]
    finally:
        pybullet.disconnect(client)


# -- a small box: fast plans -----------------------------------------------------------
@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """A 4 × 3 × 2 cm box observed (1500 of its points: the grasps' contact patches cost
    seconds per thousand), and its pose at observation as a bare matrix file."""
    obj = RigidObject("box", "test-solid", trimesh.creation.box((0.04, 0.03, 0.02)))
    cloud, pose = observe(obj, seed=0)
    keep = np.random.default_rng(0).choice(len(cloud.points), 1500, replace=False)
    cloud = PointCloud(cloud.points[keep])
    pose_file = tmp_path_factory.mktemp("box") / "pose.json"
    pose_file.write_text(json.dumps({"matrix": pose.matrix.tolist()}))
    return {"obj": obj, "cloud": cloud, "pose_file": pose_file}


#: Fewer grasp candidates and nodes than the default: seconds, not a minute, on the box.
FAST = RegraspConfig(planner=PlannerConfig(
    grasp=GraspConfig(pairs=20, approaches=4, cloud_points=800), grasps_per_node=20, yaws=3,
    type_paths=2))


def _box_plan(box, base, shift: Pose, execute: bool = False):
    """The box's regrasp with the whole scene (cloud, robot base, true mesh) moved by
    ``shift``: the part stands where it stood relative to the base."""
    cloud = PointCloud(shift.apply(box["cloud"].points))
    return regrasp_cloud(cloud, goal="flip", base=base, placements="oracle",
                         mesh=box["obj"], mesh_pose=shift @ read_pose_file(box["pose_file"]),
                         execute=execute, config=FAST)


@pytest.mark.slow
def test_a_turned_base_plans_and_the_plan_is_the_same_with_and_without_execute(box):
    """The base turned by 70° and moved, the part with it: a plan, within reach, with
    its phases; and what ``regrasp CLOUD -o`` and ``regrasp CLOUD --execute -o`` call,
    on the same seed, make the same plan (it is made before the execution)."""
    shift = Pose(rotation_about_z(np.deg2rad(70.0)), (0.3, -0.2, 0.0))
    moved = shift @ base_in_table()
    base = (*moved.translation, 70.0)
    planned, executed = (_box_plan(box, base, shift, execute) for execute in (False, True))
    assert planned["plan"] is not None, planned["reason"]
    assert planned["robot"]["base"]["table"]["yaw_deg"] == pytest.approx(70.0)
    np.testing.assert_allclose(planned["robot"]["base"]["table"]["translation"],
                               moved.translation, atol=1e-9)
    assert planned["grasp_candidates"] > 0
    for step in planned["plan"]["steps"]:
        assert step["collision_free"] and len(step["phases"]) == 8
    check_regrasp_record(planned, executed=False)
    assert planned["plan"] == executed["plan"] and "executed" in executed
    check_regrasp_record(executed, config=FAST)
    # What plan_regrasp returns: the same plan as arrays.
    plan = RegraspPlan.from_dict(json.loads(json.dumps(planned)))
    assert plan.ok and plan.joint_names == tuple(planned["robot"]["joint_names"])
    np.testing.assert_allclose(plan.base, moved.matrix, atol=1e-9)
    assert len(plan.steps) == len(planned["plan"]["steps"])
    for step, data in zip(plan.steps, planned["plan"]["steps"]):
        assert list(step.phases) == PHASES and step.grasp.shape == (4, 4)
        assert all(q.ndim == 2 and q.shape[1] == 7 for q in step.phases.values())
        np.testing.assert_array_equal(step.phases["carry"], data["phases"][4]["waypoints"])
    assert json.loads(plan.to_json()) == json.loads(json.dumps(planned))


def test_a_base_out_of_reach_is_a_no_plan_reason(box):
    data = _box_plan(box, (3.0, 0.0, 0.0, 0.0), Pose.identity())
    assert data["plan"] is None and "beyond the Panda's reach" in data["reason"]
    assert data["robot"]["base"]["table"]["translation"] == [3.0, 0.0, 0.0]


def test_node_positions_turn_with_the_base():
    """Turning the part, the base and the base's yaw together turns the nodes with them
    (the reference: the unturned layout, turned)."""
    side = ((-0.15, 0.0), (0.10, 0.15))
    for xy in ((0.0, 0.0), (0.05, -0.1), (0.02, 0.2)):
        plain = np.array(node_positions(xy, (-0.5, 0.0), side))
        for yaw in (0.4, 2.0, -2.5):
            turn = rotation_about_z(yaw)[:2, :2]
            turned = node_positions(turn @ xy, turn @ [-0.5, 0.0], side, base_yaw=yaw)
            np.testing.assert_allclose(turned, plain @ turn.T, atol=1e-12)


def test_plan_regrasp_is_the_python_entry_point():
    assert "plan_regrasp" in stableplace.__all__
    assert stableplace.plan_regrasp.__module__ == "stableplace.regrasp.cloud_plan"


def test_as_point_cloud_takes_arrays_clouds_and_objects_with_points():
    points = np.random.default_rng(0).uniform(-0.02, 0.02, (100, 3))
    cloud = PointCloud(points)
    assert as_point_cloud(cloud) is cloud
    np.testing.assert_array_equal(as_point_cloud(points).points, points)

    class Scan:
        def __init__(self):
            self.points, self.normals = points, np.tile([0.0, 0.0, 1.0], (100, 1))
    assert as_point_cloud(Scan()).normals.shape == (100, 3)
    with pytest.raises(StableplaceError, match="point cloud"):
        as_point_cloud("cloud.ply")


def test_pose_files_take_pose_dicts_and_bare_matrices_and_refuse_the_rest(tmp_path):
    pose = Pose.from_rotvec([0.1, 0.2, 0.3], [0.01, 0.02, 0.03])
    full, bare, sheared = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    full.write_text(json.dumps(pose.to_dict()))
    bare.write_text(json.dumps({"matrix": pose.matrix.tolist()}))
    matrix = pose.matrix
    matrix[0, 1] += 0.1
    sheared.write_text(json.dumps({"matrix": matrix.tolist()}))
    assert read_pose_file(full) == pose and read_pose_file(bare) == pose
    with pytest.raises(StableplaceError, match="not rigid"):
        read_pose_file(sheared)


def test_a_base_given_in_the_input_frame_maps_onto_the_table_upright():
    """A camera-like input frame (x forward, z down from 1 m up, turned 30° about the
    table's normal): the base's position maps through table_from_input, its yaw is its
    x axis on the table, and the plan's input-frame poses map back."""
    from stableplace.regrasp.plan_file import frame_poses
    flip = Pose(np.diag([1.0, -1.0, -1.0]), (0.0, 0.0, 0.0))
    table_from_input = Pose(rotation_about_z(np.deg2rad(30.0)), (0.1, 0.0, 1.0)) @ flip
    base = base_in_table((-0.5, 0.2, 1.0, 10.0), table_from_input)
    np.testing.assert_allclose(base.translation, table_from_input.apply([-0.5, 0.2, 1.0]))
    np.testing.assert_allclose(base.rotation[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    x_in_table = table_from_input.rotation @ [np.cos(np.deg2rad(10)), np.sin(np.deg2rad(10)), 0]
    np.testing.assert_allclose(base.rotation[:, 0], x_in_table / np.linalg.norm(x_in_table),
                               atol=1e-12)
    poses = frame_poses(base, table_from_input)
    back = table_from_input @ Pose.from_dict(poses["input"])
    assert back == Pose.from_dict(poses["table"]) == base


# -- the same scene's placements ---------------------------------------------------------
PART, SEED = "t_nut", 0


def _run(*args, check=True):
    result = subprocess.run([sys.executable, "-m", "stableplace", *map(str, args)],
                            capture_output=True, text=True)
    if check:
        assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def scene(t_nut_run):
    """The T-nut run's scene folder, with ``predict --segment`` of its scene cloud."""
    root = t_nut_run["root"]
    _run("predict", root / "scene.ply", "--segment", "-o", root / "placements.json",
         "--seed", SEED)
    return root


def _type_downs(types, object_from_frame: np.ndarray) -> list[np.ndarray]:
    """Per type, its gravity directions (every symmetric copy) in the object's frame."""
    return [np.array(t["downs"]) @ object_from_frame.T for t in types]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """The smallest angle between any direction of ``a`` (K, 3) and any of ``b`` (L, 3)."""
    return float(np.degrees(np.arccos(np.clip((a @ b.T).max(), -1.0, 1.0))))


@pytest.mark.slow
def test_a_fused_and_segmented_scene_gives_the_clean_clouds_types_and_they_hold(scene):
    import stableplace
    from stableplace.objects.spec import resolve_object
    from stableplace.predict import PredictConfig
    from stableplace.sim.stability import check_placements
    data = json.loads((scene / "placements.json").read_text())
    pose_world = Pose.from_dict(json.loads((scene / "pose.json").read_text()))
    table_from_input = Pose.from_dict(data["table_from_input"])
    # Segmentation found the table: in its frame, the part stands upright as observed.
    in_table = table_from_input @ pose_world
    clean_cloud, pose_clean = stableplace.observe(PART, seed=SEED)
    assert np.degrees(np.arccos(np.clip(
        (in_table.rotation.T @ [0, 0, -1]) @ (pose_clean.rotation.T @ [0, 0, -1]), -1, 1))) < 2
    clean = stableplace.predict(clean_cloud, config=PredictConfig(seed=SEED))
    # The same placement types, compared in the part's own frame (10°, both ways).
    scene_downs = _type_downs(data["types"], pose_world.rotation.T)
    clean_downs = _type_downs(clean.types, pose_clean.rotation.T)
    for downs in scene_downs:
        assert min(_angle_deg(downs, other) for other in clean_downs) <= 10.0
    for downs in clean_downs:
        assert min(_angle_deg(downs, other) for other in scene_downs) <= 10.0
    # Every kept placement of the part as the scene showed it, re-simulated (10° / 2 cm).
    part = resolve_object(PART)
    placed = [Pose.from_dict(p["object_in_table"]) @ pose_world for p in data["placements"]]
    stable = [r.stable for r in check_placements(part, placed)]
    clean_stable = [r.stable for r in check_placements(
        part, [p.object_pose(pose_clean) for p in clean.prediction.placements])]
    assert np.mean(stable) >= min(0.9, np.mean(clean_stable)), (stable, clean_stable)
    # transform moves the input cloud onto the same table: its lowest point on the plane.
    from stableplace.geometry.cloud_io import read_cloud
    from stableplace.perception.segment import segment
    cut = segment(read_cloud(scene / "scene.ply"))
    object_input = table_from_input.to_local(cut.object_cloud.points)
    for entry in data["placements"][:3]:
        moved = Pose.from_matrix(entry["transform"]).apply(object_input)
        assert abs(table_from_input.apply(moved)[:, 2].min()) < 2e-3


def test_the_scene_without_segment_is_one_error_line_and_no_file(scene):
    out = scene / "refused.json"
    result = _run("predict", scene / "scene.ply", "-o", out, check=False)
    assert result.returncode == 2 and not out.exists()
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "--segment" in lines[0]
