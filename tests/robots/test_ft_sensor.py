"""The wrist F/T sensor: calibration at rest, frame and sign, the enabled check, and the force
rise when the closed gripper presses a block (smooth, repeatable, the same at 240 Hz and 1 kHz)."""

from __future__ import annotations

import numpy as np
import pytest

from cell.config import PhysicsConfig, WorldConfig, period_steps
from common.errors import ConfigError
from experiments import press_curve
from cell.world import World
from robots.arm import Arm
from robots.ft_sensor import LP1_SENSOR, FTSensorConfig, FTSensorError, WristFTSensor

TOOL_MASS = 1.01
"""Panda hand (0.81 kg) and two fingers (0.1 kg each), below the sensor."""
PRESS_DEPTH = 0.003
PRESS_SPEED = 0.01


def _world(rate_hz: int = 240, seed: int = 0) -> World:
    return World(WorldConfig(physics=PhysicsConfig(rate_hz=rate_hz)), seed=seed)


def _settle(world: World, seconds: float) -> None:
    for _ in range(round(seconds / world.dt_s)):
        world.step()


def test_rest_reads_the_lp1_baseline():
    with _world() as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        _settle(world, 0.5)
        steps = period_steps(20.833333, world.dt_ns, "arm.ft.period_ms")
        window = []
        for _ in range(15):
            for _ in range(steps):
                world.step()
            window.append(sensor.sample(world.t_ns))
        window = np.array(window)
    assert np.array_equal(window, np.rint(window)), "counts are whole numbers"
    mean, spread = window.mean(axis=0), window.std(axis=0)
    assert 58 <= mean[2] <= 62, f"Fz at rest {mean[2]} counts, calibrated to about +60"
    bias = np.array(FTSensorConfig().bias_counts)
    others = [0, 1, 3, 4, 5]
    assert np.all(np.abs(mean[others] - bias[others]) <= 1.5), f"rest {mean} vs bias {bias}"
    assert np.all(spread <= 2.0), f"rest spread {spread} counts"
    weight = sensor.to_wrench(mean)[2]
    assert weight == pytest.approx(TOOL_MASS * 9.81, abs=0.3)


def test_wrench_is_the_tool_load_in_the_hand_frame():
    """Tilted and at rest, the force equals the tool's weight expressed in the hand frame."""
    with _world() as world:
        c = world.client
        arm = Arm(c, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        q = np.array([0.3, -0.3, 0.2, -2.0, 0.4, 1.7, 0.3])
        for joint, value in zip(arm.arm_joints, q):
            c.resetJointState(arm.body, joint, float(value))
        arm.apply(np.concatenate([q, [0.04]]))
        arm.apply(np.concatenate([q, [0.04]]))  # zero target velocity
        _settle(world, 1.0)
        wrench = sensor.wrench()
        hand = c.getLinkState(arm.body, arm.sensor_joint)
        rot = np.array(c.getMatrixFromQuaternion(hand[5])).reshape(3, 3)
        weight = rot.T @ np.array([0.0, 0.0, -9.81 * TOOL_MASS])
        torque = np.zeros(3)
        for link in [arm.sensor_joint, *arm.finger_links]:
            com = np.array(c.getLinkState(arm.body, link)[0])
            mass = c.getDynamicsInfo(arm.body, link)[0]
            torque += np.cross(com - hand[4], [0.0, 0.0, -9.81 * mass])
    assert abs(weight[0]) > 1.0 and abs(weight[1]) > 1.0, "the pose must tilt the hand"
    np.testing.assert_allclose(wrench[:3], weight, atol=0.1)
    np.testing.assert_allclose(wrench[3:], rot.T @ torque, atol=0.03)


def test_a_disabled_sensor_raises():
    with _world() as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        world.step()
        assert sensor.sample(world.t_ns)[2] > 30
        world.client.enableJointForceTorqueSensor(arm.body, arm.sensor_joint, False)
        world.step()
        with pytest.raises(FTSensorError, match="panda_hand_joint.*not enabled"):
            sensor.sample(world.t_ns)


def test_a_sensor_never_enabled_reads_as_dead():
    """What the build-time enable prevents: pybullet's all-zero wrench on a joint without a sensor."""
    with _world() as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        world.step()
        assert not any(world.client.getJointState(arm.body, arm.sensor_joint)[2])
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        world.step()
        assert sensor.wrench()[2] == pytest.approx(TOOL_MASS * 9.81, abs=0.3)


def test_sensor_needs_its_generator_and_a_real_joint():
    with _world() as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        with pytest.raises(ValueError, match="Generator"):
            WristFTSensor(world.client, arm.body, arm.sensor_joint)
        with pytest.raises(ValueError, match="no joint 99"):
            WristFTSensor(world.client, arm.body, 99, rng=np.random.default_rng(0))


def test_counts_model():
    config = FTSensorConfig(saturation_counts=100)
    with _world() as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        sensor = WristFTSensor(world.client, arm.body, arm.sensor_joint, config, np.random.default_rng(0))
    wrench = np.array([0.33, -0.165, 9.9, 0.0165, 0.0, -0.033])
    np.testing.assert_array_equal(sensor.to_counts(wrench), [1.0, -2.0, 60.0, -2.0, -1.0, -2.0])
    np.testing.assert_allclose(sensor.to_wrench(sensor.to_counts(wrench)), wrench, atol=1e-9)
    np.testing.assert_array_equal(sensor.to_counts(np.array([1e3, -1e3, 0, 0, 0, 0]))[:2], [100.0, -100.0])


def test_sensor_period_must_be_whole_steps():
    with _world(240) as world:
        with pytest.raises(ConfigError, match=r"arm\.ft\.period_ms: 21.0 ms is not a whole multiple"):
            period_steps(LP1_SENSOR.period_ms, world.dt_ns, "arm.ft.period_ms")
    with _world(1000) as world:
        assert period_steps(LP1_SENSOR.period_ms, world.dt_ns, "arm.ft.period_ms") == 21


def test_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ValueError, match="resolutio"):
        FTSensorConfig(resolutio=0.1)
    with pytest.raises(ValueError, match="force_resolution"):
        FTSensorConfig(force_resolution=-1.0)


# --- pressing a block ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def curves() -> dict[str, dict[str, np.ndarray]]:
    press = {"depth": PRESS_DEPTH, "speed": PRESS_SPEED}
    return {"240": press_curve(240, **press), "240b": press_curve(240, **press), "1000": press_curve(1000, **press)}


def test_press_rises_smoothly(curves):
    c = curves["240"]
    force, pressing = c["force"], c["phase"] == "press"
    peak = force.max()
    assert 20.0 <= peak <= 45.0, f"peak {peak:.1f} N for a {PRESS_DEPTH * 1e3} mm press on two 5 kN/m pads"
    jumps = np.abs(np.diff(force))
    assert jumps.max() <= 1.5, f"largest change in one 240 Hz step {jumps.max():.2f} N"
    touching = force > 1.0
    assert touching[pressing].any() and not touching[:5].any(), "contact starts during the press"
    rise = np.diff(force[pressing & touching])
    assert rise.min() >= -0.05, f"the force falls by {-rise.min():.2f} N in one step while pressing"
    assert force[pressing & touching].max() >= 0.8 * peak
    held = force[c["phase"] == "hold"]
    assert held.min() >= 0.8 * peak, "the force holds while the arm holds"


def test_press_is_bit_for_bit_repeatable(curves):
    np.testing.assert_array_equal(curves["240"]["force"], curves["240b"]["force"])


def test_press_agrees_across_timesteps(curves):
    a, b = curves["240"], curves["1000"]
    grid = np.arange(0.0, min(a["t"][-1], b["t"][-1]), 0.005)
    fa, fb = np.interp(grid, a["t"], a["force"]), np.interp(grid, b["t"], b["force"])
    worst = np.abs(fa - fb).max()
    assert worst <= 0.1 * fb.max(), f"240 Hz and 1 kHz differ by up to {worst:.2f} N (peak {fb.max():.1f} N)"
    assert np.abs(np.diff(b["force"])).max() <= 1.5


# --- the LP1-calibrated model: per-episode variation ----------------------------------------


def _lp1_windows(episodes: int = 60) -> np.ndarray:
    """(episodes, 15, 6) readings of a tool hanging still, one LP1_SENSOR per episode (its own
    generator, as each episode's world gives it)."""
    from robots.ft_sensor import LP1_SENSOR

    with _world(1000) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        world.client.enableJointForceTorqueSensor(arm.body, arm.sensor_joint, True)
        _settle(world, 0.3)
        out = []
        for episode in range(episodes):
            sensor = WristFTSensor(world.client, arm.body, arm.sensor_joint, LP1_SENSOR, np.random.default_rng(episode))
            out.append([sensor.sample(world.t_ns) for _ in range(15)])
    return np.array(out)


def test_lp1_sensor_windows_differ_like_the_real_normal_ones():
    """Real LP1 normal windows: the window means spread by (0.4, 0.9, 2.0, 3.3, 1.6, 0.3) counts,
    the samples within a window by about (0.9, 1.5, 4.3, 2.6, 1.9, 0.5), Fy and Tx follow each
    other with a negative slope (a load held off-axis), within windows and across them."""
    w = _lp1_windows()
    across = w.mean(axis=1).std(axis=0)
    within = np.median(w.std(axis=1), axis=0)
    np.testing.assert_allclose(across, [0.4, 0.9, 2.0, 3.3, 1.6, 0.3], rtol=0.45, atol=0.25)
    np.testing.assert_allclose(within, [0.9, 1.5, 4.3, 2.6, 1.9, 0.5], rtol=0.35, atol=0.25)
    residual = (w - w.mean(axis=1, keepdims=True)).reshape(-1, 6)
    assert np.corrcoef(residual[:, 1], residual[:, 3])[0, 1] < -0.6, "Fy-Tx coupling within a window"
    means = w.mean(axis=1)
    assert np.corrcoef(means[:, 1], means[:, 3])[0, 1] < -0.6, "Fy-Tx coupling across windows"
    assert 57 <= np.median(means[:, 2]) <= 63, "Fz rests at the tool's weight"


def test_lp1_sensor_same_generator_same_readings():
    a, b = _lp1_windows(3), _lp1_windows(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], a[1]), "each episode draws its own offsets"
