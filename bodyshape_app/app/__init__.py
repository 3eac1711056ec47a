"""The window's state without Qt: the evented AppState, its undo history, plausibility, session files."""
