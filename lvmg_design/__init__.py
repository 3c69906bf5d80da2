"""lvmg_design: parameter design of islanded droop-controlled LV microgrids.

The public API (a notebook needs nothing else)::

    import lvmg_design as lv

    spec = lv.load_spec("problems/paper_test_microgrid.yaml")
    result = lv.analyze(spec)             # also: check, sweep, simulate, study, min_z, max_droop
    print(result)                         # the text the CLI prints
    result.to_dict()                      # the JSON of ``--json``
    result.tables()                       # the report's DataFrames (sheet name -> frame)
    lv.write_report("out.xlsx", spec, result)

Data flow: ``load_spec`` -> ``build_model`` (a :class:`Model`) -> ``model.operating_point`` ->
``model.linearise`` -> ``model.modal``; every command goes through it.

Note: the functions ``check``, ``sweep``, ``simulate`` and ``study`` share their names with
submodules; after ``import lvmg_design`` the attribute is the function. Reach a submodule's other
members with ``from lvmg_design.sweep import grid``.
"""

from __future__ import annotations

# first of all (import side effect): Ctrl-C during the imports below exits quietly (lvmg-design only)
from . import _signals  # noqa: F401
from .analysis import AnalysisResult, analyze
from .check import CheckResult, check
from .core import Model, OperatingPoint
from .design import DesignResult, max_droop, min_z
from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from .models import build_model
from .report import write_report
from .simulate import SimulationResult, simulate
from .spec import Spec, load_spec, parse_spec
from .study import StudyResult
from .study import run_study as study
from .sweep import SweepResult, sweep
from .tradeoff import TradeoffResult, tradeoff

__version__ = "0.1.0"

__all__ = [
    "AnalysisResult",
    "CheckResult",
    "DesignResult",
    "InfeasibleOperatingPoint",
    "Model",
    "OperatingPoint",
    "SimulationResult",
    "SolverFailure",
    "Spec",
    "SpecError",
    "StudyResult",
    "SweepResult",
    "TradeoffResult",
    "analyze",
    "build_model",
    "check",
    "load_spec",
    "max_droop",
    "min_z",
    "parse_spec",
    "simulate",
    "study",
    "sweep",
    "tradeoff",
    "write_report",
    "__version__",
]
