"""Writers for other tools: NetCDF (:mod:`~granxr.io.export.netcdf`, the one NetCDF writer),
AMBER NetCDF (:mod:`~granxr.io.export.amber`), H5MD (:mod:`~granxr.io.export.h5md`), and the
helpers they share (``_common``)."""
