"""Measures beyond the paper's four: what the averages hide.

Each function documents its definition in full:

===================  ================================================  ==================
metric               definition                                        units
===================  ================================================  ==================
volume ratio         vol(X_k) / vol(X^GT_k) per frame (enclosed        ratio, 1 is right
                     volume, open boundaries capped), mean and worst
bone-length error    mean_k,b | l_k[b] - l^GT_k[b] | / l^GT_k[b]       percent
                     over the bones b between keypoints
foot sliding         mean horizontal step of the predicted foot        units per frame
                     points over the steps where the ground truth
                     keeps them still and near their lowest height
acceleration error   mean_k,v || (X_{k+1} - 2 X_k + X_{k-1}) -         units per frame^2
                     (X^GT_{k+1} - 2 X^GT_k + X^GT_{k-1}) [v] ||
lag                  the time shift s that best lines the predicted    frames (> 0: the
                     velocities up with the ground truth's:            prediction trails)
                     argmax_s sum_k,v <V_k, V^GT_{k-s}> (parabola
                     refined), V the per-frame vertex velocities
dynamic-part error   mean_k,v || (X_k - X^static_k) - (X^GT_k - S_k) ||  units
                     with S the ground truth without soft tissue (or
                     the mean over the soft vertices during fast
                     frames, :func:`dynamic_regions`)
===================  ================================================  ==================

And two that need no ground truth at all, for a character nobody has animated before:

===================  ================================================  ==================
rigid-fit residual   per frame, RMS distance of a vertex subset (a     units of X
                     part that should stay rigid, e.g. a head) from
                     its rest shape best moved onto it (Kabsch)
folded faces         per frame, faces whose normal points against      count
                     the mean normal of the faces around them (turned
                     inside out)
===================  ================================================  ==================

Like L2-dV, foot sliding and the acceleration error are per frame: state the frame rate
(the smf_lite datasets are sampled at 30 frames/s).
"""
from __future__ import annotations

import numpy as np
import torch

from smf_lite.evaluation.metrics import as_float64, paired
from smf_lite.geometry.rotations import kabsch

__all__ = [
    "acceleration_error",
    "bone_length_error",
    "dynamic_part_error",
    "dynamic_regions",
    "enclosed_volume",
    "face_set_centroids",
    "folded_faces",
    "foot_contacts",
    "foot_sliding",
    "lag_frames",
    "rigid_fit_residual",
    "volume_ratios",
]


def _faces(faces, n: int) -> np.ndarray:
    """Validate an (m, 3) integer face array against n vertices; numpy int64."""
    if isinstance(faces, torch.Tensor):
        faces = faces.detach().cpu().numpy()
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise ValueError(
            f"`faces` should be an (m,3) integer array; got shape {F.shape}, dtype {F.dtype}"
        )
    if len(F) and (int(F.min()) < 0 or int(F.max()) >= n):
        raise ValueError(
            f"`faces` indices should lie in [0, {n}); got [{int(F.min())}, {int(F.max())}]"
        )
    return F.astype(np.int64)


def _vertices(x, name: str) -> torch.Tensor:
    """(T, n, 3) or (n, 3) -> float64 (T, n, 3) CPU tensor, finite."""
    X = as_float64(x, name).cpu()
    if X.ndim not in (2, 3) or X.shape[-1] != 3:
        raise ValueError(f"`{name}` should have shape (T, n, 3) or (n, 3); got {tuple(X.shape)}")
    if not torch.isfinite(X).all():
        raise ValueError(f"`{name}` contains NaN or inf")
    return X[None] if X.ndim == 2 else X


def boundary_loops(faces) -> list:
    """Closed boundary loops of a triangle mesh, as lists of directed boundary edges.

    A boundary half-edge (a, b) is an edge of a face whose reverse (b, a) belongs to no
    face. Loops follow the faces' orientation.

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    list of (L, 2) int64 arrays, one per loop (empty list for a closed mesh).

    Raises
    ------
    ValueError if the boundary is not a set of simple loops (a non-manifold boundary
    vertex), which capping cannot handle.
    """
    F = np.asarray(faces, dtype=np.int64)
    half = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])     # (3m, 2)
    have = {(int(a), int(b)) for a, b in half}
    border = [(int(a), int(b)) for a, b in half if (int(b), int(a)) not in have]
    nxt: dict[int, int] = {}
    for a, b in border:
        if a in nxt:
            raise ValueError(f"`faces`: boundary vertex {a} has two outgoing boundary edges "
                             "(non-manifold boundary); the volume cannot be capped")
        nxt[a] = b
    loops, seen = [], set()
    for start in nxt:
        if start in seen:
            continue
        loop, a = [], start
        while a not in seen:
            seen.add(a)
            loop.append((a, nxt[a]))
            a = nxt[a]
            if a not in nxt:
                raise ValueError(f"`faces`: the boundary through vertex {a} does not close")
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def enclosed_volume(vertices, faces) -> np.ndarray:
    """Enclosed volume of a triangle mesh per frame (signed-volume formula, capped).

    vol = sum_f det(x_f0, x_f1, x_f2) / 6 over the faces, which is exact for a closed,
    consistently oriented surface (outward normals: positive volume) and sums over
    connected components. An open mesh is first closed: each boundary loop gets a fan of
    triangles to its vertex centroid in that frame (so the cap moves with the mesh).

    Parameters
    ----------
    vertices : (T, n, 3) or (n, 3) array or tensor
    faces : (m, 3) int array

    Returns
    -------
    (T,) float64 array, in the vertices' units cubed.
    """
    X = _vertices(vertices, "vertices").numpy()
    F = _faces(faces, X.shape[1])
    x0, x1, x2 = X[:, F[:, 0]], X[:, F[:, 1]], X[:, F[:, 2]]
    vol = np.einsum("tfi,tfi->t", x0, np.cross(x1, x2)) / 6.0
    for loop in boundary_loops(F):
        # face edge (a, b) is met by the cap triangle (b, a, c), c the loop's centroid
        c = X[:, loop[:, 0]].mean(1, keepdims=True)                         # (T, 1, 3)
        a, b = X[:, loop[:, 0]], X[:, loop[:, 1]]
        vol = vol + np.einsum("tli,tli->t", b, np.cross(a, np.broadcast_to(c, a.shape))) / 6.0
    return vol


def volume_ratios(pred, gt, faces) -> np.ndarray:
    """Predicted over ground-truth enclosed volume, per frame.

    The mean over frames says whether a method inflates (> 1) or shrinks (< 1) the body on
    average; the minimum is the worst frame ("melting"). See :func:`enclosed_volume`.

    Parameters
    ----------
    pred, gt : (T, n, 3) or (n, 3) arrays or tensors, same topology
    faces : (m, 3) int array

    Returns
    -------
    (T,) float64 array.
    """
    p, g = paired(pred, gt, (3,), "n")
    vp, vg = enclosed_volume(p.cpu(), faces), enclosed_volume(g.cpu(), faces)
    if (np.abs(vg) < 1e-15).any():
        raise ValueError("`gt` encloses no volume in some frame (a flat or open, uncappable mesh)")
    return vp / vg


def face_set_centroids(vertices, faces, face_sets) -> np.ndarray:
    """Points tracked on a surface: the mean of the face centroids of each face set.

    This is how the smf_lite datasets define a keypoint (the centroid of the faces
    annotated for it), so it measures keypoints on any predicted mesh.

    Parameters
    ----------
    vertices : (T, n, 3) or (n, 3) array or tensor
    faces : (m, 3) int array
    face_sets : sequence of P non-empty int arrays of face indices

    Returns
    -------
    (T, P, 3) float64 array (T = 1 for a single mesh).
    """
    X = _vertices(vertices, "vertices").numpy()
    F = _faces(faces, X.shape[1])
    out = []
    for i, fs in enumerate(face_sets):
        fs = np.asarray(fs)
        if fs.ndim != 1 or fs.size == 0 or not np.issubdtype(fs.dtype, np.integer):
            raise ValueError(f"`face_sets[{i}]` should be a non-empty 1D integer array, got "
                             f"shape {fs.shape}, dtype {fs.dtype}")
        if fs.min() < 0 or fs.max() >= len(F):
            raise ValueError(f"`face_sets[{i}]` indices should lie in [0, {len(F)}), got "
                             f"[{fs.min()}, {fs.max()}]")
        out.append(X[:, F[fs].reshape(-1)].mean(1))
    return np.stack(out, axis=1)


def _points_pair(pred, gt, what: str) -> tuple[np.ndarray, np.ndarray]:
    p, g = as_float64(pred, "pred").cpu().numpy(), as_float64(gt, "gt").cpu().numpy()
    for name, x in (("pred", p), ("gt", g)):
        if x.ndim != 3 or x.shape[-1] != 3:
            raise ValueError(f"`{name}` should have shape (T, {what}, 3); got {x.shape}")
        if not np.isfinite(x).all():
            raise ValueError(f"`{name}` contains NaN or inf")
    if p.shape != g.shape:
        raise ValueError(f"`pred` and `gt` should have the same shape; got {p.shape} and {g.shape}")
    return p, g


def bone_length_error(pred, gt, bones) -> float:
    """Mean relative error of bone lengths measured between keypoints, in percent.

    ``100 * mean_k,b | ||p_k[i_b] - p_k[j_b]|| - ||g_k[i_b] - g_k[j_b]|| | / ||g_k[i_b] -
    g_k[j_b]||``: do the limbs of the predicted mesh keep their length? (Keypoints of a
    mesh: :func:`face_set_centroids`.)

    Parameters
    ----------
    pred, gt : (T, K, 3) arrays or tensors, keypoints of the predicted and true meshes
    bones : (B, 2) int array of keypoint index pairs

    Returns
    -------
    float, percent.
    """
    p, g = _points_pair(pred, gt, "K")
    E = np.asarray(bones)
    if E.ndim != 2 or E.shape[1] != 2 or not np.issubdtype(E.dtype, np.integer) or len(E) == 0:
        raise ValueError(f"`bones` should be a non-empty (B, 2) integer array, got shape {E.shape}")
    if E.min() < 0 or E.max() >= p.shape[1]:
        raise ValueError(f"`bones` indices should lie in [0, {p.shape[1]}), got [{E.min()}, {E.max()}]")
    lp = np.linalg.norm(p[:, E[:, 0]] - p[:, E[:, 1]], axis=-1)             # (T, B)
    lg = np.linalg.norm(g[:, E[:, 0]] - g[:, E[:, 1]], axis=-1)
    if (lg < 1e-12).any():
        raise ValueError("`gt` has a bone of zero length")
    return float(100.0 * np.mean(np.abs(lp - lg) / lg))


def foot_contacts(gt, up_axis: int = 2, still_speed: float = 0.005,
                  contact_height: float = 0.03) -> np.ndarray:
    """Steps k -> k+1 where the ground truth keeps a foot point planted.

    Point j is planted over the step when, in the ground truth, its horizontal
    displacement (the components other than ``up_axis``) is below ``still_speed`` and
    its height at both frames is within ``contact_height`` of its own lowest height in
    the sequence.

    Parameters
    ----------
    gt : (T, P, 3) array, ground-truth foot points (e.g. toe and heel keypoints)
    up_axis : int
        Index of the vertical axis (2: z up, as in the smf_lite data).
    still_speed : float
        Units per frame (0.005 m = 0.5 cm per frame, 15 cm/s at 30 frames/s).
    contact_height : float
        Units (0.03 m).

    Returns
    -------
    (T-1, P) bool array.
    """
    g = as_float64(gt, "gt").cpu().numpy()
    if g.ndim != 3 or g.shape[-1] != 3 or g.shape[0] < 2:
        raise ValueError(f"`gt` should have shape (T, P, 3) with T >= 2; got {g.shape}")
    if up_axis not in (0, 1, 2):
        raise ValueError(f"`up_axis` should be 0, 1 or 2, got {up_axis!r}")
    flat = [i for i in range(3) if i != up_axis]
    step = np.linalg.norm(np.diff(g[..., flat], axis=0), axis=-1)          # (T-1, P)
    h = g[..., up_axis] - g[..., up_axis].min(0, keepdims=True)            # (T, P)
    low = h < contact_height
    return (step < still_speed) & low[1:] & low[:-1]


def foot_sliding(pred, gt, up_axis: int = 2, still_speed: float = 0.005,
                 contact_height: float = 0.03, scale: float = 1.0) -> float:
    """Foot sliding: how far predicted feet slide where the ground truth keeps them still.

    The mean horizontal displacement per frame of the predicted foot points over the
    steps that :func:`foot_contacts` marks as planted in the ground truth. The ground
    truth itself slides less than ``still_speed`` there. NaN if no step is planted.

    Parameters
    ----------
    pred, gt : (T, P, 3) arrays or tensors, foot points (e.g. the toe and heel keypoints
        of each foot, measured with :func:`face_set_centroids`)
    up_axis, still_speed, contact_height : see :func:`foot_contacts`
    scale : float
        Multiplies the result (100: centimetres per frame).

    Returns
    -------
    float, units per frame times ``scale``.
    """
    p, g = _points_pair(pred, gt, "P")
    planted = foot_contacts(g, up_axis, still_speed, contact_height)
    if not planted.any():
        return float("nan")
    flat = [i for i in range(3) if i != up_axis]
    step = np.linalg.norm(np.diff(p[..., flat], axis=0), axis=-1)          # (T-1, P)
    return float(step[planted].mean()) * scale


def acceleration_error(pred, gt, scale: float = 1.0) -> float:
    """Mean per-vertex norm of the difference of second differences (accelerations).

    ``mean_k,v || (X_{k+1} - 2 X_k + X_{k-1}) - (X^GT_{k+1} - 2 X^GT_k + X^GT_{k-1}) ||``,
    k = 1 .. T-2, as in VIBE and TCMR. Per frame squared: at 30 frames/s multiply by 900
    for units per second squared.

    Parameters
    ----------
    pred, gt : (T, n, 3) arrays or tensors, T >= 3
    scale : float

    Returns
    -------
    float, units per frame^2 times ``scale``.
    """
    p, g = paired(pred, gt, (3,), "n")
    if p.shape[0] < 3:
        raise ValueError(f"`pred` and `gt` should hold T >= 3 frames for accelerations; got "
                         f"T={p.shape[0]}")
    ap = p[2:] - 2 * p[1:-1] + p[:-2]
    ag = g[2:] - 2 * g[1:-1] + g[:-2]
    return float((ap - ag).norm(dim=-1).mean()) * scale


def lag_frames(pred, gt, max_shift: int = 5) -> float:
    """How many frames the prediction trails the ground truth (negative: it leads).

    The shift s in [-max_shift, max_shift] that maximises the mean inner product of the
    per-frame velocities ``<X_{k+1} - X_k, X^GT_{k+1-s} - X^GT_{k-s}>`` over the frames
    both cover, refined to a fraction of a frame by the parabola through the best integer
    shift and its neighbours. A causal filter on the input shows here as a positive lag; a
    zero-phase one, or none, as about 0.

    Parameters
    ----------
    pred, gt : (T, n, 3) arrays or tensors, T > 2 * max_shift + 2
    max_shift : int, frames

    Returns
    -------
    float, frames.
    """
    p, g = paired(pred, gt, (3,), "n")
    if max_shift < 1:
        raise ValueError(f"max_shift should be >= 1 frame, got {max_shift}")
    if p.shape[0] <= 2 * max_shift + 2:
        raise ValueError(f"`pred` and `gt` should hold more than {2 * max_shift + 2} frames "
                         f"for a lag of up to {max_shift}; got T={p.shape[0]}")
    vp, vg = torch.diff(p, dim=0), torch.diff(g, dim=0)
    n = vp.shape[0]
    shifts = list(range(-max_shift, max_shift + 1))
    score = []
    for s in shifts:  # pred frame k against ground-truth frame k - s
        a, b = (vp[s:], vg[:n - s]) if s >= 0 else (vp[:n + s], vg[-s:])
        score.append(float((a * b).sum(dim=-1).mean()))
    i = int(np.argmax(score))
    if 0 < i < len(shifts) - 1:
        lo, mid, hi = score[i - 1], score[i], score[i + 1]
        curve = lo - 2 * mid + hi
        if curve < 0:
            return float(shifts[i] + 0.5 * (lo - hi) / curve)
    return float(shifts[i])


def dynamic_part_error(pred, gt, skinned, pred_static=None, scale: float = 1.0,
                       where=None) -> float:
    """Error of the predicted dynamic part against the ground truth's dynamic part.

    The ground truth's dynamic part is ``gt - skinned`` (soft tissue: the mesh minus the
    same motion without dynamics). The predicted one is ``pred - pred_static``, where
    ``pred_static`` is the method's own quasi-static prediction (for SMF: the same model
    with its temporal correction off; a per-frame method predicts no dynamic part, so
    its ``pred_static`` is ``pred``). Returns ``mean_k,v || (pred - pred_static) - (gt -
    skinned) ||``.

    Without ``pred_static`` the skinned mesh stands in for it; note that then the skinned
    mesh cancels, ``(pred - skinned) - (gt - skinned) = pred - gt``, and the value equals
    L2-V exactly: only a method's own quasi-static prediction separates the dynamics.

    Parameters
    ----------
    pred, gt, skinned : (T, n, 3) arrays or tensors
    pred_static : (T, n, 3) array or tensor, optional
    scale : float
    where : optional (T, n) boolean mask: the mean over the (frame, vertex) pairs it selects
        (e.g. :func:`dynamic_regions`' soft vertices during fast frames)

    Returns
    -------
    float, units of the vertices times ``scale``.
    """
    p, g = paired(pred, gt, (3,), "n")
    if where is not None:
        where = torch.as_tensor(np.asarray(where, dtype=bool), device=p.device)
        if tuple(where.shape) != tuple(p.shape[:2]):
            raise ValueError(f"`where` should be a (T, n) = {tuple(p.shape[:2])} mask; got "
                             f"{tuple(where.shape)}")
        if not where.any():
            raise ValueError("`where` selects no (frame, vertex) pair")
    s = as_float64(skinned, "skinned")
    ref = s if pred_static is None else as_float64(pred_static, "pred_static")
    for name, x in (("skinned", s), ("pred_static", ref)):
        x = x[None] if x.ndim == 2 else x
        if tuple(x.shape) != tuple(p.shape):
            raise ValueError(f"`{name}` should have the shape of `pred` {tuple(p.shape)}; got "
                             f"{tuple(x.shape)}")
    s = (s[None] if s.ndim == 2 else s).to(p.device)
    ref = (ref[None] if ref.ndim == 2 else ref).to(p.device)
    err = ((p - ref) - (g - s)).norm(dim=-1)
    return float(err.mean() if where is None else err[where].mean()) * scale


def dynamic_regions(gt, skinned, vertex_share: float = 0.1, frame_share: float = 0.2):
    """Where a clip's soft-tissue dynamics act, read from its ground truth alone.

    Soft vertices: the ``vertex_share`` of vertices whose dynamic part ``gt - skinned``
    moves most (RMS over the clip's frames). Fast frames: the ``frame_share`` of frames
    where the skinned body accelerates most (mean over its vertices of the second
    difference's norm), the frames that set soft tissue swinging: a jump's take-off and
    landing, a kick's snap. Both are independent of any method, so every method is scored
    on the same pairs.

    Returns (soft (n,) bool, fast (T,) bool); ``soft[None] & fast[:, None]`` is the (T, n)
    ``where`` of :func:`dynamic_part_error`.
    """
    g, s = (as_float64(x, n).cpu().numpy() for x, n in ((gt, "gt"), (skinned, "skinned")))
    if g.ndim != 3 or g.shape[-1] != 3 or s.shape != g.shape:
        raise ValueError(f"`gt` and `skinned` should both have shape (T, n, 3); got {g.shape} "
                         f"and {s.shape}")
    for name, share in (("vertex_share", vertex_share), ("frame_share", frame_share)):
        if not 0 < share <= 1:
            raise ValueError(f"{name} should lie in (0, 1], got {share!r}")
    if len(g) < 3:
        raise ValueError(f"`gt` should hold T >= 3 frames for accelerations; got T={len(g)}")
    def top(values, share):  # by rank, so ties (a rigid part's zeros) cannot select all
        out = np.zeros(len(values), bool)
        out[np.argsort(-values, kind="stable")[:max(1, round(share * len(values)))]] = True
        return out

    size = np.sqrt(((g - s) ** 2).sum(-1).mean(0))                        # (n,)
    acc = np.zeros(len(s))
    acc[1:-1] = np.linalg.norm(s[2:] - 2 * s[1:-1] + s[:-2], axis=-1).mean(-1)
    acc[0], acc[-1] = acc[1], acc[-2]
    return top(size, vertex_share), top(acc, frame_share)


def rigid_fit_residual(vertices, rest, subset) -> np.ndarray:
    """How far a part that should move rigidly is from moving rigidly, per frame.

    For each frame, the rest positions of ``subset`` are moved onto the frame's by the best
    rotation and translation (Kabsch, least squares, no scaling) and the RMS distance that
    remains is reported: 0 for a part that only turned and moved, the size of the bend or
    squash otherwise.

    Parameters
    ----------
    vertices : (T, n, 3) or (n, 3) array or tensor
    rest : (n, 3) array, the rest mesh
    subset : (k,) int indices or (n,) bool mask, at least 3 vertices

    Returns
    -------
    (T,) float64 array, units of the vertices.
    """
    X = _vertices(vertices, "vertices").numpy()
    R0 = _vertices(rest, "rest").numpy()
    if R0.shape != (1,) + X.shape[1:]:
        raise ValueError(f"`rest` should have shape {X.shape[1:]}; got {R0.shape[1:]}")
    idx = np.asarray(subset)
    if idx.dtype == bool:
        if idx.shape != (X.shape[1],):
            raise ValueError(f"`subset` as a mask should have shape ({X.shape[1]},); got {idx.shape}")
        idx = np.flatnonzero(idx)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or idx.size < 3:
        raise ValueError(f"`subset` should hold at least 3 vertex indices; got shape {idx.shape}, "
                         f"dtype {idx.dtype}")
    if idx.min() < 0 or idx.max() >= X.shape[1]:
        raise ValueError(f"`subset` indices should lie in [0, {X.shape[1]}); got "
                         f"[{idx.min()}, {idx.max()}]")
    A = R0[0, idx] - R0[0, idx].mean(0)                      # (k, 3)
    B = X[:, idx] - X[:, idx].mean(1, keepdims=True)          # (T, k, 3)
    R = kabsch(torch.from_numpy(A), torch.from_numpy(B)).numpy()   # (T, 3, 3), A R^T ~ B
    return np.sqrt(((A @ R.transpose(0, 2, 1) - B) ** 2).sum(-1).mean(-1))


def folded_faces(vertices, faces) -> np.ndarray:
    """Faces folded over onto their neighbours, per frame.

    A face is folded when its normal points against the area-weighted mean normal of all
    faces that share a vertex with it (itself included): a triangle turned inside out
    against its neighbourhood. A crease between two intact sheets is not counted, however
    sharp (the face's own side outweighs the rest of its ring). A smooth closed surface has
    none; compare with the rest mesh's count, since thin features can already count.

    Parameters
    ----------
    vertices : (T, n, 3) or (n, 3) array or tensor
    faces : (m, 3) int array

    Returns
    -------
    (T,) int64 array.
    """
    import scipy.sparse

    X = _vertices(vertices, "vertices").numpy()
    F = _faces(faces, X.shape[1])
    T, n = X.shape[:2]
    m = len(F)
    N = np.cross(X[:, F[:, 1]] - X[:, F[:, 0]], X[:, F[:, 2]] - X[:, F[:, 0]])  # (T, m, 3)
    A = scipy.sparse.csr_matrix((np.ones(3 * m), (F.ravel(), np.repeat(np.arange(m), 3))),
                                shape=(n, m))                                  # vertex x face
    ring = ((A.T @ A) > 0).astype(np.float64)                       # faces sharing a vertex
    mean = (ring @ N.transpose(1, 0, 2).reshape(m, -1)).reshape(m, T, 3).transpose(1, 0, 2)
    return (np.einsum("tfi,tfi->tf", N, mean) < 0).sum(1).astype(np.int64)
