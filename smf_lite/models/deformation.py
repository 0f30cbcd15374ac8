"""Per-frame deformation f_D: rest mesh + per-frame motion -> per-face Jacobians.

Paper Sec. 3.3, Eq. 8:  J_k = J_0 + f_D(J_0, z_k, C); here, by default (switches below),
J_k = B_k Q_k (I + S_k) J_0 from each face's own keypoints.

For every face f of the rest mesh X0 the network reads

* J_0[f], the rest Jacobian (the tangent projector P_f = I - n_f n_f^T, i.e. the identity
  in the face frame; see :mod:`smf_lite.geometry.frames`), flattened to 9 numbers;
* C[f], per-face features of X0: normalised centroid, normal and Wave Kernel Signature,
  passed through a shallow *shared per-face PointNet* (a per-face MLP, a max-pool over
  all faces to a global feature, the global feature concatenated back to every face),
  trained jointly with f_D; C itself is also passed on, with (our addition, switch
  ``centroid_frequencies``) sin/cos Fourier features of the centroid at L octaves, which
  let a small MLP vary its output sharply over the body (at joints): fitting one training
  walk for 600 steps reached 2.6 cm L2-V with L = 6, 5.7 cm with C alone and 6.2 cm with
  neither (L = 0, the PointNet only);
* the frame's motion: with ``keypoint_heads`` (default) the face's own attention-weighted
  means of the frame's canonical keypoints (see "Reading the keypoints near a face");
  with ``global_frame_input`` (the paper's route) also z_k, the frame's kinetic code (K*D
  numbers; or, with ``use_kinetic_codes=False``, the raw scaled keypoint displacements,
  the NJF-style baseline) and a per-sequence context (the first frame's centred
  keypoints, see below). The offset head always reads the code and the context.

The first layer of the MLP is linear in the concatenation [face part, frame part], so it
is split into Linear maps whose outputs are added by broadcasting:
``W [a_f; b_k] = W_face a_f + W_frame b_k`` -> (m, H) + (T, H) -> (T, m, H). The face part
(features, PointNet, W_face, the attention weights) is computed once per mesh and forward
pass, not once per frame. The output (:func:`jacobians_from_output`) is a residual or a
rotation and a stretch, always multiplied by J_0 on the right, so predicted and
ground-truth Jacobians share the convention ``J n = 0``. The last layer starts at zero:
an untrained f_D returns the rest pose.

Global position (a choice beyond the paper; the Poisson solve only fixes shape): the
network also predicts a per-frame offset o_k (3 numbers) from the global PointNet feature
and the motion inputs; the mesh is then placed with its area-weighted centroid at
``anchor_k + o_k`` (see :class:`smf_lite.models.SMF`). With 3D keypoints o_k is a small,
pose-dependent gap and is predicted from the pose alone, so a character that walks 20 m
gets the same offsets as one walking on the spot; with 2D keypoints it carries the whole
translation and also reads the scaled 2D centroid motion c_k - c_0
(``offset_reads_centroid_motion``, default: only for D = 2; reading it for D = 3 too makes
the placement extrapolate on long walks, ``tests/test_smf.py`` shows it).

Reading the keypoints near a face (a choice beyond the paper, switch ``keypoint_heads``):
the paper's first layer adds one linear map of the frame's code to every face, so every
face reads the same mix of the whole pose and only deeper layers can specialise it. With
``keypoint_heads`` h > 0, every face also gets h attention distributions over the K
keypoints, computed from its rest-mesh features alone (so they are fixed per mesh, like
learned soft skinning weights over keypoints, but nobody gives them: they are trained with
f_D, no rig and no template), and reads the h weighted means of the frame's canonical,
centred keypoint positions. A forearm face can then pick its elbow and its wrist and turn
with the line between them, whatever the rest of the body does: this is what carries the
per-frame fit over to unseen combinations of limb motions.

Jacobian form (a choice beyond the paper, switch ``jacobian_form``): the paper's free 3x3
residual, trained with an L2 loss, averages rotations where the data are ambiguous, and an
average of rotations is a shrink (limbs thin out). ``rotation_stretch`` predicts a rotation
and a symmetric stretch instead (:func:`jacobians_from_output`).

Why a first-frame context: the codes describe gamma_k - gamma_0 only. If a clip does not
start in the rest pose of X0, nothing else tells f_D the absolute pose of frame 0, so by
default (``use_first_frame=True``) the centred, scaled first-frame keypoints are added to
the per-frame input.
"""
from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from smf_lite.geometry import PoissonSolver
from smf_lite.geometry.features import face_features_checked
from smf_lite.geometry.mesh import face_areas

from .encoding import fourier_features, octave_frequencies

__all__ = [
    "DeformationConfig",
    "DeformationNet",
    "MeshContext",
    "PerFacePointNet",
    "area_weighted_centroid",
    "jacobians_from_output",
    "prepare_mesh",
]


JACOBIAN_FORMS = {"residual": 9, "rotation_stretch": 12}
"""f_D's output form -> numbers per face (see :func:`jacobians_from_output`)."""


def jacobians_from_output(out: torch.Tensor, J0: torch.Tensor, form: str) -> torch.Tensor:
    """f_D's raw per-face output -> posed Jacobians; zero output gives J0 (the rest pose).

    Parameters
    ----------
    out : (..., m, 9) or (..., m, 12) tensor
    J0 : (m, 3, 3) rest Jacobians (tangent projectors)
    form : "residual" (9 numbers R: J = (J0 + R) J0, the paper's Eq. 8) or
        "rotation_stretch" (12 numbers: a rotation Q from two vectors e1 + u, e2 + v by
        Gram-Schmidt, the continuous 6D representation, and a symmetric stretch S from
        6 numbers; J = Q (I + S) J0: an average of such outputs is still a rotation times
        a stretch, never the shrink an average of free 3x3 matrices is)

    Returns
    -------
    J : (..., m, 3, 3) tensor
    """
    if form == "residual":
        return (J0 + out.unflatten(-1, (3, 3))) @ J0
    eye = torch.eye(3, dtype=out.dtype, device=out.device)
    a = out[..., 0:3] + eye[0]
    b = out[..., 3:6] + eye[1]
    x = a / a.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b = b - (x * b).sum(-1, keepdim=True) * x
    y = b / b.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    Q = torch.stack([x, y, torch.linalg.cross(x, y)], dim=-1)       # (..., m, 3, 3) columns
    d, o = out[..., 6:9], out[..., 9:12]
    S = torch.stack([d[..., 0], o[..., 0], o[..., 1],
                     o[..., 0], d[..., 1], o[..., 2],
                     o[..., 1], o[..., 2], d[..., 2]], -1).unflatten(-1, (3, 3))
    return Q @ (eye + S) @ J0


def bone_swing(d_ref: torch.Tensor, d: torch.Tensor, eps: float = 0.05) -> torch.Tensor:
    """The smallest rotation taking direction ``d_ref`` to ``d``, faded out for short lines.

    Parameters
    ----------
    d_ref : (m, 3) tensor, a face's bone in the reference layout
    d : (T, m, 3) tensor, the same bone in each frame
    eps : length below which a bone is too short to say where it points: the angle is
        scaled by |d_ref|^2 |d|^2 / ((|d_ref|^2 + eps^2)(|d|^2 + eps^2)), so zero-length
        bones (uniform attention, at the start of training) give the identity.

    Returns
    -------
    R : (T, m, 3, 3) tensor of rotations (Rodrigues' formula about d_ref x d)
    """
    la, lb = (d_ref ** 2).sum(-1, keepdim=True), (d ** 2).sum(-1, keepdim=True)
    a = d_ref * torch.rsqrt(la + 1e-12)        # (the small constants keep gradients finite
    b = d * torch.rsqrt(lb + 1e-12)            # at zero-length bones)
    gate = la / (la + eps ** 2) * lb / (lb + eps ** 2)                   # (T, m, 1)
    v = torch.linalg.cross(a.expand_as(b), b)                            # (T, m, 3)
    s = torch.sqrt((v ** 2).sum(-1, keepdim=True) + 1e-12)
    theta = gate * torch.atan2(s, (a * b).sum(-1, keepdim=True))         # (T, m, 1)
    zero = torch.zeros_like(v[..., 0])
    K = torch.stack([zero, -v[..., 2], v[..., 1], v[..., 2], zero, -v[..., 0],
                     -v[..., 1], v[..., 0], zero], -1).unflatten(-1, (3, 3))  # [v]x
    sin_c = (torch.sin(theta) / (s + 1e-9))[..., None]
    cos_c = ((1 - torch.cos(theta)) / (s ** 2 + 1e-12))[..., None]
    eye = torch.eye(3, dtype=d.dtype, device=d.device)
    return eye + sin_c * K + cos_c * (K @ K)


@dataclass
class DeformationConfig:
    """Hyperparameters of f_D and its per-face PointNet."""

    use_first_frame: bool = True    # add the centred first-frame keypoints to the input
    n_wks: int = 16                 # E, Wave Kernel Signature energies in C
    n_eigen: int = 64               # Laplacian eigenpairs behind the WKS
    pointnet_width: int = 64        # per-face MLP width of the PointNet
    pointnet_out: int = 32          # per-face and global feature size from the PointNet
    hidden: int = 128               # width of f_D's MLP (per face, per frame)
    n_layers: int = 3               # Linear layers of f_D (first split, last -> 9)
    offset_hidden: int = 64         # width of the global-offset head
    centroid_frequencies: int = 6   # L: sin/cos of the centroid at 2^0..2^(L-1) pi (0: off)
    offset_reads_centroid_motion: bool | None = None  # offset head reads c_k - c_0;
    # None: only for 2D keypoints (3D offsets then do not depend on where the body is)
    keypoint_heads: int = 8         # per-face attention heads over the K keypoints (0: off,
    # the paper's f_D reads the frame's code only); see "Reading the keypoints near a face"
    global_frame_input: bool = False  # the paper's route: every face's first layer also
    # reads the frame's whole input (code z_k, first frame); False: with keypoint_heads the
    # Jacobians read each face's own keypoints only (the code still drives the offset head)
    keypoint_swing: bool | None = None  # turn every face by the swing of its own "bone":
    # the line between its first two attention heads' keypoint means, from the reference
    # layout to the frame; f_D's output on top. None: on for 3D keypoints with
    # keypoint_heads >= 2 (True demands it, False switches it off)
    jacobian_form: str = "rotation_stretch"  # "residual": J = (J0 + R) J0, the paper's free
    # 3x3 residual; "rotation_stretch": J = Q (I + S) J0, a rotation Q (6D representation)
    # times a symmetric stretch S, both in the rest frame (limbs stay rigid, no shrinking)

    def __post_init__(self):
        for name in ("pointnet_width", "pointnet_out", "hidden", "offset_hidden"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"DeformationConfig.{name} must be a positive int, got {v!r}")
        if self.n_layers < 2:
            raise ValueError(f"DeformationConfig.n_layers must be >= 2, got {self.n_layers}")
        if not isinstance(self.keypoint_heads, int) or self.keypoint_heads < 0:
            raise ValueError(f"DeformationConfig.keypoint_heads must be an int >= 0, got "
                             f"{self.keypoint_heads!r}")
        if not self.global_frame_input and self.keypoint_heads < 1:
            raise ValueError("DeformationConfig: with global_frame_input=False the Jacobians "
                             "need keypoint_heads >= 1 (else they would read no motion)")
        if self.keypoint_swing not in (None, True, False):
            raise ValueError(f"DeformationConfig.keypoint_swing must be None, True or False, "
                             f"got {self.keypoint_swing!r}")
        if self.keypoint_swing and self.keypoint_heads < 2:
            raise ValueError(f"DeformationConfig.keypoint_swing=True needs keypoint_heads >= 2, "
                             f"got keypoint_heads={self.keypoint_heads}")
        if self.n_wks < 0:
            raise ValueError(f"DeformationConfig.n_wks must be >= 0, got {self.n_wks}")
        if self.jacobian_form not in JACOBIAN_FORMS:
            raise ValueError(f"DeformationConfig.jacobian_form must be one of "
                             f"{sorted(JACOBIAN_FORMS)}, got {self.jacobian_form!r}")
        if self.offset_reads_centroid_motion not in (None, True, False):
            raise ValueError(f"DeformationConfig.offset_reads_centroid_motion must be None, "
                             f"True or False, got {self.offset_reads_centroid_motion!r}")

    def resolved(self, keypoint_dim: int) -> DeformationConfig:
        """This config with its two automatic switches (None) decided for ``keypoint_dim``
        keypoint values: the offset head reads the centroid motion for 2D keypoints only,
        and faces turn by their bone's swing for 3D keypoints with at least two heads.
        The model decides them when it is built (:class:`DeformationNet`); the config keeps
        None, so that a config copied with another ``keypoint_dim`` decides them anew."""
        reads = self.offset_reads_centroid_motion
        swing = self.keypoint_swing
        return dataclasses.replace(
            self, offset_reads_centroid_motion=keypoint_dim == 2 if reads is None else reads,
            keypoint_swing=(keypoint_dim == 3 and self.keypoint_heads >= 2) if swing is None
            else swing)

    @property
    def feature_dim(self) -> int:
        """Per-face feature size: centroid 3 + normal 3 + E WKS values."""
        return 6 + self.n_wks

    @property
    def face_dim(self) -> int:
        """Face-part input of the first layer: J0 (9), PointNet (2P), and with
        ``centroid_frequencies`` L > 0 also C and the centroid's 6L Fourier features."""
        L = self.centroid_frequencies
        return 9 + 2 * self.pointnet_out + (self.feature_dim + 6 * L if L > 0 else 0)

    def to_dict(self) -> dict:
        return asdict(self)


class MeshContext:
    """Everything about one rest mesh that does not change over time, computed once.

    Attributes
    ----------
    vertices : (n, 3) float32 tensor, the rest vertices X0
    faces : (m, 3) int64 tensor
    solver : PoissonSolver (factorised once)
    features : (m, 6 + E) float32 tensor, C = [centroid, normal, WKS]
    J0 : (m, 3, 3) float32 tensor, rest Jacobians (tangent projectors)
    vertex_weights : (n,) float32 tensor, lumped area per vertex, summing to 1
        (for a triangulation-independent centroid)
    rest_offsets : (n, 3) float32 tensor
        Each vertex's component mean minus the whole mesh's weighted centroid at rest: keeps
        the relative placement of separate components (eyes, ...) after the solve.
    """

    def __init__(self, vertices, faces, n_wks: int = 16, n_eigen: int = 64):
        self.solver = PoissonSolver(vertices, faces)  # validates the mesh, the one check
        V, F = self.solver.vertices, self.solver.faces
        self.n_vertices, self.n_faces = V.shape[0], F.shape[0]
        self.faces = torch.as_tensor(F, dtype=torch.int64)
        self.vertices = torch.as_tensor(V, dtype=torch.float32)
        self.features = torch.as_tensor(face_features_checked(V, F, n_wks=n_wks, n_eigen=n_eigen))
        J0 = self.solver.jacobians(torch.as_tensor(V))                 # (m, 3, 3), float64
        self.J0 = J0.to(torch.float32)
        a = face_areas(V, F) / 3.0
        w = np.bincount(F.ravel(), weights=np.repeat(a, 3), minlength=V.shape[0])
        self.vertex_weights = torch.as_tensor(w / w.sum(), dtype=torch.float32)
        rest = self.vertices
        comp_mean = self.solver.component_means(rest)[..., self.solver.label_tensor(rest), :]
        self.rest_offsets = comp_mean - area_weighted_centroid(rest, self.vertex_weights)
        self.n_components = self.solver.n_components

    def __repr__(self):
        return (f"MeshContext(n={self.n_vertices}, m={self.n_faces}, "
                f"components={self.n_components}, features={tuple(self.features.shape)})")


def prepare_mesh(rest_vertices, faces, config: DeformationConfig | None = None) -> MeshContext:
    """Validate a rest mesh and build its :class:`MeshContext` (features, J0, solver)."""
    config = config or DeformationConfig()
    return MeshContext(rest_vertices, faces, n_wks=config.n_wks, n_eigen=config.n_eigen)


def area_weighted_centroid(X: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(..., n, 3) vertices, (n,) weights summing to 1 -> (..., 3) centroid."""
    return (X * weights.to(X)[:, None]).sum(-2)


class PerFacePointNet(nn.Module):
    """Shallow shared PointNet over faces: per-face MLP, max-pool, concatenate back.

    (m, F_in) features -> (m, 2 * pointnet_out) per-face codes, (pointnet_out,) global code.
    """

    def __init__(self, in_dim: int, width: int, out_dim: int):
        super().__init__()
        self.local = nn.Sequential(nn.Linear(in_dim, width), nn.ReLU(),
                                   nn.Linear(width, out_dim), nn.ReLU())
        self.mix = nn.Sequential(nn.Linear(2 * out_dim, 2 * out_dim), nn.ReLU())

    def forward(self, C: torch.Tensor):
        h = self.local(C)                                            # (m, P)
        g = h.max(dim=0).values                                      # (P,)
        out = self.mix(torch.cat([h, g.expand_as(h)], dim=-1))       # (m, 2P)
        return out, g


class DeformationNet(nn.Module):
    """f_D of Eq. 8 with the split first layer; see the module docstring."""

    def __init__(self, config: DeformationConfig, n_keypoints: int = 23, keypoint_dim: int = 3):
        super().__init__()
        if not isinstance(config, DeformationConfig):
            raise TypeError(f"config must be a DeformationConfig, got {type(config).__name__}")
        if keypoint_dim not in (2, 3):
            raise ValueError(f"keypoint_dim must be 2 or 3, got {keypoint_dim!r}")
        if config.keypoint_swing and keypoint_dim != 3:
            raise ValueError("DeformationConfig.keypoint_swing=True needs 3D keypoints, got "
                             f"keypoint_dim={keypoint_dim}")
        self.config = c = config.resolved(keypoint_dim)
        self.n_keypoints, self.keypoint_dim = K, D = n_keypoints, keypoint_dim
        self.code_size = K * D
        # the offset head reads c_k - c_0 (by default only for 2D keypoints, so that 3D
        # offsets do not depend on where the body is); faces turned by their bone's swing
        self.reads_centroid_motion, self.swing = c.offset_reads_centroid_motion, c.keypoint_swing
        # per-frame input: code (K*D) + first-frame context (K*D, optional) + the frame's
        # canonical centred keypoints (K*D, with keypoint_heads; last)
        self.frame_dim = self.code_size * (1 + int(c.use_first_frame) + int(c.keypoint_heads > 0))
        self.pointnet = PerFacePointNet(c.feature_dim, c.pointnet_width, c.pointnet_out)
        self.face_layer = nn.Linear(c.face_dim, c.hidden)            # W_face (bias here)
        if c.global_frame_input:
            self.frame_layer = nn.Linear(self.frame_dim, c.hidden, bias=False)  # W_frame
        layers = []
        for _ in range(c.n_layers - 2):
            layers += [nn.Linear(c.hidden, c.hidden), nn.ReLU()]
        if c.keypoint_heads:  # per-face attention over keypoints (time-independent weights)
            self.attend = nn.Linear(c.face_dim, c.keypoint_heads * K)
            if self.swing:  # uniform attention at the start: no bone, no swing
                nn.init.zeros_(self.attend.weight)
                nn.init.zeros_(self.attend.bias)
            self.local_layer = nn.Linear(c.keypoint_heads * D, c.hidden, bias=False)
        self.trunk = nn.Sequential(*layers)
        self.head = nn.Linear(c.hidden, JACOBIAN_FORMS[c.jacobian_form])
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        motion_dim = D if self.reads_centroid_motion else 0
        self.offset = nn.Sequential(
            nn.Linear(c.pointnet_out + self.frame_dim + motion_dim, c.offset_hidden), nn.ReLU(),
            nn.Linear(c.offset_hidden, 3))
        nn.init.zeros_(self.offset[-1].weight)
        nn.init.zeros_(self.offset[-1].bias)

    def face_term(self, ctx: MeshContext):
        """The time-independent part: (m, H) first-layer face term, (P,) global feature and,
        with ``keypoint_heads``, (m, heads, K) attention weights of every face over the
        keypoints (else None)."""
        C = ctx.features.to(self.face_layer.weight)
        J0 = ctx.J0.to(C)
        per_face, g = self.pointnet(C)                               # (m, 2P), (P,)
        parts = [J0.flatten(-2), per_face]
        L = self.config.centroid_frequencies
        if L > 0:  # C and Fourier features of the centroid: sharp detail for a small MLP
            parts += [C, fourier_features(C[:, :3], octave_frequencies(L, C.dtype, C.device))]
        a = torch.cat(parts, dim=-1)                                 # (m, face_dim)
        A = None
        if self.config.keypoint_heads:
            logits = self.attend(a).unflatten(-1, (self.config.keypoint_heads, -1))
            A = torch.softmax(logits, dim=-1)                        # (m, heads, K)
        return self.face_layer(a), g, A                              # (m, H), (P,), ...

    def forward(self, ctx: MeshContext, frame_inputs: torch.Tensor, centroid_motion: torch.Tensor,
                face_term=None, reference=None):
        """Posed Jacobians and global offsets for T frames.

        Parameters
        ----------
        ctx : MeshContext
        frame_inputs : (T, frame_dim) tensor
            Per-frame code (and first-frame context) from :meth:`SMF.motion_inputs`.
        centroid_motion : (T, D) tensor
            c_k - c_0, the keypoint centroid's motion (scaled); read by the offset head
            only with ``offset_reads_centroid_motion``.
        face_term : optional tuple from :meth:`face_term` (reuse it across windows).
        reference : (K, D) tensor, the reference layout in the units of the canonical
            keypoints of ``frame_inputs`` (needed by ``keypoint_swing``).

        Returns
        -------
        J : (T, m, 3, 3) tensor (see :func:`jacobians_from_output`)
        offsets : (T, 3) tensor, o_k
        """
        c = self.config
        T = frame_inputs.shape[0]
        a, g, A = face_term if face_term is not None else self.face_term(ctx)  # (m, H), (P,)
        pre = a.unsqueeze(0).expand(T, -1, -1)                               # (T, m, H)
        if c.global_frame_input:
            pre = pre + self.frame_layer(frame_inputs).unsqueeze(1)           # + (T, 1, H)
        if A is not None:  # each face reads its own mix of the frame's keypoints, per head
            P = frame_inputs[:, -self.code_size:].unflatten(-1, (self.n_keypoints, self.keypoint_dim))
            near = torch.einsum("mhk,tkd->tmhd", A, P)                        # (T, m, heads, D)
            pre = pre + self.local_layer(near.flatten(2))                     # (T, m, H)
        h = torch.relu(pre)                                                   # (T, m, H)
        out = self.head(self.trunk(h))                                       # (T, m, 9|12)
        J = jacobians_from_output(out, ctx.J0.to(out), self.config.jacobian_form)  # (T,m,3,3)
        if self.swing:
            if reference is None:
                raise ValueError("keypoint_swing needs the reference layout (reference=...)")
            rest = torch.einsum("mhk,kd->mhd", A, reference.to(A))            # (m, heads, D)
            J = bone_swing(rest[:, 1] - rest[:, 0], near[..., 1, :] - near[..., 0, :]) @ J
        parts = [g.expand(T, -1), frame_inputs]
        if self.reads_centroid_motion:
            parts.append(centroid_motion)
        o_in = torch.cat(parts, dim=-1)
        return J, self.offset(o_in)                                          # (T, 3)
