"""Sweep files: reading and checking a sweep TOML, and generating its cases.

A sweep file (see docs/sweeps.md) names a base configuration (a preset or a config TOML
path relative to the sweep file), fixed ``--set`` overrides, a ``mode`` and a list of
``[[parameters]]``, each a key that ``flexdeploy run --set`` accepts::

    mode = "grid" | "zip" | "monte-carlo" | "latin-hypercube"
    samples, seed                      # monte-carlo and latin-hypercube only
    [[parameters]] key = "...", values = [...]  or  start, stop, num      (grid, zip)
                   distribution = "normal" (mean, std) | "uniform" (low, high)
                                | "truncnorm" (mean, std, low, high)     (monte-carlo, LHS)

Everything about a file is checked here, before any case runs: a bad file raises
:class:`~flexdeploy.model.ConfigError` (one line naming the field, the value and what is
allowed). The cases are a pure function of the file: the same file and seed give the same
values in the same order whatever runs them.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import PRESETS, apply_overrides, model_from_dict, model_to_dict, preset_dict, read_toml
from .model import ConfigError

MODES = ("grid", "zip", "monte-carlo", "latin-hypercube")
RANDOM_MODES = ("monte-carlo", "latin-hypercube")
DISTRIBUTIONS = {"normal": ("mean", "std"), "uniform": ("low", "high"),
                 "truncnorm": ("mean", "std", "low", "high")}
_TOP_KEYS = ("title", "base", "set", "mode", "samples", "seed", "parameters")
_LIST_KEYS = ("values", "start", "stop", "num")
_PARAM_KEYS = ("key", *_LIST_KEYS, "distribution", "mean", "std", "low", "high")


@dataclass(frozen=True)
class Parameter:
    """One swept configuration key: ``values`` (grid, zip) or a distribution (random modes)."""

    key: str
    values: tuple[Any, ...] | None = None
    distribution: str | None = None
    mean: float | None = None
    std: float | None = None
    low: float | None = None
    high: float | None = None

    def inverse_cdf(self, u: np.ndarray) -> np.ndarray:
        """The distribution's quantiles at probabilities ``u`` (latin-hypercube)."""
        from scipy import stats

        if self.distribution == "normal":
            return stats.norm.ppf(u, loc=self.mean, scale=self.std)
        if self.distribution == "uniform":
            return self.low + u * (self.high - self.low)
        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        return stats.truncnorm.ppf(u, a, b, loc=self.mean, scale=self.std)

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` independent draws from ``rng`` (monte-carlo)."""
        from scipy import stats

        if self.distribution == "normal":
            return rng.normal(self.mean, self.std, n)
        if self.distribution == "uniform":
            return rng.uniform(self.low, self.high, n)
        a, b = (self.low - self.mean) / self.std, (self.high - self.mean) / self.std
        return stats.truncnorm.rvs(a, b, loc=self.mean, scale=self.std, size=n, random_state=rng)

    @property
    def center(self) -> Any:
        """A representative value (checks the key builds a model): the first listed value,
        the mean, or the middle of a uniform range."""
        if self.values is not None:
            return self.values[0]
        if self.distribution == "uniform":
            return 0.5 * (self.low + self.high)
        return self.mean


@dataclass(frozen=True)
class SweepSpec:
    """A checked sweep file. ``base_config`` is the base configuration with the fixed
    ``set`` overrides applied (plain TOML data); ``text`` the file as read."""

    title: str | None
    base: str
    fixed: tuple[str, ...]
    mode: str
    samples: int | None
    seed: int | None
    parameters: tuple[Parameter, ...]
    base_config: dict
    text: str
    source: str

    @property
    def keys(self) -> list[str]:
        return [p.key for p in self.parameters]

    def cases(self) -> list[tuple[Any, ...]]:
        """The parameter values of every case, in case order (see :func:`case_values`)."""
        return case_values(self)

    def overrides(self, values: tuple[Any, ...]) -> list[str]:
        """The ``--set`` overrides of one case."""
        return [f"{k}={toml_literal(v)}" for k, v in zip(self.keys, values)]

    def nominal(self) -> dict[str, Any]:
        """Each parameter's value in the base configuration (defaults filled in; ``None``
        where the base has no single value, as for ``joints.*`` keys over unequal joints)."""
        resolved = model_to_dict(model_from_dict(self.base_config))
        out: dict[str, Any] = {}
        for k in self.keys:
            parts = k.split(".")
            val = None
            if parts[0] in ("links", "joints"):
                rows = resolved[parts[0]] if parts[1] == "*" else [resolved[parts[0]][int(parts[1]) - 1]]
                vals = [r.get(parts[2]) for r in rows]
                val = vals[0] if all(v == vals[0] for v in vals) else None
            elif len(parts) == 2:
                val = resolved.get(parts[0], {}).get(parts[1])
            out[k] = val
        return out


def toml_literal(value: Any) -> str:
    """``value`` as the TOML text an override carries (floats round-trip exactly)."""
    import tomli_w

    if isinstance(value, np.generic):
        value = value.item()
    return tomli_w.dumps({"v": value}).strip()[len("v = "):]


def _err(source: str, field: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"{source}: {field}", value, allowed)


def _number(source: str, field: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _err(source, field, value, "must be a finite number")
    if positive and value <= 0:
        raise _err(source, field, value, "must be a finite number > 0")
    return float(value)


def _count(source: str, field: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise _err(source, field, value, f"must be an integer >= {lo}")
    return value


def _unknown_key(source: str, where: str, key: str, allowed: tuple[str, ...]) -> ConfigError:
    near = difflib.get_close_matches(key, allowed, n=1)
    hint = f'did you mean "{near[0]}"?' if near else "allowed: " + ", ".join(allowed)
    return _err(source, f"{where}{key}", key, f"unknown key; {hint}")


def _parameter(source: str, i: int, raw: Any, mode: str) -> Parameter:
    where = f"parameters[{i}]"
    if not isinstance(raw, dict):
        raise _err(source, where, raw, "must be a table ([[parameters]])")
    for k in raw:
        if k not in _PARAM_KEYS:
            raise _unknown_key(source, f"{where}.", k, _PARAM_KEYS)
    key = raw.get("key")
    if not isinstance(key, str) or not key:
        raise _err(source, f"{where}.key", key, "is required: a configuration key as for --set, "
                   "e.g. joints.2.spring_stiffness_nm_per_rad")
    if mode in RANDOM_MODES:
        for k in _LIST_KEYS:
            if k in raw:
                raise _err(source, f"{where}.{k}", raw[k], f'applies to grid and zip; mode "{mode}" '
                           "takes a distribution")
        dist = raw.get("distribution")
        if dist not in DISTRIBUTIONS:
            raise _err(source, f"{where}.distribution", dist,
                       "must be one of " + ", ".join(f'"{d}"' for d in DISTRIBUTIONS))
        needed = DISTRIBUTIONS[dist]
        for k in ("mean", "std", "low", "high"):
            if k in raw and k not in needed:
                raise _err(source, f"{where}.{k}", raw[k], f'is not a parameter of "{dist}" '
                           f"(it takes {', '.join(needed)})")
        for k in needed:
            if k not in raw:
                raise _err(source, f"{where}.{k}", None, f'is required by distribution "{dist}" '
                           f"({', '.join(needed)})")
        nums = {k: _number(source, f"{where}.{k}", raw[k], positive=(k == "std")) for k in needed}
        if "low" in nums and nums["low"] >= nums["high"]:
            raise _err(source, f"{where}.high", raw["high"], f"must be greater than low = {raw['low']!r}")
        return Parameter(key=key, distribution=dist, **nums)
    for k in ("distribution", "mean", "std", "low", "high"):
        if k in raw:
            raise _err(source, f"{where}.{k}", raw[k], f'applies to monte-carlo and latin-hypercube; '
                       f'mode "{mode}" takes values or start, stop, num')
    if "values" in raw:
        extra = [k for k in ("start", "stop", "num") if k in raw]
        if extra:
            raise _err(source, f"{where}.{extra[0]}", raw[extra[0]], "give either values or start, stop, num")
        vals = raw["values"]
        if not isinstance(vals, list) or not vals:
            raise _err(source, f"{where}.values", vals, "must be a non-empty list")
        if mode == "grid" and len({toml_literal(v) for v in vals}) < len(vals):
            raise _err(source, f"{where}.values", vals, "a grid lists each value once")
        return Parameter(key=key, values=tuple(vals))
    missing = [k for k in ("start", "stop", "num") if k not in raw]
    if len(missing) == 3:
        raise _err(source, f"{where}.values", None, "is required (or start, stop, num)")
    if missing:
        raise _err(source, f"{where}.{missing[0]}", None, "is required with start, stop, num (linspace)")
    start = _number(source, f"{where}.start", raw["start"])
    stop = _number(source, f"{where}.stop", raw["stop"])
    num = _count(source, f"{where}.num", raw["num"], 1)
    return Parameter(key=key, values=tuple(float(v) for v in np.linspace(start, stop, num)))


def _base_config(source: str, base: Any, directory: Path) -> dict:
    if not isinstance(base, str) or not base:
        raise _err(source, "base", base, f"must be a preset name ({', '.join(PRESETS)}) or a config TOML path")
    if base in PRESETS:
        return preset_dict(base)
    path = Path(base)
    if not path.is_absolute():
        path = directory / path
    if not path.exists():
        raise _err(source, "base", base, f"is neither a preset ({', '.join(PRESETS)}) nor an existing "
                   f"config TOML file ({path} not found)")
    try:
        return read_toml(path)
    except ConfigError as exc:
        raise _err(source, "base", base, f"{exc.allowed} ({path})") from None


def parse_sweep(data: dict, text: str, source: str = "sweep", directory: str | Path = ".") -> SweepSpec:
    """Check a parsed sweep file and return its :class:`SweepSpec` (``directory``: where a
    relative ``base`` path is looked up; ``source``: the name errors start with)."""
    if not isinstance(data, dict):
        raise _err(source, "sweep", data, "must be a TOML document")
    for k in data:
        if k not in _TOP_KEYS:
            raise _unknown_key(source, "", k, _TOP_KEYS)
    title = data.get("title")
    if title is not None and not isinstance(title, str):
        raise _err(source, "title", title, "must be a string")
    mode = data.get("mode", "grid")
    if mode not in MODES:
        raise _err(source, "mode", mode, "must be one of " + ", ".join(f'"{m}"' for m in MODES))
    samples = seed = None
    if mode in RANDOM_MODES:
        if "samples" not in data:
            raise _err(source, "samples", None, f'is required by mode "{mode}" (an integer >= 1)')
        if "seed" not in data:
            raise _err(source, "seed", None, f'is required by mode "{mode}" (an integer >= 0)')
        samples = _count(source, "samples", data["samples"], 1)
        seed = _count(source, "seed", data["seed"], 0)
    else:
        for k in ("samples", "seed"):
            if k in data:
                raise _err(source, k, data[k], f'applies to monte-carlo and latin-hypercube, not mode "{mode}"')
    fixed = data.get("set", [])
    if not isinstance(fixed, list) or not all(isinstance(s, str) for s in fixed):
        raise _err(source, "set", fixed, 'must be a list of "section.key=value" strings')
    raw_params = data.get("parameters")
    if not isinstance(raw_params, list) or not raw_params:
        raise _err(source, "parameters", raw_params, "at least one [[parameters]] table is required")
    params = tuple(_parameter(source, i, p, mode) for i, p in enumerate(raw_params, start=1))
    keys = [p.key for p in params]
    for i, k in enumerate(keys, start=1):
        if keys.index(k) != i - 1:
            raise _err(source, f"parameters[{i}].key", k, "is listed twice")
    if mode == "zip":
        n0 = len(params[0].values)
        for i, p in enumerate(params, start=1):
            if len(p.values) != n0:
                raise _err(source, f"parameters[{i}].values", list(p.values),
                           f"zip mode needs lists of equal length ({n0} values in parameters[1], {len(p.values)} here)")
    base_name = data.get("base", "paper-natural")
    base_raw = _base_config(source, base_name, Path(directory))
    try:
        base_config = apply_overrides(base_raw, list(fixed))
        model_from_dict(base_config)
    except ConfigError as exc:
        raise _err(source, f"set (on base {base_name})", exc.value, f"{exc.field}: {exc.allowed}") from None
    for i, p in enumerate(params, start=1):  # each key as --set would take it, at a representative value
        try:
            model_from_dict(apply_overrides(base_config, [f"{p.key}={toml_literal(p.center)}"]))
        except ConfigError as exc:
            raise _err(source, f"parameters[{i}].key", p.key, f"{exc.field} = {exc.value!r}: {exc.allowed}") from None
    return SweepSpec(title=title, base=base_name, fixed=tuple(fixed), mode=mode, samples=samples, seed=seed,
                     parameters=params, base_config=base_config, text=text, source=source)


def read_sweep(path_or_dict: str | Path | dict) -> SweepSpec:
    """A :class:`SweepSpec` from a sweep TOML file or its parsed data (a dict: ``base``
    paths are relative to the working directory)."""
    import tomli_w

    if isinstance(path_or_dict, dict):
        data = copy.deepcopy(path_or_dict)
        try:
            text = tomli_w.dumps(data)
        except (TypeError, ValueError) as exc:
            raise ConfigError("sweep", type(path_or_dict).__name__, f"cannot be written as TOML ({exc})") from None
        return parse_sweep(data, text, "sweep", Path.cwd())
    p = Path(path_or_dict)
    if p.is_dir():
        raise ConfigError("SWEEP", str(p), "is a directory, expected a sweep TOML file")
    data = read_toml(p)
    return parse_sweep(data, p.read_text("utf-8"), p.name, p.resolve().parent)


def case_values(spec: SweepSpec) -> list[tuple[Any, ...]]:
    """Every case's parameter values, in order.

    ``grid``: the cartesian product in the order the parameters are listed, the last
    varying fastest. ``zip``: the lists side by side. ``monte-carlo``: one
    ``numpy.random.default_rng(seed)``; ``samples`` draws of the first parameter, then of
    the second, ... ``latin-hypercube``: ``scipy.stats.qmc.LatinHypercube(d, seed=seed)``
    (one column per parameter, in order) through each distribution's inverse CDF."""
    params = spec.parameters
    if spec.mode == "grid":
        return [tuple(c) for c in itertools.product(*(p.values for p in params))]
    if spec.mode == "zip":
        return list(zip(*(p.values for p in params)))
    if spec.mode == "monte-carlo":
        rng = np.random.default_rng(spec.seed)
        cols = [p.draw(rng, spec.samples) for p in params]
    else:
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(params), seed=spec.seed).random(spec.samples)
        cols = [p.inverse_cdf(u[:, k]) for k, p in enumerate(params)]
    return [tuple(float(c[i]) for c in cols) for i in range(spec.samples)]
