"""logs.detection on plain arrays: failed, detectable and clean values from the fault events, the
figures per stream and per kind, the time to detect, the grasp verdicts against staged outcomes."""

import math

import numpy as np

from common.events import Event
from common.streams import FAULT_EVENTS, IR, WHEEL_CMD, WRENCH
from logs.detection import describe_grasps, grasp_figures, noise_and_span, stream_detection, watched_streams

MS = 1_000_000


def _start(t_ms, name, kind, stream, indices, occurrence=1):
    return {"t_ns": t_ms * MS, "kind": "fault_start", "source": name,
            "data": {"fault": kind, "stream": stream, "occurrence": occurrence, "indices": indices, "params": {}}}


def _end(t_ms, name, kind, stream, occurrence=1):
    return {"t_ns": t_ms * MS, "kind": "fault_end", "source": name,
            "data": {"fault": kind, "stream": stream, "occurrence": occurrence, "failed_values": 0}}


def _wheel(k=10):
    t = np.arange(k) * 25 * MS
    true = np.full((k, 2), 10.0)
    return t, true, true.copy(), np.zeros((k, 2), dtype=bool)


def test_a_nan_counts_as_detectable():
    t, true, observed, flags = _wheel()
    true[3, 0] = 0.0  # a stopped wheel: a missing value read as 0 would look healthy
    observed[3, 0] = np.nan  # a dropout's missing value on the wheel the fault targets
    events = [_start(75, "dropout:w", "dropout", WHEEL_CMD.name, [0]), _end(100, "dropout:w", "dropout", WHEEL_CMD.name)]
    d = stream_detection(WHEEL_CMD.name, t, true, observed, flags, events)
    assert d["detectable"] == 1 and d["flagged"] == 0 and d["recall"] == 0.0
    assert d["per_kind"] == {"dropout": {"detectable": 1, "flagged": 0, "recall": 0.0}}
    assert d["occurrences"] == 1 and d["missed_occurrences"] == 1 and d["median_ms_to_detect"] is None
    flags[3, 0] = True
    d = stream_detection(WHEEL_CMD.name, t, true, observed, flags, events)
    assert d["recall"] == 1.0 and d["median_ms_to_detect"] == 0.0 and d["missed_occurrences"] == 0


def test_span_clean_values_false_alarms_and_time_to_detect():
    t, true, observed, flags = _wheel()
    observed[2:6, 1] += 5.0  # a bias from 50 ms to the value at 150 ms, on the right wheel
    observed[2, 1] = true[2, 1]  # its first value happens to read true: failed, not detectable
    flags[4, 1] = True  # first flag 100 ms after the start
    flags[8, 0] = True  # a false alarm: nothing targets the left wheel
    events = [_start(50, "bias:w", "bias", WHEEL_CMD.name, [1]), _end(150, "bias:w", "bias", WHEEL_CMD.name)]
    d = stream_detection(WHEEL_CMD.name, t, true, observed, flags, events)
    assert d["detectable"] == 3 and d["flagged"] == 1 and math.isclose(d["recall"], 1 / 3)
    assert d["clean"] == 20 - 4 and d["false_alarms"] == 1 and math.isclose(d["false_alarm"], 1 / 16)
    assert d["median_ms_to_detect"] == 50.0  # 100 ms - 50 ms
    assert d["occurrences"] == 1 and d["missed_occurrences"] == 0


def test_open_occurrence_and_kind_of_the_latest_start():
    t, true, observed, flags = _wheel()
    observed[1:, :] = 99.0
    events = [_start(25, "stuck:w", "stuck", WHEEL_CMD.name, [0, 1]), _start(100, "gain:w", "gain", WHEEL_CMD.name, [0])]
    d = stream_detection(WHEEL_CMD.name, t, true, observed, flags, events)  # both still open at the end
    assert d["detectable"] == 18 and d["clean"] == 2
    assert d["per_kind"]["gain"]["detectable"] == 6 and d["per_kind"]["stuck"]["detectable"] == 12
    assert d["occurrences"] == 2 and d["missed_occurrences"] == 2


def test_noise_decides_detectable():
    k = 4
    t = np.arange(k) * 50 * MS
    true = np.full((k, 8), 100.0)
    observed = true.copy()
    observed[:, 2] += 3 * (3 + 0.02 * 100) - 0.5  # inside 3 noise deviations of the IR ring at 100 counts
    observed[:, 3] += 3 * (3 + 0.02 * 100) + 0.5  # outside
    events = [Event(FAULT_EVENTS, 0, "fault_start", "bias:ir", {"fault": "bias", "stream": IR.name, "occurrence": 1,
                                                                "indices": [2, 3]})]
    d = stream_detection(IR.name, t, true, observed, np.zeros((k, 8), dtype=bool), events)
    assert d["detectable"] == k and d["clean"] == k * 6
    noise, span = noise_and_span(WRENCH.name, np.zeros(6))
    assert np.all(noise > 0) and np.all(span == 8190)


def test_watched_streams():
    streams = [IR.name, WHEEL_CMD.name, WRENCH.name]
    assert watched_streams({"predictor": {"mode": "off", "masker": "service"}}, streams) == []
    assert watched_streams({"predictor": {"mode": "flag", "masker": "passthrough"}}, streams) == \
        [WRENCH.name, IR.name, WHEEL_CMD.name]
    assert watched_streams({"predictor": {"mode": "mask", "masker": "service", "params": {"streams": [IR.name]}}},
                           streams) == [IR.name]


def test_grasp_verdicts_against_staged_outcomes():
    def verdict(start_ms, label):
        return {"t_ns": (start_ms + 300) * MS, "kind": "grasp_verdict", "source": "predictor/service",
                "data": {"window_start_ns": start_ms * MS, "class": label}}

    def outcome(start_ms, t_ms, label):
        return {"t_ns": t_ms * MS, "kind": "window", "source": "campaign", "data": {"label": label, "start_ns": start_ms * MS}}

    verdicts = [verdict(100, "collision"), verdict(1500, "normal"), verdict(5000, "obstruction")]
    outcomes = [outcome(0, 1000, "collision"), outcome(1000, 2000, "obstruction"), outcome(2000, 3000, "normal")]
    g = grasp_figures(verdicts, outcomes)
    assert g["verdicts"] == 3 and g["staged"] == 3 and g["judged"] == 3
    assert g["per_class"] == {"collision": 1, "normal": 1, "obstruction": 1}
    assert g["confusion"] == {"collision": {"collision": 1}, "obstruction": {"normal": 1}, "normal": {"normal": 1}}
    assert math.isclose(g["accuracy"], 2 / 3)
    assert grasp_figures(verdicts, [])["accuracy"] is None


def test_grasp_verdicts_against_the_robots_own_outcomes():
    """Where nothing is staged, each approach's verdict is judged by what the robot knows of it:
    ``normal`` agrees with a grasp made, a failure class with one not made; an approach without a
    verdict reads ``normal``; a staged outcome is judged by its class alone."""
    def verdict(start_ms, label):
        return {"t_ns": (start_ms + 300) * MS, "kind": "grasp_verdict", "source": "predictor/service",
                "data": {"window_start_ns": start_ms * MS, "class": label}}

    def own(start_ms, t_ms, made):
        return {"t_ns": t_ms * MS, "kind": "outcome", "source": "arm",
                "data": {"index": 1, "part": "p", "start_ns": start_ms * MS, "made": made, "stopped": not made}}

    verdicts = [verdict(100, "normal"), verdict(1100, "collision"), verdict(2100, "normal"), verdict(4100, "obstruction")]
    outcomes = [own(0, 1000, True), own(1000, 2000, False), own(2000, 3000, False), own(3000, 4000, True),
                own(4000, 5000, False)]
    g = grasp_figures(verdicts, outcomes)
    assert g["staged"] == 0 and g["accuracy"] is None
    assert g["own"]["approaches"] == 5 and g["own"]["agree"] == 4 and math.isclose(g["own"]["agreement"], 0.8)
    assert g["own"]["confusion"] == {"made": {"normal": 2}, "not made": {"collision": 1, "normal": 1, "obstruction": 1}}
    assert "80.0% agree with the robot's own outcome of its 5 approaches" in describe_grasps(g)
    assert grasp_figures(verdicts, [])["own"]["approaches"] == 0
    assert "no staged outcomes" in describe_grasps(grasp_figures(verdicts, []))
