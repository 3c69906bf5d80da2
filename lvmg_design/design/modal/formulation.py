"""The fleet-scale formulation of the design NLP (``design.formulation: modal``, issue 19).

:class:`Modal` is the :class:`lvmg_design.design.formulation.Formulation` of this package: it takes the
whole problem (``direct = True``), so :func:`lvmg_design.design.nlp.solve` hands it the spec, the model,
the parametrisation, the start and the IPOPT options instead of a symbolic reduced matrix; the rows are
numeric, on the network model itself (:mod:`lvmg_design.design.modal.evaluator`). It is registered in
:data:`lvmg_design.design.formulation.FORMULATIONS` when the package is imported.
"""

from __future__ import annotations

import numpy as np

from ..formulation import FORMULATIONS, NlpOutcome
from .route import solve


class Modal:
    """Fleet scale: :func:`lvmg_design.design.modal.solve` on the whole problem, as an ``NlpOutcome``."""

    name, direct = "modal", True

    def solve_direct(self, spec, mdl, par, x0: np.ndarray, ipopt: dict | None, verify=None) -> NlpOutcome:
        """Design from ``x0`` in ``mdl``'s network model (the formulation protocol's direct entry); ``verify``:
        the caller's ``x -> Verification`` for the answer's gate (:func:`lvmg_design.design.modal.solve`)."""
        return NlpOutcome(**solve(spec, par, x0, mdl.name, ipopt, mdl=mdl, verify=verify))


FORMULATIONS.setdefault("modal", Modal)
