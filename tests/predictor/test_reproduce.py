"""The reproduction report end to end on a tiny LP fixture, and ``celltwin reproduce``'s errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from predictor.datasets import write_lp
from predictor.study import StudyConfig, parse_architecture, reproduce

CLASSES = ("normal", "collision", "fr_collision", "obstruction")


def _fixture(path, per_class: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    labels = [c for c in CLASSES for _ in range(per_class)]
    base = {c: rng.integers(-60, 60, size=6) for c in CLASSES}
    windows = np.stack([base[c] + rng.integers(-8, 9, size=(15, 6)) for c in labels])
    return write_lp(path, windows, labels)


def test_report_runs_end_to_end_on_a_tiny_fixture(tmp_path) -> None:
    data = _fixture(tmp_path / "lp1.data")
    config = StudyConfig(repeats=1, architectures=((2,), (3, 2)), max_iter=8, elman_architectures=((2,),))
    result, paths = reproduce(data, tmp_path / "report", config, progress=False, command="celltwin reproduce --test")

    n_runs = 2 * (6 * 2 + 2 + 1)  # splits x (six algorithms x two architectures + BPnet x two + Elman x one)
    assert len(result.records) == n_runs
    with paths.runs_csv.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n_runs
    assert {r["split"] for r in rows} == {"sample", "instance"}
    assert all(0.0 <= float(r["rate"]) <= 100.0 for r in rows)

    md = paths.markdown.read_text()
    for heading in ("Table 10 analogue", "Tables 7–9 analogue", "Table 11 analogue", "Elman network", "Comparison with the dissertation"):
        assert heading in md
    assert "95.45" in md and "74.14" in md and "70.83" in md and "0.0539" in md
    assert "Wall time of the sweep" in md and "celltwin reproduce --test" in md
    assert "±" not in "".join(paths.headline) and " ± 0.00" not in md, "one repeat has no spread to show"
    assert "a method of one repeat has no spread" in md
    assert paths.plot.stat().st_size > 10_000 and paths.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with paths.summary_csv.open() as f:
        assert len(list(csv.DictReader(f))) == 2 * (6 * 2 + 2 + 1)


def test_parse_architecture() -> None:
    assert parse_architecture("10-8-5-4") == (10, 8, 5, 4)
    assert parse_architecture("3 2") == (3, 2)
    with pytest.raises(ValueError, match="positive"):
        parse_architecture("10-x")


def test_cli_reproduce_with_a_missing_file_exits_2(tmp_path, celltwin) -> None:
    done = celltwin("reproduce", "--data", tmp_path / "nope.data", "--out", tmp_path)
    assert done.returncode == 2
    assert "nope.data: no such data file" in done.stderr


def test_cli_reproduce_with_a_malformed_file_names_the_line(tmp_path, celltwin) -> None:
    bad = tmp_path / "bad.data"
    bad.write_text("normal\n\t1\t2\t3\n", encoding="utf-8")
    done = celltwin("reproduce", "--data", bad, "--out", tmp_path)
    assert done.returncode == 2
    assert "bad.data:2: expected 6 values" in done.stderr


def test_cli_reproduce_writes_the_report(tmp_path, celltwin) -> None:
    data = _fixture(tmp_path / "lp1.data")
    out = tmp_path / "out"
    done = celltwin("reproduce", "--data", data, "--out", out, "--repeats", "1", "--arch", "2", "--max-iter", "3")
    assert done.returncode == 0, done.stderr
    assert (out / "report.md").is_file() and (out / "rates.png").is_file()
    assert "report:" in done.stdout
    # the headline figure on a line of its own, beside the dissertation's
    first = done.stdout.splitlines()[0]
    assert first.startswith("best cell, ") and first.endswith("(dissertation: BR [10 8 5 4] 95.45 %)"), first
    assert "issue" not in (out / "report.md").read_text()


def test_a_stopped_study_leaves_no_empty_report_folder(tmp_path, monkeypatch) -> None:
    # Ctrl-C (or a timeout) during the sweep: nothing written, so no folder made; with --resume the
    # folder holds the journal from the start
    import predictor.study as study

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(study, "run_study", stopped)
    data = _fixture(tmp_path / "lp1.data")
    with pytest.raises(KeyboardInterrupt):
        reproduce(data, tmp_path / "report", StudyConfig(repeats=1), progress=False)
    assert not (tmp_path / "report").exists()
    with pytest.raises(KeyboardInterrupt):
        reproduce(data, tmp_path / "resumed", StudyConfig(repeats=1), progress=False, resume=True)
    assert (tmp_path / "resumed").is_dir()
