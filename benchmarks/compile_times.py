"""Compile time of each kernel group from an empty numba cache (``run_benchmarks.py --compile-times``).

Three fresh processes:

1. *collect* (an empty cache of its own): runs the default benchmark (what ``flexdeploy
   run`` runs) and records every compiled (numba) function of the package with the
   signatures it was compiled for, and which other compiled functions each one calls
   (through the helpers it inlines, ``inline="always"``, whose code is compiled into each
   caller). The cache must be empty: a function loaded from it brings its callees' code
   along, and the callees then record no signature;
2. *compile* (``NUMBA_CACHE_DIR`` a new empty directory): compiles those entry points
   explicitly (``Dispatcher.compile(signature)``), callees before callers, and times each;
   a caller's time is then its own code and that of the helpers it inlines, not its
   callees'. numba's own start-up (the first compilation in a process) is timed apart, on
   a trivial function;
3. *load* (the same, now filled, directory): the same calls load the cached code.

Groups are the modules of ``flexdeploy.compiled`` (one concept each).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def _group(module: str) -> str:
    """The kernel group of a compiled function: its module of ``flexdeploy.compiled``."""
    return module.rsplit(".", 1)[-1]


def _dispatchers() -> dict[tuple[str, str], object]:
    """(module, name) -> numba dispatcher, for every module of the package loaded now."""
    from numba.core.dispatcher import Dispatcher

    out = {}
    for modname, mod in list(sys.modules.items()):
        if not (modname == "flexdeploy" or modname.startswith("flexdeploy.")) or mod is None:
            continue
        for name, obj in vars(mod).items():
            if isinstance(obj, Dispatcher) and getattr(obj.py_func, "__module__", None) == modname:
                out[(modname, name)] = obj
    return out


def _callees(disp, by_func: dict) -> set:
    """The compiled functions ``disp`` calls, looking through the ones it inlines."""
    out, seen, todo = set(), set(), [disp]
    while todo:
        d = todo.pop()
        for name in d.py_func.__code__.co_names:
            other = d.py_func.__globals__.get(name)
            key = by_func.get(id(other))
            if key is None or key in seen:
                continue
            seen.add(key)
            if other.targetoptions.get("inline", "never") == "always":
                todo.append(other)
            else:
                out.add(key)
    return out


def collect(path: str) -> None:
    """Child 1: run the default benchmark, write the compiled entry points to ``path``."""
    import flexdeploy as fd

    model, _ = fd.load_model()
    fd.simulate(model)
    disp = _dispatchers()
    by_func = {id(d): k for k, d in disp.items()}
    entries = []
    for key, d in disp.items():
        if d.signatures and d.targetoptions.get("inline", "never") != "always":
            entries.append({"key": key, "sigs": list(d.signatures),
                            "calls": sorted(k for k in _callees(d, by_func) if disp[k].signatures)})
    with open(path, "wb") as f:
        pickle.dump(entries, f)


def _order(entries: list[dict]) -> list[dict]:
    """Callees before callers (depth-first post-order)."""
    by_key = {tuple(e["key"]): e for e in entries}
    done, out = set(), []

    def visit(k):
        if k in done or k not in by_key:
            return
        done.add(k)
        for c in by_key[k]["calls"]:
            visit(tuple(c))
        out.append(by_key[k])

    for k in sorted(by_key):
        visit(k)
    return out


def compile_all(path: str) -> None:
    """Children 2 and 3: compile (or load) every entry point of ``path`` in dependency
    order, timed; prints one JSON line."""
    t0 = time.perf_counter()
    from numba import njit

    import flexdeploy  # noqa: F401

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    njit(lambda x: x + 1)(1.0)
    t_start = time.perf_counter() - t0
    with open(path, "rb") as f:
        entries = _order(pickle.load(f))
    import importlib

    rows = []
    for e in entries:
        modname, name = e["key"]
        d = getattr(importlib.import_module(modname), name)
        for sig in e["sigs"]:
            t0 = time.perf_counter()
            d.compile(sig)
            rows.append({"module": modname, "name": name, "s": time.perf_counter() - t0})
    print(json.dumps({"import_s": t_import, "numba_start_s": t_start, "rows": rows}))


def _child(args: list[str], env: dict) -> dict:
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], check=True,
                         capture_output=True, text=True, env={**os.environ, **env}).stdout
    return json.loads(out.strip().splitlines()[-1]) if out.strip() else {}


def report() -> None:
    """The table: seconds per group, compiled from an empty cache and loaded from it."""
    with tempfile.TemporaryDirectory() as tmp:
        sigs = str(Path(tmp) / "entries.pkl")
        cache = str(Path(tmp) / "numba_cache")
        t0 = time.perf_counter()
        _child(["--collect", sigs], {"NUMBA_CACHE_DIR": str(Path(tmp) / "collect_cache")})
        t_collect = time.perf_counter() - t0
        comp = _child(["--compile", sigs], {"NUMBA_CACHE_DIR": cache})
        load = _child(["--compile", sigs], {"NUMBA_CACHE_DIR": cache})
    groups: dict[str, list] = {}
    for rc, rl in zip(comp["rows"], load["rows"]):
        g = groups.setdefault(_group(rc["module"]), [0.0, 0.0, {}])
        g[0] += rc["s"]
        g[1] += rl["s"]
        g[2].setdefault(rc["name"], []).append(rc["s"])
    print("compile time per kernel group: the entry points the default benchmark compiles, from an empty "
          "numba cache, callees first (a caller's time includes the helpers it inlines); "
          f"collecting them (a run that compiles them in the usual order) took {t_collect:.1f} s")
    head = f"{'group':38s} {'compile s':>9s} {'load s':>7s}  entry points (compile s)"
    print(head)
    print("-" * len(head))
    for name, (c, lo, parts) in sorted(groups.items(), key=lambda kv: -kv[1][0]):
        text = ", ".join(f"{fn} {sum(ts):.1f}" + (f" ({len(ts)} signatures)" if len(ts) > 1 else "")
                         for fn, ts in parts.items())
        print(f"{name:38s} {c:9.1f} {lo:7.2f}  {text}")
    total_c = sum(g[0] for g in groups.values())
    total_l = sum(g[1] for g in groups.values())
    print(f"{'numba start-up (first compilation)':38s} {comp['numba_start_s']:9.1f} {load['numba_start_s']:7.2f}")
    print(f"{'import numba, flexdeploy':38s} {comp['import_s']:9.1f} {load['import_s']:7.2f}")
    print(f"{'total of the groups':38s} {total_c:9.1f} {total_l:7.2f}")


def main() -> None:
    if sys.argv[1:2] == ["--collect"]:
        return collect(sys.argv[2])
    if sys.argv[1:2] == ["--compile"]:
        return compile_all(sys.argv[2])
    report()


if __name__ == "__main__":
    main()
