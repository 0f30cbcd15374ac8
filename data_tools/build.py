"""Build a dataset from a preset: ``python -m data_tools build --preset tiny [--out DIR]``.

For every planned sequence (`data_tools.presets.plan_sequences`): make the motion
(`data_tools.motions`), pose the body at full resolution with Anny's own skinning
(`data_tools.posing.pose_body`), take the learning-resolution vertices through the exact
correspondence (`data_tools.bodies.LearningMesh.from_full`), add soft-tissue dynamics
(`data_tools.dynamics`, preset option ``dynamics="soft"``, the default) to get the ground
truth, compute the keypoints (centroids of annotated faces of the *skinned* mesh, so they
follow the skeleton, not the flesh) and their 2D projection, and write one ``.npz``.

Folder layout (``DIR``, default ``$SMF_DATA_DIR/<preset>``, ``SMF_DATA_DIR`` defaulting to
``~/.cache/smf_lite/data``)::

    manifest.json              format version, preset, bodies, meshes, every sequence
    meshes/<topology>.npz      learning mesh, correspondence to full resolution, keypoint faces
    bodies/<body>.npz          rest vertices (learning and full resolution)
    sequences/<id>.npz         one sequence (keys: see `SEQUENCE_KEYS`)

Every file is written to a temporary file in the same folder and renamed into place
(``os.replace``), so a file either exists complete or not at all. A rebuild skips every
file that exists and opens; an interrupted build therefore loses nothing already written
and the next build does only what is missing. Sequence ids hash their definition and the
generating code (`data_tools.presets.generator_version`); a complete build deletes sequence
files that are no longer planned once they are an hour old.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import os
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from data_tools.bodies import Body, full_faces, learning_mesh, rest_full
from data_tools.keypoints import (
    KEYPOINT_NAMES,
    default_camera,
    keypoints_from_faces,
    learning_annotation,
    project,
)
from data_tools.presets import (
    FORMAT_VERSION,
    Preset,
    SequenceSpec,
    dynamics_record,
    generator_version,
    get_preset,
    plan_sequences,
)
from smf_lite.io import atomic_write

SEQUENCE_KEYS = (
    "vertices",          # (T, n, 3) float32, learning-resolution ground truth, metres, z up
    "faces",             # (m, 3) int32
    "rest_vertices",     # (n, 3) float32, the body's rest (A-pose) mesh
    "keypoints",         # (T, K, 3) float32, centroids of the annotated faces
    "keypoints_2d",      # (T, K, 2) float32, pixels of `camera`
    "camera",            # (12,) float64, see data_tools.keypoints.Camera.to_array
    "root_translation",  # (T, 3) float32, pelvis keypoint minus its rest position
    "keypoint_faces",    # (K, L) int64 face indices per keypoint, padded with -1
    "fps",               # () float64
)
"""Keys of every sequence file."""

SKINNED_KEY = "skinned_vertices"
"""(T, n, 3) float32: the skinned vertices, without soft-tissue dynamics (``vertices``
minus the dynamic offsets); stored only when the dataset's dynamics is ``"soft"``."""


def sequence_keys(dynamics: str) -> tuple:
    """Keys of a sequence file of a dataset built with ``dynamics`` (``"soft"`` or ``"none"``)."""
    from data_tools.dynamics import DYNAMICS

    if dynamics not in DYNAMICS:
        raise ValueError(f"dynamics must be one of {DYNAMICS}, got {dynamics!r}")
    return SEQUENCE_KEYS + ((SKINNED_KEY,) if dynamics == "soft" else ())

MANIFEST = "manifest.json"
CAMERA_DOC = (
    "pinhole, square pixels, no distortion, focal 800 px, 512 x 512 image, principal point "
    "at the centre, u right, v down; looks at the centre of the sequence's keypoint bounding "
    "box from the body's front (-y) turned 20 deg towards +x and raised 5 deg, from the "
    "nearest distance >= 3 m (2% steps) at which every keypoint of every frame lies in the "
    "central 90% of the image (data_tools.keypoints.default_camera)"
)


def data_root() -> Path:
    """Root of the dataset cache: ``$SMF_DATA_DIR`` or ``~/.cache/smf_lite/data``."""
    root = os.environ.get("SMF_DATA_DIR")
    return Path(root).expanduser() if root else Path.home() / ".cache" / "smf_lite" / "data"


def default_data_dir(preset) -> Path:
    """Folder of a preset's dataset: ``data_root() / <preset name>``."""
    return data_root() / get_preset(preset).name


# ----------------------------------------------------------------------------- atomic files


def write_npz_atomic(path, arrays: dict) -> None:
    """``np.savez`` to a temporary file next to ``path``, then rename it into place."""
    atomic_write(path, lambda fh: np.savez(fh, **arrays))


def write_json_atomic(path, obj) -> None:
    """JSON to a temporary file next to ``path``, then rename it into place."""
    atomic_write(path, lambda fh: fh.write(json.dumps(obj, indent=1).encode()))


def npz_is_complete(path, keys) -> bool:
    """True if ``path`` opens as a .npz with all ``keys`` (checks the zip directory only)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = {n[:-4] for n in z.namelist() if n.endswith(".npy")}
        return set(keys) <= names
    except (OSError, zipfile.BadZipFile):
        return False


# ----------------------------------------------------------------------------- one sequence


def make_motion(spec: SequenceSpec, model=None):
    """The `data_tools.motion.Motion` of a planned sequence."""
    from data_tools import motions

    if spec.source == "blend":
        return motions.long_sequence(list(spec.parts), n_frames=spec.n_frames, seed=spec.seed,
                                     model=model)
    return motions.get_motion(spec.motion, seed=spec.seed, n_frames=spec.n_frames, fps=spec.fps,
                              model=model)


def pose_learning(body: Body, motion, model=None, chunk: int = 120) -> np.ndarray:
    """Pose a body with a motion at full resolution, return learning-resolution vertices.

    Poses ``chunk`` frames at a time (a 4,000-frame sequence at full resolution would not
    fit in memory).

    Returns
    -------
    (T, n, 3) float32 array
    """
    from data_tools.bodies import anny_model
    from data_tools.posing import pose_body

    model = anny_model() if model is None else model
    mesh = learning_mesh(body.topology)
    phenotype = body.full_phenotype()
    out = []
    for start in range(0, motion.n_frames, chunk):
        piece = motion.frames(start, min(start + chunk, motion.n_frames))
        # writable copies (cached motions may be read-only; torch warns on those)
        piece = dataclasses.replace(piece, rotations=np.array(piece.rotations),
                                    root_translation=np.array(piece.root_translation),
                                    segments=list(piece.segments))
        full = pose_body(model, phenotype, piece)  # (t, n_full, 3)
        out.append(mesh.from_full(np.asarray(full, dtype=np.float64)).astype(np.float32))
    return np.concatenate(out, axis=0)


def body_soft_tissue(body: Body, model=None):
    """The soft-tissue parameters of a body on its learning mesh (`data_tools.dynamics`,
    default `SoftTissueConfig`), computed at the full-resolution vertices the mesh is
    interpolated from and carried over (`data_tools.dynamics.learning_soft_tissue`); computed
    once per (mesh, phenotype) and shared by all of the body's sequences."""
    from data_tools.bodies import anny_model

    model = anny_model() if model is None else model
    return _soft_tissue(body.topology, tuple(sorted(body.full_phenotype().items())), model)


@functools.lru_cache(maxsize=32)
def _soft_tissue(topology: str, phenotype: tuple, model):
    from data_tools.dynamics import learning_soft_tissue

    return learning_soft_tissue(model, learning_mesh(topology), dict(phenotype))


def compute_sequence(spec: SequenceSpec, model=None) -> dict:
    """All arrays of one sequence file (keys `sequence_keys` of ``spec.dynamics``)."""
    mesh = learning_mesh(spec.body.topology)
    annotation = learning_annotation(mesh)
    motion = make_motion(spec, model)
    if abs(motion.fps - spec.fps) > 1e-6:
        raise RuntimeError(f"{spec.id}: motion has {motion.fps} fps, expected {spec.fps}")
    skinned = pose_learning(spec.body, motion, model)  # (T, n, 3)
    extra = {}
    vertices = skinned
    if spec.dynamics == "soft":
        tissue = body_soft_tissue(spec.body, model)
        offsets = tissue.offsets(skinned, motion.rotations, motion.fps)  # (T, n, 3)
        vertices = (skinned + offsets).astype(np.float32)
        extra[SKINNED_KEY] = skinned
    rest = mesh.from_full(rest_full(spec.body.full_phenotype(), model)).astype(np.float32)
    keypoints = keypoints_from_faces(skinned, mesh.faces, annotation).astype(np.float32)
    rest_kp = keypoints_from_faces(rest, mesh.faces, annotation)
    camera = default_camera(keypoints)
    return {
        "vertices": vertices,
        "faces": mesh.faces.astype(np.int32),
        "rest_vertices": rest,
        "keypoints": keypoints,
        "keypoints_2d": project(keypoints, camera).astype(np.float32),
        "camera": camera.to_array(),
        "root_translation": (keypoints[:, 0] - rest_kp[0]).astype(np.float32),
        "keypoint_faces": annotation.padded(),
        "fps": np.float64(spec.fps),
        **extra,
    }


# ----------------------------------------------------------------------------- the build


@dataclasses.dataclass
class BuildReport:
    """What a `build` call did.

    Attributes
    ----------
    out : Path
        Dataset folder.
    built : list of str
        Ids of the sequences written by this call.
    skipped : list of str
        Ids already present (not recomputed).
    remaining : int
        Sequences still missing (non-zero only when stopped early).
    seconds : float
        Wall time of this call.
    """

    out: Path
    built: list
    skipped: list
    remaining: int
    seconds: float

    @property
    def complete(self) -> bool:
        return self.remaining == 0


def sequence_entry(spec: SequenceSpec) -> dict:
    """The manifest record of one sequence."""
    return {
        "id": spec.id, "body": spec.body.name, "motion": spec.motion, "category": spec.category,
        "source": spec.source, "split": spec.split, "frames": spec.n_frames, "fps": spec.fps,
        "seed": spec.seed, "topology": spec.body.topology, "parts": list(spec.parts),
        "dynamics": spec.dynamics, "file": spec.file,
    }


def _manifest(preset: Preset, specs, status: str, seconds: float | None) -> dict:
    bodies = {}
    for spec in specs:
        b = spec.body
        bodies[b.name] = {"phenotype": b.full_phenotype(), "split": b.split,
                          "topology": b.topology, "description": b.description,
                          "file": f"bodies/{b.name}.npz"}
    topologies = sorted({s.body.topology for s in specs})
    return {
        "format": "smf_lite.dataset",
        "version": FORMAT_VERSION,
        "generator": generator_version(),
        "status": status,
        "build_seconds": seconds,
        "preset": preset.to_dict(),
        "keypoint_names": list(KEYPOINT_NAMES),
        "camera": CAMERA_DOC,
        "units": "metres, z up, bodies face -y at rest, left side on +x",
        "dynamics": dynamics_record(preset.dynamics),
        "meshes": {t: {"file": f"meshes/{t}.npz", "faces": learning_mesh(t).n_faces,
                       "vertices": learning_mesh(t).n_vertices} for t in topologies},
        "bodies": bodies,
        "sequences": [sequence_entry(s) for s in specs],
    }


MESH_KEYS = ("faces", "vertex_source", "vertex_weights", "full_faces", "face_parent",
             "lift_source", "lift_weights", "keypoint_faces")
BODY_KEYS = ("rest_vertices", "rest_vertices_full", "faces", "full_faces")


def _write_static(out: Path, specs, model) -> None:
    """Mesh and body files (small; skipped when present)."""
    for topology in sorted({s.body.topology for s in specs}):
        path = out / "meshes" / f"{topology}.npz"
        if not npz_is_complete(path, MESH_KEYS):
            mesh = learning_mesh(topology)
            write_npz_atomic(path, {**mesh.to_arrays(),
                                    "keypoint_faces": learning_annotation(mesh).padded()})
    seen = set()
    for spec in specs:
        body = spec.body
        path = out / "bodies" / f"{body.name}.npz"
        if body.name in seen or npz_is_complete(path, BODY_KEYS):
            continue
        seen.add(body.name)
        mesh = learning_mesh(body.topology)
        full = rest_full(body.full_phenotype(), model)
        write_npz_atomic(path, {
            "rest_vertices": mesh.from_full(full).astype(np.float32),
            "rest_vertices_full": full.astype(np.float32),
            "faces": mesh.faces.astype(np.int32),
            "full_faces": full_faces(model).astype(np.int32),
        })


def _remove_stale(out: Path, specs) -> None:
    """Delete sequence files no longer planned (made by older code or another preset
    definition) and temporary files left by killed builds, once they are an hour old."""
    planned = {Path(s.file).name for s in specs}
    for path in (out / "sequences").glob("*.npz"):
        # an hour's grace: a process may still be reading the old files lazily
        if path.name not in planned and time.time() - path.stat().st_mtime > 3600:
            path.unlink(missing_ok=True)
    for path in out.rglob(".*.tmp"):
        if time.time() - path.stat().st_mtime > 3600:
            path.unlink(missing_ok=True)


def _announce_rebuild(out: Path, preset: Preset, n_todo: int) -> None:
    """Say why, when a folder holds a dataset made in another format or with other
    dynamics (its sequences all get new ids, so the whole dataset is rebuilt once)."""
    try:
        old = json.loads((out / MANIFEST).read_text())
    except (OSError, ValueError):
        return
    old_dyn = (old.get("dynamics") or {}).get("model", "none")
    if n_todo and (old.get("version") != FORMAT_VERSION or old_dyn != preset.dynamics):
        print(f"{out}: the cached dataset has format version {old.get('version')!r} with "
              f"dynamics {old_dyn!r}; rebuilding it once as version {FORMAT_VERSION} with "
              f"dynamics {preset.dynamics!r} ({n_todo} sequences; the old files are deleted "
              "an hour after the rebuild completes)", file=sys.stderr, flush=True)


def build(preset="tiny", out=None, stop_after: int | None = None, progress: bool = True,
          model=None) -> BuildReport:
    """Build (or finish building) a preset's dataset.

    Parameters
    ----------
    preset : str or Preset
        ``"tiny"``, ``"small"``, ``"full"`` or a `Preset` (its ``dynamics`` field chooses
        soft-tissue dynamics or skinning only).
    out : str or Path, optional
        Folder; default `default_data_dir`.
    stop_after : int, optional
        Stop after writing this many new sequences (simulates an interrupted build).
    progress : bool
        Show tqdm progress bars.
    model : anny.Anny, optional
        Defaults to `data_tools.bodies.anny_model()`.

    Returns
    -------
    BuildReport
    """
    from tqdm.auto import tqdm

    from data_tools.bodies import anny_model

    preset = get_preset(preset)
    if stop_after is not None and (not isinstance(stop_after, int) or stop_after < 0):
        raise ValueError(f"stop_after must be None or an int >= 0, got {stop_after!r}")
    out = Path(out).expanduser() if out is not None else default_data_dir(preset)
    t0 = time.perf_counter()
    specs = plan_sequences(preset)
    out.mkdir(parents=True, exist_ok=True)
    keys = sequence_keys(preset.dynamics)
    todo = [s for s in specs if not npz_is_complete(out / s.file, keys)]
    skipped = [s.id for s in specs if s not in todo]
    _announce_rebuild(out, preset, len(todo))
    if todo or not (out / MANIFEST).exists():
        model = anny_model() if model is None else model
        _write_static(out, specs, model)
        write_json_atomic(out / MANIFEST, _manifest(preset, specs, "building", None))
    built = []
    bar = tqdm(todo, desc=f"building {preset.name}", unit="seq",
               disable=not (progress and todo))
    for spec in bar:
        if stop_after is not None and len(built) >= stop_after:
            break
        bar.set_postfix_str(spec.id[:40])
        write_npz_atomic(out / spec.file, compute_sequence(spec, model))
        built.append(spec.id)
    bar.close()
    remaining = len(todo) - len(built)
    seconds = time.perf_counter() - t0
    status = "complete" if remaining == 0 else "building"
    manifest_path = out / MANIFEST
    try:
        previous = json.loads(manifest_path.read_text())
    except (OSError, ValueError):
        previous = {}
    planned = json.loads(json.dumps(_manifest(preset, specs, status, seconds)))
    # the manifest must list this plan even when every file was already there: a folder
    # shared by two code versions holds both plans' files, and maybe the other's manifest
    if built or any(previous.get(k) != v for k, v in planned.items() if k != "build_seconds"):
        write_json_atomic(manifest_path, planned)
    if remaining == 0:
        _remove_stale(out, specs)  # after the manifest: it never lists a deleted file
    return BuildReport(out=out, built=built, skipped=skipped, remaining=remaining,
                       seconds=seconds)


def disk_size(out) -> int:
    """Bytes used by a dataset: the manifest and the files it lists (meshes, bodies,
    sequences; stale files waiting for deletion are not counted)."""
    out = Path(out)
    manifest = json.loads((out / MANIFEST).read_text())
    files = [MANIFEST] + [m["file"] for m in manifest["meshes"].values()]
    files += [b["file"] for b in manifest["bodies"].values()]
    files += [s["file"] for s in manifest["sequences"]]
    return sum((out / f).stat().st_size for f in files if (out / f).exists())


def cached_long_sequence(preset_name: str, n_frames: int, data=None):
    """A long sequence for the drift test: an ``n_frames`` blend of the preset's training
    motions on its first training body, posed once and cached under the dataset's parent
    folder (``long/``; minutes to pose). ``data``: the dataset folder, else the preset's.

    Returns a sequence record (``vertices``, ``faces``, ``rest_vertices``, ``keypoints``,
    ``keypoints_2d``, ``fps``, ``motion``, ``body``)."""
    import types

    preset = dataclasses.replace(get_preset(preset_name), long_sequences=1,
                                 long_frames=int(n_frames))
    spec = next(s for s in plan_sequences(preset) if s.split == "long")
    root = default_data_dir(preset_name) if data is None else Path(data).expanduser()
    cache = root.parent / "long" / f"{spec.id}.npz"
    if cache.is_file():
        arrays = dict(np.load(cache))
    else:
        print(f"posing a {spec.n_frames}-frame long sequence (cached at {cache}) ...")
        arrays = compute_sequence(spec)
        cache.parent.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(cache, arrays)
    return types.SimpleNamespace(
        vertices=arrays["vertices"], faces=arrays["faces"],
        rest_vertices=arrays["rest_vertices"], keypoints=arrays["keypoints"],
        keypoints_2d=arrays["keypoints_2d"], fps=float(arrays["fps"]),
        motion=spec.motion, body=spec.body.name)
