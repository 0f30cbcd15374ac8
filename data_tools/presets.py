"""Dataset presets: named `Preset` instances ``tiny``, ``small`` and ``full``.

A preset says which bodies and motions to combine, how many frames each sequence has and
at which learning resolution the meshes are stored. `plan_sequences` expands it into the
list of sequences, each with its split:

- ``train``: a training body x a motion whose category is not held out;
- ``unseen_motion``: a training body x a motion of a held-out category (whole categories,
  mocap and procedural alike, are held out of training);
- ``unseen_shape``: a held-out body (`data_tools.bodies.UNSEEN_BODIES`) x a motion whose
  category is not held out;
- ``long``: long sequences (``long_frames`` frames) looping and blending training motions
  on a training body, for drift over time (no held-out category, no held-out body).

So train and unseen_motion share no motion category, train and unseen_shape share no body.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os

from data_tools.bodies import Body, get_body
from data_tools.dynamics import DYNAMICS, SoftTissueConfig

FORMAT_VERSION = 2
"""Version of the on-disk format (manifest and .npz keys); part of every sequence id.
Version 2: ground truth with soft-tissue dynamics (`data_tools.dynamics`) and the skinned
vertices stored beside it."""

SEQUENCE_SPLITS = ("train", "unseen_motion", "unseen_shape", "long")


@dataclasses.dataclass(frozen=True)
class Preset:
    """What a dataset contains.

    Attributes
    ----------
    name : str
        Preset name (also the default cache sub-folder).
    train_bodies : tuple of str
        Names of training bodies (`data_tools.bodies.get_body`).
    unseen_bodies : tuple of str
        Names of held-out bodies.
    motions : tuple of str
        Registry names (`data_tools.motions.list_motions`).
    held_out_categories : tuple of str
        Motion categories held out of training (their sequences form ``unseen_motion``).
    n_frames : int
        Frames per sequence (mocap clips are cropped or looped to it).
    fps : float
        Frame rate of every sequence.
    variations : int
        Sequences per (body, procedural motion), each with its own seed (amplitude,
        tempo, phase). Mocap clips are deterministic and get one sequence.
    unseen_shape_motions : tuple of str or None
        The training motions the held-out bodies perform; None: all of them.
    long_sequences : int
        Number of long blended sequences (split ``long``).
    long_frames : int
        Frames of each long sequence.
    resolution : str
        Learning mesh of the training bodies (`data_tools.bodies.TOPOLOGIES`); held-out
        bodies keep their own ``topology``.
    dynamics : str
        Ground truth: ``"soft"`` (Anny's skinning plus soft-tissue dynamics with the
        default `data_tools.dynamics.SoftTissueConfig`; sequence files also keep the
        skinned vertices) or ``"none"`` (skinning only).
    """

    name: str
    train_bodies: tuple
    unseen_bodies: tuple
    motions: tuple
    held_out_categories: tuple
    n_frames: int = 90
    fps: float = 30.0
    variations: int = 1
    unseen_shape_motions: tuple | None = None
    long_sequences: int = 0
    long_frames: int = 4000
    resolution: str = "collapse10pc"
    dynamics: str = "soft"

    def __post_init__(self):
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        for field in ("train_bodies", "unseen_bodies", "motions", "held_out_categories"):
            value = getattr(self, field)
            if not isinstance(value, tuple) or not all(isinstance(v, str) for v in value):
                raise TypeError(f"{field} must be a tuple of str, got {value!r}")
        if self.unseen_shape_motions is not None and not (
            isinstance(self.unseen_shape_motions, tuple)
            and all(isinstance(v, str) for v in self.unseen_shape_motions)
        ):
            raise TypeError(
                f"unseen_shape_motions must be None or a tuple of str, got "
                f"{self.unseen_shape_motions!r}"
            )
        if not self.train_bodies:
            raise ValueError("train_bodies must not be empty")
        if not self.motions:
            raise ValueError("motions must not be empty")
        if not (isinstance(self.n_frames, int) and self.n_frames >= 2):
            raise ValueError(f"n_frames must be an int >= 2, got {self.n_frames!r}")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0, got {self.fps!r}")
        if not (isinstance(self.variations, int) and self.variations >= 1):
            raise ValueError(f"variations must be an int >= 1, got {self.variations!r}")
        if self.long_sequences < 0 or self.long_frames < 2:
            raise ValueError(
                f"long_sequences must be >= 0 and long_frames >= 2, got {self.long_sequences}, "
                f"{self.long_frames}"
            )
        overlap = set(self.train_bodies) & set(self.unseen_bodies)
        if overlap:
            raise ValueError(f"train_bodies and unseen_bodies must be disjoint, both have {overlap}")

    def bodies(self) -> list[Body]:
        """All bodies, training ones first. Training bodies get ``resolution`` as topology."""
        out = []
        for name in self.train_bodies:
            body = get_body(name)
            if body.split != "train":
                raise ValueError(f"train_bodies: {name!r} is a held-out body (split {body.split!r})")
            out.append(dataclasses.replace(body, topology=self.resolution))
        for name in self.unseen_bodies:
            body = get_body(name)
            if body.split != "unseen_shape":
                raise ValueError(f"unseen_bodies: {name!r} is a training body")
            out.append(body)
        return out

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Preset:
        d = dict(d)
        for k in ("train_bodies", "unseen_bodies", "motions", "held_out_categories"):
            d[k] = tuple(d[k])
        if d.get("unseen_shape_motions") is not None:
            d["unseen_shape_motions"] = tuple(d["unseen_shape_motions"])
        return cls(**d)


@dataclasses.dataclass(frozen=True)
class SequenceSpec:
    """One planned sequence (what `data_tools.build` computes and the manifest lists).

    Attributes
    ----------
    id : str
        Unique, stable id ``<body>__<motion>__s<seed>__<hash8>``; the hash covers every
        field below, `FORMAT_VERSION` and `generator_version`, so a changed definition or
        generating code gets a new file.
    body : Body
    motion : str
        Registry name, or ``"long_<k>"`` for long sequences.
    category : str
        Motion category (``"blend"`` for long sequences).
    source : str
        ``"mocap"``, ``"procedural"`` or ``"blend"``.
    split : str
        One of `SEQUENCE_SPLITS`.
    n_frames : int
    fps : float
    seed : int
    parts : tuple of str
        For long sequences, the registry names blended; else ``(motion,)``.
    dynamics : str
        ``"soft"`` or ``"none"`` (the preset's `Preset.dynamics`).
    """

    id: str
    body: Body
    motion: str
    category: str
    source: str
    split: str
    n_frames: int
    fps: float
    seed: int
    parts: tuple
    dynamics: str = "soft"

    @property
    def file(self) -> str:
        """Path of the sequence's file relative to the dataset folder."""
        return f"sequences/{self.id}.npz"


def motion_category(name: str) -> tuple[str, str]:
    """(category, source) of a registry motion name, from the registry's naming rule."""
    if name.startswith("mocap_"):
        return name[len("mocap_"):], "mocap"
    if name.startswith("proc_"):
        return name[len("proc_"):], "procedural"
    raise ValueError(f"motion name must start with 'mocap_' or 'proc_', got {name!r}")


def _seed(*parts) -> int:
    digest = hashlib.sha256("/".join(map(str, parts)).encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF


_GENERATOR_FILES = ("bodies.py", "keypoints.py", "build.py", "motion.py", "motions.py",
                    "retarget.py", "procedural.py", "deepmimic.py", "posing.py", "rig.py",
                    "dynamics.py", "assets/anny_keypoints.json",
                    # the smf_lite code the data are made with: the soft tissue's spring
                    # step and the retargeting's rotations
                    "../smf_lite/models/springs.py", "../smf_lite/geometry/rotations.py")


def _code_fingerprint(source: bytes) -> bytes:
    """The code of a Python file without comments, docstrings or formatting (its AST), so
    that editing documentation does not invalidate built datasets."""
    import ast

    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(body, list) and body and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree, annotate_fields=False).encode()


@functools.lru_cache(maxsize=1)
def generator_version() -> str:
    """Hash (8 hex digits) of the code and assets that compute a sequence, and of the
    versions of anny and libigl.

    Part of every sequence id: after a change to how data are made, a rebuild recomputes the
    sequences instead of serving stale files. Python files are hashed without comments and
    docstrings.
    """
    import importlib.metadata

    h = hashlib.sha256()
    here = os.path.dirname(os.path.abspath(__file__))
    for name in _GENERATOR_FILES:
        path = os.path.join(here, name)
        h.update(name.encode())
        if os.path.exists(path):
            with open(path, "rb") as fh:
                data = fh.read()
            h.update(_code_fingerprint(data) if name.endswith(".py") else data)
    for package in ("anny", "libigl"):  # anny's data, igl's QSlim triangulation
        try:
            h.update(f"{package}=={importlib.metadata.version(package)}".encode())
        except importlib.metadata.PackageNotFoundError:
            pass
    return h.hexdigest()[:8]


def dynamics_record(dynamics: str) -> dict:
    """What the manifest records about a dataset's dynamics: the option and, for
    ``"soft"``, every parameter of `data_tools.dynamics.SoftTissueConfig`."""
    if dynamics not in DYNAMICS:
        raise ValueError(f"dynamics must be one of {DYNAMICS}, got {dynamics!r}")
    return {"model": dynamics,
            "parameters": SoftTissueConfig().to_dict() if dynamics == "soft" else None}


def sample_spec(body: Body, motion: str, category: str, source: str, split: str,
                n_frames: int, fps: float, seed: int, parts: tuple,
                dynamics: str = "soft") -> SequenceSpec:
    """The :class:`SequenceSpec` of one sequence, its id hashed from everything that
    makes it (format and generator versions, body, motion, split, length, seed, parts,
    dynamics)."""
    key = json.dumps([FORMAT_VERSION, generator_version(), body.name, body.full_phenotype(), body.topology, motion,
                      split, n_frames, fps, seed, list(parts), dynamics_record(dynamics)],
                     sort_keys=True)
    h = hashlib.sha256(key.encode()).hexdigest()[:8]
    return SequenceSpec(id=f"{body.name}__{motion}__s{seed}__{h}", body=body, motion=motion,
                        category=category, source=source, split=split, n_frames=n_frames,
                        fps=fps, seed=seed, parts=parts, dynamics=dynamics)


def plan_sequences(preset: Preset) -> list[SequenceSpec]:
    """Expand a preset into its sequences (deterministic: same preset, same list).

    Returns
    -------
    list of SequenceSpec
        Ordered train, unseen_motion, unseen_shape, long.
    """
    if not isinstance(preset, Preset):
        raise TypeError(f"preset must be a Preset, got {type(preset).__name__}")
    bodies = preset.bodies()
    train_bodies = [b for b in bodies if b.name in preset.train_bodies]
    unseen_bodies = [b for b in bodies if b.name in preset.unseen_bodies]
    held = set(preset.held_out_categories)
    cats = {m: motion_category(m) for m in preset.motions}
    missing = held - {c for c, _ in cats.values()}
    if missing:
        raise ValueError(
            f"held_out_categories {sorted(missing)} match no motion of the preset"
        )
    train_motions = [m for m in preset.motions if cats[m][0] not in held]
    held_motions = [m for m in preset.motions if cats[m][0] in held]
    if not train_motions:
        raise ValueError("held_out_categories hold out every motion; nothing is left to train on")
    if preset.unseen_shape_motions is None:
        shape_motions = train_motions
    else:
        wrong = [m for m in preset.unseen_shape_motions if m not in train_motions]
        if wrong:
            raise ValueError(
                f"unseen_shape_motions must be training motions of the preset, got {wrong}"
            )
        shape_motions = list(preset.unseen_shape_motions)

    def variants(body, motion, split):
        category, source = cats[motion]
        n = preset.variations if source == "procedural" else 1
        return [sample_spec(body, motion, category, source, split, preset.n_frames, preset.fps,
                      _seed(preset.name, body.name, motion, k) if source == "procedural" else 0,
                      (motion,), preset.dynamics)
                for k in range(n)]

    specs = []
    for body in train_bodies:
        for motion in train_motions:
            specs += variants(body, motion, "train")
    for body in train_bodies:
        for motion in held_motions:
            specs += variants(body, motion, "unseen_motion")
    for body in unseen_bodies:
        for motion in shape_motions:
            specs += variants(body, motion, "unseen_shape")
    for k in range(preset.long_sequences):
        body = train_bodies[k % len(train_bodies)]
        seed = _seed(preset.name, "long", k)
        specs.append(sample_spec(body, f"long_{k}", "blend", "blend", "long", preset.long_frames,
                           preset.fps, seed, tuple(train_motions), preset.dynamics))
    ids = [s.id for s in specs]
    assert len(set(ids)) == len(ids), "sequence ids must be unique"
    return specs


# ----------------------------------------------------------------------------- the presets

_MOCAP_ALL = tuple(f"mocap_{c}" for c in (
    "walk", "run", "jump", "kick", "punch", "spin", "spinkick", "backflip", "cartwheel",
    "crawl", "roll", "dance_a", "dance_b", "getup_faceup", "getup_facedown",
))
_PROC_ALL = tuple(f"proc_{c}" for c in (
    "walk", "running", "jumping_jacks", "punching", "one_leg_jump", "chicken_wings",
    "shake_shoulders", "knees", "shake_arms", "shake_hips", "jiggle_on_toes",
))

tiny = Preset(
    name="tiny",
    train_bodies=("f_average", "m_muscular", "n_teen"),
    unseen_bodies=("child", "heavy_coarse"),
    motions=("mocap_walk", "mocap_run", "mocap_punch", "mocap_kick", "proc_jumping_jacks",
             "proc_shake_hips", "proc_shake_arms"),
    held_out_categories=("kick", "shake_arms"),
    n_frames=90,
    unseen_shape_motions=("mocap_walk", "proc_jumping_jacks"),
)
"""CI and notebook quick mode: 3 + 2 bodies, 6 motions (2 categories held out), 90 frames."""

small = Preset(
    name="small",
    train_bodies=("f_average", "m_average", "f_slim_tall", "m_muscular", "f_curvy",
                  "m_lean_short", "n_teen", "m_older_heavy"),
    unseen_bodies=("child", "elder", "heavy", "very_tall", "very_short", "heavy_coarse",
                   "f_athletic_qslim"),
    motions=_MOCAP_ALL + _PROC_ALL,
    held_out_categories=("kick", "dance_b", "one_leg_jump", "shake_shoulders"),
    n_frames=120,
    unseen_shape_motions=("mocap_walk", "mocap_run", "mocap_cartwheel", "mocap_dance_a",
                          "proc_jumping_jacks", "proc_shake_hips"),
    long_sequences=1,
    long_frames=1200,
)
"""Laptop lesson: 8 + 7 bodies, all 15 mocap clips and the 11 procedural categories."""

full = Preset(
    name="full",
    train_bodies=tuple(b for b in (
        "f_average", "m_average", "f_slim_tall", "m_muscular", "f_curvy", "m_lean_short",
        "n_teen", "m_older_heavy", "f_athletic", "m_tallish_slim")),
    unseen_bodies=("child", "elder", "heavy", "very_tall", "very_short", "m_average_coarse",
                   "heavy_coarse", "f_athletic_qslim"),
    motions=_MOCAP_ALL + _PROC_ALL,
    held_out_categories=("kick", "dance_b", "one_leg_jump", "shake_shoulders"),
    n_frames=240,
    variations=2,
    long_sequences=4,
    long_frames=4000,
)
"""Everything: 10 + 8 bodies, all motions, two variations of each procedural motion,
240-frame sequences and four 4,000-frame blends."""

PRESETS = {p.name: p for p in (tiny, small, full)}


def get_preset(name_or_preset) -> Preset:
    """A preset by name (``"tiny"``, ``"small"``, ``"full"``), or a `Preset` passed through."""
    if isinstance(name_or_preset, Preset):
        return name_or_preset
    if name_or_preset not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)} or a Preset, got {name_or_preset!r}")
    return PRESETS[name_or_preset]
