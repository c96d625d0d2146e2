"""Stage 2: fit machine functions (docs/formats.md section 3) from CFD-DEM collision logs.

Public API::

    from fitting import fit_logs, FitOptions, read_log
    doc = fit_logs(["case_a/collisions.parquet"], options=FitOptions(seed=1))

Command line: ``fitting fit LOG... --out MF.json`` and ``fitting report MF.json --out SHEET.png``.
"""
from predictor.provenance import PROJECT_VERSION as __version__

from fitting.logs import read_log
from fitting.machine_functions import FitOptions, fit_logs

__all__ = ["fit_logs", "FitOptions", "read_log", "__version__"]
