"""The simulated cell's MuJoCo model: the xArm7 from its URDF, a parallel gripper, table, cameras.

The arm is example-robot-data's xarm7.urdf, the file the motion core's Pinocchio model loads;
only its package:// mesh URIs are resolved to files (robot_description.resolve_package_uri).
The arm stands upright on the table, as on the paper's real cell: the MuJoCo world frame is the
robot base frame (the URDF root), the table top is the plane z = 0 and gravity points along -z.

The gripper is two fingers on slide joints along the flange's y axis, driven by force-limited
position servos; blocks are held by friction alone (elliptic cones, no welding). Its TCP is a
site at the motion config's tcp_offset (config/xarm7.yaml), midway between the finger pads.
Every geom belongs to a described object ('table', 'robot arm', 'gripper', task objects) for the
per-pixel segmentation; objects get ids 1, 2, ... in the order they are added (0 = nothing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gnfactor_ros.robot_description import resolve_package_uri, xarm7_urdf_path
from gnfactor_ros.sim.cameras import CameraRig
from gnfactor_ros.sim.config import SimConfig
from gnfactor_ros.sim.gl import mujoco

ARM_JOINTS = tuple(f'joint{i}' for i in range(1, 8))
FINGER_JOINTS = ('left_finger_joint', 'right_finger_joint')
TCP_SITE = 'tcp'
FLANGE_BODY = 'link_eef'
# Collision filtering: arm and gripper (2) touch the world and objects (1) but not each other.
ARM_CONTYPE, ARM_CONAFFINITY = 2, 1
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 3
_GEOM = mujoco.mjtGeom
ARM_RGBA = (0.92, 0.92, 0.9, 1.0)
GRIPPER_RGBA = (0.25, 0.25, 0.28, 1.0)
TABLE_RGBA = (0.62, 0.48, 0.34, 1.0)


@dataclass(frozen=True)
class CompiledScene:
    """A compiled cell: the model plus the index tables the simulator and renderer need."""

    model: mujoco.MjModel
    object_of_geom: np.ndarray          # (ngeom,) int32: object id of each geom, 0 = none
    descriptions: dict[int, str]        # object id -> description ('red block', 'table', ...)
    object_ids: dict[str, int]          # object key -> id
    arm_qpos: np.ndarray                # (7,) qpos addresses of joint1..joint7
    arm_dof: np.ndarray                 # (7,) dof addresses
    finger_qpos: np.ndarray             # (2,)
    finger_dof: np.ndarray              # (2,)
    finger_actuators: np.ndarray        # (2,) actuator ids
    tcp_site: int


def _arm_spec() -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(xarm7_urdf_path()))
    for mesh in spec.meshes:
        mesh.file = str(resolve_package_uri(mesh.file))
    # The URDF importer fuses bodies without joints into their parents; the task objects placed
    # at reset (cabinet, buttons, targets) must stay bodies whose pose can be set.
    spec.compiler.fusestatic = False
    # ... and drops geoms that collide with nothing: the visual-only targets and floor stay.
    spec.compiler.discardvisual = False
    return spec


class SceneBuilder:
    """Builds one cell model: the fixed cell first, then the task's objects, then compile()."""

    def __init__(self, config: SimConfig, rig: CameraRig,
                 tcp_offset: tuple[float, float, float]) -> None:
        self.config = config
        self.spec = _arm_spec()
        self._objects: dict[str, str] = {}
        self._geom_object: dict[str, str] = {}
        self._options()
        self._arm()
        self._gripper(np.asarray(tcp_offset, dtype=np.float64))
        self._table()
        self._cameras(rig)

    # -- objects -------------------------------------------------------------------------------
    def add_object(self, key: str, description: str) -> str:
        """Register an object for segmentation; its geoms are added with `geom`."""
        if key in self._objects:
            raise ValueError(f'object key {key!r} added twice')
        self._objects[key] = description
        return key

    def geom(self, body: mujoco.MjsBody, key: str, part: str, *, collide: bool = True,
             arm: bool = False, **attributes: object) -> mujoco.MjsGeom:
        """Add a geom named '<key>/<part>' belonging to object `key`."""
        if key not in self._objects:
            raise ValueError(f'geom {part!r} of unknown object {key!r}: call add_object first')
        name = f'{key}/{part}'
        geom = body.add_geom(name=name, **attributes)
        if not collide:
            geom.contype, geom.conaffinity = 0, 0
        elif arm:
            geom.contype, geom.conaffinity = ARM_CONTYPE, ARM_CONAFFINITY
        else:
            geom.contype, geom.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
        self._geom_object[name] = key
        return geom

    def exclude(self, body1: str, body2: str) -> None:
        """No contacts between two bodies (a joint's parts that touch by construction)."""
        self.spec.add_exclude(bodyname1=body1, bodyname2=body2)

    @property
    def world(self) -> mujoco.MjsBody:
        return self.spec.worldbody

    # -- the fixed cell ------------------------------------------------------------------------
    def _options(self) -> None:
        physics = self.config.physics
        option = self.spec.option
        option.timestep = physics.timestep_s
        option.gravity = list(physics.gravity)
        option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
        option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        option.impratio = physics.impratio
        visual = self.spec.visual
        visual.quality.shadowsize = 0          # shadows cost ~35x the render time on CPU
        visual.quality.offsamples = 0          # no multisampling: half the RGB time on CPU
        visual.global_.offwidth, visual.global_.offheight = 640, 480
        self.spec.stat.extent = 2.0
        visual.map.znear, visual.map.zfar = 0.005, 5.0   # x extent: 1 cm .. 10 m
        visual.headlight.ambient = [0.35, 0.35, 0.35]
        visual.headlight.diffuse = [0.45, 0.45, 0.45]
        self.world.add_light(name='overhead', pos=[0.4, 0.0, 1.5], dir=[0.0, 0.0, -1.0],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, castshadow=False,
                             diffuse=[0.5, 0.5, 0.5])

    def _arm(self) -> None:
        # The arm is driven kinematically (the simulator writes its joint positions and
        # velocities every step, as a stiff industrial position controller would hold them):
        # no gravity on its links, no joint friction, and a large armature so contact reactions
        # cannot deflect it within a step. Only the gripper's fingers are dynamic.
        self.add_object('arm', 'robot arm')
        for body in self.spec.bodies:
            if body.name != 'world':
                body.gravcomp = 1.0
        for joint in self.spec.joints:
            joint.damping, joint.frictionloss, joint.armature = [0.0, 0.0, 0.0], 0.0, 5.0
        for index, geom in enumerate(self.spec.geoms):
            geom.name = f'arm/link{index}'
            geom.rgba = list(ARM_RGBA)
            geom.contype, geom.conaffinity = ARM_CONTYPE, ARM_CONAFFINITY
            self._geom_object[geom.name] = 'arm'

    def _gripper(self, tcp: np.ndarray) -> None:
        g = self.config.gripper
        flange = self.spec.body(FLANGE_BODY)
        self.add_object('gripper', 'gripper')
        # Body of the gripper: an adaptor cylinder and a palm box, ending 4.2 cm before the TCP.
        palm_end = tcp[2] - 0.042
        self.geom(flange, 'gripper', 'adaptor', arm=True, type=_GEOM.mjGEOM_CYLINDER,
                  size=[0.04, 0.02, 0], pos=[0, 0, 0.02], rgba=list(GRIPPER_RGBA))
        half = (palm_end - 0.04) / 2.0
        self.geom(flange, 'gripper', 'palm', arm=True, type=_GEOM.mjGEOM_BOX,
                  size=[0.025, 0.058, half], pos=[0, 0, 0.04 + half], rgba=list(GRIPPER_RGBA))
        self.spec.body(FLANGE_BODY).add_site(name=TCP_SITE, pos=list(tcp), size=[0.004, 0, 0],
                                             group=5)
        # Fingers: 6 cm long, from the palm to 1.8 cm beyond the TCP; pads face each other.
        finger_half = np.array([0.011, 0.006, (tcp[2] + 0.018 - palm_end) / 2.0])
        centre_z = palm_end + finger_half[2]
        for side, name in ((1.0, FINGER_JOINTS[0]), (-1.0, FINGER_JOINTS[1])):
            body = flange.add_body(name=name.replace('_joint', ''), pos=[tcp[0], tcp[1], 0.0],
                                   gravcomp=1.0)
            body.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, side, 0],
                           range=[0.0, g.finger_travel_m], damping=[4.0, 0, 0], armature=0.01)
            self.geom(body, 'gripper', f'{name}_pad', arm=True, type=_GEOM.mjGEOM_BOX,
                      size=list(finger_half), pos=[0, side * finger_half[1], centre_z],
                      rgba=[0.15, 0.15, 0.15, 1], friction=[g.pad_friction, 0.02, 0.0001],
                      condim=4, mass=0.04)
            actuator = self.spec.add_actuator(name=name.replace('_joint', ''), target=name,
                                              trntype=mujoco.mjtTrn.mjTRN_JOINT)
            actuator.set_to_position(kp=3000.0, kv=25.0)
            actuator.ctrlrange = [0.0, g.finger_travel_m]
            actuator.ctrllimited = True
            actuator.forcelimited = True
            actuator.forcerange = [-g.finger_force_n, g.finger_force_n]

    def _table(self) -> None:
        t = self.config.table
        self.add_object('table', 'table')
        self.geom(self.world, 'table', 'top', type=_GEOM.mjGEOM_BOX,
                  size=[t.half_size_xy[0], t.half_size_xy[1], t.thickness / 2.0],
                  pos=[t.centre_xy[0], t.centre_xy[1], t.top_z - t.thickness / 2.0],
                  rgba=list(TABLE_RGBA), friction=[0.6, 0.005, 0.0001])
        self.add_object('floor', 'floor')
        self.geom(self.world, 'floor', 'plane', collide=False, type=_GEOM.mjGEOM_PLANE,
                  size=[3.0, 3.0, 0.1], pos=[0.0, 0.0, t.top_z - 0.75],
                  rgba=[0.35, 0.36, 0.38, 1.0])

    def _cameras(self, rig: CameraRig) -> None:
        for camera in rig.cameras:
            # MuJoCo cameras look along -z with y up: the optical frame with y and z flipped.
            rotation = camera.camera_to_base[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # (3, 3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rotation.reshape(-1))
            self.world.add_camera(name=camera.name, pos=list(camera.position), quat=list(quat),
                                  fovy=camera.fovy_deg)

    # -- compile -------------------------------------------------------------------------------
    def compile(self) -> CompiledScene:
        model = self.spec.compile()
        ids = {key: index + 1 for index, key in enumerate(self._objects)}
        object_of_geom = np.zeros(model.ngeom, dtype=np.int32)
        for geom_id in range(model.ngeom):
            key = self._geom_object.get(model.geom(geom_id).name)
            object_of_geom[geom_id] = ids[key] if key else 0
        joint = lambda name: model.joint(name)  # noqa: E731
        return CompiledScene(
            model=model, object_of_geom=object_of_geom,
            descriptions={ids[k]: d for k, d in self._objects.items()}, object_ids=ids,
            arm_qpos=np.array([joint(n).qposadr[0] for n in ARM_JOINTS]),
            arm_dof=np.array([joint(n).dofadr[0] for n in ARM_JOINTS]),
            finger_qpos=np.array([joint(n).qposadr[0] for n in FINGER_JOINTS]),
            finger_dof=np.array([joint(n).dofadr[0] for n in FINGER_JOINTS]),
            finger_actuators=np.array([model.actuator(n.replace('_joint', '')).id
                                       for n in FINGER_JOINTS]),
            tcp_site=model.site(TCP_SITE).id)
