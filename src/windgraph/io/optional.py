"""Optional dependencies, imported when a feature needs them."""

from __future__ import annotations

import importlib
from types import ModuleType

from .._compiled import MissingDependencyError

#: The extra of windgraph that installs each optional module.
EXTRA_OF = {"pyproj": "geo", "xarray": "geo", "netCDF4": "geo", "h5netcdf": "geo",
            "matplotlib": "plot"}


def require(module: str, feature: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependencyError` naming the extra."""
    try:
        return importlib.import_module(module)
    except ImportError:
        extra = EXTRA_OF.get(module, "geo")
        raise MissingDependencyError(
            f"{feature} needs {module}, which is not installed; install the '{extra}' "
            f"extra: pip install 'windgraph[{extra}]'") from None
