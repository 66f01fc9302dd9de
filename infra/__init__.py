"""Application infrastructure: what the stitching, registration and evaluation layers share.

Nothing here is detector code, and the detector (:mod:`ahfd`) imports nothing from here.

- :mod:`infra.io`: reading image files as OpenCV shows them, with errors naming the file.
- image files with their metadata (``docs/formats.md``): :mod:`infra.raster` (the front:
  ``read_raster``, ``write_raster``, ``lost_metadata``), :mod:`infra.meta` (``Georef``,
  ``ImageMeta``, ``Raster``), :mod:`infra.tiff` (TIFF, BigTIFF, OME-TIFF through tifffile),
  :mod:`infra.geotiff` (GeoTIFF and COG through rasterio, extra ``[geo]``) and
  :mod:`infra.orientation` (the EXIF/TIFF orientation tag).
- :mod:`infra.output`: atomic outputs (images, JSON, arrays).
- :mod:`infra.timing`: stage timers.
- :mod:`infra.cluster`: Dask clients for batch work (extra ``[batch]``).
- :mod:`infra.extras`: the one-line error for a missing optional dependency.
- the rerun sink (extra ``[rerun]``): :mod:`infra.rerun_observer` (the observers and
  ``open_observer``), :mod:`infra.rerun_spec` (``--rerun`` specs), :mod:`infra.rerun_blueprint`
  (layouts), :mod:`infra.rerun_process` (the logging process), :mod:`infra.rerun_worker` (what
  that process runs) and :mod:`infra.rerun_recording` (reading recordings back).

Modules are imported on use; importing this package loads none of them.
"""
