"""The designed spec as a YAML file (``min-Z`` / ``max-droop --write-spec PATH``).

A design ends where the engineer's next question starts: ``check`` it in another fidelity,
``study`` it over the tolerances, ``simulate`` a load step. :func:`spec_yaml` renders the designed
spec (the input spec with the designed couplings or droops written in, every value in SI, as
:meth:`lvmg_design.spec.Spec.model_dump` gives it) as YAML that :func:`lvmg_design.spec.load_spec`
reads back to the same spec; a comment header says where it came from. :func:`write_spec_file`
writes it atomically (a temporary file beside the target, then one rename), so a target is either
the old file or the whole new one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

#: suffixes a spec file may have (what ``load_spec`` reads)
SPEC_SUFFIXES = (".yaml", ".yml")


def in_users_form(spec: Any, like: Any) -> dict:
    """The data of ``spec`` with every DG coupling in the form ``like`` (the user's input spec) gave it.

    A design writes couplings as ``{Z, theta}`` (min-Z varies magnitudes, angles kept); a coupling the user
    gave as ``{R, L}`` stays ``{R, L}`` and one given as ``{R, X}`` stays ``{R, X}``, with the designed values
    (``R = Z·cos θ``, ``L = Z·sin θ/w_n``, ``X = Z·sin θ``); a ``{Z, theta}`` coupling keeps its form with the
    angle in degrees and its unit (``"22.5 deg"``). A form this function does not know is left as designed.
    """
    import math

    data = spec.model_dump(by_alias=True, exclude_none=True, mode="json")
    w_n = spec.system.nominal_frequency
    given = {d.name: d.coupling.model_dump(exclude_none=True) for d in like.dgs}
    for row, d in zip(data["dgs"], spec.dgs, strict=True):
        form = set(given.get(d.name, {}))
        z = d.coupling.impedance(w_n)
        if form == {"R", "L"}:
            row["coupling"] = {"R": z.real, "L": z.imag / w_n}
        elif form == {"R", "X"}:
            row["coupling"] = {"R": z.real, "X": z.imag}
        elif form == {"Z", "theta"} or set(row.get("coupling", {})) == {"Z", "theta"}:
            row["coupling"] = {"Z": abs(z), "theta": f"{math.degrees(math.atan2(z.imag, z.real)):.12g} deg"}
    return data


def spec_yaml(spec: Any, header: list[str], like: Any = None) -> str:
    """YAML text of ``spec`` (a Spec: SI values, the spec's own keys; or its data as a dict) after
    ``header`` as ``#`` comments; with ``like`` (the input spec), couplings in the user's form
    (:func:`in_users_form`)."""
    import yaml

    if like is not None and not isinstance(spec, dict):
        data = in_users_form(spec, like)
    else:
        data = spec if isinstance(spec, dict) else spec.model_dump(by_alias=True, exclude_none=True, mode="json")
    body = yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=100)
    lines = [f"# {h}" if h else "#" for h in header]
    return "\n".join(lines) + ("\n" if lines else "") + body


def _mode_for(target: Path) -> int:
    """File mode of the written spec: an existing file keeps its mode; a new one gets 0666 less the
    umask, as ``open()`` would create it (``mkstemp`` alone would give 0600)."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def write_spec_file(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then ``os.replace``).

    The temporary file has a short name of its own (a target name near the file system's limit still
    works); the result has the mode an ordinary write would give (:func:`_mode_for`). After an
    interrupt nothing is renamed into place and the temporary file is removed (also by the forced
    exit of :mod:`lvmg_design._signals`).
    """
    from .. import _signals

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    mode = _mode_for(target)
    fd, tmp = tempfile.mkstemp(prefix=".lvmg-spec-", suffix=".tmp", dir=target.parent)
    key = _signals.on_exit(lambda: os.unlink(tmp))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fchmod(fh.fileno(), mode)
            os.fsync(fh.fileno())
        with _signals.critical():
            os.replace(tmp, target)
            _signals.forget(key)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        _signals.forget(key)
        raise
    return target
