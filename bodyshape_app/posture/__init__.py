"""Measurements in the survey's postures: seated, reach (issue 24).

:mod:`.postures` defines the measurer's postures as aims of the default
rig's limb segments (turns of its bones, with their derivatives),
:mod:`.posing` poses a rest body in one (and takes gradients back to the
rest body), and :mod:`.posed_measures` takes the
seated and reach measurements on the posed body, each a function of the
rest shape with its exact Jacobian.
"""
