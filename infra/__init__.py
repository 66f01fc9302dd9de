"""Application infrastructure: what the stitching, registration and evaluation layers share.

Nothing here is detector code, and the detector (:mod:`ahfd`) imports nothing from here.

- :mod:`infra.io`: reading image files as OpenCV shows them, with errors naming the file.
- :mod:`infra.output`: atomic outputs (images, JSON, arrays).
- :mod:`infra.timing`: stage timers.
- :mod:`infra.cluster`: Dask clients for batch work (extra ``[batch]``).
- :mod:`infra.extras`: the one-line error for a missing optional dependency.
- :mod:`infra.rerun_observer`, :mod:`infra.rerun_worker`: the rerun sink (extra ``[rerun]``).
- :mod:`infra.visuals`: drawing helpers the application's observer hooks share.

Modules are imported on use; importing this package loads none of them.
"""
