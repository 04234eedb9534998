"""Pictures of executions: close-ups that show the part and the hand, the recording of a real
simulated motion (which must not change it) and its animated GIF, embedded in a report."""

import base64
import io
import re

import numpy as np
import pytest
from browser import render_in_chromium
from PIL import Image

from stableplace.html_report import HtmlReport
from stableplace.objects.catalog import make_part
from stableplace.regrasp.animation import pick_states, write_animation
from stableplace.regrasp.execute import Executor
from stableplace.regrasp.frames import FrameRenderer, overview_camera
from stableplace.regrasp.recording import ExecutionRecorder, RecordedState
from stableplace.sim.robot import HOME, MAX_OPENING, Scene
from stableplace.sim.world import resting_position

#: A top-down grasp: approach (z) down, closing axis (y) along the world's −y.
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def t_nut():
    return make_part("t_nut", 0, "test")


def part_box(mask: np.ndarray) -> tuple[float, float]:
    """(height, width) of the bounding box of the part's visible pixels, as fractions of
    the picture's."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return 0.0, 0.0
    return (np.ptp(rows) + 1) / mask.shape[0], (np.ptp(cols) + 1) / mask.shape[1]


def test_close_ups_show_the_part_large_and_unhidden_beside_the_fingers(t_nut):
    rotation = np.eye(3)
    position = resting_position(t_nut, rotation)
    with FrameRenderer(t_nut, 240, 180) as frames:
        centre = rotation @ t_nut.mesh.bounds.mean(axis=0) + position
        q = frames.scene.solve_ik(TOP_DOWN, centre, np.random.default_rng(0))
        assert q is not None
        frames.set_state(rotation, position, q, 0.04)
        close = frames.image(frames.close_up())[1]
        frames.set_state(rotation, position, HOME, MAX_OPENING)
        alone = frames.image(frames.close_up())[1]
        overview = frames.image(overview_camera(centre, frames.scene.base_position))[1]
    # Segmentation counts only the part's visible pixels: a hand in front would lower them.
    # (Measured: 17 % × 16 % of the picture with the hand, 23 % × 25 % without; the
    # overview's 2 % × 3 %.)
    for mask in (close, alone):
        height, width = part_box(mask)
        assert height >= 0.1 and width >= 0.1 and mask.mean() >= 0.01
    # The overview shows the whole robot, the part small in it.
    assert 0 < overview.sum() < 0.1 * close.sum()


def recorded_motion(obj, recorder):
    """A real simulated motion: the part dropped 2 cm onto the table while the arm moves
    from HOME towards it for 0.6 s; (final object pose, final joints)."""
    with Scene() as scene:
        body = scene.world.add_object(obj, visual=True)
        rotation = np.eye(3)
        scene.world.set_pose(body, rotation, resting_position(obj, rotation) + [0, 0, 0.02])
        if recorder is not None:
            recorder.attach(scene, body)
        executor = Executor(scene, body, scene)
        executor.move(HOME + [0.3, 0.4, 0.0, 0.3, 0.0, -0.2, 0.0], duration=0.6)
        rotation, position = scene.world.pose(body)
        return np.hstack([rotation.ravel(), position]), scene.arm()


@pytest.fixture(scope="module")
def recording(t_nut):
    recorder = ExecutionRecorder(interval=0.05)
    pose, joints = recorded_motion(t_nut, recorder)
    return recorder, pose, joints


def test_recording_reads_states_without_changing_the_simulation(t_nut, recording):
    recorder, pose, joints = recording
    unrecorded_pose, unrecorded_joints = recorded_motion(t_nut, None)
    assert np.array_equal(pose, unrecorded_pose) and np.array_equal(joints, unrecorded_joints)
    states = recorder.states
    times = np.array([s.time for s in states])
    # 0.65 s (the move and its 0.05 s hold) every 0.05 s, from the start.
    assert times[0] == 0.0 and 12 <= len(states) <= 15
    assert np.allclose(np.diff(times), 0.05, atol=1.5 / 480)
    assert states[0].object_position[2] > states[-1].object_position[2] + 0.015   # it fell
    assert np.abs(states[-1].joints - HOME).max() > 0.2                          # arm moved


def test_a_full_recorder_thins_itself_and_still_spans_the_motion(t_nut):
    recorder = ExecutionRecorder(interval=0.01, max_states=8)
    recorded_motion(t_nut, recorder)
    times = [s.time for s in recorder.states]
    assert len(times) < 8 and times[0] == 0.0 and times[-1] >= 0.65 - recorder.interval
    assert recorder.interval > 0.01


def state(time, joint=0.0, x=0.0):
    return RecordedState(time, HOME + joint, 0.08, np.eye(3), np.array([x, 0.0, 0.01]))


def test_frames_are_picked_where_things_move():
    # 1 s still, then 1 s of arm motion, sampled every 0.1 s
    states = [state(0.1 * k) for k in range(10)] + \
             [state(1.0 + 0.1 * k, joint=0.1 * k) for k in range(10)]
    picked = pick_states(states, 8)
    assert picked[0] == 0 and picked[-1] == len(states) - 1
    assert len(picked) <= 8 and np.all(np.diff(picked) > 0)
    assert np.sum(picked >= 10) > 2 * np.sum(picked < 10) >= 2   # the pause gets a frame
    assert np.array_equal(pick_states(states[:5], 8), np.arange(5))


def test_the_animation_is_an_animated_gif_at_the_asked_size_and_speed(t_nut, recording,
                                                                     tmp_path):
    recorder, _, _ = recording
    animation = write_animation(t_nut, recorder.states, tmp_path / "motion.gif",
                                size=(160, 120), max_frames=8, speedup=2.0)
    assert 4 <= animation.frames <= 8 and animation.seconds == pytest.approx(0.65, abs=0.01)
    with Image.open(animation.path) as gif:
        assert gif.format == "GIF" and gif.size == (160, 120) and gif.n_frames > 1
        durations = []
        for index in range(gif.n_frames):
            gif.seek(index)
            durations.append(gif.info["duration"])
    # Played 2× faster; the last frame is held a second.
    assert sum(durations[:-1]) == pytest.approx(1000 * 0.65 / 2.0, abs=30)
    assert durations[-1] == 1000
    assert animation.path.stat().st_size < 200_000


def test_a_report_embeds_the_animation_and_chromium_loads_it(t_nut, recording, tmp_path):
    recorder, _, _ = recording
    animation = write_animation(t_nut, recorder.states[:4], tmp_path / "motion.gif",
                                size=(80, 60))
    report = HtmlReport("animation")
    report.section("Execution", "execution").figure(animation.path, "the motion")
    path = report.write(tmp_path / "r.html")
    found = re.search(r'src="data:image/gif;base64,([^"]+)"', path.read_text())
    assert found
    with Image.open(io.BytesIO(base64.b64decode(found.group(1)))) as gif:
        assert gif.is_animated
    assert render_in_chromium(path, tmp_path)["images"] == [True]


def test_an_unknown_image_type_is_refused(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("x")
    with pytest.raises(ValueError, match="not an image type"):
        HtmlReport("r").section("s").figure(text, "notes")
