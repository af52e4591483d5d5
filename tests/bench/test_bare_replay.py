"""The bare-stepping baselines of the benchmarks: a twin run's pybullet calls recorded by tick
and made again in the same scene built afresh reproduce its physics bit for bit."""

from __future__ import annotations

import numpy as np

import lp1_generation
from cell.world import World
from experiments import RecordingClient, Replay
from missions import datasets_lp1 as lp1
from missions.files import bundled
from missions.runner import build_twin, load_mission


def test_a_mission_replayed_from_its_motor_calls_ends_in_the_same_state():
    mission = load_mission(bundled("default"))
    world = World(mission.world, seed=mission.seed)
    recorder = world.client = RecordingClient(world.client, world)
    twin = build_twin(mission, world=world)
    for _ in range(600):
        twin.tick()
    twin_hash = world.state_hash()
    world.close()
    assert recorder.calls, "the units sent no motor call"

    bare = build_twin(mission).world
    Replay(bare, dict(recorder.calls)).run(600)
    assert bare.state_hash() == twin_hash
    bare.close()

    idle = build_twin(mission).world
    Replay(idle, {}).run(600)
    assert idle.state_hash() != twin_hash
    idle.close()


def test_lp1_episodes_replayed_bare_end_in_the_episodes_state():
    """The first 8 instances at seed 0: every scenario, a collision's box launched and held
    afloat, a brittle plate broken."""
    made = set()
    tasks = lp1.plan_tasks(88, 0)[:8]
    assert {task.scenario for task in tasks} == set(lp1.DEFAULT_MIX)
    for task in tasks:
        params, world_seed = lp1_generation.instance_draws(task, 1)[0]
        episode = lp1.run_episode(task.scenario, params, world_seed)
        recorded = lp1_generation.recorded_episode(task.scenario, params, world_seed)
        assert recorded["ticks"] == episode.ticks and np.array_equal(recorded["window"], episode.window), task
        made |= {name for batch in recorded["calls"].values() for name, _, _ in batch}
        bare = lp1_generation.bare_episode(task.scenario, params, world_seed, recorded["ticks"], recorded["calls"])
        assert bare["hash"] == recorded["hash"], task
        assert np.array_equal(bare["state"], recorded["state"]), task
    assert {"setJointMotorControlArray", "setJointMotorControl2", "createMultiBody", "applyExternalForce",
            "removeBody"} <= made
