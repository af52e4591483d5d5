"""The skill phase the controller shares routes each wrench window to the classifiers of the UCI
problems it serves; without a phase a window is LP1's, as it always was."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import GRASP_EVENTS, IR, PHASE_EVENTS, WRENCH
from predictor.datasets import LP_CLASSES
from predictor.maskers import MASKERS
from predictor.service import PredictorService, ServiceError, ServiceModelError

PERIOD = round(WRENCH.period_ms * 1e6)
REST = np.array([-1.0, -1.0, 60.0, -3.0, -1.0, 0.0])


class Recording:
    """A classifier of one problem's classes that keeps every window it is given and always
    says the class ``says`` with probability 0.7."""

    def __init__(self, problem: int, says: str) -> None:
        self.classes = LP_CLASSES[f"lp{problem}.data"]
        self.says, self.windows = says, []

    def predict_proba(self, windows):
        self.windows.extend(windows)
        p = np.full((len(windows), len(self.classes)), 0.3 / (len(self.classes) - 1))
        p[:, self.classes.index(self.says)] = 0.7
        return p


def _service():
    service = PredictorService({"streams": [WRENCH.name]})
    says = {1: "collision", 2: "left_col", 3: "moved", 4: "obstruction", 5: "collision_in_tool"}
    recorders = {p: Recording(p, c) for p, c in says.items()}
    for p, r in recorders.items():
        service.set_classifier(r, problem=p)
    return service, recorders


def _push(service, t0: int) -> int:
    """Rest, then a push that stays: one window; returns the time after it."""
    t = t0
    for _ in range(5):
        service.observe(WRENCH.name, t, REST)
        t += PERIOD
    for k in range(15):
        service.observe(WRENCH.name, t, REST + [0.0, 0.0, -40.0 * (k + 1), 0.0, 0.0, 0.0])
        t += PERIOD
    for _ in range(12):  # settles: the monitor arms again
        service.observe(WRENCH.name, t, REST)
        t += PERIOD
    service.watcher(WRENCH.name).monitor.events  # the window is classified when its verdict is read
    return t


def _called(recorders) -> set[int]:
    called = {p for p, r in recorders.items() if r.windows}
    for r in recorders.values():
        r.windows.clear()
    return called


def test_a_phase_routes_the_next_window_to_its_problems_classifiers():
    service, recorders = _service()
    t = _push(service, 0)
    assert _called(recorders) == {1}  # no phase: LP1 alone, as before
    for phase, problems in (("transfer", [2, 3, 5]), ("place", [4, 5]), ("approach", [1])):
        service.plan(PHASE_EVENTS, t, {"phase": phase, "problems": problems})
        t = _push(service, t)
        assert _called(recorders) == set(problems), phase
    verdicts = [e.data for e in service.take_events()]
    assert [v["phase"] for v in verdicts] == [None, "transfer", "place", "approach"]
    assert [v["problem"] for v in verdicts] == [1, 2, 4, 1]


def test_an_idle_phase_opens_no_window_and_the_next_approach_does():
    """The robot's rule watches its approaches, not its transit: a push while the arm is idle
    (its own load in a fast move, a knock between approaches) is no grasp window."""
    service, recorders = _service()
    service.plan(PHASE_EVENTS, 0, {"phase": "idle", "problems": []})
    t = _push(service, 0)
    assert service.take_events() == [] and _called(recorders) == set()
    service.plan(PHASE_EVENTS, t, {"phase": "approach", "problems": [1]})
    _push(service, t)
    (event,) = service.take_events()
    assert event.data["phase"] == "approach" and _called(recorders) == {1}


def test_each_verdict_names_its_problems_with_class_and_probabilities():
    service, recorders = _service()
    t = _push(service, 0)
    service.plan(PHASE_EVENTS, t, {"phase": "transfer", "problems": [2, 3, 5]})
    _push(service, t)
    lp1, transfer = (e.data for e in service.take_events())
    # without a phase: LP1's fields at the top level, as every reader of LP1 verdicts reads them
    assert lp1["class"] == "collision" and lp1["probabilities"]["collision"] == pytest.approx(0.7)
    assert [v["problem"] for v in lp1["verdicts"]] == [1]
    assert [(v["problem"], v["class"]) for v in transfer["verdicts"]] == [(2, "left_col"), (3, "moved"),
                                                                          (5, "collision_in_tool")]
    for v in transfer["verdicts"]:
        assert set(v["probabilities"]) == set(LP_CLASSES[f"lp{v['problem']}.data"])
        assert sum(v["probabilities"].values()) == pytest.approx(1.0)
    assert (transfer["problem"], transfer["class"]) == (2, "left_col")
    # the window each classifier saw is the same 15 samples
    assert np.array_equal(recorders[2].windows[0], recorders[5].windows[0])


def test_a_window_keeps_the_phase_it_opened_in():
    service, recorders = _service()
    service.plan(PHASE_EVENTS, 0, {"phase": "place", "problems": [4, 5]})
    t = 0
    for _ in range(5):
        service.observe(WRENCH.name, t, REST)
        t += PERIOD
    for k in range(15):
        if k == 5:
            service.plan(PHASE_EVENTS, t, {"phase": "idle", "problems": []})
        service.observe(WRENCH.name, t, REST + [0.0, 0.0, -40.0 * (k + 1), 0.0, 0.0, 0.0])
        t += PERIOD
    (event,) = service.take_events()
    assert event.data["phase"] == "place" and _called(recorders) == {4, 5}


def test_outcomes_labelled_per_problem_give_each_problems_accuracy():
    service, _ = _service()
    service.plan(PHASE_EVENTS, 0, {"phase": "transfer", "problems": [2, 3, 5]})
    t = _push(service, 0)
    service.feedback(GRASP_EVENTS, t, {"labels": {2: "left_col", 3: "lost", 5: "collision_in_tool"}, "start_ns": 0})
    # the next transfer opened no window: read as nothing wrong, right for a normal transfer
    service.feedback(GRASP_EVENTS, t + 10**9, {"labels": {"2": "normal", "3": "ok", "5": "normal"},
                                              "start_ns": t + 1})
    report = service.report()
    assert "grasp" not in report  # no LP1 outcome
    assert report["grasp_lp2"] == {"outcomes": 2, "windows": 1, "accuracy": 1.0,
                                   "recall": {"left_col": 1.0, "normal": 1.0}}
    assert report["grasp_lp3"]["accuracy"] == 0.5 and report["grasp_lp3"]["recall"] == {"lost": 0.0, "ok": 1.0}
    assert report["grasp_lp5"]["accuracy"] == 1.0
    # an LP1 outcome keeps its own entry, as before
    service.plan(PHASE_EVENTS, t + 2 * 10**9, {"phase": "approach", "problems": [1]})
    t2 = _push(service, t + 2 * 10**9)
    service.feedback(GRASP_EVENTS, t2, {"label": "collision", "start_ns": t + 2 * 10**9})
    assert service.report()["grasp"] == {"windows": 1, "accuracy": 1.0}


@pytest.mark.parametrize("data, where", [({"phase": "flying", "problems": []}, "phase 'flying'"),
                                         ({"phase": "transfer", "problems": [2, 9]}, "problems: 9"),
                                         ([2, 3], "got list")])
def test_a_bad_phase_is_an_error_naming_the_topic(data, where):
    service, _ = _service()
    with pytest.raises(ServiceError, match=f"^{PHASE_EVENTS}: .*{where}"):
        service.plan(PHASE_EVENTS, 0, data)


def test_a_service_without_the_wrench_ignores_the_phase():
    service = PredictorService({"streams": [IR.name]})
    service.plan(PHASE_EVENTS, 0, {"phase": "transfer", "problems": [2, 3, 5]})
    with pytest.raises(ServiceError, match="not registered"):
        service.plan(WRENCH.name, 0, REST)  # a stream's plan still checks the stream


def _model(path, classes, extra):
    from predictor.modelio import save_model
    from predictor.window.trees import FeatureForestClassifier, TreeSettings

    rng = np.random.default_rng(0)
    x = rng.integers(-50, 50, size=(3 * len(classes), 15, 6))
    y = np.arange(len(x)) % len(classes)
    model = FeatureForestClassifier(TreeSettings(n_trees=3), seed=0).fit(x, y, classes)
    return save_model(path, model, extra=extra)


def test_a_model_file_of_another_problem_is_refused_naming_the_file(tmp_path):
    lp4 = _model(tmp_path / "place.npz", LP_CLASSES["lp4.data"], {"problem": 4})
    with pytest.raises(ServiceModelError, match=r"problem_models\.2: .*place\.npz: problem 4's window classifier"):
        MASKERS["service"]({"model": None, "problem_models": {2: str(lp4)}})
    # LP4's classes are all LP1's too: its metadata's problem is what refuses it as LP1's
    with pytest.raises(ServiceModelError, match=r"^predictor\.params\.grasp_model: .*place\.npz: problem 4's"):
        MASKERS["service"]({"model": None, "grasp_model": str(lp4)})
    # its classes alone tell an LP1 classifier (no problem in its metadata) from an LP3 one
    lp1 = _model(tmp_path / "grasp.npz", LP_CLASSES["lp1.data"], {"training_data": "mine"})
    with pytest.raises(ServiceModelError, match=r"problem_models\.3: .*grasp\.npz: another problem's"):
        MASKERS["service"]({"model": None, "problem_models": {3: str(lp1)}})
    # and the right problem's file is taken, read when a phase names it
    lp5 = _model(tmp_path / "motion.npz", LP_CLASSES["lp5.data"], {"problem": 5})
    service = MASKERS["service"]({"model": None, "problem_models": {2: None, 3: None, 4: None, 5: str(lp5)}})
    service.plan(PHASE_EVENTS, 0, {"phase": "place", "problems": [4, 5]})
    t = _push(service, 0)
    verdicts = service.take_events()[-1].data["verdicts"]
    assert [(v["problem"], v["class"] is None) for v in verdicts] == [(4, True), (5, False)]
    assert t > 0


def test_the_default_problem_models_are_read_when_a_phase_first_names_them(tmp_path, monkeypatch):
    import predictor.service.store as store

    missing = {**store.DEFAULT_PROBLEM_MODELS, 2: tmp_path / "lp2_missing.npz"}
    monkeypatch.setattr(store, "DEFAULT_PROBLEM_MODELS", missing)
    service = MASKERS["service"]({"model": None})  # nothing of problem 2 read yet
    _push(service, 0)
    service.plan(PHASE_EVENTS, 10**9, {"phase": "place", "problems": [4, 5]})
    with pytest.raises(ServiceModelError, match=r"problem_models\.2: .*lp2_missing\.npz: no such model file"):
        service.plan(PHASE_EVENTS, 2 * 10**9, {"phase": "transfer", "problems": [2, 3, 5]})


def test_in_the_loop_each_window_is_classified_for_its_phases_problems():
    """A small transfer campaign (the arm's phase shared by the Twin): every window's verdict is
    for the problems of the phase its episode ran in, and each outcome is paired per problem (a
    second approach after the place: the service's own onset can come after the robot's, and
    the run would end before the place's window is full)."""
    from missions.evaluation.loop import StageRecorder, evaluate
    from missions.schema import Mission

    mission = Mission.model_validate({
        "name": "small_lp_campaign", "seed": 4, "max_duration_s": 20,
        "world": {"physics": {"rate_hz": 1000, "solver_iterations": 10}, "layout": {
            "stations": [{"name": "s1", "xy": [0.55, -0.15]}, {"name": "s2", "xy": [0.55, 0.15]},
                         {"name": "s3", "xy": [0.85, 0.3]}],
            "parts": [{"name": "block1", "station": "s1"},
                      {"name": "rod", "station": "s3", "size": [0.03, 0.03, 0.2], "mass": 0.36}]}},
        "transfer_campaign": {"approach": {"episodes": 2, "mix": {"obstruction": 1, "normal": 1}},
                              "transfer": {"episodes": 1, "mix": {"part_left": 1}},
                              "place": {"episodes": 1, "mix": {"obstruction": 1}}},
        "predictor": {"masker": "service", "mode": "mask", "learn": True}})
    service = PredictorService()
    says = {1: "obstruction", 2: "left_col", 3: "moved", 4: "obstruction", 5: "bottom_obstruction"}
    for p, c in says.items():
        service.set_classifier(Recording(p, c), problem=p)
    recorder = StageRecorder(())
    evaluate(mission, mode="mask", service=service, sink=recorder)
    phases = {"approach": [1], "transfer": [2, 3, 5], "place": [4, 5]}
    verdicts = [e.data for e in recorder.events if e.kind == "grasp_verdict"]
    assert {v["phase"] for v in verdicts} == set(phases)
    for v in verdicts:
        assert [x["problem"] for x in v["verdicts"]] == phases[v["phase"]]
    pairing = service.watcher(WRENCH.name).pairing
    assert sorted(pairing.by_problem) == [1, 2, 3, 4, 5]
    assert pairing.by_problem[2] == [("left_col", "left_col")]
    assert pairing.by_problem[4] == [("obstruction", "obstruction")]
    assert [p for p, _ in pairing.by_problem[5]] == ["bottom_obstruction"] * 2  # the transfer's and the place's


def test_a_reading_the_watcher_replaced_takes_no_part_in_the_monitors_baseline():
    """The arm put at a new start makes the load jump; a watcher that replaces the first reading
    after it with the old level must not pull the new baseline towards it, or a healthy reading
    later opens a window (a grasp read early, before its contact)."""
    from predictor.service.grasp_monitor import GraspMonitor
    from predictor.service.settings import ServiceSettings

    def windows(replaced: bool) -> int:
        monitor = GraspMonitor(WRENCH, ServiceSettings())
        monitor.share(PHASE_EVENTS, 0, {"phase": "approach", "problems": [1]})
        new = REST + [0.0, 0.0, 30.0, 0.0, 0.0, 0.0]
        guess = REST  # the level before the jump, as the watcher's replacement
        t = 0
        for k, value in enumerate([new, new, guess, new, new, new]):
            monitor.observe(t, value, monitor.nothing, replaced=replaced and k == 2)
            t += PERIOD
        for _ in range(20):
            monitor.observe(t, new + [0.0, 0.0, 14.0, 0.0, 0.0, 0.0], monitor.nothing)  # healthy: within 20 counts
            t += PERIOD
        return monitor.verdicts + (monitor.collecting is not None)

    assert windows(replaced=True) == 0
    assert windows(replaced=False) == 1  # the same readings, the guess taken as one: a false onset
