"""Skeletons, skinning and poses: the rigs, linear blend skinning, pose files, fitting the pose of a mesh."""
