"""Exceptions of lvmg_design.

They subclass built-ins (as python-control does) so that library users can
catch them naturally; only :mod:`lvmg_design.cli` maps them to exit codes:
``SpecError`` -> 2, ``InfeasibleOperatingPoint`` / ``SolverFailure`` /
``CheckFailed`` -> 1.
"""

from __future__ import annotations


class SpecError(ValueError):
    """A spec, file or option is wrong.

    Parameters
    ----------
    problems
        ``(field_path, message)`` pairs; every problem of a spec is reported
        together, each with the path of the offending field
        (``dgs[1].coupling.L``).
    """

    def __init__(self, problems: list[tuple[str, str]] | str, source: str | None = None):
        if isinstance(problems, str):
            problems = [("", problems)]
        self.problems = list(problems)
        self.source = source
        super().__init__(self.one_line())

    def one_line(self) -> str:
        parts = [f"{path}: {msg}" if path else msg for path, msg in self.problems]
        head = f"{self.source}: " if self.source else ""
        return head + "; ".join(parts)


class InfeasibleOperatingPoint(ValueError):
    """No operating point exists with the chosen equilibrium method.

    Raised, for example, when a DG cannot deliver its droop share of the
    active power through its coupling impedance at nominal voltage
    (eq. (17) has no solution), or when the exact equilibrium does not
    converge.
    """

    def __init__(self, message: str, dg: str | None = None, scenario: str | None = None):
        self.dg = dg
        self.scenario = scenario
        super().__init__(message)


class SolverFailure(RuntimeError):
    """A numerical solver failed (no convergence, singular Jacobian)."""
