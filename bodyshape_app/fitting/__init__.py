"""A scan becomes an individual: the template fitted to it (Allen, Curless & Popovic 2003), stage by stage.

=================  ==========================================================
:mod:`.scan`       scan files: read a scan, markers CSV and PLY point cloud
:mod:`.orient`     without markers: up axis, unit, floor, loose parts, heading
:mod:`.align`      the markers checked; template -> scan similarity and unit
:mod:`.correspond` scan search structure, data matches, point-to-mesh distance
:mod:`.prior`      with markers, the starting shape: a shape-model body fitted
:mod:`.articulated` without markers, the start: shape and pose fitted together
:mod:`.register`   per-vertex affine registration, coarse to fine
:mod:`.report`     accuracy, convergence, the fit report file
:mod:`.fit`        ``fit_scan``: the stages in order
:mod:`.files`      ``fit_files``: from scan files to a mesh and its report
=================  ==========================================================

The fitter is the runtime's, so the window and the API open a scan as an
individual; the builder fits its corpora with it (``model --from-scans``)
and simulates scans to test it (:mod:`model_builder.fitting`).  The stage
functions (``align.align``, ``prior.start_shape``, ``register.register``,
``report.fit_report``) are reached through their modules: a function
re-exported here under its module's name would hide the module.
"""

from bodyshape_app.fitting.align import Alignment, check_markers, detect_unit, similarity
from bodyshape_app.fitting.correspond import ScanTarget, match_scan, point_to_mesh_distance
from bodyshape_app.fitting.files import fit_files
from bodyshape_app.fitting.fit import fit_scan
from bodyshape_app.fitting.prior import ShapePrior, fit_prior, load_prior, thin_plate_warp
from bodyshape_app.fitting.register import DEFAULT_SCHEDULE, AffineSystem, Stage
from bodyshape_app.fitting.report import FitResult, write_fit_report
from bodyshape_app.fitting.scan import Scan, read_markers, read_scan, write_markers

__all__ = ["DEFAULT_SCHEDULE", "AffineSystem", "Alignment", "FitResult", "Scan", "ScanTarget",
           "ShapePrior", "Stage", "check_markers", "detect_unit", "fit_files",
           "fit_prior", "fit_scan", "load_prior", "match_scan", "point_to_mesh_distance",
           "read_markers", "read_scan", "similarity", "thin_plate_warp", "write_fit_report",
           "write_markers"]
