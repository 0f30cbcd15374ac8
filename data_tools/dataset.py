"""Read a built dataset back: ``load_dataset("tiny")`` or ``load_dataset(DIR)``.

Sequences load lazily: the manifest is read at once, a sequence's ``.npz`` the first time
one of its arrays is used (and kept; `Sequence.release` frees it). A missing or corrupted
file raises an error that names the file and says how to rebuild.
"""
from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from data_tools.bodies import LearningMesh
from data_tools.build import (
    BODY_KEYS,
    MANIFEST,
    MESH_KEYS,
    SKINNED_KEY,
    build,
    default_data_dir,
    sequence_keys,
)
from data_tools.keypoints import Camera, KeypointAnnotation
from data_tools.presets import FORMAT_VERSION, PRESETS, SEQUENCE_SPLITS


class DatasetFileError(OSError):
    """A file of a dataset is missing or unreadable (the message names it)."""


def _rebuild_hint(root: Path, preset: str | None) -> str:
    name = preset if preset in PRESETS else "<preset>"
    return f"rebuild with `python -m data_tools build --preset {name} --out {root}`"


def _load_npz(path: Path, keys, root: Path, preset: str | None) -> dict:
    if not path.exists():
        raise DatasetFileError(
            f"dataset file is missing: {path} ({_rebuild_hint(root, preset)}; a rebuild writes "
            "only the missing files)"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in keys if k not in z.files]
            if missing:
                raise ValueError(f"keys {missing} are missing")
            return {k: z[k] for k in z.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as err:
        raise DatasetFileError(
            f"dataset file is corrupted: {path} ({err}); delete it and "
            f"{_rebuild_hint(root, preset)}"
        ) from err


class Sequence:
    """One sequence of a dataset: a body performing a motion.

    Metadata (from the manifest): ``id``, ``body``, ``motion``, ``category``, ``source``
    (``"mocap"``, ``"procedural"``, ``"blend"``), ``split``, ``n_frames``, ``fps``, ``seed``
    (the motion's, `data_tools.motions.get_motion`), ``topology``, ``dynamics`` (``"soft"``
    or ``"none"``), ``path``.

    Arrays (loaded on first use, learning resolution):

    - ``vertices`` (T, n, 3) float32, metres, z up: the ground truth, Anny's skinning plus
      soft-tissue dynamics (`data_tools.dynamics`) when ``dynamics == "soft"``, skinning
      alone when ``"none"``;
    - ``skinned_vertices`` (T, n, 3) float32: Anny's skinning alone, so that
      ``vertices - skinned_vertices`` is the dynamic part; ``None`` when ``dynamics ==
      "none"`` (the ground truth is then the skinned mesh itself);
    - ``faces`` (m, 3) int64;
    - ``rest_vertices`` (n, 3) float32: the body's rest (A-pose) mesh;
    - ``keypoints`` (T, K, 3) float32: centroids of the annotated faces of the skinned mesh;
    - ``keypoints_2d`` (T, K, 2) float32: pixels of ``camera`` (a `Camera`);
    - ``root_translation`` (T, 3) float32: pelvis keypoint minus its rest position;
    - ``rest_keypoints`` (K, 3) float32: keypoints of the rest mesh;
    - ``annotation``: the `KeypointAnnotation` of this mesh.
    """

    def __init__(self, entry: dict, dataset: Dataset):
        self._entry = entry
        self._dataset = dataset
        self._arrays = None
        self.id = entry["id"]
        self.body = entry["body"]
        self.motion = entry["motion"]
        self.category = entry["category"]
        self.source = entry["source"]
        self.split = entry["split"]
        self.n_frames = int(entry["frames"])
        self.fps = float(entry["fps"])
        self.seed = int(entry.get("seed", 0))
        self.topology = entry["topology"]
        self.dynamics = entry.get("dynamics", "none")
        self.path = dataset.root / entry["file"]

    def __repr__(self):
        return (f"Sequence({self.id!r}, split={self.split!r}, source={self.source!r}, "
                f"T={self.n_frames})")

    def load(self) -> dict:
        """All arrays of the file (cached)."""
        if self._arrays is None:
            arrays = _load_npz(self.path, sequence_keys(self.dynamics), self._dataset.root,
                               self._dataset.preset_name)
            T = arrays["vertices"].shape[0]
            if T != self.n_frames:
                raise DatasetFileError(
                    f"dataset file is corrupted: {self.path} (has {T} frames, the manifest "
                    f"says {self.n_frames})"
                )
            self._arrays = arrays
        return self._arrays

    def release(self) -> None:
        """Forget the loaded arrays (they load again on next use)."""
        self._arrays = None

    def turned(self, degrees: float):
        """This motion turned by ``degrees`` about the vertical axis, seen by the same camera
        rule (`data_tools.views.TurnedSequence`): a training view for the 2D model."""
        from data_tools.views import TurnedSequence

        return TurnedSequence(self, degrees)

    @property
    def vertices(self) -> np.ndarray:
        return self.load()["vertices"]

    @property
    def skinned_vertices(self) -> np.ndarray | None:
        """(T, n, 3) float32 skinned vertices without dynamics; None for ``dynamics="none"``."""
        return self.load().get(SKINNED_KEY) if self.dynamics == "soft" else None

    @property
    def faces(self) -> np.ndarray:
        return self.load()["faces"].astype(np.int64)

    @property
    def rest_vertices(self) -> np.ndarray:
        return self.load()["rest_vertices"]

    @property
    def keypoints(self) -> np.ndarray:
        return self.load()["keypoints"]

    @property
    def keypoints_2d(self) -> np.ndarray:
        return self.load()["keypoints_2d"]

    @property
    def root_translation(self) -> np.ndarray:
        return self.load()["root_translation"]

    @property
    def camera(self) -> Camera:
        return Camera.from_array(self.load()["camera"])

    @property
    def annotation(self) -> KeypointAnnotation:
        a = self.load()
        return KeypointAnnotation.from_padded(a["keypoint_faces"], a["faces"].shape[0],
                                              self._dataset.keypoint_names)

    @property
    def rest_keypoints(self) -> np.ndarray:
        """(K, 3) float32 keypoints of the rest mesh (same annotation, same centroids)."""
        from data_tools.keypoints import keypoints_from_faces

        return keypoints_from_faces(self.rest_vertices, self.faces, self.annotation).astype(
            np.float32)

    @property
    def mesh(self) -> LearningMesh:
        """The learning mesh with its correspondence to Anny's full resolution."""
        return self._dataset.mesh(self.topology)

    @property
    def full_rest_vertices(self) -> np.ndarray:
        """(n_full, 3) float32 rest vertices of this body at Anny's full resolution."""
        return self._dataset.body_arrays(self.body)["rest_vertices_full"]

    def lift(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """Vertices at full resolution (default: this sequence's ground truth), (..., n_full, 3)."""
        return self.mesh.lift_vertices(self.vertices if vertices is None else vertices)


class Dataset:
    """A built dataset (or one split of it).

    Attributes
    ----------
    root : Path
    manifest : dict
    sequences : list of Sequence
    keypoint_names : tuple of str
    preset_name : str
    """

    def __init__(self, root, manifest: dict, sequences=None):
        self.root = Path(root)
        self.manifest = manifest
        self.preset_name = manifest["preset"]["name"]
        self.keypoint_names = tuple(manifest["keypoint_names"])
        self._meshes = {} if sequences is None else None
        self._bodies = {}
        if sequences is None:
            sequences = [Sequence(e, self) for e in manifest["sequences"]]
        self.sequences = list(sequences)

    def __len__(self):
        return len(self.sequences)

    def __iter__(self):
        return iter(self.sequences)

    def __getitem__(self, i):
        if isinstance(i, str):
            for s in self.sequences:
                if s.id == i:
                    return s
            raise KeyError(f"no sequence with id {i!r}")
        return self.sequences[i]

    def __repr__(self):
        counts = {s: len(self.split(s)) for s in SEQUENCE_SPLITS}
        return f"Dataset({str(self.root)!r}, {len(self)} sequences, {counts})"

    @property
    def splits(self) -> tuple:
        return SEQUENCE_SPLITS

    def split(self, name: str) -> Dataset:
        """The sequences of one split (``train``, ``unseen_motion``, ``unseen_shape``, ``long``)."""
        if name not in SEQUENCE_SPLITS:
            raise ValueError(f"name must be one of {SEQUENCE_SPLITS}, got {name!r}")
        sub = Dataset(self.root, self.manifest, [s for s in self.sequences if s.split == name])
        sub._parent = self._top()
        return sub

    def _top(self) -> Dataset:
        return getattr(self, "_parent", self)

    def mesh(self, topology: str) -> LearningMesh:
        """The learning mesh ``topology`` with its full-resolution correspondence."""
        top = self._top()
        if topology not in top._meshes:
            info = self.manifest["meshes"].get(topology)
            if info is None:
                raise ValueError(
                    f"topology must be one of {sorted(self.manifest['meshes'])}, got {topology!r}"
                )
            arrays = _load_npz(self.root / info["file"], MESH_KEYS, self.root, self.preset_name)
            top._meshes[topology] = LearningMesh.from_arrays(topology, arrays)
        return top._meshes[topology]

    def body_arrays(self, body: str) -> dict:
        """Rest vertices of a body (keys ``rest_vertices``, ``rest_vertices_full``, ...)."""
        top = self._top()
        if body not in top._bodies:
            info = self.manifest["bodies"].get(body)
            if info is None:
                raise ValueError(f"body must be one of {sorted(self.manifest['bodies'])}, got {body!r}")
            top._bodies[body] = _load_npz(self.root / info["file"], BODY_KEYS, self.root,
                                          self.preset_name)
        return top._bodies[body]

    def summary(self) -> list[dict]:
        """One row per split: sequences, bodies, categories, sources, frames."""
        rows = []
        for name in SEQUENCE_SPLITS:
            seqs = [s for s in self.sequences if s.split == name]
            if not seqs:
                continue
            rows.append({
                "split": name,
                "sequences": len(seqs),
                "frames": sum(s.n_frames for s in seqs),
                "bodies": sorted({s.body for s in seqs}),
                "categories": sorted({s.category for s in seqs}),
                "sources": sorted({s.source for s in seqs}),
            })
        return rows


def resolve_dir(dir_or_preset) -> Path:
    """A dataset folder from a folder path or a preset name (``"tiny"`` ...)."""
    if isinstance(dir_or_preset, str) and dir_or_preset in PRESETS:
        return default_data_dir(dir_or_preset)
    if isinstance(dir_or_preset, (str, Path)):
        return Path(dir_or_preset).expanduser()
    raise TypeError(
        f"dir_or_preset must be a folder path or one of {tuple(PRESETS)}, got "
        f"{type(dir_or_preset).__name__}"
    )


def load_dataset(dir_or_preset, build_if_missing: bool = False, progress: bool = True) -> Dataset:
    """Open a built dataset.

    Parameters
    ----------
    dir_or_preset : str or Path
        A dataset folder, or a preset name (then the folder is
        `data_tools.build.default_data_dir`, honouring ``SMF_DATA_DIR``).
    build_if_missing : bool
        With a preset name: first build whatever is missing or was made by other code
        (`data_tools.build.build`; a no-op, apart from checking the files, when complete).
    progress : bool
        Progress bars for that build.

    Returns
    -------
    Dataset
    """
    root = resolve_dir(dir_or_preset)
    is_preset = isinstance(dir_or_preset, str) and dir_or_preset in PRESETS
    manifest_path = root / MANIFEST
    if build_if_missing:
        if not is_preset:
            raise ValueError("build_if_missing needs a preset name, not a folder")
        build(dir_or_preset, out=root, progress=progress)  # only what is missing or stale
    if not manifest_path.exists():
        hint = (f"build it with `python -m data_tools build --preset {dir_or_preset}`"
                if is_preset else "build one with `python -m data_tools build --preset tiny --out DIR`")
        raise DatasetFileError(f"dataset manifest is missing: {manifest_path} ({hint})")
    try:
        manifest = json.loads(manifest_path.read_text())
    except ValueError as err:
        raise DatasetFileError(f"dataset manifest is corrupted: {manifest_path} ({err})") from err
    if manifest.get("format") != "smf_lite.dataset" or manifest.get("version") != FORMAT_VERSION:
        preset = manifest.get("preset", {}).get("name") if isinstance(manifest.get("preset"), dict) else None
        raise DatasetFileError(
            f"dataset manifest {manifest_path} has format {manifest.get('format')!r} version "
            f"{manifest.get('version')!r}; expected 'smf_lite.dataset' version {FORMAT_VERSION} "
            f"({_rebuild_hint(root, preset)}, or load_dataset(<preset>, build_if_missing=True))"
        )
    return Dataset(root, manifest)
