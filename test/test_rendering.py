"""Rays, samplers, NeRF compositing and the coarse-to-fine renderer, checked on analytic fields."""

import dataclasses
import math

import pytest
import torch
from torch import nn

from gnfactor_ros.model.config import load_config, RenderConfig
from gnfactor_ros.model.field import FieldOutput, NeuralFeatureField
from gnfactor_ros.model.rays import camera_rays, Rays, sample_ray_batch
from gnfactor_ros.model.renderer import composite, NeuralRenderer, ray_box_interval
from gnfactor_ros.model.samplers import (depth_guided_samples, importance_samples,
                                         merge_samples, uniform_samples)

NEAR, FAR = 0.1, 4.0
K = torch.tensor([[50.0, 0.0, 16.0], [0.0, 40.0, 12.0], [0.0, 0.0, 1.0]])


def _pose(yaw: float, origin: tuple[float, float, float]) -> torch.Tensor:
    """Build a camera_to_base (4, 4): rotation about base z by yaw, then origin."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = torch.eye(4)
    pose[:3, :3] = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pose[:3, 3] = torch.tensor(origin)
    return pose


def _dense_t(num: int = 4000) -> torch.Tensor:
    return torch.linspace(NEAR, FAR, num).reshape(1, 1, num)                   # (1, 1, S)


def _slab(t: torch.Tensor, sigma: float, a: float, b: float) -> torch.Tensor:
    return torch.where((t >= a) & (t < b), torch.full_like(t, sigma), torch.zeros_like(t))


def test_slab_opacity_and_expected_depth_match_analytic() -> None:
    t = _dense_t()
    sigma, a, b = 3.0, 1.0, 1.5
    out = composite(_slab(t, sigma, a, b), torch.ones(*t.shape, 3), None, t)
    tau = sigma * (b - a)
    assert float(out.opacity) == pytest.approx(1.0 - math.exp(-tau), abs=5e-3)
    # E[t | terminates] for an exponential truncated to [a, b].
    expected = a + 1.0 / sigma - (b - a) * math.exp(-tau) / (1.0 - math.exp(-tau))
    assert float(out.depth) == pytest.approx(expected, abs=5e-3)
    assert float(out.weights.sum()) == pytest.approx(float(out.opacity), abs=1e-6)


def test_constant_colour_and_features_composite_alike() -> None:
    t = _dense_t(500).expand(2, 3, 500)                                         # (2, 3, S)
    density = _slab(t, 2.0, 0.5, 2.0)
    colour = torch.tensor([0.2, 0.5, 0.9])
    torch.manual_seed(0)
    feature = torch.rand(2, 3, 500, 3)
    out = composite(density, colour.expand(2, 3, 500, 3), feature, t)
    assert torch.allclose(out.rgb, colour * out.opacity.unsqueeze(-1), atol=1e-5)
    # Features go through exactly the same weights: render them as colours and compare.
    as_rgb = composite(density, feature, None, t)
    assert out.feature.shape == (2, 3, 3)
    assert torch.allclose(out.feature, as_rgb.rgb, atol=1e-6)


def test_empty_field_renders_nothing() -> None:
    t = _dense_t(64)
    out = composite(torch.zeros_like(t), torch.rand(*t.shape, 3), torch.rand(*t.shape, 4), t)
    assert float(out.opacity) == 0.0
    assert torch.all(out.rgb == 0) and torch.all(out.feature == 0)
    assert float(out.depth) == pytest.approx(FAR)      # empty rays report the last sample


def test_last_sample_is_infinite_unless_told_otherwise() -> None:
    t = _dense_t(64)
    density = torch.zeros_like(t)
    density[..., -1] = 1e-3                            # a faint background beyond far
    colour = torch.tensor([0.3, 0.6, 0.1]).expand(*t.shape, 3)
    out = composite(density, colour, None, t)
    assert float(out.opacity) == pytest.approx(1.0)    # the infinite last bin absorbs the rest
    assert torch.allclose(out.rgb[0, 0], colour[0, 0, 0])
    finite = composite(torch.full_like(t, 0.5), colour, None, t, last_delta=0.0)
    assert float(finite.opacity) == pytest.approx(1.0 - math.exp(-0.5 * (FAR - NEAR)), abs=1e-5)


def test_direction_norm_scales_distances() -> None:
    t = _dense_t(2000)
    density = _slab(t, 1.0, 1.0, 2.0)
    out = composite(density, torch.ones(*t.shape, 3), None, t, torch.full((1, 1), 2.0))
    assert float(out.opacity) == pytest.approx(1.0 - math.exp(-2.0), abs=5e-3)


def test_composite_rejects_mismatched_shapes() -> None:
    t = _dense_t(8)
    with pytest.raises(ValueError, match='composite shapes'):
        composite(t[..., :4], torch.zeros(*t.shape, 3), None, t)
    with pytest.raises(ValueError, match='feature shape'):
        composite(t, torch.zeros(*t.shape, 3), torch.zeros(1, 8, 2), t)


def test_uniform_samples_sorted_stratified_and_deterministic() -> None:
    gen = torch.Generator().manual_seed(0)
    t = uniform_samples(NEAR, FAR, 16, (2, 5), perturb=True, device='cpu', generator=gen)
    grid = torch.linspace(NEAR, FAR, 16)
    mids = 0.5 * (grid[1:] + grid[:-1])
    lower, upper = torch.cat([grid[:1], mids]), torch.cat([mids, grid[-1:]])
    assert t.shape == (2, 5, 16)
    assert torch.all((t >= lower) & (t <= upper))            # one sample per stratum
    assert torch.all(t[..., 1:] >= t[..., :-1])
    assert not torch.allclose(t[0, 0], t[1, 1])
    plain = uniform_samples(NEAR, FAR, 16, (2, 5), perturb=False, device='cpu')
    assert torch.allclose(plain, grid.expand(2, 5, 16))
    with pytest.raises(ValueError, match='near=2.0, far=1.0'):
        uniform_samples(2.0, 1.0, 4, (1, 1), perturb=False, device='cpu')


def test_depth_guided_samples_concentrate_around_the_guide() -> None:
    guide = torch.tensor([[0.8, 1.7, 3.2]])
    gen = torch.Generator().manual_seed(0)
    t = depth_guided_samples(guide, 2000, std=0.01, near=NEAR, far=FAR, generator=gen)
    assert t.shape == (1, 3, 2000)
    assert torch.allclose(t.mean(-1), guide, atol=2e-3)
    assert torch.allclose(t.std(-1), torch.full_like(guide, 0.01), rtol=0.1)
    assert torch.all(t[..., 1:] >= t[..., :-1])
    clamped = depth_guided_samples(torch.tensor([[0.0, 9.0]]), 8, std=0.01, near=NEAR, far=FAR,
                                   perturb=False)
    assert torch.all(clamped[0, 0] == NEAR) and torch.all(clamped[0, 1] == FAR)
    fixed = depth_guided_samples(guide, 8, std=0.01, near=NEAR, far=FAR, perturb=False)
    assert torch.equal(fixed, depth_guided_samples(guide, 8, std=0.01, near=NEAR, far=FAR,
                                                   perturb=False))


def test_importance_samples_follow_the_weights() -> None:
    t = torch.linspace(NEAR, FAR, 40).expand(1, 2, 40)
    weights = torch.zeros(1, 2, 40)
    weights[0, :, 10] = 0.75                   # bin around t[10]
    weights[0, :, 30] = 0.25                   # bin around t[30]
    gen = torch.Generator().manual_seed(0)
    samples = importance_samples(t, weights, 4000, perturb=True, generator=gen)
    assert samples.shape == (1, 2, 4000)
    step = (FAR - NEAR) / 39
    near_10 = ((samples - t[0, 0, 10]).abs() <= step / 2 + 1e-6).float().mean()
    near_30 = ((samples - t[0, 0, 30]).abs() <= step / 2 + 1e-6).float().mean()
    assert float(near_10) == pytest.approx(0.75, abs=0.03)
    assert float(near_30) == pytest.approx(0.25, abs=0.03)
    assert torch.all(samples[..., 1:] >= samples[..., :-1])
    assert not samples.requires_grad
    plain = importance_samples(t, weights, 16, perturb=False)
    assert torch.equal(plain, importance_samples(t, weights, 16, perturb=False))


def test_merge_samples_sorts_the_union() -> None:
    merged = merge_samples(torch.tensor([[[0.1, 0.5, 0.9]]]), torch.tensor([[[0.3, 0.7]]]))
    assert torch.allclose(merged, torch.tensor([[[0.1, 0.3, 0.5, 0.7, 0.9]]]))
    with pytest.raises(ValueError, match='same B and R'):
        merge_samples(torch.zeros(1, 2, 3), torch.zeros(1, 3, 3))


def test_principal_point_ray_follows_camera_z() -> None:
    pose = _pose(0.7, (0.2, -0.1, 1.3))
    rays = camera_rays(K[None], pose[None], torch.tensor([[[16.0, 12.0], [0.0, 0.0]]]))
    assert torch.allclose(rays.directions[0, 0], pose[:3, 2], atol=1e-6)
    assert torch.allclose(rays.origins[0], pose[:3, 3].expand(2, 3))
    assert torch.allclose(rays.directions.norm(dim=-1), torch.ones(1, 2))
    assert float(rays.z_scale[0, 0]) == pytest.approx(1.0)
    # The corner ray: a point at z-depth d sits at t = d / z_scale, where K projects it back.
    d = 2.0
    point = rays.origins[0, 1] + d / rays.z_scale[0, 1] * rays.directions[0, 1]
    cam = pose[:3, :3].T @ (point - pose[:3, 3])
    assert float(cam[2]) == pytest.approx(d, abs=1e-5)
    uv = (K @ cam) / cam[2]
    assert torch.allclose(uv[:2], torch.zeros(2), atol=1e-4)


def test_sample_ray_batch_pixels_colours_features_depth() -> None:
    batch, height, width, stride = 2, 24, 32, 4
    torch.manual_seed(0)
    images = torch.rand(batch, height, width, 3)
    rows, cols = torch.meshgrid(torch.arange(height // stride), torch.arange(width // stride),
                                indexing='ij')
    # Feature = the image coordinate of each feature pixel's centre: bilinear reads are exact.
    centres = torch.stack([(cols + 0.5) * stride, (rows + 0.5) * stride], dim=-1)  # (h, w, 2)
    features = centres.expand(batch, -1, -1, -1).float()
    depth = torch.rand(batch, height, width) + 0.5
    depth[0, 0, 0] = 0.0                                       # no reading
    poses = torch.stack([_pose(0.0, (0.0, 0.0, 0.0)), _pose(1.0, (0.5, 0.0, 1.0))])
    gen = torch.Generator().manual_seed(1)
    rb = sample_ray_batch(images, K.expand(batch, 3, 3), poses, height * width, features=features,
                          depth=depth, generator=gen)
    u, v = rb.pixels[..., 0], rb.pixels[..., 1]
    for b in range(batch):
        assert len(set((u[b] * 1000 + v[b]).tolist())) == height * width   # no repeats
    assert torch.equal(rb.rgb, images[torch.arange(batch)[:, None], v, u])
    interior = ((u + 0.5 >= stride / 2) & (u + 0.5 <= width - stride / 2)
                & (v + 0.5 >= stride / 2) & (v + 0.5 <= height - stride / 2))
    centre_uv = rb.pixels.float() + 0.5
    assert torch.allclose(rb.feature[interior], centre_uv[interior], atol=1e-4)
    sensor = depth[torch.arange(batch)[:, None], v, u]
    valid = sensor > 0
    assert torch.allclose((rb.depth * rb.rays.z_scale)[valid], sensor[valid], atol=1e-5)
    assert torch.all(rb.depth[~valid] == 0) and int((~valid).sum()) == 1
    with pytest.raises(ValueError, match='num_rays=769'):
        sample_ray_batch(images, K.expand(batch, 3, 3), poses, height * width + 1)


class SlabField(nn.Module):
    """Analytic field: density sigma for base-frame x in [a, b], a fixed colour, feature = x."""

    def __init__(self, sigma: float, a: float, b: float) -> None:
        super().__init__()
        self.sigma, self.a, self.b = sigma, a, b
        self.gain = nn.Parameter(torch.ones(()))             # so the module has a parameter

    def forward(self, points, view_dirs, volume, bounds_min, bounds_max, *,
                language=None) -> FieldOutput:
        x = points[..., 0]
        inside = (x >= self.a) & (x <= self.b)
        density = torch.where(inside, torch.full_like(x, self.sigma), torch.zeros_like(x))
        rgb = torch.tensor([0.9, 0.1, 0.4]).expand(*x.shape, 3) * self.gain
        return FieldOutput(rgb=rgb, density=density, feature=x.unsqueeze(-1))


def _x_rays(num: int) -> Rays:
    """Build rays from the base origin along +x."""
    return Rays(origins=torch.zeros(1, num, 3), directions=torch.tensor([1.0, 0.0, 0.0]).expand(
        1, num, 3), z_scale=torch.ones(1, num))


def test_renderer_fine_pass_lands_on_the_surface() -> None:
    config = RenderConfig(num_coarse=64, num_fine_depth=32, num_fine_extra=32, depth_std=0.01)
    renderer = NeuralRenderer(field=SlabField(50.0, 1.2, 1.6), config=config).eval()
    passes = renderer(torch.zeros(1, 1, 2, 2, 2), _x_rays(4), [0, 0, 0], [1, 1, 1])
    assert passes.coarse.t.shape == (1, 4, 64) and passes.fine.t.shape == (1, 4, 128)
    assert torch.allclose(passes.fine.opacity, torch.ones(1, 4), atol=1e-4)
    # Expected depth of a dense slab is its entry plus 1 / sigma.
    assert torch.allclose(passes.fine.depth, torch.full((1, 4), 1.2 + 1 / 50.0), atol=0.03)
    guided = (passes.fine.t - passes.coarse.depth.unsqueeze(-1)).abs() < 0.05
    assert torch.all(guided.sum(-1) >= 32)                  # the depth-guided samples
    assert torch.allclose(passes.final.rgb, torch.tensor([0.9, 0.1, 0.4]).expand(1, 4, 3),
                          atol=1e-3)
    assert torch.allclose(passes.fine.feature[..., 0], passes.fine.depth, atol=1e-5)


def test_renderer_sensor_guide_importance_and_coarse_only() -> None:
    field = SlabField(50.0, 1.2, 1.6)
    config = RenderConfig(num_coarse=32, num_fine_depth=8, num_fine_extra=8,
                          fine_extra='importance', depth_guide='sensor', depth_std=0.01)
    renderer = NeuralRenderer(field=field, config=config).eval()
    sensor = torch.tensor([[2.5, 0.0]])                       # second ray: no reading
    passes = renderer(torch.zeros(1, 1, 2, 2, 2), _x_rays(2), [0, 0, 0], [1, 1, 1],
                      sensor_depth=sensor)
    assert int(((passes.fine.t[0, 0] - 2.5).abs() < 0.05).sum()) >= 8
    near_coarse = (passes.fine.t[0, 1] - passes.coarse.depth[0, 1]).abs() < 0.05
    assert int(near_coarse.sum()) >= 8                        # fell back to the coarse depth
    with pytest.raises(ValueError, match="depth_guide='sensor'"):
        renderer(torch.zeros(1, 1, 2, 2, 2), _x_rays(2), [0, 0, 0], [1, 1, 1])
    coarse_only = NeuralRenderer(field=field, config=RenderConfig(
        num_coarse=16, num_fine_depth=0, num_fine_extra=0))
    passes = coarse_only(torch.zeros(1, 1, 2, 2, 2), _x_rays(2), [0, 0, 0], [1, 1, 1])
    assert passes.fine is None and passes.final is passes.coarse


def _cpu_renderer() -> tuple[NeuralRenderer, torch.Tensor, Rays, tuple]:
    config = load_config('cpu')
    torch.manual_seed(0)
    field = NeuralFeatureField(config.field, volume_channels=config.encoder.out_channels)
    renderer = NeuralRenderer(field=field, config=config.render)
    volume = torch.randn(2, config.encoder.out_channels, 8, 8, 8, requires_grad=True)
    # Rays from 1 m away through the middle of the scene box.
    centre = (torch.tensor(config.scene.bounds_min) + torch.tensor(config.scene.bounds_max)) / 2
    directions = nn.functional.normalize(torch.randn(2, 5, 3), dim=-1)
    rays = Rays(origins=centre - 1.0 * directions, directions=directions,
                z_scale=torch.ones(2, 5))
    return renderer, volume, rays, (config.scene.bounds_min, config.scene.bounds_max)


def test_field_renders_at_cpu_config_and_gradients_reach_volume() -> None:
    renderer, volume, rays, bounds = _cpu_renderer()
    passes = renderer(volume, rays, *bounds)
    render = load_config('cpu').render
    assert passes.coarse.t.shape == (2, 5, render.num_coarse)
    assert passes.fine.t.shape == (2, 5, render.num_coarse + render.num_fine)
    assert passes.fine.feature.shape == (2, 5, 384)
    assert torch.all((passes.fine.opacity >= 0) & (passes.fine.opacity <= 1 + 1e-5))
    passes.fine.rgb.sum().backward()
    assert volume.grad is not None and volume.grad.abs().sum() > 0


def test_perturb_only_in_training() -> None:
    renderer, volume, rays, bounds = _cpu_renderer()
    renderer.eval()
    first = renderer(volume, rays, *bounds)
    second = renderer(volume, rays, *bounds)
    assert torch.equal(first.fine.t, second.fine.t)
    renderer.train()
    third = renderer(volume, rays, *bounds, generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(third.coarse.t, first.coarse.t)


def test_clipped_rays_sample_only_inside_the_scene_box() -> None:
    config = load_config('cpu')
    assert config.render.clip_to_scene
    renderer, volume, rays, bounds = _cpu_renderer()
    passes = renderer(volume, rays, *bounds)
    lo, hi = torch.tensor(bounds[0]), torch.tensor(bounds[1])
    for rendered in (passes.coarse, passes.fine):
        points = (rays.origins.unsqueeze(2)
                  + rendered.t.unsqueeze(-1) * rays.directions.unsqueeze(2))
        assert bool(((points >= lo - 1e-4) & (points <= hi + 1e-4)).all())
    # The same rays unclipped (the paper's sampling) spend most samples outside the box.
    unclipped = NeuralRenderer(field=renderer.field, config=dataclasses.replace(
        config.render, clip_to_scene=False))
    t = unclipped(volume, rays, *bounds).coarse.t
    points = rays.origins.unsqueeze(2) + t.unsqueeze(-1) * rays.directions.unsqueeze(2)
    inside = ((points >= lo) & (points <= hi)).all(dim=-1).float().mean()
    assert inside < 0.5


def test_ray_box_interval_slab_test() -> None:
    origins = torch.tensor([[[-1.0, 0.5, 0.5], [-1.0, 5.0, 0.5], [0.5, 0.5, 0.5]]])
    directions = torch.tensor([[[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]])
    rays = Rays(origins=origins, directions=directions, z_scale=torch.ones(1, 3))
    near, far = ray_box_interval(rays, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.1, 4.0)
    assert torch.allclose(near, torch.tensor([[1.0, 0.1, 0.1]]))   # miss -> [near, far]
    assert torch.allclose(far, torch.tensor([[2.0, 4.0, 0.5]]))    # inside: from near to exit
