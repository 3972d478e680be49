"""FLOP counts of a forward pass, attention included.

torch's FlopCounterMode has formulas for the CUDA attention kernels but none for the CPU one that
F.scaled_dot_product_attention dispatches to on this machine
(aten._scaled_dot_product_flash_attention_for_cpu): it counts the Perceiver's attention as 0 and
the paper forward as 183.6 GFLOP instead of 243.6. The formula registered here is torch's own
SDPA count (2 matmuls: 4 B H Lq Lk D), applied to the CPU op.
"""

from __future__ import annotations

from typing import Callable

import torch
from torch.utils import flop_counter

_CPU_ATTENTION = torch.ops.aten._scaled_dot_product_flash_attention_for_cpu


def _register_cpu_attention() -> None:
    if _CPU_ATTENTION in flop_counter.flop_registry:
        return                                      # a newer torch counts it itself

    @flop_counter.register_flop_formula(_CPU_ATTENTION)
    def _cpu_sdpa_flop(query_shape, key_shape, value_shape, *args,  # noqa: ANN001, ANN202
                       out_shape=None, **kwargs):
        return flop_counter.sdpa_flop_count(query_shape, key_shape, value_shape)


def forward_flops(forward: Callable[[], object]) -> int:
    """FLOPs of one call of forward() (run once under the counter, autograd left as it is)."""
    _register_cpu_attention()
    counter = flop_counter.FlopCounterMode(display=False)
    with counter:
        forward()
    return int(counter.get_total_flops())
