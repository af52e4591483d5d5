"""The LP reader: every malformed file is an error naming file and line; write then read is the identity."""

from __future__ import annotations

import numpy as np
import pytest

from predictor.datasets import (
    DATA_ENV,
    LP_CLASSES,
    MAX_COUNT,
    UCI_CLASSES,
    DatasetError,
    default_data_dir,
    read_lp,
    write_lp,
)

SAMPLE = "\t-1\t-1\t63\t-3\t-1\t0"


def instance(label: str = "normal", samples: int = 15, sample: str = SAMPLE) -> list[str]:
    return [label] + [sample] * samples


def lp_file(tmp_path, lines: list[str], name: str = "bad.data"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def raises_at(path, line: int, match: str, **kwargs) -> DatasetError:
    """read_lp(path) raises a DatasetError whose message starts with ``path:line:`` and matches ``match``."""
    with pytest.raises(DatasetError, match=match) as info:
        read_lp(path, **kwargs)
    assert str(info.value).startswith(f"{path}:{line}: "), str(info.value)
    return info.value


def test_a_well_formed_file(tmp_path):
    path = lp_file(tmp_path, [*instance("normal"), "", "", *instance("collision")])
    data = read_lp(path)
    assert data.labels == ("normal", "collision")
    assert data.windows.shape == (2, 15, 6) and data.windows.dtype == np.int64
    np.testing.assert_array_equal(data.windows[1, 0], [-1, -1, 63, -3, -1, 0])


def test_wrong_column_count(tmp_path):
    lines = instance()
    lines[4] = "\t1\t2\t3\t4\t5"
    raises_at(lp_file(tmp_path, lines), 5, "expected 6 values .* got 5")
    lines[4] = "\t1\t2\t3\t4\t5\t6\t7"
    raises_at(lp_file(tmp_path, lines), 5, "expected 6 values .* got 7")


@pytest.mark.parametrize("value", ["1.5", "abc", "1e3", "1_000", "\u0663", "0x10", "--1"])
def test_non_integer_value(tmp_path, value):
    lines = instance()
    lines[3] = f"\t1\t2\t{value}\t4\t5\t6"
    raises_at(lp_file(tmp_path, lines), 4, "Fz value .* is not an integer")


@pytest.mark.parametrize("value", [str(MAX_COUNT + 1), str(-MAX_COUNT - 1), "9" * 40, "-" + "1" * 5000])
def test_value_out_of_range(tmp_path, value):
    lines = instance()
    lines[15] = f"\t1\t2\t3\t{value}\t5\t6"
    error = raises_at(lp_file(tmp_path, lines), 16, "Tx value .* is out of range")
    assert len(str(error)) < 300  # a huge value is shortened, not echoed whole


def test_values_at_the_bound_are_read(tmp_path):
    lines = instance()
    lines[1] = f"\t{MAX_COUNT}\t-{MAX_COUNT}\t+3\t0004\t-0\t6"
    data = read_lp(lp_file(tmp_path, lines))
    np.testing.assert_array_equal(data.windows[0, 0], [MAX_COUNT, -MAX_COUNT, 3, 4, 0, 6])


def test_sample_lines_before_any_class_line(tmp_path):
    raises_at(lp_file(tmp_path, ["", SAMPLE, *instance()]), 2, "sample line before any class-name line")
    # a sample without its leading tab is still a sample line
    raises_at(lp_file(tmp_path, ["1 2 3 4 5 6", *instance()]), 1, "sample line before any class-name line")


def test_truncated_instance_before_the_next_class_line(tmp_path):
    path = lp_file(tmp_path, [*instance("normal"), "", *instance("collision", samples=14), "", *instance("normal")])
    raises_at(path, 18, "instance 'collision' has 14 samples, expected 15 .next class line at line 34")


def test_truncated_instance_at_the_end_of_file(tmp_path):
    path = lp_file(tmp_path, [*instance("normal"), "", *instance("obstruction", samples=3)])
    raises_at(path, 18, "instance 'obstruction' has 3 samples, expected 15 .end of file at line 22")
    raises_at(lp_file(tmp_path, ["normal"]), 1, "instance 'normal' has 0 samples")


def test_too_many_samples(tmp_path):
    path = lp_file(tmp_path, [*instance("normal"), "", *instance("collision", samples=16)])
    raises_at(path, 34, r"instance 'collision' \(line 18\) has more than 15 samples")


def test_unknown_class_name(tmp_path):
    path = lp_file(tmp_path, [*instance("normal"), "", *instance("Normal")])
    error = raises_at(path, 18, "unknown class name 'Normal'")
    assert "fr_collision" in str(error)  # the accepted names are listed
    raises_at(path, 1, "unknown class name 'normal'", classes=("steady", "Normal"))
    assert read_lp(path, classes=("normal", "Normal")).labels == ("normal", "Normal")


def test_class_line_of_several_words(tmp_path):
    raises_at(lp_file(tmp_path, ["front collision", *instance()[1:]]), 1, "expected a class name")


@pytest.mark.parametrize("text", ["", "\n\n  \n\t\n"])
def test_empty_file(tmp_path, text):
    path = tmp_path / "empty.data"
    path.write_text(text, encoding="utf-8")
    raises_at(path, 1, "empty file")


def test_not_utf8(tmp_path):
    path = tmp_path / "latin.data"
    path.write_bytes("\n".join(instance()).encode() + b"\n\nnorm\xe9l\n")
    raises_at(path, 18, "not UTF-8")


def test_missing_file(tmp_path):
    with pytest.raises(DatasetError, match=r"nope\.data: cannot read"):
        read_lp(tmp_path / "nope.data")


def test_windows_line_endings_and_no_final_newline(tmp_path):
    path = tmp_path / "crlf.data"
    path.write_bytes("\r\n".join([*instance("normal"), "", "", *instance("lost")]).encode())
    assert read_lp(path).labels == ("normal", "lost")


def test_write_then_read_is_the_identity(tmp_path):
    rng = np.random.default_rng(3)
    windows = rng.integers(-4000, 4000, size=(7, 15, 6))
    windows[0, 0] = [MAX_COUNT, -MAX_COUNT, 0, 0, 0, 0]
    labels = ["normal", "collision", "fr_collision", "obstruction", "lost", "normal", "bottom_collision"]
    data = read_lp(write_lp(tmp_path / "out.data", windows, labels))
    assert data.labels == tuple(labels)
    assert data.windows.dtype == np.int64
    np.testing.assert_array_equal(data.windows, windows)
    # other names read back too when they are accepted
    other = read_lp(write_lp(tmp_path / "other.data", windows[:2], ["steady", "ramp"]), classes=("steady", "ramp"))
    np.testing.assert_array_equal(other.windows, windows[:2])


def test_write_refuses_what_would_not_read_back(tmp_path):
    windows = np.zeros((1, 15, 6))
    for label in ("two words", "", "7up", " normal"):
        with pytest.raises(DatasetError, match="label"):
            write_lp(tmp_path / "x.data", windows, [label])
    with pytest.raises(DatasetError, match="out of range"):
        write_lp(tmp_path / "x.data", windows + 1e7, ["normal"])
    with pytest.raises(DatasetError, match="non-finite"):
        write_lp(tmp_path / "x.data", windows * np.nan, ["normal"])
    with pytest.raises(DatasetError, match=r"\(n>=1, T, 6\)"):
        write_lp(tmp_path / "x.data", np.zeros((0, 15, 6)), [])


def test_the_error_is_a_user_error_and_a_value_error():
    from common.errors import UserError

    assert issubclass(DatasetError, UserError) and issubclass(DatasetError, ValueError)


REAL_COUNTS = {
    "lp1.data": {"normal": 21, "collision": 17, "fr_collision": 16, "obstruction": 34},
    "lp2.data": {"normal": 20, "front_col": 6, "back_col": 7, "left_col": 9, "right_col": 5},
    "lp3.data": {"ok": 20, "slightly_moved": 9, "moved": 15, "lost": 3},
    "lp4.data": {"normal": 24, "collision": 72, "obstruction": 21},
    "lp5.data": {"normal": 44, "bottom_collision": 26, "bottom_obstruction": 21, "collision_in_part": 47, "collision_in_tool": 26},
}


@pytest.mark.skipif(default_data_dir() is None, reason=f"{DATA_ENV} not set")
@pytest.mark.parametrize("name", sorted(REAL_COUNTS))
def test_real_files_read_with_their_documented_counts(name):
    data = read_lp(default_data_dir() / name)
    assert len(data) == {"lp1.data": 88, "lp2.data": 47, "lp3.data": 47, "lp4.data": 117, "lp5.data": 164}[name]
    assert data.counts() == REAL_COUNTS[name]
    assert set(data.labels) == set(LP_CLASSES[name]) <= set(UCI_CLASSES)
    assert data.windows.shape[1:] == (15, 6)
