"""Fuzzed input: configurations drawn by hypothesis, valid and invalid, over every section and
key, given as TOML files and as ``--set`` strings, run through ``flexdeploy run`` in-process.

Every run must end in one of three ways, and nothing else:

* exit 0 with a complete result directory (every file, no temporaries);
* exit 2 with exactly one line on stderr, ``flexdeploy...: error: FIELD = VALUE: ...`` (or
  ``FIELD is missing: ...``), and no output directory;
* exit 1 with a diagnosis line on stderr, and either no output directory or a complete one.

Never a traceback, never a warning, never a partial directory. Valid draws are kept cheap
(rigid links or one-element meshes, at most a few dozen steps) so that the whole property
runs in seconds; the examples are derandomized, so a failure in CI is reproducible.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re
import tomllib
from collections import Counter
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexdeploy.cli import main
from flexdeploy.config import _MODEL_KEYS
from flexdeploy.model import Base, CableLoop, ConfigError, Joint, Link, Mesh, Output, Solver

# ------------------------------------------------------------------ values
# numbers at the edges: zero, negative, non-finite, beyond the float range, subnormal, huge;
# none of them is a valid *and* expensive t_end_s or dt_s
EDGE_NUMBERS = [0, 0.0, -0.0, -1, -1e-3, math.nan, math.inf, -math.inf, 1e300, 1e308, -1e308,
                10**30, -(10**30), 10**400, -(10**400), 5e-324, 1e-300, 2**63, 2**64 + 1, 1.5, -7.25]
EDGE = st.sampled_from(EDGE_NUMBERS)
WILD = st.one_of(
    EDGE, EDGE, EDGE,
    st.booleans(),
    st.text(max_size=12),
    st.sampled_from(["", "1e-3", "nan", "rigid", "true", "1" * 5000]),
    st.lists(st.sampled_from([0, 1.0, "a", math.nan]), max_size=3),
    st.dictionaries(st.sampled_from(["a", "dt_s", "x"]), st.integers(-2, 2), max_size=2),
)


def _num(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


# valid, cheap values of every key (some combinations are still invalid: exit 2 is fine)
VALID = {
    "model": {
        "beam_theory": st.sampled_from(["rigid", "rigid", "timoshenko", "euler-bernoulli"]),
        "gravity_m_s2": st.lists(_num(-20, 20), min_size=2, max_size=2),
        "rayleigh_mass_1_s": _num(0, 10),
        "rayleigh_stiffness_s": _num(0, 1e-3),
        "reduction": st.sampled_from(["none", "modes"]),
        "modes_per_link": st.integers(1, 6),
        "geometric_stiffening": st.booleans(),
    },
    "links": {
        "length_m": _num(0.1, 2),
        "density_kg_m3": _num(100, 1e4),
        "youngs_modulus_pa": _num(1e9, 3e11),
        "width_m": _num(0.01, 0.1),
        "thickness_m": _num(1e-3, 1e-2),
        "area_m2": _num(1e-5, 1e-3),
        "inertia_m4": _num(1e-11, 1e-8),
        "poisson_ratio": _num(-0.9, 0.49),
        "shear_modulus_pa": _num(1e9, 1e11),
        "shear_coefficient": _num(0.5, 1.0),
        "tip_mass_kg": _num(0, 2),
        "tip_rotary_inertia_kg_m2": _num(0, 1e-2),
    },
    "joints": {
        "sense": st.sampled_from([1, -1]),
        "rotary_inertia_kg_m2": _num(0, 1e-2),
        "spring_stiffness_nm_per_rad": _num(0, 1),
        "pre_rotation_deg": _num(-360, 360),
        "torque_nm": _num(-0.1, 0.1),
        "torque_model": st.sampled_from(["constant", "friction"]),
        "friction_presliding_deg": _num(1e-4, 1),
        "damping_nms_per_rad": _num(0, 0.1),
        "latch": st.sampled_from(["plastic", "compliant"]),
        "latch_stiffness_nm_per_rad": _num(1, 100),
        "latch_damping_nms_per_rad": _num(0, 1),
        "latch_backlash_deg": _num(0, 5),
        "drive": st.sampled_from(["free", "free", "prescribed"]),
        "drive_profile": st.just("spin-up"),
        "drive_rate_deg_s": _num(-100, 100),
        "drive_ramp_s": _num(1e-3, 1),
        "drive_times_s": st.lists(_num(0, 1), min_size=2, max_size=4),
        "drive_angles_deg": st.lists(_num(-180, 0), min_size=2, max_size=4),
        "initial_angle_deg": _num(-180, 0),
        "initial_rate_deg_s": _num(-10, 10),
        "lock_angle_deg": _num(-90, 90),
    },
    "cable_loops": {
        "joints": st.lists(st.integers(1, 3), min_size=2, max_size=2),
        "ratio": _num(-3, 3),
        "stiffness_nm_per_rad": _num(1e-3, 1e3),
        "damping_nms_per_rad": _num(0, 1),
        "rest_offset_deg": _num(-360, 360),
    },
    "base": {
        "mass_kg": _num(0.1, 1e3),
        "inertia_kg_m2": _num(0.01, 1e3),
        "joint_offset_m": st.lists(_num(-1, 1), min_size=2, max_size=2),
        "initial_attitude_deg": _num(-360, 360),
        "initial_rate_deg_s": _num(-10, 10),
    },
    "mesh": {
        "elements_per_link": st.integers(1, 3),
        "element_order": st.integers(1, 3),
        "shear_integration": st.sampled_from(["reduced", "full"]),
    },
    "solver": {
        "dt_s": _num(2e-3, 0.05),
        "t_end_s": _num(1e-3, 0.1),
        "scheme": st.sampled_from(["newmark", "generalized-alpha"]),
        "rho_inf": _num(0, 1),
        "newton_rtol": _num(1e-12, 1e-3),
        "newton_atol": _num(1e-14, 1e-6),
        "newton_max_iter": st.integers(1, 50),
        "max_step_cuts": st.integers(0, 10),
        "lock_tol_rad": _num(1e-12, 1e-3),
        "stop_at_lock": st.booleans(),
        "newton_matrix": st.sampled_from(["fresh", "reuse"]),
        "newton_stop": st.sampled_from(["increment", "estimate"]),
        "max_energy_residual_ratio": _num(1e-3, 10),
        "max_tip_deflection_ratio": _num(1e-3, 10),
    },
    "output": {
        "every": st.one_of(st.integers(1, 5), st.just(10**9)),
        "stream": st.booleans(),
    },
}


def _fields(cls) -> set[str]:
    return {f for f in cls.__dataclass_fields__ if f != "name"}


def test_the_fuzzer_covers_every_key():
    assert set(VALID["model"]) == set(_MODEL_KEYS)
    for section, cls in (("links", Link), ("joints", Joint), ("cable_loops", CableLoop), ("base", Base), ("mesh", Mesh),
                         ("solver", Solver), ("output", Output)):
        assert set(VALID[section]) == _fields(cls), section


# ------------------------------------------------------------------ configurations
def _base(n_links: int) -> dict:
    """A valid, cheap chain: rigid panels on springs, the last joints latching at 0 deg, the
    last two joints tied by a cable loop, two links on a free base."""
    links = [{"length_m": 0.5, "width_m": 0.04, "thickness_m": 4e-3, "density_kg_m3": 2700.0,
              "youngs_modulus_pa": 7e10, "tip_mass_kg": 0.1} for _ in range(n_links)]
    joints = []
    for i in range(n_links):
        j = {"sense": 1 if i % 2 == 0 else -1, "rotary_inertia_kg_m2": 2e-4,
             "spring_stiffness_nm_per_rad": 0.5, "pre_rotation_deg": 270.0 if i == 0 else 40.0,
             "initial_angle_deg": 0.0 if i == 0 else -5.0}
        if i > 0:
            j["lock_angle_deg"] = 0.0
        joints.append(j)
    cfg = {"title": "fuzz", "model": {"beam_theory": "rigid"}, "links": links, "joints": joints,
           "mesh": {"elements_per_link": 1, "element_order": 1},
           "solver": {"dt_s": 0.01, "t_end_s": 0.08}}
    if n_links > 1:
        cfg["cable_loops"] = [{"joints": [n_links - 1, n_links], "ratio": 1.0, "stiffness_nm_per_rad": 2.0}]
    if n_links == 2:
        cfg["base"] = {"mass_kg": 20.0, "inertia_kg_m2": 2.0, "joint_offset_m": [0.2, 0.0]}
    return cfg


SECTIONS = ("model", "base", "mesh", "solver", "output")
ARRAYS = ("links", "joints", "cable_loops")
PLACES = [(s, k) for s in (*SECTIONS, *ARRAYS) for k in VALID[s]]


def _typo(word: str, draw) -> str:
    i = draw(st.integers(0, len(word) - 1))
    kind = draw(st.sampled_from(["drop", "double", "swap", "upper"]))
    if kind == "drop":
        return word[:i] + word[i + 1:]
    if kind == "double":
        return word[:i] + word[i] * 2 + word[i + 1:]
    if kind == "swap" and i + 1 < len(word):
        return word[:i] + word[i + 1] + word[i] + word[i + 2:]
    return word.upper()


def _table(cfg: dict, section: str, index: int) -> dict | None:
    """The table a mutation changes (None where an earlier mutation put junk)."""
    if section in ARRAYS:
        items = cfg.get(section)
        ok = isinstance(items, list) and len(items) >= index and isinstance(items[index - 1], dict)
        return items[index - 1] if ok else None
    table = cfg.setdefault(section, {})
    return table if isinstance(table, dict) else None


def _literal(v) -> str:
    """``v`` as a TOML inline value (for ``--set``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):  # a TOML basic string: JSON's escapes, and DEL escaped too
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_literal(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_literal(x)}" for k, x in v.items()) + "}"


@st.composite
def cases(draw) -> tuple[dict, list[str], bool]:
    """``(config, set_strings, quiet)``: a base configuration changed by a few mutations, each
    put into the file or given as ``--set``."""
    n_links = draw(st.integers(1, 3))
    cfg = _base(n_links)
    sets: list[str] = []
    if draw(st.booleans()):
        cfg["model"]["beam_theory"] = draw(st.sampled_from(["timoshenko", "euler-bernoulli"]))
    for _ in range(draw(st.integers(0, 3))):
        kind = draw(st.sampled_from(["valid", "valid", "wild", "delete", "unknown key", "unknown section",
                                     "bad index", "count", "not a table", "raw set"]))
        section, key = draw(st.sampled_from(PLACES))
        as_set = draw(st.booleans())
        index = draw(st.integers(1, n_links))
        if kind in ("valid", "wild"):
            value = draw(VALID[section][key] if kind == "valid" else WILD)
            if as_set:
                path = f"{section}.{draw(st.sampled_from([str(index), '*']))}.{key}" if section in ARRAYS \
                    else f"{section}.{key}"
                sets.append(f"{path}={_literal(value)}")
            elif (table := _table(cfg, section, index)) is not None:
                table[key] = value
        elif kind == "delete":
            if (table := _table(cfg, section, index)) is not None:
                table.pop(key, None)
        elif kind == "unknown key":
            name = _typo(key, draw) if draw(st.booleans()) else draw(st.from_regex(r"[a-z_]{1,10}", fullmatch=True))
            if as_set:
                sets.append(f"{section}.{index}.{name}=1" if section in ARRAYS else f"{section}.{name}=1")
            elif (table := _table(cfg, section, index)) is not None:
                table[name] = 1
        elif kind == "unknown section":
            name = _typo(section, draw)
            if as_set:
                sets.append(f"{name}.{key}=1")
            elif name != section:
                cfg[name] = cfg.pop(section, {})
        elif kind == "bad index":
            bad = draw(st.sampled_from(["0", "99", "-1", "x", "", "1.5", "*.*"]))
            array = draw(st.sampled_from(ARRAYS))
            sets.append(f"{array}.{bad}.{next(iter(VALID[array]))}=1")
        elif kind == "count":
            array = draw(st.sampled_from(ARRAYS))
            items = cfg.get(array)
            if isinstance(items, list) and items:
                if draw(st.booleans()) or len(items) == 1:
                    items.append(dict(items[-1]) if isinstance(items[-1], dict) else items[-1])
                else:
                    items.pop()
        elif kind == "not a table":
            where = draw(st.sampled_from([*SECTIONS, *ARRAYS, "links item", "joints item", "cable_loops item"]))
            junk = draw(WILD.filter(lambda v: not isinstance(v, dict)))
            if where.endswith("item"):
                items = cfg.get(where.split()[0])
                if isinstance(items, list) and len(items) >= index:
                    items[index - 1] = junk
            else:
                cfg[where] = junk
        else:  # a malformed --set string
            sets.append(draw(st.one_of(st.text(max_size=20), st.from_regex(r"[a-z.*0-9]{0,12}=?[^\n]{0,8}",
                                                                              fullmatch=True))))
    return cfg, sets, draw(st.booleans())


# ------------------------------------------------------------------ the property
FIELD_LINE = re.compile(r"^flexdeploy( run)?: error: \S.*( = .+| is missing): .+$")
ARGPARSE_LINE = re.compile(r"^flexdeploy run: error: .+ \(see flexdeploy run --help\)$")


def _complete(out: Path) -> bool:
    names = {p.name for p in out.iterdir()}
    needed = {"config.toml", "timeseries.csv", "events.csv", "summary.json"}
    if not needed <= names or any(n.startswith(".") for n in names):
        return False
    if not ("results.nc" in names or {"q.npy", "qd.npy"} <= names):
        return False
    json.loads((out / "summary.json").read_text())
    tomllib.loads((out / "config.toml").read_text())
    return True


def _run(tmp: Path, cfg: dict, sets: list[str], quiet: bool) -> tuple[int, str, str, Path]:
    config = tmp / "config.toml"
    try:
        config.write_text(tomli_w.dumps(cfg))
    except (TypeError, ValueError):  # a document TOML cannot express (a junk top level)
        config.write_text(str(cfg))
    out = tmp / "out"
    argv = ["run", str(config), "--out", str(out), *(["--quiet"] if quiet else [])]
    for s in sets:
        argv.append(f"--set={s}")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
    return code, stdout.getvalue(), stderr.getvalue(), out


def _check_outcome(code, stdout: str, err: str, out: Path) -> None:
    assert "Traceback" not in err and "Warning" not in err, err
    lines = err.strip().splitlines()
    if code == 0:
        assert out.is_dir() and _complete(out), sorted(p.name for p in out.iterdir())
    elif code == 2:
        assert len(lines) == 1, err
        assert FIELD_LINE.match(lines[0]) or ARGPARSE_LINE.match(lines[0]), lines[0]
        assert " = None: " not in lines[0], lines[0]  # TOML has no None: a missing key says so
        unknown = re.match(r"^flexdeploy: error: (?:\S+\.)?([^.\s]+) = (.*): unknown key", lines[0])
        assert not unknown or unknown.group(2) != repr(unknown.group(1)), lines[0]  # the value, not the key
        assert not out.exists(), "exit 2 left an output directory"
        assert stdout == ""
    elif code == 1:
        assert any(ln.startswith("flexdeploy") and "fail" in ln for ln in lines), err  # the diagnosis
        assert not out.exists() or _complete(out), "exit 1 left a partial output directory"
    else:
        raise AssertionError(f"exit code {code!r}: {err}")


SETTINGS = dict(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _cheap(dt_s, t_end_s) -> bool:
    """False for a time grid that is valid but too long to run here (more than 1000 steps)."""
    nums = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (dt_s, t_end_s))
    try:
        if not nums or not (0 < dt_s <= t_end_s < math.inf):
            return True
        steps = t_end_s / dt_s
    except OverflowError:  # an integer beyond the float range: invalid anyway
        return True
    return steps > 1e9 or steps <= 1000 or dt_s < 1e-12


TIME_GRIDS = st.tuples(st.one_of(VALID["solver"]["dt_s"], EDGE),
                       st.one_of(VALID["solver"]["t_end_s"], EDGE)).filter(lambda g: _cheap(*g))


@st.composite
def single_values(draw) -> tuple[dict, list[str], bool, tuple]:
    """One key of the base configuration set to a drawn value, valid or not, in the file or
    with ``--set`` (or the time grid, both of its keys at once); returns the changed place too."""
    n_links = draw(st.integers(1, 3))
    cfg = _base(n_links)
    cfg["model"]["beam_theory"] = draw(st.sampled_from(["rigid", "rigid", "timoshenko", "euler-bernoulli"]))
    which = draw(st.integers(0, 19))
    if which < 2:
        changes = list(zip([("solver", "dt_s"), ("solver", "t_end_s")], draw(TIME_GRIDS)))
    elif which == 2:  # the title: any string, or not a string
        title = draw(st.one_of(st.text(max_size=30), WILD))
        if draw(st.booleans()):
            return cfg, [f"title={_literal(title)}"], draw(st.booleans()), []
        return {**cfg, "title": title}, [], draw(st.booleans()), []
    else:
        section, key = draw(st.sampled_from(PLACES))
        changes = [((section, key), draw(st.one_of(VALID[section][key], WILD)))]
    section = changes[0][0][0]
    tables = cfg.get(section) if section in ARRAYS else None
    index = draw(st.integers(1, len(tables) if tables else n_links))
    as_set = draw(st.booleans()) or (section in ARRAYS and not tables)  # (no table to change in the file)
    sets = []
    for (section, key), value in changes:
        if as_set:
            where = f"{section}.{draw(st.sampled_from([str(index), '*']))}" if section in ARRAYS else section
            sets.append(f"{where}.{key}={_literal(value)}")
        elif section in ARRAYS:
            cfg[section][index - 1][key] = value
        else:
            cfg[section] = {**cfg.get(section, {}), key: value}
    return cfg, sets, draw(st.booleans()), changes


def _property(strategy, max_examples: int, tmp_path_factory) -> Counter:
    outcomes: Counter[int] = Counter()

    @settings(max_examples=max_examples, **SETTINGS)
    @given(case=strategy)
    def check(case):
        cfg, sets, quiet, *changes = case
        code, stdout, err, out = _run(tmp_path_factory.mktemp("fuzz"), cfg, sets, quiet)
        _check_outcome(code, stdout, err, out)
        if code == 2 and changes:
            _check_value_shown(err.strip(), changes[0])
        outcomes[code] += 1

    check()
    return outcomes


def _shown(value) -> str:
    """How a message shows ``value`` (cut when long)."""
    return str(ConfigError("f", value, "x"))[len("f = "):-len(": x")]


def _check_value_shown(line: str, changes) -> None:
    """A message about a key that was set shows the value it was set to."""
    for (section, key), value in changes:
        head = rf"^flexdeploy: error: {section}(\[\d+\])?\.{key} "
        if re.match(head, line):
            assert re.match(head + "= " + re.escape(_shown(value)) + ": ", line), (line, value)


def test_fuzzed_values_end_in_a_result_or_one_clear_line(tmp_path_factory):
    outcomes = _property(single_values(), 200, tmp_path_factory)
    # both sides of the property were exercised, not only the error paths
    assert outcomes[0] >= 20 and outcomes[2] >= 20, outcomes


def test_fuzzed_configurations_end_in_a_result_or_one_clear_line(tmp_path_factory):
    outcomes = _property(cases(), 100, tmp_path_factory)
    assert outcomes[0] >= 10 and outcomes[2] >= 20, outcomes
