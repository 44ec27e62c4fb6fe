"""rgl_agent: MP-RGL (relational graph learning, IROS 2020) and its baselines as SB3 policies.

``make_policy(name, observation_space, action_space, **kwargs)`` builds one of
:data:`POLICY_NAMES`: ``orca``, ``lm-sarl-linear``, ``rgl-linear``, ``mp-rgl-onestep``,
``mp-rgl-multistep``, ``mp-rgl-rc`` (MP-RGL-Multistep with both networks on the robot-centric
frame). The package reads only observations and the env's settings; it imports the
env's reward function and action set, never an env instance.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .models import LearnedModel, LinearModel, RobotKinematics, TransitionModel
from .planner import Planner, PlanResult
from .policies import (
    POLICY_CLASSES,
    POLICY_NAMES,
    CrowdNavPolicy,
    LMSARLLinearPolicy,
    MPRGLMultistepPolicy,
    MPRGLOnestepPolicy,
    MPRGLPolicy,
    MPRGLRobotCentricPolicy,
    ORCAPolicy,
    PlanningPolicy,
    PolicyFileError,
    RGLLinearPolicy,
    load_policy,
    make_policy,
)
from .pretrained import load_pretrained

__all__ = [
    "load_pretrained",
    "make_policy",
    "load_policy",
    "POLICY_NAMES",
    "POLICY_CLASSES",
    "CrowdNavPolicy",
    "ORCAPolicy",
    "PlanningPolicy",
    "LMSARLLinearPolicy",
    "RGLLinearPolicy",
    "MPRGLPolicy",
    "MPRGLOnestepPolicy",
    "MPRGLMultistepPolicy",
    "MPRGLRobotCentricPolicy",
    "PolicyFileError",
    "Planner",
    "PlanResult",
    "TransitionModel",
    "LinearModel",
    "LearnedModel",
    "RobotKinematics",
]
