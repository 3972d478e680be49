"""The linear-motion executor core: xArm7 model, IK, straight paths, Ruckig timing, stand-in.

Pure Python (numpy, Pinocchio, Ruckig): no ROS imports; gnfactor_ros/nodes/ wraps it.
"""

from gnfactor_ros.motion.config import load_motion_config, MotionConfig
from gnfactor_ros.motion.ik import IKResult, IKSolver
from gnfactor_ros.motion.plan import (GripperCommand, JointTrajectoryPlan, PlanResult, PlanStats,
                                      Refusal, sample_plan, TrajectoryPoint)
from gnfactor_ros.motion.planner import LinearMotionPlanner
from gnfactor_ros.motion.robot import Pose, XArm7Model
from gnfactor_ros.motion.standin import Acceptance, ArmState, XArm7StandIn

__all__ = ['Acceptance', 'ArmState', 'GripperCommand', 'IKResult', 'IKSolver',
           'JointTrajectoryPlan', 'LinearMotionPlanner', 'load_motion_config', 'MotionConfig',
           'PlanResult', 'PlanStats', 'Pose', 'Refusal', 'sample_plan', 'TrajectoryPoint',
           'XArm7Model', 'XArm7StandIn']
