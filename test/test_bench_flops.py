"""The benchmark's FLOP count includes the CPU attention kernel (issue 15)."""

import torch
import torch.nn.functional as F

from gnfactor_ros.bench.flops import forward_flops
from gnfactor_ros.model.attention import Attention


def test_cpu_attention_is_counted_as_two_matmuls():
    q, k, v = torch.randn(2, 4, 100, 32), torch.randn(2, 4, 300, 32), torch.randn(2, 4, 300, 32)
    flops = forward_flops(lambda: F.scaled_dot_product_attention(q, k, v))
    assert flops == 4 * 2 * 4 * 100 * 300 * 32


def test_attention_module_count_is_projections_plus_attention():
    torch.manual_seed(0)
    attention = Attention(query_dim=64, heads=2, dim_head=16)
    x = torch.randn(1, 50, 64)
    inner = 2 * 16
    projections = 2 * 50 * 64 * inner * 3 + 2 * 50 * inner * 64      # q, k, v and out
    assert forward_flops(lambda: attention(x)) == projections + 4 * 1 * 2 * 50 * 50 * 16
