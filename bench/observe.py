"""What the benchmark shows to an :class:`~ahfd.observe.Observer` (entity paths in ``docs/rerun.md``).

:func:`bench.run.run_bench` logs from the client side, as results arrive (pairs run
in-process or on Dask workers, in any order):

- :func:`log_plan` once, before the first pair: the ``bench/pairs`` table (step k of
  the ``pair`` timeline is the pair of plan index k);
- :func:`log_outcome` per finished pair: every metric of every method as
  ``bench/<metric>/<method>`` scalars at that pair's step, so that one plot per
  metric compares the methods' curves;
- :func:`log_skipped` at the end, when something was skipped.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from ahfd.observe import Observer

from .metrics import PairMetrics
from .plan import PairTask
from .results import PairOutcome, PairResult, Skipped

__all__ = ["METRICS", "bench_blueprint", "log_outcome", "log_plan", "log_skipped", "metric_values"]

#: Logged per method and pair: every :class:`~bench.metrics.PairMetrics` field, then the
#: wall and CPU seconds of detect + describe both images + match.
METRICS: tuple[str, ...] = (*(f.name for f in dataclasses.fields(PairMetrics)), "seconds", "cpu_seconds")
#: The metrics the default layout plots first (the others follow).
FIRST = ("corner_error", "inliers", "matches", "repeatability", "accuracy", "recall", "seconds")


def metric_values(row: PairResult) -> dict[str, float]:
    """``{metric: value}`` of one :class:`~bench.results.PairResult`, in :data:`METRICS` order.

    Non-finite values (``corner_error`` without a homography, ``localisation_error``
    without a correct match) are left out: a plot shows a gap there.
    """
    values = {f.name: float(getattr(row.metrics, f.name)) for f in dataclasses.fields(PairMetrics)}
    values["seconds"] = float(row.timing.pair)
    values["cpu_seconds"] = float(row.timing.cpu_pair)
    return {k: v for k, v in values.items() if math.isfinite(v)}


def log_plan(observer: Observer, tasks: Sequence[PairTask], methods: Sequence[str]) -> None:
    """The ``bench/pairs`` table: step, protocol, pair and group of every planned pair.

    Parameters
    ----------
    observer : Observer
    tasks : sequence of PairTask
    methods : sequence of str
    """
    if not observer.enabled:
        return
    lines = [
        "### Benchmark pairs",
        "",
        f"Methods: {', '.join(methods)}. Step k of the `pair` timeline is pair k.",
        "",
        "| pair | protocol | name | group |",
        "| --- | --- | --- | --- |",
        *(f"| {t.index} | {t.protocol} | {t.name} | {t.group} |" for t in tasks),
    ]
    observer.text("bench/pairs", "\n".join(lines) + "\n")


def log_outcome(observer: Observer, task: PairTask, outcome: PairOutcome) -> None:
    """Every metric of every method of one finished pair, at step ``task.index`` of ``pair``.

    Parameters
    ----------
    observer : Observer
    task : PairTask
    outcome : PairOutcome
    """
    if not observer.enabled:
        return
    for row in outcome.rows:
        for metric, value in metric_values(row).items():
            observer.series(f"bench/{metric}/{row.method}", "pair", [task.index], [value])


def log_skipped(observer: Observer, skipped: Sequence[Skipped]) -> None:
    """``bench/skipped``: what was not evaluated and why (nothing when the list is empty)."""
    if not observer.enabled or not skipped:
        return
    observer.text("bench/skipped", "### Skipped\n\n" + "\n".join(f"- {s.message()}" for s in skipped) + "\n")


def bench_blueprint() -> Any:
    """The default viewer layout of ``ahfd bench``: one plot per metric (a curve per method,
    on the ``pair`` timeline, which the time panel starts on), the pair table beside.

    Returns
    -------
    dict
        A layout description (``infra.rerun_observer.rrb``), built into a ``rerun.blueprint.Blueprint``
        where rerun is imported.
    """
    from infra.rerun_observer import rrb

    order = [*FIRST, *(m for m in METRICS if m not in FIRST)]
    plots = [
        rrb.TimeSeriesView(
            name=metric, origin=f"bench/{metric}", interaction=rrb.PlotInteraction(points_display="Always")
        )
        for metric in order
    ]
    texts = rrb.Tabs(
        rrb.TextDocumentView(name="pairs", origin="bench/pairs"),
        rrb.TextDocumentView(name="skipped", origin="bench/skipped"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Grid(*plots), texts, column_shares=[4, 1]),
        rrb.TimePanel(timeline="pair"),
        collapse_panels=False,
    )
