"""The spec: YAML -> a validated, frozen :class:`Spec` (keys of CONTRACT.md).

One schema, many uses (as PyPSA's component attribute tables): every field
carries its unit and a description in ``json_schema_extra``; the report's
Inputs sheet is generated from them (:func:`input_rows`).

Quantities are SI numbers, or strings with a unit that pint converts
(``"0.77 mH"``, ``"60 Hz"`` for an angular frequency gives 2*pi*60 rad/s).
Unknown keys are errors, and every problem of a spec is reported together,
each with the path of the offending field (``dgs[1].coupling.L``).
"""

from __future__ import annotations

import math
from functools import partial
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator

from .errors import SpecError, short_repr
from .paths import is_wildcard, split_path
from .units import KINDS, to_si

# the largest count of identical units in one DG entry (the state budget of the chosen model
# path is checked separately, before any work: lvmg_design.limits)
MAX_COUNT = 1_000_000


def _strict_int(value: Any) -> Any:
    """Integers only: no booleans (``count: true``), no floats with a fraction, no 400-digit ints."""
    if isinstance(value, bool):
        raise ValueError(f"expected an integer, got {value!r}")
    if isinstance(value, float) and value.is_integer():
        return int(value)
    if isinstance(value, int) and value.bit_length() > 64:
        raise ValueError(f"expected an integer, got one of about {int(value.bit_length() * 0.30103)} digits")
    return value


def _strict_bool(value: Any) -> Any:
    if not isinstance(value, bool):
        raise ValueError(f"expected true or false, got {short_repr(value)}")
    return value


_Bool = Annotated[bool, BeforeValidator(_strict_bool)]


def _q(kind: str, description: str, **bounds: Any) -> Any:
    """A float field of physical ``kind`` that also accepts a unit string."""
    return Annotated[
        float,
        BeforeValidator(partial(to_si, kind=kind)),
        Field(description=description, json_schema_extra={"unit": KINDS[kind][1]}, **bounds),
    ]


class _Base(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True, allow_inf_nan=False)


class System(_Base):
    phases: Annotated[
        Literal[1, 3],
        BeforeValidator(_strict_int),
        Field(description="1 -> p = 1/2, 3 -> p = 3/2", json_schema_extra={"unit": "-"}),
    ] = 3
    nominal_voltage: _q("voltage", "nominal voltage, peak phase-neutral (V_Le)", gt=0)
    nominal_frequency: _q("angular_frequency", "nominal angular frequency w_n", gt=0)
    voltage_setpoint: _q("voltage", "droop voltage set-point E_s", gt=0) | None = None
    frequency_setpoint: _q("angular_frequency", "droop frequency set-point w_s", gt=0) | None = None
    power_filter_cutoff: _q(
        "angular_frequency", "power low-pass filter cut-off w_f (default of every DG)", gt=0
    ) | None = None

    @property
    def p(self) -> float:
        """Phase factor of eqs. (8)-(9): 3/2 for three-phase, 1/2 for single-phase."""
        return 1.5 if self.phases == 3 else 0.5

    @property
    def E_s(self) -> float:
        return self.voltage_setpoint if self.voltage_setpoint is not None else self.nominal_voltage

    @property
    def w_s(self) -> float:
        if self.frequency_setpoint is not None:
            return self.frequency_setpoint
        return self.nominal_frequency


class Coupling(_Base):
    """Coupling impedance Z∠θ = R + jω_nL (physical or virtual): {R, L}, {R, X} or {Z, theta} in SI,
    or {R_pu, X_pu} in per unit of the DG's base impedance p·V_n²/S (its rating S; converted to
    {R, X} when the spec is loaded, :mod:`lvmg_design.perunit`)."""

    R: _q("resistance", "coupling resistance", ge=0) | None = None
    L: _q("inductance", "coupling inductance", ge=0) | None = None
    X: _q("resistance", "coupling reactance at w_n", ge=0) | None = None
    Z: _q("resistance", "coupling impedance magnitude", gt=0) | None = None
    theta: _q("angle", "coupling impedance angle", ge=0, le=math.pi / 2) | None = None
    R_pu: _q("dimensionless", "coupling resistance in per unit of p·V_n²/rating (instead of R)",
             ge=0) | None = None
    X_pu: _q("dimensionless", "coupling reactance at w_n in per unit of p·V_n²/rating (instead of X)",
             ge=0) | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Coupling:
        given = {k for k in ("R", "L", "X", "Z", "theta") if getattr(self, k) is not None}
        pu = {k for k in ("R_pu", "X_pu") if getattr(self, k) is not None}
        if pu:
            if given:
                raise ValueError(f"give the coupling in SI ({', '.join(sorted(given))}) or in per unit "
                                 f"({', '.join(sorted(pu))}), not both")
            if pu != {"R_pu", "X_pu"}:
                raise ValueError(f"a per-unit coupling is {{R_pu, X_pu}} (got {sorted(pu)})")
            if self.R_pu == 0 and self.X_pu == 0:
                raise ValueError("coupling impedance is zero; give R_pu > 0 or X_pu > 0")
            return self
        if given in ({"R", "L"}, {"R", "X"}, {"Z", "theta"}):
            if given != {"Z", "theta"} and self.R == 0 and (self.L or self.X or 0) == 0:
                raise ValueError("coupling impedance is zero; give R > 0 or L > 0")
            return self
        raise ValueError(
            f"give the coupling as {{R, L}}, {{R, X}}, {{Z, theta}} or {{R_pu, X_pu}} "
            f"(got {sorted(given) or 'nothing'})"
        )

    def impedance(self, w_n: float) -> complex:
        """R + jX with the reactance evaluated at ``w_n`` (rad/s)."""
        if self.Z is not None:
            return complex(self.Z * math.cos(self.theta), self.Z * math.sin(self.theta))
        X = self.X if self.X is not None else w_n * self.L
        return complex(self.R, X)


# Pogaku 2007, Table I: the coupling inductor (the other published values are Inner's defaults)
POGAKU2007_LC, POGAKU2007_RLC = 0.35e-3, 0.03


def _inner_preset(value: Any) -> Any:
    """``inner: pogaku2007`` is ``inner: {preset: pogaku2007}``."""
    return {"preset": value} if isinstance(value, str) else value


#: accepted magnitude of a controller gain (when not zero): the fields of Inner (Kpv, Kiv, ...)
GAIN_RANGE = (1e-12, 1e12)


def _finite_gain(value: Any) -> Any:
    """A plain number: no booleans, finite, within :data:`GAIN_RANGE` in magnitude when not zero."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {value!r}")
    if isinstance(value, str):
        try:
            value = float(value.strip()) if len(value) <= 200 else value
        except ValueError:
            return value                  # pydantic's own message names what was expected
    if isinstance(value, int | float):
        try:
            v = float(value)
        except OverflowError:
            raise ValueError("expected a number, got an integer too large for a float") from None
        if not math.isfinite(v):
            raise ValueError(f"must be a finite number, got {v!r}")
        lo, hi = GAIN_RANGE
        if v != 0 and not lo <= abs(v) <= hi:
            raise ValueError(f"{v:g} is outside the accepted magnitude {lo:g} .. {hi:g} (or 0 where allowed)")
        return v
    return value


def _gain(unit: str, description: str, **bounds: Any) -> Any:
    return Annotated[float, BeforeValidator(_finite_gain),
                     Field(description=description, json_schema_extra={"unit": unit}, **bounds)]


class Inner(_Base):
    """Inner loops and output filter of a DG (``--model detailed``, :mod:`lvmg_design.models.detailed`).

    Every field defaults to Pogaku, Prodanovic, Green (IEEE TPEL 22(2), 2007), Table I.
    ``coupling`` says what the DG's ``coupling`` impedance is: ``physical`` (default) -- the
    coupling inductor itself (``Lc``, ``rLc`` come from it and must not be given here);
    ``virtual`` -- the impedance the droop sees, realised as the physical inductor ``Lc``,
    ``rLc`` (given here) plus a virtual impedance in the voltage reference,
    ``Rv = coupling.R - rLc``, ``Lv = coupling.L - Lc`` (min-Z then designs the virtual part).
    """

    preset: Literal["pogaku2007"] | None = Field(None, description="named parameter set (the defaults)")
    coupling: Literal["physical", "virtual"] = Field(
        "physical", description="the DG's coupling is the physical inductor, or physical + virtual impedance")
    Lf: _q("inductance", "filter inductance Lf", gt=0) = 1.35e-3
    rLf: _q("resistance", "filter inductor resistance rLf", ge=0) = 0.1
    Cf: _q("capacitance", "filter capacitance Cf", gt=0) = 50e-6
    Lc: _q("inductance", "coupling inductor Lc (coupling: virtual; else the DG's coupling)", gt=0) | None = None
    rLc: _q("resistance", "coupling inductor resistance rLc (coupling: virtual)", ge=0) | None = None
    Kpv: _gain("A/V", "voltage-loop proportional gain", ge=0) = 0.05
    Kiv: _gain("A/(V s)", "voltage-loop integral gain", gt=0) = 390.0
    Kpc: _gain("V/A", "current-loop proportional gain", ge=0) = 10.5
    Kic: _gain("V/(A s)", "current-loop integral gain", gt=0) = 16000.0
    F: _gain("-", "output-current feed-forward gain", ge=0) = 0.75
    Rv: _q("resistance", "virtual resistance (coupling: virtual; follows from the coupling)") | None = None
    Lv: _q("inductance", "virtual inductance (coupling: virtual; follows from the coupling)") | None = None

    def physical(self, coupling: Coupling, w_n: float) -> tuple[float, float, float, float]:
        """``(rLc, Lc, Rv, Lv)``: the coupling inductor and the virtual impedance (rule above)."""
        z = coupling.impedance(w_n)
        if self.coupling == "physical":
            return z.real, z.imag / w_n, 0.0, 0.0
        rLc = POGAKU2007_RLC if self.rLc is None else self.rLc
        Lc = POGAKU2007_LC if self.Lc is None else self.Lc
        return rLc, Lc, z.real - rLc, z.imag / w_n - Lc


class DG(_Base):
    name: str = Field(min_length=1, description="unit name")
    node: str | None = Field(None, description="node of the DG terminal (omit: one common bus)")
    count: Annotated[int, BeforeValidator(_strict_int)] = Field(
        1, ge=1, le=MAX_COUNT, description="identical units in parallel")
    m: _q("droop_m", "active-power droop gain (P-f)", gt=0) | None = None
    n: _q("droop_n", "reactive-power droop gain (Q-V), on the peak phase-neutral basis", gt=0) | None = None
    m_pu: _q("dimensionless", "P-f droop in per unit: frequency drop m_pu·w_n at rated power "
             "(instead of m; needs rating)", gt=0) | None = None
    n_pu: _q("dimensionless", "Q-V droop in per unit: voltage drop n_pu·V_n at rated reactive power "
             "(instead of n; needs rating)", gt=0) | None = None
    rating: _q("apparent_power", "rating (max-droop keeps m, n ∝ 1/rating)", gt=0) | None = None
    power_filter_cutoff: _q("angular_frequency", "per-DG power filter cut-off w_f", gt=0) | None = None
    coupling: Coupling
    inner: Annotated[Inner, BeforeValidator(_inner_preset)] | None = Field(
        None, description="inner loops and LC filter (--model detailed); 'pogaku2007' for the published set")
    secondary: _Bool | None = Field(None, description="false: opts out of the secondary control (default: takes part)")


# -- grid-following (PLL) units (docs/gfl.md, lvmg_design.models.gfl) ----------------------------

#: PLL presets (rad/s per unit of angle error, rad/s² per unit); docs/gfl.md gives the derivations.
#: ``psid``: PowerSimulationsDynamics.jl's KauraPLL test set (kp_pll = 0.084, ki_pll = 4.69 on the
#: base Ω_b = 2π·60 rad/s: kp = 0.084·Ω_b, ki = 4.69·Ω_b; ζ ≈ 0.38, ω_n ≈ 42 rad/s);
#: ``srf-20hz``: the SRF-PLL design rule kp = 2ζω_n, ki = ω_n² of Kaura & Blasko (IEEE TIA 33(1), 1997)
#: at ω_n = 2π·20 rad/s, ζ = 1/√2.
PLL_PRESETS = {
    "psid": {"kp": 0.084 * 2 * math.pi * 60, "ki": 4.69 * 2 * math.pi * 60},
    "srf-20hz": {"kp": 2 * (0.5**0.5) * 2 * math.pi * 20, "ki": (2 * math.pi * 20) ** 2},
}


def _pll_preset(value: Any) -> Any:
    """``pll: psid`` is ``pll: {preset: psid}``; a preset fills the gains not given."""
    if isinstance(value, str):
        value = {"preset": value}
    if isinstance(value, dict) and isinstance(value.get("preset"), str) and value["preset"] in PLL_PRESETS:
        value = {**PLL_PRESETS[value["preset"]], **value}
    return value


class PLL(_Base):
    """Synchronous-reference-frame PLL: ``ω_pll = ω_n + kp·v_q/V_n + ki·ε``, ``dε/dt = v_q/V_n``.

    ``v_q`` is the node voltage's q component in the PLL frame, per unit of the nominal voltage
    (the angle error for small errors at nominal voltage), so the gains do not depend on the
    voltage level. Defaults: the ``psid`` preset (:data:`PLL_PRESETS`).
    """

    preset: Literal["psid", "srf-20hz"] | None = Field(None, description="named gain set (psid: the defaults)")
    kp: _gain("rad/s", "PLL proportional gain (rad/s per unit of v_q/V_n)", gt=0) = PLL_PRESETS["psid"]["kp"]
    ki: _gain("rad/s^2", "PLL integral gain (rad/s² per unit of v_q/V_n)", gt=0) = PLL_PRESETS["psid"]["ki"]


class CurrentLoop(_Base):
    """PI current controller of a GFL unit (``--model detailed``; the network fidelities take the
    current as ideal). Defaults: the current loop of Pogaku et al. (IEEE TPEL 22(2), 2007), Table I
    (the droop units' own inner-loop set)."""

    kp: _gain("V/A", "current-loop proportional gain", gt=0) = 10.5
    ki: _gain("V/(A s)", "current-loop integral gain", gt=0) = 16000.0


class Support(_Base):
    """Optional P-f / Q-V support droop of a GFL unit, in the droop units' units:
    ``P_ref = P + (ω_n − ω_pll,i)/m``, ``Q_ref = Q + (V_n − V_m)/n``."""

    m: _q("droop_m", "P-f support droop (rad/s per W; omit: no frequency support)", gt=0) | None = None
    n: _q("droop_n", "Q-V support droop (V per var; omit: no voltage support)", gt=0) | None = None


class GFL(_Base):
    """A grid-following (PLL-synchronised, current-controlled) unit: rooftop PV, a charger.

    It injects its set-point ``P + jQ`` (W, var; negative: it consumes) into its node as a current
    synchronised to the node voltage by its PLL; it forms no voltage (docs/gfl.md).
    """

    name: str = Field(min_length=1, description="unit name")
    node: str | None = Field(None, description="node of the unit (omit: one common bus)")
    count: Annotated[int, BeforeValidator(_strict_int)] = Field(
        1, ge=1, le=MAX_COUNT, description="identical units in parallel")
    rating: _q("apparent_power", "rating; |P + jQ| of the set-point may not exceed it", gt=0) | None = None
    P: _q("power", "active-power set-point (injected; negative: consumed)")
    Q: _q("reactive_power", "reactive-power set-point (injected)") = 0.0
    pll: Annotated[PLL, BeforeValidator(_pll_preset)] = Field(
        PLL(), description="SRF-PLL gains {kp, ki} or a preset (psid, srf-20hz)")
    current: CurrentLoop = Field(CurrentLoop(), description="PI current loop (detailed model)")
    support: Support | None = Field(None, description="P-f / Q-V support droop (omit: constant P, Q)")
    voltage_filter_cutoff: _q("angular_frequency", "cut-off of the measured-voltage low-pass filter the "
                              "current reference divides by", gt=0) = 500.0
    Lf: _q("inductance", "output filter inductance (detailed model)", gt=0) = 1.35e-3
    rLf: _q("resistance", "output filter inductor resistance (detailed model)", ge=0) = 0.1
    Cf: _q("capacitance", "filter capacitance at the unit's terminal (detailed model; omit: L filter)",
           gt=0) | None = None


class LoadModel(_Base):
    """Voltage characteristic of a load (docs/loads.md), relative to its P, Q at nominal voltage.

    ``{z, i, p}`` (``type: zip``, the default type): the shares of constant impedance, constant
    current and constant power, ``P(V) = P_n·(z·u² + i·u + p)`` and the same for Q, with
    ``u = V/V_n``; they must sum to 1. ``{type: exponential, np, nq}``: ``P(V) = P_n·u^np``,
    ``Q(V) = Q_n·u^nq`` (``np = nq = 2`` is an impedance, 0 constant power).
    """

    type: Literal["zip", "exponential"] = Field("zip", description="zip (shares z, i, p) | exponential (np, nq)")
    z: _q("dimensionless", "constant-impedance share of P, Q at nominal voltage", ge=0, le=1) | None = None
    i: _q("dimensionless", "constant-current share of P, Q at nominal voltage", ge=0, le=1) | None = None
    p: _q("dimensionless", "constant-power share of P, Q at nominal voltage", ge=0, le=1) | None = None
    np_: _q("dimensionless", "exponent of P(V) = P_n·(V/V_n)^np", ge=0, le=10) | None = Field(None, alias="np")
    nq: _q("dimensionless", "exponent of Q(V) = Q_n·(V/V_n)^nq", ge=0, le=10) | None = None
    tau: _q("time", "time constant of the voltage the load's power follows (network-dynamic, detailed)",
            gt=0, le=1) = 1e-3

    @model_validator(mode="after")
    def _one_form(self) -> LoadModel:
        if self.type == "zip":
            if self.np_ is not None or self.nq is not None:
                raise ValueError("np, nq belong to type: exponential; a zip load takes z, i, p")
            total = (self.z or 0.0) + (self.i or 0.0) + (self.p or 0.0)
            if not math.isclose(total, 1.0, rel_tol=0.0, abs_tol=1e-9):
                raise ValueError(f"the shares z + i + p must sum to 1 (got {total:.6g})")
        else:
            if any(getattr(self, k) is not None for k in ("z", "i", "p")):
                raise ValueError("z, i, p belong to type: zip; an exponential load takes np, nq")
            if self.np_ is None or self.nq is None:
                raise ValueError("an exponential load needs both exponents np and nq")
        return self

    @property
    def impedance_share(self) -> float:
        """The share of the load that is a constant impedance (0 for the exponential type)."""
        return (self.z or 0.0) if self.type == "zip" else 0.0

    @property
    def is_impedance(self) -> bool:
        return self.type == "zip" and self.impedance_share == 1.0


class Load(_Base):
    """A load: series {R, X} / {R, L}, or {P, Q} drawn at nominal voltage; constant impedance unless
    ``model`` gives its voltage characteristic (:class:`LoadModel`)."""

    name: str = Field(min_length=1, description="load name")
    node: str | None = Field(None, description="node of the load")
    R: _q("resistance", "series resistance", ge=0) | None = None
    X: _q("resistance", "series reactance at w_n", ) | None = None
    L: _q("inductance", "series inductance", ge=0) | None = None
    P: _q("power", "active power at nominal voltage", ge=0) | None = None
    Q: _q("reactive_power", "reactive power at nominal voltage") | None = None
    model: LoadModel | None = Field(None, description="voltage characteristic: {z, i, p} shares or "
                                    "{type: exponential, np, nq} (omit: constant impedance)")

    @property
    def is_impedance(self) -> bool:
        """True for a constant-impedance load (no model, or z = 1)."""
        return self.model is None or self.model.is_impedance

    def nominal_power(self, system: System) -> complex:
        """``P_n + jQ_n``: what the load draws at nominal voltage, ``p·V_n²·conj(Y)``."""
        return system.p * system.nominal_voltage**2 * self.admittance(system).conjugate()

    @model_validator(mode="after")
    def _one_form(self) -> Load:
        imp = [k for k in ("R", "X", "L") if getattr(self, k) is not None]
        pq = [k for k in ("P", "Q") if getattr(self, k) is not None]
        if imp and pq:
            raise ValueError("give either an impedance {R, X|L} or powers {P, Q}, not both")
        if not imp and not pq:
            raise ValueError("give an impedance {R, X|L} or powers {P, Q}")
        if self.X is not None and self.L is not None:
            raise ValueError("give X or L, not both")
        if imp:
            if self.R is None and self.X is None and self.L is None:
                raise ValueError("give R")
            r = self.R or 0.0
            x = self.X if self.X is not None else (self.L or 0.0)
            if r == 0 and x == 0:
                raise ValueError("load impedance is zero (a short circuit)")
        elif (self.P or 0.0) == 0 and (self.Q or 0.0) == 0:
            raise ValueError("load draws no power; give P or Q")
        return self

    def admittance(self, system: System) -> complex:
        """Admittance Y = G - jB of the series impedance (reactance at w_n).

        For a P/Q load, the impedance that draws P + jQ at nominal voltage:
        ``P = p V² R/|Z|²`` and ``Q = p V² X/|Z|²`` (eqs. (21)-(22)), so
        ``Y = (P - jQ)/(p V²)``.
        """
        if self.P is not None or self.Q is not None:
            return complex(self.P or 0.0, -(self.Q or 0.0)) / (system.p * system.nominal_voltage**2)
        r = self.R or 0.0
        x = self.X if self.X is not None else system.nominal_frequency * (self.L or 0.0)
        return 1.0 / complex(r, x)


class Line(_Base):
    name: str = Field(min_length=1, description="line name")
    from_: str = Field(alias="from", description="sending node")
    to: str = Field(description="receiving node")
    R: _q("resistance", "line resistance", ge=0)
    X: _q("resistance", "line reactance at w_n", ge=0) | None = None
    L: _q("inductance", "line inductance", ge=0) | None = None

    @model_validator(mode="after")
    def _one_form(self) -> Line:
        if self.X is not None and self.L is not None:
            raise ValueError("give X or L, not both")
        if self.from_ == self.to:
            raise ValueError(f"line connects node {self.to!r} to itself")
        return self

    def inductance(self, w_n: float) -> float:
        if self.L is not None:
            return self.L
        return (self.X or 0.0) / w_n


class Scenario(_Base):
    name: str = Field(min_length=1, description="scenario name")
    load_scale: _q("dimensionless", "factor on every load's admittance", ge=0) = 1.0


class Analysis(_Base):
    model: Literal["simplified", "network-static", "network-dynamic", "detailed"] = Field(
        "simplified", description="model fidelity"
    )
    equilibrium: Literal["auto", "analytic", "exact"] = Field(
        "auto", description="equilibrium of the simplified model"
    )


def _band(kind: str, description: str) -> Any:
    """A ``[min, max]`` pair of physical ``kind`` (unit strings accepted), both positive."""
    item = Annotated[float, BeforeValidator(partial(to_si, kind=kind)), Field(gt=0)]
    return Annotated[tuple[item, item], Field(description=description,
                                              json_schema_extra={"unit": KINDS[kind][1]})]


class Constraints(_Base):
    min_decay_rate: _q("rate", "sigma_min: Re(lambda) <= -sigma_min", ge=0) = 0.0
    min_damping_ratio: _q("dimensionless", "zeta_min", ge=0, lt=1) = 0.0
    max_frequency_deviation: _q(
        "angular_frequency", "|w_e - w_s| limit at every scenario", gt=0
    ) | None = None
    max_voltage_deviation: _q(
        "voltage", "|E_e - E_s| limit at every scenario: the DGs' droop voltage against the set-point E_s "
        "(not the node voltages against nominal: constraints.node_voltage)", gt=0) | None = None
    node_voltage: _band("dimensionless", "node voltage band [min, max] in pu of the nominal voltage, every node "
                        "and DG terminal, every scenario (EN 50160: [0.9, 1.1])") | None = None
    max_loading: _q("dimensionless", "|S| over rating of every rated DG (per unit of a class), every scenario",
                    gt=0) | None = None
    frequency_band: _band("angular_frequency", "band [min, max] of the equilibrium frequency w_e against "
                          "nominal, every scenario (rad/s; '49.5 Hz' converts)") | None = None
    min_load_served: _q("dimensionless", "share of the load served at the operating point: P drawn over P at "
                        "nominal voltage, every scenario", gt=0, le=1) | None = None
    damping_modes: Literal["droop", "all"] = Field(
        "droop", description="modes the damping floor applies to: droop (modes dominated, by participation, "
        "by the DGs' droop states E, phi, w; network current modes, whose dq-frame damping ratio is a frame "
        "artefact, only have to meet the decay floor) or all (every mode, as the published method)")


def _pair(kind: str) -> Any:
    item = Annotated[float, BeforeValidator(partial(to_si, kind=kind)), Field(gt=0)]
    return tuple[item, item]


class ZBounds(_Base):
    Z: _pair("resistance") = (0.01, 10.0)

    @model_validator(mode="after")
    def _ordered(self) -> ZBounds:
        if self.Z[0] > self.Z[1]:
            raise ValueError("bounds.Z: lower bound exceeds upper bound")
        return self


class DroopBounds(_Base):
    m: _pair("droop_m") = (1.0e-5, 1.0)
    n: _pair("droop_n") = (1.0e-5, 1.0)

    @model_validator(mode="after")
    def _ordered(self) -> DroopBounds:
        for k in ("m", "n"):
            lo, hi = getattr(self, k)
            if lo > hi:
                raise ValueError(f"bounds.{k}: lower bound exceeds upper bound")
        return self


class MinZ(_Base):
    vary: list[str] | None = Field(None, min_length=1, description="DGs whose coupling is designed "
                                   "(omit for every DG)")
    keep: Literal["angle", "none"] = "angle"
    common_scale: _Bool = False
    bounds: ZBounds = ZBounds()


class MaxDroop(_Base):
    vary: Literal["m", "n", "both"] = "m"
    proportional: _Bool = True
    bounds: DroopBounds = DroopBounds()


class SecondaryLoop(_Base):
    ki: _q("rate", "integral gain of the restoration: d(correction)/dt = ki·(set-point − measured)", gt=0)


class Secondary(_Base):
    """Secondary frequency/voltage restoration (docs/loads.md): integral loops on every DG's set-points.

    ``centralised``: one integrator of the mean error of the participating DGs (frequency to
    ``system.frequency_setpoint``, droop voltage E to ``system.voltage_setpoint``), its output sent
    to every participating DG through the communication lag ``delay``. ``averaging``: each DG
    integrates its own error and averages its correction with the others' (received through
    ``delay``) at the rate ``consensus`` (distributed averaging, all-to-all).
    """

    frequency: SecondaryLoop | None = Field(None, description="frequency restoration loop")
    voltage: SecondaryLoop | None = Field(None, description="voltage restoration loop")
    scheme: Literal["centralised", "averaging"] = Field("centralised", description="centralised | averaging")
    delay: _q("time", "communication delay as a first-order lag (0: none)", ge=0, le=10) = 0.0
    consensus: _q("rate", "averaging: rate at which each DG's correction follows the others' mean",
                  gt=0) = 10.0

    @model_validator(mode="after")
    def _one_loop(self) -> Secondary:
        if self.frequency is None and self.voltage is None:
            raise ValueError("give a frequency and/or a voltage loop ({frequency: {ki: ..}})")
        return self


class Design(_Base):
    min_Z: MinZ = MinZ()
    max_droop: MaxDroop = MaxDroop()
    formulation: Literal["auto", "lmi", "spectral", "ssa", "modal"] = Field(
        "auto", description="eigenvalue constraints of the design NLP: Lyapunov certificates (lmi), per-mode "
        "exact eigenvalues (spectral), smoothed spectral abscissa via Lyapunov equations (ssa), per-mode rows "
        "on the verification network model itself with exact eigenvalue derivatives (modal, fleet scale), "
        "or chosen by measurement (auto)")
    verify_model: Literal["simplified", "network-static", "network-dynamic", "detailed"] | None = Field(
        None, description="model a design must meet the constraints in to be solved or feasible "
        "(designs made with a lower fidelity are continued in it); simplified: the published method alone; "
        "default: the most faithful model the spec supports (detailed where every DG has inner: data, "
        "else network-dynamic)")
    robust: _Bool = Field(
        False, description="min-Z / max-droop meet the constraints at every point of the tolerances box "
        "(scenario approach with a worst-case search over the box; lvmg_design/design/robust.py)")
    certificate_samples: Annotated[int, BeforeValidator(_strict_int)] = Field(
        10000, ge=1, le=1_000_000, description="samples of the Monte Carlo certificate of a robust design "
        "(study of the robust design, seed fixed)")


class Spec(_Base):
    name: str = Field(min_length=1, description="used in report names")
    system: System
    dgs: list[DG] = Field(default_factory=list)
    gfls: list[GFL] = Field(default_factory=list, description="grid-following (PLL) units (docs/gfl.md)")
    loads: list[Load] = Field(default_factory=list)
    lines: list[Line] = Field(default_factory=list)
    scenarios: list[Scenario] = Field(default_factory=lambda: [Scenario(name="nominal")], min_length=1)
    analysis: Analysis = Analysis()
    constraints: Constraints = Constraints()
    design: Design = Design()
    secondary: Secondary | None = Field(None, description="secondary frequency/voltage restoration (omit: "
                                        "primary droop only)")
    tolerances: dict[str, Annotated[float, BeforeValidator(partial(to_si, kind="dimensionless")),
                                    Field(ge=0, lt=1)]] = Field(
        default_factory=dict,
        description="lvmg-design study: relative ± half-width of a uniform draw per parameter path "
        "(e.g. dgs.*.coupling.Z: 0.1)",
        json_schema_extra={"unit": "-"},
    )

    # -- derived views ----------------------------------------------------------------------
    def w_f(self, dg: DG) -> float:
        """Filter cut-off of ``dg``: its own, else the system default."""
        value = dg.power_filter_cutoff or self.system.power_filter_cutoff
        assert value is not None  # guaranteed by consistency checks
        return value

    def dg(self, name: str) -> DG:
        for d in self.dgs:
            if d.name == name:
                return d
        raise SpecError([("dgs", f"no DG named {name!r} (known: {', '.join(self.dg_names)})")])

    @property
    def dg_names(self) -> list[str]:
        return [d.name for d in self.dgs]

    @property
    def nodes(self) -> list[str]:
        """Node names in order of first mention (DGs, loads, lines)."""
        seen: dict[str, None] = {}
        for d in self.dgs:
            if d.node:
                seen.setdefault(d.node)
        for g in self.gfls:
            if g.node:
                seen.setdefault(g.node)
        for ld in self.loads:
            if ld.node:
                seen.setdefault(ld.node)
        for ln in self.lines:
            seen.setdefault(ln.from_)
            seen.setdefault(ln.to)
        return list(seen)

    def load_admittance(self, load_scale: float = 1.0) -> complex:
        """Total load admittance at the common bus, eq. (2) (all loads merged)."""
        return load_scale * sum((ld.admittance(self.system) for ld in self.loads), 0j)

    def replace(self, path: str, value: Any) -> Spec:
        """A new, validated spec with the field at ``path`` set to ``value``.

        ``path`` is written as in the spec with names for list items:
        ``dgs.DG1.m``, ``dgs.*.coupling.Z`` (every DG), ``system.nominal_voltage``,
        ``loads.load1.R``, ``constraints.min_damping_ratio``; a name with spaces or dots is
        quoted, ``loads["Load R18"].P`` (:mod:`lvmg_design.paths`). Setting a coupling's
        ``Z`` or ``theta`` keeps the other of the two (the coupling is rewritten
        as {Z, theta}); setting ``R``, ``L`` or ``X`` rewrites it as {R, L} or
        {R, X} keeping the other.
        """
        return self.apply(path, lambda _old: value)

    def scale(self, path: str, factor: float) -> Spec:
        """A new spec with every field matched by ``path`` multiplied by ``factor``."""
        return self.apply(path, lambda old: old * factor)

    def get(self, path: str) -> list[float]:
        """The current values at ``path`` (one per matched item, SI)."""
        found: list[Any] = []

        def record(old: Any) -> Any:
            found.append(old)
            return old

        data = self.model_dump(by_alias=True, exclude_none=True)
        _apply_path(data, split_path(path), record, self.system.nominal_frequency, path)
        return found

    def apply(self, path: str, fn: Any) -> Spec:
        """A new, validated spec with ``fn(old)`` written at every field matched by ``path``."""
        data = self.model_dump(by_alias=True, exclude_none=True)
        _apply_path(data, split_path(path), fn, self.system.nominal_frequency, path)
        return _validate(data, source=None)

    def with_values(self, items: Any) -> Spec:
        """:meth:`replace` for every ``(path, value)`` of ``items`` in turn, with one dump and one validation."""
        items = list(items)
        if not items:
            return self
        data = self.model_dump(by_alias=True, exclude_none=True)
        for path, value in items:
            _apply_path(data, split_path(path), lambda _old, v=value: v, self.system.nominal_frequency, path)
        return _validate(data, source=None)

    def edited(self, edit: Any) -> Spec:
        """A new, validated spec from ``edit(data)`` applied in place to this spec's mapping (as in YAML,
        SI values): for changes that are not a value at a path (a flag, a key removed, a list filtered)."""
        data = self.model_dump(by_alias=True, exclude_none=True)
        edit(data)
        return _validate(data, source=None)

    @classmethod
    def from_mapping(cls, data: Any, source: str | None = None) -> Spec:
        """A validated spec from a mapping as read from YAML (``source``: the file, for messages)."""
        return _validate(data, source)


_LISTS = {"dgs", "gfls", "loads", "lines", "scenarios"}


def _apply_path(data: Any, parts: list[str], fn: Any, w_n: float, full: str) -> None:
    if not parts or not parts[0]:
        raise SpecError([(full, "empty parameter path")])
    head, rest = parts[0], parts[1:]
    if isinstance(data, dict) and head in _LISTS:
        if not rest:
            raise SpecError([(full, f"name an item of {head} ({head}.NAME.field or {head}.*.field)")])
        items = data.get(head, [])
        sel = rest[0]
        targets = items if is_wildcard(sel) else [it for it in items if it.get("name") == sel]
        if not targets:
            names = ", ".join(it.get("name", "?") for it in items)
            raise SpecError([(full, f"no {head} item named {sel!r} (known: {names})")])
        for it in targets:
            _apply_path(it, rest[1:], fn, w_n, full)
        return
    if not isinstance(data, dict):
        raise SpecError([(full, f"{head!r} is not a field that holds parameters")])
    if rest:
        if head == "coupling" and len(rest) == 1 and isinstance(data.get(head), dict):
            data[head] = _coupling_with(data[head], rest[0], fn, w_n, full)
            return
        if head == "model" and len(rest) == 1 and ("R" in data or "P" in data or "Q" in data):
            data[head] = _load_model_with(data.get(head), rest[0], fn, full)
            return
        if head not in data or not isinstance(data[head], dict):
            raise SpecError([(full, f"no field {head!r} here")])
        _apply_path(data[head], rest, fn, w_n, full)
        return
    if head not in data and head not in _OPTIONAL_NUMERIC:
        raise SpecError([(full, f"no field {head!r} here")])
    old = data.get(head)
    if old is not None and not isinstance(old, int | float) or isinstance(old, bool):
        raise SpecError([(full, f"{head!r} is not a numeric field")])
    data[head] = fn(old)


# fields that may be absent from a dumped spec (None) and may still be set by path
_OPTIONAL_NUMERIC = {
    "voltage_setpoint", "frequency_setpoint", "power_filter_cutoff", "rating",
    "max_frequency_deviation", "max_voltage_deviation", "min_decay_rate", "min_damping_ratio",
    "Lc", "rLc",        # inner: of a virtual coupling (None: Pogaku 2007's inductor)
}


def _coupling_with(c: dict, key: str, fn: Any, w_n: float, full: str) -> dict:
    z = Coupling.model_validate(c).impedance(w_n)
    R, X = z.real, z.imag
    if key in ("Z", "theta"):
        out = {"Z": abs(z), "theta": math.atan2(X, R)}
    elif key in ("R", "L"):
        out = {"R": R, "L": X / w_n}
    elif key == "X":
        out = {"R": R, "X": X}
    else:
        raise SpecError([(full, f"a coupling has R, L, X, Z, theta; not {key!r}")])
    out[key] = fn(out[key])
    return out


def _load_model_with(m: dict | None, key: str, fn: Any, full: str) -> dict:
    """A load's ``model`` with ``key`` set by ``fn`` (``loads.L1.model.p``), the shares kept summing to 1.

    A load without ``model`` is ``{z: 1}``. Setting ``p`` or ``i`` takes the difference from ``z``
    (``z = 1 − i − p``); setting ``z`` takes it from ``p``. ``np``, ``nq`` belong to an exponential model.
    """
    m = dict(m) if m else {"type": "zip", "z": 1.0}
    kind = m.get("type", "zip")
    keys = ("z", "i", "p") if kind == "zip" else ("np", "nq")
    if key not in keys:
        raise SpecError([(full, f"a {kind} load model has {', '.join(keys)}; not {key!r}")])
    if kind == "exponential":
        m[key] = fn(m.get(key))
        return m
    shares = {k: float(m.get(k) or 0.0) for k in keys}
    shares[key] = fn(shares[key])
    if key in ("i", "p"):
        shares["z"] = 1.0 - shares["i"] - shares["p"]
    else:
        shares["p"] = 1.0 - shares["z"] - shares["i"]
    for k in keys:                   # float noise of the difference: exact zeros stay zeros
        if abs(shares[k]) < 1e-15:
            shares[k] = 0.0
    return {"type": "zip", **shares}


# -- loading and validation --------------------------------------------------------------------


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _model_at(loc: tuple) -> type[BaseModel] | None:
    """The pydantic model class that owns the field at ``loc`` (for unknown-key messages)."""
    import typing

    cls: Any = Spec
    for part in loc:
        if isinstance(part, int):
            continue
        if not (isinstance(cls, type) and issubclass(cls, BaseModel)):
            return None
        field = cls.model_fields.get(part)
        if field is None:
            field = next((f for f in cls.model_fields.values() if f.alias == part), None)
        if field is None:
            return None
        ann = field.annotation
        for _ in range(3):
            args = [a for a in typing.get_args(ann) if a is not type(None)]
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                break
            ann = args[0] if args else ann
        cls = ann
    return cls if isinstance(cls, type) and issubclass(cls, BaseModel) else None


def _problems(err: ValidationError) -> list[tuple[str, str]]:
    out = []
    for e in err.errors(include_url=False):
        loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        # pydantic appends the union-member tag for "X | None" fields; drop it
        loc = tuple(p for p in loc if p not in ("float", "constrained-float"))
        path = _loc(loc)
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            owner = _model_at(loc[:-1])
            allowed = (
                ", ".join(f.alias or k for k, f in owner.model_fields.items()) if owner else ""
            )
            msg = "unknown key" + (f" (expected one of: {allowed})" if allowed else "")
        elif e["type"] == "missing":
            msg = "required field is missing"
        elif e["type"] in ("float_parsing", "float_type"):
            msg = f"expected a number, got {short_repr(e.get('input'))}"
        elif e["type"] == "finite_number":
            msg = f"must be a finite number, got {short_repr(e.get('input'))}"
        elif e["type"] == "too_short" and path in ("scenarios", "design.min_Z.vary"):
            msg = "must list at least one item" + (" (omit the key for every DG)" if path.endswith("vary") else "")
        out.append((path, msg))
    # de-duplicate (unions report once per member)
    return list(dict.fromkeys(out))


def _consistency(spec: Spec) -> list[tuple[str, str]]:
    """Cross-field checks (PyPSA consistency style): all problems, each with its path."""
    problems: list[tuple[str, str]] = []
    for key in ("dgs", "loads", "lines", "scenarios"):
        seen: dict[str, int] = {}
        for i, item in enumerate(getattr(spec, key)):
            if item.name in seen:
                problems.append(
                    (f"{key}[{i}].name", f"duplicate name {item.name!r} (also {key}[{seen[item.name]}])")
                )
            seen.setdefault(item.name, i)
    problems.extend(_gfl_consistency(spec))
    for i, d in enumerate(spec.dgs):
        if d.power_filter_cutoff is None and spec.system.power_filter_cutoff is None:
            problems.append(
                (f"dgs[{i}].power_filter_cutoff", "no cut-off; set it here or system.power_filter_cutoff")
            )
    with_node = [d.node for d in spec.dgs] + [g.node for g in spec.gfls] + [ld.node for ld in spec.loads]
    if any(with_node) and not all(with_node):
        for key in ("dgs", "gfls", "loads"):
            for i, item in enumerate(getattr(spec, key)):
                if not item.node:
                    problems.append(
                        (f"{key}[{i}].node", "missing: other DGs or loads name nodes, so every one must")
                    )
    if spec.lines and not any(with_node):
        problems.append(("lines", "lines are given but no DG or load names a node"))
    nodes = spec.nodes
    if len(nodes) > 1:
        # connectivity: breadth-first search over lines from the first node
        adj: dict[str, set[str]] = {n: set() for n in nodes}
        for ln in spec.lines:
            adj[ln.from_].add(ln.to)
            adj[ln.to].add(ln.from_)
        reach, stack = {nodes[0]}, [nodes[0]]
        while stack:
            for nb in adj[stack.pop()] - reach:
                reach.add(nb)
                stack.append(nb)
        connected = ", ".join(sorted(reach))
        for key in ("dgs", "gfls", "loads"):
            for i, item in enumerate(getattr(spec, key)):
                if item.node and item.node not in reach:
                    problems.append(
                        (f"{key}[{i}].node", f"node {item.node!r} is not connected by any line to "
                         f"the network (connected nodes: {connected})")
                    )
        for i, ln in enumerate(spec.lines):
            if ln.from_ not in reach:
                problems.append((f"lines[{i}]", f"line {ln.name!r} is not connected to {nodes[0]!r}"))
    for path in spec.tolerances:
        try:
            values = spec.get(path)
        except SpecError as exc:
            problems.extend((f"tolerances.{path}", msg) for _, msg in exc.problems)
            continue
        if any(v is None for v in values):
            problems.append((f"tolerances.{path}", "the field is not set in the spec (nothing to vary)"))
    problems.extend(_inner_consistency(spec))
    problems.extend(_limits_consistency(spec))
    if spec.secondary is not None and all(d.secondary is False for d in spec.dgs):
        problems.append(("secondary", "every DG opts out (dgs[].secondary: false): nothing restores the set-points"))
    if spec.design.min_Z.vary is not None:
        for i, name in enumerate(spec.design.min_Z.vary):
            if name not in spec.dg_names:
                problems.append(
                    (f"design.min_Z.vary[{i}]", f"no DG named {name!r} (known: {', '.join(spec.dg_names)})")
                )
    return problems


def _gfl_consistency(spec: Spec) -> list[tuple[str, str]]:
    """GFL units: names unique among every unit (states are named after them), set-points within rating."""
    problems: list[tuple[str, str]] = []
    dg_names = {d.name: i for i, d in enumerate(spec.dgs)}
    seen: dict[str, int] = {}
    for i, g in enumerate(spec.gfls):
        if g.name in dg_names:
            problems.append((f"gfls[{i}].name", f"duplicate name {g.name!r} (also dgs[{dg_names[g.name]}])"))
        elif g.name in seen:
            problems.append((f"gfls[{i}].name", f"duplicate name {g.name!r} (also gfls[{seen[g.name]}])"))
        seen.setdefault(g.name, i)
        if g.rating is not None and math.hypot(g.P, g.Q) > g.rating * (1 + 1e-9):
            problems.append((f"gfls[{i}].P", f"the set-point |P + jQ| = {math.hypot(g.P, g.Q):.6g} VA exceeds "
                             f"the rating {g.rating:.6g} VA"))
    return problems


def _limits_consistency(spec: Spec) -> list[tuple[str, str]]:
    """The operating limits of ``constraints`` (:mod:`lvmg_design.oplimits`): ordered bands in their units."""
    problems: list[tuple[str, str]] = []
    c = spec.constraints
    for key in ("node_voltage", "frequency_band"):
        band = getattr(c, key)
        if band is not None and not band[0] < band[1]:
            problems.append((f"constraints.{key}", f"min {band[0]:g} must be below max {band[1]:g}"))
    if c.node_voltage is not None and c.node_voltage[0] < c.node_voltage[1] and not (
            c.node_voltage[0] < 1.0 < c.node_voltage[1]):
        problems.append(("constraints.node_voltage", f"[{c.node_voltage[0]:g}, {c.node_voltage[1]:g}] does not "
                         "contain 1: the band is in per unit of system.nominal_voltage (e.g. [0.9, 1.1])"))
    band = c.frequency_band
    w_n = spec.system.nominal_frequency
    if band is not None and band[0] < band[1] and not band[0] < w_n < band[1]:
        problems.append(("constraints.frequency_band", f"[{band[0]:g}, {band[1]:g}] rad/s does not contain the "
                         f"nominal frequency {w_n:g} rad/s: numbers are rad/s, as every angular frequency of the "
                         "spec; write hertz with the unit ('49.5 Hz')"))
    if c.max_loading is not None and not any(d.rating is not None for d in spec.dgs):
        problems.append(("constraints.max_loading", "no DG has a rating: give dgs[].rating (kVA) for the DGs whose "
                         "loading is limited, or drop the limit"))
    return problems


def _inner_consistency(spec: Spec) -> list[tuple[str, str]]:
    """The coupling rule of :class:`Inner`: Lc/rLc only for a virtual coupling, Rv/Lv follow from it."""
    problems: list[tuple[str, str]] = []
    w_n = spec.system.nominal_frequency
    for i, d in enumerate(spec.dgs):
        c = d.inner
        if c is None:
            continue
        if c.coupling == "physical":
            for k in ("Lc", "rLc", "Rv", "Lv"):
                if getattr(c, k) is not None:
                    problems.append((f"dgs[{i}].inner.{k}", f"the coupling is physical: it is dgs[{i}].coupling "
                                     "(omit this field, or set inner.coupling: virtual)"))
            continue
        _, _, Rv, Lv = c.physical(d.coupling, w_n)
        for k, derived in (("Rv", Rv), ("Lv", Lv)):
            given = getattr(c, k)
            if given is not None and not math.isclose(given, derived, rel_tol=1e-9, abs_tol=1e-12):
                problems.append((f"dgs[{i}].inner.{k}", f"{given:g} contradicts the coupling: a virtual coupling "
                                 f"gives {k} = coupling - physical inductor = {derived:.6g} (omit it)"))
    return problems


def _per_unit(spec: Spec) -> tuple[Spec, list[tuple[str, str]]]:
    """Per-unit droops and couplings (``m_pu``, ``n_pu``, ``coupling: {R_pu, X_pu}``) turned into SI.

    Exclusive with the SI fields; they need the DG's ``rating`` (the base power). The conversion is
    :mod:`lvmg_design.perunit`'s, the one the pandapower importer writes its SI values with. The
    returned spec holds SI values only (``m``, ``n``, ``coupling: {R, X}``).
    """
    from .perunit import coupling_si, droop_si

    problems: list[tuple[str, str]] = []
    sysm = spec.system
    changed: dict[int, dict] = {}
    for i, d in enumerate(spec.dgs):
        c = d.coupling
        coupling_pu = c.R_pu is not None
        for si, pu, what in (("m", "m_pu", "rad/s per W"), ("n", "n_pu", "V per var")):
            if getattr(d, si) is not None and getattr(d, pu) is not None:
                problems.append((f"dgs[{i}].{pu}", f"give {si} ({what}) or {pu} (per unit of the rating), not both"))
            elif getattr(d, si) is None and getattr(d, pu) is None:
                problems.append((f"dgs[{i}].{si}", f"required field is missing (or give {pu} with a rating)"))
        pu_fields = [f"dgs[{i}].{k}" for k in ("m_pu", "n_pu") if getattr(d, k) is not None]
        pu_fields += [f"dgs[{i}].coupling.R_pu"] if coupling_pu else []
        if pu_fields and d.rating is None:
            problems.extend((f, f"a per-unit value needs dgs[{i}].rating (its base power, VA)") for f in pu_fields)
            continue
        if not pu_fields:
            continue
        upd: dict = {"m_pu": None, "n_pu": None}
        m, n = droop_si(d.m_pu, d.n_pu, d.rating, sysm.nominal_frequency, sysm.nominal_voltage)
        if m is not None:
            upd["m"] = m
        if n is not None:
            upd["n"] = n
        if coupling_pu:
            R, X = coupling_si(c.R_pu, c.X_pu, d.rating, sysm.nominal_voltage, sysm.phases)
            upd["coupling"] = {"R": R, "X": X}
        changed[i] = upd
    if problems or not changed:
        return spec, problems
    data = spec.model_dump(by_alias=True, exclude_none=True)
    for i, upd in changed.items():
        dg = data["dgs"][i]
        for k, v in upd.items():
            if v is None:
                dg.pop(k, None)
            else:
                dg[k] = v
    try:
        return Spec.model_validate(data), []
    except ValidationError as err:
        # a converted value out of its SI range: named by the per-unit field it came from
        out = []
        for path, msg in _problems(err):
            for i, upd in changed.items():
                for si, pu in (("m", "m_pu"), ("n", "n_pu"), ("coupling.R", "coupling.R_pu"),
                               ("coupling.X", "coupling.X_pu"), ("coupling", "coupling.R_pu")):
                    key = si.split(".")[0]
                    if key in upd and path == f"dgs[{i}].{si}":
                        path, msg = f"dgs[{i}].{pu}", f"{msg} (converted from per unit)"
                        break
            out.append((path, msg))
        return spec, out


def _validate(data: Any, source: str | None) -> Spec:
    if not isinstance(data, dict):
        raise SpecError([("", f"the spec must be a mapping of keys, got {type(data).__name__}")], source)
    # at least one unit: a droop unit, or grid-following units alone (an island that exits 1 at analysis)
    units: list[tuple[str, str]] = []
    if not data.get("gfls"):
        if "dgs" not in data:
            units.append(("dgs", "required field is missing"))
        elif data["dgs"] == []:
            units.append(("dgs", "List should have at least 1 item (a droop unit)"))
    try:
        spec = Spec.model_validate(data)
    except ValidationError as err:
        raise SpecError(units + [p for p in _problems(err) if p[0] != "dgs" or not units], source) from None
    if units:
        raise SpecError(units, source)
    spec, problems = _per_unit(spec)
    if problems:
        raise SpecError(problems, source)
    problems = _consistency(spec)
    if problems:
        raise SpecError(problems, source)
    return spec


def load_spec(path: str | Path) -> Spec:
    """Read and validate a YAML spec file.

    Parameters
    ----------
    path
        The spec file (YAML).

    Raises
    ------
    SpecError
        The file cannot be read, is not YAML, is empty, or has invalid
        fields; the message lists every problem with its field path.
    """

    from .yamlload import read_spec_text

    path = Path(path)
    return parse_spec(read_spec_text(path), source=str(path))


def parse_spec(text: str, source: str | None = "<spec>") -> Spec:
    """Validate a spec given as YAML text.

    Parameters
    ----------
    text
        The YAML (JSON is YAML too).
    source
        Where the text came from, named in error messages.
    """
    from .yamlload import load_yaml

    # duplicate keys refused, aliases measured before they are expanded (lvmg_design.yamlload)
    data = load_yaml(text, source)
    if data is None:
        raise SpecError([("", "the file is empty; a spec needs at least name, system and dgs")], source)
    return _validate(data, source)


def _field_doc(field: Any) -> tuple[str, str]:
    """(unit, description) of a field, also where they sit inside ``Annotated[...] | None``."""
    import typing

    from pydantic.fields import FieldInfo

    infos = [field]
    stack = [field.annotation]
    while stack:
        ann = stack.pop()
        for arg in typing.get_args(ann):
            if isinstance(arg, FieldInfo):
                infos.append(arg)
            elif arg is not None:
                stack.append(arg)
    unit, description = "", ""
    for info in infos:
        extra = info.json_schema_extra
        if isinstance(extra, dict) and not unit:
            unit = str(extra.get("unit", ""))
        if info.description and not description:
            description = info.description
    return unit, description


_PER_UNIT_INPUTS = {"m_pu", "n_pu", "R_pu", "X_pu"}


def input_rows(spec: Spec) -> list[dict[str, Any]]:
    """Every spec field as ``{"field", "value", "unit", "description"}`` rows (Inputs sheet)."""
    rows: list[dict[str, Any]] = []

    def walk(model: BaseModel, prefix: str) -> None:
        for key, field in type(model).model_fields.items():
            value = getattr(model, key)
            name = field.alias or key
            path = f"{prefix}.{name}" if prefix else name
            if isinstance(value, BaseModel):
                walk(value, path)
            elif isinstance(value, list) and value and isinstance(value[0], BaseModel):
                for item in value:
                    walk(item, f"{path}.{getattr(item, 'name', '?')}")
            elif value is None and name in _PER_UNIT_INPUTS:
                continue            # converted to SI when the spec was loaded (_per_unit): the SI rows show it
            else:
                unit, description = _field_doc(field)
                rows.append({"field": path, "value": value, "unit": unit, "description": description})

    walk(spec, "")
    return rows
