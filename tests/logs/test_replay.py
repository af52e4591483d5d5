"""celltwin logs replay: a log recorded with the predictor service, replayed through the same
service, agrees everywhere; another model, a pass-through masker or unplanned commands differ,
and the differences are listed; bad input is one located line and exit 2."""

import csv
from pathlib import Path

import numpy as np
import pytest

from common.events import Event
from common.streams import IR, PREDICTOR_EVENTS, WHEEL_CMD, WRENCH
from logs.mcap_sink import McapSink
from logs.reader import LogError, open_log
from logs.replay import recorded_predictor, replay
from logs.sink import RunInfo
from missions.cli_logs import RECORDED, replay_service
from missions.runner import build_twin, load_mission, run_mission
from missions.schema import Mission
from predictor.maskers import PassThrough
from predictor.service import PredictorService, ServiceSettings, save_service

BUNDLED = Path(__file__).resolve().parents[2] / "missions" / "bundled"


def _record(path: Path, seconds: float, **predictor) -> Path:
    """``seconds`` of the bundled IR mission (IR and wheel-command faults), the service masking
    without learning (and the ``predictor`` settings given), logged at ``path``."""
    mission = load_mission(BUNDLED / "service_ir.yaml")
    mission = mission.model_copy(update={
        "max_duration_s": seconds,
        "predictor": mission.predictor.model_copy(update={"learn": False, **predictor}),
        "log": mission.log.model_copy(update={"sink": "mcap", "path": str(path)}),
    })
    run_mission(mission)
    return path


@pytest.fixture(scope="module")
def service_log(tmp_path_factory) -> Path:
    return _record(tmp_path_factory.mktemp("replay") / "service_ir.mcap", 3.0)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_same_service_agrees_with_every_recorded_flag(service_log, tmp_path, celltwin):
    code, out, err = celltwin("logs", "replay", service_log, "--model", "service",
                            "--out", tmp_path / "d.csv")
    assert code == 0, err
    assert "flag agreement: 100.00%" in out
    assert "recorded     masker service, mode mask" in out and "learning feedback" not in out
    result = replay(open_log(service_log), PredictorService())
    ir, cmd = result.streams[IR.name], result.streams[WHEEL_CMD.name]
    assert ir.recorded > 0 and cmd.recorded > 0, "the faults must have been flagged for the test to mean anything"
    assert (ir.replayed, cmd.replayed) == (ir.recorded, cmd.recorded)
    assert cmd.planned == cmd.values > 0
    assert result.differences == [] and _rows(tmp_path / "d.csv") == []


def test_by_default_the_run_is_replayed_through_its_own_service(service_log, celltwin):
    """No ``--model``: the masker the run started with (its mission's params, the shipped default
    model, the service seed derived from the mission's seed), which agrees with every flag."""
    code, out, err = celltwin("logs", "replay", service_log)
    assert code == 0, err
    assert "replayed     the run's own: masker service, params {" in out and "'seed': " in out
    assert "flag agreement: 100.00%" in out
    log = open_log(service_log)
    twin = build_twin(Mission.model_validate(log.mission()))
    try:
        assert replay_service(RECORDED, log)[0].settings.seed == twin.masker.settings.seed
    finally:
        twin.world.close()


def test_values_come_in_the_twins_order_with_each_desired_command_just_before_its_value(service_log, recording_masker):
    masker = recording_masker()
    replay(open_log(service_log), masker)
    calls = masker.calls
    assert [t for _, _, t in calls] == sorted(t for _, _, t in calls), "log-time order"
    plans = [i for i, c in enumerate(calls) if c[0] == "plan"]
    assert plans and all(calls[i + 1] == ("mask", *calls[i][1:]) for i in plans)
    assert {calls[i][1] for i in plans} == {WHEEL_CMD.name}
    # the localised AGV's expected IR readings were recorded: each goes to the masker just before its reading
    expects = [i for i, c in enumerate(calls) if c[0] == "expect"]
    assert expects and all(calls[i + 1] == ("mask", IR.name, calls[i][2]) for i in expects)
    at = {}
    for what, stream, t in calls:
        at.setdefault(t, []).append(stream)
    mixed = [streams for streams in at.values() if IR.name in streams and WHEEL_CMD.name in streams]
    assert mixed and all(s.index(IR.name) < s.index(WHEEL_CMD.name) for s in mixed), \
        "at one time, the readings after the step before the commands of the next one"


def test_a_run_that_did_not_share_its_desired_commands_is_replayed_without_them(tmp_path, celltwin):
    log = _record(tmp_path / "unshared.mcap", 1.5, share_desired=False)
    code, out, err = celltwin("logs", "replay", log, "--model", "service")
    assert code == 0, err
    assert "desired commands not shared" in out and "flag agreement: 100.00%" in out
    # handed the desired commands, the replay plans every one (on this run the blind wheel watcher
    # flags what the desired command does, so the flags need not differ)
    wheel = replay(open_log(log), PredictorService(), share_desired=True).streams[WHEEL_CMD.name]
    assert wheel.planned == wheel.values > 0


def test_a_pass_through_misses_every_recorded_flag(service_log):
    log = open_log(service_log)
    result = replay(log, PassThrough())
    flagged = sum(s.recorded for s in result.streams.values())
    assert len(result.differences) == flagged > 0
    assert all(d.recorded and not d.replayed for d in result.differences)
    assert result.agreement < 1.0
    text = "\n".join(result.lines())
    d = result.differences[0]
    assert f"  {d.stream}  {d.t_ns * 1e-9:.3f} s  {d.element}  flagged  not flagged" in text
    times, flags = log.stream(f"{d.stream}/flags")
    channel = list(IR.channels if d.stream == IR.name else WHEEL_CMD.channels).index(d.element)
    assert flags[list(times).index(d.t_ns), channel], "a listed difference is a recorded flag"


def test_without_the_desired_commands_the_service_flags_commands_otherwise(service_log):
    result = replay(open_log(service_log), PredictorService(), share_desired=False)
    assert result.streams[WHEEL_CMD.name].differing_values > 0
    assert result.streams[WHEEL_CMD.name].planned == 0
    assert result.streams[IR.name].differing_values == 0


def test_a_model_with_other_settings_lists_its_differences(service_log, tmp_path, celltwin):
    model = save_service(PredictorService(ServiceSettings(command_tolerance=200.0)), tmp_path / "loose.npz")
    code, out, err = celltwin("logs", "replay", service_log, "--model", model,
                            "--out", tmp_path / "d.csv")
    assert code == 0, err
    rows = _rows(tmp_path / "d.csv")
    cmd = replay(open_log(service_log), PredictorService()).streams[WHEEL_CMD.name]
    assert len(rows) == cmd.recorded > 0, "a tolerance above any wheel speed flags no command"
    assert {(r["stream"], r["recorded"], r["replayed"]) for r in rows} == {(WHEEL_CMD.name, "1", "0")}
    share = 100 * (1 - len({r["t_ns"] for r in rows}) / sum(
        s.values for s in replay(open_log(service_log), PassThrough()).streams.values()))
    assert f"flag agreement: {share:.2f}%" in out and "first differences" in out
    assert f"written      {tmp_path / 'd.csv'} ({len(rows)} differences)" in out


class _Verdicts:
    """A masker that flags nothing and gives one grasp verdict per wrench value at given times."""

    def __init__(self, verdicts):
        self.verdicts, self.events = dict(verdicts), []

    def mask(self, stream, t_ns, value):
        if stream == WRENCH.name and t_ns in self.verdicts:
            self.events.append(Event(PREDICTOR_EVENTS, t_ns, "grasp_verdict", "predictor/service",
                                     {"class": self.verdicts[t_ns], "p": 0.25}))
        return value, np.zeros(value.shape, dtype=bool)

    def plan(self, stream, t_ns, desired):
        pass

    def expect(self, stream, t_ns, expected, std):
        pass

    def take_events(self):
        out, self.events = self.events, []
        return out


def _event_log(path, verdicts):
    sink = McapSink(path)
    sink.open(RunInfo("verdicts", 0, 1_000_000))
    for i in range(10):
        t = (i + 1) * 21_000_000
        sink.write(WRENCH.topic("observed"), t, np.full(6, 10.0 * i))
        sink.write(WRENCH.topic("flags"), t, np.zeros(6, dtype=bool))
    for t, label in verdicts.items():
        sink.event(Event(PREDICTOR_EVENTS, t, "grasp_verdict", "predictor/service", {"class": label, "p": 0.25}))
    sink.close("completed")
    return path


def test_predictor_events_are_compared_by_time_kind_source_and_data(tmp_path):
    t1, t2, t3 = 63_000_000, 126_000_000, 189_000_000
    log = open_log(_event_log(tmp_path / "v.mcap", {t1: "normal", t2: "slip"}))
    assert recorded_predictor(log) == {}
    same = replay(log, _Verdicts({t1: "normal", t2: "slip"}))
    assert (same.events_recorded, same.events_replayed, same.events_agreeing) == (2, 2, 2)
    assert same.event_differences == [] and "event agreement: 100.00%" in "\n".join(same.lines())
    other = replay(log, _Verdicts({t1: "normal", t2: "collision", t3: "normal"}))
    assert other.events_agreeing == 1
    assert [(d.t_ns, d.recorded, d.replayed) for d in other.event_differences] == [(t2, "slip", "collision"),
                                                                                 (t3, None, "normal")]
    assert "event agreement: 50.00% (1 of 2" in "\n".join(other.lines())
    rows = _rows(other.write_csv(tmp_path / "d.csv"))
    assert [(r["stream"], int(r["t_ns"]), r["element"], r["recorded"], r["replayed"]) for r in rows] == [
        (PREDICTOR_EVENTS, t2, "grasp_verdict", "slip", "collision"),
        (PREDICTOR_EVENTS, t3, "grasp_verdict", "", "normal")]


def _bad(tmp_path, service_log):
    (tmp_path / "text.mcap").write_text("name: not a log\n")
    sink = McapSink(tmp_path / "events.mcap")
    sink.open(RunInfo("events", 0, 1000))
    sink.event(Event(PREDICTOR_EVENTS, 0, "grasp_verdict", "predictor/service", {"class": "normal"}))
    sink.close("completed")
    (tmp_path / "model.npz").write_bytes(b"PK\x03\x04 not a zip archive at all")
    return {
        "missing log": ((tmp_path / "nope.mcap", "service"), f"{tmp_path / 'nope.mcap'}: no such file"),
        "not mcap": ((tmp_path / "text.mcap", "service"), f"{tmp_path / 'text.mcap'}: not an MCAP file"),
        "no streams": ((tmp_path / "events.mcap", "service"),
                       f"{tmp_path / 'events.mcap'}: no stream with both observed values and recorded flags"),
        "corrupt model": ((service_log, tmp_path / "model.npz"),
                          f"{tmp_path / 'model.npz'}: not a readable service model archive"),
        "missing model": ((service_log, tmp_path / "none.npz"), f"{tmp_path / 'none.npz'}: no such file"),
        "no mission to rebuild": ((tmp_path / "events.mcap", "recorded"),
                                  f"{tmp_path / 'events.mcap'}: the log holds no mission.yaml"),
    }


@pytest.mark.parametrize("case", ["missing log", "not mcap", "no streams", "corrupt model", "missing model",
                                  "no mission to rebuild"])
def test_bad_input_is_one_located_line_and_exit_2(case, tmp_path, service_log, celltwin):
    (log, model), message = _bad(tmp_path, service_log)[case]
    code, out, err = celltwin("logs", "replay", log, "--model", model)
    assert code == 2, err
    assert "Traceback" not in err and out == ""
    line = err.strip()
    assert "\n" not in line and line.startswith(f"error: {message}")


def test_replay_needs_observed_values_and_flags(tmp_path):
    sink = McapSink(tmp_path / "obs.mcap")
    sink.open(RunInfo("obs", 0, 1000))
    sink.write(IR.topic("observed"), 1000, np.zeros(8))
    sink.close("completed")
    with pytest.raises(LogError, match="needed for replay"):
        replay(open_log(tmp_path / "obs.mcap"), PassThrough())
