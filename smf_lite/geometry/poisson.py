"""Vertices from per-face Jacobians: the differentiable Poisson solve of NJF.

Given target Jacobians J (one 3x3 matrix per face, see ``frames.py`` for the
convention), the vertices whose own Jacobians are closest to J in the area-weighted
least-squares sense,

    X* = argmin_X  sum_f area_f || (G X)_f - J_f ||^2 ,

solve the Poisson system (the normal equations)

    L X = G^T M J,        L = G^T M G  (n x n cotangent Laplacian).

L is singular: adding a constant to all vertices of one connected component changes no
Jacobian. We make it invertible by **pinning one vertex per component** (adding
``w e_p e_p^T`` for the component's first vertex p; the right-hand side is orthogonal
to every per-component constant, so the pinned system returns an exact solution of the
singular one with X_p = 0). Then we **centre each component** (subtract its mean).

Translation convention: ``solve`` returns the unique least-squares solution whose every
connected component has mean zero. It fixes shape, not position. To put the components
back where a reference mesh has them, pass ``like=X_ref`` (or call
:meth:`PoissonSolver.translate_like`): each component is shifted to the mean of the
same component in ``X_ref``.

**Screened** (``screen=lam > 0``): the solve also holds the vertices near an anchor
surface Y, ``argmin_X sum_f area_f ||(G X)_f - J_f||^2 + lam sum_i mass_i ||X_i - Y_i||^2``,

    (L + lam M_v) X = G^T M J + lam M_v Y,     M_v = diag(mass), a third of each face's area

per vertex. The system is regular (no pins, no centring): ``solve`` returns the part
``(L + lam M_v)^-1 G^T M J`` and :meth:`PoissonSolver.anchor_term` the part of Y. If J is
Y's own Jacobians the sum is Y exactly; a change of J is integrated as before over
lengths below about ``1 / sqrt(lam)`` and fades beyond them, where Y holds the surface.

The matrix is factorised once (sparse Cholesky via ``cholespy``; scipy's SuperLU if cholespy is
missing). B frames are solved together as one right-hand side with 3B columns.
``solve`` is differentiable in J; its backward pass is the same solve (L is symmetric).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch

from .grad import gradient_operator, laplacian
from .jacobians import JacobianOperator
from .mesh import connected_components, face_areas, validate_mesh, vertex_areas

try:  # pragma: no cover - exercised implicitly
    import cholespy
except ImportError:  # pragma: no cover
    cholespy = None

__all__ = ["PoissonSolve", "PoissonSolver", "corner_weights", "pinned_laplacian"]


def corner_weights(GtM: sp.csr_matrix, F: np.ndarray) -> np.ndarray:
    """``G^T M`` (n, 3m) read per face corner: W (m, 3, 3) with ``W[f, c, j] =
    (G^T M)[F[f, c], 3f + j]``, the area-weighted gradient of corner c's hat function on
    face f. Then ``(G^T M J)[v, i] = sum over (f, c) with F[f, c] = v of
    sum_j W[f, c, j] J[f, i, j]``."""
    m = F.shape[0]
    cols = 3 * np.arange(m)[:, None, None] + np.arange(3)[None, None, :]       # (m, 1, 3)
    rows = np.broadcast_to(F[:, :, None], (m, 3, 3))
    return np.asarray(GtM[rows.ravel(), np.broadcast_to(cols, (m, 3, 3)).ravel()]
                      ).reshape(m, 3, 3)


def pinned_laplacian(L: sp.spmatrix, pins, weight: float = 1.0) -> sp.coo_matrix:
    """``L + weight * sum_p e_p e_p^T``: the Laplacian with the vertices ``pins`` pinned.

    With one pin in every connected component the result is symmetric positive definite;
    with fewer, it keeps one zero eigenvalue per unpinned component (Cholesky fails).

    Parameters
    ----------
    L : (n, n) sparse matrix
    pins : (P,) int array
        Vertex indices to pin.
    weight : float
        Added to the pinned diagonal entries.

    Returns
    -------
    A : (n, n) scipy.sparse.coo_matrix, float64
    """
    pins = np.asarray(pins, dtype=np.int64)
    n = L.shape[0]
    P = sp.coo_matrix((np.full(pins.shape, float(weight)), (pins, pins)), shape=(n, n))
    return (sp.csr_matrix(L) + P).tocoo()


class PoissonSolver:
    """Factorised Poisson system of one rest mesh: Jacobians <-> vertices, batched.

    Parameters
    ----------
    V : (n,3) array or tensor
        Rest vertex positions (any units; the data in smf_lite are metres).
    F : (m,3) int array or tensor
        Triangles. Validated with ``validate_mesh(V, F, allow_nonmanifold=True)``.
    backend : {"auto", "cholespy", "scipy"}
        Sparse factorisation. "auto" uses cholespy when installed (a float64 Cholesky
        factor at construction, plus a float32 one the first time float32 Jacobians are
        solved); "scipy" factorises once with SuperLU and solves every dtype in float64.
    block_columns : int or None, default 24
        The 3B right-hand-side columns are passed to cholespy in blocks of this many
        columns (None: all at once); blocks of a few dozen columns stay in cache, and
        ``benchmarks/poisson.py`` measures the block sizes against all at once.
    pins : (n_components,) int array, optional
        One vertex to pin in every connected component (default: the first vertex of
        each). Which vertex does not change the result, since every component is centred
        afterwards. A component without a pin makes L singular, and a second pin in a
        component would force two vertices together: both raise ValueError.
    screen : float, default 0
        lam > 0: the screened solve (module docstring), in 1 / units^2 (lam = 1 / l^2 holds
        the surface by the anchor beyond about l); no pins then.

    Attributes
    ----------
    n_vertices, n_faces, n_components : int
    component_labels : (n,) int64 ndarray
        Connected component of each vertex.
    pins : (n_components,) int64 ndarray
        The pinned vertex of each component (default: its smallest vertex index).
    G : (3m, n) scipy.sparse.csr_matrix
        Gradient operator, face-major rows (see ``grad.py``).
    areas : (m,) ndarray
        Face areas of the rest mesh.
    L : (n, n) scipy.sparse.csr_matrix
        ``G^T M G``.
    backend : str
        The factorisation actually used.

    Examples
    --------
    >>> solver = PoissonSolver(V, F)
    >>> J = solver.jacobians(X)            # (B,n,3) -> (B,m,3,3)
    >>> X_shape = solver.solve(J)          # (B,m,3,3) -> (B,n,3), components centred
    >>> X_back = solver.solve(J, like=X)   # components moved to X's component means
    """

    def __init__(self, V, F, backend: str = "auto", block_columns: int | None = 24, pins=None,
                 screen: float = 0.0):
        if backend not in ("auto", "cholespy", "scipy"):
            raise ValueError(
                f"`backend` should be one of 'auto', 'cholespy', 'scipy'; got {backend!r}"
            )
        if block_columns is not None and (not isinstance(block_columns, int) or block_columns < 1):
            raise ValueError(
                f"`block_columns` should be a positive int or None, got {block_columns!r}"
            )
        self.block_columns = block_columns
        if isinstance(screen, bool) or not isinstance(screen, (int, float)) \
                or not 0 <= screen < float("inf"):
            raise ValueError(f"`screen` should be a finite weight >= 0 (1 / length^2), got "
                             f"{screen!r}")
        if screen and pins is not None:
            raise ValueError("`pins` and `screen` exclude each other: a screened solve is "
                             "held by its anchor surface, not by pinned vertices")
        self.screen = float(screen)
        if backend == "cholespy" and cholespy is None:
            raise ValueError("`backend`='cholespy' but the cholespy package is not installed")
        V, F = validate_mesh(V, F, allow_nonmanifold=True)
        self.n_vertices, self.n_faces = V.shape[0], F.shape[0]
        self.vertices, self.faces = V, F  # the validated rest mesh (float64, int64)
        self.n_components, self.component_labels = connected_components(F, self.n_vertices)
        if pins is None:
            _, self.pins = np.unique(self.component_labels, return_index=True)  # first vertex
        else:
            self.pins = np.unique(np.asarray(pins, dtype=np.int64).ravel())
            if self.pins.size == 0 or self.pins.min() < 0 or self.pins.max() >= self.n_vertices:
                raise ValueError(
                    f"`pins` should be vertex indices in [0, {self.n_vertices}); got {pins!r}"
                )
            unpinned = np.setdiff1d(np.arange(self.n_components), self.component_labels[self.pins])
            per_component = np.bincount(self.component_labels[self.pins],
                                        minlength=self.n_components)
            if per_component.max() > 1:
                c = int(np.argmax(per_component))
                raise ValueError(
                    f"`pins` should hold one vertex per connected component; component {c} "
                    f"has {int(per_component[c])} (they would all be forced to the same point)"
                )
            if unpinned.size:
                raise ValueError(
                    f"`pins` should hold a vertex of every connected component: the mesh has "
                    f"{self.n_components} components and {unpinned.size} have no pin (first: "
                    f"component {int(unpinned[0])}), so L + pins is singular (one zero "
                    "eigenvalue per unpinned component) and cannot be factorised"
                )
        self.component_sizes = np.bincount(self.component_labels, minlength=self.n_components)

        self.G = gradient_operator(V, F)  # (3m, n)
        self.areas = face_areas(V, F)  # (m,)
        self.L = laplacian(V, F, self.G)  # (n, n)
        # G^T M (n, 3m): the right-hand side of the solve is GtM @ J, J stacked per face
        self.GtM = (self.G.T @ sp.diags(np.repeat(self.areas, 3))).tocsr()
        # the same map per face corner (m, 3, 3): the right-hand side of B frames is then
        # one product and one scatter, straight into the solve's (n, 3B) layout
        self.corner_weights = corner_weights(self.GtM, F)
        # Pin weight: the typical diagonal entry, so pinning does not worsen conditioning.
        self.pin_weight = float(self.L.diagonal().mean())
        self.vertex_mass = vertex_areas(V, F)  # the screened solve's masses M_v
        if self.screen:
            A = (self.L + sp.diags(self.screen * self.vertex_mass)).tocoo()
        else:
            A = pinned_laplacian(self.L, self.pins, self.pin_weight)

        # J = G X, per face from the rest edges (smf_lite.geometry.jacobians)
        self.jacobian = JacobianOperator.of_valid_mesh(V, F)

        self.backend = "cholespy" if (backend != "scipy" and cholespy is not None) else "scipy"
        if self.backend == "cholespy":
            rows, cols = A.row.astype(np.int32), A.col.astype(np.int32)
            self._chol = {
                torch.float64: cholespy.CholeskySolverD(
                    self.n_vertices, rows, cols, A.data.astype(np.float64), cholespy.MatrixType.COO
                )
            }
            self._chol_args = (rows, cols, A.data)
        else:
            import scipy.sparse.linalg as spla

            self._lu = spla.splu(A.tocsc())
        self._torch_cache: dict = {}

    # ------------------------------------------------------------------ helpers
    def _cached(self, name: str, array: np.ndarray, dtype, device) -> torch.Tensor:
        key = (name, dtype, str(device))
        if key not in self._torch_cache:
            self._torch_cache[key] = torch.as_tensor(array).to(dtype=dtype, device=device)
        return self._torch_cache[key]

    def solve_columns(self, b: np.ndarray) -> np.ndarray:
        """Solve ``A x = b`` for b of shape (n, k) (float32 or float64), same dtype back."""
        if self.backend == "scipy":
            return self._lu.solve(b.astype(np.float64)).astype(b.dtype, copy=False)
        tdtype = torch.float32 if b.dtype == np.float32 else torch.float64
        if tdtype not in self._chol:  # float32 factor, built on first use
            rows, cols, data = self._chol_args
            self._chol[tdtype] = cholespy.CholeskySolverF(
                self.n_vertices, rows, cols, data.astype(np.float32), cholespy.MatrixType.COO
            )
        x = np.empty(b.shape, dtype=b.dtype)
        step = self.block_columns or b.shape[1]
        for c in range(0, b.shape[1], step):  # column blocks: see `block_columns`
            bc = np.ascontiguousarray(b[:, c : c + step])
            xc = np.empty_like(bc)
            self._chol[tdtype].solve(bc, xc)
            x[:, c : c + step] = xc
        return x

    def centre(self, X: torch.Tensor) -> torch.Tensor:
        """Subtract from each connected component its mean vertex.

        Parameters
        ----------
        X : (..., n, 3) tensor

        Returns
        -------
        (..., n, 3) tensor
        """
        return X - self.component_means(X)[..., self.label_tensor(X), :]

    def label_tensor(self, X: torch.Tensor) -> torch.Tensor:
        """(n,) int64 tensor, each vertex's component, on X's device (made once)."""
        return self._cached("labels", self.component_labels, torch.int64, X.device)

    def component_means(self, X) -> torch.Tensor:
        """Mean vertex of every connected component.

        Parameters
        ----------
        X : (..., n, 3) tensor or array

        Returns
        -------
        means : (..., n_components, 3) tensor
        """
        X = self._as_vertices(X, "X")
        labels = self.label_tensor(X)
        sums = torch.zeros(
            X.shape[:-2] + (self.n_components, 3), dtype=X.dtype, device=X.device
        ).index_add_(-2, labels, X)
        sizes = self._cached("sizes", self.component_sizes, X.dtype, X.device)
        return sums / sizes[:, None]

    def centre_components(self, X: torch.Tensor) -> torch.Tensor:
        """(..., n, 3) vertices with each connected component moved to mean zero: what
        :meth:`solve` returns for X's own Jacobians, without a solve (differentiable)."""
        return X - self.component_means(X)[..., self.label_tensor(X), :]

    def translate_like(self, X: torch.Tensor, like) -> torch.Tensor:
        """Move each component of X so its mean equals that component's mean in ``like``.

        Parameters
        ----------
        X : (..., n, 3) tensor
            Typically the output of :meth:`solve` (components centred at zero).
        like : (n,3) or (..., n, 3) tensor or array
            Reference vertices (e.g. the rest mesh or the ground-truth frame).

        Returns
        -------
        (..., n, 3) tensor
        """
        like = self._as_vertices(like, "like").to(dtype=X.dtype, device=X.device)
        shift = self.component_means(like) - self.component_means(X)  # (..., C, 3)
        return X + shift[..., self.label_tensor(X), :]

    def _as_vertices(self, X, name: str) -> torch.Tensor:
        if not isinstance(X, torch.Tensor):
            X = torch.as_tensor(np.asarray(X, dtype=np.float64))
        if X.ndim not in (2, 3) or X.shape[-2:] != (self.n_vertices, 3):
            raise ValueError(
                f"`{name}` should have shape (n,3) or (B,n,3) with n={self.n_vertices}; "
                f"got {tuple(X.shape)}"
            )
        if not X.is_floating_point():
            raise TypeError(f"`{name}` should be a floating-point tensor, got {X.dtype}")
        return X

    # --------------------------------------------------------------- public API
    def jacobians(self, X) -> torch.Tensor:
        """Per-face Jacobians of a deformed mesh with respect to the rest mesh: J = G X.

        ``J[..., f, :, :] = [x1 - x0, x2 - x0] @ E_f^+`` with E_f the rest edges of face f,
        which equals the face-f block of G X. Differentiable in X (pure torch), any device.

        Parameters
        ----------
        X : (n,3) or (B,n,3) tensor or array
            Deformed vertices, same vertex order as the rest mesh.

        Returns
        -------
        J : (m,3,3) or (B,m,3,3) tensor, dtype/device of X (float64 for numpy input)
            ``J[f, i, j] = dX_i/dx_j``; ``J[f] @ n_f = 0`` for the rest normal n_f.
        """
        return self.jacobian(self._as_vertices(X, "X"))

    def solve(self, J, like=None) -> torch.Tensor:
        """Vertices whose Jacobians best match J (area-weighted least squares).

        Parameters
        ----------
        J : (m,3,3) or (B,m,3,3) tensor or array, float32 or float64
            Target Jacobians (any 3x3 matrices; their component along each rest normal
            does not influence the result, since G's rows are tangent).
        like : (n,3) or (B,n,3) tensor or array, optional
            If given, each connected component is translated to its mean in ``like``.

        Returns
        -------
        X : (n,3) or (B,n,3) tensor, dtype/device of J
            Each connected component centred at the origin (unless ``like``); screened,
            the part of J of the solution, not centred (add :meth:`anchor_term`). The
            solve runs on the CPU; the result is moved to J's device. Differentiable in J.
        """
        if not isinstance(J, torch.Tensor):
            J = torch.as_tensor(np.asarray(J, dtype=np.float64))
        if J.ndim not in (3, 4) or J.shape[-3:] != (self.n_faces, 3, 3):
            raise ValueError(
                f"`J` should have shape (m,3,3) or (B,m,3,3) with m={self.n_faces}; "
                f"got {tuple(J.shape)}"
            )
        if J.dtype not in (torch.float32, torch.float64):
            raise TypeError(f"`J` should be float32 or float64, got {J.dtype}")
        single = J.ndim == 3
        X = PoissonSolve.apply(J[None] if single else J, self)
        X = X[0] if single else X
        return X if like is None else self.translate_like(X, like)

    # ------------------------------------------------------------------ the solve and its transpose
    def _centre_columns(self, x: torch.Tensor, B: int) -> torch.Tensor:
        """Centre each component of x (n, 3B) in place, columns ordered (frame, coord); a
        screened solve has no free translation and is left as it is."""
        if self.screen:
            return x
        if self.n_components == 1:
            return x.sub_(x.mean(0))
        labels = self.label_tensor(x)
        sums = torch.zeros(self.n_components, 3 * B, dtype=x.dtype).index_add_(0, labels, x)
        sizes = self._cached("sizes", self.component_sizes, x.dtype, x.device)
        return x.sub_((sums / sizes[:, None])[labels])

    def solve_batch(self, J: torch.Tensor) -> torch.Tensor:
        """(B, m, 3, 3) -> (B, n, 3) without autograd (:meth:`solve` is the checked,
        differentiable entry): centre(A^-1 G^T M J)."""
        B, n = J.shape[0], self.n_vertices
        Jc = J.detach().cpu()
        W = self._cached("corners", self.corner_weights, Jc.dtype, Jc.device)      # (m, 3, 3)
        F = self._cached("faces", self.faces.ravel(), torch.int64, Jc.device)      # (3m,)
        Jt = Jc.permute(1, 3, 0, 2).reshape(-1, 3, 3 * B)                         # (m, j, B i)
        per_corner = torch.bmm(W, Jt).view(-1, 3 * B)                             # (3m, 3B)
        rhs = Jc.new_zeros(n, 3 * B).index_add_(0, F, per_corner)                 # (n, 3B)
        x = self._centre_columns(torch.from_numpy(self.solve_columns(rhs.numpy())), B)
        return x.view(n, B, 3).permute(1, 0, 2).contiguous().to(device=J.device)  # (B, n, 3)

    def anchor_term(self, Y) -> torch.Tensor:
        """A screened solve's part of the anchor surface, ``lam (L + lam M_v)^-1 M_v Y``:
        (B, n, 3) -> (B, n, 3) in Y's dtype and device, no gradient (Y is an input)."""
        if not self.screen:
            raise ValueError("anchor_term: this solver is not screened (screen=0)")
        Y = self._as_vertices(Y, "Y")
        single = Y.ndim == 2
        Yb = (Y[None] if single else Y).detach()
        B, n = Yb.shape[0], self.n_vertices
        w = self._cached("mass", self.screen * self.vertex_mass, Yb.dtype, "cpu")
        b = (Yb.cpu() * w[:, None]).permute(1, 0, 2).reshape(n, 3 * B)
        x = torch.from_numpy(self.solve_columns(b.contiguous().numpy()))
        x = x.view(n, B, 3).permute(1, 0, 2).to(device=Y.device)
        return x[0] if single else x

    def solve_transpose(self, g: torch.Tensor) -> torch.Tensor:
        """(B, n, 3) -> (B, m, 3, 3), the transpose map M G A^-1 centre(g): the gradient
        of :meth:`solve_batch`, one more solve with the same factor."""
        B, n = g.shape[0], self.n_vertices
        b = g.detach().cpu().permute(1, 0, 2).reshape(n, 3 * B).clone()  # (n, 3B), ours
        x = torch.from_numpy(self.solve_columns(self._centre_columns(b, B).numpy()))
        W = self._cached("corners", self.corner_weights, x.dtype, x.device)        # (m, 3, 3)
        F = self._cached("faces", self.faces.ravel(), torch.int64, x.device)       # (3m,)
        at_corners = x.view(n, B, 3)[F.view(-1, 3)]                                # (m, 3, B, 3)
        return torch.einsum("fcbi,fcj->bfij", at_corners, W).to(device=g.device)


class PoissonSolve(torch.autograd.Function):
    """``X = solver.solve(J)`` as an autograd function; backward = the same solve.

    forward(J (B,m,3,3), solver) -> X (B,n,3). The map is linear, X = S J with
    S = C A^-1 G^T M (C: per-component centring, A: pinned Laplacian), so
    dLoss/dJ = S^T g = M G A^-1 C g, one more solve with the same factor.
    """

    @staticmethod
    def forward(ctx, J, solver):
        ctx.solver = solver
        return solver.solve_batch(J)

    @staticmethod
    def backward(ctx, g):
        return ctx.solver.solve_transpose(g.contiguous()), None
