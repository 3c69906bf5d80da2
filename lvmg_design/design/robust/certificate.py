"""The Monte Carlo certificate of a robust design and the budgets checked before any work (:mod:`.robust`).

The certificate is a ``study`` of the design (fixed seed) in the verification model:
``design.certificate_samples`` samples where the simplified model is the verification model, or
as many as :data:`CERTIFICATE_SECONDS` allow at the rate a pilot study measures (network models
evaluate ~25-600 samples/s); :func:`certificate_plan` says which.
"""

from __future__ import annotations

import math
import time

from ...errors import SpecError
from ...spec import Spec
from .box import DRAW, LOCAL_EVALUATIONS, MAX_VERTICES, MAX_VERTICES_NETWORK, ROBUST_ITERATIONS, STARTS

#: seconds of network-model study the certificate may take at the measured rate
CERTIFICATE_SECONDS = 30.0
#: the certificate's seed (fixed: the same design, the same certificate)
CERTIFICATE_SEED = 1
#: a network-model certificate has at least this many samples (whatever the measured rate)
CERTIFICATE_MIN_NETWORK = 200
#: samples of the pilot study that measures the certificate's rate (network models)
PILOT_SAMPLES = 40
#: cap of the per-DG robust NLP's scenario loop (:mod:`.per_dg`), counted in the budget here
NLP_ITERATIONS = ROBUST_ITERATIONS


def study_rate(spec: Spec, model: str, equilibrium: str | None) -> float:
    """Samples per second of a ``study`` of ``spec`` in ``model``, ``inf`` for the simplified model's
    batches (measured too where the spec takes the per-sample path, :func:`lvmg_design.study.needs_per_sample`).

    Two pilots (``PILOT_SAMPLES // 4`` and ``PILOT_SAMPLES`` samples): the difference of their
    times is the per-sample cost without the compilation each study does once.
    """
    from ...study import needs_per_sample, run_study

    if model == "simplified" and not needs_per_sample(spec):
        return math.inf
    times = []
    for n in (PILOT_SAMPLES // 4, PILOT_SAMPLES):
        t0 = time.perf_counter()
        run_study(spec, n, seed=CERTIFICATE_SEED + 1, equilibrium=equilibrium, model=model)
        times.append(time.perf_counter() - t0)
    per_sample = max((times[1] - times[0]) / (PILOT_SAMPLES - PILOT_SAMPLES // 4), times[1] / PILOT_SAMPLES / 10)
    return 1.0 / per_sample


def certificate_plan(model: str, requested: int, rate: float) -> tuple[int, str]:
    """Samples of the certificate in ``model`` and the sentence saying why that many."""
    if model == "simplified" and not math.isfinite(rate):
        return requested, ""
    affordable = max(CERTIFICATE_MIN_NETWORK, int(CERTIFICATE_SECONDS * rate)) if math.isfinite(rate) else requested
    n = min(requested, affordable)
    if n == requested:
        return n, ""
    return n, (f"{model}: {n} of the {requested} requested samples (a pilot study measured {rate:.0f} "
               f"samples/s, a {CERTIFICATE_SECONDS:.0f} s budget per certificate; certify with more using "
               "lvmg-design study on the design, or design with verify_model: simplified)")


def certificate(spec: Spec, model: str, samples: int, equilibrium: str | None) -> tuple[dict, object]:
    """Monte Carlo certificate of a design: ``study`` in ``model`` with the fixed seed."""
    from ...study import run_study

    st = run_study(spec, samples, seed=CERTIFICATE_SEED, equilibrium=equilibrium, model=model)
    lo, hi = st.interval()
    worst = st.sample_dict(st.worst)
    return {"model": model, "samples": samples, "seed": CERTIFICATE_SEED, "probability": st.probability,
            "interval": [lo, hi], "passed": int(st.passed.sum()), "failed": int((~st.passed).sum()),
            "worst": worst}, st


def certify(spec: Spec, model: str, requested: int, equilibrium: str | None) -> tuple[dict, object, str]:
    """:func:`certificate` of ``spec`` with the samples of :func:`certificate_plan` (the measured rate):
    ``(block, study, note)``."""
    n, note = certificate_plan(model, requested, study_rate(spec, model, equilibrium))
    cert, st = certificate(spec, model, n, equilibrium)
    return cert, st, note


def check_robust(spec: Spec) -> None:
    """``SpecError`` (exit 2) before any work: a robust design needs tolerances, the certificate a budget."""
    if not spec.tolerances:
        raise SpecError([("design.robust", "a robust design needs tolerances (e.g. tolerances: "
                          "{dgs.*.coupling.Z: 0.1}): the box the design must meet the constraints on")])
    from ...study import needs_per_sample, varied_fields

    p = len(varied_fields(spec))
    _check_budget(spec.design.certificate_samples)
    network = (spec.design.verify_model != "simplified" or spec.analysis.model != "simplified"
               or needs_per_sample(spec))      # secondary loops, voltage-dependent loads: per sample as check
    _check_search_budget(p, network)


def _check_budget(samples: int) -> None:
    from ...limits import Limits

    lim = Limits.from_env()
    if samples > lim.samples:
        raise SpecError([("design.certificate_samples", f"a certificate of {samples} samples exceeds the limit "
                          f"of {lim.samples} (LVMG_MAX_SAMPLES); refused before any work")])


def search_evaluations(p: int, network: bool, scenarios: int | None = None) -> int:
    """Upper estimate of the exact evaluations of one :func:`.box.worst_case` over ``p`` toleranced fields.

    The candidates (the nominal point, every vertex up to :data:`.box.MAX_VERTICES` /
    :data:`.box.MAX_VERTICES_NETWORK` or the ``2p`` axis points, sign vertex and ``p`` neighbours, the
    study draw, the scenario points) and :data:`.box.STARTS` L-BFGS-B searches of at most
    :data:`.box.LOCAL_EVALUATIONS` batches of ``p + 1`` each (doubled: L-BFGS-B may finish its last line
    search past ``maxfun``), plus one check per search.
    """
    limit = MAX_VERTICES_NETWORK if network else MAX_VERTICES
    corners = 2 ** p if p < 63 and 2 ** p <= limit else 3 * p + 1
    scenarios = (1 + STARTS + ROBUST_ITERATIONS + 1) if scenarios is None else scenarios
    draw = DRAW["network" if network else "simplified"]
    return 1 + corners + draw + scenarios + STARTS * (2 * LOCAL_EVALUATIONS * (p + 1) + 1)


def robust_evaluations(p: int, network: bool) -> int:
    """Upper estimate of the worst-case evaluations of a robust design: the ray loop and the per-DG NLP
    loop (:data:`.box.ROBUST_ITERATIONS`, :data:`NLP_ITERATIONS` searches each), each run again once after
    a failing certificate."""
    return 2 * (ROBUST_ITERATIONS + NLP_ITERATIONS) * search_evaluations(p, network)


def _check_search_budget(p: int, network: bool) -> None:
    """``SpecError`` (exit 2) when the worst-case searches could evaluate more than ``LVMG_MAX_SAMPLES``."""
    from ...limits import Limits

    lim = Limits.from_env()
    n = robust_evaluations(p, network)
    if n > lim.samples:
        raise SpecError([("tolerances", f"a robust design over {p} toleranced fields may take {n} exact "
                          f"evaluations in its worst-case searches, over the limit of {lim.samples} "
                          "(LVMG_MAX_SAMPLES); refused before any work")])
