"""The PySide6 + pyvistaqt window: the only place Qt is imported."""
