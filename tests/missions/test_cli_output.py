"""What the commands say, from a user's pass over the command line: `dataset compare`'s one
real-data rule and its plot's axes, `serve` stopped by Ctrl-C, the help of `service`, the default
model each command names and why, and `grasp-model`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from predictor.datasets import CHANNELS, LP1_CLASSES, LPDataset, write_lp

CELLTWIN = [sys.executable, "-c", "from missions.cli import main; main()"]
# Ctrl-C as a terminal's foreground process gets it: a process started in the background of a
# shell without job control inherits SIGINT ignored, and Python then leaves it ignored
INTERACTIVE = [sys.executable, "-c", "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
               "from missions.cli import main; main()"]


def lp_data(seed: int, per_class: int = 6, shift: float = 0.0) -> LPDataset:
    """LP1-like windows: each class a level on Fz and Tx, with noise (counts)."""
    rng = np.random.default_rng(seed)
    labels = [c for c in LP1_CLASSES for _ in range(per_class)]
    level = np.array([LP1_CLASSES.index(c) for c in labels], dtype=float)[:, None, None]
    windows = rng.normal(0, 3, (len(labels), 15, 6)) + [-1, -1, 62, -3, -1, 0]
    windows[:, :, 2:4] += (level * 80 + shift) * np.linspace(0.2, 1, 15)[None, :, None]
    return LPDataset(np.round(windows).astype(np.int64), tuple(labels), f"seed {seed}")


def test_compare_without_real_names_its_own_flag(tmp_path, monkeypatch, celltwin):
    monkeypatch.delenv("CELLTWIN_UCI_DATA", raising=False)
    sim = write_lp(tmp_path / "twin20.data", lp_data(1).windows, lp_data(1).labels)
    done = celltwin("dataset", "compare", "--sim", sim)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.startswith("error: no LP data file given: pass --real FILE, or set $CELLTWIN_UCI_DATA")
    assert "--data" not in done.stderr


def test_compare_prints_every_figure_and_the_plot(tmp_path, celltwin):
    real, twin = lp_data(1), lp_data(2, shift=5.0)
    real_path = write_lp(tmp_path / "real.data", real.windows, real.labels)
    sim_path = write_lp(tmp_path / "twin.data", twin.windows, twin.labels)
    done = celltwin("dataset", "compare", "--real", real_path, "--sim", sim_path, "--plot", tmp_path / "cmp.png")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == f"real: {real_path} (24 instances); twin: {sim_path} (24 instances)"
    assert f"plot: {tmp_path / 'cmp.png'}" in lines and (tmp_path / "cmp.png").stat().st_size > 10_000
    assert lines[-3].startswith("real vs twin, told apart")
    assert lines[-2].startswith("sim-to-real accuracy: ") and lines[-1].startswith("per-class recall: normal")


def test_every_axis_of_the_compare_plot_says_its_quantity_and_unit():
    import matplotlib.pyplot as plt

    from missions.evaluation.lp1 import SAMPLE_MS, windows_figure

    fig = windows_figure(lp_data(1), lp_data(2))
    try:
        axes = np.array(fig.axes).reshape(len(LP1_CLASSES), len(CHANNELS))
        for i, row in enumerate(axes):
            for j, ax in enumerate(row):
                quantity = "force" if j < 3 else "torque"
                assert ax.get_ylabel() == f"{quantity} {CHANNELS[j]} (counts)"
                assert ax.get_xlabel() == "time after detection (ms)"
                # the time axis is shared: its label is shown once per column, under the last row
                assert ax.xaxis.label.get_visible() == (i == len(LP1_CLASSES) - 1)
        line = axes[0, 0].get_lines()[0]
        assert np.allclose(line.get_xdata(), np.arange(15) * SAMPLE_MS)  # ms, not sample indices
    finally:
        plt.close(fig)


def test_serve_stopped_by_ctrl_c_says_where_and_what_it_dropped(tmp_path):
    from predictor.service.endpoint import ServiceClient

    sock = tmp_path / "service.sock"
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([*INTERACTIVE, "serve", "--socket", str(sock)], stdout=subprocess.PIPE, stderr=err,
                                text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        deadline = time.monotonic() + 60
        while not sock.exists():
            assert proc.poll() is None and time.monotonic() < deadline, err_path.read_text()
            time.sleep(0.05)
        with ServiceClient(sock, session="cell-a"), ServiceClient(sock, session="cell-b") as b:
            assert b.request({"op": "ping"})["ok"]
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    err = err_path.read_text()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and out == ""
    assert err.strip().splitlines()[-1] == (
        f"interrupted (Ctrl-C): stopped serving on {sock}; its socket file is removed; connections closed, "
        "2 named sessions dropped (cell-a, cell-b)")
    assert not sock.exists()


def test_the_stop_message_of_a_tcp_server():
    from missions.cli_service import stopped_message
    from predictor.service import PredictorService
    from predictor.service.endpoint import ServiceServer

    server = ServiceServer(PredictorService(), port=0)
    try:
        where = f"127.0.0.1:{server.address[1]}"
        assert stopped_message(server, where) == (
            f"interrupted (Ctrl-C): stopped serving on {where}; connections closed, no named session held")
    finally:
        server.close()


def test_service_help_names_only_its_commands(celltwin):
    from missions.cli_service import service_app

    done = celltwin("service", "--help")
    assert done.returncode == 0
    assert "inspect" not in done.stdout.lower()
    commands = {c.name for c in service_app.registered_commands}
    assert commands == {"fit", "eval"}
    for name in commands:  # the group's help says what each does
        assert f"({name})" in service_app.info.help


@pytest.mark.parametrize("command, option", [(("train",), "model"), (("dataset", "compare"), "model"),
                                             (("service", "fit"), "grasp_model")])
def test_each_default_model_is_named_in_its_help_with_the_grasp_default(command, option):
    """The three commands that train a grasp classifier default to three kinds; each help says its
    own and why, and names the default grasp classifier a mission loads."""
    import typer.main

    from missions.cli import app
    from missions.grasp_model import RECIPE

    group = typer.main.get_command(app)
    cmd = group
    for word in command:
        cmd = cmd.commands[word]
    param = next(p for p in cmd.params if p.name == option)
    assert f"Default {param.default}:" in param.help
    assert RECIPE.kind in param.help and "celltwin grasp-model" in param.help


def test_grasp_model_is_the_same_for_any_number_of_workers(tmp_path, monkeypatch, celltwin):
    import missions.cli_grasp
    from missions.grasp_model import GraspRecipe
    from predictor.modelio import read_metadata

    monkeypatch.setattr(missions.cli_grasp, "RECIPE", GraspRecipe(seeds=(3,), instances=4))
    one = celltwin("grasp-model", "--out", tmp_path / "one.npz")
    two = celltwin("grasp-model", "--out", tmp_path / "two.npz", "--workers", "2")
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    digest = read_metadata(tmp_path / "one.npz")["digest"]
    assert digest == read_metadata(tmp_path / "two.npz")["digest"]
    assert one.stdout.splitlines()[0].startswith(f"wrote features_forest fitted on 4 twin LP1 instances (")
    assert one.stdout.splitlines()[0].endswith(f"generation seeds 3, fit seed 0) to {tmp_path / 'one.npz'}")
    assert one.stdout.splitlines()[1] == (f"digest: {digest}, not the shipped default's (another recipe or package "
                                          "version)")
    blocked = celltwin("grasp-model", "--out", tmp_path / "one.npz" / "such.npz")
    assert blocked.returncode == 2
    assert blocked.stderr.strip() == (f"error: --out: cannot write {tmp_path / 'one.npz' / 'such.npz'}: "
                                      f"{tmp_path / 'one.npz'} is a file, not a folder")
