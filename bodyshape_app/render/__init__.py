"""Offscreen pictures of bodies (pyvista): single renders, trend strips, contact sheets."""
