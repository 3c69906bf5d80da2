"""Exceptions of lvmg_design.

They subclass built-ins (as python-control does) so that library users can
catch them naturally; only :mod:`lvmg_design.cli` maps them to exit codes:
``SpecError`` -> 2, ``InfeasibleOperatingPoint`` / ``SolverFailure`` and a
negative answer (a failed check, an infeasible design) -> 1. Library errors name the function's
parameters (``t_end``, ``start``); the CLI renames them to its flags
(:meth:`SpecError.with_flags`).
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

    def with_flags(self, flags: dict[str, str]) -> SpecError:
        """The same error with function parameters named as command-line flags (the CLI's view).

        A problem path equal to a key of ``flags`` (or starting with it, then ``[`` or a space),
        a ``source`` equal to one, and a key written in backticks in a message (```start```)
        are replaced by the flag.

        Parameters
        ----------
        flags
            Parameter name -> flag, e.g. ``{"start": "--from", "t_end": "--t-end"}``.
        """
        def path(p: str) -> str:
            for key, flag in flags.items():
                if p == key or p.startswith((key + "[", key + " ")):
                    return flag + p[len(key):]
            return p

        def message(m: str) -> str:
            for key, flag in flags.items():
                m = m.replace(f"`{key}`", flag)
            return m

        source = flags.get(self.source, self.source) if self.source else self.source
        return SpecError([(path(p), message(m)) for p, m in self.problems], source)

    def one_line(self) -> str:
        """All problems on one line, each message and the whole line capped in length.

        A value echoed back in a message (``repr`` of a 2 MB string or of an expanded alias
        bomb) must not become a 2 MB error line: every message is cut at
        :data:`MAX_MESSAGE` characters and the line at :data:`MAX_LINE`.
        """
        parts = [_cap(f"{path}: {msg}" if path else msg, MAX_MESSAGE) for path, msg in self.problems]
        head = f"{_cap(self.source, 200)}: " if self.source else ""
        line = head + "; ".join(parts)
        if len(line) > MAX_LINE:
            line = line[: MAX_LINE - 40].rstrip() + f" ... ({len(self.problems)} problems in all)"
        return line


MAX_MESSAGE = 300
MAX_LINE = 1500


def _cap(text: str, limit: int) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def short_repr(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (for values echoed in error messages)."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a repr that fails still needs a message
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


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


class IllConditioned(SolverFailure):
    """A stability verdict that double-precision arithmetic cannot support (refused, exit 2).

    Raised by :func:`lvmg_design.accuracy.resolve_modal` when an eigenvalue lies closer to a decision
    boundary (``Re λ = 0``, the decay or damping floor) than its accuracy, and the exact slow/fast
    decoupling does not resolve it either. ``field`` is the spec path the CLI names (the parameter
    that makes the state matrix so stiff, where one stands out).
    """

    def __init__(self, message: str, field: str = "dgs"):
        self.field = field
        super().__init__(message)
