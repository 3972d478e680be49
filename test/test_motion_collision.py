"""The whole arm stays out of the table and the fixed obstacles: every link and the gripper at
every path sample, refused as arm_collision naming the part and the sample."""

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from gnfactor_ros.core.scene import ConfigError
from gnfactor_ros.motion.collision import read_binary_stl
from gnfactor_ros.motion.config import (BoxConfig, load_motion_config,
                                        motion_config_from_dict)
from gnfactor_ros.motion.plan import Refusal
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose

DOWN = np.array([1.0, 0.0, 0.0, 0.0])          # (x, y, z, w): TCP pointing down, as at home


def with_collision(planner, **changes):
    config = planner.config
    return LinearMotionPlanner(dataclasses.replace(
        config, collision=dataclasses.replace(config.collision, **changes)))


def lowest(planner, q):
    low, _ = planner.collision.clearances(np.asarray(q)[None])
    return dict(zip((p.name for p in planner.collision.parts), low[0]))


def test_every_link_and_the_gripper_are_modelled(planner):
    names = [p.name for p in planner.collision.parts]
    assert names == [f'link{i}' for i in range(1, 8)] + ['gripper_body', 'fingers']
    at_home = lowest(planner, planner.model.home)
    assert all(z > 0.05 for z in at_home.values()), at_home
    # The hull is exact against the plane: the TCP 0.172 m below the flange at home, the
    # finger envelope ends 18 mm beyond it.
    tcp_z = planner.model.fk(planner.model.home).position[2]
    assert at_home['fingers'] == pytest.approx(tcp_z - 0.018, abs=1e-9)


def test_the_issues_keyframe_gripper_up_at_table_height_is_refused(planner):
    # Today's fault: a keyframe at z = 0.03 m with the TCP pointing UP was executed and the
    # flange ended 0.14 m under the table top.
    up = Pose(np.array([0.4, 0.0, 0.03]), pin.rpy.rpyToMatrix(np.array([0.0, 0.0, np.pi / 2])))
    path = planner.sampler.sample(planner.model.home, up)
    assert path.ok, path.message                         # only the collision check stops it
    end = lowest(planner, path.spline.values[-1])
    assert end['gripper_body'] == pytest.approx(-0.142, abs=0.005)     # the flange's depth
    result = planner.plan(planner.model.home, up.position, up.quaternion, True)
    assert not result.ok and result.refusal is Refusal.ARM_COLLISION, result.message
    message = result.message
    assert 'link6 would come' in message and 'the table' in message, message
    assert 'first at path sample' in message and '% of the path' in message, message
    assert 'mm into the table at sample' in message, message               # the deepest


def test_the_fingers_may_touch_the_table_but_not_enter_it(planner):
    home = planner.model.home
    # TCP at the workspace floor pointing down: fingertips 2 mm above the table: planned.
    assert planner.plan(home, [0.4, 0.0, 0.02], DOWN, True).ok
    # Tilted 60 deg about the fingers' opening direction at the same height: the finger
    # envelope's edge goes under the table: refused, naming the fingers.
    tilt = Pose(np.array([0.4, 0.0, 0.03]), planner.model.fk(home).rotation
                @ pin.rpy.rpyToMatrix(np.array([np.radians(60), 0.0, 0.0])))
    result = planner.plan(home, tilt.position, tilt.quaternion, True)
    assert not result.ok and result.refusal is Refusal.ARM_COLLISION, result.message
    assert result.message.startswith('fingers would come'), result.message
    # With the fingers held to the body's 1 cm margin the plain grasp pose is refused too.
    strict = with_collision(planner, finger_margin_m=0.01)
    result = strict.plan(home, [0.4, 0.0, 0.02], DOWN, True)
    assert result.refusal is Refusal.ARM_COLLISION and 'fingers' in result.message


def test_a_start_touching_the_table_may_move_away_from_it(planner):
    home = planner.model.home
    touching = planner.ik.solve(Pose(np.array([0.4, 0.0, 0.016]),
                                     planner.model.fk(home).rotation), home).q
    assert lowest(planner, touching)['fingers'] < 0           # 2 mm in: the start itself
    assert planner.plan(touching, [0.4, 0.0, 0.2], DOWN, True).ok       # up: planned
    config = planner.config
    low_box = LinearMotionPlanner(dataclasses.replace(config, workspace=dataclasses.replace(
        config.workspace, box_min=(0.15, -0.45, 0.0))))        # only the collision check left
    deeper = low_box.plan(touching, [0.45, 0.0, 0.016], DOWN, True)    # along it: refused
    assert deeper.refusal is Refusal.ARM_COLLISION, deeper.message
    assert 'fingers would come' in deeper.message and 'sample 1 of' in deeper.message


def test_a_fixed_obstacle_named_in_the_config_is_avoided_by_refusal(planner):
    home = planner.model.home
    target = [0.4, 0.25, 0.25]
    assert planner.plan(home, target, DOWN, True).ok
    post = BoxConfig('camera_post', (0.38, 0.08, 0.0), (0.46, 0.14, 0.6))    # on the way
    result = with_collision(planner, obstacles=(post,)).plan(home, target, DOWN, True)
    assert result.refusal is Refusal.ARM_COLLISION, result.message
    assert "obstacle box 'camera_post'" in result.message, result.message
    aside = BoxConfig('camera_post', (0.6, -0.4, 0.0), (0.7, -0.3, 0.6))
    assert with_collision(planner, obstacles=(aside,)).plan(home, target, DOWN, True).ok


def test_bad_collision_config_is_refused_by_name(tmp_path):
    base = {'workspace': {'box_min': [0.15, -0.45, 0.02], 'box_max': [0.7, 0.45, 0.7]}}
    for section, words in (
            ({'obstacles': [{'name': 'post', 'box_min': [0, 0, 0], 'box_max': [0, 1, 1]}]},
             'min < max'),
            ({'obstacles': [{'name': 'post', 'min': [0, 0, 0]}]},
             r"collision.obstacles\[0\]: unknown key\(s\) \['min'\], missing \['box_max', "),
            ({'obstacles': {'name': 'post'}}, 'expected a list'),
            ({'margin_m': float('nan')}, 'finite'),
            ({'fingers': 'claws'}, "fingers='claws'")):
        with pytest.raises(ConfigError, match=words):
            motion_config_from_dict({**base, 'collision': section})
    config = load_motion_config()
    typo = dataclasses.replace(config.collision, exempt_links=('link_bse',))
    with pytest.raises(ConfigError, match='exempt_links'):
        LinearMotionPlanner(dataclasses.replace(config, collision=typo))
    junk = tmp_path / 'junk.stl'
    junk.write_bytes(b'solid ascii\n')
    with pytest.raises(ConfigError, match='junk.stl: not a binary STL'):
        read_binary_stl(junk)


def test_the_gripper_boxes_contain_the_simulated_gripper_at_any_opening(planner):
    from gnfactor_ros.sim.cameras import load_camera_rig
    from gnfactor_ros.sim.config import load_sim_config
    from gnfactor_ros.sim.gl import mujoco
    from gnfactor_ros.sim.scene import FINGER_JOINTS, FLANGE_BODY, SceneBuilder
    sim = load_sim_config()
    config = planner.config
    scene = SceneBuilder(sim, load_camera_rig(), config.robot.tcp_offset_xyz).compile()
    model = scene.model
    data = mujoco.MjData(model)
    boxes = {b.name: b for b in config.collision.gripper}
    flange = model.body(FLANGE_BODY).id
    for opening in (0.0, sim.gripper.finger_travel_m):
        data.qpos[:] = 0.0
        for name in FINGER_JOINTS:
            data.qpos[model.joint(name).qposadr[0]] = opening
        mujoco.mj_kinematics(model, data)
        to_flange = data.xmat[flange].reshape(3, 3).T
        checked = 0
        for g in range(model.ngeom):
            name = model.geom(g).name
            if not name.startswith('gripper/'):
                continue
            size = model.geom_size[g]
            half = (size if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                    else np.array([size[0], size[0], size[1]]))               # cylinder
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
            world = (data.geom_xmat[g].reshape(3, 3) @ (corners * half).T).T + data.geom_xpos[g]
            local = (world - data.xpos[flange]) @ to_flange.T
            box = boxes['fingers' if 'finger' in name else 'gripper_body']
            assert np.all(local >= np.array(box.box_min) - 1e-9), (name, opening, local)
            assert np.all(local <= np.array(box.box_max) + 1e-9), (name, opening, local)
            checked += 1
        assert checked == 4                                  # adaptor, palm, two pads


def test_gripper_clearance_from_the_tcp_pose_equals_the_planners_gripper_check(planner):
    """The policy's pose-only check (motion/gripper_clearance.py) is the planner's gripper
    clearance at the joints that reach the pose, for random arm configurations, and its sign
    says which target poses the planner refuses."""
    from gnfactor_ros.motion.gripper_clearance import GripperClearance

    clearance = GripperClearance.from_motion_config(planner.config)
    model, parts = planner.model, planner.collision.parts
    gripper = [j for j, p in enumerate(parts) if p.name in ('gripper_body', 'fingers')]
    margins = np.array([parts[j].margin for j in gripper])
    rng = np.random.default_rng(7)
    qs = rng.uniform(model.lower, model.upper, size=(60, 7))
    low, _ = planner.collision.clearances(qs)                          # (60, P)
    expected = (low[:, gripper] - planner.config.collision.table_z - margins).min(axis=1)
    poses = [model.fk(q) for q in qs]
    got = clearance.clearance(np.array([p.position for p in poses]),
                              np.array([p.quaternion for p in poses]))
    np.testing.assert_allclose(got, expected, atol=1e-9)
    assert (got < 0).any() and (got > 0).any()                         # both sides sampled
    # Down at 3.2 cm (the cpu grid's lowest keyframe voxel): the fingertips 1.4 cm above the
    # table; tilted 60 degrees about x at the same height, a finger corner is in it.
    tilted = pin.Quaternion(pin.utils.rpyToMatrix(np.pi + np.pi / 3, 0.0, 0.0)).coeffs()
    both = clearance.clearance(np.array([[0.4, 0.0, 0.032]] * 2), np.array([DOWN, tilted]))
    assert both[0] == pytest.approx(0.014, abs=1e-9) and both[1] < 0
    with pytest.raises(ValueError, match=r'positions shape \(3,\)'):
        clearance.clearance(np.zeros(3), np.zeros((1, 4)))
