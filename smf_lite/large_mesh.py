"""A user's character at an artist's size: prepare it once, then animate it fast.

f_D predicts one Jacobian per face; on a 20k-80k-vertex character running it on every
face is slow and takes gigabytes (``benchmarks/large_mesh.py`` measures how much).
:func:`prepare_large` instead decimates the mesh to the learning resolution
(:func:`smf_lite.geometry.coarse_mesh`), prepares the model on that coarse mesh and the
coarse-to-fine Poisson solve on the user's mesh (:class:`smf_lite.geometry.FineMesh`)::

    context, fine, info = prepare_large(model, V, F)
    X = model.animate(V, F, keypoints, context=context, fine=fine)   # (T, n, 3), V's order

``benchmarks/large_mesh.py`` measures speed, memory and the quality cost against f_D on
every face.
"""
from __future__ import annotations

import time

from smf_lite.geometry.coarse import LEARNING_FACES, coarse_mesh
from smf_lite.geometry.fine import FineMesh
from smf_lite.geometry.mesh import validate_mesh

__all__ = ["LEARNING_FACES", "prepare_large"]


def prepare_large(model, vertices, faces, *, n_faces: int = LEARNING_FACES,
                  every_face: bool = False, rest_keypoints=None):
    """Prepare ``model`` (an :class:`smf_lite.models.SMF`) for a mesh of any size.

    Parameters
    ----------
    model : SMF
    vertices : (n, 3) array or tensor, the character's rest pose (metres)
    faces : (m, 3) int array or tensor
    n_faces : int, default :data:`LEARNING_FACES`
        Face budget of the coarse mesh f_D runs on.
    every_face : bool
        Run f_D on every face of the mesh instead (slow on large meshes; the reference).
    rest_keypoints : (K, 3) array, optional
        The keypoints located on the character, for a model on the keypoint rig
        (``model.needs_rest_keypoints``); the coarse mesh shares them.

    Returns
    -------
    context : MeshContext, ``model.prepare`` of the coarse mesh (of the mesh itself when
        ``every_face`` or when it has at most ``n_faces`` faces)
    fine : FineMesh or None (None when f_D runs on the mesh itself)
    info : dict with ``vertices``, ``fine_faces`` (m), ``coarse_faces`` (faces f_D runs
        on), ``every_face`` (bool: whether f_D runs on the mesh itself),
        ``undecimated_faces`` (faces of parts that could not be decimated, see
        :class:`~smf_lite.geometry.CoarseMesh`), ``seconds`` (the whole preparation) and
        ``seconds_coarse``, ``seconds_context``, ``seconds_fine``.

    Pass ``context=context, fine=fine`` to ``model.animate(vertices, faces, keypoints,
    ...)``: the result is (T, n, 3) on the user's vertices, in their order.
    """
    if not isinstance(every_face, bool):
        raise TypeError(f"prepare_large: every_face should be True or False, got {every_face!r}")
    t0 = time.perf_counter()
    info = {"seconds_coarse": 0.0, "seconds_fine": 0.0, "undecimated_faces": 0}
    if every_face:
        V, F = validate_mesh(vertices, faces, allow_nonmanifold=True)
        coarse = None
    else:
        coarse = coarse_mesh(vertices, faces, n_faces)   # validates; small meshes unchanged
        info["undecimated_faces"] = coarse.undecimated_faces
        V, F = None, None
        if coarse.face_parent.shape[0] <= n_faces:   # returned unchanged: no fine solve
            V, F, coarse = coarse.vertices, coarse.faces, None
    info["seconds_coarse"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    if coarse is None:
        context, fine = model.prepare(V, F, rest_keypoints), None
        info["seconds_context"] = time.perf_counter() - t1
    else:
        context = model.prepare(coarse.vertices, coarse.faces, rest_keypoints)
        info["seconds_context"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        fine = FineMesh.prepare(vertices, faces, coarse.face_parent, coarse.vertices,
                                coarse.faces)
        info["seconds_fine"] = time.perf_counter() - t2
    n_fine = int(getattr(faces, "shape", (len(faces),))[0])
    info.update(vertices=int(getattr(vertices, "shape", (len(vertices),))[0]),
                fine_faces=n_fine, coarse_faces=int(context.n_faces),
                every_face=fine is None, seconds=time.perf_counter() - t0)
    return context, fine, info
