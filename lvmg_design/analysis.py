"""analyze: equilibrium, eigenvalues, modes and critical mode of every scenario.

spec -> ``build_model`` -> (per scenario) ``operating_point`` -> ``linearise`` -> ``modal`` ->
result, through the :class:`lvmg_design.core.Model` protocol: a fleet with classes gets the
structured class model (:class:`lvmg_design.models.fleet.FleetModel`) from ``build_model``.
"""

from __future__ import annotations

from .modal import ModalResult
from .models import build_model
from .results import AnalysisResult, FleetScenarioResult, ScenarioResult  # noqa: F401  (re-exported)
from .spec import Spec


def analyze_scenario(model, scenario, participation: bool = True) -> ScenarioResult:
    """One scenario through the :class:`lvmg_design.core.Model` protocol.

    Parameters
    ----------
    model
        A model from :func:`lvmg_design.models.build_model` (any fidelity, or the class fleet).
    scenario
        A scenario of the model's spec.
    participation
        Compute participation factors (the modal analysis is cheaper without).
    """
    from .safety import check_operating_point, check_spectrum

    op = model.operating_point(scenario)
    counts = model.unit_counts(op) if hasattr(model, "unit_counts") else None     # classes: units per entry
    check_operating_point(op, model.spec.system.nominal_voltage, counts)      # no verdict on a trivial root
    sm = model.linearise(op)
    if hasattr(model, "modal"):
        modal = model.modal(sm, participation)
    else:                                   # a model written before the protocol had ``modal``
        from .modal import analyse

        modal = analyse(sm, participation)
    # nor a verdict on a lost spectrum; Σλ = tr A is checked where the spectrum is A's own (a class
    # fleet's list carries multiplicities of blocks that are not in the coupled class matrix)
    eig = [m.eigenvalue for m in modal.eigenvalues]
    A = getattr(sm, "A", None)
    same = A is not None and all(m.multiplicity == 1 for m in modal.eigenvalues) and len(eig) == A.shape[0]
    check_spectrum(eig, A if same else None, op.scenario)
    if same and type(modal) is ModalResult:     # A's own spectrum: each verdict supported by its accuracy
        from .accuracy import resolve_modal

        modal = resolve_modal(sm, modal, model.spec, op.scenario)
    kind = getattr(model, "result_type", ScenarioResult)
    return kind.of(op, sm, modal)


def analyze(spec: Spec, model: str | None = None, equilibrium: str | None = None,
            participation: bool = True) -> AnalysisResult:
    """Analyse every scenario of ``spec`` with the chosen model.

    Parameters
    ----------
    spec
        The validated spec (:func:`lvmg_design.load_spec`).
    model
        ``simplified`` | ``network-static`` | ``network-dynamic`` (default: ``spec.analysis.model``).
        The simplified model of a fleet with classes (``count > 1``) or many units is the
        structured class model (exact class aggregation, :mod:`lvmg_design.aggregate`).
    equilibrium
        ``auto`` | ``analytic`` | ``exact`` (default: ``spec.analysis.equilibrium``).
    participation
        Compute participation factors.
    """
    mdl = build_model(spec, model, equilibrium)
    results = tuple(analyze_scenario(mdl, sc, participation) for sc in spec.scenarios)
    return AnalysisResult(name=spec.name, model=mdl.name, scenarios=results)
