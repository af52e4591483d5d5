"""Evaluation as a library: what the command line, the benchmarks and the tests call to run
the predictor service in a mission, replay datasets through it, and score what it did.

- :mod:`missions.evaluation.loop`: :func:`evaluate` (a mission with the service as its masker
  in a given mode, scored per stream from the Twin's records), :func:`score_stream`,
  :func:`pool` (several runs' counts), :func:`with_changes` (a mission at another seed or with
  a few keys changed), and the sink, fault tap, masker wrapper and hooks it composes;
- :mod:`missions.evaluation.agv`: an IR dataset replayed, the IR ring and the wheel commands in
  the loop over seeds, slow faults, the drift mission's prequential recall;
- :mod:`missions.evaluation.grasps`: LP windows replayed, cross-validation on an LP file, the
  staged grasp episodes and a campaign's approaches with the service as the masker;
- :mod:`missions.evaluation.lp`: a twin LP file against the real file of its problem, LP1 ..
  LP5 (statistics, telling apart, the sim-to-real score); :mod:`missions.evaluation.lp1`, the
  same at LP1;
- :mod:`missions.evaluation.timing`: observe times outside the loop, and the filterpy baseline;
"""

from missions.evaluation.loop import (SCORED, MapExpectation, NoiseFree, StageRecorder, TimedMasker, TruthTap,
                                      detectable_values, evaluate, model_path, pool, score_stream, service_of,
                                      with_changes)

__all__ = ["SCORED", "MapExpectation", "NoiseFree", "StageRecorder", "TimedMasker", "TruthTap", "detectable_values",
           "evaluate", "model_path", "pool", "score_stream", "service_of", "with_changes"]
