"""BodyShape: synthesize 3D human bodies from anthropometric measurements.

The public face of the runtime library (see :mod:`bodyshape_app.api`)::

    import bodyshape_app as bs

    model = bs.load_model("female")                     # or a path to a model file
    body = bs.synthesize(model, stature=1.65, weight=60, exact=True)
    body.measurements["hip_circumference"]              # metres, measured on the mesh
    body.export("body.glb", resolution="fine")
    edited = bs.edit(model, "body.glb", {"weight": 66}, hold=["stature"], exact=True)
    bs.measure(edited)                                  # every measurement, SI units
    bs.measure_posed(edited)                            # seated and reach (posed)
    me = bs.fit_scan("scan.ply")                        # a scan, any pose, no markers

The package's core (everything outside :mod:`bodyshape_app.qt`) is Qt-free.
"""

__version__ = "0.1.0"

from .api import (FittedBody, edit, fit_scan, load_model, measure, measure_posed,  # noqa: E402
                  synthesize)
from .core.errors import BodyShapeError  # noqa: E402
from .model.shape_model import ShapeModel  # noqa: E402
from .model.body import Body  # noqa: E402

__all__ = ["Body", "BodyShapeError", "FittedBody", "ShapeModel", "__version__", "edit",
           "fit_scan", "load_model", "measure", "measure_posed", "synthesize"]
