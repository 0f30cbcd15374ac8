"""Reading a user's character mesh: any common format, the file's vertex order, a repair
report, units and up-axis.

SMF works in metres with z up (the training bodies face -y). A mesh from a modelling tool
is often in centimetres, y up (glTF, Maya, Blender's OBJ exporter default), carries UV
coordinates that split vertices along texture seams, or has coincident, degenerate or
sliver triangles. :func:`load_mesh` turns any such file into the mesh SMF needs and keeps
a map back to the file:

1. **Order-preserving read** (trimesh, ``process=False, maintain_order=True``): the
   vertices are the file's vertices, in the file's order. A UV seam does not split the
   surface (trimesh's default OBJ read duplicates every seam vertex, which opens the seam
   once the two copies move apart).
2. **Repair** (:mod:`smf_lite.io.repair`, reported in :class:`RepairReport`): coincident vertices are merged (an STL
   stores every triangle's corners separately), faces that repeat a vertex, have zero
   area or are slivers (quality below ``sliver_quality``; their huge cotangent weights
   break the Laplacian's factorisation) and duplicated faces are dropped, and vertices no
   face uses are left out of the computation. Every file vertex keeps a place: it is
   mapped to the repaired vertex it was merged into, or (unreferenced) follows its
   nearest repaired vertex.
3. **Units and up-axis**: read from the flags, or detected from the shape. The up axis of
   a standing character is its tallest direction among y and z (x is left-right in both
   conventions); a height of 5 to 500 units reads as centimetres, above 500 as millimetres.
   Every guess is returned as a one-line warning that says which flag overrides it, and so
   is a given value that the shape contradicts (an up axis the character is not tall
   along, a unit that makes it shorter than 20 cm or taller than 4 m). Inches cannot be
   told from centimetres by the height alone (a 1.5 m person is 59 in, a 0.59 m one
   59 cm): :func:`smf_lite.io.keypoints.match_mesh_and_motion` settles it with the
   keypoints' skeleton, which has to fit the character.

:meth:`LoadedMesh.to_file` maps animated vertices (T, n, 3), in metres and z up, back to
the file: (T, N, 3) in the file's units, axes and vertex order, one row per file vertex.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from smf_lite.io.errors import InputError, one_line
from smf_lite.io.repair import RepairReport, repair_mesh
from smf_lite.units import UNITS

__all__ = [
    "MESH_SUFFIXES",
    "PLAUSIBLE_HEIGHT",
    "UNITS",
    "UP_AXES",
    "InputError",
    "LoadedMesh",
    "RepairReport",
    "detect_units",
    "implausible_units",
    "load_mesh",
    "one_line",
    "read_mesh_file",
    "resolve_units",
    "up_rotation",
]

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
"""File types :func:`load_mesh` reads (through trimesh)."""


UNITS_GUESS = " units tall, taken as "
"""The words of :func:`load_mesh`'s units guess, which :meth:`LoadedMesh.with_units`
withdraws when the guess is revised."""

PLAUSIBLE_HEIGHT = (0.2, 4.0)
"""Heights (metres) of a character or a skeleton that a unit may give without a warning."""

UP_AXES = ("z", "y", "x", "-z", "-y", "-x")
"""Up axes a file may use; SMF's own is ``z``."""


def implausible_units(height: float, units: str, detected: str):
    """A warning's middle part when ``units`` given by hand make something ``height`` file
    units tall implausible (outside :data:`PLAUSIBLE_HEIGHT`) and the detected units do
    not, else None."""
    lo, hi = PLAUSIBLE_HEIGHT
    given, guess = height * UNITS[units], height * UNITS[detected]
    if units != detected and not (lo <= given <= hi) and lo <= guess <= hi:
        return (f"{height:.4g} units tall: {given:.3g} m in {units} as given, {guess:.3g} m "
                f"in {detected} as detected")
    return None


def resolve_units(height: float, units: str, label: str, flag: str, noun: str = "it"):
    """The unit of a file whose character (``noun``) is ``height`` file units tall:
    ``units`` as given, with a warning when that makes it implausible and the detected
    unit would not (:func:`implausible_units`), or for ``"auto"`` the detected unit
    (:func:`detect_units`), with a warning that says what was guessed and which values
    of ``flag`` override it. Returns (unit, warnings)."""
    detected = detect_units(height)
    if units != "auto":
        clash = implausible_units(height, units, detected)
        return units, ([f"{label}: {flag} {units} as given, but {noun} is {clash}"]
                       if clash else [])
    if detected == "cm":
        note = (f"{label}: {height:.4g}{UNITS_GUESS}cm ({height * UNITS['cm']:.2f} m); pass "
                f"{flag} in if inches ({height * UNITS['in']:.2f} m), {flag} m if metres")
    elif detected != "m":
        note = (f"{label}: {height:.4g}{UNITS_GUESS}{detected} "
                f"({height * UNITS[detected]:.2f} m); pass {flag} m if it really is "
                f"{height:.4g} m tall")
    elif height < 0.05:
        note = (f"{label}: only {height:.3g} units tall; if these are not metres pass "
                f"{flag} (cm or mm)")
    else:
        return detected, []
    return detected, [note]


def up_rotation(up: str) -> np.ndarray:
    """Rotation (3, 3) that takes a file whose up axis is ``up`` to SMF's z-up frame.

    For ``"y"`` (y up, front +z, as in glTF) it is (x, y, z) -> (x, -z, y), so the file's
    front faces SMF's -y. Every matrix is a proper rotation (determinant +1).
    """
    R = {
        "z": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "y": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
        "x": [[0, 0, -1], [0, 1, 0], [1, 0, 0]],
        "-z": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
        "-y": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
        "-x": [[0, 0, 1], [0, 1, 0], [-1, 0, 0]],
    }
    if up not in R:
        raise InputError(f"up axis should be one of {', '.join(UP_AXES)}, got {up!r}")
    return np.asarray(R[up], dtype=np.float64)


def detect_units(height: float) -> str:
    """Guess the units of a character ``height`` units tall: m, cm (5 to 500) or mm (> 500).

    A person is 0.5 to 2.5 m tall; 5 to 500 units is far more likely a body in centimetres
    than a 5 m giant, and above 500 millimetres. Inches are never guessed from a height
    alone (see :func:`smf_lite.io.keypoints.match_mesh_and_motion`).
    """
    if height > 500.0:
        return "mm"
    if height > 5.0:
        return "cm"
    return "m"


@dataclasses.dataclass
class LoadedMesh:
    """A character mesh ready for SMF, with the map back to its file.

    Attributes
    ----------
    vertices : (n, 3) float64 array
        Repaired rest vertices in metres, z up (SMF's frame).
    faces : (m, 3) int64 array
        Repaired faces into ``vertices``.
    file_vertices : (N, 3) float64 array
        The file's vertices as read (its units and axes, its order).
    file_faces : (M, 3) int64 array
        The file's faces as read.
    vertex_map : (N,) int64 array
        Repaired vertex of every file vertex.
    vertex_offset : (N, 3) float64 array
        Rest offset (metres, z up) of each file vertex from its repaired vertex: zero for
        used and merged vertices, the distance to the nearest used vertex for unreferenced
        ones (they move rigidly with it, by translation).
    scale : float
        Metres per file unit.
    rotation : (3, 3) float64 array
        File axes -> SMF's z-up axes.
    units, up : str
        The units and up axis used (given or detected).
    units_detected : bool
        True when ``units`` is a guess (``units="auto"``), which
        :func:`smf_lite.io.keypoints.match_mesh_and_motion` may revise.
    report : RepairReport
    warnings : list of str
        One line per guess (units, up axis) or repair, for the user to read.
    path : Path or None
    """

    vertices: np.ndarray
    faces: np.ndarray
    file_vertices: np.ndarray
    file_faces: np.ndarray
    vertex_map: np.ndarray
    vertex_offset: np.ndarray
    scale: float
    rotation: np.ndarray
    units: str
    up: str
    report: RepairReport
    warnings: list
    path: Path | None = None
    units_detected: bool = False

    def with_units(self, units: str) -> LoadedMesh:
        """The same mesh read in other ``units`` (vertices and offsets rescaled)."""
        if units not in UNITS:
            raise InputError(f"units should be one of {', '.join(UNITS)}, got {units!r}")
        factor = UNITS[units] / self.scale
        return dataclasses.replace(self, vertices=self.vertices * factor,
                                   vertex_offset=self.vertex_offset * factor,
                                   scale=UNITS[units], units=units, units_detected=False,
                                   warnings=[w for w in self.warnings if UNITS_GUESS not in w])

    def to_model(self, points) -> np.ndarray:
        """(..., 3) points in the file's units and axes -> metres, z up."""
        return (np.asarray(points, dtype=np.float64) * self.scale) @ self.rotation.T

    def from_model(self, points) -> np.ndarray:
        """(..., 3) points in metres, z up -> the file's units and axes."""
        return (np.asarray(points, dtype=np.float64) @ self.rotation) / self.scale

    def file_order(self, X) -> np.ndarray:
        """(T, n, 3) repaired vertices -> (T, N, 3) file vertices, still metres and z up
        (in X's float dtype; X itself when the repair changed nothing)."""
        X = np.asarray(X)
        if not np.issubdtype(X.dtype, np.floating):
            X = X.astype(np.float64)
        n = X.shape[-2]
        if len(self.vertex_map) == n and np.array_equal(self.vertex_map, np.arange(n)) \
                and not self.vertex_offset.any():
            return X
        return X[..., self.vertex_map, :] + self.vertex_offset.astype(X.dtype)

    def to_file(self, X) -> np.ndarray:
        """(T, n, 3) animated vertices (metres, z up) -> (T, N, 3) in the file's units,
        axes and vertex order (one row per vertex of the file)."""
        return self.from_model(self.file_order(X))


def read_mesh_file(path, *, name: str = "--mesh") -> tuple[np.ndarray, np.ndarray]:
    """The vertices and triangles of a mesh file, in the file's order.

    Parameters
    ----------
    path : str or Path
        ``.obj``, ``.ply``, ``.stl``, ``.off``, ``.glb`` or ``.gltf``. Polygons are split
        into triangles by trimesh; a glTF scene's meshes are concatenated in order (node
        transforms applied).
    name : str
        The argument the path came from, used in error messages.

    Returns
    -------
    V : (N, 3) float64 array; F : (M, 3) int64 array

    Raises
    ------
    InputError
        Missing file, unknown suffix, unreadable content, no faces, non-finite vertices,
        face indices out of range.
    """
    import trimesh

    path = Path(path)
    if not path.exists():
        raise InputError(f"{name} {path}: no such file")
    if not path.is_file():
        raise InputError(f"{name} {path}: is not a file (a mesh file is expected)")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"{name} {path}: unknown mesh type {suffix or '(no suffix)'!r}; "
                         f"expected one of {', '.join(MESH_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise InputError(f"{name} {path}: the file is empty (a {suffix} mesh is expected)")
    try:
        # process=False: no merging or reordering; maintain_order=True: OBJ corners that
        # share a vertex but not a UV stay one vertex (no seam split)
        loaded = trimesh.load(str(path), process=False, maintain_order=True, force="mesh",
                              file_type=suffix[1:])
    except Exception as exc:  # trimesh raises many types for a damaged file
        raise InputError(f"{name} {path}: could not read it as a {suffix} mesh "
                         f"({one_line(exc)})") from exc
    V = getattr(loaded, "vertices", None)
    F = getattr(loaded, "faces", None)
    V = np.zeros((0, 3)) if V is None else np.asarray(V)
    F = np.zeros((0, 3), dtype=np.int64) if F is None else np.asarray(F)
    if F.size == 0 or F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"{name} {path}: the file has no triangles (a triangle mesh is "
                         "expected; points or lines alone have no faces)")
    if V.ndim != 2 or V.shape[1] != 3 or not np.issubdtype(V.dtype, np.number):
        raise InputError(f"{name} {path}: vertices should be (N, 3) numbers, got shape "
                         f"{V.shape}")
    V = V.astype(np.float64)
    if not np.isfinite(V).all():
        bad = int(np.flatnonzero(~np.isfinite(V).all(axis=1))[0])
        raise InputError(f"{name} {path}: vertex {bad} is not finite ({V[bad].tolist()}); "
                         "finite coordinates are expected")
    if not np.issubdtype(F.dtype, np.integer):
        raise InputError(f"{name} {path}: face indices should be integers, got {F.dtype}")
    F = F.astype(np.int64)
    if F.min() < 0 or F.max() >= len(V):
        bad = int(np.flatnonzero(((F < 0) | (F >= len(V))).any(axis=1))[0])
        raise InputError(f"{name} {path}: face {bad} uses vertex {F[bad].tolist()} but the "
                         f"file has {len(V)} vertices (indices 0..{len(V) - 1} expected)")
    return V, F


def load_mesh(path, *, units: str = "auto", up: str = "auto", name: str = "--mesh",
              sliver_quality: float = 1e-6) -> LoadedMesh:
    """Read, repair and convert a character mesh for SMF (see the module docstring).

    Parameters
    ----------
    path : str or Path
        A mesh file (:data:`MESH_SUFFIXES`).
    units : {"auto", "m", "cm", "mm", "in"}
        The file's length unit; ``"auto"`` guesses from the height (:func:`detect_units`).
    up : {"auto", "z", "y", "x", "-z", "-y", "-x"}
        The file's up axis; ``"auto"`` takes the taller of y and z.
    name : str
        The argument the path came from, for error messages and warnings.
    sliver_quality : float
        Faces whose quality ``4 sqrt(3) A / sum(l^2)`` (1 for an equilateral triangle) is
        below this are dropped. The default, 1e-6, drops only needles whose cotangent
        weights near 1e6 make the Laplacian's factorisation fail.

    Returns
    -------
    LoadedMesh

    Raises
    ------
    InputError
        A bad file (see :func:`read_mesh_file`), a bad ``units`` or ``up`` value, or a mesh
        with nothing left after repair.
    """
    if units != "auto" and units not in UNITS:
        raise InputError(f"--units should be auto or one of {', '.join(UNITS)}, got {units!r}")
    if up != "auto" and up not in UP_AXES:
        raise InputError(f"--up should be auto or one of {', '.join(UP_AXES)}, got {up!r}")
    if not (0.0 <= float(sliver_quality) < 1.0):
        raise InputError(f"sliver_quality should be in [0, 1), got {sliver_quality!r}")
    path = Path(path)
    V_file, F_file = read_mesh_file(path, name=name)
    try:
        V_r, F_r, vmap, offset, report = repair_mesh(V_file, F_file, float(sliver_quality))
    except InputError as exc:
        raise InputError(f"{name} {path}: {exc}") from None
    warnings = []
    extent = V_r.max(0) - V_r.min(0)
    tallest = "y" if extent[1] > extent[2] * 1.05 else "z"
    if up == "auto":
        up_used = tallest
        if up_used == "y":
            warnings.append(f"{name} {path.name}: taller along y ({extent[1]:.4g}) than z "
                            f"({extent[2]:.4g}), taken as y-up and turned to SMF's z-up; "
                            "pass --up z to keep it as it is")
    else:
        up_used = up
        axis = up[-1]
        # the detection's own rule (the taller of y and z; x: taller than both)
        rival = {"y": "z", "z": "y"}.get(axis)
        if rival is not None:
            lying = axis != tallest
            along, other = float(extent["xyz".index(axis)]), float(extent["xyz".index(rival)])
        else:
            rival = tallest
            along, other = float(extent[0]), float(extent["xyz".index(tallest)])
            lying = along < other
        if lying:
            warnings.append(f"{name} {path.name}: --up {up} as given, but the mesh is "
                            f"{along:.4g} units along {axis} and {other:.4g} along {rival} "
                            f"(detected: {tallest}-up); as given the character lies down")
    R = up_rotation(up_used)
    height = float(np.abs(R @ extent)[2])
    units_used, notes = resolve_units(height, units, f"{name} {path.name}", "--units")
    warnings += notes
    scale = UNITS[units_used]
    if report.changed:
        warnings.append(f"{name} {path.name}: {report.summary()}")
    mesh = LoadedMesh(
        vertices=(V_r * scale) @ R.T, faces=F_r, file_vertices=V_file, file_faces=F_file,
        vertex_map=vmap, vertex_offset=(offset * scale) @ R.T, scale=scale, rotation=R,
        units=units_used, up=up_used, report=report, warnings=warnings, path=path,
        units_detected=units == "auto")
    return mesh
