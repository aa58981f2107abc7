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
allowed). That includes every value a case would take (:func:`check_values`) and the
number of cases (at most ``max_cases``). The cases are a pure function of the file: the
same file and seed give the same values in the same order whatever runs them.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .config import _ARRAYS, PRESETS, apply_overrides, model_from_dict, model_to_dict, preset_dict, read_toml
from .model import ConfigError

MODES = ("grid", "zip", "monte-carlo", "latin-hypercube")
RANDOM_MODES = ("monte-carlo", "latin-hypercube")
DISTRIBUTIONS = {"normal": ("mean", "std"), "uniform": ("low", "high"),
                 "truncnorm": ("mean", "std", "low", "high")}
_TOP_KEYS = ("title", "base", "set", "mode", "samples", "seed", "parameters")
_LIST_KEYS = ("values", "start", "stop", "num")
_PARAM_KEYS = ("key", *_LIST_KEYS, "distribution", "mean", "std", "low", "high")
MAX_CASES = 100_000  # the default limit of a sweep's cases (--max-cases)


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
    notes: tuple[str, ...] = field(default=(), compare=False)  # what the file does that may surprise

    @property
    def keys(self) -> list[str]:
        return [p.key for p in self.parameters]

    @cached_property
    def _cases(self) -> list[tuple[Any, ...]]:
        return case_values(self)

    def cases(self) -> list[tuple[Any, ...]]:
        """The parameter values of every case, in case order (see :func:`case_values`)."""
        return self._cases

    def overrides(self, values: tuple[Any, ...]) -> list[str]:
        """The ``--set`` overrides of one case."""
        return [f"{k}={toml_literal(v)}" for k, v in zip(self.keys, values)]

    def nominal(self) -> dict[str, Any]:
        """Each parameter's value in the base configuration (defaults filled in; ``None``
        where the base has no single value, as for ``joints.*`` keys over unequal joints)."""
        return _base_values(self.base_config, self.keys)


def _base_values(base_config: dict, keys: list[str]) -> dict[str, Any]:
    resolved = model_to_dict(model_from_dict(base_config))
    out: dict[str, Any] = {}
    for k in keys:
        parts = k.split(".")
        val = None
        if parts[0] in _ARRAYS and len(parts) == 3:
            try:
                rows = resolved[parts[0]] if parts[1] == "*" else [resolved[parts[0]][int(parts[1]) - 1]]
            except (ValueError, IndexError):
                rows = [{}]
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


def _unknown_key(source: str, where: str, key: str, value: Any, allowed: tuple[str, ...]) -> ConfigError:
    near = difflib.get_close_matches(key, allowed, n=1)
    hint = f'did you mean "{near[0]}"?' if near else "allowed: " + ", ".join(allowed)
    return _err(source, f"{where}{key}", value, f"unknown key; {hint}")


def _parameter(source: str, i: int, raw: Any, mode: str, max_cases: int) -> Parameter:
    where = f"parameters[{i}]"
    if not isinstance(raw, dict):
        raise _err(source, where, raw, "must be a table ([[parameters]])")
    for k, v in raw.items():
        if k not in _PARAM_KEYS:
            raise _unknown_key(source, f"{where}.", k, v, _PARAM_KEYS)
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
    if num > max_cases:
        raise _too_many(source, f"{where}.num", num, num, max_cases)
    return Parameter(key=key, values=tuple(float(v) for v in np.linspace(start, stop, num)))


def _too_many(source: str, field_name: str, value: Any, n: int, max_cases: int) -> ConfigError:
    return _err(source, field_name, value, f"gives {n} cases, more than the limit of {max_cases} (--max-cases); "
                f"pass --max-cases {n} to run them all")


def _base_config(source: str, base: Any, directory: Path) -> dict:
    """The base configuration, checked as a run configuration of its own."""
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
        data = read_toml(path)
    except ConfigError as exc:
        raise _err(source, "base", base, f"{exc.allowed} ({path})") from None
    # (a run configuration's free base is a table, [base]; a sweep file's base a string)
    sweep_keys = [k for k in _TOP_KEYS if k != "title" and not (k == "base" and isinstance(data.get(k), dict))]
    if isinstance(data, dict) and any(k in data for k in sweep_keys):
        raise _err(source, "base", base, "is a sweep file, not a run configuration: a sweep's base is a preset or "
                   "a config TOML file as flexdeploy run takes it")
    try:
        model_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{source}: base {base}: {exc.field}", exc.value, exc.allowed, exc.shown) from None
    return data


def _with_fixed(source: str, base_name: str, base_raw: dict, fixed: list[str]) -> dict:
    """The base with the fixed overrides: each applied in turn, then the model checked with
    all of them (keys that only make sense together, such as a drive and its profile, are
    set one by one). An error names the item that set the field, or ``set``."""
    config = base_raw
    for i, item in enumerate(fixed, start=1):
        try:
            config = apply_overrides(config, [item])
        except ConfigError as exc:
            raise _err(source, f"set[{i}]", item, f"{exc} (on base {base_name})") from None
    try:
        model_from_dict(config)
    except ConfigError as exc:
        field = re.sub(r"\[(\d+)\]", r".\1", str(exc.field))
        i = next((i for i, item in reversed(list(enumerate(fixed, start=1)))
                  if item.partition("=")[0].strip() in (field, re.sub(r"\.\d+\.", ".*.", field))), None)
        if i is None:
            raise _err(source, "set", fixed, f"{exc} (on base {base_name})") from None
        raise _err(source, f"set[{i}]", fixed[i - 1], f"{exc} (on base {base_name})") from None
    return config


def _n_cases(mode: str, params: tuple[Parameter, ...], samples: int | None) -> int:
    if mode in RANDOM_MODES:
        return samples
    if mode == "zip":
        return len(params[0].values)
    return math.prod(len(p.values) for p in params)


def parse_sweep(data: dict, text: str, source: str = "sweep", directory: str | Path = ".",
                max_cases: int = MAX_CASES) -> SweepSpec:
    """Check a parsed sweep file and return its :class:`SweepSpec` (``directory``: where a
    relative ``base`` path is looked up; ``source``: the name errors start with; at most
    ``max_cases`` cases)."""
    if not isinstance(data, dict):
        raise _err(source, "sweep", data, "must be a TOML document")
    if not data:
        raise ConfigError("SWEEP", source, "is empty: a sweep file lists at least one [[parameters]] table "
                          "(docs/sweeps.md)")
    for k, v in data.items():
        if k not in _TOP_KEYS:
            raise _unknown_key(source, "", k, v, _TOP_KEYS)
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
        if samples > max_cases:
            raise _too_many(source, "samples", samples, samples, max_cases)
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
    params = tuple(_parameter(source, i, p, mode, max_cases) for i, p in enumerate(raw_params, start=1))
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
    n = _n_cases(mode, params, samples)
    if n > max_cases:
        sizes = " x ".join(str(len(p.values)) for p in params)
        raise _too_many(source, "parameters", f"(a grid of {sizes})", n, max_cases)
    base_name = data.get("base", "paper-natural")
    base_config = _with_fixed(source, base_name, _base_config(source, base_name, Path(directory)), list(fixed))
    base_values = _base_values(base_config, keys)
    for i, p in enumerate(params, start=1):  # each key as --set would take it, at the base's value
        probe = base_values[p.key] if base_values[p.key] is not None else p.center
        try:
            model_from_dict(apply_overrides(base_config, [f"{p.key}={toml_literal(probe)}"]))
        except ConfigError as exc:
            raise _err(source, f"parameters[{i}].key", p.key, f"{exc.field} = {exc.value!r}: {exc.allowed}") from None
    fixed_keys = {item.partition("=")[0].strip() for item in fixed}
    notes = tuple(f"{k} is in set and a parameter: the parameter's values are used (set applies first)"
                  for k in keys if k in fixed_keys)
    spec = SweepSpec(title=title, base=base_name, fixed=tuple(fixed), mode=mode, samples=samples, seed=seed,
                     parameters=params, base_config=base_config, text=text, source=source, notes=notes)
    check_values(spec)
    return spec


def read_sweep(path_or_dict: str | Path | dict, max_cases: int = MAX_CASES) -> SweepSpec:
    """A :class:`SweepSpec` from a sweep TOML file or its parsed data (a dict: ``base``
    paths are relative to the working directory)."""
    import tomli_w

    if isinstance(max_cases, bool) or not isinstance(max_cases, int) or max_cases < 1:
        raise ConfigError("--max-cases", max_cases, "must be an integer >= 1")
    if isinstance(path_or_dict, dict):
        data = copy.deepcopy(path_or_dict)
        try:
            text = tomli_w.dumps(data)
        except (TypeError, ValueError) as exc:
            raise ConfigError("sweep", type(path_or_dict).__name__, f"cannot be written as TOML ({exc})") from None
        return parse_sweep(data, text, "sweep", Path.cwd(), max_cases)
    p = Path(path_or_dict)
    if p.is_dir():
        raise ConfigError("SWEEP", str(p), "is a directory, expected a sweep TOML file")
    try:
        data = read_toml(p)
    except ConfigError as exc:  # (read_toml names a run's CONFIG)
        raise ConfigError("SWEEP", exc.value, exc.allowed, exc.shown) from None
    return parse_sweep(data, p.read_text("utf-8"), p.name, p.resolve().parent, max_cases)


# ----------------------------------------------------------------------------- the values
def check_values(spec: SweepSpec) -> None:
    """Raise :class:`ConfigError` unless every case makes a valid model, naming the first
    case that does not and its values.

    The model's checks of a value are bounds (a length > 0, an initial angle below the lock
    angle, ...), each monotonic in every parameter, so the cases are valid when the corners
    of their box are: every parameter at its lowest and highest value (each of its values
    if they are not numbers). Checked: those corners (in a grid each is a case), in a grid
    also one case for each listed value between them; every case instead when that is
    fewer. A corner that fails in a zip or random sweep only means that some case may: then
    every case is checked, to the first that fails. A model is built for each check: 100,000
    random draws of 6 parameters cost 64 models, not 100,000."""
    params, cases = spec.parameters, spec.cases()

    def error_of(values: tuple) -> ConfigError | None:
        try:
            model_from_dict(apply_overrides(spec.base_config, spec.overrides(values)))
        except ConfigError as exc:
            return exc
        return None

    def fail(values: tuple, exc: ConfigError) -> ConfigError:
        shown = ", ".join(f"{p.key} = {v!r}" for p, v in zip(params, values))
        hint = (" (a truncnorm distribution with low and high keeps the draws in range)"
                if spec.mode in RANDOM_MODES else "")
        return _err(spec.source, f"parameters (case {cases.index(values)})", shown,
                    f"make an invalid model: {exc}{hint}")

    extremes = [_extremes([c[k] for c in cases]) for k in range(len(params))]
    if math.prod(len(e) for e in extremes) >= len(cases):
        probes = cases
    else:
        probes = list(itertools.product(*extremes))
        if spec.mode == "grid":  # each listed value once, the others at their first
            firsts = [p.values[0] for p in params]
            probes += [tuple(v if j == k else firsts[j] for j in range(len(params)))
                       for k, p in enumerate(params) for v in p.values if v not in extremes[k]]
    for values in probes:
        if exc := error_of(values):
            if spec.mode == "grid" or probes is cases:  # an actual case
                raise fail(values, exc) from None
            for case in cases:
                if exc := error_of(case):
                    raise fail(case, exc) from None
            return


def _hashable(values) -> bool:
    try:
        hash(tuple(values))
    except TypeError:
        return False
    return True


def _extremes(column: list) -> list:
    """The lowest and highest of numbers; every distinct value of anything else."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in column):
        return sorted({min(column), max(column)})
    return list(dict.fromkeys(column)) if _hashable(column) else column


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
