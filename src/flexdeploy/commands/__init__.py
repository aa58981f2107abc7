"""Sub-commands of the ``flexdeploy`` CLI: one module each, with ``register(subparsers)``.

A module's ``register`` adds its parser and sets ``func`` (a handler taking the parsed
arguments and returning the exit code). Handlers import heavy modules (matplotlib, xarray)
lazily, so that ``flexdeploy run`` starts fast. Handlers raise
:class:`~flexdeploy.model.ConfigError` for bad input (exit 2, one line).
"""

COMMANDS = ("run", "plot", "animate", "modes", "calibrate", "paper", "sweep")
