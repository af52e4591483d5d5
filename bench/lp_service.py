"""The service's default window classifiers of the five UCI problems against the real files.

Protocol (one invocation):

1. **Models**: each problem's shipped default (:data:`predictor.bundled.DEFAULT_PROBLEM_MODELS`,
   built by ``celltwin grasp-model --problem N`` from twin data only: the recipe's generation
   seeds, the problem's own mix, fit seed 0; :data:`missions.grasp_model.RECIPES`), as the
   service masker loads it with the default settings (``problem_models`` not named).
2. **Sim-to-real**: every window of the whole real ``lpN.data`` (no split: nothing of it was
   trained on) replayed sample by sample through that service under the phase that serves the
   problem (:func:`missions.evaluation.grasps.lp_replay`: the window triggered at its first
   sample, the onset the real robot chose); the headline is the accuracy of the problem's
   verdicts, with per-class recall and the confusion. The model's own prediction on the file is
   computed beside it and the two must agree window for window (``replay_matches_model``).
   One shipped model per problem: no repeats (the build is deterministic).
3. **In the loop**: the bundled ``transfer_campaign`` (approach, transfer and place episodes in
   one world, the arm's phase shared with the service) at ``--campaign-seeds`` (default: the
   mission's own, 11), ``mode: mask``, learning on, the service with its default classifiers;
   per problem, the accuracy of its verdicts as the service pairs them with the staged outcomes
   (:func:`missions.evaluation.grasps.lp_campaign`: an outcome whose phase opened no window
   reads as the problem's no-failure class), and how many outcomes had a window.

Each headline figure is printed on a line of its own (``lp2 sim-to-real: 63.83%``); ``--json
FILE`` writes them all with the protocol, each model's digest and the machine's load average
(``os.getloadavg()``) at the start and the end.

    python bench/lp_service.py [--data DIR] [--problems 1 2 3 4 5] [--campaign-seeds 11 ...] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from common.errors import UserError  # noqa: E402
from missions.evaluation.grasps import REPLAY_PHASES, lp_campaign, lp_replay  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.grasp_model import RECIPES  # noqa: E402
from missions.runner import load_mission  # noqa: E402
from predictor.bundled import DEFAULT_PROBLEM_MODELS  # noqa: E402
from predictor.datasets import read_lp, resolve_data_path  # noqa: E402
from predictor.maskers import MASKERS  # noqa: E402
from predictor.modelio import read_metadata  # noqa: E402
from predictor.service.grasp_problems import PROBLEM_CLASSES  # noqa: E402


def problem_figures(problem: int, data: Path) -> dict:
    """The shipped default of ``problem`` on the real file ``data``: accuracy, per-class recall,
    confusion, through the service and by the model alone."""
    real = read_lp(data)
    service = MASKERS["service"]({"model": None})
    started = time.perf_counter()
    said = lp_replay(service, real.windows, problem)
    wall = time.perf_counter() - started
    model = service.watcher("arm/wrench").classifiers.get(problem)
    own = [model.classes[i] for i in model.predict_proba(real.windows).argmax(axis=1)]
    classes = PROBLEM_CLASSES[problem]
    truth = list(real.labels)
    recall = {c: float(np.mean([s == c for s, t in zip(said, truth) if t == c])) for c in classes if c in truth}
    confusion = {t: {p: sum(1 for s, u in zip(said, truth) if u == t and s == p) for p in classes} for t in classes
                 if t in truth}
    meta = read_metadata(DEFAULT_PROBLEM_MODELS[problem])
    return {"accuracy": float(np.mean([s == t for s, t in zip(said, truth)])), "windows": len(truth),
            "recall": recall, "confusion": confusion, "replay_matches_model": said == own,
            "replay_s_per_window": wall / len(truth), "phase": REPLAY_PHASES[problem],
            "model": {"file": DEFAULT_PROBLEM_MODELS[problem].name, "digest": meta["digest"],
                      "kind": meta["content"]["kind"], "training_data": meta["extra"]["training_data"],
                      "n_instances": meta["extra"]["n_instances"], "counts": meta["extra"]["counts"],
                      "recipe": meta["extra"]["recipe"]}}


def campaign_section(seeds: list[int] | None) -> dict:
    """The bundled transfer_campaign in the loop: per problem, accuracy and per-class recall."""
    mission = load_mission(bundled("transfer_campaign"))
    seeds = [mission.seed] if seeds is None else seeds
    started = time.perf_counter()
    run = lp_campaign(mission, seeds)
    out = {"seeds": seeds, "wall_s": time.perf_counter() - started, "problems": {}}
    for n, truth in sorted(run["true"].items()):
        said = run["pred"][n]
        recall = {c: float(np.mean([s == c for s, t in zip(said, truth) if t == c])) for c in dict.fromkeys(truth)}
        f = out["problems"][n] = {"accuracy": float(np.mean([s == t for s, t in zip(said, truth)])),
                                  "outcomes": len(truth), "windows": int(sum(run["windows"][n])), "recall": recall}
        print(f"transfer_campaign lp{n} in-loop: {100 * f['accuracy']:.2f}%")
        print(f"  lp{n} outcomes {f['outcomes']}, with a window {f['windows']}; per-class recall: "
              + ", ".join(f"{c} {100 * r:.1f}%" for c, r in recall.items()))
    out["reports"] = run["reports"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=None, help="folder holding the real lp1.data .. lp5.data "
                                                     "(default: $CELLTWIN_UCI_DATA)")
    parser.add_argument("--problems", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--campaign-seeds", type=int, nargs="*", default=None,
                        help="seeds of the bundled transfer_campaign in the loop (default: its own; none: skip)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures and the protocol here")
    args = parser.parse_args()
    load_start = os.getloadavg()
    out: dict = {"protocol": {"train": "twin data only (each problem's recipe)", "test": "the whole real lpN.data",
                              "repeats": 1, "fit_seed": {n: RECIPES[n].fit_seed for n in args.problems},
                              "generation_seeds": {n: list(RECIPES[n].seeds) for n in args.problems},
                              "load_average_start": load_start}, "problems": {}}
    try:
        for n in args.problems:
            if n not in PROBLEM_CLASSES:
                raise UserError(f"--problems: {n} is not one of 1, 2, 3, 4, 5")
            f = out["problems"][n] = problem_figures(n, resolve_data_path(args.data, f"lp{n}.data", "--data"))
            print(f"lp{n} sim-to-real: {100 * f['accuracy']:.2f}%")
            print(f"  lp{n} windows: {f['windows']}; per-class recall: "
                  + ", ".join(f"{c} {100 * r:.1f}%" for c, r in f["recall"].items()))
            print(f"  lp{n} service replay matches the model on the file: {'yes' if f['replay_matches_model'] else 'NO'}")
        if args.campaign_seeds != []:
            out["campaign"] = campaign_section(args.campaign_seeds)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    out["protocol"]["load_average_end"] = os.getloadavg()
    print(f"load average {load_start[0]:.1f} -> {out['protocol']['load_average_end'][0]:.1f} on {os.cpu_count()} cores")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
