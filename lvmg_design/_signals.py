"""Quiet interrupts of the command-line tool: SIGINT/SIGTERM exit 130/143 with one line, no traceback.

Installed as the very first thing the package does when the running program is ``lvmg-design``
(the console script, or ``python -m lvmg_design``), so that Ctrl-C during the start-up imports
(numpy, pydantic, CasADi take a while) does not print a traceback either. Library users importing
``lvmg_design`` in their own program keep Python's default handlers.

What an interrupt does (issue 21, item 4):

1. the first SIGINT or SIGTERM prints ``lvmg-design: interrupted (SIGINT)`` once, records the
   signal (:func:`pending`) and raises :class:`SystemExit` (``128 + signum``), so ``finally`` blocks
   and context managers run (the report writer's staging folder is removed);
2. compiled solvers may swallow that exception: IPOPT (through CasADi's interrupt check) ends its
   solve with "user requested stop" or an evaluation error and returns normally, and a formulation
   would then go on with its next stage. Therefore every place that would carry the work on or
   claim a result calls :func:`checkpoint`, which raises the recorded exit again: after each IPOPT
   solve, before the status line or JSON document is printed, before a report set or a designed
   spec is renamed into place;
3. a watchdog thread started by the first signal ends the process :data:`GRACE` seconds later in
   any case (whatever the main thread is doing: a long LAPACK call, a cvxpy solve, a loop that
   swallows ``SystemExit``). It first runs the registered cleanups (:func:`on_exit`: the temporary
   files of the writers), waiting for a rename in progress (:func:`critical`) to finish, then
   calls ``os._exit(128 + signum)``. Nothing is half-written and no status line is printed after
   the signal.

Further signals after the first one change nothing (the exit is under way).

This module imports nothing heavy on purpose.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator

_SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: seconds between the first signal and the forced exit (the cleanups run first); long enough for
#: the ordinary ``SystemExit`` unwinding (a report staging folder of a few MB is removed in ms)
GRACE = 1.0

_pending: int | None = None
_cleanups: dict[int, Callable[[], None]] = {}
_next_id = 0
_lock = threading.RLock()           # held by a rename that must not be cut (report commit, spec file)


def pending() -> int | None:
    """The signal number of an interrupt received by the command, or ``None``."""
    return _pending


def exit_code() -> int | None:
    """``128 + signum`` of a received interrupt (130 SIGINT, 143 SIGTERM), or ``None``."""
    return None if _pending is None else 128 + _pending


def checkpoint() -> None:
    """Raise ``SystemExit(128 + signum)`` if an interrupt was received (see the module docstring)."""
    if _pending is not None:
        raise SystemExit(128 + _pending)


def on_exit(fn: Callable[[], None]) -> int:
    """Register a cleanup for the forced exit (temporary files); returns a key for :func:`forget`."""
    global _next_id
    with _lock:
        _next_id += 1
        _cleanups[_next_id] = fn
        return _next_id


def forget(key: int) -> None:
    """Unregister the cleanup ``key`` (the writer finished or cleaned up itself)."""
    with _lock:
        _cleanups.pop(key, None)


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """A short section (renames) the forced exit waits for; raises at once if already interrupted."""
    with _lock:
        checkpoint()
        yield


def _in_import(frame) -> bool:
    """Whether the interrupted frame runs inside the import machinery (a module being initialised)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _exit_now(code: int) -> None:
    """Run the registered cleanups and end the process at once (no exception unwinding)."""
    with _lock:                                    # a rename in progress finishes first
        for fn in list(_cleanups.values()):
            with contextlib.suppress(Exception):
                fn()
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        os._exit(code)


def _force_exit(code: int) -> None:
    time.sleep(GRACE)
    _exit_now(code)


def _handler(signum: int, frame) -> None:
    global _pending
    if _pending is not None:
        return                                     # the exit is under way; let the cleanup finish
    _pending = signum
    name = signal.Signals(signum).name
    try:
        sys.stderr.write(f"lvmg-design: interrupted ({name})\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    if _in_import(frame):
        # inside a module's initialisation (numpy's C extensions call back into Python there) an
        # exception becomes "SystemError: initialization ... raised unreported exception" with a
        # traceback; end here, quietly, after the cleanups (an import claims nothing and renames nothing)
        _exit_now(128 + signum)
    threading.Thread(target=_force_exit, args=(128 + signum,), name="lvmg-interrupt", daemon=True).start()
    raise SystemExit(128 + signum)


def install() -> None:
    """Install the quiet handlers (main thread only; elsewhere a no-op).

    A signal the parent set to be ignored (``nohup``, a background job of a script) stays ignored.
    """
    for sig in _SIGNALS:
        try:
            if signal.getsignal(sig) is not signal.SIG_IGN:
                signal.signal(sig, _handler)
        except (ValueError, OSError):
            return


def is_cli() -> bool:
    """Whether the running program is the ``lvmg-design`` command."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return prog in ("lvmg-design", "lvmg-design.exe") or (prog == "-m" and "lvmg_design" in " ".join(sys.orig_argv)
                                                           if hasattr(sys, "orig_argv") else False)


def install_if_cli() -> None:
    if is_cli():
        install()


install_if_cli()       # on import, as the first thing lvmg_design/__init__.py does
