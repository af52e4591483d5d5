"""Errors of `service fit --lp1` and `serve` name the option they are about; `--lp1` takes a
folder's lp1.data, the rule of every command that reads real LP data."""

from __future__ import annotations

import socket

import numpy as np

from predictor.datasets import write_lp

CLASSES = ("normal", "collision", "obstruction")


def separable_windows(per_class: int, seed: int) -> tuple[np.ndarray, list[int]]:
    """Windows of each class a level on Fz (counts), with noise."""
    rng = np.random.default_rng(seed)
    y = [k for k in range(len(CLASSES)) for _ in range(per_class)]
    windows = rng.normal(0, 3, (len(y), 15, 6)) + np.array(y, dtype=float)[:, None, None] * [0, 0, 90, 0, 0, 0]
    return np.round(windows).astype(np.int64), y


def test_service_fit_lp1_in_an_empty_folder_names_the_option_and_the_file_it_looked_for(tmp_path, celltwin):
    empty = tmp_path / "empty"
    empty.mkdir()
    done = celltwin("service", "fit", "--lp1", empty, "--out", tmp_path / "s.model")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"error: --lp1: {empty / 'lp1.data'}: no such data file;")
    assert not (tmp_path / "s.model").exists()


def test_service_fit_lp1_takes_a_folders_lp1_data(tmp_path, celltwin):
    folder = tmp_path / "uci"
    folder.mkdir()
    x, y = separable_windows(4, seed=61)
    write_lp(folder / "lp1.data", x, [CLASSES[i] for i in y])
    done = celltwin("service", "fit", "--lp1", folder, "--out", tmp_path / "s.model", "--grasp-model", "features_forest")
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("grasp: features_forest on 12 windows (")


def test_serve_on_a_socket_it_cannot_make_names_socket(tmp_path, celltwin):
    path = tmp_path / "missing" / "x.sock"
    done = celltwin("serve", "--socket", path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr == f"error: --socket {path}: cannot serve on it: No such file or directory\n"


def test_serve_on_a_port_in_use_names_port(celltwin):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = celltwin("serve", "--port", port)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.startswith(f"error: --port 127.0.0.1:{port}: cannot serve on it: ")


def test_service_fit_lp1_refuses_another_problems_windows(tmp_path, celltwin):
    # LP2's classes, and LP4's (all of them LP1 names) under LP4's file name: not LP1's windows
    x, y = separable_windows(4, seed=62)
    lp2 = ("normal", "front_col", "back_col")
    write_lp(tmp_path / "twin2.data", x, [lp2[i] for i in y])
    write_lp(tmp_path / "lp4.data", x, [CLASSES[i] for i in y])
    for path, problem in ((tmp_path / "twin2.data", "another problem"), (tmp_path / "lp4.data", "LP4")):
        done = celltwin("service", "fit", "--lp1", path, "--out", tmp_path / "s.model")
        assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
        assert done.stderr.startswith(f"error: --lp1: {path}: its windows are {problem}'s"), done.stderr
        assert not (tmp_path / "s.model").exists()
