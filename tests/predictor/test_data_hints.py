"""A missing real LP file's message names the twin's generator of that file's problem."""

from __future__ import annotations

import pytest

from predictor.datasets import DatasetError, resolve_data_path


@pytest.mark.parametrize("problem", [2, 3, 4, 5])
def test_a_missing_file_of_lp2_to_lp5_names_dataset_lp_with_its_problem(tmp_path, problem):
    with pytest.raises(DatasetError) as err:
        resolve_data_path(tmp_path, f"lp{problem}.data", option="--real")
    message = str(err.value)
    assert message.startswith(f"{tmp_path / f'lp{problem}.data'}: no such data file;")
    assert f"(`celltwin dataset lp --problem {problem} --out twin.data`, then name twin.data)" in message
    assert "dataset lp1" not in message


def test_a_missing_lp1_file_names_dataset_lp1(tmp_path, monkeypatch):
    with pytest.raises(DatasetError) as err:
        resolve_data_path(tmp_path / "lp1.data", "lp1.data")
    assert "(`celltwin dataset lp1 --out twin.data`, then name twin.data)" in str(err.value)
    monkeypatch.setenv("CELLTWIN_UCI_DATA", str(tmp_path))
    with pytest.raises(DatasetError) as err:
        resolve_data_path(None, "lp3.data")
    assert "`celltwin dataset lp --problem 3 --out twin.data`" in str(err.value)


def test_dataset_compare_of_lp2_without_its_real_file_names_dataset_lp_problem_2(tmp_path, celltwin):
    empty = tmp_path / "empty"
    empty.mkdir()
    done = celltwin("dataset", "compare", "--problem", "2", "--real", empty, "--sim", tmp_path / "x.data")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"error: {empty / 'lp2.data'}: no such data file;")
    assert "`celltwin dataset lp --problem 2 --out twin.data`" in done.stderr
