"""Each device constant has one home: the robot models' defaults, the generators and the
scoring read :mod:`common.devices`, and the robot behaves by it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from common import devices
from common.devices import LP_RULE, WHEEL_FEEDBACK_GAIN, ir_noise_std
from predictor.datasets import WINDOW
from predictor.service.scoring import ir_noise
from robots.grasp_skill import DetectorConfig
from robots.ir import MAX_COUNTS, IRConfig
from robots.khepera import PULSE_M, SPEED_UNIT_MPS, KheperaConfig
from robots.khepera_position import PositionController


def test_the_robots_failure_detector_is_the_real_robots_rule():
    assert DetectorConfig().model_dump() == dataclasses.asdict(LP_RULE)
    assert WINDOW == LP_RULE.window


def test_the_ir_ring_and_the_scoring_expect_the_devices_noise():
    config = IRConfig()
    assert (config.noise_std_counts, config.noise_rel) == (devices.IR_NOISE_STD_COUNTS, devices.IR_NOISE_REL)
    assert MAX_COUNTS == devices.IR_FULL_SCALE
    counts = np.array([0.0, 60.0, 450.0, 1023.0])
    assert np.array_equal(ir_noise(counts), ir_noise_std(counts))


def test_the_khepera_speaks_the_devices_units():
    assert PULSE_M == devices.ENCODER_PULSE_M
    assert SPEED_UNIT_MPS == pytest.approx(devices.KHEPERA_SPEED_UNIT_PULSES_PER_S * devices.ENCODER_PULSE_M)
    assert KheperaConfig().position.kp_per_s == devices.KHEPERA_POSITION_GAIN_PER_S


def test_the_position_modes_command_falls_by_the_wheel_feedback_gain_per_pulse_counted():
    """What the service's wheel fallback relies on: during a move, every pulse the encoders count
    ahead lowers the command by WHEEL_FEEDBACK_GAIN units."""
    config = KheperaConfig()
    commands = {}
    for ahead in (0.0, 1.0, 5.0, -3.0):
        controller = PositionController(config, np.zeros(2))
        controller.start(np.array([400.0, 400.0]))
        controller.update(np.zeros(2))
        commands[ahead] = controller.update(np.array([ahead, 0.0]))
    for ahead, command in commands.items():
        assert command[0] - commands[0.0][0] == pytest.approx(-WHEEL_FEEDBACK_GAIN * ahead)
        assert command[1] == commands[0.0][1] and commands[0.0][0] > 0
