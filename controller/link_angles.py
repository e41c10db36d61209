"""Joints sensed as link angles: a `Measurement`'s angles → ram lengths, the stage before sensing.

A machine may sense its joints with inclinometers, or IMUs' pitch relative to gravity, on the
boom, the stick and the bucket linkage, instead of stroke sensors (`kinematics.AngleSensors`,
the machine file's ``[angle_sensors]``). On such a machine the tick's first stage turns the
readings into the ram lengths the linkage has at those angles (`to_lengths`): each joint angle
is a difference of two pitches less the sensors' mounting offsets (the house's pitch taken as 0
without a house sensor), and the bucket's, for a sensor on the rocker or the link, closes the
four-bar from that link's line; the length follows from the ram length ↔ angle geometry
(`kinematics.geometry.ram_lengths_from_angles_linkage`, Hemami eq. 11–17). Sensing, the pose
record, the estimator, the servo and the residuals then see lengths as they always do.

Why lengths, and why here:

* **Lengths, not joint angles.** The servo loops close on ram lengths and the residual compares
  strokes with the valves (`controller.servo`, `controller.residuals`); sensing derives the
  angles from the lengths with the checks that go with them (range, rate, the branch). One
  conversion in front keeps all of that one code path, tested on strokes, instead of a second
  angle-native one through every block.
* **In the tick, not in the adapter.** The offsets and the body the bucket's sensor sits on
  are the machine's configuration, in its file, as the transducers' calibration is
  (`kinematics.Machine.cap_cal`): every adapter (the simulator, `canbus`, a user's) gets the
  conversion from the one file, and the measurement keeps what the sensors said, so a recorded
  sample replays through the same conversion (docs/architecture.md, the shape of a block).
* **Nothing raises, and nothing new to check.** A reading that is not valid, not finite, or
  that puts a joint where the linkage cannot go on its assembly branch (beyond a cylinder's
  dead point, where the length would map back to the mirror pose; a four-bar that does not
  close) gives that joint a NaN length, invalid: sensing's stroke path reports it
  (``<cylinder>.length: missing``) and the tick stops, as for a stroke sensor that failed. A
  reading within reach but off the stroke gives its length, and sensing refuses it by the
  stroke's range (``out_of_range``, with the figure). A pitch enters two joints: a stick sensor
  that fails takes the stick and the bucket joint with it, a house sensor the boom's.

The cost on the tick (`bench/controller.py`'s ``angles_added_us``): the geometry (two
law-of-cosines lengths and one circle intersection) and a second `Measurement`, which costs
more than the geometry (a frozen dataclass of 18 fields, each set through
``object.__setattr__``); a machine sensed by strokes pays one attribute test
(`controller.loop.step`).

The rest of the controller still takes the machine as standing level: the house's pitch
corrects the joint angles, not the direction of gravity in the estimator's model.
"""

from __future__ import annotations

import math

from kinematics.geometry import ram_lengths_from_angles_linkage
from kinematics.machine import Machine

from .types import Measurement

_NAN = math.nan


def to_lengths(machine: Machine, measurement: Measurement) -> Measurement:
    """``measurement`` with its ram lengths (and their valid flags) from its link angles, through
    ``machine``'s angle sensors (module docstring); every other field as it was. Never raises on
    such a measurement: a joint without a length is NaN with its flag False.

    Parameters
    ----------
    machine : kinematics.Machine
        A machine with angle sensors (`kinematics.Machine.angle_sensors` not None).
    measurement : Measurement
        As `Measurement.checked` leaves it (plain floats and bools; NaN where missing).
    """
    a, ok = measurement.link_angle_rad, measurement.link_angle_valid
    house = measurement.house_angle_rad if measurement.house_angle_valid is True else _NAN
    l1, l2, l3 = ram_lengths_from_angles_linkage(
        machine.linkage, machine.angle_sensors, house,  # type: ignore[arg-type]
        a[0] if ok[0] is True else _NAN, a[1] if ok[1] is True else _NAN, a[2] if ok[2] is True else _NAN)
    m = measurement
    return Measurement(
        m.tick,  # tick
        m.stamp_s,  # stamp_s
        m.cap_v,  # cap_v
        m.rod_v,  # rod_v
        (l1, l2, l3),  # length_m
        m.cap_valid,  # cap_valid
        m.rod_valid,  # rod_valid
        (l1 == l1, l2 == l2, l3 == l3),  # length_valid
        m.gyro_rad_s,  # gyro_rad_s
        m.accel_x_m_s2,  # accel_x_m_s2
        m.accel_y_m_s2,  # accel_y_m_s2
        m.imu_stamp_s,  # imu_stamp_s
        m.imu_valid,  # imu_valid
        m.operator_stop,  # operator_stop
        m.link_angle_rad,  # link_angle_rad
        m.link_angle_valid,  # link_angle_valid
        m.house_angle_rad,  # house_angle_rad
        m.house_angle_valid,  # house_angle_valid
    )


__all__ = ["to_lengths"]
