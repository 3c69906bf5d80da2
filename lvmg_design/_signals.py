"""Quiet interrupts of the command-line tool: SIGINT/SIGTERM exit 130/143 with one line, no traceback.

Installed as the very first thing the package does when the running program is ``lvmg-design``
(the console script, or ``python -m lvmg_design``), so that Ctrl-C during the start-up imports
(numpy, pydantic, CasADi take a while) does not print a traceback either. The handler raises
:class:`SystemExit`, so ``finally`` blocks and context managers still run (the report writer's
staging folder is removed); further interrupts during that cleanup are ignored. Library users
importing ``lvmg_design`` in their own program keep Python's default handlers.

This module imports nothing heavy on purpose.
"""

from __future__ import annotations

import os
import signal
import sys

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _handler(signum: int, frame) -> None:  # noqa: ARG001 - signal handler signature
    for sig in _SIGNALS:
        try:
            signal.signal(sig, signal.SIG_IGN)     # one interrupt is enough; let the cleanup finish
        except (ValueError, OSError):
            pass
    name = signal.Signals(signum).name
    try:
        sys.stderr.write(f"lvmg-design: interrupted ({name})\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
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
