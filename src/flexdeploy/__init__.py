"""flexdeploy: deployment of planar multi-link flexible structures with latching hinges.

Public API::

    from flexdeploy import load_model, simulate, load
    model, title = load_model()              # the embedded paper benchmark
    result = simulate(model)                 # -> Result (no files)
    result.write("out/")                     # timeseries.csv, events.csv, summary.json, ...
    table = sweep("examples/monte_carlo_tolerances.toml", out="mc/")  # many cases on Dask -> Dataset
"""

__version__ = "0.1.0"

from .chain import Chain  # noqa: E402
from .config import PRESETS, apply_overrides, load_model, model_from_dict, model_to_dict  # noqa: E402
from .model import ConfigError, Joint, Link, Mesh, Model, Output, Solver  # noqa: E402
from .results import Result, column_names, load  # noqa: E402
from .simulate import SimulationError, simulate  # noqa: E402


def sweep(path_or_dict, out="sweep", **options):
    """Run a sweep file on Dask; the table of cases as an xarray Dataset (docs/sweeps.md;
    the options are those of :func:`flexdeploy.sweep_run.sweep`). Imports dask only when called."""
    from .sweep_run import sweep as _sweep

    return _sweep(path_or_dict, out=out, **options)


def load_sweep(directory, grid=False):
    """A sweep directory's table (``sweep.nc``) as an xarray Dataset along ``case``;
    ``grid=True``: one dimension per parameter (:func:`flexdeploy.sweep_table.load_sweep`)."""
    from .sweep_table import load_sweep as _load_sweep

    return _load_sweep(directory, grid=grid)

__all__ = [
    "Chain", "ConfigError", "Joint", "Link", "Mesh", "Model", "Output", "PRESETS", "Result",
    "SimulationError", "Solver", "__version__", "apply_overrides", "column_names", "load",
    "load_model", "load_sweep", "model_from_dict", "model_to_dict", "simulate", "sweep",
]
