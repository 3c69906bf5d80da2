"""lvmg_design: parameter design of islanded droop-controlled LV microgrids.

Data flow: ``load_spec`` -> ``build_model`` -> ``model.operating_point`` ->
``model.linearise`` -> ``modal.analyse`` (or ``analyze`` for all scenarios at once).
"""

from __future__ import annotations

# first of all (import side effect): Ctrl-C during the imports below exits quietly (lvmg-design only)
from . import _signals  # noqa: F401
from .analysis import AnalysisResult, analyze
from .errors import InfeasibleOperatingPoint, SolverFailure, SpecError
from .models import build_model
from .spec import Spec, load_spec, parse_spec

__version__ = "0.1.0"

__all__ = [
    "AnalysisResult",
    "InfeasibleOperatingPoint",
    "SolverFailure",
    "Spec",
    "SpecError",
    "analyze",
    "build_model",
    "load_spec",
    "parse_spec",
    "__version__",
]
