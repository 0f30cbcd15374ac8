"""The assembled model: keypoints over time + any rest mesh -> the animated mesh.

    codes   = E(gamma - gamma_0)            kinetic codes, frozen after stage 1 (Sec. 3.2)
    J_posed = f_D(J_0, codes, C)            per-frame Jacobians (Sec. 3.3, Eq. 8), on the
                                            keypoint rig's J_rig with ``rig_prior``
    J       = J_posed + J^C                 optional temporal correction (Sec. 3.4)
    X       = Poisson(J), placed in space   (Sec. 3.4, last paragraph)

With ``kinetic.canonical_rotation`` (3D keypoints) each frame's best-fit rotation R_k onto
a reference layout is factored out: the codes and f_D see every frame turned back, and
f_D's Jacobians and offsets are turned forward, J_k = R_k J_k^canonical, so turning the
input turns the output by the same rotation.

Placement: the solve fixes shape only. The components keep their rest placement and the
mesh's area-weighted centroid goes to ``anchor_k + o_k``: for 3D keypoints the anchor is
the keypoints' centroid and o_k (f_D's offset head, plus the rig's centroid's gap to the
keypoints' with ``rig_prior``) a small pose-dependent gap; for 2D
keypoints the anchor is the rest mesh's centroid and o_k carries the whole translation.

Shapes: T frames, K keypoints (in ``config.keypoint_names`` order), D = 2 or 3, n vertices,
m faces.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from smf_lite.geometry.fine import FineMesh, fine_solve
from smf_lite.geometry.keypoint_rig import KeypointRig, KeypointRigConfig
from smf_lite.geometry.mesh_context import MeshContext, area_weighted_centroid
from smf_lite.geometry.poisson import PoissonSolver

from .config import SMFConfig
from .correction import TemporalCorrection
from .deformation import DeformationNet, prepare_mesh
from .inputs import MotionInputs, check_keypoints
from .kinetic_codes import KineticAutoencoder
from .springs import acceleration, spring_drive, surface_acceleration

__all__ = ["CHUNK_FRAMES", "SMF", "SMFConfig"]

CHUNK_FRAMES = 32
"""Frames per f_D call (:meth:`SMF.posed_jacobians`): bounds memory on long clips; the
result does not depend on it."""


class SMF(nn.Module):
    """Self-supervised Motion Fields: the kinetic codes, f_D and, when configured, the
    temporal correction, from one :class:`SMFConfig`."""

    def __init__(self, config: SMFConfig | None = None):
        super().__init__()
        config = config or SMFConfig()
        if not isinstance(config, SMFConfig):
            raise TypeError(f"config must be an SMFConfig, got {type(config).__name__}")
        self.config = config
        K, D = config.n_keypoints, config.keypoint_dim
        self.kinetic = KineticAutoencoder(config.kinetic, K, D)
        self.deformation = DeformationNet(config.deformation, K, D)
        self.rig = None  # the keypoint rig f_D's Jacobians start from (``rig_prior``)
        if self.deformation.config.rig_prior:
            if not config.keypoint_names:
                raise ValueError("DeformationConfig.rig_prior needs SMFConfig.keypoint_names: "
                                 "the rig's bones join keypoints by name, got None")
            self.rig = KeypointRig(config.keypoint_names, config=KeypointRigConfig(
                weights=self.deformation.config.rig_weights))
        self.correction = None  # the temporal correction (Sec. 3.4), when configured
        if config.correction is not None:
            self.correction = TemporalCorrection(config.correction,
                                                 face_dim=config.deformation.feature_dim)

    # ------------------------------------------------------------------ inputs
    def prepare(self, rest_vertices, faces, rest_keypoints=None) -> MeshContext:
        """Validate a rest mesh and compute its time-independent context once. A model on
        the keypoint rig (``self.rig``, ``DeformationConfig.rig_prior``) also needs
        ``rest_keypoints`` (K, 3), the keypoints located on this rest mesh in
        ``config.keypoint_names`` order, to bind the rig to it; other models ignore them."""
        if faces is None or (hasattr(faces, "__len__") and len(faces) == 0):
            raise ValueError("faces: the rest mesh has no faces; SMF needs a triangle mesh "
                             "(faces of shape (m, 3), m >= 1)")
        ctx = prepare_mesh(rest_vertices, faces, self.config.deformation)
        if self.rig is not None:
            if rest_keypoints is None:
                raise ValueError(
                    "rest_keypoints: this model starts f_D from a keypoint rig "
                    "(DeformationConfig.rig_prior) and needs the keypoints located on the rest "
                    f"mesh, ({self.config.n_keypoints}, 3) in config.keypoint_names order; got None")
            ctx.rig = self.rig.bind(ctx.vertices.double().numpy(), rest_keypoints,
                                    ctx.faces.cpu().numpy())
            length = self.deformation.config.rig_screen
            if length is not None:
                ctx.screened = PoissonSolver(ctx.solver.vertices, ctx.solver.faces,
                                             screen=1.0 / length ** 2)
        return ctx

    @property
    def needs_rest_keypoints(self) -> bool:
        """Whether :meth:`prepare` and :meth:`animate` need ``rest_keypoints`` (the rig prior)."""
        return self.rig is not None

    def motion_inputs(self, keypoints) -> MotionInputs:
        """Everything f_D and the correction read of (T, K, D) keypoints (an array or a
        tensor, checked here once). The rotations R_k (canonical -> world; None when
        ``canonical_rotation`` is off) are fitted once, for the codes, the context and the
        centroid motion alike."""
        cfg = self.config
        keypoints = check_keypoints(keypoints, cfg.n_keypoints, cfg.keypoint_dim,
                                    cfg.keypoint_names).to(torch.float32)
        keypoints = self.kinetic.in_body_units(keypoints)
        scale = self.kinetic.scale.to(keypoints)
        R = self.kinetic.rotations(keypoints)                                   # (T, D, D)
        per_frame = self.kinetic.displacements(keypoints, R)                    # (T, K*D)
        if cfg.use_kinetic_codes:
            per_frame = self.kinetic.codes(per_frame)                           # (T, K*D)
        centroid = keypoints.mean(dim=1)                                        # (T, D)
        rel = keypoints - centroid[:, None]                                     # (T, K, D)
        if R is not None:
            rel = rel @ R                                                       # rows: R_k^T x
        parts = [per_frame]
        if cfg.deformation.use_first_frame:  # frame 0's canonical, centred keypoints
            parts.append((rel[0].flatten() / scale).expand(keypoints.shape[0], -1))
        if cfg.deformation.keypoint_heads:  # the frame's own canonical, centred keypoints
            parts.append(rel.flatten(1) / scale)
        motion = (centroid - centroid[:1]) / scale                              # (T, D)
        if R is not None:
            motion = (R.transpose(-1, -2) @ motion[..., None])[..., 0]
        return MotionInputs(keypoints, torch.cat(parts, -1), motion, R, acceleration(keypoints))

    # ------------------------------------------------------------------ the model
    def posed_jacobians(self, ctx: MeshContext, motion: MotionInputs, face_term=None,
                        chunk: int | None = None, return_rig: bool = False):
        """Per-frame posed Jacobians J_k (Eq. 8), turned forward by R_k, and offsets o_k.
        On the keypoint rig (``rig_prior``) J_k = J_rig,k J_k^canonical instead: the rig's
        Jacobian of each face (``ctx.rig`` posed by the frame's keypoints, J = G X_rig) after
        f_D's rotation and stretch, and o_k also carries the rig's centroid's gap to the
        keypoints' centroid, so a zero f_D output reproduces the rig exactly.

        ``face_term``: optional ``self.deformation.face_term(ctx)`` (the time-independent
        first layer, shared by crops of one mesh); ``chunk``: frames per f_D call (default
        :data:`CHUNK_FRAMES`; bounds memory, the result does not depend on it).
        Returns J_posed (T, m, 3, 3) and offsets (T, 3); with ``return_rig`` also the rig's
        posed vertices (T, n, 3), None without the rig, for :meth:`solve` to reuse.
        """
        chunk = chunk or CHUNK_FRAMES
        if face_term is None:
            face_term = self.deformation.face_term(ctx)
        reference = self.kinetic.reference / self.kinetic.scale  # in f_D's canonical units
        Js, offs, rigs = [], [], []
        for s in range(0, motion.n_frames, chunk):
            part = motion.crop(s, s + chunk)
            X_rig = joints = None
            if ctx.rig is not None:
                X_rig, joints = self.rig_pose(ctx, part.keypoints, part.rotations)
            J, o = self.deformation(ctx, part.frame_inputs, part.centroid_motion,
                                    face_term=face_term, reference=reference, joints=joints)
            if part.rotations is not None:
                R = part.rotations.to(J)
                o = torch.einsum("tij,tj->ti", R, o)
                if ctx.rig is None:
                    J = torch.einsum("tij,tmjk->tmik", R, J)                  # R_k J_k
            if ctx.rig is not None:
                X_rig = X_rig.to(J)                                           # (t, n, 3)
                J = ctx.solver.jacobians(X_rig).to(J) @ J                     # J_rig J_k
                gap = area_weighted_centroid(X_rig, ctx.vertex_weights.to(J)) - \
                    part.keypoints.to(J).mean(dim=1)
                o = o + gap
                rigs.append(X_rig)
            Js.append(J)
            offs.append(o)
        if not return_rig:
            return torch.cat(Js), torch.cat(offs)
        return torch.cat(Js), torch.cat(offs), torch.cat(rigs) if rigs else None

    def rig_pose(self, ctx: MeshContext, keypoints: torch.Tensor, rotations=None):
        """The keypoint rig bound to ``ctx`` posed by (T, K, 3) keypoints: its vertices
        (T, n, 3) and each keypoint's joint rotation (T, K, 6: the first two columns minus
        the identity's; the root's relative to the frame's rotation R_k, ``rotations``),
        float32 on the keypoints' device: inputs of f_D, no gradient flows through them."""
        kp = keypoints.detach().to("cpu", torch.float64).numpy()
        R = self.rig.bone_rotations(ctx.rig.rest_keypoints, kp)                  # (T, B, 3, 3)
        root = None if rotations is None else rotations.detach().to("cpu", torch.float64).numpy()
        L = self.rig.joint_rotations(R, root)                                    # (T, K, 3, 3)
        joints = (L[..., :2] - np.eye(3)[:, :2]).transpose(0, 1, 3, 2).reshape(*L.shape[:2], 6)
        X = self.rig.pose(ctx.rig, kp, rotations=R)
        return tuple(torch.as_tensor(x, dtype=torch.float32, device=keypoints.device)
                     for x in (X, joints))

    def solve(self, ctx: MeshContext, J: torch.Tensor, motion: MotionInputs,
              offsets: torch.Tensor, rig_surface: torch.Tensor | None = None) -> torch.Tensor:
        """(T, m, 3, 3) Jacobians -> (T, n, 3) vertices, placed (see module docstring):
        the mesh's area-weighted centroid goes to the frame's anchor plus ``offsets``.
        Screened toward the rig (``ctx.screened``, ``DeformationConfig.rig_screen``) the
        solve also holds the surface near the rig's posed one, and ``offsets`` (the rig's
        centroid plus f_D's offset) move it by f_D's offset: J = J_rig and a zero offset
        give the rig exactly. ``rig_surface``: the rig's posed vertices (T, n, 3) when
        already at hand (:meth:`posed_jacobians` with ``return_rig``), else posed here."""
        keypoints = motion.keypoints
        if self.config.keypoint_dim == 3:  # the keypoints' centroid
            anchor = keypoints.mean(dim=1)                                      # (T, 3)
        else:                              # the rest mesh's centroid
            rest = area_weighted_centroid(ctx.vertices, ctx.vertex_weights)
            anchor = rest.to(keypoints).expand(keypoints.shape[0], 3)
        if ctx.screened is not None:
            X_rig = (rig_surface if rig_surface is not None
                     else self.rig_pose(ctx, keypoints, motion.rotations)[0]).to(J)  # (T, n, 3)
            X = ctx.screened.solve(J) + ctx.screened.anchor_term(X_rig)
            shift = anchor.to(X) + offsets - area_weighted_centroid(X_rig, ctx.vertex_weights.to(X))
            return X + shift[:, None, :]
        X = ctx.solver.solve(J)                                                  # (T, n, 3)
        X = X + ctx.rest_offsets.to(X)                                           # components
        X = X - area_weighted_centroid(X, ctx.vertex_weights)[:, None, :]
        return X + (anchor.to(X) + offsets)[:, None, :]

    def _reads_surface(self) -> bool:
        """Whether the correction reads f_D's own surface (its springs, or its drive)."""
        cfg = self.correction.config
        return cfg.spring or (cfg.drive and not self._keypoint_drive())

    def _keypoint_drive(self) -> bool:
        """``drive_source="keypoints"`` where it applies (3D keypoints, keypoint heads)."""
        return (self.correction.config.drive_source == "keypoints"
                and self.config.keypoint_dim == 3 and self.config.deformation.keypoint_heads)

    def correct(self, ctx: MeshContext, J_posed: torch.Tensor, offsets: torch.Tensor,
                motion: MotionInputs, surface: torch.Tensor | None = None,
                rig_surface: torch.Tensor | None = None) -> torch.Tensor:
        """(T, m, 3, 3) posed Jacobians + their correctives J^C (Sec. 3.4). The correction
        works in the keypoints' canonical frame, like f_D. Its drive (each face's
        acceleration) and its springs read f_D's own placed surface ``surface`` (solved
        here unless given) or, with ``drive_source="keypoints"``, the keypoints each face
        attends to: inputs, nothing is trained through them. ``rig_surface``: as in
        :meth:`solve`."""
        if self.correction is None:  # switched off: the per-frame Jacobians
            return J_posed
        R = None if motion.rotations is None else motion.rotations.to(J_posed)
        J_can = J_posed if R is None else torch.einsum("tji,tmjk->tmik", R, J_posed)  # R^T J
        cfg = self.correction.config
        if surface is None and self._reads_surface():
            with torch.no_grad():
                surface = self.solve(ctx, J_posed.detach(), motion, offsets.detach(),
                                     rig_surface)
        drive = spring = frames = None
        if cfg.drive:
            with torch.no_grad():
                if self._keypoint_drive():
                    weights = self.deformation.face_term(ctx)[2].mean(1)         # (m, K)
                    drive = torch.einsum("mk,tkd->tmd", weights,
                                         motion.acceleration.to(weights))
                else:
                    drive = surface_acceleration(surface, ctx.faces)
            if R is not None:
                drive = drive @ R                                             # R_k^T a
        if cfg.spring:
            spring, frames = spring_drive(surface, ctx.faces)
            if R is not None:
                frames = torch.einsum("tji,tmjk->tmik", R, frames)
        G = ctx.solver.jacobian                                          # J = G X
        corr = self.correction(J_can, ctx.J0.to(J_posed), drive=drive,
                              face_features=ctx.features.to(J_posed),
                              displacement_jacobians=G.of_face_displacements,
                              face_areas=G.as_tensor("face_areas", J_posed.dtype, J_posed.device),
                              spring_drive=spring, frames=frames)
        corr = corr if R is None else torch.einsum("tij,tmjk->tmik", R, corr)
        return J_posed + corr

    def forward(self, ctx: MeshContext, motion: MotionInputs, *, correction: bool = True,
                face_term=None, return_static: bool = False):
        """The model, top to bottom: motion inputs -> f_D -> [correction] -> Poisson -> X.

        ``ctx`` from :meth:`prepare`, ``motion`` from :meth:`motion_inputs` (or a crop);
        ``correction=False`` runs f_D alone; ``face_term`` (``deformation.face_term(ctx)``)
        may be shared across crops. Returns X (T, n, 3) and J (T, m, 3, 3), with
        ``return_static`` also the uncorrected X_static and J_posed. One Poisson solve per
        output: the surface the correction reads is X_static where no gradient flows."""
        J_posed, offsets, X_rig = self.posed_jacobians(ctx, motion, face_term, return_rig=True)
        if not correction or self.correction is None:
            X = self.solve(ctx, J_posed, motion, offsets, X_rig)             # Poisson, placed
            return (X, J_posed, X, J_posed) if return_static else (X, J_posed)
        # the static output needs its own solve only where a gradient flows through it
        static_grad = torch.is_grad_enabled() and (J_posed.requires_grad or offsets.requires_grad)
        surface = None  # f_D's own surface: what the correction reads (no gradient)
        if self._reads_surface() or (return_static and not static_grad):
            with torch.no_grad():
                surface = self.solve(ctx, J_posed.detach(), motion, offsets.detach(), X_rig)
        J = self.correct(ctx, J_posed, offsets, motion, surface=surface,
                         rig_surface=X_rig)                                   # + J^C
        X = self.solve(ctx, J, motion, offsets, X_rig)                       # Poisson, placed
        if not return_static:
            return X, J
        X_static = self.solve(ctx, J_posed, motion, offsets, X_rig) if static_grad else surface
        return X, J, X_static, J_posed

    # ------------------------------------------------------------------ public API
    @torch.no_grad()
    def animate(self, rest_vertices, faces, keypoints, *, rest_keypoints=None,
                context: MeshContext | None = None, fine: FineMesh | None = None,
                correction: bool = True, return_static: bool = False):
        """Animate a rest mesh of any triangulation with a keypoint sequence.

        Parameters
        ----------
        rest_vertices : (n, 3) array or tensor, the character in its rest pose (metres)
        faces : (m, 3) int array or tensor
        keypoints : (T, K, D) array or tensor, in ``config.keypoint_names`` order
        rest_keypoints : (K, 3), the keypoints located on the rest mesh; needed by a model
            on the keypoint rig (:attr:`needs_rest_keypoints`) unless ``context`` is given
        context : optional MeshContext of (rest_vertices, faces), to skip :meth:`prepare`
        fine : optional `smf_lite.geometry.FineMesh` whose coarse mesh is this one: the
            Jacobians predicted here (screened toward the rig: those of the solved
            surface), each fine face taking its coarse face's, are solved on the fine mesh
            (`smf_lite.geometry.fine_solve`)
        correction : False skips the temporal correction (what f_D alone predicts)
        return_static : also return the output without the correction, from the same pass

        Returns
        -------
        X : (T, n, 3) float32, or (T, n_fine, 3) with ``fine``; numpy if ``keypoints`` is
            numpy, else a tensor. With ``return_static``, (X, X_static).
        """
        as_numpy = not isinstance(keypoints, torch.Tensor)
        if isinstance(keypoints, (list, tuple)):
            keypoints = np.asarray(keypoints, dtype=np.float32)
        was_training = self.training
        self.eval()
        try:
            motion = self.motion_inputs(keypoints)  # checked here, once
            ctx = (context if context is not None
                   else self.prepare(rest_vertices, faces, rest_keypoints))
            if fine is not None and tuple(fine.coarse_faces.shape) != (ctx.n_faces, 3):
                raise ValueError(f"animate: fine was prepared for a coarse mesh of "
                                 f"{fine.coarse_faces.shape[0]} faces, this mesh has "
                                 f"{ctx.n_faces}")
            out = self(ctx, motion, correction=correction, return_static=return_static)
            outputs = [out[:2], out[2:]] if return_static else [out]
            if fine is not None:  # screened, the fine faces take the solved surface's Jacobians
                outputs = [(fine_solve(fine, J_ if ctx.screened is None
                                       else ctx.solver.jacobians(X_).to(J_), X_), J_)
                           for X_, J_ in outputs]
        finally:
            self.train(was_training)
        outputs = [X_.numpy() if as_numpy else X_ for X_, _ in outputs]
        return tuple(outputs) if return_static else outputs[0]

    # ------------------------------------------------------------------ training support
    def train(self, mode: bool = True):
        super().train(mode)
        if mode and not any(p.requires_grad for p in self.kinetic.parameters()):
            self.kinetic.eval()  # a frozen encoder stays in eval mode
        return self

    # ------------------------------------------------------------------ checkpoints
    def save(self, path, extra: dict | None = None):
        """Write config (with the keypoint layout) and weights (:mod:`smf_lite.io.checkpoint`)."""
        from smf_lite.io.checkpoint import save_checkpoint

        return save_checkpoint(path, self, self.config.to_dict(), extra=extra)

    @classmethod
    def load(cls, path, *, n_keypoints=None, keypoint_dim=None, keypoint_names=None,
             return_extra: bool = False):
        """Build the model a checkpoint describes and load its weights.

        ``n_keypoints`` / ``keypoint_dim`` / ``keypoint_names``, if given, must match the
        checkpoint's keypoint layout (else ValueError naming both).
        """
        from smf_lite.io.checkpoint import load_checkpoint

        payload = load_checkpoint(path, n_keypoints=n_keypoints, keypoint_dim=keypoint_dim,
                                  keypoint_names=keypoint_names)
        model = cls(SMFConfig.from_dict(payload["config"]))
        model.load_weights(payload, source=str(path))
        model.eval()
        return (model, payload["extra"]) if return_extra else model

    def load_weights(self, payload, source: str = "checkpoint") -> None:
        """Load a checkpoint's weights (a path, or the dict it holds) into this model; a
        config mismatch is named."""
        from smf_lite.io.checkpoint import current_config, load_checkpoint

        if not isinstance(payload, dict):
            payload = load_checkpoint(payload)
        diff = self.config.mismatches(current_config(payload["config"]))
        if diff:
            raise ValueError(f"{source} was written for a different SMFConfig: " + "; ".join(diff))
        self.load_state_dict(payload["state_dict"])

