"""``ahfd bench``: the evaluation benchmark of AHFD against classical detectors.

Two protocols, one matcher and one RANSAC for every method:

- synthetic (the paper's Table 1): source images and transformed copies with
  exact homographies (:mod:`bench.transforms`);
- real: pairs with ground-truth homographies from a manifest.

The modules, in pipeline order: :mod:`bench.methods` (the table of compared
methods), :mod:`bench.config` (:class:`BenchConfig`), :mod:`bench.plan` (which
pairs), :mod:`bench.evaluate` (one pair, every method), :mod:`bench.metrics`,
:mod:`bench.results` (typed results), :mod:`bench.run` (:func:`run_bench`:
a :class:`BenchConfig` in, a :class:`BenchReport` out), :mod:`bench.tables`,
:mod:`bench.figures` and :mod:`bench.report` (writes tables, JSON and
figures); the command line is ``cli/commands/bench.py``. Metric definitions are in
``docs/metrics.md``.
"""

from .config import BenchConfig
from .methods import METHODS
from .results import BenchReport, PairResult, Skipped
from .run import run_bench

__all__ = ["METHODS", "BenchConfig", "BenchReport", "PairResult", "Skipped", "run_bench"]
