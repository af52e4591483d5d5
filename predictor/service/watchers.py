"""The built-in watchers: importing this module registers each under its name in
:data:`~predictor.service.protocol.WATCHERS`.

=================  ===========================================  ======================
name               watches                                      module
=================  ===========================================  ======================
``ir``             the IR ring (``agv/ir``)                     :mod:`~predictor.service.ir`
``wrench``         the wrist wrench (``arm/wrench``): sensor    :mod:`~predictor.service.wrench`
                   faults, and grasps through the monitor
``grasp``          the wrist wrench: grasps only                :mod:`~predictor.service.grasp_monitor`
``command``        a command (``arm/joint_cmd``)                :mod:`~predictor.service.command`
``wheel_command``  the wheel commands (``agv/wheel_cmd``)       :mod:`~predictor.service.wheel`
``counter``        a counter (``agv/encoders``)                 :mod:`~predictor.service.counter`
``history``        any stream, by its own history               :mod:`~predictor.service.history`
=================  ===========================================  ======================

A stream's watcher is named by its catalogue entry (:attr:`common.streams.Stream.watcher`), or
by a mission's ``ServiceSettings.watchers``.
"""

from __future__ import annotations

from predictor.service.command import CommandWatcher
from predictor.service.counter import StepWatcher
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.history import HistoryWatcher
from predictor.service.ir import IRWatcher
from predictor.service.protocol import WATCHERS, Watcher, none_failed, register_watcher
from predictor.service.wheel import WheelCommandWatcher
from predictor.service.wrench import WrenchWatcher

__all__ = ["CommandWatcher", "GraspMonitor", "HistoryWatcher", "IRWatcher", "StepWatcher", "WATCHERS", "Watcher",
           "WheelCommandWatcher", "WrenchWatcher", "none_failed", "register_watcher"]
