"""lvmg_design: parameter design of islanded droop-controlled LV microgrids.

Data flow: ``load_spec`` -> ``build_model`` -> ``model.operating_point`` ->
``model.linearise`` -> ``modal.analyse`` (or ``analyze`` for all scenarios at once).
"""

from __future__ import annotations

from .analysis import AnalysisResult, analyze
from .check import CheckResult, check
from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from .models import build_model
from .spec import Spec, load_spec, parse_spec
from .sweep import SweepResult, sweep

__version__ = "0.1.0"

__all__ = [
    "AnalysisResult",
    "CheckResult",
    "InfeasibleOperatingPoint",
    "SolverFailure",
    "Spec",
    "SpecError",
    "SweepResult",
    "analyze",
    "build_model",
    "check",
    "load_spec",
    "parse_spec",
    "sweep",
    "__version__",
]
