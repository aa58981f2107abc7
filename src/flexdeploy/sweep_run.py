"""Running a sweep, and its output directory.

:func:`sweep` runs every case of a sweep file (:mod:`flexdeploy.sweep_file`) as one
``dask.distributed`` task (a LocalCluster of single-threaded worker processes by default,
or any cluster through a ``Client`` or a scheduler address; :mod:`flexdeploy.sweep_cluster`
drives Dask) and writes into ``DIR``:

* ``cases.csv`` - one row per case (:mod:`flexdeploy.sweep_table`); each row is appended
  with a single write when its case finishes, so an interrupted sweep loses only the cases
  in flight; at the end the file is rewritten in case order;
* ``sweep.nc`` - the table as an xarray Dataset along ``case`` (:func:`load_sweep`);
* ``summary.json`` - counts, workers, times, recoveries, the nominal case;
* ``sweep.toml`` - the sweep file as read; ``.base-config.json`` - its base configuration;
* ``.lock`` - held while a sweep runs into ``DIR`` (a second one exits 2);
* ``cases/NNNN/`` with ``keep_series``: each case's full result directory.

Nothing is written before the cluster is up and the first case is submitted. A case whose
simulation fails or reports ``status = "failed"`` (or ``"warning"``) is such a row, with
its reasons; the others go on. Running the same sweep into the same directory again runs
only the cases without a row (``rerun_failed``: and the failed ones). A sweep that stops
early (Ctrl-C, a lost scheduler) writes the table of the cases done and raises
:class:`SweepInterrupted` or :class:`SweepStopped`.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .model import ConfigError
from .sweep_cluster import (
    REPLY_S,
    ClusterFault,
    ClusterOptions,
    bounded,
    fault_of,
    interrupts_ignored,
    open_cluster,
    start_workers,
)
from .sweep_file import MAX_CASES, SweepSpec, read_sweep
from .sweep_runner import CaseRunner, RunStats
from .sweep_table import (
    LOST_WORKER,
    STATUSES,
    TableLayout,
    atomic_text,
    csv_line,
    dataset,
    json_default,
    load_sweep,
    read_rows,
    run_case,
    table_columns,
    write_table,
)

__all__ = ["SweepInterrupted", "SweepStopped", "load_sweep", "plan", "sweep"]

PROGRESS_S = 10.0  # a progress line this often when stderr is not a terminal


class SweepStopped(RuntimeError):
    """The sweep stopped before its end because the cluster failed (the cases done are kept;
    running the same sweep again resumes it)."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped the sweep (the cases done are kept; running it again resumes it)."""


# ----------------------------------------------------------------------------- the directory
def _check_out(out: Path, spec: SweepSpec) -> bool:
    """Raise unless ``out`` is new, empty, or holds this same sweep; True when resuming."""
    import tomllib

    from .commands._common import check_writable_dir

    check_writable_dir("--out", out)
    if not out.exists() or not [p for p in out.iterdir() if p.name != ".lock"]:
        return False
    marker = out / "sweep.toml"
    if not marker.is_file():
        raise ConfigError("--out", str(out), "is not empty and holds no sweep (no sweep.toml); "
                          "give a new or empty directory")
    try:
        same = tomllib.loads(marker.read_text("utf-8")) == tomllib.loads(spec.text)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        same = False
    base_file = out / ".base-config.json"
    if same and base_file.is_file():
        same = json.loads(base_file.read_text("utf-8")) == json.loads(json.dumps(spec.base_config))
    if not same:
        raise ConfigError("--out", str(out), "holds a different sweep (its sweep.toml or base configuration "
                          "differs); give a new or empty directory")
    return True


class DirLock:
    """``DIR/.lock``: an exclusive ``flock`` held while a sweep writes into DIR, with the
    holder's pid in it. The system drops it when the process ends, however it ends."""

    def __init__(self, out: Path):
        self.path = out / ".lock"
        self.fd: int | None = None

    def check(self) -> None:
        """Raise if another sweep holds the lock now (without creating anything)."""
        if self.path.exists():
            fd = os.open(self.path, os.O_RDONLY)
            try:
                self._try(fd)
            finally:
                os.close(fd)

    def take(self) -> None:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            self._try(fd)
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd

    def _try(self, fd: int) -> None:
        import fcntl

        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise ConfigError("--out", str(self.path.parent), f"is in use by another sweep (pid {pid})") from None

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)  # (closing drops the flock; the file stays, empty of meaning)
            self.fd = None


@dataclass
class Writer:
    """The sweep's files: created when the first case is submitted, then a row a case."""

    spec: SweepSpec
    out: Path
    layout: TableLayout
    cases: list
    done: dict[int, dict[str, str]]
    rewrite: bool  # cases.csv needs rewriting before rows are appended (a torn line, dropped rows)
    resuming: bool
    lock: DirLock
    fd: int | None = None
    nominal_row: dict | None = None
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(STATUSES, 0))
    timing: dict[str, float] = field(default_factory=lambda: {"case_s": 0.0, "simulate_s": 0.0, "simulated": 0})

    @property
    def table(self) -> Path:
        return self.out / "cases.csv"

    def open(self) -> None:
        if self.fd is not None:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        self.lock.take()
        if not self.resuming:
            atomic_text(self.out / "sweep.toml", self.spec.text)
            atomic_text(self.out / ".base-config.json", json.dumps(self.spec.base_config, sort_keys=True))
        if self.rewrite or not self.table.exists():
            write_table(self.table, self.layout.header, self.done)
        self.fd = os.open(self.table, os.O_WRONLY | os.O_APPEND)

    def row(self, case: int, row: dict) -> None:
        if "simulate_s" in row:
            self.timing["case_s"] += row["wall_s"]
            self.timing["simulate_s"] += row["simulate_s"]
            self.timing["simulated"] += 1
        if case < 0:
            self.nominal_row = row
            return
        row.update(zip(self.spec.keys, self.cases[case]))
        os.write(self.fd, csv_line([row.get(k, "") for k in self.layout.header]).encode("utf-8"))  # one write a row
        self.counts[row["status"]] += 1

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        self.lock.release()


# ----------------------------------------------------------------------------- messages
def _printer(quiet: bool) -> Callable[[str], None]:
    def say(line: str) -> None:
        if not quiet:
            print(f"flexdeploy sweep: {line}", file=sys.stderr, flush=True)

    return say


class Progress:
    """A progress bar on a terminal; otherwise (a cluster job's log) a line every PROGRESS_S."""

    def __init__(self, total: int, writer: Writer, bar: bool, lines: bool, say: Callable[[str], None]):
        self.total, self.writer, self.say, self.lines = total, writer, say, lines
        self.t0 = self.last = None  # (the clock starts with the cases, after the warm-up)
        self.bar = None
        self.shown = 0
        if bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="case", file=sys.stderr, dynamic_ncols=True)

    def __call__(self, stats: RunStats) -> None:
        c = self.writer.counts
        done = sum(c.values())
        if self.bar is not None and done != self.shown:
            self.bar.set_postfix(failed=c["failed"], left=self.total - done, refresh=False)
            self.bar.update(done - self.shown)
            self.shown = done
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = self.last = now
        if self.lines and now - self.last >= PROGRESS_S:
            self.last = now
            rate = done / (now - self.t0) * 60.0 if now > self.t0 else 0.0
            left = f", about {(self.total - done) / rate:.1f} min left" if done and rate else ""
            self.say(f"{done} of {self.total} cases done ({c['failed']} failed, {c['warning']} warning), "
                     f"{rate:.1f} cases/min{left}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- the sweep
def _positive(option: str, value: Any, integer: bool = False) -> None:
    kind = int if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kind) or not value > 0 or not math.isfinite(value):
        raise ConfigError(option, value, f"must be {'an integer >= 1' if integer else 'a number of seconds > 0'}")


def sweep(path_or_dict, out: str | Path = "sweep", client=None, workers: int | None = None,
          scheduler: str | None = None, keep_series: bool = False, progress: bool | None = False, *,
          rerun_failed: bool = False, max_cases: int = MAX_CASES, connect_timeout_s: float = 10.0,
          wait_workers_s: float = 300.0, stall_timeout_s: float | None = None, quiet: bool = False,
          resume_command: str | None = None):
    """Run a sweep file (a path or its parsed dict) into ``out``; the table as an xarray
    Dataset (:func:`load_sweep`).

    ``client``: a ``distributed.Client`` to use (left open). Otherwise ``scheduler`` (an
    address such as ``tcp://host:8786``) connects to a running cluster, or a LocalCluster of
    ``workers`` single-threaded processes (default: the machine's cores) is started and
    closed at the end. ``progress``: a progress bar (``None``: a bar on a terminal, a line
    every few seconds otherwise). ``quiet``: no lines on stderr (cluster, recoveries).
    ``rerun_failed``: run the failed rows of a resumed sweep again. The bounds of the waits
    on the cluster: ``connect_timeout_s``, ``wait_workers_s`` (for a first worker),
    ``stall_timeout_s`` (no case completed; default: a few times the longest case, at least
    a minute). Bad input raises :class:`ConfigError` before anything is written; a sweep
    that stops early raises :class:`SweepInterrupted` (Ctrl-C) or :class:`SweepStopped`
    (the cluster failed) after writing the table of the cases done."""
    spec = read_sweep(path_or_dict, max_cases=max_cases)
    if workers is not None:
        _positive("--workers", workers, integer=True)
    for option, value in (("--connect-timeout", connect_timeout_s), ("--wait-workers", wait_workers_s)):
        _positive(option, value)
    if stall_timeout_s is not None:
        _positive("--stall-timeout", stall_timeout_s)
    out = Path(out)
    resuming = _check_out(out, spec)
    lock = DirLock(out)
    lock.check()
    layout = table_columns(spec)
    cases = spec.cases()
    found = read_rows(out / "cases.csv", layout.header) if resuming else None
    done = _kept(found.rows if found else {}, len(cases), rerun_failed)
    rewrite = bool(found) and (found.torn or len(done) != len(found.rows))
    writer = Writer(spec, out, layout, cases, done, rewrite=rewrite, resuming=resuming, lock=lock)
    todo = [c for c in range(len(cases)) if c not in done]
    say = _printer(quiet)
    resume = resume_command or (f"flexdeploy sweep {path_or_dict} --out {out}"
                                if not isinstance(path_or_dict, dict) else None)
    t0 = time.perf_counter()
    previous = _previous_nominal(out) if resuming else None
    if not todo:  # nothing left to run: no cluster
        writer.open()
        if previous is None:
            previous = run_case(-1, spec.base_config, [], layout.results)
        writer.nominal_row = previous
        try:
            return _finish(writer, resume, n_workers=0, t0=t0, t_cases=time.perf_counter(), cases_s=0.0, warm_s=0.0)
        finally:
            writer.close()
    opts = ClusterOptions(workers=workers, scheduler=scheduler, connect_timeout_s=connect_timeout_s,
                          wait_workers_s=wait_workers_s, stall_timeout_s=stall_timeout_s)
    keep = str((out / "cases").resolve()) if keep_series else None
    title = spec.base_config.get("title")
    cluster = runner = None

    def submit(case: int):
        overrides = spec.overrides(cases[case]) if case >= 0 else []
        fut = cluster.client.submit(run_case, case, spec.base_config, overrides, layout.results, title,
                                    keep if case >= 0 else None, pure=False, retries=2)
        writer.open()  # (nothing is written before the first case is submitted)
        return fut

    bar = sys.stderr.isatty() if progress is None else bool(progress)
    prog = Progress(len(todo), writer, bar=bar and not quiet, lines=progress is None and not bar and not quiet, say=say)
    n_workers = warm_s = 0
    t_cases = time.perf_counter()
    try:
        try:
            cluster = open_cluster(client, opts, say)
            runner = CaseRunner(cluster, opts, submit, writer.row, say, on_progress=prog)
            n_workers = len(bounded(cluster.client, REPLY_S, "asking the scheduler for its workers",
                                    cluster.client.nthreads))
            say(f"{cluster.where}: {n_workers} worker{'s' if n_workers != 1 else ''}"
                + (f", dashboard {cluster.client.dashboard_link}" if _has_dashboard(cluster.client) else ""))
            warm_s = start_workers(cluster, spec.base_config, opts, say)
            t_cases = time.perf_counter()
            runner.run(([-1] if previous is None else []) + todo)
        except OSError as exc:  # a call to the scheduler failed: it is gone, or does not answer
            if cluster is None or cluster.client is None:
                raise
            raise fault_of(cluster.client, exc) from None
        finally:
            prog.close()
    except (KeyboardInterrupt, ClusterFault) as exc:
        with interrupts_ignored():
            if runner is not None and cluster.local is None:  # (a LocalCluster of its own closes with its tasks)
                runner.cancel()
            if cluster is not None:
                cluster.close(quiet=True)
            _stop(writer, resume, exc, t0, runner.stats if runner is not None else None)
    except BaseException:
        if cluster is not None:
            cluster.close(quiet=True)
        writer.close()
        raise
    cluster.close()
    if previous is not None:
        writer.nominal_row = previous
    try:
        return _finish(writer, resume, n_workers=n_workers, t0=t0, t_cases=t_cases,
                       cases_s=time.perf_counter() - t_cases, warm_s=warm_s, stats=runner.stats)
    finally:
        writer.close()


def _has_dashboard(client) -> bool:
    try:
        return bool(client.dashboard_link)
    except Exception:  # no dashboard (bokeh absent)
        return False


def _stop(writer: Writer, resume: str | None, exc: BaseException, t0: float, stats: RunStats | None) -> None:
    """After Ctrl-C or a cluster fault: the table of the cases done (if any file was
    written), then a one-line :class:`SweepInterrupted` or :class:`SweepStopped`."""
    done = len(writer.done) + sum(writer.counts.values())
    try:
        if writer.fd is not None:
            _finish(writer, resume, n_workers=0, t0=t0, t_cases=t0, cases_s=0.0, warm_s=0.0, stats=stats)
    finally:
        writer.close()
    state = f"{done} of {len(writer.cases)} cases done; run the same command again to resume"
    if isinstance(exc, KeyboardInterrupt):
        raise SweepInterrupted(f"interrupted: {state}") from None
    raise SweepStopped(f"{exc} after {state.replace(' done;', ';')}") from None


def _kept(rows: dict[int, dict[str, str]], n_cases: int, rerun_failed: bool) -> dict[int, dict[str, str]]:
    """The rows of a resumed sweep that stay: not those of a lost worker (run again), nor
    the failed ones with ``rerun_failed``."""
    return {c: r for c, r in rows.items() if c < n_cases and not r["reason"].startswith(LOST_WORKER)
            and not (rerun_failed and r["status"] == "failed")}


def _previous_nominal(out: Path) -> dict | None:
    try:
        return json.loads((out / "summary.json").read_text("utf-8"))["nominal"]["results"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _no_nan(x: Any) -> Any:
    """JSON data with NaN as null (strict JSON has no NaN)."""
    import numpy as np

    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_no_nan(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    return None if isinstance(x, float) and not math.isfinite(x) else x


def _finish(writer: Writer, resume: str | None, *, n_workers, t0, t_cases, cases_s, warm_s, stats=None):
    """cases.csv in case order, sweep.nc and summary.json (of the cases done so far); the Dataset."""
    spec, out, layout = writer.spec, writer.out, writer.layout
    rows = read_rows(writer.table, layout.header).rows
    write_table(writer.table, layout.header, rows)
    nominal_row = writer.nominal_row or {}
    nominal = {"parameters": spec.nominal(),
               "results": _no_nan({k: nominal_row.get(k) for k in ["status", "reason", *layout.result_names]})}
    n = len(writer.cases)
    ds = dataset(spec, layout, rows, writer.cases, nominal, n)
    tmp = out / f".sweep-{os.getpid()}.tmp.nc"
    ds.to_netcdf(str(tmp), engine="scipy")
    os.replace(tmp, out / "sweep.nc")
    by_status = {s: sum(1 for r in rows.values() if r["status"] == s) for s in STATUSES}
    ran = sum(writer.counts.values())
    simulated = max(writer.timing["simulated"], 1)
    summary = {"cases": n, **by_status, "skipped": len(writer.done), "complete": len(rows) == n,
               "workers": n_workers, "wall_s": time.perf_counter() - t0,
               "cases_per_minute": (ran / cases_s * 60.0) if ran and cases_s > 0 else None,
               "startup_s": t_cases - t0, "warm_up_s": warm_s, "cases_s": cases_s,
               "case_wall_s_mean": writer.timing["case_s"] / simulated,
               "simulate_s_mean": writer.timing["simulate_s"] / simulated,
               "recoveries": len(stats.recoveries) if stats else 0,
               "recovery_lines": list(stats.recoveries) if stats else [],
               "notes": list(spec.notes), "resume_command": resume, "nominal": nominal}
    atomic_text(out / "summary.json", json.dumps(summary, indent=2, default=json_default) + "\n")
    ds.attrs["sweep_summary_json"] = json.dumps(summary, default=json_default)
    return ds


# ----------------------------------------------------------------------------- a dry run
@dataclass(frozen=True)
class SweepPlan:
    """What a sweep would run (:func:`plan`): its cases, those done already, and one nominal
    run's time in this process."""

    spec: SweepSpec
    cases: list
    todo: list[int]
    nominal_simulate_s: float
    nominal_status: str


def plan(path_or_dict, out: str | Path = "sweep", rerun_failed: bool = False, max_cases: int = MAX_CASES) -> SweepPlan:
    """The cases a sweep would run into ``out`` (nothing is written, no cluster starts), and
    the time of one nominal run here (``simulate``'s wall time, the compile apart)."""
    spec = read_sweep(path_or_dict, max_cases=max_cases)
    out = Path(out)
    resuming = _check_out(out, spec)
    layout = table_columns(spec)
    cases = spec.cases()
    done = _kept(read_rows(out / "cases.csv", layout.header).rows if resuming else {}, len(cases), rerun_failed)
    todo = [c for c in range(len(cases)) if c not in done]
    row = run_case(-1, spec.base_config, [], layout.results)
    return SweepPlan(spec, cases, todo, float(row.get("simulate_s", math.nan)), row["status"])
