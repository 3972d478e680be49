"""The light 3D UNet voxel encoder: voxel grid (B, 10, N, N, N) -> volume v (B, 128, N, N, N).

Follows the paper's pseudo-code (appendix "Voxel encoder") layer for layer, with the paper's layer
names (conv8 and conv10 do not exist there either):

    conv0 = conv0(x)                       # N^3 x c0
    conv2 = conv2(conv1(conv0))            # ceil(N/2)^3 x c1      conv1: stride 2
    conv4 = conv4(conv3(conv2))            # ceil(N/4)^3 x c2      conv3: stride 2
    x = conv6(conv5(conv4))                # ceil(N/8)^3 x c3      conv5: stride 2
    x = conv4 + conv7(x)                   # transposed conv up, exactly conv4's size
    x = conv2 + conv9(x)
    out = conv_out(conv0 + conv11(x))      # N^3 x out_channels

Every block is Conv3d(k3, pad 1, no bias: BatchNorm follows) - BatchNorm3d - LeakyReLU(slope).
A stride-2 k3 pad-1 conv maps n -> ceil(n / 2), so the way back is ambiguous (13 -> 25 or 26);
the up blocks are ConvTranspose3d(k3, s2, pad 1) told the skip's exact size (`output_size`), which
picks output_padding 0 or 1 per axis, so any N works (100 -> 50 -> 25 -> 13 -> 25 -> 50 -> 100,
37 -> 19 -> 10 -> 5 -> 10 -> 19 -> 37).

conv_out is a plain Conv3d(c0 -> out, encoder.out_kernel_size, with bias) and NO BatchNorm or
activation: v feeds both the trilinear field sampler and the Perceiver, and a final LeakyReLU
would squash half of every channel for no reason (decided here; the paper does not say).

Memory layout: the blocks run channels-last (NDHWC) inside, whatever layout the input has, and
v comes out contiguous (NCDHW) as every consumer expects. Why: oneDNN's k3 convs read NDHWC
directly, while NCDHW makes them reorder to a blocked layout and back (2-core AVX2 VM, batch 1:
the paper's conv0 at 100^3 173 -> 32 ms, the whole UNet 1066 -> 591 ms; cpu config 19.7 -> 14.9
ms). A 1x1 conv_out is a GEMM that reads the NDHWC body and writes NCDHW in the same pass: no
layout conversion of the widest tensor, and at 8 -> 128 x 100^3 it is 2.2x torch's 1x1 kernel.

Parameters at the paper config (channels 8/16/32/64, 10 input channels, 128 out, 1x1 conv_out):
294,192 = the paper's "0.3M" (the official code's encoder has about 0.58M). A 3x3 conv_out gives
320,816 but costs 55 GFLOP at 100^3, a quarter of the whole policy forward, for context the
skip-connected 3x3 blocks already provide. CPU config (8/16/16/32 -> 32, 1x1): 92,656.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from gnfactor_ros.model.config import EncoderConfig


def onednn_applies(x: torch.Tensor, weight: torch.Tensor) -> bool:
    """True when a k3 conv of x may go to oneDNN directly: fp32 on a CPU with oneDNN, no
    autocast (under autocast F.conv3d is the op that gets cast to bf16), not under
    torch.compile (its tracer has no fake-tensor kernel for the direct oneDNN calls)."""
    if torch.compiler.is_compiling():
        return False
    return (x.device.type == 'cpu' and x.dtype == torch.float32 and weight.dtype == torch.float32
            and torch.backends.mkldnn.is_available() and torch.backends.mkldnn.enabled
            and not torch.is_autocast_enabled('cpu'))


class OneDnnConv3d(nn.Conv3d):
    """nn.Conv3d (k3, zero padding) that takes oneDNN's kernel for fp32 on the CPU.

    Why: torch's heuristic (ConvParams::use_mkldnn) sends a batch-1 k3 conv with
    B * C * X * Y <= 20480 to its native im2col kernel. That is every block of the cpu config
    at inference (batch 1, 40^3): the 10 -> 8 conv0 took 132 ms there and 11.6 ms in oneDNN, the
    stride-2 8 -> 16 conv 16.3 vs 1.3 ms (1 thread, bench/RESULTS.md). Training (batch 2) and
    the paper's 100^3 already get oneDNN from the heuristic, so this only makes batch 1 agree.
    Not for 1x1 convs: there the native kernel is the faster one (1.0 vs 27 ms at 8 -> 32).
    """

    def _conv_forward(self, x: torch.Tensor, weight: torch.Tensor,
                      bias: torch.Tensor | None) -> torch.Tensor:
        if self.padding_mode == 'zeros' and onednn_applies(x, weight):
            return torch.mkldnn_convolution(x, weight, bias, self.padding, self.stride,
                                            self.dilation, self.groups)
        return super()._conv_forward(x, weight, bias)


def _onednn_transposed_conv():
    """oneDNN's transposed conv op (registered by torch builds with oneDNN), or None."""
    try:
        return torch.ops.mkldnn._convolution_transpose_pointwise.default
    except (AttributeError, RuntimeError):
        return None


class OneDnnConvTranspose3d(nn.ConvTranspose3d):
    """nn.ConvTranspose3d that takes oneDNN's kernel for a batch-1 fp32 inference on the CPU.

    Why: the same heuristic as OneDnnConv3d's sends every batch-1 up block of both configs but
    the paper's last to torch's native kernel (B * C * X * Y <= 20480), which ran 1.9x slower in
    the channels-last body: the cpu config's 16 -> 8 up block to 40^3 2.70 vs 1.40 ms, the
    paper's 64 -> 32 to 25^3 4.63 vs 1.86 ms (2-core VM). oneDNN's op has no autograd, so
    training (which at batch 2 gets oneDNN from the heuristic anyway) keeps the native path.
    """

    def forward(self, x: torch.Tensor, output_size: list[int] | None = None) -> torch.Tensor:
        op = _onednn_transposed_conv()
        needs_grad = torch.is_grad_enabled() and (x.requires_grad or self.weight.requires_grad)
        if (op is None or needs_grad or self.padding_mode != 'zeros' or self.bias is not None
                or not onednn_applies(x, self.weight)):
            return super().forward(x, output_size)
        output_padding = self._output_padding(x, output_size, list(self.stride),
                                              list(self.padding), list(self.kernel_size), 3,
                                              list(self.dilation))
        return op(x, self.weight, None, list(self.padding), list(output_padding),
                  list(self.stride), list(self.dilation), self.groups, 'none', [], '')


class PointwiseConv3d(nn.Conv3d):
    """Conv3d(C -> O, kernel 1, with bias) as one GEMM per batch element, output contiguous.

    Same parameters (state_dict-compatible) and same result as nn.Conv3d. (B, C, X, Y, Z) in
    any memory layout whose spatial dims flatten to a view (contiguous or channels-last) ->
    (B, O, X, Y, Z) contiguous.
    """

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(in_channels, out_channels, kernel_size=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, *spatial = x.shape
        weight = self.weight.reshape(self.out_channels, c)              # (O, C)
        # (B, O, 1) + (O, C) @ (B, C, X Y Z): channels-last x is a transposed view, no copy.
        out = torch.baddbmm(self.bias.view(1, -1, 1).expand(b, -1, 1),
                            weight.expand(b, -1, -1), x.flatten(2))      # (B, O, X Y Z)
        return out.view(b, self.out_channels, *spatial)


class ConvBlock3d(nn.Module):
    """Conv3d(k3, pad 1) - BatchNorm3d - LeakyReLU; stride 2 halves each side (ceil)."""

    def __init__(self, in_channels: int, out_channels: int, *, stride: int = 1,
                 slope: float = 0.02) -> None:
        super().__init__()
        # No conv bias: the BatchNorm's shift makes it redundant.
        self.conv = OneDnnConv3d(in_channels, out_channels, kernel_size=3, stride=stride,
                                 padding=1, bias=False)
        self.norm = nn.BatchNorm3d(out_channels)
        self.act = nn.LeakyReLU(slope, inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C_in, X, Y, Z) -> (B, C_out, X', Y', Z')."""
        return self.act(self.norm(self.conv(x)))


class UpBlock3d(nn.Module):
    """ConvTranspose3d(k3, s2, pad 1) - BatchNorm3d - LeakyReLU to an exact output size."""

    def __init__(self, in_channels: int, out_channels: int, *, slope: float = 0.02) -> None:
        super().__init__()
        self.conv = OneDnnConvTranspose3d(in_channels, out_channels, kernel_size=3, stride=2,
                                          padding=1, bias=False)
        self.norm = nn.BatchNorm3d(out_channels)
        self.act = nn.LeakyReLU(slope, inplace=True)

    def forward(self, x: torch.Tensor, size: torch.Size) -> torch.Tensor:
        """(B, C_in, x, y, z) -> (B, C_out, *size): size = the skip's spatial size (3 ints).

        The transposed conv gives 2 n - 1 + output_padding per axis; torch picks output_padding
        from `output_size`, which must be 2 n - 1 (odd skip) or 2 n (even skip).
        """
        return self.act(self.norm(self.conv(x, output_size=list(size))))


class VoxelEncoder(nn.Module):
    """The 3D UNet of the paper appendix; see the module docstring for the layout and counts."""

    def __init__(self, config: EncoderConfig, *, in_channels: int) -> None:
        super().__init__()
        if in_channels <= 0:
            raise ValueError(f'VoxelEncoder in_channels={in_channels}: expected > 0')
        c0, c1, c2, c3 = config.channels
        s = config.leaky_relu_slope
        self.in_channels = in_channels
        self.out_channels = config.out_channels
        self.conv0 = ConvBlock3d(in_channels, c0, slope=s)
        self.conv1 = ConvBlock3d(c0, c1, stride=2, slope=s)
        self.conv2 = ConvBlock3d(c1, c1, slope=s)
        self.conv3 = ConvBlock3d(c1, c2, stride=2, slope=s)
        self.conv4 = ConvBlock3d(c2, c2, slope=s)
        self.conv5 = ConvBlock3d(c2, c3, stride=2, slope=s)
        self.conv6 = ConvBlock3d(c3, c3, slope=s)
        self.conv7 = UpBlock3d(c3, c2, slope=s)
        self.conv9 = UpBlock3d(c2, c1, slope=s)
        self.conv11 = UpBlock3d(c1, c0, slope=s)
        k = config.out_kernel_size
        self.conv_out = (PointwiseConv3d(c0, config.out_channels) if k == 1 else
                         nn.Conv3d(c0, config.out_channels, kernel_size=k, padding=k // 2))
        # The body's weights channels-last too, so that oneDNN needs no weight reorder either.
        for block in (self.conv0, self.conv1, self.conv2, self.conv3, self.conv4, self.conv5,
                      self.conv6, self.conv7, self.conv9, self.conv11):
            block.to(memory_format=torch.channels_last_3d)

    def forward(self, grid: torch.Tensor) -> torch.Tensor:
        """Encode a voxel grid: (B, C_in, X, Y, Z) -> (B, out_channels, X, Y, Z).

        Any input layout; the body runs channels-last, v is contiguous (module docstring).
        """
        return self.from_conv0(self.conv0_features(grid))     # (B, out, X, Y, Z)

    def conv0_features(self, grid: torch.Tensor) -> torch.Tensor:
        """The first block alone: (B, C_in, X, Y, Z) -> conv0 (B, c0, X, Y, Z).

        Separate so that the policy's bf16 path can run it under autocast and the rest in
        fp32 (model/policy.py, encode_and_act).
        """
        if grid.dim() != 5:
            raise ValueError(f'VoxelEncoder input shape {tuple(grid.shape)}: expected 5-D '
                             '(B, C, X, Y, Z)')
        if grid.shape[1] != self.in_channels:
            raise ValueError(f'VoxelEncoder input has {grid.shape[1]} channels '
                             f'(shape {tuple(grid.shape)}); expected {self.in_channels}')
        return self.conv0(grid.contiguous(memory_format=torch.channels_last_3d))  # (B, c0, ...)

    def from_conv0(self, conv0: torch.Tensor) -> torch.Tensor:
        """The rest of the UNet from conv0 (B, c0, X, Y, Z) -> (B, out_channels, X, Y, Z)."""
        conv2 = self.conv2(self.conv1(conv0))                  # (B, c1, X/2, Y/2, Z/2)
        conv4 = self.conv4(self.conv3(conv2))                  # (B, c2, X/4, Y/4, Z/4)
        x = self.conv6(self.conv5(conv4))                      # (B, c3, X/8, Y/8, Z/8)
        x = conv4 + self.conv7(x, conv4.shape[2:])             # (B, c2, X/4, Y/4, Z/4)
        x = conv2 + self.conv9(x, conv2.shape[2:])             # (B, c1, X/2, Y/2, Z/2)
        x = conv0 + self.conv11(x, conv0.shape[2:])            # (B, c0, X, Y, Z)
        return self.conv_out(x).contiguous()                   # (B, out, X, Y, Z) NCDHW


def plain_forward(encoder: VoxelEncoder, grid: torch.Tensor) -> torch.Tensor:
    """The encoder in eval mode as it ran before its body went channels-last: NCDHW tensors
    and weights, the k3 convs through oneDNN as OneDnnConv3d calls them, torch's transposed
    conv, a Conv3d conv_out. The benchmark's reference and the tests' oracle.
    (B, C, X, Y, Z) -> v (B, out, X, Y, Z)."""
    if encoder.training:
        raise ValueError('plain_forward is the eval-mode reference (BatchNorm running stats)')

    def finish(block: nn.Module, y: torch.Tensor) -> torch.Tensor:
        y = F.batch_norm(y, block.norm.running_mean, block.norm.running_var, block.norm.weight,
                         block.norm.bias, training=False, eps=block.norm.eps)
        return F.leaky_relu(y, block.act.negative_slope)

    def conv(block: ConvBlock3d, x: torch.Tensor) -> torch.Tensor:
        weight, stride = block.conv.weight.contiguous(), block.conv.stride
        y = (torch.mkldnn_convolution(x, weight, None, (1, 1, 1), stride, (1, 1, 1), 1)
             if onednn_applies(x, weight) else F.conv3d(x, weight, None, stride, 1))
        return finish(block, y)

    def up(block: UpBlock3d, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        padding = [s - (2 * n - 1) for s, n in zip(skip.shape[2:], x.shape[2:])]
        return finish(block, F.conv_transpose3d(x, block.conv.weight.contiguous(), None, 2, 1,
                                                padding))
    e = encoder
    conv0 = conv(e.conv0, grid.contiguous())
    conv2 = conv(e.conv2, conv(e.conv1, conv0))
    conv4 = conv(e.conv4, conv(e.conv3, conv2))
    x = conv(e.conv6, conv(e.conv5, conv4))
    x = conv4 + up(e.conv7, x, conv4)
    x = conv2 + up(e.conv9, x, conv2)
    x = conv0 + up(e.conv11, x, conv0)
    k = e.conv_out.kernel_size[0]
    return F.conv3d(x, e.conv_out.weight.contiguous(), e.conv_out.bias, padding=k // 2)


def count_parameters(module: nn.Module) -> int:
    """Count the trainable parameters (BatchNorm running statistics are buffers, not counted)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
