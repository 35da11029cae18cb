"""Unit conversions between the paper's units and SI.

The paper states torques in kgf·m ("kg·m" in its text), stiffnesses in
kgf·m/deg and angles in degrees.  Everything inside rattle_sim is SI; these
helpers are used only where presets are read and values are displayed.
"""

import math

__all__ = ['deg_to_rad', 'kgfm_per_deg_to_nm_per_rad', 'kgfm_to_nm', 'mm_to_m',
           'nm_per_rad_to_kgfm_per_deg', 'nm_to_kgfm', 'rad_to_deg', 'RAD_PER_DEG',
           'rpm_to_rad_per_s', 'STANDARD_GRAVITY']

#: Standard gravity [m/s²]; 1 kgf·m = 9.80665 N·m.
STANDARD_GRAVITY = 9.80665

#: Radians per degree.
RAD_PER_DEG = math.pi / 180.0


def kgfm_to_nm(torque_kgfm: float) -> float:
    """Convert a torque from kgf·m to N·m."""
    return torque_kgfm * STANDARD_GRAVITY


def nm_to_kgfm(torque_nm: float) -> float:
    """Convert a torque from N·m to kgf·m."""
    return torque_nm / STANDARD_GRAVITY


def kgfm_per_deg_to_nm_per_rad(stiffness: float) -> float:
    """Convert a torsional stiffness from kgf·m/deg to N·m/rad."""
    return stiffness * STANDARD_GRAVITY / RAD_PER_DEG


def nm_per_rad_to_kgfm_per_deg(stiffness: float) -> float:
    """Convert a torsional stiffness from N·m/rad to kgf·m/deg."""
    return stiffness * RAD_PER_DEG / STANDARD_GRAVITY


def deg_to_rad(angle_deg: float) -> float:
    """Convert an angle from degrees to radians."""
    return angle_deg * RAD_PER_DEG


def rad_to_deg(angle_rad: float) -> float:
    """Convert an angle from radians to degrees."""
    return angle_rad / RAD_PER_DEG


def rpm_to_rad_per_s(speed_rpm: float) -> float:
    """Convert a rotational speed from rev/min to rad/s."""
    return speed_rpm * 2.0 * math.pi / 60.0


def mm_to_m(length_mm: float) -> float:
    """Convert a length from millimetres to metres."""
    return length_mm * 1e-3
