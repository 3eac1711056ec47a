"""Settings every test needs, applied before any Qt or VTK window exists."""

import os

if not os.environ.get("DISPLAY"):
    # No X server (e.g. pytest run without xvfb-run): let Qt create windows
    # anyway instead of aborting on the missing xcb display.  Pixel-checking
    # GUI tests still need Xvfb; QOpenGLWidget does not render offscreen.
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    # Render VTK through EGL (Mesa) directly, skipping the X attempt and its
    # "bad X server connection" warning.
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
