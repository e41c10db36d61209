"""Machine model, kinematics and statics of a backhoe front linkage.

From pin coordinates to the force on the bucket: D-H forward kinematics and Jacobian
(Hemami eq. 5–8), closed-form inverse kinematics (Hemami appendices A, B), ram length ↔ joint
angle including the bucket four-bar (Hemami eq. 11–25; seed 000 eq. 11–15), statics
τ = (∂L/∂q)ᵀ f = g(q) − Jᵀ F with gravity and joint reactions (seed 000 §2.3), and tool-force
ratings (ISO 6015 / SAE J1179). Arrays are ordered boom, stick, bucket; units SI.
"""

from .geometry import (
    KinematicsError,
    PinPositions,
    Pose,
    check_joint_range,
    fk_jac,
    forward,
    inverse,
    jacobian,
    joint_angles,
    moment_arms,
    pin_positions,
    ram_lengths,
)
from .machine import (
    PressureCalibration,
    CYLINDER_NAMES,
    Body,
    Cylinder,
    Machine,
    MachineError,
    default_machine,
    load_machine,
    machine_from_dict,
    find_machine,
    shipped_machine,
    shipped_machine_names,
)
from .ratings import MachineRatings, ToolForceRating, machine_ratings, max_tool_force, tool_force_rating, working_range
from .statics import (
    G_ACC,
    JointReactions,
    digging_force,
    gravity_torques,
    joint_reactions,
    joint_residuals,
    potential_energy,
    ram_forces,
    ram_forces_for_wrench,
    tool_force_along,
    tool_force_two,
    tool_wrench,
    wrench_from_sensors,
)

__all__ = [
    "CYLINDER_NAMES",
    "G_ACC",
    "Body",
    "Cylinder",
    "JointReactions",
    "KinematicsError",
    "Machine",
    "MachineError",
    "MachineRatings",
    "PinPositions",
    "PressureCalibration",
    "Pose",
    "ToolForceRating",
    "check_joint_range",
    "default_machine",
    "digging_force",
    "fk_jac",
    "forward",
    "gravity_torques",
    "inverse",
    "jacobian",
    "joint_angles",
    "joint_reactions",
    "joint_residuals",
    "load_machine",
    "machine_from_dict",
    "machine_ratings",
    "max_tool_force",
    "moment_arms",
    "pin_positions",
    "potential_energy",
    "ram_forces",
    "ram_forces_for_wrench",
    "ram_lengths",
    "find_machine",
    "shipped_machine",
    "shipped_machine_names",
    "tool_force_along",
    "tool_force_rating",
    "tool_force_two",
    "tool_wrench",
    "working_range",
    "wrench_from_sensors",
]
