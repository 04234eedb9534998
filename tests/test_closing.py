"""The executor's closing of the fingers: no faster than its closing speed, in PyBullet."""

import numpy as np

from stableplace.objects.catalog import make_part
from stableplace.regrasp.execute import ExecutionConfig, Executor
from stableplace.sim.robot import Scene


def _closing_rates(config: ExecutionConfig) -> tuple[np.ndarray, float]:
    """(m/s of the opening's decrease between physics steps while the hand closes on
    nothing, the opening at the end), the part lying far from the hand."""
    obj = make_part("t_nut", 0, "train")
    with Scene() as scene, Scene() as planning:
        body = scene.world.add_object(obj, collision="pieces")
        scene.world.set_pose(body, np.eye(3), [0.3, 0.3, 0.0])
        executor = Executor(scene, body, planning, config=config)
        executor.wait(0.5)                      # open fully first
        openings = [scene.opening()]
        step = scene.world.step

        def recording(count: int = 1):
            for _ in range(count):              # one record per physics step
                step()
                openings.append(scene.opening())

        scene.world.step = recording
        executor._close()
        scene.world.step = step
        rates = -np.diff(openings) / scene.world.physics.timestep
        return rates, scene.opening()


def test_the_fingers_close_no_faster_than_the_closing_speed():
    config = ExecutionConfig()
    rates, end = _closing_rates(config)
    assert end < 0.002                          # closed on nothing
    # The motor tracks the running target: a little above its speed at most.
    assert rates.max() <= 1.25 * config.closing_speed
    # Set to closed at once, the same motor slams them shut several times as fast.
    fast, _ = _closing_rates(ExecutionConfig(closing_speed=0.0))
    assert fast.max() > 3 * config.closing_speed
