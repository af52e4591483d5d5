"""bench/lp_generation_all.py with a stand-in generator of LP2 (no physics in the episodes): the
rates, the efficiency and the same-bytes check on 1 and 2 workers, the bare-stepping baseline, a
generator whose files differ by the number of workers caught, and a missing generator told."""

from __future__ import annotations

import json
import sys
import types

import numpy as np

import lp_generation_all as bench
from missions.lp_problems import PROBLEMS, Staged
from predictor.datasets import write_lp


def stand_in(differs: bool = False) -> types.ModuleType:
    """A module with ``generate`` and ``write_dataset`` of ``missions.datasets_lp``'s signatures:
    windows drawn from (seed, index), 2 physics steps an episode; with ``differs`` the windows
    depend on the number of workers."""
    module = types.ModuleType("missions.datasets_lp")
    classes = PROBLEMS[2].classes

    def generate(problem, instances, seed, workers=1, backend="local", progress=None, address=None):
        out = []
        for i in range(instances if instances is not None else 47):
            rng = np.random.default_rng([seed, i, workers if differs else 0])
            window = rng.integers(-50, 50, (15, 6))
            out.append(Staged(window, {problem: classes[i % len(classes)]}, "stand-in", {}, True, 2))
            if progress is not None:
                progress(1)
        return out

    def write_dataset(out, problem, results, seed):
        write_lp(out, np.stack([r.window for r in results]), [r.labels[problem] for r in results])
        with open(f"{out}.npz", "wb") as f:
            np.savez(f, seed=np.int64(seed), labels=np.array([r.labels[problem] for r in results]))

    module.generate, module.write_dataset = generate, write_dataset
    return module


def test_rates_efficiency_same_bytes_and_the_baseline(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "missions.datasets_lp", stand_in())
    out = tmp_path / "gen.json"
    assert bench.main(["--problem", "2", "--instances", "6", "--repeats", "2", "--json", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "LP2 generation, 6 instances (seed 0, 12 physics steps in the kept episodes)"
    assert any(line.startswith("same bytes on 1 and 2 workers: True") for line in lines)
    for head in ("rate 1 worker: ", "rate 2 workers: ", "parallel efficiency: ", "ratio to bare stepping: "):
        assert sum(line.startswith(head) for line in lines) == 1, head
    t = json.loads(out.read_text())
    assert t["problem"] == 2 and t["instances"] == 6 and len(t["pairs"]) == 2 and t["bare_ticks"] == 12
    middle = sorted(t["pairs"], key=lambda p: p["efficiency"])[0]
    assert t["efficiency"] == middle["efficiency"] == middle["seconds_1"] / (2 * middle["seconds_2"])
    assert t["rate_2_workers"] == 6 / middle["seconds_2"] and t["bare_rate"] == 6 / t["bare_seconds"]


def test_files_that_differ_by_the_number_of_workers_are_caught(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "missions.datasets_lp", stand_in(differs=True))
    assert bench.main(["--problem", "2", "--instances", "3", "--repeats", "1"]) == 2
    assert "the 2-worker run of pair 1 wrote other bytes than the first run" in capsys.readouterr().err


def test_a_missing_generator_is_told(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "missions.datasets_lp", None)  # what an import of an absent module meets
    assert bench.main(["--problem", "4"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --problem 4: missions.datasets_lp (the twin's generator of LP4) is not in this "
                          "checkout") and "Traceback" not in err
    assert bench.main(["--problem", "0"]) == 2 and "--problem: 0 is not one of 1" in capsys.readouterr().err
