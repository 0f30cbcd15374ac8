"""Reading keypoint motions and keypoint annotations from files.

A motion is (T, K, D) keypoints over time in a checkpoint's order
(``SMF.config.keypoint_names``; ``python -m smf_lite animate --list-keypoints`` prints it),
stored as ``.npy``, ``.npz`` (the array ``keypoints``, or its only array) or ``.json``
(``{"names": [...K names...], "keypoints": [[[x, y, z], ...K...], ...T...]}``; with names,
the columns are put into the checkpoint's order, so any order works).

3D keypoints get the same units and up-axis treatment as meshes (:mod:`smf_lite.io.meshes`),
with flags of their own (``--keypoint-units``, ``--keypoint-up``: a mesh in centimetres
often comes with a motion in metres): the up axis is the one the pelvis -> head direction
of the first frame points along (when the layout has those names), the units follow from
the height of the first frame. A motion that cannot be a skeleton is refused or warned
about, with the fix (:func:`check_skeleton`): whole numbers read as metres (keypoints
truncated to integers), all keypoints of a frame at one point, a skeleton a few
centimetres or tens of metres tall, bones that change length from frame to frame.
:func:`match_mesh_and_motion` then checks that the skeleton fits the character: their
heights must agree, and where a unit (the mesh's or the keypoints') was guessed this
picks it (inches against centimetres).

Annotations, which place the keypoints on a rest mesh, are :mod:`smf_lite.io.annotation`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from smf_lite.io.annotation import (  # also importable from here
    ANNOTATION_FORMAT,
    fit_motion_to_rest,
    load_annotation,
    save_annotation,
)
from smf_lite.io.meshes import (
    PLAUSIBLE_HEIGHT,
    UP_AXES,
    InputError,
    LoadedMesh,
    resolve_units,
    up_rotation,
)
from smf_lite.units import CM_PER_M, UNITS

__all__ = ["ANNOTATION_FORMAT", "HEIGHT_CHAIN", "HUMANOID_BONES", "check_skeleton",
           "fit_motion_to_rest", "load_annotation", "load_keypoints", "match_mesh_and_motion",
           "save_annotation", "skeleton_height"]

HUMANOID_BONES = (
    ("pelvis", "spine"), ("spine", "chest"), ("chest", "neck"), ("neck", "head"),
    ("chest", "shoulder.L"), ("shoulder.L", "elbow.L"), ("elbow.L", "wrist.L"),
    ("wrist.L", "hand.L"), ("pelvis", "hip.L"), ("hip.L", "knee.L"), ("knee.L", "ankle.L"),
    ("ankle.L", "toe.L"), ("ankle.L", "heel.L"),
    ("chest", "shoulder.R"), ("shoulder.R", "elbow.R"), ("elbow.R", "wrist.R"),
    ("wrist.R", "hand.R"), ("pelvis", "hip.R"), ("hip.R", "knee.R"), ("knee.R", "ankle.R"),
    ("ankle.R", "toe.R"), ("ankle.R", "heel.R"),
)
"""A humanoid bone tree as (parent keypoint, child keypoint) name pairs: 22 bones over
23 keypoints, rooted at ``pelvis``, every bone after its parent's. ``.L`` is the body's own
left."""

KEYPOINT_SUFFIXES = (".npy", ".npz", ".json")


def _read_array(path: Path, name: str):
    """(array, names or None) from a .npy / .npz / .json file."""
    suffix = path.suffix.lower()
    names = None
    try:
        if suffix == ".npy":
            with open(path, "rb") as fh:
                if fh.read(6) != b"\x93NUMPY":
                    raise InputError(f"{name} {path}: not a NumPy .npy file (no .npy header); "
                                     "save (T, K, D) keypoints with numpy.save")
            arr = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                keys = list(z.keys())
                if "keypoints" in keys:
                    arr = z["keypoints"]
                elif len(keys) == 1:
                    arr = z[keys[0]]
                else:
                    raise InputError(f"{name} {path}: the .npz holds {keys}; expected an array "
                                     "named 'keypoints' (or a single array)")
                if "names" in keys:
                    names = [str(n) for n in z["names"].tolist()]
        else:
            data = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(data, dict) or "keypoints" not in data:
                raise InputError(f"{name} {path}: expected a JSON object with a 'keypoints' "
                                 "list (T, K, D), and optionally 'names'")
            arr = np.asarray(data["keypoints"], dtype=np.float64)
            if data.get("names") is not None:
                names = [str(n) for n in data["names"]]
    except InputError:
        raise
    except Exception as exc:  # numpy/json raise many types for a damaged or foreign file
        text = " ".join(str(exc).split())[:120] or type(exc).__name__
        raise InputError(f"{name} {path}: could not read it as a {suffix} keypoint file "
                         f"((T, K, D) numbers expected; {text})") from exc
    return arr, names


def load_keypoints(path, *, names=None, dim: int = 3, units: str = "auto", up: str = "auto",
                   name: str = "--keypoints", units_flag: str = "--keypoint-units",
                   up_flag: str = "--keypoint-up", n_keypoints: int | None = None,
                   info: dict | None = None):
    """Read a keypoint motion and bring 3D keypoints to metres, z up.

    Parameters
    ----------
    path : str or Path
        ``.npy``, ``.npz`` or ``.json`` (see the module docstring).
    names : sequence of str, optional
        The model's keypoint order (length K). Used to reorder a named JSON/NPZ, to check K
        and to find the pelvis and head for the up axis.
    dim : {2, 3}
        D the model expects. 2D keypoints (pixels) are returned as they are.
    units : {"auto", "m", "cm", "mm", "in"}
    up : {"auto", "z", "y", "x", "-z", "-y", "-x"}
    name : str
        The argument the path came from, for messages.
    units_flag, up_flag : str
        The arguments ``units`` and ``up`` came from, for messages.
    n_keypoints : int, optional
        K the model expects, for a model without ``names``.
    info : dict, optional
        Receives ``units`` (the unit used for 3D keypoints) and ``units_detected``
        (whether it was a guess), for :func:`match_mesh_and_motion`.

    Returns
    -------
    keypoints : (T, K, D) float32 array (metres, z up for D = 3)
    warnings : list of str (one line per guess, per given value the motion contradicts,
        per doubt of :func:`check_skeleton`)

    Raises
    ------
    InputError
        A missing or unreadable file, a wrong shape, K or D, no frames, non-numbers,
        NaN/inf, missing names, bad ``units``/``up``, a motion that is no skeleton
        (:func:`check_skeleton`).
    """
    path = Path(path)
    if units != "auto" and units not in UNITS:
        raise InputError(f"{units_flag} should be auto or one of {', '.join(UNITS)}, got "
                         f"{units!r}")
    if up != "auto" and up not in UP_AXES:
        raise InputError(f"{up_flag} should be auto or one of {', '.join(UP_AXES)}, got "
                         f"{up!r}")
    if not path.exists():
        raise InputError(f"{name} {path}: no such file")
    if not path.is_file():
        raise InputError(f"{name} {path}: is not a file (a keypoint file is expected)")
    if path.suffix.lower() not in KEYPOINT_SUFFIXES:
        raise InputError(f"{name} {path}: unknown keypoint file type {path.suffix or '(none)'!r}"
                         f"; expected one of {', '.join(KEYPOINT_SUFFIXES)}")
    arr, file_names = _read_array(path, name)
    K = len(names) if names is not None else n_keypoints
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{name} {path}: keypoints should be numbers, got dtype {arr.dtype}")
    if arr.ndim != 3:
        raise InputError(f"{name} {path}: keypoints should have shape (T, K, D) = "
                         f"(T, {K or 'K'}, {dim}), got {arr.shape}")
    if arr.shape[0] < 1:
        raise InputError(f"{name} {path}: has no frames (shape {arr.shape})")
    if file_names is not None and names is not None:
        if len(file_names) != arr.shape[1]:
            raise InputError(f"{name} {path}: {len(file_names)} names for {arr.shape[1]} "
                             "keypoints per frame")
        missing = [n for n in names if n not in file_names]
        if missing:
            raise InputError(f"{name} {path}: lacks the keypoints {missing} (the model needs "
                             f"all of {list(names)})")
        arr = arr[:, [file_names.index(n) for n in names]]
    if K is not None and arr.shape[1] != K:
        raise InputError(f"{name} {path}: has K = {arr.shape[1]} keypoints per frame, the "
                         f"model expects K = {K}"
                         + (f" in the order {list(names)}" if names is not None else ""))
    if arr.shape[2] != dim:
        raise InputError(f"{name} {path}: has D = {arr.shape[2]} values per keypoint, the "
                         f"model expects D = {dim}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        t, k, _ = np.argwhere(~np.isfinite(arr))[0]
        raise InputError(f"{name} {path}: NaN or inf at frame {t}, keypoint {k}; finite "
                         "values expected")
    warnings = []
    if dim == 3:
        label = f"{name} {path.name}"
        raw = arr
        arr, warnings, units_used = _to_model_frame(arr, names, units, up, label, units_flag,
                                                    up_flag)
        if info is not None:
            info.update(units=units_used, units_detected=units == "auto")
        warnings += check_skeleton(arr, names, label=label, units=units_used,
                                   whole_numbers=bool(np.all(raw == np.round(raw))),
                                   units_flag=units_flag)
    return arr.astype(np.float32), warnings


def _head_direction(arr, names):
    """The axis ("z", "-y", ...) the pelvis -> head direction of frame 0 points along, or
    None when the layout has no such names or they coincide."""
    if names is None or "pelvis" not in names or "head" not in names:
        return None
    d = arr[0, list(names).index("head")] - arr[0, list(names).index("pelvis")]
    if np.abs(d).max() == 0:
        return None
    axis = int(np.argmax(np.abs(d)))
    return ("-" if d[axis] < 0 else "") + "xyz"[axis]


def _to_model_frame(arr, names, units, up, label, units_flag, up_flag):
    warnings = []
    detected_up = _head_direction(arr, names)
    if up == "auto":
        up_used = detected_up or "z"
        if up_used != "z":
            warnings.append(f"{label}: the head is above the pelvis along {up_used}, "
                            f"taken as {up_used}-up and turned to z-up; pass {up_flag} z to "
                            "keep it as it is")
    else:
        up_used = up
        if detected_up is not None and detected_up != up:
            warnings.append(f"{label}: {up_flag} {up} as given, but the head is above the "
                            f"pelvis along {detected_up} (detected: {detected_up}-up); as "
                            "given the skeleton is laid down or upside down")
    R = up_rotation(up_used)
    arr = arr @ R.T
    height = float(np.ptp(arr[0, :, 2]))
    units_used, notes = resolve_units(height, units, label, units_flag, noun="the skeleton")
    warnings += notes
    return arr * UNITS[units_used], warnings, units_used


HEIGHT_CHAIN = (("heel.L", "ankle.L"), ("ankle.L", "knee.L"), ("knee.L", "hip.L"),
                ("hip.L", "pelvis"), ("pelvis", "spine"), ("spine", "chest"),
                ("chest", "neck"), ("neck", "head"))
"""Bones from the heel to the head: their summed length is a skeleton's standing height
whatever the pose (on the dataset's bodies 0.99 to 1.02 times the rest mesh's height)."""

COLLAPSED = 0.05
"""A frame whose keypoints all lie within this fraction of the clip's usual spread of one
point is refused (a frame written before being filled in)."""

BONE_CHANGE = (0.5, 0.08)
"""A bone whose length leaves its median by more than this fraction and more than this
many metres in some frame is reported: a keypoint that jumps to another joint (clean
motion capture stays within 7%; 1 cm of noise on each coordinate moves a bone's length
by up to about 5 cm over a clip)."""


def _has_height_chain(names) -> bool:
    """Whether a keypoint layout names every bone of :data:`HEIGHT_CHAIN`."""
    names = list(names or [])
    return all(a in names and b in names for a, b in HEIGHT_CHAIN)


def skeleton_height(keypoints, names=None) -> float:
    """A (T, K, 3) motion's standing height in its units: the median summed length of
    :data:`HEIGHT_CHAIN` when the layout has those names, else frame 0's vertical extent."""
    X = np.asarray(keypoints, dtype=np.float64)
    names = list(names) if names is not None else []
    if _has_height_chain(names):
        lengths = [np.linalg.norm(X[:, names.index(a)] - X[:, names.index(b)], axis=-1)
                   for a, b in HEIGHT_CHAIN]
        return float(np.median(np.sum(lengths, axis=0)))
    return float(np.ptp(X[0, :, 2]))


def check_skeleton(keypoints, names=None, *, label: str = "keypoints", units: str = "m",
                   whole_numbers: bool = False, units_flag: str = "--keypoint-units") -> list:
    """Refuse a (T, K, 3) motion (metres, z up) that cannot be a skeleton; warn where it
    is doubtful. ``whole_numbers``: the file held only whole numbers (in ``units``).

    Returns the warnings (one line each); raises InputError naming ``label`` and the fix.
    """
    X = np.asarray(keypoints, dtype=np.float64)
    lo, hi = PLAUSIBLE_HEIGHT
    height = skeleton_height(X, names)
    wrong_size = (f"{label}: the skeleton is {height:.3g} m tall as read in {units}; a "
                  f"character of {lo:g} to {hi:g} m is expected: pass {units_flag} with the "
                  "file's unit (m, cm, mm, in)")
    if height > hi * 4:  # a unit read as too large comes first: whole millimetres, say
        raise InputError(wrong_size)
    if whole_numbers and units == "m":
        raise InputError(f"{label}: every value is a whole number of metres (e.g. "
                         f"{X[0, 0].round(3).tolist()}): the keypoints look truncated to "
                         "integers; save them as floats (or in cm/mm, then the whole numbers "
                         "are fine)")
    spread = np.linalg.norm(X - X.mean(1, keepdims=True), axis=-1).max(1)       # (T,)
    t = int(np.argmin(spread))
    if spread[t] <= COLLAPSED * max(float(np.median(spread)), 1e-6 * np.abs(X).max(), 1e-12):
        raise InputError(f"{label}: frame {t}'s {X.shape[1]} keypoints all lie within "
                         f"{spread[t] * CM_PER_M:.2g} cm of one point; a skeleton is expected "
                         "(were they written before being filled in?)")
    if height < lo / 4:
        raise InputError(wrong_size)
    warnings = []
    if not (lo <= height <= hi):
        warnings.append(f"{label}: the skeleton is {height:.3g} m tall as read in {units}; "
                        f"if that is not its size pass {units_flag}")
    names = list(names) if names is not None else []
    bones = [(a, b) for a, b in HUMANOID_BONES if a in names and b in names]
    for a, b in bones:
        L = np.linalg.norm(X[:, names.index(a)] - X[:, names.index(b)], axis=-1)
        median = float(np.median(L))
        change = np.abs(L - median)
        t = int(np.argmax(change))
        if median < 1e-3:
            warnings.append(f"{label}: {a} and {b} are at one point in most frames (a "
                            "collapsed joint); check how the keypoints were made")
        elif change[t] > max(BONE_CHANGE[0] * median, BONE_CHANGE[1]):
            warnings.append(f"{label}: bone {a}-{b} is {L[t] * CM_PER_M:.3g} cm long at frame "
                            f"{t} and {median * CM_PER_M:.3g} cm in most frames: a mislabelled or "
                            "jumping keypoint? (smoothing the keypoints or fixing that frame "
                            "helps)")
            break
    return warnings


def match_mesh_and_motion(mesh: LoadedMesh, keypoints, names=None, *,
                          keypoint_units: str | None = None, mesh_flag: str = "--mesh",
                          units_flag: str = "--units",
                          keypoint_units_flag: str = "--keypoint-units",
                          fix: str = "--annotation") -> tuple[LoadedMesh, np.ndarray, list]:
    """Check that a motion's skeleton fits a character (SMF reads the keypoints as they
    are, so they must lie on the mesh): their standing heights must agree within
    :data:`HEIGHT_RATIO`. Where a unit was guessed (the mesh's, ``mesh.units_detected``, or
    the keypoints', ``keypoint_units``) and another unit of that input makes them agree,
    that unit is taken, if the character then stands 0.2 to 4 m tall
    (:data:`~smf_lite.io.meshes.PLAUSIBLE_HEIGHT`): the way inches are told from
    centimetres. (Both in inches and both read as centimetres agree with each other: the
    guesses' warnings name inches.)

    Parameters
    ----------
    mesh : LoadedMesh (metres, z up)
    keypoints : (T, K, 3) array, metres, z up
    names : the K keypoint names; a layout without :data:`HEIGHT_CHAIN`'s names is not
        checked
    keypoint_units : the unit the keypoints were read in when it was a guess, else None

    Returns
    -------
    (mesh, keypoints, warnings): the mesh or the keypoints possibly in another unit.
    Raises InputError naming both heights and the fix when they differ beyond twice
    :data:`HEIGHT_RATIO`'s bounds.
    """
    keypoints = np.asarray(keypoints)
    if not _has_height_chain(names):
        return mesh, keypoints, []  # not a humanoid layout: no standing height to compare
    kp_height = skeleton_height(keypoints, names)
    mesh_height = float(np.ptp(mesh.vertices[:, 2]))
    lo, hi = HEIGHT_RATIO
    ratio = kp_height / max(mesh_height, 1e-12)
    if lo <= ratio <= hi:
        return mesh, keypoints, []
    label = f"{mesh_flag} {mesh.path.name if mesh.path else 'mesh'}"
    revisions = []  # (|log ratio|, which, unit): revisions that agree at a plausible size
    plausible = PLAUSIBLE_HEIGHT[0] <= mesh_height <= PLAUSIBLE_HEIGHT[1]
    for unit in UNITS:
        if mesh.units_detected and unit != mesh.units:
            h = mesh_height / mesh.scale * UNITS[unit]
            if lo <= kp_height / h <= hi and PLAUSIBLE_HEIGHT[0] <= h <= PLAUSIBLE_HEIGHT[1]:
                revisions.append((abs(np.log(kp_height / h)), "mesh", unit))
        if keypoint_units is not None and unit != keypoint_units and plausible:
            k = kp_height / UNITS[keypoint_units] * UNITS[unit]
            if lo <= k / mesh_height <= hi:
                revisions.append((abs(np.log(k / mesh_height)), "keypoints", unit))
    if revisions:
        _, which, unit = min(revisions)
        if which == "mesh":
            h = mesh_height / mesh.scale * UNITS[unit]
            note = (f"{label}: {mesh_height / mesh.scale:.4g} units tall, taken as {unit} "
                    f"({h:.2f} m) to fit the keypoints' {kp_height:.2f} m skeleton; pass "
                    f"{units_flag} to choose")
            return mesh.with_units(unit), keypoints, [note]
        factor = UNITS[unit] / UNITS[keypoint_units]
        note = (f"the keypoints: a {kp_height / UNITS[keypoint_units]:.4g}-unit skeleton, "
                f"taken as {unit} ({kp_height * factor:.2f} m) to fit {label} "
                f"({mesh_height:.2f} m); pass {keypoint_units_flag} to choose")
        return mesh, (keypoints * factor).astype(keypoints.dtype), [note]
    text = (f"{label}: the character is {mesh_height:.3g} m tall ({mesh.units}) and the "
            f"keypoints' skeleton {kp_height:.3g} m: the keypoints must lie on this "
            f"character; check {units_flag} and {keypoint_units_flag}, or fit the motion "
            f"to the character with {fix} (auto, or the character's own keypoints)")
    if ratio < lo / 2 or ratio > hi * 2:
        raise InputError(text)
    return mesh, keypoints, [text]


HEIGHT_RATIO = (0.6, 1.6)
"""Skeleton height over character height that :func:`match_mesh_and_motion` accepts (the
dataset's bodies: 0.99 to 1.02; a big-headed cartoon is lower)."""
