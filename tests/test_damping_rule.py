"""The damping rule of ``constraints.damping_modes: droop`` in one definition (issue 20).

:func:`lvmg_design.constraints.damping_selection` (the vectorised form the design NLP's rows use) and
:func:`lvmg_design.constraints.least_damping_ratio` / :func:`lvmg_design.constraints.damping_modes` (the lazy
forms of check, study and the verification) must give the same damping margin; the ``ssa`` rows select
their modes with it, including the case where no mode is droop-dominated (then every mode).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from lvmg_design.constraints import (
    DROOP_SHARE,
    damping_modes,
    damping_selection,
    droop_shares,
    is_droop_state,
    least_damping_ratio,
)
from lvmg_design.design import ssa
from lvmg_design.models import build_model
from tests.conftest import bus_network_spec


def _reduced(model: str):
    sp = bus_network_spec()
    mdl = build_model(sp, model)
    sm = mdl.linearise(mdl.operating_point(sp.scenarios[0]))
    return sm, np.asarray(sm.A_r, float), np.array([is_droop_state(s) for s in sm.reduced_states])


@pytest.mark.parametrize("model", ["network-dynamic"])
def test_vectorised_and_lazy_rule_give_the_same_damping_margin(model):
    sm, A, droop = _reduced(model)
    assert not droop.all() and droop.any()          # a model with current states: the rule has work to do
    lam, vl, vr = sla.eig(A, left=True, right=True)
    sel = damping_selection(droop_shares(vl, vr, droop))
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = -lam.real / np.abs(lam)
    lazy = least_damping_ratio(A, lam, droop)
    # both take the same eigenvalues; the lazy form classifies by inverse iteration, the vectorised one by the
    # full eigenvectors: shares agree to ~1e-10, far from the 0.5 threshold here, so the margins are equal
    assert float(np.min(zeta[sel])) == pytest.approx(lazy, rel=1e-9)
    # and damping_modes (check's rule, on the model's modal analysis) finds the same least-damped subject mode
    subject, _exempt = damping_modes(mdl_modal(model, sm), sm)
    assert min(m.damping_ratio for m in subject) == pytest.approx(lazy, rel=1e-6)   # eigvals of two LAPACK calls


def mdl_modal(model: str, sm):
    return build_model(bus_network_spec(), model).modal(sm)


def test_no_droop_dominated_mode_puts_the_floor_on_every_mode():
    share = np.array([0.1, 0.2, DROOP_SHARE - 1e-12])
    assert damping_selection(share).all()
    assert damping_selection(np.array([0.1, DROOP_SHARE, 0.9])).tolist() == [False, True, True]


def test_ssa_damping_row_without_droop_modes_covers_every_slow_mode():
    # as the NLP builds it: the balanced matrix, its fast shunt states eliminated (ssa.normalise, ssa.Block)
    from lvmg_design.certify import balance

    _sm, A, droop = _reduced("network-dynamic")
    Ab = balance(A)[0]
    fast = ssa.qss_states(Ab)
    S = ssa.Qss(Ab, fast).A if fast is not None else Ab
    mask = droop[~fast] if fast is not None else droop
    # a mask without droop states: no mode is droop-dominated, so the rule (and the ssa split) takes every mode
    sp = ssa.droop_split(S, np.zeros_like(mask), None)
    assert sp is not None and sp.k == S.shape[0]
    # with the droop states: the split keeps exactly the droop-dominated modes, fewer than all
    lam, vl, vr = sla.eig(S, left=True, right=True)
    sel = droop_shares(vl, vr, mask) >= DROOP_SHARE
    sp = ssa.droop_split(S, mask, None)
    assert sp is not None and sp.k == int(sel.sum()) < S.shape[0]
    # its T11 carries exactly those eigenvalues (relative to the largest |λ|: two Schur forms of one matrix)
    scale = float(np.max(np.abs(lam)))
    got, want = np.sort_complex(np.linalg.eigvals(sp.T11)), np.sort_complex(lam[sel])
    assert np.max(np.abs(got - want)) <= 1e-8 * scale


def _no_droop_modal(lam: np.ndarray, n_states: int):
    """A modal analysis of ``lam`` whose states are all current states: no mode is droop-dominated."""
    from types import SimpleNamespace

    with np.errstate(invalid="ignore", divide="ignore"):
        modes = [SimpleNamespace(eigenvalue=complex(v), damping_ratio=float(-v.real / abs(v)),
                                 participation={"line0.i_d": 1.0}) for v in lam]
    return SimpleNamespace(modes=modes, states=[f"line{i}.i_d" for i in range(n_states)])


def _subject_eigenvalues(lam: np.ndarray, A: np.ndarray, upper: bool) -> set:
    """The eigenvalues check's rule (``damping_modes``) puts the floor on, one member of each pair."""
    from types import SimpleNamespace

    states = [f"line{i}.i_d" for i in range(A.shape[0])]
    subject, exempt = damping_modes(_no_droop_modal(lam, A.shape[0]),
                                    SimpleNamespace(A_r=A, reduced_states=states))
    assert exempt == ()
    keep = [m.eigenvalue for m in subject if (m.eigenvalue.imag >= 0 if upper else m.eigenvalue.imag <= 0)]
    return {(round(z.real, 6), round(z.imag, 6)) for z in keep}


def test_spectral_rows_without_droop_modes_select_the_modes_of_damping_modes():
    from lvmg_design.design import spectral
    from lvmg_design.design.rows import Row

    _sm, A, droop = _reduced("network-dynamic")
    lam, vl, vr = sla.eig(A, left=True, right=True)
    row = Row("damping", complex(np.sqrt(1 - 0.1**2), 0.1), 0.0, droop_mask=tuple([False] * droop.size))
    # K = n: room for every candidate, so the selection is seen before the top-K cut
    idx, _v = spectral._modes(lam, row, lam.size, vl, vr)
    got = {(round(lam[k].real, 6), round(lam[k].imag, 6)) for k in idx if k >= 0}
    # rounded to 1e-6 1/s: the same eigenvalues of one LAPACK call, matched by value (not by index)
    assert got and got == _subject_eigenvalues(lam, A, upper=False)


def test_modal_rows_without_droop_modes_select_the_modes_of_damping_modes():
    from lvmg_design.design import modal, problems
    from tests.test_design_modal import bus

    spec = bus(3)
    ev = modal.ModalEvaluator(spec, problems.min_z_parametrisation(spec), "network-dynamic")
    s = ev.scenarios[0]
    s.droop = np.zeros_like(s.droop)          # no droop state: no mode is droop-dominated
    res = ev._scenario(s, np.ones(3), s.u, False)
    lam = res["lam"]
    got = {(round(lam[k].real, 6), round(lam[k].imag, 6)) for kind, _v, k in res["rows"] if kind == "damping"}
    # check's rule on the same eigenvalues (modes participating in current states only: none droop-dominated)
    subject, exempt = damping_modes(_no_droop_modal(lam, lam.size))
    assert exempt == ()
    want = {(round(m.eigenvalue.real, 6), round(m.eigenvalue.imag, 6)) for m in subject if m.eigenvalue.imag < 0}
    # rounded to 1e-6 1/s: the same eigenvalue array on both sides, matched by value
    assert got and got == want
