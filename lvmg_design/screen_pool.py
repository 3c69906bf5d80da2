"""Where the items of a screen run: a pool of worker processes on this machine, or a Dask cluster.

Both runners evaluate :func:`lvmg_design.screen.screen_item` on chunks of items and hand every
finished item to ``on_result(index, result)`` as soon as it is done (the caller journals it).
Workers receive the items (paths and import requests, a few hundred bytes each), never the spec
contents: they read the files themselves.

**Local pool** (:func:`run_local`): ``workers`` processes (forked from this one where the platform
allows, so no start-up imports; spawned elsewhere) stay alive for the whole screen and get chunks
of items. The parent knows which item each worker is on; with ``timeout`` a worker still on one
item after ``timeout`` seconds is killed (``SIGKILL``: also inside IPOPT or LAPACK), the item gets
a ``timeout`` row, a fresh worker takes the rest of its chunk. A worker that dies (a crash, the
out-of-memory killer) costs its item an ``error`` row and is replaced the same way. Workers ignore
SIGINT (a Ctrl-C on the terminal reaches the whole process group): the parent decides, and kills
them on its way out.

**Dask** (:func:`run_dask`): one task per chunk; in each Dask worker process the items of a task
run one at a time (a process-wide lock: the library is not designed for threads sharing one
interpreter, so use workers of one thread and several processes for parallelism). With
``timeout`` every item runs in a helper process of that Dask worker (started once, kept alive,
killed and restarted when an item overruns), as Dask itself cannot interrupt a running task.

Results are the same either way: the same function on the same inputs, in a process of the same
interpreter; the order of arrival does not matter (the table is sorted).
"""

from __future__ import annotations

import math
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from .errors import SpecError
from .screen import Item, Options, error_row, screen_item

OnResult = Callable[[int, dict], None]


def chunk_size(n: int, workers: int) -> int:
    """Items per chunk: about 8 chunks per worker (load balance), at most 32 (timeouts requeue the rest)."""
    return max(1, min(32, math.ceil(n / max(1, workers * 8))))


def timeout_result(item: Item, timeout: float) -> dict:
    row = error_row(item.label, f"stopped after the time budget of {timeout:g} s per spec (--spec-timeout)",
                    status="timeout")
    return {"rows": [row], "digest": None, "seconds": timeout, "cacheable": False}


def died_result(item: Item, how: str) -> dict:
    row = error_row(item.label, f"the worker process died on this spec ({how})")
    return {"rows": [row], "digest": None, "seconds": None, "cacheable": False}


def _exit_text(code: int | None) -> str:
    if code is None:
        return "no exit code"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


# -- local pool ---------------------------------------------------------------------------------------


def single_threaded() -> None:
    """One BLAS/OpenMP thread in this process: the parallelism of a screen is its processes.

    Each item's matrices are small (tens to hundreds of states); a multi-threaded LAPACK call on
    them spends its time handing work between threads, and with several workers on few cores the
    threads fight (a 13-DG network-dynamic check measured 0.28 s with one thread, 3.6 s with two,
    on 2 shared cores).
    """
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


#: a tiny spec evaluated once by every worker before its clock starts: the lazy imports (scipy's
#: root finders, pint's unit registry, the network model's CasADi functions) are paid there
_WARM_SPEC = """
name: warm-up
system: {phases: 3, nominal_voltage: 180, nominal_frequency: 60 Hz, power_filter_cutoff: 31.85}
dgs:
  - {name: DG1, node: a, m: 0.001, n: 0.001, coupling: {Z: 0.5, theta: 22.5 deg}}
  - {name: DG2, node: b, m: 0.001, n: 0.001, coupling: {R: 0.4, X: 0.2}}
loads: [{name: load, node: b, P: 10 kW, Q: 6 kvar}]
lines: [{name: ab, from: a, to: b, R: 0.05, X: 0.02}]
"""


_WARMED: set[tuple] = set()        # what this process has warmed up already


def warm(options: Options) -> None:
    """Evaluate a tiny spec as an item would be (before a worker's clock starts: imports are not the spec's time)."""
    from .check import check
    from .spec import parse_spec

    # without --model the specs choose (analysis.model): the two common fidelities
    models = [options.model] if options.model else ["simplified", "network-dynamic"]
    todo = [m for m in models if (m, options.equilibrium) not in _WARMED]
    if todo:
        spec = parse_spec(_WARM_SPEC, source="warm-up")
    for model in todo:
        check(spec, model=model, equilibrium=options.equilibrium if model == "simplified" else None,
              factors=model == "simplified")          # the factor searches' root finder too
        _WARMED.add((model, options.equilibrium))
    if options.design:
        import lvmg_design.design  # noqa: F401


READY = -1          # the index a worker sends once it is ready (its imports done)


def _worker_main(conn, options: Options) -> None:
    """A local worker: chunks in, one result per item out, until ``None`` or the parent is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)          # the parent decides about interrupts
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        warm(options)
        single_threaded()
        conn.send((READY, None))
        while True:
            try:
                chunk = conn.recv()
            except (EOFError, OSError):
                return
            if chunk is None:
                return
            for index, item in chunk:
                conn.send((index, screen_item(item, options)))
    finally:
        conn.close()


class _Worker:
    def __init__(self, ctx, options: Options):
        parent, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, options), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        self.queue: deque[tuple[int, Item]] = deque()
        self.since = time.monotonic()
        self.ready = False                  # the clock of its first item starts when it is ready

    def send(self, chunk: list[tuple[int, Item]]) -> None:
        if not self.queue:
            self.since = time.monotonic()
        self.queue.extend(chunk)
        self.conn.send(chunk)

    def stop(self, kill: bool = False) -> None:
        if kill:
            if self.proc.is_alive():
                self.proc.kill()
        else:
            try:
                self.conn.send(None)
            except (OSError, ValueError):
                pass
        self.proc.join(timeout=None if kill else 5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _context():
    import multiprocessing as mp

    if "fork" in mp.get_all_start_methods() and threading.active_count() == 1:
        return mp.get_context("fork")     # no imports to repeat; safe with one thread in this process
    return mp.get_context("spawn")


def run_local(items: list[tuple[int, Item]], options: Options, on_result: OnResult, workers: int = 1,
              timeout: float | None = None, chunk: int | None = None) -> None:
    """Evaluate ``items`` (``(index, item)`` pairs) on ``workers`` local processes (module docstring)."""
    if not items:
        return
    ctx = _context()
    size = chunk or chunk_size(len(items), workers)
    pending: deque[tuple[int, Item]] = deque(items)
    pool: list[_Worker] = []

    def refill(w: _Worker) -> None:
        if len(w.queue) <= 1 and pending:
            w.send([pending.popleft() for _ in range(min(size, len(pending)))])

    def replace(w: _Worker, result_of_head: Callable[[Item], dict], kill: bool) -> _Worker:
        head = w.queue.popleft()
        rest = list(w.queue)
        w.queue.clear()
        w.stop(kill=kill)
        on_result(head[0], result_of_head(head[1]))
        pending.extendleft(reversed(rest))
        fresh = _Worker(ctx, options)
        pool[pool.index(w)] = fresh
        return fresh

    from multiprocessing.connection import wait

    if ctx.get_start_method() == "fork":
        warm(options)                        # once here: every forked worker has it
    try:
        for _ in range(min(workers, len(items))):
            pool.append(_Worker(ctx, options))
        for w in pool:
            refill(w)
        while any(w.queue for w in pool):
            now = time.monotonic()
            wait_for = 0.5
            if timeout is not None:
                ends = [w.since + timeout - now for w in pool if w.queue and w.ready]
                wait_for = max(0.0, min([wait_for, *ends]))
            ready = wait([w.conn for w in pool if w.queue], timeout=wait_for)
            for w in list(pool):
                if w.conn not in ready:
                    continue
                try:
                    index, result = w.conn.recv()
                except (EOFError, OSError):
                    w.proc.join(timeout=5)
                    how = _exit_text(w.proc.exitcode)
                    refill(replace(w, lambda it, how=how: died_result(it, how), kill=True))
                    continue
                w.since = time.monotonic()
                if index == READY:
                    w.ready = True
                    continue
                head = w.queue.popleft()
                assert head[0] == index, "a worker answered out of order"
                on_result(index, result)
                refill(w)
            if timeout is not None:
                now = time.monotonic()
                for w in list(pool):
                    if w.queue and w.ready and now - w.since > timeout and w.conn not in ready:
                        refill(replace(w, lambda it: timeout_result(it, timeout), kill=True))
            for w in list(pool):
                if w.queue and not w.proc.is_alive() and not w.conn.poll():
                    how = _exit_text(w.proc.exitcode)
                    refill(replace(w, lambda it, how=how: died_result(it, how), kill=True))
    finally:
        for w in pool:
            w.stop(kill=bool(w.queue))


# -- Dask ------------------------------------------------------------------------------------------

_LOCK = threading.Lock()
_HELPER: dict[str, Any] = {}


def _helper_main(read_fd: int, write_fd: int) -> None:
    """The helper process of a Dask worker (timeouts): items in, results out, over its own pipes."""
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    inbox, outbox = Connection(read_fd, writable=False), Connection(write_fd, readable=False)
    warm(Options(model="network-dynamic"))
    single_threaded()
    outbox.send(READY)
    while True:
        try:
            msg = inbox.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        item, options = msg
        outbox.send(screen_item(item, options))


class _Helper:
    """A helper process started with this interpreter, talking over two pipes (not stdout: solvers print)."""

    def __init__(self):
        from multiprocessing.connection import Connection

        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        code = f"from lvmg_design.screen_pool import _helper_main; _helper_main({to_r}, {from_w})"
        self.proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=(to_r, from_w),
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        os.close(to_r)
        os.close(from_w)
        self.send_conn = Connection(to_w, readable=False)
        self.recv_conn = Connection(from_r, writable=False)
        if self.recv_conn.recv() != READY:          # imports done: the clock of an item starts after
            raise OSError("the helper process did not start")

    def run(self, item: Item, options: Options, timeout: float) -> dict | None:
        """The result, or ``None`` when the item overran ``timeout`` (the helper is then killed)."""
        self.send_conn.send((item, options))
        if not self.recv_conn.poll(timeout):
            self.close(kill=True)
            return None
        return self.recv_conn.recv()

    def close(self, kill: bool = False) -> None:
        if kill:
            self.proc.kill()
        else:
            try:
                self.send_conn.send(None)
            except OSError:
                pass
        try:
            self.proc.wait(timeout=None if kill else 5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.send_conn.close()
        self.recv_conn.close()


def dask_chunk(chunk: list[tuple[int, Item]], options: Options, timeout: float | None) -> list[tuple[int, dict]]:
    """A Dask task: the items of one chunk, one at a time in this worker process (module docstring)."""
    out = []
    with _LOCK:
        if not _HELPER.get("threads"):
            single_threaded()
            _HELPER["threads"] = True
        for index, item in chunk:
            if timeout is None:
                out.append((index, screen_item(item, options)))
                continue
            helper = _HELPER.get("helper")
            if helper is None or helper.proc.poll() is not None:
                helper = _HELPER["helper"] = _Helper()
            try:
                result = helper.run(item, options, timeout)
            except (EOFError, OSError):
                _HELPER.pop("helper", None)
                result = died_result(item, _exit_text(helper.proc.wait()))
            if result is None:
                _HELPER.pop("helper", None)
                result = timeout_result(item, timeout)
            out.append((index, result))
    return out


def connect(address: str):
    """A Dask client of the scheduler at ``address``; ``SpecError`` naming ``scheduler`` if unreachable."""
    from .errors import SpecError

    try:
        from distributed import Client
    except ImportError:
        raise SpecError([("scheduler", "Dask is not installed (pip install 'lvmg-design[dask]')")],
                        source="option") from None
    try:
        return Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SpecError([("scheduler", f"cannot reach the Dask scheduler at {address!r} ({exc})")],
                        source="option") from None


def run_dask(address: str, items: list[tuple[int, Item]], options: Options, on_result: OnResult,
             timeout: float | None = None, chunk: int | None = None) -> None:
    """Evaluate ``items`` on the Dask cluster at ``address`` (one task per chunk; module docstring)."""
    if not items:
        return
    from distributed import as_completed

    client = connect(address)
    futures = []
    try:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        size = chunk or chunk_size(len(items), workers)
        chunks = [items[i:i + size] for i in range(0, len(items), size)]
        futures = [client.submit(dask_chunk, c, options, timeout, pure=False) for c in chunks]
        for fut in as_completed(futures):
            for index, result in fut.result():
                on_result(index, result)
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
        client.close()


def pickled_size(obj: Any) -> int:
    """Bytes of ``obj`` pickled (what a chunk costs to ship; the benchmark reports it)."""
    return len(pickle.dumps(obj))


# -- one screen: cache look-up, the runner, the rows -----------------------------------------------


class Outcome:
    """The rows of a finished (or interrupted) screen and what it cost."""

    def __init__(self, items: int):
        self.items = items
        self.rows_by_item: dict[int, list[dict]] = {}
        self.computed = 0
        self.cached = 0
        self.unreadable = 0
        self.compute_seconds = 0.0          # wall seconds of the computed items, summed
        self.cpu_seconds = 0.0              # their CPU seconds (the worker processes'), summed

    @property
    def rows(self) -> list[dict]:
        from .screen import worst_first

        return worst_first([r for i in sorted(self.rows_by_item) for r in self.rows_by_item[i]])


def run_screen(items: list[Item], options: Options, cached: dict[str, dict] | None = None,
               record: Callable[[str, dict], None] | None = None, workers: int = 1,
               scheduler: str | None = None, timeout: float | None = None,
               progress: Callable[[int], None] | None = None, chunk: int | None = None) -> Outcome:
    """Screen ``items``: rows from ``cached`` where the key matches, the rest on the runner.

    Parameters
    ----------
    items
        What to screen (:func:`lvmg_design.screen.collect`).
    options
        The command's options (model, constraints, design, factors).
    cached
        Records of earlier runs by :func:`lvmg_design.screen.item_key` (the journal).
    record
        Called with ``(key, record)`` for every item computed whose result may be cached (the
        caller appends it to the journal at once).
    workers, scheduler, timeout, chunk
        Local pool size, or the Dask scheduler address; per-item time budget in seconds.
    progress
        Called with the number of items finished (cached ones first, in one call).
    """
    from .screen import content_digest, item_key, package_version

    cached = cached or {}
    version = package_version()
    out = Outcome(len(items))
    todo: list[tuple[int, Item]] = []
    keys: dict[int, tuple[str, str]] = {}
    for i, item in enumerate(items):
        try:
            digest = content_digest(item)
        except SpecError as exc:                # unreadable: its row at once, never cached
            out.rows_by_item[i] = [error_row(item.label, exc.one_line())]
            out.unreadable += 1
            continue
        key = item_key(item, options, digest, version)
        hit = cached.get(key)
        if hit is not None:
            out.rows_by_item[i] = hit["rows"]
            out.cached += 1
        else:
            keys[i] = (key, digest)
            todo.append((i, item))
    if progress and len(items) - len(todo):
        progress(len(items) - len(todo))

    def on_result(index: int, result: dict) -> None:
        out.rows_by_item[index] = result["rows"]
        out.computed += 1
        out.compute_seconds += result.get("seconds") or 0.0
        out.cpu_seconds += result.get("cpu_seconds") or 0.0
        key, digest = keys[index]
        # cached only what was read as hashed (a file edited meanwhile is recomputed next time)
        if record is not None and result.get("cacheable") and result.get("digest") == digest:
            record(key, {"spec": items[index].label, "rows": result["rows"], "seconds": result.get("seconds")})
        if progress:
            progress(1)

    if scheduler is None:
        run_local(todo, options, on_result, workers=workers, timeout=timeout, chunk=chunk)
    else:
        run_dask(scheduler, todo, options, on_result, timeout=timeout, chunk=chunk)
    return out
