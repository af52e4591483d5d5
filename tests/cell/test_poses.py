"""The pose probe: the scene it describes and the poses it writes match the world."""

import numpy as np
import pybullet

from cell.poses import PoseProbe, _compose
from logs.topics import POSES
from missions.runner import build_twin
from missions.schema import Mission


def test_compose_matches_pybullet():
    rng = np.random.default_rng(0)
    for _ in range(20):
        pos, local = rng.normal(size=3), rng.normal(size=3)
        q1, q2 = rng.normal(size=4), rng.normal(size=4)
        q1, q2 = q1 / np.linalg.norm(q1), q2 / np.linalg.norm(q2)
        want_p, want_q = pybullet.multiplyTransforms(pos.tolist(), q1.tolist(), local.tolist(), q2.tolist())
        got = _compose(pos, q1, [*local, *q2])
        assert np.allclose(got[:3], want_p, atol=1e-6)  # pybullet computes in float32
        q = np.array(got[3:])
        assert np.allclose(q, want_q, atol=1e-6) or np.allclose(-q, want_q, atol=1e-6), "the same rotation"


def test_scene_and_poses_follow_the_world(recording_sink):
    mission = Mission.model_validate({"arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 20.833333}}},
                                      "agv": {"sequence": "m_shaped"}})
    twin = build_twin(mission)
    sink = recording_sink()
    twin.sink = sink
    probe = PoseProbe.at_rate(twin.world.dt_ns)
    twin.hooks = (probe,)
    try:
        for _ in range(60):
            twin.tick()
        (scene,) = [e for e in sink.events if e.kind == "scene"]
        frames = scene.data["frames"]
        assert frames[:1] == ["parts/block1"] and "agv" in frames and "arm/panda_hand" in frames
        assert "arm" not in frames, "the arm's base is fixed: drawn in the world frame"
        poses = [(t, v) for topic, t, v in sink.values if topic == POSES]
        assert probe.every == 12 and [t for t, _ in poses] == [i * 12 * twin.world.dt_ns for i in range(6)]
        c = twin.world.client
        pos, orn = c.getBasePositionAndOrientation(twin.units[1].robot.body)
        assert np.allclose(poses[-1][1][frames.index("agv")], [*pos, *orn])
        table = next(e for e in scene.data["entities"] if e["id"] == "table")
        assert table["frame"] == "world" and table["shapes"][0]["size"] == [0.6, 0.8, 0.4]
        assert len(scene.data["agv_desired_path"]) > 10
    finally:
        twin.world.close()
