"""vla.bench.time_inference returns per-chunk timings and restores the thread count."""

import torch

from vla.bench import time_inference


def test_time_inference_reports_milliseconds_per_chunk():
    before = torch.get_num_threads()
    result = time_inference("pi0", size="tiny", n=5, warmup=1, threads=1)
    assert torch.get_num_threads() == before
    assert result["config"] == "pi0" and result["size"] == "tiny" and result["threads"] == 1
    assert result["horizon"] == 10 and result["num_steps"] == 10 and result["n"] == 5
    assert 0.0 < result["min_ms"] <= result["median_ms"] <= result["p90_ms"] < 5000.0
    assert result["params"] > 10_000
    assert result["eager_median_ms"] > 0.0 and result["eager_over_traced"] > 0.0
