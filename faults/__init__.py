"""celltwin: faults on streams and their ground truth.

Importing the package registers every fault model (:mod:`faults.models`); missions name them
by registry name (:data:`faults.registry.FAULTS`) and target them with fixed windows, random
schedules and k-of-n element draws (:mod:`faults.layer`). See docs/faults.md.
"""

from faults import models  # noqa: F401  (registers the fault models)
from faults.layer import FaultLayer, FaultSpec, KOfN, RandomSchedule
from faults.registry import FAULTS, fault_kinds, register_fault

__all__ = ["FAULTS", "FaultLayer", "FaultSpec", "KOfN", "RandomSchedule", "fault_kinds", "register_fault"]
