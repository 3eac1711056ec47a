"""The template mesh and what is computed on its topology: geometry, Loop subdivision (the fine resolution), UVs."""
