"""celltwin logs info / report / export / recover through the command line, and bad input: one
line naming the file, exit 2, no traceback."""

import numpy as np
import pytest
from mcap.reader import make_reader

from common.events import Event
from common.streams import FAULT_EVENTS, GRASP_EVENTS, MISSION_EVENTS, WRENCH
from logs.mcap_sink import McapSink
from logs.sink import RunInfo
from missions.runner import mission_yaml
from predictor.datasets import read_lp

def test_info_names_mission_seed_digest_topics_and_time(small_run, celltwin):
    out = celltwin("logs", "info", small_run.path)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "small (seed 5)" in text and small_run.summary.digest in text
    assert "agv/ir/observed" in text and "cell/tf" in text and "foxglove.SceneUpdate" in text
    assert "0.000 .. 2.500 s" in text and "mission.yaml" in text


def test_report_writes_the_sections_the_log_has(small_run, tmp_path, celltwin):
    out = celltwin("logs", "report", small_run.path, "--out", tmp_path / "rep")
    assert out.returncode == 0, out.stderr
    for name in ("ir.png", "wrench.png", "agv_path.png", "faults.png", "report.md"):
        assert (tmp_path / "rep" / name).stat().st_size > 1000 or name == "report.md"
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## IR ring" in md and "## Fault timeline" in md and "bias" in md and small_run.summary.digest in md
    assert "grasp_windows.png" not in md, "no grasp windows in this log: no per-grasp plot"


def _grasp_log(path):
    """A log with grasp windows in both forms: inline counts, and a span of the observed wrench."""
    sink = McapSink(path)
    sink.open(RunInfo("grasps", 3, 1_000_000))
    rng = np.random.default_rng(3)
    dt = 21_000_000
    for i in range(40):
        sink.write(WRENCH.topic("observed"), i * dt, np.rint(rng.normal(0, 50, 6)))
    inline = np.rint(rng.normal(0, 80, (15, 6)))
    sink.event(Event(GRASP_EVENTS, 0, "window", "arm", {"label": "normal", "window": inline}))
    sink.event(Event(GRASP_EVENTS, 20 * dt, "window", "arm", {"label": "collision", "start_ns": 20 * dt,
                                                              "end_ns": 35 * dt}))
    sink.close("completed")
    return inline


def test_export_writes_grasp_windows_as_lp(tmp_path, celltwin):
    inline = _grasp_log(tmp_path / "g.mcap")
    out = celltwin("logs", "export", tmp_path / "g.mcap", "--lp1", tmp_path / "g.lp")
    assert out.returncode == 0, out.stderr
    assert "exported 2 grasp windows (collision 1, normal 1)" in out.stdout
    data = read_lp(tmp_path / "g.lp")
    assert data.labels == ("normal", "collision")
    assert np.array_equal(data.windows[0], inline)
    assert data.windows.shape == (2, 15, 6)


def test_export_without_grasp_windows_is_a_clear_error(small_run, tmp_path, celltwin):
    done = celltwin("logs", "export", small_run.path, "--lp1", tmp_path / "x.lp")
    err = done.stderr
    assert done.returncode == 2 and "Traceback" not in err
    assert f"{small_run.path}: no grasp windows to export" in err
    assert not (tmp_path / "x.lp").exists()


def _bad_inputs(tmp_path, small_run):
    (tmp_path / "text.mcap").write_text("name: not a log\n")
    data = small_run.path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    sink = McapSink(tmp_path / "empty.mcap")
    sink.open(RunInfo("empty", 0, 1000))
    sink.close("completed")
    text = mission_yaml(small_run.mission)  # a mission with faults, whose run logged nothing
    sink = McapSink(tmp_path / "nothing.mcap")
    sink.open(RunInfo("small", 5, 1000, text))
    sink.close("error")
    sink = McapSink(tmp_path / "unwatched.mcap")  # ... or only its start
    sink.open(RunInfo("small", 5, 1000, text))
    sink.event(Event(MISSION_EVENTS, 0, "start", "small", {"seed": 5}))
    sink.close("error")
    return {
        "missing": (tmp_path / "nope.mcap", "no such file"),
        "folder": (tmp_path, "is a folder"),
        "not mcap": (tmp_path / "text.mcap", "not an MCAP file"),
        "truncated": (tmp_path / "cut.mcap", "truncated or not closed cleanly"),
        "no topics": (tmp_path / "empty.mcap", "nothing to report"),
        "no messages": (tmp_path / "nothing.mcap", "nothing to report: the log holds no messages (run status error)"),
        "no watched stages": (tmp_path / "unwatched.mcap", "nothing to report: none of the streams"),
    }


BAD = [(case, command) for case in ("missing", "folder", "not mcap", "truncated") for command in
       ("info", "report", "export", "recover") if (case, command) != ("truncated", "recover")]
"""Every command on every kind of bad file (recovering a truncated file is test_crash's)."""


@pytest.mark.parametrize(("case", "command"), BAD + [("no topics", "report"), ("no topics", "export"),
                                                     ("no messages", "report"), ("no watched stages", "report")])
def test_bad_logs_give_one_located_line_and_exit_2(case, command, tmp_path, small_run, celltwin):
    path, message = _bad_inputs(tmp_path, small_run)[case]
    if case == "no topics":
        message = {"report": "nothing to report", "export": "no grasp windows"}[command]
    extra = {"info": (), "report": ("--out", tmp_path / "r"), "export": ("--lp1", tmp_path / "x.lp"),
             "recover": (tmp_path / "good.mcap",)}[command]
    done = celltwin("logs", command, path, *extra)
    err = done.stderr
    assert done.returncode == 2, err
    assert "Traceback" not in err
    line = err.strip()
    assert "\n" not in line and line.startswith(f"error: {path}: ") and message in line
    assert not (tmp_path / "r").exists(), "a report that failed leaves no folder it made"


def test_a_truncated_log_through_the_command_line_points_at_recover(tmp_path, small_run, celltwin):
    data = small_run.path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    out = celltwin("logs", "info", tmp_path / "cut.mcap")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        f"error: {tmp_path / 'cut.mcap'}: truncated or not closed cleanly (no summary at its end); "
        f"`celltwin logs recover {tmp_path / 'cut.mcap'} GOOD.mcap` writes a readable copy of what it holds"
    )


def test_report_plots_grasp_windows_when_the_log_has_them(tmp_path):
    from logs.reader import open_log
    from logs.report import write_report

    _grasp_log(tmp_path / "g.mcap")
    report = write_report(open_log(tmp_path / "g.mcap"), tmp_path / "rep")
    assert report.sections == ["Wrist force/torque"], "only the wrench is in this log"
    assert (tmp_path / "rep" / "grasp_windows.png").stat().st_size > 1000
    assert "2 LP1 grasp windows, classes: collision, normal; no values missing." in (tmp_path / "rep" / "report.md").read_text()


def test_a_corrupt_chunk_is_named_and_recover_keeps_what_precedes_it(tmp_path, small_run, celltwin):
    data = bytearray(small_run.path.read_bytes())
    with open(small_run.path, "rb") as f:  # the middle of the second chunk (the first holds the scene's meshes)
        chunk = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in range(middle, middle + 64):
        data[i] ^= 0x5A
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(data))
    done = celltwin("logs", "report", bad, "--out", tmp_path / "r")
    err = done.stderr
    assert done.returncode == 2 and "Traceback" not in err
    assert err.strip().startswith(f"error: {bad}: corrupt data while reading")
    assert not (tmp_path / "r").exists(), "a report that failed leaves no folder it made"
    from logs.reader import open_log
    from logs.recover import recover

    kept = recover(bad, tmp_path / "good.mcap")
    whole = open_log(small_run.path).info()
    assert not kept.complete and kept.skipped == 1 and "damaged chunk skipped" in kept.damage
    assert kept.chunks == whole.chunks - 1 and 0 < kept.messages < whole.messages
    assert open_log(tmp_path / "good.mcap").info().messages == kept.messages


def test_info_reads_a_log_whose_fault_events_lie_in_a_damaged_chunk(tmp_path, small_run, celltwin):
    data = bytearray(small_run.path.read_bytes())
    with open(small_run.path, "rb") as f:
        summary = make_reader(f).get_summary()
    faults = next(cid for cid, c in summary.channels.items() if c.topic == FAULT_EVENTS)
    chunk = next(c for c in summary.chunk_indexes if faults in c.message_index_offsets)
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    for i in range(middle, middle + 64):
        data[i] ^= 0x5A
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    done = celltwin("logs", "info", tmp_path / "bad.mcap")
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stdout.splitlines() if line.startswith("faults"))
    assert "fault events, not read: corrupt data while reading faults/events" in line and "logs recover" in line
    assert f"digest       {small_run.summary.digest}" in done.stdout, "the rest of the summary stands"


def test_a_log_that_cannot_be_written_is_a_located_error(tmp_path, celltwin):
    mission = tmp_path / "m.yaml"
    mission.write_text("name: m\nmax_duration_s: 0.1\nagv: {sequence: m_shaped}\n")
    done = celltwin("run", mission, "--log", tmp_path)
    err = done.stderr
    assert done.returncode == 2 and "Traceback" not in err
    assert err.strip() == f"error: --log: {tmp_path} is a folder; give the path of a file to write"


def test_recover_of_an_intact_log_loses_nothing_and_says_only_that(small_run, tmp_path, celltwin):
    done = celltwin("logs", "recover", small_run.path, tmp_path / "copy.mcap")
    assert done.returncode == 0, done.stderr
    assert "unreadable" not in done.stdout
    assert "whole file, nothing lost" in done.stdout
