"""Model files shipped with the package.

:data:`DEFAULT_GRASP_MODEL` is the grasp classifier every run with an arm uses unless it names
another: a window classifier fitted from twin data only, written by ``celltwin grasp-model``
(:mod:`missions.grasp_model` holds its recipe). :data:`DEFAULT_PROBLEM_MODELS` holds it as
problem 1's beside the classifiers of UCI problems 2 to 5, fitted the same way on each
problem's twin episodes (``celltwin grasp-model --problem N``), read when the arm's skill phase
first names their problem.

:data:`DEFAULT_SERVICE_MODEL` is the service model every mission with the predictor service
starts from unless it names another (``model: default``, the default of
:attr:`predictor.service.settings.ServiceSettings.model`): the IR watcher's warm start, fitted
from twin data only, written by ``celltwin service-model`` (:mod:`missions.service_model`
holds its recipe). It holds learned arrays only; the settings are the code's and the mission's.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_GRASP_MODEL", "DEFAULT_PROBLEM_MODELS", "DEFAULT_SERVICE_MODEL"]

DEFAULT_GRASP_MODEL = Path(__file__).with_name("grasp_twin_forest.npz")
"""The default grasp classifier's model file."""
DEFAULT_PROBLEM_MODELS = {1: DEFAULT_GRASP_MODEL,
                          **{n: Path(__file__).with_name(f"lp{n}_twin_forest.npz") for n in (2, 3, 4, 5)}}
"""Each UCI problem's default window classifier file, by problem number."""
DEFAULT_SERVICE_MODEL = Path(__file__).with_name("service_ir_twin.npz")
"""The default service model's file (the IR warm start)."""
