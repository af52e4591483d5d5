"""The Khepera's body as the robot side builds it and as the service side's learned surroundings
expect it (:data:`common.devices.KHEPERA`)."""

from common.devices import KHEPERA
from robots.ir import IRConfig
from robots.khepera import KheperaConfig


def test_the_robot_is_built_with_the_ring_and_track_the_service_expects():
    body, ring = KheperaConfig(), IRConfig()
    assert body.axle_width == KHEPERA.axle_width_m
    assert body.body_diameter / 2 == KHEPERA.rim_m
    assert (ring.headings_deg, ring.positions_deg, ring.rays_per_sensor, ring.cone_half_angle_deg,
            ring.weight_power, ring.max_range_m, ring.calibration, ring.ambient_decay_mm) == (
        KHEPERA.headings_deg, KHEPERA.positions_deg, KHEPERA.rays_per_sensor, KHEPERA.cone_half_angle_deg,
        KHEPERA.weight_power, KHEPERA.max_range_m, KHEPERA.calibration, KHEPERA.ambient_decay_mm)
