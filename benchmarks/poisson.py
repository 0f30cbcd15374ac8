"""Benchmark: the batched Poisson solve of smf_lite against NJF's CPU path (SuperLU loop).

Run from the repository root::

    python benchmarks/poisson.py                 # Anny body if `anny` is installed
    python benchmarks/poisson.py --mesh sphere   # subdivided icosphere, 10,242 vertices

Prints, in one run and on the same mesh: the time to build the solver (assembly +
Cholesky factorisation) and to factorise alone; milliseconds per frame for one frame
and for B frames batched, in float32 and float64; the same Jacobians solved one frame at
a time with scipy's SuperLU (``splu``, what NJF uses on the CPU), and the ratio. Every
timing is the median of ``--repeats`` runs after one warm-up. Both paths include the
right-hand side G^T M J; ours also includes centring each component.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import warnings

import numpy as np
import scipy.sparse.linalg as spla
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from smf_lite.geometry import PoissonSolver, face_features, pinned_laplacian  # noqa: E402


def load_mesh(kind: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Rest mesh (V, F) and a description; the Anny body if available, else a sphere."""
    if kind in ("auto", "anny"):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import anny

                model = anny.Anny()
            V = model.template_vertices.detach().cpu().numpy().astype(np.float64)
            F = model.get_triangular_faces().cpu().numpy()
            return V, F, "Anny body template"
        except ImportError:
            if kind == "anny":
                raise
    import pyvista as pv

    s = pv.Icosphere(nsub=5, radius=1.0)
    return np.asarray(s.points, np.float64), np.asarray(s.regular_faces), "icosphere nsub=5"


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up (also builds lazily created float32 factors)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--mesh", choices=["auto", "anny", "sphere"], default="auto")
    p.add_argument("--frames", type=int, default=32, help="B, frames solved together")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    V, F, name = load_mesh(args.mesh)
    B, n, m = args.frames, len(V), len(F)

    t = time.perf_counter()
    solver = PoissonSolver(V, F)
    build_ms = 1e3 * (time.perf_counter() - t)
    A = pinned_laplacian(solver.L, solver.pins, solver.pin_weight)
    if solver.backend == "cholespy":
        import cholespy

        rows, cols = A.row.astype(np.int32), A.col.astype(np.int32)
        factor_ms = median_ms(lambda: cholespy.CholeskySolverD(
            n, rows, cols, A.data, cholespy.MatrixType.COO), 3)
    else:
        factor_ms = float("nan")
    splu_factor_ms = median_ms(lambda: spla.splu(A.tocsc()), 3)

    g = torch.Generator().manual_seed(0)
    X = torch.tensor(V)[None] + 0.01 * torch.randn((B, n, 3), dtype=torch.float64, generator=g)
    J64 = solver.jacobians(X)  # (B, m, 3, 3)

    print(f"mesh: {name}, n={n} vertices, m={m} faces, {solver.n_components} components; "
          f"backend {solver.backend}; B={B}; torch threads {args.threads}")
    print(f"build PoissonSolver (assembly + factorisation): {build_ms:8.1f} ms")
    print(f"Cholesky factorisation alone (cholespy, float64): {factor_ms:8.1f} ms")
    print(f"SuperLU factorisation alone (scipy splu):         {splu_factor_ms:8.1f} ms")

    lu = spla.splu(A.tocsc())
    GtM = solver._GtM

    def superlu_loop(J):
        out = []
        for b in range(J.shape[0]):  # one frame at a time, as NJF's CPU path
            rhs = GtM @ J[b].transpose(1, 2).reshape(3 * m, 3).numpy()  # (n, 3)
            out.append(lu.solve(rhs))
        return out

    rows = []
    for dtype in (torch.float32, torch.float64):
        J = J64.to(dtype).contiguous()
        single = median_ms(lambda: solver.solve(J[0]), args.repeats)
        batched = median_ms(lambda: solver.solve(J), args.repeats) / B
        solver.block_columns = None
        one_rhs = median_ms(lambda: solver.solve(J), args.repeats) / B
        solver.block_columns = 24
        rows.append((str(dtype).replace("torch.", ""), single, batched, one_rhs))
    slu = median_ms(lambda: superlu_loop(J64), max(3, args.repeats // 2)) / B

    err = float((solver.solve(J64) - solver.centre(X)).norm() / solver.centre(X).norm())
    print(f"round-trip relative error (float64): {err:.1e}")
    print()
    print(f"{'ms per frame':<44}{'float32':>10}{'float64':>10}")
    print(f"{'one frame':<44}{rows[0][1]:>10.3f}{rows[1][1]:>10.3f}")
    print(f"{f'{B} frames batched (blocks of 24 columns)':<44}{rows[0][2]:>10.3f}{rows[1][2]:>10.3f}")
    print(f"{f'{B} frames batched (one {3 * B}-column solve)':<44}"
          f"{rows[0][3]:>10.3f}{rows[1][3]:>10.3f}")
    print(f"{'SuperLU splu loop, one frame at a time':<44}{'':>10}{slu:>10.3f}")
    print(f"speed-up of batched over the SuperLU loop:   "
          f"{slu / rows[0][2]:>9.1f}x{slu / rows[1][2]:>9.1f}x")

    t = time.perf_counter()
    C = face_features(V, F)
    print(f"\nface_features on this mesh: {C.shape} in {time.perf_counter() - t:.2f} s")


if __name__ == "__main__":
    main()
