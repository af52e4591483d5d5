"""`celltwin dataset compare --problem N` on LP files written here: the problem's classes in
every line, a file with another problem's class refused naming the file, its line and the class,
the statistics' numbers on windows whose peaks are known, and the real file found by its
problem's name in the data folder."""

from __future__ import annotations

import numpy as np
import pytest

from missions.evaluation.lp import RESTS, class_stats, compare_classes, read_problem_file
from missions.lp_problems import PROBLEMS
from predictor.datasets import DATA_ENV, LPDataset, default_data_dir, read_lp, write_lp


def problem_data(problem: int, seed: int, per_class: int = 6, shift: float = 0.0) -> LPDataset:
    """Windows of every class of ``problem``: the problem's rest, noise, and per class a level
    rising on Fz and Tx over the window (counts)."""
    rng = np.random.default_rng(seed)
    classes = PROBLEMS[problem].classes
    labels = [c for c in classes for _ in range(per_class)]
    level = np.array([classes.index(c) for c in labels], dtype=float)[:, None, None]
    windows = rng.normal(0, 3, (len(labels), 15, 6)) + RESTS[problem]
    windows[:, :, 2:4] += (level * 80 + shift) * np.linspace(0.2, 1, 15)[None, :, None]
    return LPDataset(np.round(windows).astype(np.int64), tuple(labels), f"seed {seed}")


def write(path, data: LPDataset):
    return write_lp(path, data.windows, data.labels)


def check_output(done, problem: int, real, sim) -> None:
    """``done``, a compare of ``problem`` on :func:`problem_data` files, says every class of the
    problem in each of its parts."""
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    classes = PROBLEMS[problem].classes
    n = 6 * len(classes)
    assert lines[0] == f"real: {real} ({n} instances); twin: {sim} ({n} instances)"
    assert [line.split(":")[0] for line in lines if not line.startswith(" ")][1:1 + len(classes)] == list(classes)
    apart = next(line for line in lines if line.startswith("real vs twin, told apart"))
    assert [part.split()[0] for part in apart.split("indistinguishable): ")[1].split(", ")] == list(classes)
    accuracy = next(line for line in lines if line.startswith("sim-to-real accuracy: "))
    assert 0.9 <= float(accuracy.split()[2].rstrip("%")) / 100 <= 1.0  # the levels part the classes
    assert lines[-1] == "per-class recall: " + ", ".join(f"{c} 100.00%" for c in classes)


def test_compare_speaks_the_problems_classes(tmp_path, celltwin):
    real = write(tmp_path / "real.data", problem_data(2, 1))
    sim = write(tmp_path / "twin.data", problem_data(2, 2, shift=5.0))
    check_output(celltwin("dataset", "compare", "--problem", "2", "--real", real, "--sim", sim), 2, real, sim)


def test_a_file_of_another_problem_is_refused_naming_the_file_line_and_class(tmp_path, celltwin):
    lp1_like = problem_data(1, 1)
    real = write(tmp_path / "real.data", problem_data(2, 1))
    sim = write(tmp_path / "twin.data", lp1_like)
    done = celltwin("dataset", "compare", "--problem", "2", "--real", real, "--sim", sim)
    assert done.returncode == 2 and "Traceback" not in done.stderr and done.stdout == ""
    first_foreign = next(i for i, c in enumerate(lp1_like.labels) if c not in PROBLEMS[2].classes)
    line = sim.read_text().splitlines().index(lp1_like.labels[first_foreign]) + 1
    assert done.stderr.startswith(f"error: {sim}:{line}: class '{lp1_like.labels[first_foreign]}' is not a class of "
                                  "LP2 (failures in transfer of a part: normal, front_col")
    assert "its classes are those of LP1" in done.stderr
    swapped = celltwin("dataset", "compare", "--problem", "2", "--real", sim, "--sim", real)
    assert swapped.returncode == 2 and swapped.stderr.startswith(f"error: {sim}:")  # the real file is checked too
    assert celltwin("dataset", "compare", "--problem", "6", "--sim", sim).stderr.startswith(
        "error: --problem: 6 is not one of 1, 2, 3, 4, 5")


def test_a_file_of_the_problem_reads_and_a_mixed_one_fits_no_problem(tmp_path):
    ok = write(tmp_path / "lp3.data", problem_data(3, 1, per_class=2))
    assert read_problem_file(ok, 3).labels == read_lp(ok).labels
    mixed = write_lp(tmp_path / "mixed.data", np.zeros((2, 15, 6)), ["ok", "front_col"])
    with pytest.raises(Exception, match=r"mixed.data:\d+: class 'front_col' is not a class of LP3 .*no one problem"):
        read_problem_file(mixed, 3)


def test_statistics_of_windows_whose_peaks_are_known():
    rest = RESTS[4]
    w = np.zeros((3, 15, 6)) + rest
    w[:, 5, 2] += [-100, -200, -300]  # Fz falls 100, 200, 300 counts at sample 5
    w[:, 5, 3] += [30, 60, 90]  # and Tx rises 30, 60, 90
    w[2, 0, 0] += 8  # the third window starts 8 counts off rest on Fx
    s = class_stats(w, rest)
    np.testing.assert_allclose(s.peak_f, [100, 200, 300])
    np.testing.assert_allclose(s.peak_t, [30, 60, 90])
    np.testing.assert_allclose(s.ratio, [0.3, 0.3, 0.3])
    assert list(s.t_peak) == [5, 5, 5]
    np.testing.assert_allclose(s.onset_f, [0, 0, 8])
    np.testing.assert_allclose(s.baseline, rest)
    assert s.signs == "Fx0 Fy0 Fz- Tx+ Ty0 Tz0"
    real = LPDataset(np.rint(w).astype(np.int64), ("collision",) * 3)
    twice = w.copy()
    twice[:, 5, 2:4] = rest[2:4] + 2 * (w[:, 5, 2:4] - rest[2:4])  # twice as deep
    by_label = {c.label: c for c in compare_classes(real, LPDataset(np.rint(twice).astype(np.int64),
                                                                    ("collision",) * 3), problem=4)}
    assert list(by_label) == ["normal", "collision", "obstruction"] and by_label["normal"].real is None
    np.testing.assert_allclose(by_label["collision"].real.peak_f, [100, 200, 300])  # from LP4's rest
    inside = by_label["collision"].inside
    assert not inside["peak_f"] and not inside["peak_t"] and inside["ratio"] and inside["t_peak"]
    # measured from LP1's rest instead, the same windows give other peaks: the rest is the problem's
    assert not np.allclose(class_stats(w).peak_f, s.peak_f)


def test_the_real_file_defaults_to_the_problems_file_in_the_data_folder(tmp_path, celltwin, monkeypatch):
    real = write(tmp_path / "lp4.data", problem_data(4, 1))
    sim = write(tmp_path / "twin.data", problem_data(4, 2, shift=5.0))
    monkeypatch.setenv(DATA_ENV, str(tmp_path))
    check_output(celltwin("dataset", "compare", "--problem", "4", "--sim", sim), 4, real, sim)
    missing = celltwin("dataset", "compare", "--problem", "5", "--sim", sim)
    assert missing.returncode == 2 and f"{tmp_path / 'lp5.data'}: no such data file" in missing.stderr


@pytest.mark.skipif(default_data_dir() is None, reason=f"${DATA_ENV} is not set (the real UCI files)")
@pytest.mark.parametrize("problem", [2, 3, 4, 5])
def test_each_problems_rest_is_its_real_files_normal_first_sample(problem):
    real = read_problem_file(default_data_dir() / PROBLEMS[problem].file, problem)
    reference = PROBLEMS[problem].classes[0]  # normal, or LP3's ok
    np.testing.assert_array_equal(np.median(real.of_class(reference)[:, 0], axis=0), RESTS[problem])
