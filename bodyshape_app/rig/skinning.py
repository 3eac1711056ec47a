"""The math of rigs: bone frames, rotations, forward kinematics, linear blend skinning, its influences.

Pure numpy over arrays. Frames follow Blender's conventions, in which
MakeHuman's rigs are authored: a bone's local Y axis runs from its head to
its tail, and its roll turns the X and Z axes about Y. Everything else is in
the template's frame (+Y up, +Z front, +X the body's left), which is also
glTF's.
"""

from __future__ import annotations

import numpy as np

#: The template's axes in Blender's (+Z up, -Y front): Blender = C @ ours.
TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations by ``angle`` about unit ``axis`` (Rodrigues).

    Parameters
    ----------
    axis : (..., 3) float
        Unit vectors.
    angle : (...) float
        Radians, right-handed.

    Returns
    -------
    (..., 3, 3) float64
    """
    a = np.asarray(axis, dtype=np.float64)
    t = np.asarray(angle, dtype=np.float64)[..., None, None]
    k = np.zeros(a.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = a[..., 2], -a[..., 1], a[..., 0]
    return np.eye(3) + np.sin(t) * k + (1.0 - np.cos(t)) * (k @ k)


def blender_bone_frames(heads: np.ndarray, tails: np.ndarray, rolls: np.ndarray) -> np.ndarray:
    """Bone rest orientations as Blender computes them from head, tail and roll.

    Blender's ``vec_roll_to_mat3``: the shortest rotation taking +Y onto
    the bone's direction (in Blender's axes, where the rolls were authored),
    then the roll about that direction.

    Parameters
    ----------
    heads, tails : (B, 3) float
        Bone ends in the template's frame.
    rolls : (B,) float
        Radians.

    Returns
    -------
    (B, 3, 3) float64
        Columns are each bone's X, Y, Z axes in the template's frame.
    """
    d = (np.asarray(tails, np.float64) - np.asarray(heads, np.float64)) @ TO_BLENDER.T
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    theta = 1.0 + y
    theta_alt = x * x + z * z
    # Blender's thresholds: a bone pointing along -Y (within its critical
    # angle) gets a fixed frame. Near -Y, 1 + y loses digits; Blender (in
    # float32) switches to a series there, which in float64 would cost
    # orthogonality (1e-5), so the exact value is kept down to 1e-8.
    critical = 2.5e-4
    regular = (theta > 6.1e-3) | (theta_alt > critical ** 2)
    theta = np.where(theta > 1e-8, theta, theta_alt * 0.5 + theta_alt ** 2 * 0.125)
    theta = np.where(regular, theta, 1.0)
    b = np.empty((len(n), 3, 3))
    b[:, :, 0] = np.stack([1 - x * x / theta, -x, -x * z / theta], axis=1)
    b[:, :, 1] = n
    b[:, :, 2] = np.stack([-x * z / theta, -z, 1 - z * z / theta], axis=1)
    b[~regular] = np.diag([-1.0, -1.0, 1.0])
    frames_b = axis_angle_matrix(n, rolls) @ b
    return TO_BLENDER.T @ frames_b


def euler_xyz_matrix(angles: np.ndarray) -> np.ndarray:
    """Blender's ``XYZ`` Euler rotations (X applied first): ``Rz @ Ry @ Rx``.

    Parameters
    ----------
    angles : (..., 3) float
        Radians about X, Y, Z.

    Returns
    -------
    (..., 3, 3) float64
    """
    a = np.asarray(angles, dtype=np.float64)
    eye = np.eye(3)
    rx = axis_angle_matrix(np.broadcast_to(eye[0], a.shape), a[..., 0])
    ry = axis_angle_matrix(np.broadcast_to(eye[1], a.shape), a[..., 1])
    rz = axis_angle_matrix(np.broadcast_to(eye[2], a.shape), a[..., 2])
    return rz @ ry @ rx


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(w, x, y, z)``, shape (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_quaternion(r: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(x, y, z, w)`` (glTF's order) of rotation matrices (..., 3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    # Shepperd's method: take the largest of the four squared components,
    # so no division by a small number.
    tr = np.trace(r, axis1=-2, axis2=-1)
    d = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], -1)
    k = np.argmax(d, axis=-1)
    q = np.empty(r.shape[:-2] + (4,))
    for case in range(4):
        m = k == case
        if not m.any():
            continue
        s = r[m]
        if case == 0:
            w = np.sqrt(1 + tr[m]) / 2
            v = np.stack([s[:, 2, 1] - s[:, 1, 2], s[:, 0, 2] - s[:, 2, 0],
                          s[:, 1, 0] - s[:, 0, 1]], -1) / (4 * w[:, None])
            q[m] = np.column_stack([v, w])
            continue
        i = case - 1
        j, l = (i + 1) % 3, (i + 2) % 3
        big = np.sqrt(1 + s[:, i, i] - s[:, j, j] - s[:, l, l]) / 2
        out = np.empty((len(s), 4))
        out[:, i] = big
        out[:, j] = (s[:, j, i] + s[:, i, j]) / (4 * big)
        out[:, l] = (s[:, l, i] + s[:, i, l]) / (4 * big)
        out[:, 3] = (s[:, l, j] - s[:, j, l]) / (4 * big)
        q[m] = out
    q *= np.where(q[..., 3:] < 0, -1.0, 1.0)       # one sign per rotation: w >= 0
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` onto direction ``b``, (3,) -> (3, 3)."""
    a = np.asarray(a, np.float64) / np.linalg.norm(a)
    b = np.asarray(b, np.float64) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        # Opposite: half a turn about any axis perpendicular to a.
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return axis_angle_matrix(axis / np.linalg.norm(axis), np.pi)
    return axis_angle_matrix(axis / s, np.arctan2(s, c))


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 matrices from rotations (..., 3, 3) and translations (..., 3)."""
    r = np.asarray(rotation, np.float64)
    out = np.zeros(r.shape[:-2] + (4, 4))
    out[..., :3, :3] = r
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def rigid_inverse(m: np.ndarray) -> np.ndarray:
    """Inverse of rigid 4x4 matrices (..., 4, 4)."""
    r = np.swapaxes(m[..., :3, :3], -1, -2)
    return rigid(r, -(r @ m[..., :3, 3:])[..., 0])


def forward_kinematics(parents: np.ndarray, rest: np.ndarray, basis: np.ndarray,
                       root: np.ndarray | None = None) -> np.ndarray:
    """Posed world matrices of a bone tree (Blender's pose evaluation).

    ``world[b] = world[parent] @ rest[parent]⁻¹ @ rest[b] @ basis[b]``: each
    bone turns by its ``basis`` in its own rest frame and carries its
    children along.

    Parameters
    ----------
    parents : (B,) int
        Parent of each bone, -1 for a root; parents come before children.
    rest : (B, 4, 4) float
        Rest world matrices.
    basis : (B, 3, 3) float
        Each bone's rotation relative to its rest frame.
    root : (4, 4) float, optional
        A transform applied to the whole skeleton (e.g. moving it onto the
        floor).

    Returns
    -------
    (B, 4, 4) float64
    """
    parents = np.asarray(parents)
    local = rest.copy()
    has_parent = parents >= 0
    local[has_parent] = rigid_inverse(rest[parents[has_parent]]) @ rest[has_parent]
    local = local @ rigid(basis, np.zeros((len(basis), 3)))
    world = np.empty_like(local)
    top = np.eye(4) if root is None else np.asarray(root, np.float64)
    for b, p in enumerate(parents):
        if p >= len(parents) or p >= b:
            raise ValueError("bones must come after their parents")
        world[b] = (world[p] if p >= 0 else top) @ local[b]
    return world


def skin(vertices: np.ndarray, joints: np.ndarray, weights: np.ndarray,
         matrices: np.ndarray) -> np.ndarray:
    """Linear blend skinning.

    Parameters
    ----------
    vertices : (V, 3) float
        Rest (bind) positions.
    joints : (V, K) int
        Bone index of each influence.
    weights : (V, K) float
        Influence weights, rows summing to one.
    matrices : (B, 4, 4) float
        Skinning matrices, ``posed_world @ rest_world⁻¹``.

    Returns
    -------
    (V, 3) float64
    """
    v = np.asarray(vertices, np.float64)
    w = np.asarray(weights, np.float64)
    # Blend the matrices first (V x 3 x 4), then apply once.
    blended = np.einsum("vk,vkij->vij", w, matrices[np.asarray(joints, np.int64)][:, :, :3, :])
    return np.einsum("vij,vj->vi", blended[:, :, :3], v) + blended[:, :, 3]


def sampled_skinning(parents: np.ndarray, rest: np.ndarray, n_poses: int = 128,
                     max_degrees: float = 45.0, seed: int = 0) -> np.ndarray:
    """Skinning matrices of random poses: every bone turned about a random axis.

    Parameters
    ----------
    parents : (B,) int
        Parents first, -1 for the root.
    rest : (B, 4, 4) float
        Rest world matrices of the bones.
    max_degrees : float
        Largest turn of a bone (a T-pose raises the upper arm about 45
        degrees from the rest A-pose).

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


def _rows(weights, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, m) bones and weights of each row of a weight matrix, largest first, m >= k; counts (n,)."""
    w = weights.tocsr() if hasattr(weights, "tocsr") else None
    if w is None:
        dense = np.asarray(weights, np.float64)
        if dense.shape[1] < k:                   # fewer bones than influences: pad
            dense = np.pad(dense, ((0, 0), (0, k - dense.shape[1])))
        m = max(k, int((dense > 0).sum(axis=1).max()))
        order = np.argsort(-dense, axis=1, kind="stable")[:, :m]
        vals = np.take_along_axis(dense, order, axis=1)
        return order, vals, (dense > 0).sum(axis=1)
    w.eliminate_zeros()
    counts = np.diff(w.indptr)
    m = max(k, int(counts.max()))
    rows = np.repeat(np.arange(w.shape[0]), counts)
    order = np.lexsort((-w.data, rows))
    rank = np.arange(len(order)) - np.repeat(w.indptr[:-1], counts)
    bones, vals = np.zeros((w.shape[0], m), np.int64), np.zeros((w.shape[0], m))
    bones[rows[order], rank] = w.indices[order]
    vals[rows[order], rank] = w.data[order]
    return bones, vals, counts


def fit_influences(weights, vertices: np.ndarray, parents: np.ndarray, rest: np.ndarray,
                   k: int = 4, n_poses: int = 128, seed: int = 0,
                   chunk: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's ``k`` skin influences, fitted where it has more than ``k``.

    Keeping the ``k`` largest weights and renormalising drops a different
    bone at neighbouring vertices where several bones meet (the base of the
    neck: neck, spine, clavicle, shoulder, upper arm), so one vertex follows
    a bone and the next does not, and the skin folds there when posed (the
    T-pose's fins). Instead each such vertex gets the ``k`` of its bones and
    the weights (non-negative, summing to one) that best reproduce, in least
    squares over random poses (:func:`sampled_skinning`), where all its
    weights put it. Vertices with ``k`` bones or fewer keep theirs.

    Parameters
    ----------
    weights : (V, B) float array or scipy sparse matrix
        Every bone's weight at every vertex, rows summing to one.
    vertices : (V, 3) float
        The rest body the weights belong to.
    parents : (B,) int
    rest : (B, 4, 4) float
        The skeleton's rest world matrices on that body.

    Returns
    -------
    joints : (V, k) int64
        Bone indices, largest weight first; unused slots are 0 with weight 0.
    weights : (V, k) float64
        Rows sum to one. Where no ``k`` bones fit with non-negative weights,
        the ``k`` largest, renormalised.
    """
    from itertools import combinations

    bones, vals, counts = _rows(weights, k)
    joints, out = bones[:, :k].copy(), vals[:, :k].copy()
    many = np.flatnonzero(counts > k)
    mats = sampled_skinning(parents, rest, n_poses, seed=seed)[:, :, :3, :] if len(many) else None
    v = np.asarray(vertices, np.float64)
    for n in np.unique(counts[many]):
        group = many[counts[many] == n]
        subsets = np.array(list(combinations(range(n), k)))
        for start in range(0, len(group), chunk):
            idx = group[start:start + chunk]
            b, w = bones[idx, :n], vals[idx, :n] / vals[idx, :n].sum(axis=1, keepdims=True)
            m = mats[:, b]                                              # (P, c, n, 3, 4)
            carried = m[..., :3] @ v[idx][None, :, None, :, None] + m[..., 3:]
            carried = carried[..., 0]                                   # (P, c, n, 3)
            # Everything the fit needs is the Gram matrix of the carried
            # positions: |C_S x - C w|^2 = x'G_SS x - 2 x'(G w)_S + w'G w.
            gram = np.einsum("pcia,pcja->cij", carried, carried)
            gw = np.einsum("cij,cj->ci", gram, w)
            best = np.full(len(idx), np.inf)
            ridge = 1e-12 * np.trace(gram, axis1=1, axis2=2)[:, None, None] * np.eye(k)
            for sub in subsets:
                g = gram[:, sub][:, :, sub] + ridge
                kkt = np.zeros((len(idx), k + 1, k + 1))
                kkt[:, :k, :k], kkt[:, :k, k], kkt[:, k, :k] = 2 * g, 1.0, 1.0
                rhs = np.concatenate([2 * gw[:, sub], np.ones((len(idx), 1))], axis=1)
                x = np.linalg.solve(kkt, rhs[..., None])[:, :k, 0]
                err = np.einsum("ci,cij,cj->c", x, g, x) - 2 * np.einsum("ci,ci->c", x, gw[:, sub])
                better = (x >= 0).all(axis=1) & (err < best)
                best[better] = err[better]
                rank = np.argsort(-x[better], axis=1, kind="stable")
                joints[idx[better]] = np.take_along_axis(b[better][:, sub], rank, axis=1)
                out[idx[better]] = np.take_along_axis(x[better], rank, axis=1)
    out /= out.sum(axis=1, keepdims=True)
    joints[out == 0] = 0
    return joints, out
