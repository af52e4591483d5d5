"""The world: clock, generators, layout, determinism and configuration errors."""

import numpy as np
import pytest
from pydantic import ValidationError

from cell.config import ObstacleConfig, PhysicsConfig, WorldConfig, period_steps
from common.errors import ConfigError, format_validation_error
from cell.seeds import Seeds
from cell.world import World


def _world_with_obstacle(seed: int = 3) -> World:
    config = WorldConfig.model_validate(
        {"layout": {"arena": {"obstacles": [{"name": "crate", "xy": [0.1, -1.0], "size": [0.1, 0.1, 0.1], "mass": 0.4}]}}}
    )
    return World(config, seed=seed)


def test_clock_is_integer_nanoseconds():
    with World() as w:
        assert w.dt_ns == 4_166_667
        for _ in range(10):
            w.step()
        assert w.tick == 10 and w.t_ns == 10 * w.dt_ns


def test_layout_builds_named_bodies():
    with _world_with_obstacle() as w:
        assert set(w.layout.parts) == {"block1"}
        assert set(w.layout.stations) == {"s1", "s2"}
        assert len(w.layout.walls) == 4
        assert set(w.layout.obstacles) == {"crate"}
        # the part rests on its station: centre half a cube above the table top
        pos, _ = w.client.getBasePositionAndOrientation(w.layout.parts["block1"])
        assert np.allclose(pos, (0.55, -0.15, 0.4 + 0.025), atol=1e-9)


def test_two_fresh_worlds_same_seed_identical_state():
    hashes = []
    for _ in range(2):
        with _world_with_obstacle() as w:
            # disturb the dynamic bodies so the hash covers real motion
            w.client.resetBaseVelocity(w.layout.obstacles["crate"], (0.3, 0.1, 0.0), (0.0, 0.0, 2.0))
            w.client.resetBaseVelocity(w.layout.parts["block1"], (0.0, 0.05, 0.5), (1.0, 0.0, 0.0))
            for _ in range(480):
                w.step()
            hashes.append(w.state_hash())
    assert hashes[0] == hashes[1]


def test_state_hash_sees_a_difference():
    with World() as a, World() as b:
        b.client.resetBaseVelocity(b.layout.parts["block1"], (0.0, 0.0, 1e-3), (0.0, 0.0, 0.0))
        for _ in range(5):
            a.step()
            b.step()
        assert a.state_hash() != b.state_hash()


def test_two_worlds_live_in_one_process():
    with World() as a, World() as b:
        assert a.client._client != b.client._client


def test_generators_keyed_by_name_not_order():
    s1, s2 = Seeds(11), Seeds(11)
    a = s1.generator("agv/ir").random(4)
    s2.generator("something/else")  # another component asked first
    b = s2.generator("agv/ir").random(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, Seeds(12).generator("agv/ir").random(4))
    with pytest.raises(ValueError, match="already issued"):
        s1.generator("agv/ir")


def test_unknown_key_named():
    with pytest.raises(ValidationError) as info:
        WorldConfig.model_validate({"physics": {"rate_hz": 240, "ratehz": 1}})
    text = format_validation_error(info.value, "mission.yaml")
    assert "mission.yaml: physics.ratehz: unknown key" in text


def test_non_positive_rate_named():
    with pytest.raises(ValidationError) as info:
        PhysicsConfig.model_validate({"rate_hz": -240})
    assert "rate_hz" in format_validation_error(info.value)


def test_part_on_missing_station_named():
    with pytest.raises(ValidationError, match="station 'nowhere'"):
        WorldConfig.model_validate({"layout": {"parts": [{"name": "p", "station": "nowhere"}]}})


def test_obstacle_mass_not_negative():
    with pytest.raises(ValidationError):
        ObstacleConfig(name="o", xy=(0, 0), size=(0.1, 0.1, 0.1), mass=-1)


@pytest.mark.parametrize(
    ("period_ms", "rate_hz", "steps"), [(21, 1000, 21), (20.833333, 240, 5), (12.5, 240, 3), (4.1666667, 240, 1)]
)
def test_period_steps(period_ms, rate_hz, steps):
    assert period_steps(period_ms, PhysicsConfig(rate_hz=rate_hz).dt_ns, "k") == steps


@pytest.mark.parametrize("period_ms", [21, 1.0, 0.0, -5])
def test_period_not_a_multiple_names_key(period_ms):
    with pytest.raises(ConfigError, match=r"arm\.ft\.period_ms"):
        period_steps(period_ms, PhysicsConfig(rate_hz=240).dt_ns, "arm.ft.period_ms")


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"layout": {"table": {"size": [0.6, -1, 0.4]}}}, "layout.table.size.1"),
        ({"layout": {"parts": [{"name": "p", "station": "s1", "size": [0.05, 0.05, 0]}]}}, "layout.parts.0.size.2"),
        ({"layout": {"arena": {"obstacles": [{"name": "o", "xy": [0, 0], "size": [0.1, 0, 0.1]}]}}},
         "layout.arena.obstacles.0.size.1"),
    ],
)
def test_every_extent_positive_named(data, key):
    with pytest.raises(ValidationError) as info:
        WorldConfig.model_validate(data)
    assert f"cfg: {key}: Input should be greater than 0" in format_validation_error(info.value, "cfg")
