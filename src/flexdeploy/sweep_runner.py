"""Running the cases of a sweep on its cluster (:class:`CaseRunner`), every wait bounded.

The runner submits the cases (a window of a few per worker thread) and collects their
rows. It waits with ``distributed.wait(..., timeout=)`` in short ticks, fetches results
with bounded gathers, and, when no case has completed for the stall timeout while cases
are in flight, asks the scheduler where each of them is:

* a result that is already there (its completion never reached this client) is fetched
  from its worker;
* a task the scheduler lost, or holds as erred or released, is submitted again;
* a worker that has stopped answering the scheduler (a frozen process) while it holds a
  case is restarted by its nanny, or removed from the cluster without one
  (``Client.restart_workers``), as the scheduler's own ``worker-ttl`` would remove it
  later; its cases run again.

Each recovery is one line on stderr and is counted; a case recovered MAX_RECOVERIES times
is a ``failed`` row. A lost scheduler, or no worker left for ``wait_workers_s``, stops the
sweep (:class:`~flexdeploy.sweep_cluster.ClusterFault`).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .sweep_cluster import (
    REPLY_S,
    TICK_S,
    Cluster,
    ClusterFault,
    ClusterOptions,
    NoAnswer,
    bounded,
    check_connected,
    heard,
)
from .sweep_table import LOST_WORKER, one_line

MAX_RECOVERIES = 3  # recoveries of one case before it is recorded failed
WINDOW_PER_THREAD = 2  # cases in flight per worker thread (one running, one queued behind it)


def _where(keys: list, dask_scheduler=None) -> dict:
    """On the scheduler: each task's state, the worker processing it, the workers holding
    its result (``None`` for a task the scheduler does not know)."""
    out = {}
    for k in keys:
        ts = dask_scheduler.tasks.get(k)
        out[k] = None if ts is None else {
            "state": ts.state, "processing_on": ts.processing_on.address if ts.processing_on else None,
            "who_has": sorted(ws.address for ws in (ts.who_has or ()))}
    return out


def _held_result(key, dask_worker=None):
    """On a worker: the result it holds under ``key``."""
    return dask_worker.data[key]


async def _restart_worker(address: str, timeout_s: float, dask_scheduler=None) -> str:
    """On the scheduler: restart a worker (``Scheduler.restart_workers``, what
    ``Client.restart_workers`` calls), without waiting for the new process to join; "OK",
    or "removed" / "timed out" when it was removed instead."""
    out = await dask_scheduler.restart_workers([address], timeout=timeout_s, wait_for_workers=False, on_error="return",
                                               stimulus_id=f"flexdeploy-silent-worker-{time.time()}")
    return out.get(address, "removed")


@dataclass
class InFlight:
    case: int
    recoveries: int = 0


@dataclass
class RunStats:
    """What running the cases took: the recoveries (one line each) and the longest case."""

    recoveries: list[str] = field(default_factory=list)
    longest_case_s: float = 0.0


class CaseRunner:
    """Runs cases on a cluster: ``submit(case)`` makes a case's future, ``on_row(case, row)``
    takes its row when it is done (``on_progress(stats)`` is called every tick)."""

    def __init__(self, cluster: Cluster, opts: ClusterOptions, submit: Callable[[int], Any],
                 on_row: Callable[[int, dict], None], say: Callable[[str], None],
                 on_progress: Callable[[RunStats], None] | None = None):
        self.cluster, self.client, self.opts = cluster, cluster.client, opts
        self.submit, self.on_row, self.say, self.on_progress = submit, on_row, say, on_progress
        self.inflight: dict[Any, InFlight] = {}
        self.stats = RunStats()
        self.threads = 1
        self._threads_at = -math.inf
        self._last_completion = time.monotonic()

    # -- the loop
    def run(self, cases: list[int]) -> RunStats:
        queue = deque(cases)
        self._last_completion = time.monotonic()
        while queue or self.inflight:
            self._refill(queue)
            done = self._wait()
            if done:
                self._collect(done)
            check_connected(self.client)
            now = time.monotonic()
            if self.inflight and now - self._last_completion > self.opts.stall_s(self.stats.longest_case_s):
                self._recover()
                self._last_completion = time.monotonic()  # the next look after another stall timeout
            if self.on_progress is not None:
                self.on_progress(self.stats)
        return self.stats

    def cancel(self) -> None:
        """Cancel the cases in flight (on an interruption; bounded)."""
        if self.inflight:
            try:
                bounded(self.client, REPLY_S, "cancelling the cases in flight", self.client.cancel,
                        list(self.inflight))
            except Exception:  # the cluster is being closed anyway
                pass
            self.inflight.clear()

    def _refill(self, queue: deque) -> None:
        now = time.monotonic()
        if now - self._threads_at > 5.0:  # workers may join or leave
            threads = bounded(self.client, REPLY_S, "asking the scheduler for its workers", self.client.nthreads)
            self.threads, self._threads_at = max(1, sum(threads.values())), now
        while queue and len(self.inflight) < WINDOW_PER_THREAD * self.threads + 2:
            case = queue.popleft()
            self.inflight[self.submit(case)] = InFlight(case)

    def _wait(self) -> dict:
        """The futures done within a tick, with their status then (a status may change
        later, as the client hears from the scheduler)."""
        from distributed import wait
        from distributed.client import FuturesCancelledError

        futures = list(self.inflight)
        try:
            with self.client.as_current():  # (wait uses the current client; this process may hold others)
                wait(futures, timeout=TICK_S, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return {}
        except FuturesCancelledError:
            check_connected(self.client)  # cancelled with the connection: the scheduler is lost
        status = {f: f.status for f in futures}
        return {f: s for f, s in status.items() if s in ("finished", "error", "cancelled")}

    # -- completions
    def _collect(self, done: dict) -> None:
        finished = [f for f, s in done.items() if s == "finished"]
        if finished:
            try:
                rows = bounded(self.client, REPLY_S, "fetching results", self.client.gather, finished)
            except Exception as exc:  # no answer, or lost as it was fetched: run again
                check_connected(self.client)
                for f in finished:
                    self._again(f, f"its result could not be fetched ({one_line(exc)})")
            else:
                for f, row in zip(finished, rows):
                    self._complete(f, row)
        for f, status in done.items():
            if f not in self.inflight:
                continue
            if status == "error":
                try:
                    exc = f.exception(timeout=REPLY_S)
                    msg = one_line(exc) if isinstance(exc, BaseException) else str(exc)
                except TimeoutError:
                    msg = f"its error did not arrive within {REPLY_S:g} s"
                # the task itself died (its worker, on every retry): failed, and run again on resume
                row = {"case": self.inflight[f].case, "status": "failed", "reason": f"{LOST_WORKER}: {msg}"}
                self._complete(f, row)
            elif status == "cancelled":
                self._again(f, "its task was cancelled")

    def _complete(self, f, row: dict) -> None:
        case = self.inflight.pop(f).case
        f.release()
        self._last_completion = time.monotonic()
        self.stats.longest_case_s = max(self.stats.longest_case_s, float(row.get("wall_s", 0.0) or 0.0))
        self.on_row(case, row)

    def _again(self, f, why: str) -> None:
        """Submit a case again (a recovery), or record it failed after MAX_RECOVERIES."""
        entry = self.inflight[f]
        if entry.recoveries >= MAX_RECOVERIES:
            self._complete(f, {"case": entry.case, "status": "failed",
                               "reason": f"{LOST_WORKER}: not completed after {MAX_RECOVERIES} recoveries ({why})"})
            return
        self._recovered(entry.case, f"{why}; submitted it again")
        del self.inflight[f]
        f.release()
        self.inflight[self.submit(entry.case)] = InFlight(entry.case, entry.recoveries + 1)

    def _recovered(self, case: int, what: str) -> None:
        line = f"recovered {'the nominal case' if case < 0 else f'case {case}'}: {what}"
        self.stats.recoveries.append(line)
        self.say(line)

    # -- a stall: where is each case?
    def _recover(self) -> None:
        stall = self.opts.stall_s(self.stats.longest_case_s)
        by_key = {f.key: f for f in self.inflight}
        where = bounded(self.client, REPLY_S, "asking the scheduler where the cases are", self.client.run_on_scheduler,
                        _where, list(by_key))
        ages = heard(self.client)
        if not ages:
            self._wait_for_workers()
            return
        silent = {w for w, age in ages.items() if age > self.opts.silent_s(self.stats.longest_case_s)}
        to_restart: dict[str, list[int]] = {}
        for key, info in where.items():
            f = by_key[key]
            if f not in self.inflight:
                continue
            if info is None or info["state"] in ("erred", "released", "forgotten"):
                self._again(f, f"the scheduler {'lost its task' if info is None else 'holds its task ' + info['state']}"
                            f" after no case completed for {stall:.0f} s")
            elif info["state"] == "memory":
                self._fetch(f, [w for w in info["who_has"] if w not in silent])
            elif info["state"] == "processing" and info["processing_on"] in silent:
                to_restart.setdefault(info["processing_on"], []).append(self.inflight[f].case)
        for worker, cases in to_restart.items():
            self._restart(worker, ages[worker], cases)

    def _restart(self, worker: str, silent_s: float, cases: list[int]) -> None:
        """A worker that holds cases and has stopped answering the scheduler: restarted by
        its nanny (which kills a frozen process), or removed from the cluster if it has no
        nanny or the nanny does not answer either. Either way the scheduler runs its cases
        again on a worker that answers."""
        outcome = bounded(self.client, 2 * REPLY_S, "restarting a silent worker", self.client.run_on_scheduler,
                          _restart_worker, worker, REPLY_S)
        for entry in self.inflight.values():
            if entry.case in cases:
                entry.recoveries += 1
        did = "restarted it" if outcome == "OK" else f"removed it from the cluster ({outcome})"
        names = ", ".join(str(c) for c in cases)
        line = (f"worker {worker} has not answered the scheduler for {silent_s:.0f} s (frozen?); {did}, and its "
                f"case{'s' if len(cases) > 1 else ''} {names} run again")
        self.stats.recoveries.append(line)
        self.say(line)

    def _fetch(self, f, holders: list[str]) -> None:
        """A result the scheduler holds whose completion never reached this client: fetch
        it from its worker."""
        try:
            if not holders:
                raise NoAnswer("its worker does not answer")
            got = bounded(self.client, REPLY_S, "fetching a result", self.client.run, _held_result, f.key,
                          workers=holders[:1])
            row = got[holders[0]]
        except (NoAnswer, KeyError, OSError) as exc:
            self._again(f, f"its result was finished but could not be fetched ({one_line(exc)})")
            return
        self._recovered(self.inflight[f].case, f"it had finished on {holders[0]}, but its completion never arrived; "
                        "fetched its result from the worker")
        self._complete(f, row)

    def _wait_for_workers(self) -> None:
        """Every worker has left: wait for one, up to the --wait-workers bound."""
        secs = self.opts.wait_workers_s
        self.say(f"no worker left in {self.cluster.where}; waiting up to {secs:g} s for one (--wait-workers)")
        try:
            self.client.wait_for_workers(1, timeout=secs)
        except TimeoutError:
            raise ClusterFault(f"no worker left in {self.cluster.where} for {secs:g} s") from None
