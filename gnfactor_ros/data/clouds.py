"""sensor_msgs/PointCloud2 <-> coloured points and voxel grids, without rclpy (sensor_msgs_py
is not available as a wheel).

Two layouts, both little endian, height 1, is_dense (only finite points are written):
- a coloured cloud (camera_ingest -> voxelizer): x, y, z float32 + rgb, the PCL/RViz packed
  colour: a float32 whose bits are 0x00RRGGBB.
- a voxel grid (voxelizer -> policy): one point per OCCUPIED voxel of the (10, N, N, N) grid:
  x, y, z (the voxel's mean point) and r, g, b (its colour channels in [-1, 1]) as float32,
  exactly the grid's values; rgb packed (display only); i, j, k uint16 voxel indices. Empty
  voxels are all zero and the index and occupancy channels follow from i, j, k, so
  `cloud_to_grid` rebuilds the voxelizer's tensor bit for bit, in the model's channel order.
The grid message does not carry N or the bounds: the voxelizer states them once on the latched
scene topic (`scene_text` / `scene_difference`: the grid contract, N, bounds and channel order as
JSON, like /robot_description), and the policy refuses grids until that scene equals its
checkpoint's. As a second line, `cloud_to_grid` checks that every mean point lies in the voxel
i, j, k it claims (else Rejected 'grid_mismatch'). Before that, garbage is refused as garbage
(core.grid_check.check_voxels): NaN/inf
('grid_not_finite'), a colour outside [-1, 1] ('grid_out_of_range'), a point far outside the
scene ('grid_out_of_bounds').
"""

from __future__ import annotations

import json

import numpy as np
import torch

from gnfactor_ros.core.scene import SceneConfig
from gnfactor_ros.core.voxelizer import SparseVoxels
from gnfactor_ros.data.messages import header, TYPESTORE
from gnfactor_ros.core.grid_check import check_voxels
from gnfactor_ros.core.rejection import Rejected

POINT_CLOUD2 = 'sensor_msgs/msg/PointCloud2'
_FIELD = TYPESTORE.types['sensor_msgs/msg/PointField']
_DTYPES = {1: 'i1', 2: 'u1', 3: 'i2', 4: 'u2', 5: 'i4', 6: 'u4', 7: 'f4', 8: 'f8'}
_CODES = {np.dtype(v).str[1:]: k for k, v in _DTYPES.items()}
# Voxel grid layout: name, numpy dtype; offsets follow in order, padded to a 4-byte point step.
GRID_FIELDS = (('x', 'f4'), ('y', 'f4'), ('z', 'f4'), ('r', 'f4'), ('g', 'f4'), ('b', 'f4'),
               ('rgb', 'f4'), ('i', 'u2'), ('j', 'u2'), ('k', 'u2'))
POINT_FIELDS = (('x', 'f4'), ('y', 'f4'), ('z', 'f4'), ('rgb', 'f4'))
# How far (in voxels) a float32 mean point may sit outside its voxel before the bounds count as
# different: a mean of points inside a voxel is inside it up to rounding.
INDEX_TOLERANCE = 1e-3


# What a grid's numbers mean: the SceneConfig fields the voxelizer and the policy must share.
# The keyframe box is not among them: it is the policy's choice among the grid's voxels.
GRID_CONTRACT = ('voxel_size', 'bounds_min', 'bounds_max', 'channel_order')


def scene_text(scene: SceneConfig) -> str:
    """The grid contract of `scene` as the JSON text of the latched scene topic."""
    values = {name: getattr(scene, name) for name in GRID_CONTRACT}
    return json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in values.items()},
                      sort_keys=True)


def scene_difference(text: str, scene: SceneConfig) -> list[str]:
    """What differs between the scene topic's `text` and `scene` ('voxel_size 100 vs 40', the
    topic's value first); [] when they agree. Rejected 'bad_scene' if `text` is not a scene."""
    try:
        found = json.loads(text)
    except ValueError:
        found = None
    if not isinstance(found, dict) or sorted(found) != sorted(GRID_CONTRACT):
        raise Rejected('bad_scene', f'voxel scene {text[:120]!r}: expected a JSON object with '
                       f'exactly the keys {list(GRID_CONTRACT)}')
    ours = json.loads(scene_text(scene))
    return [f'{name} {found[name]} vs {ours[name]}' for name in GRID_CONTRACT
            if found[name] != ours[name]]


def _structured(layout: tuple[tuple[str, str], ...]) -> np.dtype:
    names = [n for n, _ in layout]
    formats = ['<' + f for _, f in layout]
    offsets = np.cumsum([0] + [np.dtype(f).itemsize for f in formats[:-1]]).tolist()
    size = -(-(offsets[-1] + np.dtype(formats[-1]).itemsize) // 4) * 4
    return np.dtype({'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': size})


def _cloud(records: np.ndarray, stamp_ns: int, frame_id: str) -> object:
    dtype = records.dtype
    fields = [_FIELD(name=name, offset=int(dtype.fields[name][1]),
                     datatype=_CODES[dtype.fields[name][0].str[1:]], count=1)
              for name in dtype.names]
    return TYPESTORE.types[POINT_CLOUD2](
        header=header(stamp_ns, frame_id), height=1, width=len(records), fields=fields,
        is_bigendian=False, point_step=dtype.itemsize, row_step=dtype.itemsize * len(records),
        data=np.frombuffer(records.tobytes(), dtype=np.uint8), is_dense=True)


def pack_rgb(colors: np.ndarray) -> np.ndarray:
    """(M, 3) uint8 -> (M,) float32 whose bits are 0x00RRGGBB (PCL / RViz)."""
    c = np.asarray(colors, dtype=np.uint32)
    return ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype('<u4').view('<f4')


def unpack_rgb(packed: np.ndarray) -> np.ndarray:
    """(M,) float32 (or uint32) 0x00RRGGBB -> (M, 3) uint8."""
    bits = np.ascontiguousarray(packed).view('<u4') if packed.dtype.kind == 'f' else packed
    bits = bits.astype(np.uint32)
    return np.stack([(bits >> 16) & 255, (bits >> 8) & 255, bits & 255], axis=1).astype(np.uint8)


def points_to_cloud(points: np.ndarray, colors: np.ndarray, stamp_ns: int,
                    frame_id: str = 'base') -> object:
    """A PointCloud2 of points (M, 3) metres and colors (M, 3) uint8 RGB."""
    pts = np.asarray(points, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3 or np.shape(colors) != pts.shape:
        raise ValueError(f'points {pts.shape}, colors {np.shape(colors)}: expected (M, 3) each')
    if np.asarray(colors).dtype != np.uint8:
        raise ValueError(f'colors dtype {np.asarray(colors).dtype}: expected uint8 RGB')
    records = np.zeros(len(pts), dtype=_structured(POINT_FIELDS))
    records['x'], records['y'], records['z'] = pts.T
    records['rgb'] = pack_rgb(colors)
    return _cloud(records, stamp_ns, frame_id)


def _field_columns(msg: object, wanted: dict[str, tuple[str, ...]]) -> dict[str, np.ndarray]:
    """Columns (P,) of the named fields, any offsets / padding / row_step / endianness."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in wanted if n not in fields]
    if missing:
        raise Rejected('bad_cloud', f'point cloud fields {sorted(fields)} lack {missing}')
    step, count = int(msg.point_step), int(msg.width) * int(msg.height)
    raw = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                        dtype=np.uint8)
    row_step, height, width = int(msg.row_step), int(msg.height), int(msg.width)
    if raw.size != row_step * height or row_step < step * width:
        raise Rejected('size_mismatch', f'point cloud {msg.width}x{msg.height}, point_step '
                       f'{step}, row_step {msg.row_step}: {raw.size} data bytes; expected '
                       'row_step * height bytes and row_step >= point_step * width')
    order = '>' if msg.is_bigendian else '<'
    rows = raw.reshape(int(msg.height), int(msg.row_step))[:, :step * int(msg.width)]
    points = np.ascontiguousarray(rows).reshape(count, step)       # (P, point_step) bytes
    out = {}
    for name, allowed in wanted.items():
        f = fields[name]
        kind = _DTYPES.get(int(f.datatype))
        if kind not in allowed or f.offset + np.dtype(kind).itemsize > step:
            raise Rejected('bad_cloud', f'point cloud field {name!r} datatype {f.datatype} at '
                           f'offset {f.offset} (point_step {step}): expected one of {allowed}')
        size = np.dtype(kind).itemsize
        column = points[:, f.offset:f.offset + size].copy().view(order + kind)[:, 0]
        out[name] = column.astype(kind)
    return out


def cloud_to_points(msg: object) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) float32 and colors (M, 3) uint8 of a cloud with x, y, z and rgb (or rgba);
    non-finite points (clouds that are not is_dense) are dropped."""
    colour = 'rgb' if any(f.name == 'rgb' for f in msg.fields) else 'rgba'
    cols = _field_columns(msg, {'x': ('f4',), 'y': ('f4',), 'z': ('f4',),
                                colour: ('f4', 'u4')})
    points = np.stack([cols['x'], cols['y'], cols['z']], axis=1)   # (P, 3)
    keep = np.isfinite(points).all(axis=1)
    return points[keep], unpack_rgb(cols[colour])[keep]


def _display_rgb(colour: torch.Tensor) -> np.ndarray:
    """(K, 3) colour channels in [-1, 1] -> (K, 3) uint8 for the packed display field."""
    return np.clip(np.rint((colour.numpy() + 1.0) * 127.5), 0, 255).astype(np.uint8)


def grid_to_cloud(grid: torch.Tensor, scene: SceneConfig, stamp_ns: int,
                  frame_id: str = 'base') -> object:
    """The occupied voxels of a (10, N, N, N) voxelizer grid as a PointCloud2 (module doc)."""
    n = scene.voxel_size
    if tuple(grid.shape) != (scene.grid_channels, n, n, n):
        raise ValueError(f'grid shape {tuple(grid.shape)}: expected (10, {n}, {n}, {n})')
    cpu = grid.detach().to('cpu', torch.float32)
    ijk = torch.nonzero(cpu[9] > 0)                                   # (K, 3) row-major order
    return _voxel_cloud(ijk, cpu[:, ijk[:, 0], ijk[:, 1], ijk[:, 2]], scene, stamp_ns, frame_id)


def sparse_to_cloud(voxels: SparseVoxels, scene: SceneConfig, stamp_ns: int,
                    frame_id: str = 'base') -> object:
    """grid_to_cloud of the grid voxels.dense() would give, byte for byte, without building it
    (the voxelizer node's path: Voxelizer.voxelize_sparse)."""
    if voxels.voxel_size != scene.voxel_size or voxels.features.shape[0] != scene.grid_channels:
        raise ValueError(f'sparse voxels of N={voxels.voxel_size} with '
                         f'{voxels.features.shape[0]} channels: expected N={scene.voxel_size} '
                         f'and {scene.grid_channels}')
    features = voxels.features.detach().to('cpu', torch.float32)      # (10, K)
    return _voxel_cloud(voxels.ijk().cpu(), features, scene, stamp_ns, frame_id)


def _voxel_cloud(ijk: torch.Tensor, features: torch.Tensor, scene: SceneConfig, stamp_ns: int,
                 frame_id: str) -> object:
    """ijk (K, 3) row-major order, features (10, K) in the scene's channel order."""
    values = features.T                                               # (K, 10)
    xyz, rgb = ((values[:, :3], values[:, 3:6]) if scene.channel_order == 'peract'
                else (values[:, 3:6], values[:, :3]))
    records = np.zeros(len(ijk), dtype=_structured(GRID_FIELDS))
    for name, column in zip('xyz', xyz.T.numpy()):
        records[name] = column
    for name, column in zip('rgb', rgb.T.numpy()):
        records[name] = column
    records['rgb'] = pack_rgb(_display_rgb(rgb))
    for name, column in zip('ijk', ijk.T.numpy()):
        records[name] = column
    return _cloud(records, stamp_ns, frame_id)


def cloud_to_grid(msg: object, scene: SceneConfig, *,
                  device: str | torch.device = 'cpu') -> torch.Tensor:
    """The dense (10, N, N, N) grid of a grid cloud, equal to the voxelizer's output.

    Raises Rejected 'grid_mismatch' when the cloud's voxels do not fit `scene`, and the
    causes of core.grid_check.check_voxels for garbage values.
    """
    cols = _field_columns(msg, {**{c: ('f4',) for c in 'xyzrgb'},
                                **{c: ('u2',) for c in 'ijk'}})
    n = scene.voxel_size
    ijk = np.stack([cols['i'], cols['j'], cols['k']], axis=1).astype(np.int64)  # (K, 3)
    xyz = np.stack([cols['x'], cols['y'], cols['z']], axis=1)                    # (K, 3)
    if len(ijk) and ijk.max() >= n:
        raise Rejected('grid_mismatch', f'voxel index {ijk.max(axis=0).tolist()} >= N={n}: the '
                       f'grid was made for a larger voxel_size than the model\'s {n}')
    colour = np.stack([cols['r'], cols['g'], cols['b']], axis=1)                 # (K, 3)
    # NaN would slip through the comparisons below (all False): garbage first, by its name.
    check_voxels(xyz, colour, scene, ijk)
    lo, res = np.asarray(scene.bounds_min), np.asarray(scene.resolution)
    where = (xyz - lo) / res                                     # (K, 3) continuous voxel index
    outside = ((where < ijk - INDEX_TOLERANCE) | (where > ijk + 1 + INDEX_TOLERANCE)).any(axis=1)
    if outside.any():
        bad = int(np.argmax(outside))
        raise Rejected('grid_mismatch', f'{int(outside.sum())} of {len(ijk)} voxels do not '
                       f'contain their mean point (first: {xyz[bad].tolist()} at voxel '
                       f'{ijk[bad].tolist()}): the grid was not made with the model\'s scene '
                       f'bounds {scene.bounds_min}..{scene.bounds_max}, N={n}')
    if len(np.unique(ijk @ np.array([n * n, n, 1]))) != len(ijk):
        raise Rejected('grid_mismatch', 'grid cloud lists a voxel twice: expected one point '
                       'per occupied voxel')
    first, second = (xyz, colour) if scene.channel_order == 'peract' else (colour, xyz)
    index = torch.from_numpy(ijk)
    features = torch.cat([torch.from_numpy(first), torch.from_numpy(second),
                          index.to(torch.float32) / n,               # as the voxelizer divides
                          torch.ones((len(ijk), 1))], dim=1)         # (K, 10)
    grid = torch.zeros((10, n, n, n), dtype=torch.float32)
    grid[:, index[:, 0], index[:, 1], index[:, 2]] = features.T
    return grid.to(device)
