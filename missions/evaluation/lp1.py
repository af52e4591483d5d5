"""LP1 from the twin against the real file: :mod:`missions.evaluation.lp` at problem 1, its
default (the names are the same; every function there takes ``problem=1`` unless told)."""

from __future__ import annotations

from missions.evaluation.lp import (DEFAULT_MODEL, FIGURES, REST, SAMPLE_MS, ClassComparison, ClassStats,
                                    class_stats, compare_classes, plot_windows, sim_to_real, telling_apart,
                                    windows_figure)

__all__ = ["DEFAULT_MODEL", "FIGURES", "REST", "ClassComparison", "ClassStats", "class_stats", "compare_classes",
           "SAMPLE_MS", "plot_windows", "sim_to_real", "telling_apart", "windows_figure"]
