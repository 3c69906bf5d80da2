"""The commands run with one BLAS thread unless the user chooses (cli.main.limit_blas_threads)."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from lvmg_design.cli import run
from lvmg_design.cli.main import BLAS_THREAD_VARIABLES, limit_blas_threads
from tests.conftest import PROBLEMS


def blas_threads() -> set[int]:
    return {i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"}


@pytest.fixture
def no_user_setting(monkeypatch):
    for k in (*BLAS_THREAD_VARIABLES, "LVMG_BLAS_THREADS"):
        monkeypatch.delenv(k, raising=False)
    with threadpool_limits(limits=None):      # whatever this test sets is undone afterwards
        yield monkeypatch


def test_a_command_limits_every_loaded_blas_to_one_thread(no_user_setting):
    with threadpool_limits(2, user_api="blas"):
        limit_blas_threads()
        assert blas_threads() == {1}          # scipy's own OpenBLAS included (loaded before the limit)


def test_lvmg_blas_threads_chooses_and_a_bad_value_is_refused(no_user_setting, capsys):
    no_user_setting.setenv("LVMG_BLAS_THREADS", "2")
    limit_blas_threads()
    assert blas_threads() <= {1, 2}           # 2, or 1 where the library was built single-threaded
    no_user_setting.setenv("LVMG_BLAS_THREADS", "many")
    assert run(["check", str(PROBLEMS / "parametric_two_dg.yaml")]) == 2
    assert "LVMG_BLAS_THREADS" in capsys.readouterr().err
