"""Simulated scans to test the fitter with (the fitter itself is the runtime's: :mod:`bodyshape_app.fitting`).

====================  =======================================================
:mod:`.simulate`      a simulated range scanner: holes, noise, markers, units
:mod:`.simulate_pose` bodies in their own pose, by dual-quaternion skinning
====================  =======================================================
"""

from model_builder.fitting.simulate import random_pose, simulate_scan, simulate_scan_files
from model_builder.fitting.simulate_pose import pose_person, random_person_pose

__all__ = ["pose_person", "random_person_pose", "random_pose", "simulate_scan",
           "simulate_scan_files"]
