"""The shape model: its file, the regression, the ShapeModel, the exact solver, the closest plausible body, synthesis."""
