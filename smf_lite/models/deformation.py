"""Per-frame deformation f_D: rest mesh + one frame's motion -> per-face Jacobians.

Paper Sec. 3.3, Eq. 8: J_k = J_0 + f_D(J_0, z_k, C). For every face f of the rest mesh the
network reads J_0[f] (the tangent projector, 9 numbers), C[f] (normalised centroid, normal
and Wave Kernel Signature) through a shared per-face PointNet (a per-face MLP, max-pooled
to a global feature that goes back to every face), and the frame's motion.

The first layer is linear in [face part, frame part], so it is split:
``W [a_f; b_k] = W_face a_f + W_frame b_k``, (m, H) + (T, H) -> (T, m, H); the face part
(features, PointNet, W_face, the attention over keypoints) is computed once per mesh, not
once per frame. The output is always multiplied by J_0 on the right (``J n = 0``, like the
ground truth) and the last layer starts at zero: an untrained f_D returns the rest pose.
An offset head places the mesh (:class:`smf_lite.models.SMF` explains the placement).

Beyond the paper (switches of :class:`DeformationConfig`, explained in docs/model.md):
each face reads its own attention-weighted means of the frame's keypoints
(``keypoint_heads``); the output is a rotation times a stretch (``jacobian_form``),
applied on top of the keypoint rig's Jacobian of the face (``rig_prior``, in
:class:`smf_lite.models.SMF`) or turned with the swing of the face's own "bone"
(``keypoint_swing``), and with ``keep_area`` scaled to keep each face's area; the centroid's Fourier features and the first frame's keypoints are
inputs too.

Shapes: T frames, m faces, n vertices, K keypoints, D values each, H hidden width.
"""
from __future__ import annotations

import torch
from torch import nn

from smf_lite.geometry.mesh_context import MeshContext, area_weighted_centroid

from .config import JACOBIAN_FORMS, DeformationConfig
from .encoding import fourier_features, octave_frequencies

__all__ = ["DeformationConfig", "DeformationNet", "MeshContext", "PerFacePointNet",
           "area_weighted_centroid", "jacobians_from_output", "keep_face_areas", "prepare_mesh"]


def jacobians_from_output(out: torch.Tensor, J0: torch.Tensor, form: str) -> torch.Tensor:
    """f_D's raw per-face output (..., m, 9 or 12) and the (m, 3, 3) rest Jacobians J0 (tangent
    projectors) -> posed Jacobians (..., m, 3, 3); zero output gives J0, the rest pose.
    ``form="residual"``: 9 numbers R, J = (J0 + R) J0 (Eq. 8). ``"rotation_stretch"``: 12
    numbers, a rotation Q by Gram-Schmidt from e1 + u, e2 + v (the continuous 6D representation)
    and a symmetric stretch S from 6, J = Q (I + S) J0; an average of such outputs is still a
    rotation times a stretch, never the shrink an average of free 3x3 matrices is."""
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


def keep_face_areas(J: torch.Tensor) -> torch.Tensor:
    """(..., m, 3, 3) Jacobians of rank 2 (``J n = 0``) scaled so that each keeps its face's
    area: divided by the square root of the area factor, the product of J's two non-zero
    singular values, sqrt(e_2(J^T J)) = sqrt(((tr G)^2 - tr G^2) / 2) for G = J^T J."""
    G = J.transpose(-1, -2) @ J
    tr = G.diagonal(dim1=-2, dim2=-1).sum(-1)
    e2 = 0.5 * (tr ** 2 - (G * G.transpose(-1, -2)).sum((-1, -2)))
    area = e2.clamp_min(1e-12).sqrt()                                      # (..., m)
    return J * area.rsqrt()[..., None, None]


def bone_swing(d_ref: torch.Tensor, d: torch.Tensor, eps: float = 0.05) -> torch.Tensor:
    """Each face's bone in the reference layout ``d_ref`` (m, 3) and in every frame ``d``
    (T, m, 3) -> (T, m, 3, 3) smallest rotations taking d_ref to d (Rodrigues' formula about
    d_ref x d). Bones shorter than ``eps`` cannot say where they point, so the angle is scaled
    by |d_ref|^2 |d|^2 / ((|d_ref|^2 + eps^2)(|d|^2 + eps^2)): zero-length bones (uniform
    attention, at the start of training) give the identity."""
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


def prepare_mesh(rest_vertices, faces, config: DeformationConfig | None = None) -> MeshContext:
    """Validate a rest mesh and build its :class:`MeshContext` (features, J0, solver)."""
    config = config or DeformationConfig()
    return MeshContext(rest_vertices, faces, n_wks=config.n_wks, n_eigen=config.n_eigen)


class PerFacePointNet(nn.Module):
    """Shallow shared PointNet over faces (per-face MLP, max-pool, concatenate back): (m, F_in)
    features -> (m, 2 * pointnet_out) per-face codes, (pointnet_out,) global code."""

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
        if config.rig_prior and keypoint_dim != 3:
            raise ValueError("DeformationConfig.rig_prior=True needs 3D keypoints, got "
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
        # on the rig: the same attention also reads each keypoint's joint rotation (6 numbers)
        self.reads_joints = bool(c.rig_prior and c.joint_inputs and c.keypoint_heads)
        if self.reads_joints:
            self.joint_layer = nn.Linear(c.keypoint_heads * 6, c.hidden, bias=False)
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
                face_term=None, reference=None, joints=None):
        """Posed Jacobians J (T, m, 3, 3) (:func:`jacobians_from_output`) and global offsets
        o_k (T, 3) of T frames on mesh ``ctx``. ``frame_inputs`` (T, frame_dim): per-frame codes
        (and first-frame context) from :meth:`SMF.motion_inputs`; ``centroid_motion`` (T, D):
        c_k - c_0, the keypoint centroid's motion (scaled), read by the offset head only with
        ``offset_reads_centroid_motion``; ``face_term``: :meth:`face_term`'s tuple, to reuse
        across windows; ``reference`` (K, D): the reference layout in the units of the canonical
        keypoints of ``frame_inputs`` (needed by ``keypoint_swing``); ``joints`` (T, K, 6): each
        keypoint's joint rotation on the rig, its first two columns minus those of the
        identity (read with ``joint_inputs`` on the rig)."""
        c = self.config
        T = frame_inputs.shape[0]
        a, g, A = face_term if face_term is not None else self.face_term(ctx)  # (m, H), (P,)
        pre = a.unsqueeze(0).expand(T, -1, -1)                               # (T, m, H)
        if c.global_frame_input:
            pre = pre + self.frame_layer(frame_inputs).unsqueeze(1)           # + (T, 1, H)
        if A is not None:  # each face reads its own mix of the frame's keypoints, per head
            P = frame_inputs[:, -self.code_size:].unflatten(-1, (self.n_keypoints,
                                                                 self.keypoint_dim))
            near = torch.einsum("mhk,tkd->tmhd", A, P)                        # (T, m, heads, D)
            if c.keypoint_positions:
                pre = pre + self.local_layer(near.flatten(2))                 # (T, m, H)
            if self.reads_joints:
                if joints is None:
                    raise ValueError("joint_inputs on the rig needs the joints (joints=...)")
                bent = torch.einsum("mhk,tkd->tmhd", A, joints.to(A))          # (T, m, heads, 6)
                pre = pre + self.joint_layer(bent.flatten(2))
        h = torch.relu(pre)                                                   # (T, m, H)
        out = self.head(self.trunk(h))                                       # (T, m, 9|12)
        J = jacobians_from_output(out, ctx.J0.to(out), self.config.jacobian_form)  # (T,m,3,3)
        if c.keep_area:  # a shape change only: on the rig, the areas are the rig's
            J = keep_face_areas(J)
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
