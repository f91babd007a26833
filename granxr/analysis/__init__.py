"""Pure analysis functions: xarray objects in, xarray objects out. No file formats here."""
