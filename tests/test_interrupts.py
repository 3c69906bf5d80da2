"""SIGINT and SIGTERM at any moment of a design end the run (issue 21, item 4).

A real child process (the ``lvmg-design`` command) runs ``min-Z problems/paper_min_z.yaml`` with
``--write-spec`` and ``--report``; a hook in the child sends the signal to its own process at a
chosen moment -- from a second thread while IPOPT runs in compiled code, inside an IPOPT callback
(Python code called from C), while the conic solver of the SDP certificate runs, and while the
designed spec is being written. The run must exit 130/143 within a second or two of the signal,
print no status line, and leave neither a spec file nor a report nor a temporary file behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.conftest import PROBLEMS, ROOT

PY = sys.executable
MIN_Z = PROBLEMS / "paper_min_z.yaml"

CHILD = textwrap.dedent("""
    import os, signal, sys, threading, time
    moment, signame, marker = sys.argv[1], sys.argv[2], sys.argv[3]
    sys.argv = ["lvmg-design", *sys.argv[4:]]
    sig = getattr(signal, signame)
    fired = []

    def fire(inside=None):
        if fired:
            return
        fired.append(1)
        with open(marker, "w") as fh:
            fh.write(repr(time.monotonic()))
        os.kill(os.getpid(), sig)

    def fire_later(delay, running):
        def go():
            time.sleep(delay)
            if running[0]:
                fire()
        threading.Thread(target=go, daemon=True).start()

    import casadi as ca
    if moment == "ipopt":                     # IPOPT running in compiled code, the signal from a thread
        real_nlpsol = ca.nlpsol

        def nlpsol(*a, **k):
            solver = real_nlpsol(*a, **k)

            class Wrapped:
                def __call__(self, **kw):
                    running = [True]
                    fire_later(0.05, running)
                    try:
                        return solver(**kw)
                    finally:
                        running[0] = False

                def stats(self):
                    return solver.stats()

            return Wrapped()

        ca.nlpsol = nlpsol
    elif moment == "callback":                # inside an IPOPT callback (Python called from C)
        import lvmg_design.design.callback as cb
        real_vc = cb.vector_callback
        calls = []

        def vector_callback(name, nX, m, values, jacobian):
            def v(x):
                calls.append(1)
                if len(calls) == 3:
                    fire()
                return values(x)
            return real_vc(name, nX, m, v, jacobian)

        cb.vector_callback = vector_callback
    elif moment == "cvxpy":                   # the conic solver of the SDP certificate
        import cvxpy as cp
        real_solve = cp.Problem.solve

        def solve(self, *a, **k):
            running = [True]
            fire_later(0.002, running)
            try:
                return real_solve(self, *a, **k)
            finally:
                running[0] = False

        cp.Problem.solve = solve
    elif moment == "write-spec":              # the designed spec half-written
        real_fsync = os.fsync

        def fsync(fd):
            fire()
            return real_fsync(fd)

        os.fsync = fsync
    from lvmg_design.cli import main
    main()
""")


def _run(tmp_path: Path, moment: str, signame: str):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    marker = tmp_path / "sent"
    spec_out = tmp_path / "out" / "designed.yaml"
    report = tmp_path / "rep" / "r.md"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    p = subprocess.Popen([PY, str(script), moment, signame, str(marker), "min-Z", str(MIN_Z),
                          "--write-spec", str(spec_out), "--report", str(report)],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=120)
    end = time.monotonic()
    return p.returncode, out.decode(), err.decode(), marker, end, spec_out, report


@pytest.mark.parametrize(("moment", "signame"), [("ipopt", "SIGINT"), ("callback", "SIGTERM"),
                                                 ("cvxpy", "SIGINT"), ("write-spec", "SIGTERM")])
def test_signal_at_any_moment_of_a_design_ends_the_run(tmp_path, moment, signame):
    code, out, err, marker, end, spec_out, report = _run(tmp_path, moment, signame)
    if not marker.exists():
        pytest.skip(f"the {moment} moment was not reached (the design took another path): {err[-300:]}")
    sent = float(marker.read_text())
    assert code == 128 + getattr(signal, signame), (code, out[-500:], err[-800:])
    # the forced exit comes 1 s after the signal (lvmg_design._signals.GRACE); 2 s more cover the
    # interpreter's shutdown on a loaded machine (2 cores shared by several test runs)
    assert end - sent < 3.0, end - sent
    assert f"interrupted ({signame})" in err and "Traceback" not in err
    assert out.strip() == "", out          # nothing claimed: no status line, no table, no "report:" line
    assert not spec_out.exists()
    assert not (spec_out.parent.exists() and list(spec_out.parent.iterdir()))   # no temporary spec file
    written = sorted(q.name for q in report.parent.iterdir()) if report.parent.exists() else []
    if moment == "write-spec":             # the report is written before the spec: a whole set, or none
        assert written in ([], ["r.md", "r_eigenvalues.png"]), written
    else:
        assert written == [], written      # no report, no staging folder


def test_forced_exit_cleans_registered_files_when_the_main_thread_does_not_stop(tmp_path):
    # a main thread that swallows SystemExit forever (the worst a compiled solver could do): the
    # watchdog still ends the process with 143 and removes the registered temporary file
    tmp = tmp_path / "partial.tmp"
    code = textwrap.dedent(f"""
        import os, signal, sys, time
        from lvmg_design import _signals
        _signals.install()
        open({str(tmp)!r}, "w").close()
        _signals.on_exit(lambda: os.unlink({str(tmp)!r}))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30:
            try:
                if time.monotonic() - t0 > 0.2 and _signals.pending() is None:
                    os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.01)
            except SystemExit:
                pass                          # swallowed, as IPOPT's interrupt check does
        print("still running")
    """)
    t0 = time.monotonic()
    p = subprocess.run([PY, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert p.returncode == 143, (p.returncode, p.stdout, p.stderr)
    assert "still running" not in p.stdout
    assert not tmp.exists()
    # GRACE (1 s) after the signal, plus interpreter start-up and imports on a loaded machine
    assert time.monotonic() - t0 < 20


def test_an_interrupt_inside_a_module_import_exits_quietly(tmp_path):
    # a SIGINT delivered while a module is being initialised must not surface as a traceback: a C
    # extension's init (numpy's) turns the handler's SystemExit into "SystemError: initialization ...
    # raised unreported exception", which this module imitates; the handler sees the import machinery in
    # the interrupted frames and exits at once with 130 instead of raising
    (tmp_path / "slowmod.py").write_text(
        "import os, signal, time\n"
        "try:\n    os.kill(os.getpid(), signal.SIGINT)\n    time.sleep(5)\n"
        "except BaseException as exc:\n    raise SystemError('initialization raised unreported exception') from exc\n")
    code = ("import sys; sys.argv = ['lvmg-design']; from lvmg_design import _signals; "
            f"_signals.install(); sys.path.insert(0, {str(tmp_path)!r}); import slowmod")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 130, p.stderr
    assert "interrupted (SIGINT)" in p.stderr and "Traceback" not in p.stderr
