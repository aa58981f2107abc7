"""flexdeploy: deployment of planar multi-link flexible structures with latching hinges.

Public API::

    from flexdeploy import load_model, simulate, load
    model, title = load_model()              # the embedded paper benchmark
    result = simulate(model)                 # -> Result (no files)
    result.write("out/")                     # timeseries.csv, events.csv, summary.json, ...
"""

__version__ = "0.1.0"

from .chain import Chain  # noqa: E402
from .config import PRESETS, apply_overrides, load_model, model_from_dict, model_to_dict  # noqa: E402
from .model import ConfigError, Joint, Link, Mesh, Model, Output, Solver  # noqa: E402
from .results import Result, column_names, load  # noqa: E402
from .simulate import SimulationError, simulate  # noqa: E402

__all__ = [
    "Chain", "ConfigError", "Joint", "Link", "Mesh", "Model", "Output", "PRESETS", "Result",
    "SimulationError", "Solver", "__version__", "apply_overrides", "column_names", "load",
    "load_model", "model_from_dict", "model_to_dict", "simulate",
]
