"""Camera rays in the robot base frame and random ray batches from a target view.

Cameras use the OpenCV optical convention (z forward, x right, y down) with intrinsics K (3, 3)
and a camera_to_base pose (4, 4). Pixel coordinates follow the OpenCV / ROS camera_info
convention used across the project (core/camera.py deprojects with it, the synthetic renderer
renders with it): integer (u, v) = (column, row) coordinates are pixel CENTRES, so a centred
camera of width W has c_x = (W - 1) / 2. `sample_ray_batch` shoots every ray through a pixel
centre; pixel_offset=0.5 serves intrinsics whose pixel centres sit at +0.5 (c_x = W / 2)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch.nn import functional as F


@dataclass(frozen=True)
class Rays:
    """Rays r(t) = origin + t direction, t in metres along the unit direction."""

    origins: torch.Tensor      # (B, R, 3) base frame
    directions: torch.Tensor   # (B, R, 3) base frame, unit length
    z_scale: torch.Tensor      # (B, R) camera-frame z of the unit direction: z-depth = t z_scale


@dataclass(frozen=True)
class RayBatch:
    """Rays through random pixels of a target view and what the view shows there."""

    rays: Rays
    rgb: torch.Tensor                  # (B, R, 3) in [0, 1]
    feature: torch.Tensor | None       # (B, R, F) teacher feature at the pixel centre
    depth: torch.Tensor | None         # (B, R) t along the ray (metres); 0 where depth is invalid
    pixels: torch.Tensor               # (B, R, 2) long (column u, row v) pixel indices


def _check_cameras(intrinsics: torch.Tensor, camera_to_base: torch.Tensor) -> int:
    if intrinsics.dim() != 3 or intrinsics.shape[1:] != (3, 3):
        raise ValueError(f'intrinsics shape {tuple(intrinsics.shape)}: expected (B, 3, 3)')
    if camera_to_base.shape != (intrinsics.shape[0], 4, 4):
        raise ValueError(f'camera_to_base shape {tuple(camera_to_base.shape)}: expected '
                         f'({intrinsics.shape[0]}, 4, 4)')
    return intrinsics.shape[0]


def camera_rays(intrinsics: torch.Tensor, camera_to_base: torch.Tensor,
                pixels: torch.Tensor) -> Rays:
    """Build rays through continuous pixel coordinates (B, R, 2) = (u, v) of cameras K (B, 3, 3).

    The camera-frame direction is K^-1 (u, v, 1) normalized; z_scale is its z component, so a
    sensor z-depth d is the ray distance t = d / z_scale. Returns origins and directions
    (B, R, 3) in the base frame and z_scale (B, R).
    """
    batch = _check_cameras(intrinsics, camera_to_base)
    if pixels.dim() != 3 or pixels.shape[0] != batch or pixels.shape[2] != 2:
        raise ValueError(f'pixels shape {tuple(pixels.shape)}: expected ({batch}, R, 2) (u, v)')
    dtype = camera_to_base.dtype if camera_to_base.is_floating_point() else torch.float32
    k = intrinsics.to(dtype)
    pose = camera_to_base.to(dtype)
    uv1 = torch.cat([pixels.to(dtype), torch.ones_like(pixels[..., :1], dtype=dtype)], -1)
    # Solving K d = (u, v, 1) rather than inverting K keeps skewed intrinsics exact.
    d_cam = torch.linalg.solve(k, uv1.transpose(1, 2)).transpose(1, 2)   # (B, R, 3)
    d_cam = F.normalize(d_cam, dim=-1)                                    # (B, R, 3)
    directions = d_cam @ pose[:, :3, :3].transpose(1, 2)                  # (B, R, 3)
    origins = pose[:, None, :3, 3].expand_as(directions)                  # (B, R, 3)
    return Rays(origins=origins, directions=directions, z_scale=d_cam[..., 2])


def _random_pixels(batch: int, height: int, width: int, num: int, device: torch.device,
                   generator: torch.Generator | None) -> torch.Tensor:
    """Draw flat pixel indices without replacement per batch element: (B, num) long."""
    gen_device = generator.device if generator is not None else device
    keys = torch.rand(batch, height * width, generator=generator, device=gen_device)
    # The num smallest of i.i.d. uniform keys are a uniform random subset without replacement.
    return torch.topk(keys, num, dim=1, largest=False).indices.to(device)   # (B, num)


def sample_ray_batch(images: torch.Tensor, intrinsics: torch.Tensor,
                     camera_to_base: torch.Tensor, num_rays: int, *,
                     features: torch.Tensor | None = None, depth: torch.Tensor | None = None,
                     generator: torch.Generator | None = None,
                     pixel_offset: float = 0.0) -> RayBatch:
    """Pick num_rays random pixels per view of images (B, H, W, 3) and build their rays.

    Pixel (u, v)'s ray goes through the continuous coordinate (u, v) + pixel_offset (module
    docstring: 0.0 for OpenCV / ROS intrinsics, 0.5 when K puts pixel centres at +0.5).

    features (B, h, w, F) is a teacher feature map covering the image at strides (H / h, W / w);
    it is read bilinearly at each pixel centre: pixel u's centre u + 0.5 is feature coordinate
    (u + 0.5) / stride - 0.5 (align_corners=False, so the normalized grid coordinate is simply
    2 (u + 0.5) / W - 1), clamped to the border feature. depth (B, H, W) is a metric z-depth map;
    the batch carries t = depth / z_scale, with 0 where the sensor depth is not positive or not
    finite. Returns a RayBatch: rgb (B, R, 3), feature (B, R, F), depth (B, R), pixels (B, R, 2).
    """
    batch = _check_cameras(intrinsics, camera_to_base)
    if images.dim() != 4 or images.shape[0] != batch or images.shape[3] != 3:
        raise ValueError(f'images shape {tuple(images.shape)}: expected ({batch}, H, W, 3)')
    _, height, width, _ = images.shape
    if not 0 < num_rays <= height * width:
        raise ValueError(f'num_rays={num_rays}: expected 1..{height * width} (H x W pixels)')
    flat = _random_pixels(batch, height, width, num_rays, images.device, generator)  # (B, R)
    u, v = flat % width, flat // width                                              # (B, R)
    pixels = torch.stack([u, v], dim=-1)                                            # (B, R, 2)
    centres = pixels.to(intrinsics.dtype if intrinsics.is_floating_point() else torch.float32)
    rays = camera_rays(intrinsics, camera_to_base, centres + pixel_offset)
    rgb = torch.gather(images.reshape(batch, height * width, 3), 1,
                       flat.unsqueeze(-1).expand(-1, -1, 3))                        # (B, R, 3)

    sampled_feature = None
    if features is not None:
        if features.dim() != 4 or features.shape[0] != batch:
            raise ValueError(f'features shape {tuple(features.shape)}: expected '
                             f'({batch}, h, w, F)')
        grid = torch.stack([2.0 * (u + 0.5) / width - 1.0,
                            2.0 * (v + 0.5) / height - 1.0], dim=-1)               # (B, R, 2)
        fmap = features.permute(0, 3, 1, 2)                                         # (B, F, h, w)
        out = F.grid_sample(fmap, grid.unsqueeze(1).to(fmap.dtype), mode='bilinear',
                            padding_mode='border', align_corners=False)            # (B, F, 1, R)
        sampled_feature = out[:, :, 0].transpose(1, 2)                              # (B, R, F)

    ray_depth = None
    if depth is not None:
        if depth.shape != (batch, height, width):
            raise ValueError(f'depth shape {tuple(depth.shape)}: expected ({batch}, {height}, '
                             f'{width}) z-depth in metres')
        z = torch.gather(depth.reshape(batch, -1), 1, flat).to(rays.z_scale.dtype)  # (B, R)
        valid = torch.isfinite(z) & (z > 0)
        ray_depth = torch.where(valid, z / rays.z_scale, torch.zeros_like(z))      # (B, R)
    return RayBatch(rays=rays, rgb=rgb, feature=sampled_feature, depth=ray_depth, pixels=pixels)
