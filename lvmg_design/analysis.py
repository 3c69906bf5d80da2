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
    shunts = (getattr(op, "extra", None) or {}).get("shunts") or []
    # the shunt adds modes only where branch currents are states (network-dynamic, detailed)
    if shunts and any(st.endswith(".i_d") for st in getattr(sm, "states", ())):
        from .modal import label_shunt_modes

        modal = label_shunt_modes(modal, [sh["node"] for sh in shunts])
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
    from .perunit import voltage_basis

    mdl = build_model(spec, model, equilibrium)
    results = tuple(analyze_scenario(mdl, sc, participation) for sc in spec.scenarios)
    warnings, notes = merged_lines(spec) if mdl.name == "simplified" else ((), ())
    return AnalysisResult(name=spec.name, model=mdl.name, scenarios=results,
                          voltage_basis=voltage_basis(spec.system.phases, spec.system.nominal_voltage),
                          model_warnings=warnings, model_notes=notes)


def merged_lines(spec: Spec) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """What the simplified model does with the spec's lines: ``(warnings, notes)``.

    The simplified model merges every node into one common bus and neglects the lines (eq. (1)).
    Where the lines form a mesh (a loop: more lines than the nodes they join minus the connected
    groups) that is a warning, since the loop's circulating flows and the nodes' separate voltages
    are lost and identical DGs show as duplicate modes; a radial feeder merged as the published
    method does gets a note. Either names the fidelities that represent the lines.
    """
    if not spec.lines:
        return (), ()
    nodes = sorted({n for ln in spec.lines for n in (ln.from_, ln.to)})
    parent = {n: n for n in nodes}

    def root(n: str) -> str:
        while parent[n] != n:
            n = parent[n]
        return n

    loops = 0
    for ln in spec.lines:
        a, b = root(ln.from_), root(ln.to)
        if a == b:
            loops += 1
        else:
            parent[a] = b
    shown = ", ".join(nodes[:8]) + (", ..." if len(nodes) > 8 else "")
    what = (f"the simplified model merges the {len(nodes)} nodes joined by lines ({shown}; {len(spec.lines)} "
            "line(s)) into one common bus and neglects the lines (eq. (1))")
    fix = "network-static and network-dynamic (and detailed) represent them: --model network-dynamic"
    if loops:
        return (f"{what}, including {loops} loop(s) of a meshed network; {fix}",), ()
    return (), (f"{what}; {fix}",)
