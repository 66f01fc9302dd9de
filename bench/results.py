"""What a benchmark run produces: typed frozen results, and :class:`Skipped` (what was not run, and why).

Workers return a :class:`PairOutcome` per pair (its :class:`PairResult` rows and
its skips); :func:`bench.run.run_bench` gathers them into a :class:`BenchReport`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .config import BenchConfig
from .metrics import PairMetrics

__all__ = ["BenchReport", "Environment", "PairOutcome", "PairResult", "Skipped", "Timing"]


@dataclass(frozen=True)
class Timing:
    """Seconds measured inside the worker: wall clock (``time.perf_counter``) and CPU (``time.process_time``).

    CPU time counts the worker process's threads only, so it is the figure
    that other load on a shared machine disturbs least; with one OpenCV
    thread it is close to the wall time of an idle machine.

    Attributes
    ----------
    detect1, detect2 : float
        Wall time of detect + describe of image 1 and image 2.
    match : float
        Wall time of the 2-NN search and ratio test.
    ransac : float
        Wall time of ``cv2.findHomography`` (not part of :attr:`pair`).
    cpu_detect1, cpu_detect2, cpu_match : float
        CPU time of the same steps.
    """

    detect1: float
    detect2: float
    match: float
    ransac: float
    cpu_detect1: float
    cpu_detect2: float
    cpu_match: float

    @property
    def pair(self) -> float:
        """Wall time of detect + describe both images + match."""
        return self.detect1 + self.detect2 + self.match

    @property
    def cpu_pair(self) -> float:
        """CPU time of detect + describe both images + match."""
        return self.cpu_detect1 + self.cpu_detect2 + self.cpu_match


@dataclass(frozen=True)
class PairResult:
    """One method on one pair.

    Attributes
    ----------
    protocol, pair, group : str
        As in :class:`bench.plan.PairTask` (``pair`` is its ``name``).
    method : str
        Registry name (:data:`bench.methods.METHODS`).
    size1, size2 : (int, int)
        (height, width) of the two images.
    descriptor_bytes : int
        Bytes per descriptor (0 when no keypoint was described).
    metrics : bench.metrics.PairMetrics
    timing : Timing
    """

    protocol: str
    pair: str
    group: str
    method: str
    size1: tuple[int, int]
    size2: tuple[int, int]
    descriptor_bytes: int
    metrics: PairMetrics
    timing: Timing


@dataclass(frozen=True)
class Skipped:
    """Something that was not evaluated, and why.

    Attributes
    ----------
    item : str
        Pair, manifest entry, source, file or method concerned.
    method : str or None
        The method, when only one method failed on ``item``.
    reason : str
        Why, for people (names the file, key or exception).
    """

    item: str
    method: str | None
    reason: str

    def message(self) -> str:
        """One line for people."""
        return f"{self.item}" + (f" [{self.method}]" if self.method else "") + f": {self.reason}"


@dataclass(frozen=True)
class PairOutcome:
    """What a task returns: its rows, what it skipped, and the OpenCV threads it ran with.

    Attributes
    ----------
    rows : tuple of PairResult
        One per method that ran, in the order they ran.
    skipped : tuple of Skipped
        The pair (it could not be built) or the methods that failed on it.
    cv_threads : int
        ``cv2.getNumThreads()`` in the worker while timing.
    """

    rows: tuple[PairResult, ...]
    skipped: tuple[Skipped, ...]
    cv_threads: int


@dataclass(frozen=True)
class Environment:
    """Where the driver ran (workers may differ on a remote cluster).

    Attributes
    ----------
    python, platform : str
    cpu_count : int
    ahfd_source : str
        First 12 hex digits of the SHA-256 of ``ahfd/*.py`` (the detector code that ran,
        as the package version does not change while it is developed).
    load_average : (float, float, float)
        ``os.getloadavg()`` when the run started (other work on the machine
        slows every method's timing).
    versions : tuple of (str, str)
        Package name and version.
    """

    python: str
    platform: str
    cpu_count: int
    ahfd_source: str
    load_average: tuple[float, float, float]
    versions: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class BenchReport:
    """The result of :func:`bench.run.run_bench`.

    Attributes
    ----------
    config : BenchConfig
    methods : tuple of str
        Methods that ran (known names of ``config.methods``, in order).
    rows : tuple of PairResult
        Sorted by protocol, pair and method.
    skipped : tuple of Skipped
    tasks : int
        Pairs planned.
    execution : str
        ``"in-process"``, ``"local Dask cluster"`` or ``"Dask scheduler <address>"``.
    at_once : int
        Pairs that ran at the same time at most (worker threads).
    cv_threads : int
        ``cv2.getNumThreads()`` inside the workers while timing (-1 if no task ran).
    started : str
        ISO 8601 UTC start time.
    wall_time : float
        Seconds for the whole run, including cluster start-up.
    environment : Environment
    """

    config: BenchConfig
    methods: tuple[str, ...]
    rows: tuple[PairResult, ...]
    skipped: tuple[Skipped, ...]
    tasks: int
    execution: str
    at_once: int
    cv_threads: int
    started: str
    wall_time: float
    environment: Environment = field(repr=False)
