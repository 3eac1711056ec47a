"""Template -> scan fitting (Allen, Curless & Popovic 2003), stage by stage.

=================  ==========================================================
:mod:`.scan`       scan files: read a scan, markers CSV and PLY point cloud
:mod:`.align`      the markers checked; template -> scan similarity and unit
:mod:`.correspond` scan search structure, data matches, point-to-mesh distance
:mod:`.prior`      the starting shape: a shape-model body fitted to the scan
:mod:`.register`   per-vertex affine registration, coarse to fine
:mod:`.report`     accuracy, convergence, the fit report file
:mod:`.fit`        ``fit_scan``: the stages in order
:mod:`.files`      ``fit_files``: from scan files to a mesh and its report
:mod:`.simulate`   a simulated range scanner, for tests and demonstrations
=================  ==========================================================

The stage functions (``align.align``, ``prior.start_shape``,
``register.register``, ``report.fit_report``) are reached through their
modules: a function re-exported here under its module's name would hide
the module.
"""

from model_builder.fitting.align import Alignment, check_markers, detect_unit, similarity
from model_builder.fitting.correspond import ScanTarget, match_scan, point_to_mesh_distance
from model_builder.fitting.files import fit_files
from model_builder.fitting.fit import fit_scan
from model_builder.fitting.prior import ShapePrior, fit_prior, load_prior, thin_plate_warp
from model_builder.fitting.register import DEFAULT_SCHEDULE, AffineSystem, Stage
from model_builder.fitting.report import FitResult, write_fit_report
from model_builder.fitting.scan import Scan, read_markers, read_scan, write_markers
from model_builder.fitting.simulate import random_pose, simulate_scan, simulate_scan_files

__all__ = ["DEFAULT_SCHEDULE", "AffineSystem", "Alignment", "FitResult", "Scan", "ScanTarget",
           "ShapePrior", "Stage", "check_markers", "detect_unit", "fit_files",
           "fit_prior", "fit_scan", "load_prior", "match_scan", "point_to_mesh_distance",
           "random_pose", "read_markers", "read_scan", "similarity",
           "simulate_scan", "simulate_scan_files", "thin_plate_warp", "write_fit_report",
           "write_markers"]
