"""The whole arm against the table and the cell's fixed obstacles, at joint configurations.

Geometry. Each link is its URDF collision mesh (example-robot-data's xarm7: one STL per link,
read here with numpy) reduced to its convex hull's vertices; the gripper, which the URDF does
not have, is config.collision.gripper's boxes in the flange frame (their 8 corners; a test
checks they contain the simulated gripper's geoms). Pinocchio's forward kinematics places
them. link_base stands on the table and never moves (collision.exempt_links).

Checks. The table is the plane z = table_z: a convex part's lowest point is one of its hull
vertices, so the clearance (lowest vertex z - table_z) is exact, not an approximation, and the
margins are honest distances: margin_m for links and gripper body, finger_margin_m for the
finger envelope (0: fingers may touch the table, as they do grasping a block lying on it). An
obstacle is an axis-aligned box: each part is also covered by spheres (links: bounding
spheres of clusters of the mesh's triangles, which contain every triangle; boxes: a grid of
cells' circumscribed spheres), and a sphere's distance to a box is exact, so the clearance is
conservative by at most a sphere's radius (3 cm; up to 5 cm where a mesh has long triangles).
The planner calls `first_collision` on the path's samples; between two samples (<= 1 cm of TCP
travel, path.max_step_m, checked at each midpoint too) the margin covers the motion.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial import ConvexHull

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.motion.config import BoxConfig, CollisionConfig
from gnfactor_ros.robot_description import resolve_package_uri

# Sphere covers: leaf clusters are split until their sphere is at most this large (m).
_SPHERE_RADIUS_M = 0.03
# Boxes are covered by cells at most this large per side (m).
_BOX_CELL_M = 0.03


@dataclass(frozen=True, eq=False)
class Part:
    """One rigid piece of the arm: hull vertices and covering spheres in its frame's coords."""

    name: str
    frame: int                      # Pinocchio frame id that carries it
    vertices: np.ndarray            # (V, 3)
    centers: np.ndarray             # (K, 3)
    radii: np.ndarray               # (K,)
    margin: float


@dataclass(frozen=True)
class Collision:
    """The first path sample where a part comes closer than its margin, and to what."""

    sample: int                     # index into the checked configurations
    part: str                       # 'link6', 'gripper_body', 'fingers', ...
    against: str                    # 'the table' or the obstacle's name
    clearance_m: float              # < margin (negative: inside)
    margin_m: float
    lowest_z: float                 # the part's lowest point (base frame z)
    deepest: tuple[str, str, float, int]    # (part, against, clearance m, sample): the worst


def read_binary_stl(path: Path) -> np.ndarray:
    """The triangles (T, 3, 3) of a binary STL file, metres as stored."""
    data = path.read_bytes()
    count = int(np.frombuffer(data[80:84], '<u4')[0]) if len(data) >= 84 else -1
    if count <= 0 or len(data) != 84 + 50 * count:
        raise ConfigError(f'{path}: not a binary STL ({len(data)} bytes, header says '
                          f'{count} triangles): expected 84 + 50 * triangles bytes')
    record = np.dtype([('normal', '<f4', 3), ('v', '<f4', (3, 3)), ('attr', '<u2')])
    return np.frombuffer(data[84:], dtype=record)['v'].astype(np.float64)   # (T, 3, 3)


def _origin(element: ElementTree.Element | None) -> pin.SE3:
    if element is None:
        return pin.SE3.Identity()
    xyz = [float(v) for v in element.get('xyz', '0 0 0').split()]
    rpy = [float(v) for v in element.get('rpy', '0 0 0').split()]
    return pin.SE3(pin.rpy.rpyToMatrix(np.array(rpy)), np.array(xyz))


@lru_cache(maxsize=None)
def link_meshes(urdf: Path) -> dict[str, np.ndarray]:
    """link name -> its collision triangles (T, 3, 3) in the link frame, from the URDF."""
    meshes: dict[str, list[np.ndarray]] = {}
    for link in ElementTree.parse(urdf).getroot().iter('link'):
        for collision in link.findall('collision'):
            mesh = collision.find('geometry/mesh')
            if mesh is None:
                raise ConfigError(f'{urdf.name} link {link.get("name")}: only mesh collision '
                                  'geometry is supported')
            scale = np.array([float(v) for v in mesh.get('scale', '1 1 1').split()])
            origin = _origin(collision.find('origin'))
            triangles = read_binary_stl(resolve_package_uri(mesh.get('filename'))) * scale
            triangles = triangles @ origin.rotation.T + origin.translation
            meshes.setdefault(link.get('name'), []).append(triangles)
    return {name: np.concatenate(parts) for name, parts in meshes.items()}


def _cover_triangles(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (K, 3), (K,) whose union contains every triangle (T, 3, 3)."""
    centers, radii = [], []
    stack = [triangles]
    while stack:
        group = stack.pop()
        points = group.reshape(-1, 3)
        center = 0.5 * (points.min(axis=0) + points.max(axis=0))
        radius = float(np.linalg.norm(points - center, axis=1).max())
        if radius <= _SPHERE_RADIUS_M or len(group) == 1:
            centers.append(center)            # holds all 3 vertices: the whole triangle
            radii.append(radius)
            continue
        centroids = group.mean(axis=1)                                    # (T, 3)
        axis = int(np.argmax(np.ptp(centroids, axis=0)))
        order = np.argsort(centroids[:, axis], kind='stable')
        half = len(order) // 2
        stack += [group[order[:half]], group[order[half:]]]
    return np.array(centers), np.array(radii)


def _box_part(box: BoxConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corners (8, 3) and covering spheres of an axis-aligned box."""
    lo, hi = np.array(box.box_min), np.array(box.box_max)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    cells = np.maximum(1, np.ceil((hi - lo) / _BOX_CELL_M)).astype(int)   # (3,)
    size = (hi - lo) / cells
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in cells], indexing='ij'), -1)
    centers = lo + (grid.reshape(-1, 3) + 0.5) * size
    return corners, centers, np.full(len(centers), 0.5 * float(np.linalg.norm(size)))


def _sphere_box_distance(centers: np.ndarray, radii: np.ndarray,
                         box: BoxConfig) -> np.ndarray:
    """Signed distance of spheres (..., 3), (...,) to a box (negative: overlapping)."""
    lo, hi = np.array(box.box_min), np.array(box.box_max)
    outside = np.maximum(np.maximum(lo - centers, centers - hi), 0.0)
    inside = np.minimum(centers - lo, hi - centers).min(axis=-1)         # depth when inside
    distance = np.where((outside > 0).any(axis=-1), np.linalg.norm(outside, axis=-1),
                        -inside)
    return distance - radii


class ArmCollisionModel:
    """The parts of an XArm7Model's arm and gripper, checked against table and obstacles."""

    def __init__(self, model: pin.Model, urdf: Path, flange_frame: str,
                 config: CollisionConfig) -> None:
        self.model = model
        self.data = model.createData()
        self.config = config
        meshes = link_meshes(Path(urdf))
        unknown = sorted(set(config.exempt_links) - set(meshes))
        if unknown:
            raise ConfigError(f'collision.exempt_links {unknown}: not links with collision '
                              f'geometry in {Path(urdf).name} (expected some of '
                              f'{sorted(meshes)})')
        parts = []
        for name, triangles in meshes.items():
            if name in config.exempt_links:
                continue
            if not model.existFrame(name):
                raise ConfigError(f'{Path(urdf).name}: collision link {name!r} has no frame')
            points = triangles.reshape(-1, 3)
            hull = points[ConvexHull(points).vertices]
            centers, radii = _cover_triangles(triangles)
            parts.append(Part(name, model.getFrameId(name), hull, centers, radii,
                              config.margin_m))
        flange = model.getFrameId(flange_frame)
        for box in config.gripper:
            corners, centers, radii = _box_part(box)
            margin = config.finger_margin_m if box.name == config.fingers else config.margin_m
            parts.append(Part(box.name, flange, corners, centers, radii, margin))
        self.parts = tuple(parts)

    def placements(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (S, P, 3, 3) and translations (S, P, 3) of every part at joints (S, 7)."""
        rotations = np.empty((len(qs), len(self.parts), 3, 3))
        translations = np.empty((len(qs), len(self.parts), 3))
        for i, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            for j, part in enumerate(self.parts):
                placement = pin.updateFramePlacement(self.model, self.data, part.frame)
                rotations[i, j], translations[i, j] = placement.rotation, placement.translation
        return rotations, translations

    def clearances(self, qs: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The lowest point z (S, P) of every part at joints qs (S, 7), and 'the table' and
        each obstacle's name -> the parts' clearances (S, P) from it, metres."""
        rotations, translations = self.placements(np.atleast_2d(qs))
        lowest = np.empty(translations.shape[:2])                          # (S, P)
        for j, part in enumerate(self.parts):
            # z of every vertex: row 2 of R times the vertex, plus the translation's z.
            z = rotations[:, j, 2, :] @ part.vertices.T + translations[:, j, 2:3]  # (S, V)
            lowest[:, j] = z.min(axis=1)
        out = {'the table': lowest - self.config.table_z}
        for box in self.config.obstacles:
            distance = np.empty_like(lowest)
            for j, part in enumerate(self.parts):
                centers = (np.einsum('sab,kb->ska', rotations[:, j], part.centers)
                           + translations[:, j, None])                      # (S, K, 3)
                distance[:, j] = _sphere_box_distance(centers, part.radii, box).min(axis=1)
            out[box.name] = distance
        return lowest, out

    def first_collision(self, qs: np.ndarray) -> Collision | None:
        """The first configuration of qs (S, 7) where a part is closer than its margin (and
        the deepest violation anywhere), or None when every part keeps its margin."""
        lowest, clearances = self.clearances(qs)
        margins = np.array([p.margin for p in self.parts])                  # (P,)
        first: Collision | None = None
        deepest = ('', '', np.inf, -1)
        for against, clearance in clearances.items():
            excess = clearance - margins                                    # (S, P)
            if not (excess < -1e-12).any():
                continue
            sample = int(np.flatnonzero((excess < -1e-12).any(axis=1))[0])
            j = int(np.argmin(excess[sample]))
            worst_sample, worst_j = np.unravel_index(int(np.argmin(excess)), excess.shape)
            if clearance[worst_sample, worst_j] < deepest[2]:
                deepest = (self.parts[worst_j].name, against,
                           float(clearance[worst_sample, worst_j]), int(worst_sample))
            if first is None or sample < first.sample:
                first = Collision(sample, self.parts[j].name, against,
                                  float(clearance[sample, j]), float(margins[j]),
                                  float(lowest[sample, j]), deepest)
        return None if first is None else dataclasses.replace(first, deepest=deepest)

    @staticmethod
    def _gap(clearance: float, against: str) -> str:
        return (f'{-clearance * 1e3:.0f} mm into {against}' if clearance < 0
                else f'only {clearance * 1e3:.0f} mm from {against}')

    def describe(self, found: Collision, count: int, fraction: float,
                 offset: int = 0) -> str:
        """The refusal message: the part, what it hits, where along the path (sample indices
        shifted by `offset` when the checked configurations were a tail of the path)."""
        where = (f' (its lowest point at z = {found.lowest_z:.3f} m, the table top at '
                 f'{self.config.table_z:g} m)' if found.against == 'the table'
                 else f' (obstacle box {found.against!r})')
        part, against, clearance, sample = found.deepest
        return (f'{found.part} would come {self._gap(found.clearance_m, found.against)}{where}'
                f', margin {found.margin_m * 1e3:.0f} mm, first at path sample '
                f'{found.sample + offset} of {count} ({fraction:.0%} of the path); deepest: '
                f'{part} {self._gap(clearance, against)} at sample {sample + offset}')


def path_configurations(knots: np.ndarray, spline: object) -> tuple[np.ndarray, np.ndarray]:
    """Path parameters (N,) and joints (N, 7): every knot and the midpoint after each."""
    mids = 0.5 * (knots[:-1] + knots[1:])
    s = np.sort(np.concatenate([knots, mids]))
    return s, spline(s)
