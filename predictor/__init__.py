"""The fast 1D attrition predictor: steady 1D gas-solid flow plus the Monte Carlo ODBA.

Public API::

    from predictor import load_layout, load_material, load_machine_functions, forecast
    fc = forecast(load_layout("line.toml"), load_material("m.toml"), load_machine_functions("mf.json"))
    fc.summary["result"]["breakage_rate"]

The predictor never imports the CFD-DEM stage; ``cfd_dem_cases`` imports its layout module.
"""
from .layout import Bend, Centreline, Layout, Straight, load_layout, parse_layout
from .machine_functions import MachineFunctions, load_machine_functions, parse_machine_functions
from .material import Material, load_material, parse_material
from .provenance import PROJECT_VERSION as __version__
from .validation import InputError


def forecast(*args, **kwargs):
    """Run one forecast (see :func:`predictor.forecast.forecast`)."""
    from .forecast import forecast as _forecast

    return _forecast(*args, **kwargs)


__all__ = ["Bend", "Centreline", "InputError", "Layout", "MachineFunctions", "Material", "Straight", "forecast",
           "load_layout", "load_machine_functions", "load_material", "parse_layout", "parse_machine_functions",
           "parse_material", "__version__"]
