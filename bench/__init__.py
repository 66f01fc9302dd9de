"""``ahfd bench``: the evaluation benchmark of AHFD against classical detectors.

Two protocols, one matcher and one RANSAC for every method:

- synthetic (the paper's Table 1): source images and transformed copies with
  exact homographies (:mod:`bench.transforms`);
- real: pairs with ground-truth homographies from a manifest.

:func:`bench.run.run_bench` turns a :class:`bench.run.BenchConfig` into a
:class:`bench.run.BenchReport`; :mod:`bench.report` writes tables, JSON and
figures; :mod:`bench.cli` is the command line. Metric definitions are in
``docs/metrics.md`` and their code in :mod:`bench.metrics`.
"""

from .methods import METHODS
from .run import BenchConfig, BenchReport, PairResult, Skipped, run_bench

__all__ = ["METHODS", "BenchConfig", "BenchReport", "PairResult", "Skipped", "run_bench"]
