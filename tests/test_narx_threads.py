"""A NARX fit runs BLAS on one thread, whatever thread limit its caller set, so the same
data and seed give the same weights on every machine (cstrctl._threads)."""

from __future__ import annotations

import pytest

from cstrctl.data import IdentificationConfig, generate_identification_data
from cstrctl.narx import NARXModel


@pytest.mark.parametrize("params", [dict(hidden_layer_size=3, max_nfev=5),
                                    dict(hidden_layer_size=4, loss="k_step", horizon=3,
                                         max_nfev=5, multistep_max_nfev=3)])
def test_a_fit_runs_blas_on_one_thread_whatever_the_caller_set(params, monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    from cstrctl.narx import _regressor

    seen = []
    original = _regressor.NARXRegressor._fit

    def spy(self, *args, **kwargs):
        seen.append({p["num_threads"] for p in threadpool_info()
                     if p["user_api"] == "blas"})
        return original(self, *args, **kwargs)

    monkeypatch.setattr(_regressor.NARXRegressor, "_fit", spy)
    data = generate_identification_data(IdentificationConfig(n_samples=600, seed=3))
    def blas_threads():
        return [(p["filepath"], p["num_threads"]) for p in threadpool_info()
                if p["user_api"] == "blas"]

    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        NARXModel(**params, random_state=0).fit(data)
        after = blas_threads()
    assert seen and all(threads <= {1} for threads in seen)
    assert after == before  # the caller's limits are restored
