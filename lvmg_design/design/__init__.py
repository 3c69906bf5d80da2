"""Design problems (min-Z, max-droop): CasADi NLP, IPOPT, independent verification.

``min_z(spec)`` and ``max_droop(spec)`` return a :class:`DesignResult`; the
eigenvalue constraints are Lyapunov certificates on the reduced state matrix
(:mod:`.lmi`), per-mode exact eigenvalues (:mod:`.spectral`) or the smoothed
spectral abscissa (:mod:`.ssa`), the equilibrium is part of the NLP
(:mod:`.nlp`), classes of identical units stay aggregated (the class linearisation of
:class:`lvmg_design.models.fleet.FleetModel`, read by :mod:`.classes`), the robust design over
the tolerances box is :mod:`.robust`, and every answer is verified by :mod:`lvmg_design.certify`.
"""

from .result import DesignResult
from .robust import max_droop, min_z  # problems.min_z/max_droop, robust with design.robust

__all__ = ["DesignResult", "max_droop", "min_z"]
