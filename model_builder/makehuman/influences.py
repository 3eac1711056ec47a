"""Choose each vertex's four skin influences to move it as nearly as all MakeHuman's weights do.

MakeHuman's weights give some vertices up to nine bones; a GLB (and a game
engine by default) takes four. Keeping the four largest and renormalising
drops a different bone at each of two neighbouring vertices where several
bones meet (the base of the neck: neck, spine, clavicle, shoulder, upper
arm), so one vertex follows the upper arm and the next does not, and the
T-pose folds the skin there into fins. Instead, each such vertex gets the
four bones and weights that best reproduce, over many sampled poses of the
skeleton, where its full weights would put it (least squares, weights
non-negative and summing to one); vertices with four bones or fewer keep
theirs exactly.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from bodyshape_app.skinning import axis_angle_matrix, forward_kinematics, rigid_inverse

#: Poses sampled, and the largest turn of any bone in them (degrees): a
#: T-pose raises the upper arm about 45 degrees from the rest A-pose.
N_POSES, MAX_DEGREES = 128, 45.0


def sampled_skinning(parents: np.ndarray, rest: np.ndarray, n_poses: int = N_POSES,
                     max_degrees: float = MAX_DEGREES, seed: int = 0) -> np.ndarray:
    """Skinning matrices of random poses: every bone turned about a random axis.

    Parameters
    ----------
    parents : (B,) int
        Parents first, -1 for the root.
    rest : (B, 4, 4) float
        Rest world matrices of the bones.

    Returns
    -------
    (P, B, 4, 4) float64
        ``posed_world @ rest_world⁻¹`` for each pose and bone.
    """
    rng = np.random.default_rng(seed)
    n = len(parents)
    out = np.empty((n_poses, n, 4, 4))
    for p in range(n_poses):
        axes = rng.normal(size=(n, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        angles = np.radians(max_degrees) * rng.uniform(-1.0, 1.0, size=n)
        out[p] = forward_kinematics(parents, rest, axis_angle_matrix(axes, angles)) @ \
            rigid_inverse(rest)
    return out


def _best_subset(bone_positions: np.ndarray, target: np.ndarray, k: int):
    """The ``k`` columns and weights (>= 0, sum 1) whose blend is nearest ``target``.

    ``bone_positions`` is (3P, n), each column a vertex carried rigidly by
    one bone through every pose; ``target`` (3P,). None if no subset has
    non-negative weights.
    """
    best, choice = np.inf, None
    for sub in combinations(range(bone_positions.shape[1]), k):
        a = bone_positions[:, sub]
        # Sum to one: w = (z, 1 - sum z), so a @ w = a_last + (a_rest - a_last) @ z.
        last = a[:, -1]
        z = np.linalg.lstsq(a[:, :-1] - last[:, None], target - last, rcond=None)[0]
        w = np.append(z, 1.0 - z.sum())
        if (w < 0).any():
            continue
        err = float(np.linalg.norm(a @ w - target))
        if err < best:
            best, choice = err, (np.array(sub), w)
    return choice


def fit_influences(dense: np.ndarray, vertices: np.ndarray, parents: np.ndarray,
                   rest: np.ndarray, k: int = 4, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's ``k`` influences, fitted to its full weights where it has more than ``k``.

    Parameters
    ----------
    dense : (V, B) float
        Every bone's weight at every vertex, rows summing to one.
    vertices : (V, 3) float
        The rest body the weights belong to.
    parents : (B,) int
    rest : (B, 4, 4) float
        The skeleton's rest world matrices on that body.
    k : int
        Influences kept.

    Returns
    -------
    joints : (V, k) uint16
        Bone indices, largest weight first; unused slots are 0 with weight 0.
    weights : (V, k) float32
        Rows sum to one. Where a vertex has ``k`` bones or fewer they are
        its own weights; elsewhere the fit (or, if no set of ``k`` bones
        fits with non-negative weights, the ``k`` largest renormalised).
    """
    dense = np.asarray(dense, np.float64)
    if dense.shape[1] < k:              # fewer bones than influences: pad
        dense = np.pad(dense, ((0, 0), (0, k - dense.shape[1])))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    many = np.nonzero((dense > 0).sum(axis=1) > k)[0]
    if len(many):
        mats = sampled_skinning(parents, rest, seed=seed)
        for v in many:
            bones = np.nonzero(dense[v])[0]
            m = mats[:, bones]
            carried = m[..., :3, :3] @ vertices[v] + m[..., :3, 3]         # (P, n, 3)
            columns = carried.transpose(0, 2, 1).reshape(-1, len(bones))
            fit = _best_subset(columns, columns @ dense[v, bones], k)
            if fit is not None:
                sub, fw = fit
                rank = np.argsort(-fw, kind="stable")
                order[v], w[v] = bones[sub[rank]], fw[rank]
    w /= w.sum(axis=1, keepdims=True)
    order[w == 0] = 0
    return order.astype(np.uint16), w.astype(np.float32)
