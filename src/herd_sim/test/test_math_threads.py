"""Evaluation workers get one math-library thread unless the user set a count."""

import os
import sys

from herd_sim.math_threads import VARIABLES, one_thread_per_worker


def test_unset_thread_variables_become_one(monkeypatch):
    for name in VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert one_thread_per_worker() == 1
    assert all(os.environ[name] == "1" for name in VARIABLES)


def test_a_users_setting_is_kept_and_reaches_an_imported_torch(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    calls = []

    class FakeTorch:
        @staticmethod
        def set_num_threads(n):
            calls.append(n)

    monkeypatch.setitem(sys.modules, "torch", FakeTorch)
    assert one_thread_per_worker() == 2
    assert os.environ["OMP_NUM_THREADS"] == "2" and os.environ["MKL_NUM_THREADS"] == "1" and calls == [2]


def test_a_malformed_setting_counts_as_one(monkeypatch):
    monkeypatch.setenv("OMP_NUM_THREADS", "many")
    monkeypatch.delitem(sys.modules, "torch", raising=False)
    assert one_thread_per_worker() == 1
