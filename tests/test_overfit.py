"""The overfit check: the full model (stage 1 and stage 2) fits one body's one sequence.

If SMF cannot reproduce a single training sequence, something in the architecture, the
loss or the data path is wrong; this is the first check to run after changing any of them
(``python benchmarks/per_frame_quality.py overfit`` prints the same figures).
"""
import pytest
import torch


@pytest.mark.slow
def test_the_full_model_fits_one_sequence_to_half_a_centimetre(load_benchmark):
    bench = load_benchmark("per_frame_quality")
    torch.set_num_threads(2)
    result = bench.overfit("tiny")
    assert result["L2-V"] < 0.5, result
