"""The transfer campaign: staged episodes of the three families in one world, their labels in
every problem, each episode staged as its family's generator stages it, the arm's skill phase
shared with the masker, determinism, and bad input."""

import numpy as np
import pytest
import yaml

from cell.campaign import LP1_ARM
from cell.robot_units import ArmUnit
from cell.seeds import Seeds
from cell.twin import SensorSlot, Twin
from common.errors import ConfigError
from common.streams import GRASP_EVENTS, JOINT_CMD, PHASE_EVENTS, WRENCH
from faults.place_scenarios import scenario as place_scenario
from faults.transfer_scenarios import LP2_LABELS, LP5_LABELS
from logs.sink import NullSink
from missions import datasets_lp1, family_place, family_transfer
from missions.cycle_episodes import BUILDERS, SCENARIO, Parts
from missions.lp_problems import FAMILY_PROBLEMS, PROBLEMS
from missions.runner import build_twin, load_mission, run_info, run_mission
from missions.schema import Mission
from missions.transfer_campaign import PHASES
from predictor.maskers import PassThrough
from robots.grasp_skill import DetectorConfig

LAYOUT = {
    "stations": [{"name": "s1", "xy": [0.55, -0.15]}, {"name": "s2", "xy": [0.55, 0.15]},
                 {"name": "s3", "xy": [0.85, 0.3]}],
    "parts": [{"name": "block1", "station": "s1"},
              {"name": "rod", "station": "s3", "size": [0.03, 0.03, 0.2], "mass": 0.36}],
}
SMALL = {
    "name": "small_transfer_campaign",
    "seed": 4,
    "max_duration_s": 20,
    "world": {"physics": {"rate_hz": 1000, "solver_iterations": 10}, "layout": LAYOUT},
    "transfer_campaign": {
        "approach": {"episodes": 1, "mix": {"obstruction": 1}},
        "transfer": {"episodes": 2, "mix": {"normal": 1, "part_left": 1}},
        "place": {"episodes": 2, "mix": {"obstruction": 1, "tool_collision": 1}},
    },
    "predictor": {"masker": "service", "mode": "mask", "learn": True},
}


def _small(**changes) -> Mission:
    return Mission.model_validate({**SMALL, **changes})


class PhaseRecorder:
    """A pass-through masker that keeps, in order, what it is shown: ``(stream, t_ns, data)`` of
    every ``plan`` call (the phase's data on ``arm/phase``, None for a command)."""

    def __init__(self) -> None:
        self.plans: list[tuple[str, int, dict | None]] = []

    def mask(self, stream, t_ns, value):
        return value, np.zeros(np.shape(value), dtype=bool)

    def take_events(self):
        return ()

    def plan(self, stream, t_ns, desired):
        self.plans.append((stream, t_ns, dict(desired) if stream == PHASE_EVENTS else None))

    def expect(self, stream, t_ns, expected, std):
        pass

    def feedback(self, topic, t_ns, truth):
        pass


def _run_recorded(mission: Mission, recording_sink, share: bool) -> tuple[PhaseRecorder, object, Twin]:
    sink = recording_sink()
    twin = build_twin(mission, sink=sink)
    twin.masker = PhaseRecorder()
    twin.share_desired = share
    try:
        twin.run_episode(run_info(mission, twin.world.dt_ns), round(mission.max_duration_s / twin.world.dt_s))
    finally:
        twin.world.close()
    return twin.masker, sink, twin


@pytest.fixture(scope="module")
def small(recording_sink):
    sink = recording_sink()
    summary = run_mission(_small(), sink=sink)
    return summary, sink


def _windows(sink) -> list:
    return [e for e in sink.events if e.topic == GRASP_EVENTS and e.kind == "window"]


def test_every_episode_is_an_event_with_its_family_problems_and_window(small):
    summary, sink = small
    assert summary.completed
    events = _windows(sink)
    assert [e.data["family"] for e in events] == ["approach", "transfer", "place", "transfer", "place"]
    for e in events:
        problems = PHASES[e.data["family"]][1]
        assert sorted(map(int, e.data["labels"])) == list(problems)
        for n, label in e.data["labels"].items():
            assert label in PROBLEMS[int(n)].classes
        assert np.asarray(e.data["window"]).shape == (15, 6)
        assert e.data["start_ns"] < e.t_ns
    approach = events[0].data
    assert approach["label"] == approach["labels"]["1"] == "obstruction" and approach["approach"] == 0
    assert all("label" not in e.data for e in events[1:]), "only LP1 outcomes carry the grasp tools' label"
    figures = summary.units["transfer_campaign"]
    assert figures["episodes"] == figures["planned"] == 5 and figures["windows"] == 5


def test_labels_agree_across_problems(small):
    _, sink = small
    for e in _windows(sink):
        labels, scenario = e.data["labels"], e.data["scenario"]
        if e.data["family"] == "place":
            assert {int(k): v for k, v in labels.items()} == place_scenario(scenario).labels
            assert (labels["4"] == "obstruction") == (labels["5"] == "bottom_obstruction")
        elif e.data["family"] == "transfer":
            if scenario == "normal":
                assert labels == {"2": "normal", "3": "ok", "5": "normal"}
            else:
                target, direction = scenario.split("_")
                assert labels["2"] == LP2_LABELS[direction] and labels["5"] == LP5_LABELS[target]
    place = [e.data["labels"] for e in _windows(sink) if e.data["scenario"] == "obstruction" and e.data["family"] == "place"]
    assert place == [{"4": "obstruction", "5": "bottom_obstruction"}]


def test_phase_events_mark_each_episode_and_reach_the_masker_in_order(recording_sink):
    masker, sink, _ = _run_recorded(_small(), recording_sink, share=True)
    phases = [e for e in sink.events if e.topic == PHASE_EVENTS]
    names = [e.data["phase"] for e in phases]
    assert names[0] == "approach" and names[-1] == "idle"
    assert [n for n in names if n != "idle"] == ["approach", "transfer", "place", "transfer", "place"]
    for e in phases:
        expected = [] if e.data["phase"] == "idle" else list(FAMILY_PROBLEMS.get(e.data["phase"], (1,)))
        assert e.data["problems"] == expected and e.source == "transfer_campaign"
    shared = [(t, data) for stream, t, data in masker.plans if stream == PHASE_EVENTS]
    assert shared == [(e.t_ns, e.data) for e in phases]
    # each window comes out while its family's phase is the last one shared
    current = None
    for e in sink.events:
        if e.topic == PHASE_EVENTS:
            current = e.data["phase"]
        elif e.topic == GRASP_EVENTS and e.kind == "window":
            assert current == e.data["family"]
    # a phase is heard before the first command planned in it
    commands = [t for stream, t, _ in masker.plans if stream == JOINT_CMD.name]
    order = [stream for stream, _, _ in masker.plans]
    assert commands and order[0] == PHASE_EVENTS


def test_no_phase_reaches_the_masker_when_sharing_is_off(recording_sink):
    masker, sink, _ = _run_recorded(_small(transfer_campaign={"approach": {"episodes": 1, "mix": {"normal": 1}},
                                                             "transfer": {"episodes": 0}, "place": {"episodes": 0}}),
                                    recording_sink, share=False)
    assert masker.plans == []
    assert [e.data["phase"] for e in sink.events if e.topic == PHASE_EVENTS] == ["approach", "idle"]


def test_same_mission_and_seed_give_the_same_digest(small):
    summary, _ = small
    again = run_mission(_small())
    assert again.digest == summary.digest
    other = run_mission(_small(seed=5))
    assert other.digest != summary.digest


def test_the_grasp_campaign_shares_approach_phases(recording_sink):
    mission = load_mission("missions/bundled/grasp_campaign.yaml")
    mission = mission.model_copy(update={"campaign": mission.campaign.model_copy(update={"approaches": 1})})
    masker, sink, _ = _run_recorded(mission, recording_sink, share=True)
    assert [d["phase"] for s, _, d in masker.plans if s == PHASE_EVENTS] == ["approach", "idle"]
    assert [e.data["labels"] for e in _windows(sink)] == [{"1": _windows(sink)[0].data["label"]}]


@pytest.mark.parametrize("section, where", [
    ({"place": {"episodes": 1, "mix": {"obstructoin": 1}}}, "transfer_campaign.place.mix: 'obstructoin'"),
    ({"transfer": {"episodes": -1}}, "transfer_campaign.transfer.episodes"),
    ({"approach": {"episodes": 0}, "transfer": {"episodes": 0}, "place": {"episodes": 0}}, "no episodes"),
    ({"cycles": 3}, "transfer_campaign.cycles"),
])
def test_a_malformed_section_names_the_key(tmp_path, section, where):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**SMALL, "transfer_campaign": section}))
    with pytest.raises(ConfigError) as err:
        load_mission(path)
    assert str(path) in str(err.value) and where in str(err.value)


def test_a_part_the_layout_lacks_names_the_key():
    mission = _small(transfer_campaign={**SMALL["transfer_campaign"], "carried": "bar"})
    with pytest.raises(ConfigError, match=r"transfer_campaign\.carried: no part 'bar' in the layout"):
        build_twin(mission)


def test_a_campaign_excludes_the_arm():
    with pytest.raises(ValueError, match="give arm or transfer_campaign, not both"):
        _small(arm={"parts": ["block1"]})


def _family_episode(family: str, name: str, params: dict, seed: int) -> tuple[np.ndarray, dict]:
    """The family generator's window and labels for ``params`` in a world seeded ``seed``."""
    if family == "approach":
        instance = datasets_lp1.run_episode(name, params, seed)
        return instance.window, {1: instance.label}
    if family == "transfer":
        staged = family_transfer.run_episode(name, params, seed)[0]
    else:
        staged = family_place.run_episode(name, params, seed)
    return staged.window, dict(staged.labels)


def _campaign_episode(family: str, name: str, params: dict, seed: int) -> tuple[np.ndarray, dict, bool]:
    """The campaign's episode of ``family`` staged from tick 0 in the family generator's world
    seeded ``seed``, by the campaign's builder, on an arm built as the campaign's unit builds it,
    its sensor drawn from the generator the family's unit draws its own from; run to its end.
    Returns its window, its labels and whether the rule detected a failure."""
    world = family_transfer.episode_world(seed) if family == "transfer" else datasets_lp1.episode_world(seed)
    with world:
        bodies = world.layout.parts
        part = next(iter(bodies.values()))
        size = world.config.layout.parts[0].size
        holder = {}

        def skill(arm):
            holder["episode"] = BUILDERS[family](world, arm, Parts(part, size, part, size), name, params, 0, 0.0,
                                                 DetectorConfig(), Seeds(seed).generator(WRENCH.name))
            return holder["episode"]

        unit = ArmUnit(world, LP1_ARM, skill, interpolate=True)
        episode = holder["episode"]
        unit.sensors = (SensorSlot(episode.sensor, unit.sensors[0].steps),)
        twin = Twin(world, (unit,), masker=PassThrough(), sink=NullSink(), hooks=(episode,))
        twin.run(episode.end_tick, until=lambda twin: episode.over(twin.world.tick))
        return episode.skill.window(), episode.labels(), episode.skill.detected_at is not None


@pytest.mark.parametrize("family, name, seed", [("approach", "collision", 4), ("transfer", "part_left", 5),
                                                ("place", "part_collision", 2)])
def test_a_campaign_episode_in_its_familys_world_is_the_familys_generators(family, name, seed):
    """Where the world allows it (the family's own, at its start), the campaign stages an episode
    as the family's generator does: the same window, sample for sample, and the same labels (of a
    staged failure that the rule detects)."""
    params = SCENARIO[family](name).draw(np.random.default_rng(seed))
    expected_window, expected_labels = _family_episode(family, name, params, seed)
    window, labels, detected = _campaign_episode(family, name, params, seed)
    assert detected and window is not None
    np.testing.assert_array_equal(window, expected_window)
    assert labels == expected_labels


def test_the_summary_and_the_logs_report_give_each_problems_verdicts_alike(tmp_path):
    """Per problem, the verdicts against the staged outcomes: the run summary's lines and the
    report's, from the log alone, are the same; a transfer's verdicts are LP2's, not LP1's."""
    from logs.reader import open_log
    from logs.report import write_report

    path = tmp_path / "small.mcap"
    summary = run_mission(_small(log={"sink": "mcap", "path": str(path)}))
    assert sorted(summary.grasps_by_problem) == [2, 3, 4, 5]
    assert summary.grasps["staged"] == 1 and summary.grasps_by_problem[5]["staged"] == 4
    assert set(summary.grasps["per_class"]) <= set(PROBLEMS[1].classes) | {"unclassified"}
    assert set(summary.grasps_by_problem[2]["per_class"]) <= set(PROBLEMS[2].classes)
    lines = [line for line in summary.lines() if line.startswith("verdicts LP")]
    report = write_report(open_log(path), tmp_path / "report")
    assert len(lines) == 4 and [m for m in report.metrics if m.startswith("verdicts LP")] == lines
    # the log replayed through the run's own service (`celltwin logs replay`): the recorded phases
    # reach it, so every window's verdict is its phase's problems' again, event for event
    from logs.replay import replay
    from missions.cli_logs import RECORDED, replay_service

    log = open_log(path)
    result = replay(log, replay_service(RECORDED, log)[0])
    assert result.phases >= 5 and result.events_recorded >= 3
    assert result.event_differences == [] and result.events_replayed == result.events_recorded
