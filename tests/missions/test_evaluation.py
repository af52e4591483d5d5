"""missions.evaluation on small constructed episodes (scoring, pooling, the masker wrapper) and
the episode builders' masker and sink."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import ENCODERS, IR, JOINT_CMD, STAGES, WHEEL_CMD, WRENCH, stream as catalogue_stream
from faults.grasp_scenarios import scenario
from faults.registry import fault_kinds
from logs.sink import RunInfo
from missions import datasets_agv, datasets_lp1
from missions.evaluation import TimedMasker, pool, score_stream, service_of, with_changes
from missions.files import bundled
from missions.runner import load_mission
from predictor.maskers import FlagOnly, PassThrough
from predictor.service import PredictorService


def _wheel_episode():
    """Six wheel commands (two wheels, speed units): what was sent, what was failed, what a
    detector flagged, with a known count of each case."""
    true = np.zeros((6, 2))
    observed = true.copy()
    failed = np.zeros((6, 2), dtype=bool)
    kind = np.full((6, 2), -1)
    stuck, spike = fault_kinds().index("stuck"), fault_kinds().index("spike")
    for (i, j), error, code in (((0, 0), 40.0, spike), ((1, 1), 40.0, spike), ((2, 0), 30.0, stuck),
                                ((3, 1), 0.0, stuck)):  # stuck at the healthy value: undetectable
        observed[i, j] += error
        failed[i, j], kind[i, j] = True, code
    flags = np.zeros((6, 2), dtype=bool)
    flags[0, 0] = flags[2, 0] = True  # two of the three detectable failed values
    flags[3, 1] = True  # the undetectable one
    flags[4, 0] = flags[4, 1] = flags[5, 1] = True  # three false alarms on two readings
    return true, observed, flags, failed, kind


def test_a_stream_is_scored_against_its_known_flags():
    d = score_stream(WHEEL_CMD.name, *_wheel_episode())
    assert (d["values"], d["failed"], d["detectable"], d["undetectable"], d["undetectable_flagged"]) == (12, 4, 3, 1, 1)
    assert d["recall"] == pytest.approx(2 / 3)
    assert d["precision"] == pytest.approx(3 / 6)
    assert d["false_alarm"] == pytest.approx(3 / 8)
    assert d["false_alarm_per_reading"] == pytest.approx(2 / 6)
    assert d["per_fault"]["spike"]["recall"] == pytest.approx(1 / 2) and d["per_fault"]["spike"]["detectable"] == 2
    assert d["per_fault"]["stuck"]["recall"] == 1.0 and d["per_fault"]["stuck"]["undetectable_flagged"] == 1


def test_runs_are_pooled_from_their_counts_not_their_rates():
    a = {"wheel": score_stream(WHEEL_CMD.name, *_wheel_episode())}
    true, observed, flags, failed, kind = _wheel_episode()
    flags[:] = failed  # a perfect detector on the same episode
    b = {"wheel": score_stream(WHEEL_CMD.name, true, observed, flags, failed, kind)}
    p = pool([a, b], "wheel")
    assert p["detectable"] == 6 and p["recall"] == pytest.approx(5 / 6)
    assert p["false_alarm"] == pytest.approx(3 / 16) and p["false_alarm_per_reading"] == pytest.approx(2 / 12)
    assert p["per_fault"]["spike"] == {"recall": pytest.approx(3 / 4), "detectable": 4}
    assert "world" not in p and p["noise_free_recall"] is None


def test_a_mission_is_changed_by_dotted_keys_and_validated_again():
    base = load_mission(bundled("service_wheel"))
    m = with_changes(base, 7, **{"agv.sequence": "labyrinth", "predictor.learn": False})
    assert (m.seed, m.agv.sequence, m.predictor.learn) == (7, "labyrinth", False)
    assert with_changes(base).model_dump() == base.model_dump()
    with pytest.raises(Exception):
        with_changes(base, **{"predictor.mode": "sometimes"})


def test_the_timed_masker_masks_as_the_service_does_and_times_its_streams_only():
    timed_service, plain = PredictorService({"streams": [WHEEL_CMD.name]}), PredictorService({"streams": [WHEEL_CMD.name]})
    times: dict[str, list[int]] = {}
    timed = TimedMasker(timed_service, times)
    assert service_of(FlagOnly(timed)) is timed_service and service_of(PassThrough()) is None
    for k, value in enumerate(([10.0, 12.0], [10.0, 12.0], [10.0, 90.0], [np.nan, 12.0], [11.0, 12.0])):
        value = np.array(value)
        (masked, flags), (want, want_flags) = timed.mask(WHEEL_CMD.name, k * 50_000_000, value), \
            plain.mask(WHEEL_CMD.name, k * 50_000_000, value)
        assert np.array_equal(masked, want) and np.array_equal(flags, want_flags), k
    assert np.array_equal(*(m.mask(ENCODERS.name, 0, np.array([1.0, 2.0]))[0] for m in (timed, plain)))
    assert list(times) == [WHEEL_CMD.name] and len(times[WHEEL_CMD.name]) == 5  # not the service's: not timed


class Recording(PassThrough):
    """The pass-through masker, keeping the streams it masks and the desired commands it is shown."""

    def __init__(self) -> None:
        super().__init__()
        self.streams: set[str] = set()

    def mask(self, stream, t_ns, value):
        self.streams.add(stream)
        return super().mask(stream, t_ns, value)


class Sink:
    """A sink keeping the topics written, the events, and its lifecycle."""

    def __init__(self) -> None:
        self.topics: set[str] = set()
        self.calls: list[str] = []
        self.events = 0

    def open(self, run: RunInfo) -> None:
        self.calls.append("open")

    def write(self, topic, t_ns, value) -> None:
        self.topics.add(topic)

    def event(self, event) -> None:
        self.events += 1

    def close(self, status: str) -> None:
        self.calls.append(f"close {status}")


def _stages(*streams: str) -> set[str]:
    return {catalogue_stream(s).topic(stage) for s in streams for stage in STAGES}


def test_an_lp1_episode_shows_its_masker_and_sink_every_stream_and_gives_the_same_window():
    params = scenario("obstruction").draw(np.random.default_rng(3))
    masker, sink = Recording(), Sink()
    seen = datasets_lp1.run_episode("obstruction", params, 3, masker=masker, sink=sink)
    alone = datasets_lp1.run_episode("obstruction", params, 3)
    assert masker.streams == {WRENCH.name, JOINT_CMD.name}
    assert _stages(WRENCH.name, JOINT_CMD.name) <= sink.topics
    assert sink.calls == ["open", "close completed"] and sink.events >= 2  # the run's start and end at least
    assert np.array_equal(seen.window, alone.window) and seen.ticks == alone.ticks


def test_an_instance_makes_a_fresh_masker_and_sink_for_every_draw():
    task = datasets_lp1.plan_tasks(88, 1)[21]  # a collision whose first draw glances off: drawn twice
    made: list[Recording] = []

    def masker():
        made.append(Recording())
        return made[-1]

    instance = datasets_lp1.run_instance(task, masker=masker, sink=Sink)
    assert instance.params["attempt"] == 1.0 and len(made) == 2 and made[0] is not made[1]
    assert all(m.streams == {WRENCH.name, JOINT_CMD.name} for m in made)


@pytest.mark.parametrize("episode, stream", [(datasets_agv.ir_episode, IR.name),
                                             (datasets_agv.wheel_episode, WHEEL_CMD.name)])
def test_an_agv_episode_shows_its_masker_and_sink_every_stream_and_gives_the_same_arrays(episode, stream):
    task = datasets_agv.EpisodeTask(0, 5, "ir" if stream == IR.name else "wheel")
    masker, sink = Recording(), Sink()
    seen = episode(task, masker=masker, sink=sink)
    alone = episode(task)
    assert masker.streams == {IR.name, ENCODERS.name, WHEEL_CMD.name}
    assert _stages(IR.name, ENCODERS.name, WHEEL_CMD.name) <= sink.topics
    assert sink.calls[0] == "open" and sink.calls[-1].startswith("close")
    for key, value in alone.items():
        if isinstance(value, np.ndarray):
            assert np.array_equal(seen[key], value, equal_nan=value.dtype.kind == "f"), key
        else:
            assert seen[key] == value, key


class Obstruction:
    """A grasp classifier that reads every window as an obstruction."""

    classes = ("normal", "collision", "fr_collision", "obstruction")

    def predict_proba(self, windows):
        return np.tile([0.1, 0.1, 0.1, 0.7], (len(windows), 1))


def test_the_staged_episodes_run_again_with_the_service_as_their_masker():
    from missions.evaluation.grasps import grasp_loop

    r = grasp_loop(Obstruction(), 3, 0)
    assert len(r["true"]) == 3 and set(r["true"]) > {"normal"}
    assert r["pred"] == ["normal" if t == "normal" else "obstruction" for t in r["true"]]
    assert r["agree"] == [True] * 3 and r["onset_agreement"] == 1.0


def test_a_campaigns_approaches_are_paired_with_the_robots_own_confirmation():
    from missions.evaluation.grasps import grasp_campaign

    r = grasp_campaign(load_mission(bundled("grasp_campaign")), Obstruction(), (71,), 4)
    assert r["true"] == ["normal", "obstruction", "fr_collision", "collision"] and r["seeds"] == [71]
    # every approach has its verdict: the normal one and the last (no onset) their windows closed at their ends
    assert r["pred"] == ["obstruction"] * 4 and r["verdicts"] == 4
    # the last collision did not happen (the robot's rule saw nothing)
    assert r["matched"] == [True, True, True, False]


def test_a_twin_class_outside_the_real_spread_is_told():
    from missions.evaluation.lp1 import compare_classes
    from predictor.datasets import LPDataset

    rng = np.random.default_rng(1)

    def obstructions(drop: float) -> LPDataset:
        w = rng.normal(0, 2, (20, 15, 6)) + [-1, -1, 62, -3, -1, 0]
        w[:, :, 2] -= np.arange(15) * drop * rng.uniform(0.9, 1.1, (20, 1))
        return LPDataset(np.round(w).astype(np.int64), ("obstruction",) * 20)

    real = obstructions(10.0)
    alike, unlike = (compare_classes(real, twin) for twin in (obstructions(10.0), obstructions(20.0)))
    by_label = {c.label: c for c in alike}
    assert by_label["normal"].real is None and by_label["normal"].inside == {}
    assert by_label["obstruction"].n_real == by_label["obstruction"].n_twin == 20
    assert by_label["obstruction"].inside["peak_f"] and by_label["obstruction"].inside["t_peak"]
    far = next(c for c in unlike if c.label == "obstruction")
    assert not far.inside["peak_f"] and far.inside["t_peak"]  # twice as deep, peaking as late
