"""The 3D scene (pyvista, no Qt): a body on a floor, a height ruler, camera presets.

The window (:mod:`bodyshape_app.qt`) and ``bodyshape render`` draw the same
scene; only the plotter differs (a QtInteractor, or an off-screen plotter).
"""

from __future__ import annotations

import numpy as np

from ..core.atomic import atomic_path
from ..core.errors import BodyShapeError, missing_extra
from .memory import check_render_memory
from ..mesh.geometry import vertex_face_incidence, vertex_normals
from ..core.units import Unit, display_unit

#: Camera presets: direction from the body towards the camera (+Z is the
#: body's front, +X its left).
VIEWS = {
    "front": (0.0, 0.0, 1.0),
    "side": (1.0, 0.0, 0.0),
    "back": (0.0, 0.0, -1.0),
    "three-quarter": (0.7, 0.0, 0.7),
}
BODY_COLOUR = (0.83, 0.68, 0.56)
FLOOR_COLOUR = (0.85, 0.85, 0.87)
BACKGROUND = (0.97, 0.97, 0.98)
RULER_COLOUR = (0.25, 0.25, 0.3)

#: Largest image side drawn: within the framebuffer limit of every OpenGL
#: renderer we run on (Mesa's llvmpipe and EGL allow 16384; GPUs 16384-32768),
#: and an 8192 x 8192 RGBA image is 256 MiB; beyond it VTK aborts the process.
MAX_RENDER_SIDE = 8192
#: Smallest side that still shows a body.
MIN_RENDER_SIDE = 16
#: Largest window drawn at once: a bigger image is drawn in tiles of at
#: most this side (VTK's large-image rendering), since a window costs
#: about 64 bytes a pixel (an 8192 x 8192 one peaked at 4.8 GB) and a
#: tiled image 10-20.
TILE_SIDE = 2048
#: Room right of the ruler for its labels (m at the body's scale).
RULER_ROOM = 0.22
#: Height of a trend strip (px); each body takes 0.45 of it in width.
STRIP_HEIGHT = 700
#: Most bodies in one trend strip: the widest strip that fits MAX_RENDER_SIDE.
MAX_TREND_BODIES = int((MAX_RENDER_SIDE - 100) / (0.45 * STRIP_HEIGHT))
#: Lowest strip (px) a long strip (a manikin family) is shrunk to: labels of
#: three lines and a body's shape still read at this height.
MIN_STRIP_HEIGHT = 320
#: Most bodies in any strip: the widest that fits MAX_RENDER_SIDE at
#: MIN_STRIP_HEIGHT, a body in A-pose taking about 0.6 of the height in width.
MAX_STRIP_BODIES = int(MAX_RENDER_SIDE / (0.6 * MIN_STRIP_HEIGHT))


def parse_size(text: str) -> tuple[int, int]:
    """``"600x900"`` -> ``(600, 900)``, each side within what can be drawn.

    Raises
    ------
    BodyShapeError
        Not ``WIDTHxHEIGHT`` in whole pixels, or a side outside
        ``MIN_RENDER_SIDE..MAX_RENDER_SIDE``.
    """
    try:
        width, height = (int(x) for x in str(text).lower().split("x"))
    except ValueError:
        raise BodyShapeError(f"--size expects WIDTHxHEIGHT, got {text!r}") from None
    for side in (width, height):
        if not MIN_RENDER_SIDE <= side <= MAX_RENDER_SIDE:
            raise BodyShapeError(f"--size {text}: each side must be from {MIN_RENDER_SIDE} to "
                                 f"{MAX_RENDER_SIDE} pixels")
    return width, height


def _normals(vertices: np.ndarray, faces: np.ndarray, incidence=None) -> np.ndarray:
    # float32 like the VTK points; computed here rather than by pyvista's
    # compute_normals, which costs 15-35 ms and, on VTK 9.7, returns stale
    # normals when some are present.
    return vertex_normals(vertices, faces, incidence, dtype=np.float32)


class BodyScene:
    """A body mesh updated in place, a floor and an optional height ruler.

    Parameters
    ----------
    plotter : pyvista.Plotter or pyvistaqt.QtInteractor
    vertices : (V, 3) float
    faces : (F, 3) int
    """

    def __init__(self, plotter, vertices: np.ndarray, faces: np.ndarray, ruler: bool = True):
        # pyvista (VTK) is deferred on purpose here and below: it costs about
        # a second to import, and only drawing needs it.
        try:
            import pyvista as pv
        except ModuleNotFoundError as exc:
            raise missing_extra(exc, "render", "drawing a body") from None

        self.plotter = plotter
        self.faces = np.asarray(faces, dtype=np.int64)
        self.mesh = pv.PolyData(np.asarray(vertices, np.float32), self._vtk_faces(self.faces))
        self._inc = vertex_face_incidence(self.faces, self.mesh.n_points)
        self.mesh.point_data["Normals"] = _normals(vertices, self.faces, self._inc)
        self.mesh.point_data.active_normals_name = "Normals"
        plotter.set_background(BACKGROUND)
        # Our own normals (updated in place each frame) with Gouraud shading;
        # smooth_shading=True would make pyvista recompute them itself.
        self.actor = plotter.add_mesh(self.mesh, color=BODY_COLOUR, smooth_shading=False,
                                      specular=0.15, diffuse=0.85, ambient=0.12,
                                      name="body", reset_camera=False)
        self.actor.prop.interpolation = "gouraud"
        # Deep enough in front that its edge never shows under the feet.
        floor = pv.Plane(center=(0, 0, 0), direction=(0, 1, 0), i_size=8.0, j_size=8.0)
        plotter.add_mesh(floor, color=FLOOR_COLOUR, ambient=0.3, name="floor",
                         reset_camera=False)
        self.ruler_actor = None
        self._ruler_key = None
        self._ruler_half = 0.0
        self._view = "front"
        self.show_ruler(ruler)

    @staticmethod
    def _vtk_faces(faces: np.ndarray) -> np.ndarray:
        return np.hstack([np.full((len(faces), 1), 3, np.int64), faces]).ravel()

    def update(self, vertices: np.ndarray, faces: np.ndarray | None = None) -> None:
        """New vertex positions (in place: no new VTK arrays, no camera reset)."""
        v = np.asarray(vertices, np.float32)
        if faces is not None and (len(faces) != len(self.faces) or v.shape[0] != self.mesh.n_points):
            # A change of resolution: new topology.
            self.faces = np.asarray(faces, np.int64)
            self.mesh.points = v
            self.mesh.faces = self._vtk_faces(self.faces)
            self._inc = vertex_face_incidence(self.faces, len(v))
            self.mesh.point_data["Normals"] = _normals(v, self.faces, self._inc)
            self.mesh.point_data.active_normals_name = "Normals"
        else:
            self.mesh.points[:] = v
            # In place, like the points: no new VTK arrays each frame.
            self.mesh.point_data["Normals"][:] = _normals(v, self.faces, self._inc)
        self.mesh.GetPoints().Modified()
        self.mesh.GetPointData().GetNormals().Modified()
        self.mesh.Modified()
        if self.ruler_actor is not None:
            self._place_ruler()

    def show_ruler(self, visible: bool) -> None:
        """A vertical ruler beside the body, from the floor to its top, in cm."""
        if self.ruler_actor is not None:
            self.plotter.remove_actor(self.ruler_actor)
            self.ruler_actor = None
        if visible:
            self._place_ruler(force=True)

    def _place_ruler(self, force: bool = False) -> None:
        pts = np.asarray(self.mesh.points)
        top = float(pts[:, 1].max())
        # Whole decimetres, labelled every 10 cm, beside the body as seen
        # from the current view (to its right on screen).
        length = float(np.ceil(top * 10) / 10)
        d = np.asarray(VIEWS[self._view])
        right = np.cross([0.0, 1.0, 0.0], d)
        right /= np.linalg.norm(right)
        # Just outside the body's silhouette, so it never crosses an arm,
        # and as deep as the body's top, so that in perspective the top
        # reads true against it (at the body's middle, a seated man's head,
        # 30 cm behind his knees, read 144 cm for 148.7).
        mid = pts.mean(axis=0)
        half = float(np.max(np.abs((pts - mid) @ right)))
        top_point = pts[int(np.argmax(pts[:, 1]))]
        base = mid * [1, 0, 1] + d * float((top_point - mid) @ d) + right * (half + 0.08)
        self._ruler_half = half + 0.08
        key = (round(length, 2), self._view, round(half, 2), tuple(np.round(base, 2)))
        if not force and key == self._ruler_key:
            return
        if self.ruler_actor is None:
            # add_ruler resets the camera; the user's view must not move.
            cam = self.plotter.camera_position
            self.ruler_actor = self.plotter.add_ruler(
                tuple(base), tuple(base + [0.0, length, 0.0]), title="", scale=100.0,
                number_labels=int(round(length * 10)) + 1, label_format="%.0f",
                font_size_factor=0.8, label_size_factor=1.0, label_color=RULER_COLOUR,
                tick_color=RULER_COLOUR)
            self.plotter.camera_position = cam
        else:
            # Move the existing actor: re-creating it costs ~7 ms a frame.
            self.ruler_actor.GetPositionCoordinate().SetValue(*base)
            self.ruler_actor.GetPosition2Coordinate().SetValue(*(base + [0.0, length, 0.0]))
            self.ruler_actor.SetRange(0.0, 100.0 * length)
            self.ruler_actor.SetNumberOfLabels(int(round(length * 10)) + 1)
        self._ruler_key = key

    @property
    def view(self) -> str:
        """The last camera preset."""
        return self._view

    def set_view(self, view: str) -> None:
        """Point the camera at the body from a preset direction."""
        if view not in VIEWS:
            raise ValueError(f"unknown view {view!r}; use one of {', '.join(VIEWS)}")
        self._view = view
        if self.ruler_actor is not None:
            self._place_ruler()
        d = np.asarray(VIEWS[view])
        pts = np.asarray(self.mesh.points)
        right = np.cross([0.0, 1.0, 0.0], d)
        right /= np.linalg.norm(right)
        # Frame what is drawn: the body from the floor to the ruler's top
        # label (whole decimetres, a label's height above), and across, the
        # body and the ruler with its labels on its right only: centred on
        # the body alone, the ruler's side doubled the width and a standing
        # body filled half the height of a 600 x 900 image.
        across = pts @ right
        left, far = float(across.min()), float(across.max())
        mid_body = pts.mean(axis=0)
        if self.ruler_actor is not None:
            far = float(mid_body @ right) + self._ruler_half + RULER_ROOM
        top = float(pts[:, 1].max())
        if self.ruler_actor is not None:
            top = max(top, float(np.ceil(top * 10) / 10) + 0.05)
        centre = mid_body - right * float(mid_body @ right) + right * (left + far) / 2
        centre[1] = top / 2
        cam = self.plotter.camera
        cam.focal_point = tuple(centre)
        cam.position = tuple(centre + d * 5.0)
        cam.up = (0.0, 1.0, 0.0)
        cam.view_angle = 25.0
        w_px, h_px = self.plotter.window_size
        extent = max(top, (far - left + 0.1) * h_px / max(w_px, 1), 1.0)
        distance = 1.1 * extent / (2 * np.tan(np.radians(12.5)))
        cam.position = tuple(centre + d * distance)
        self.plotter.reset_camera_clipping_range()


def render_png(vertices: np.ndarray, faces: np.ndarray, path, view: str = "front",
               size: tuple[int, int] = (800, 900), ruler: bool = True) -> None:
    """Draw the scene off screen into a PNG (written atomically).

    ``size`` is (width, height) in pixels, each within
    ``MIN_RENDER_SIDE..MAX_RENDER_SIDE`` (checked before VTK sees it).
    """
    try:
        import pyvista as pv
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, "render", "drawing a body") from None

    size = parse_size(f"{int(size[0])}x{int(size[1])}")
    # Tiles: the window is 1/k of the image, drawn k x k times.
    k = max(1, -(-max(size) // TILE_SIDE))
    window = [-(-size[0] // k), -(-size[1] // k)]
    check_render_memory(size, window)
    plotter = pv.Plotter(off_screen=True, window_size=window)
    try:
        scene = BodyScene(plotter, vertices, faces, ruler=ruler)
        scene.set_view(view)
        with atomic_path(path, suffix=".png") as tmp:
            if k == 1:
                plotter.screenshot(str(tmp))
            else:
                _write_png(plotter.screenshot(None, return_img=True, scale=k), size, tmp)
    except MemoryError:
        raise BodyShapeError(f"not enough memory to draw a {size[0]}x{size[1]} image; "
                             "choose a smaller --size") from None
    finally:
        plotter.close()


def _write_png(image: np.ndarray, size: tuple[int, int], path) -> None:
    """Write ``image`` ((H', W', 3 or 4) uint8, at least ``size``) centre-cropped to ``size``."""
    from PIL import Image

    width, height = size
    top, left = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
    Image.fromarray(np.ascontiguousarray(image[top:top + height, left:left + width])).save(
        path, format="PNG")


def check_strip(n_bodies: int) -> None:
    """Refuse a strip of more than :data:`MAX_STRIP_BODIES`, whose bodies would be too
    small to see.

    Raises
    ------
    BodyShapeError
    """
    if n_bodies > MAX_STRIP_BODIES:
        raise BodyShapeError(f"{n_bodies} bodies do not fit one strip (at most "
                             f"{MAX_STRIP_BODIES}); ask for fewer")


#: Ruler steps to label, finest first, in each unit system's ruler unit (cm;
#: inches: half feet and feet past the finest): the finest whose labels stand
#: at least RULER_LABEL_PX apart on screen is used.
RULER_STEPS = {"metric": (10, 20, 50, 100), "imperial": (2, 6, 12, 24, 48)}
RULER_LABEL_PX = 22


def ruler_unit(system: str = "metric") -> Unit:
    """The :class:`bodyshape_app.core.units.Unit` a floor ruler is read in: cm, or inches."""
    return display_unit("m", system)


def _floor_ruler(plotter, base: np.ndarray, right: np.ndarray, top: float,
                 px_per_m: float, system: str = "metric") -> None:
    """A vertical ruler standing on the floor at ``base``: a line, ticks, labels and its unit.

    Drawn as geometry with labels of a fixed pixel size, labelled as finely as
    its length on screen (``px_per_m``) leaves room for, so that it reads the
    same in a long contact sheet and in a small window.  ``system`` picks the
    unit (:func:`ruler_unit`: cm, or inches for ``"imperial"``), written above
    its top label, so that a ruler never reads as the wrong unit.
    """
    try:
        import pyvista as pv
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, "render", "drawing a body") from None

    unit = ruler_unit(system)
    steps = [s / unit.scale for s in RULER_STEPS.get(system, RULER_STEPS["metric"])]
    step = next((s for s in steps if s * px_per_m >= RULER_LABEL_PX), steps[-1])
    length = float(np.ceil(top / step - 1e-9) * step)
    heights = np.arange(0.0, length + step / 2, step)
    up = np.array([0.0, 1.0, 0.0])
    tick = -0.04 * right
    points = [base, base + up * length]
    for y in heights:
        points += [base + up * y, base + up * y + tick]
    lines = np.arange(len(points)).reshape(-1, 2)
    poly = pv.PolyData(np.asarray(points, np.float32),
                       lines=np.hstack([np.full((len(lines), 1), 2), lines]).ravel())
    plotter.add_mesh(poly, color=RULER_COLOUR, line_width=1.5, name="ruler",
                     reset_camera=False)
    plotter.add_point_labels([base + up * y + 2.5 * tick for y in heights],
                             [f"{unit.from_si(y):.0f}" for y in heights], font_size=10,
                             text_color=RULER_COLOUR, shape_opacity=0.0, show_points=False,
                             name="ruler_labels", justification_horizontal="right",
                             justification_vertical="center", always_visible=True,
                             reset_camera=False)
    # The unit in the labels' column, a label's height above the top one.
    plotter.add_point_labels([base + up * (length + RULER_LABEL_PX / px_per_m) + 2.5 * tick],
                             [unit.label], font_size=10, bold=True, text_color=RULER_COLOUR,
                             shape_opacity=0.0, show_points=False, name="ruler_unit",
                             justification_horizontal="right",
                             justification_vertical="center", always_visible=True,
                             reset_camera=False)


def render_strip(bodies: list[tuple[str, np.ndarray]], faces: np.ndarray, path,
                 view: str = "front", height: int | None = None, plotter=None,
                 ruler: bool = True, title: str | None = None,
                 system: str = "metric") -> None:
    """Bodies side by side on one floor, to scale, each labelled, into one PNG.

    The paper's Fig. 3 rows, and the contact sheet of a manikin family.

    Parameters
    ----------
    bodies : list of (label, (V, 3) vertices)
        Each body as it is to be seen, standing on the floor (y = 0): a
        posed body is drawn in its pose (:func:`bodyshape_app.rig.poses.pose_body`).
    height : int, optional
        Image height (px): :data:`STRIP_HEIGHT`, lowered to keep a long
        strip within :data:`MAX_RENDER_SIDE`; the width follows from the bodies.
    plotter : pyvista.Plotter, optional
        Draw into this plotter (the app's strip window) instead of a new
        off-screen one; ``path`` None then skips the file.
    ruler : bool
        A height ruler on the floor left of the first body, its unit written
        on it, and a parallel projection: every body at the one scale the
        ruler reads.
    title : str, optional
        A line of text in the top left corner.
    system : str
        The ruler's unit system: ``"metric"`` (cm) or ``"imperial"`` (inches).
    """
    try:
        import pyvista as pv
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, "render", "drawing a body") from None

    check_strip(len(bodies))
    ruler_unit(system)  # an unknown system refused before anything is drawn
    d = np.asarray(VIEWS[view])
    right = np.cross([0.0, 1.0, 0.0], d)
    right /= np.linalg.norm(right)
    spans = [float(np.ptp(v @ right)) for _, v in bodies]
    gap = max(spans) * 1.05
    # The ruler stands left of the first body's fingertips; the view
    # widens to hold it.
    left = 0.8 * gap if ruler else 0.0
    width = gap * (len(bodies) - 1) + left
    middle = right * (gap * (len(bodies) - 1) - left) / 2
    # Room above the tallest body for its label; across, half a gap and the
    # height's margin beyond each end (a tenth of 14 manikins' width was 1 m).
    tall = max(float(np.max(np.asarray(v)[:, 1])) for _, v in bodies) + 0.35
    across = width + gap + 0.1 * tall
    own = plotter is None
    if own:
        height = STRIP_HEIGHT if height is None else int(height)
        # As wide as the bodies need at this height, within what can be drawn.
        width_px = int(np.ceil(height * across / (1.1 * tall)))
        if width_px > MAX_RENDER_SIDE:
            height, width_px = max(int(height * MAX_RENDER_SIDE / width_px), 1), MAX_RENDER_SIDE
        plotter = pv.Plotter(off_screen=True, window_size=[max(width_px, MIN_RENDER_SIDE),
                                                           max(height, MIN_RENDER_SIDE)])
    try:
        plotter.set_background(BACKGROUND)
        tops = []
        for i, (label, v) in enumerate(bodies):
            shifted = np.asarray(v) - v.mean(axis=0) * [1, 0, 1] + right * (i * gap)
            mesh = pv.PolyData(shifted.astype(np.float32), BodyScene._vtk_faces(faces))
            mesh.point_data["Normals"] = _normals(shifted, faces)
            mesh.point_data.active_normals_name = "Normals"
            actor = plotter.add_mesh(mesh, color=BODY_COLOUR, specular=0.15, diffuse=0.85,
                                     ambient=0.12, name=f"body{i}")
            actor.prop.interpolation = "gouraud"
            tops.append(float(shifted[:, 1].max()))
            above = shifted.mean(axis=0) * [1, 0, 1] + [0.0, tops[-1] + 0.08, 0.0]
            plotter.add_point_labels([above], [label], font_size=14, text_color="black",
                                     shape_opacity=0.0, show_points=False, name=f"label{i}",
                                     justification_horizontal="center")
        if title:
            plotter.add_text(title, position="upper_left", font_size=10, color=RULER_COLOUR,
                             name="title")
        # Seen from just above (a contact sheet), a floor as deep as it is
        # wide would stand behind the bodies: 3 m of depth show as a band.
        # (A plane facing up has its i side along z, j along x.)
        floor = pv.Plane(center=tuple(middle), direction=(0, 1, 0),
                         i_size=3.0 if ruler else width + 2 * gap,
                         j_size=width + (4 if ruler else 2) * gap)
        plotter.add_mesh(floor, color=FLOOR_COLOUR, ambient=0.3, name="floor")
        centre = middle + [0, (max(tops) + 0.15) / 2, 0]
        cam = plotter.camera
        cam.focal_point = tuple(centre)
        w_px, h_px = plotter.window_size
        extent = max(tall, across * h_px / (1.1 * max(w_px, 1)))
        distance = 1.1 * extent / (2 * np.tan(np.radians(12.5)))
        if ruler:
            _floor_ruler(plotter, -right * left, right, max(tops), h_px / (1.1 * extent),
                         system)
            # A parallel projection, so that every body, at either end of a
            # long strip too, is seen square and at the scale the ruler
            # reads; looking 5 degrees down shows the floor (heights read
            # 0.4 % short, the ruler's alike).
            look = d * np.cos(np.radians(5.0)) + [0.0, np.sin(np.radians(5.0)), 0.0]
            cam.position = tuple(centre + look * distance)
            plotter.enable_parallel_projection()
            cam.parallel_scale = 0.55 * extent
        else:
            cam.position = tuple(centre + d * distance)
        cam.up = (0.0, 1.0, 0.0)
        cam.view_angle = 25.0
        plotter.reset_camera_clipping_range()
        if path is not None:
            with atomic_path(path, suffix=".png") as tmp:
                plotter.screenshot(str(tmp))
    finally:
        if own:
            plotter.close()
