"""celltwin: faults on streams and their ground truth.

Importing the package registers every fault model (:mod:`faults.models`); missions name them
by registry name (:data:`faults.registry.FAULTS`).
"""

from faults import models  # noqa: F401  (registers the fault models)
from faults.layer import FaultLayer, FaultSpec
from faults.registry import FAULTS, register_fault

__all__ = ["FAULTS", "FaultLayer", "FaultSpec", "register_fault"]
