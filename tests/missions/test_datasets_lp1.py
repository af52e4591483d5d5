"""LP1 regenerated from the twin: the class mix, per-instance seeds, the same bytes for any number
of workers (and on Ray), the UCI round trip, replaying one instance, the command line."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from common.errors import UserError
from missions.datasets_lp1 import (
    DEFAULT_MIX, generate, instance_seed, parse_mix, plan_tasks, replay, write_dataset,
)
from predictor.datasets import read_lp

MIX = {"normal": 2, "collision": 2, "front_collision": 2, "obstruction": 2}


def test_mix_parsing_and_errors():
    assert parse_mix(None) == DEFAULT_MIX
    assert parse_mix("normal=3,fr_collision=1") == {"normal": 3, "front_collision": 1}
    for text, message in (("normal", "NAME=WEIGHT"), ("nomal=2", "NAME=WEIGHT"), ("normal=x", "not an integer"),
                          ("normal=-1", ">= 0"), ("normal=0", "every weight is 0"), ("normal=1,normal=2", "twice")):
        with pytest.raises(UserError, match=message):
            parse_mix(text)


def test_tasks_follow_the_mix_in_a_seeded_order():
    tasks = plan_tasks(88, 5)
    counts = {name: sum(t.scenario == name for t in tasks) for name in DEFAULT_MIX}
    assert counts == DEFAULT_MIX
    assert [t.index for t in tasks] == list(range(88))
    assert [t.scenario for t in tasks] == [t.scenario for t in plan_tasks(88, 5)]
    assert [t.scenario for t in tasks] != [t.scenario for t in plan_tasks(88, 6)]
    assert [t.scenario for t in tasks[:21]] != ["normal"] * 21, "classes are not in blocks"
    assert sum(t.scenario == "normal" for t in plan_tasks(10, 0)) == 2  # 10 * 21 / 88 = 2.4
    assert instance_seed(5, 3) == instance_seed(5, 3) != instance_seed(5, 4)
    with pytest.raises(UserError, match="--instances"):
        plan_tasks(0, 0)


@pytest.fixture(scope="module")
def one_worker():
    return generate(8, 11, MIX, workers=1)


def _bytes(tmp_path, name, results):
    written = write_dataset(tmp_path / name, results, 11, MIX)
    return written.data.read_bytes(), written


def test_same_bytes_for_one_and_two_workers(tmp_path, one_worker):
    one, written = _bytes(tmp_path, "one.data", one_worker)
    two, _ = _bytes(tmp_path, "two.data", generate(8, 11, MIX, workers=2))
    assert one == two
    assert sorted(r.label for r in one_worker) == sorted(["normal", "collision", "fr_collision", "obstruction"] * 2)
    assert written.counts == {"normal": 2, "collision": 2, "fr_collision": 2, "obstruction": 2}


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install 'celltwin[ray]')")
def test_same_bytes_on_a_local_ray_instance(tmp_path, one_worker):
    import ray

    from missions import datasets_lp

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        on_ray = generate(8, 11, MIX, workers=2, backend="ray")
        lp5_ray = datasets_lp.generate(5, 4, 3, workers=2, backend="ray")  # both families of problem 5
    finally:
        ray.shutdown()
    assert _bytes(tmp_path, "ray.data", on_ray)[0] == _bytes(tmp_path, "local.data", one_worker)[0]
    lp5_local = datasets_lp.generate(5, 4, 3, workers=1)
    files = [datasets_lp.write_dataset(tmp_path / f"lp5-{name}.data", 5, r, 3).data.read_bytes()
             for name, r in (("ray", lp5_ray), ("local", lp5_local))]
    assert files[0] == files[1] and files[0]


def test_uci_round_trip_and_the_arrays_beside_it(tmp_path, one_worker):
    _, written = _bytes(tmp_path, "lp1.data", one_worker)
    back = read_lp(written.data)
    np.testing.assert_array_equal(back.windows, np.stack([r.window for r in one_worker]))
    assert back.labels == tuple(r.label for r in one_worker)
    arrays = np.load(written.arrays)
    assert list(arrays["labels"]) == list(back.labels)
    assert int(arrays["seed"]) == 11
    assert [json.loads(p) for p in arrays["params"]] == [r.params for r in one_worker]
    assert arrays["instance_seeds"][3] == instance_seed(11, 3)
    assert not arrays["corrupted"].any()


def test_erroneous_values_reuse_the_dissertations_corruption(tmp_path, one_worker):
    written = write_dataset(tmp_path / "bad.data", one_worker, 11, MIX, error_rate=0.03)
    back = read_lp(written.data)
    arrays = np.load(written.arrays)
    changed = back.windows != arrays["clean_windows"]
    assert written.corrupted == round(0.03 * back.windows.size)
    assert np.all(changed <= arrays["corrupted"]), "only the corrupted entries differ"
    with pytest.raises(UserError, match="--errors"):
        write_dataset(tmp_path / "worse.data", one_worker, 11, MIX, error_rate=0.05)


def test_one_instance_replays_alone(one_worker):
    again = replay(11, 5, 8, MIX)
    np.testing.assert_array_equal(again.window, one_worker[5].window)
    assert again.params == one_worker[5].params
    with pytest.raises(UserError, match="--only"):
        replay(11, 8, 8, MIX)


def test_command_line(tmp_path, celltwin):
    out = tmp_path / "cli.data"
    done = celltwin("dataset", "lp1", "--instances", "2", "--seed", "1", "--mix", "normal=1,obstruction=1", "--out", out)
    assert done.returncode == 0, done.stderr
    assert "wrote 2 instances (normal 1, collision 0, fr_collision 0, obstruction 1)" in done.stdout
    assert len(read_lp(out)) == 2 and (tmp_path / "cli.data.npz").is_file()
    bad = celltwin("dataset", "lp1", "--instances", "2", "--mix", "normal=two", "--out", out)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0
    assert "error: --mix: 'normal=two': the weight 'two' is not an integer" in bad.stderr


def test_compare_statistics_and_sim_to_real(tmp_path, one_worker):
    from missions.cli_lp1 import compare_lines
    from missions.evaluation.lp1 import class_stats, sim_to_real

    ramp = np.zeros((2, 15, 6)) + [-1, -1, 62, -3, -1, 0]
    ramp[:, :, 2] -= np.arange(15) * 10  # Fz falls 10 counts a sample: peak at the last, 140 counts
    stats = class_stats(ramp)
    assert list(stats.t_peak) == [14, 14] and stats.peak_f[0] == pytest.approx(140)
    ramp[1, :, 2] -= 25  # the second window starts 25 counts from rest
    assert list(class_stats(ramp).onset_f) == pytest.approx([0, 25])
    assert stats.signs.split()[2] == "Fz-" and stats.signs.split()[0] == "Fx0"
    _, written = _bytes(tmp_path, "twin.data", one_worker)
    data = read_lp(written.data)
    lines = compare_lines(data, data)
    assert lines[0] == "normal: real 2, twin 2" and all("NO" not in line for line in lines)
    accuracy, recall = sim_to_real(written.data, written.data, "features_extra_trees")
    assert accuracy == 1.0 and set(recall) == {"normal", "collision", "fr_collision", "obstruction"}


def test_telling_real_from_twin_apart():
    from missions.evaluation.lp1 import telling_apart
    from predictor.datasets import LPDataset

    rng = np.random.default_rng(5)

    def windows(n, fz_drop):
        w = rng.normal(0, 3, (n, 15, 6)) + [0, 0, 60, 0, 0, 0]
        w[:, :, 2] -= np.arange(15) * fz_drop  # an obstruction-like fall of Fz
        return np.round(w).astype(np.int64)

    labels = ("obstruction",) * 30
    real = LPDataset(windows(30, 10.0), labels)
    alike = LPDataset(windows(30, 10.0), labels)  # the same process: cannot be told apart
    unlike = LPDataset(windows(30, 14.0), labels)  # falls 40% faster
    a, b = telling_apart(real, alike)["obstruction"], telling_apart(real, unlike)["obstruction"]
    assert a < 0.75 and b > 0.95, (a, b)
    assert telling_apart(real, alike)["normal"] is None  # no normal windows on either side
