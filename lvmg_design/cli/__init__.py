"""Command line: ``lvmg-design COMMAND SPEC [options]``.

The only place (with :mod:`lvmg_design.report`) that touches the terminal and
the disk. Exceptions map to exit codes here: a bad spec, file or option -> 2
with one line on stderr naming the field; an infeasible operating point,
an infeasible design or a failed check -> 1; never a traceback (set
``LVMG_DEBUG=1`` to see one for an internal error).

The package: :mod:`.main` (the ``lvmg-design`` group, exceptions -> exit codes), :mod:`.common`
(options every command shares: ``--json``, ``--report``, ``--model``/``--equilibrium``, the
constraint overrides, progress bars), and one module per command. The text each command prints
is :mod:`lvmg_design.text` (the same as ``str(result)`` in Python).
"""

from __future__ import annotations

from .common import EQUILIBRIUM_CHOICES, MODEL_CHOICES, Failed, emit_json, load
from .main import cli, main, run

__all__ = ["EQUILIBRIUM_CHOICES", "MODEL_CHOICES", "Failed", "cli", "emit_json", "load", "main", "run"]
