"""Any LP problem from the families: the plan, the per-episode seeds and ids shared across
problems, the same bytes for one and two workers, the UCI round trip, each problem's labels in
the npz, and the errors of a problem no family serves or a family not there."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.errors import UserError
from faults.transfer_scenarios import DIRECTIONS, LP5_LABELS, TARGETS
from missions.datasets_lp import episode_id, generate, instance_seed, plan_tasks, run_instance, write_dataset
from missions.family_transfer import FAMILY
from missions.lp_problems import FAMILIES
from predictor.datasets import read_lp


def test_the_plan_follows_the_mix_with_each_scenario_numbered_in_a_seeded_order():
    tasks = plan_tasks(2, None, 5)
    mix = FAMILY.mix[2]
    assert len(tasks) == sum(mix.values())
    assert {s: sum(t.scenario == s for t in tasks) for s in mix} == mix
    for s, n in mix.items():
        assert sorted(t.ordinal for t in tasks if t.scenario == s) == list(range(n))
    assert [t.index for t in tasks] == list(range(len(tasks)))
    assert [t.scenario for t in tasks] == [t.scenario for t in plan_tasks(2, None, 5)]
    assert [t.scenario for t in tasks] != [t.scenario for t in plan_tasks(2, None, 6)]
    assert sum(t.scenario == "normal" for t in plan_tasks(2, 10, 0)) == 4  # 10 * 20 / 47 = 4.3
    assert instance_seed("transfer", 5, "normal", 0) != instance_seed("transfer", 5, "normal", 1)
    assert instance_seed("transfer", 5, "normal", 0) != instance_seed("transfer", 6, "normal", 0)


def test_the_same_episode_has_the_same_id_and_window_in_every_problem():
    lp2 = next(t for t in plan_tasks(2, 6, 1) if t.scenario == "normal" and t.ordinal == 0)
    lp3 = next(t for t in plan_tasks(3, 6, 1) if t.scenario == "normal" and t.ordinal == 0)
    assert episode_id(lp2.family, lp2.seed, lp2.scenario, lp2.ordinal) == episode_id(
        lp3.family, lp3.seed, lp3.scenario, lp3.ordinal)
    a, b = run_instance(lp2), run_instance(lp3)
    assert np.array_equal(a.window, b.window) and a.labels == b.labels == {2: "normal", 3: "ok", 5: "normal"}


@pytest.fixture(scope="module")
def lp2_one_worker():
    return generate(2, 5, 3, workers=1)


def test_same_bytes_for_one_and_two_workers_and_a_uci_round_trip(tmp_path, lp2_one_worker):
    one = write_dataset(tmp_path / "one.data", 2, lp2_one_worker, 3)
    two = write_dataset(tmp_path / "two.data", 2, generate(2, 5, 3, workers=2), 3)
    assert one.data.read_bytes() == two.data.read_bytes()
    back = read_lp(one.data)
    assert np.array_equal(back.windows, np.stack([r.window for r in lp2_one_worker]))
    assert list(back.labels) == [r.labels[2] for r in lp2_one_worker]
    assert one.counts == {c: list(back.labels).count(c) for c in one.counts} and sum(one.counts.values()) == 5


def test_the_arrays_carry_every_problem_label_of_each_episode(tmp_path, lp2_one_worker):
    written = write_dataset(tmp_path / "lp2.data", 2, lp2_one_worker, 3)
    z = np.load(written.arrays)
    tasks = plan_tasks(2, 5, 3)
    assert list(z["ids"]) == [episode_id(t.family, t.seed, t.scenario, t.ordinal) for t in tasks]
    assert set(z["families"]) == {"transfer"} and list(z["scenarios"]) == [t.scenario for t in tasks]
    assert list(z["labels_lp1"]) == list(z["labels_lp4"]) == [""] * 5
    for lp2, lp3, lp5, scenario, text in zip(z["labels_lp2"], z["labels_lp3"], z["labels_lp5"], z["scenarios"],
                                             z["params"]):
        params = json.loads(text)
        assert lp2 == scenario
        if lp2 == "normal":
            assert (lp3, lp5) == ("ok", "normal") and "target" not in params
        else:  # what was staged: the direction gives the LP2 class, the target the LP5 class
            assert lp2 == f"{DIRECTIONS[int(params['direction'])]}_col"
            assert lp5 == LP5_LABELS[TARGETS[int(params["target"])]]
            assert lp3 in ("ok", "slightly_moved", "moved", "lost")
    assert list(z["instance_seeds"]) == [instance_seed(t.family, t.seed, t.scenario, t.ordinal) for t in tasks]


def test_a_problem_no_family_serves_or_a_family_not_there_is_a_clear_error(monkeypatch):
    with pytest.raises(UserError, match="--problem: 7 is not one of 1, 2, 3, 4, 5"):
        plan_tasks(7, None, 0)
    with pytest.raises(UserError, match="--instances: must be at least 1"):
        plan_tasks(2, 0, 0)
    monkeypatch.setattr(FAMILIES, "_items", dict(FAMILIES._items))  # the place family's module not there
    FAMILIES.remove("place")
    FAMILIES.declare("place", "missions.no_such_family:FAMILY")
    with pytest.raises(UserError, match="'place' family, which serves it, is not available"):
        plan_tasks(5, None, 0)
    assert len(plan_tasks(3, None, 0)) == sum(FAMILY.mix[3].values())


@pytest.mark.parametrize("args, message", [
    (("--problem", "0"), "error: --problem: 0 is not one of 1, 2, 3, 4, 5 (the UCI LP problems)"),
    (("--problem", "two"), "error: --problem: 'two' is not a whole number"),
    (("--problem", "2", "--instances", "0"), "error: --instances: must be at least 1, got 0"),
    (("--problem", "2", "--backend", "slurm"), "error: --backend: 'slurm' is not one of local, ray"),
])
def test_bad_arguments_are_one_clear_error(tmp_path, celltwin, args, message):
    done = celltwin("dataset", "lp", *args, "--out", tmp_path / "x.data")
    assert done.returncode == 2 and done.stderr.strip() == message, done.stderr


def test_the_command_writes_the_file_and_prints_counts_and_rate(tmp_path, celltwin):
    done = celltwin("dataset", "lp", "--problem", "3", "--instances", "2", "--seed", "4", "--out", tmp_path / "lp3.data")
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert lines[0].startswith("wrote 2 instances of lp3 (ok ") and any(line.startswith("rate: ") for line in lines)
    assert len(read_lp(tmp_path / "lp3.data")) == 2


def test_problem_one_is_the_lp1_generators_file(tmp_path):
    from missions import datasets_lp1

    staged = generate(1, 2, 9)
    ours = write_dataset(tmp_path / "lp1.data", 1, staged, 9)
    theirs = datasets_lp1.write_dataset(tmp_path / "lp1_direct.data", datasets_lp1.generate(2, 9), 9)
    assert ours.data.read_bytes() == theirs.data.read_bytes() and ours.counts == theirs.counts
