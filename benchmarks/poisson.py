"""Benchmark: the batched Poisson solve of smf_lite against NJF's CPU path (SuperLU loop).

Run from the repository root::

    python benchmarks/poisson.py                 # Anny body if `anny` is installed
    python benchmarks/poisson.py --mesh sphere   # subdivided icosphere, 10,242 vertices
    python benchmarks/poisson.py --mesh sphere --json benchmarks/results/poisson_sphere.json

Prints, in one run and on the same mesh: the time to build the solver (assembly +
Cholesky factorisation) and to factorise alone; milliseconds per frame for one frame
and for B frames batched, in float32 and float64; the same Jacobians solved one frame at
a time with scipy's SuperLU (``splu``, what NJF uses on the CPU), and the ratio. The
cases run interleaved, ``--repeats`` times after one warm-up, and the best run of each
is reported (the machine may be shared; interleaving gives every case the same load).
The main rows are end to end, Jacobians in, vertices out: both paths include the
right-hand side G^T M J, and ours also centres each component. The last rows time the
back-substitution alone (the right-hand sides given), for comparison with figures quoted
for the sparse solve only, and the end-to-end solve's ratio to it (what the right-hand
side, the centring and the batching cost on top of cholespy).
"""
from __future__ import annotations

import os

# One thread for OpenMP/BLAS too, unless the caller says otherwise: on a shared machine
# oversubscribed threads make every timing noisy (torch threads: --threads).
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import statistics
import sys
import time
import warnings

import numpy as np
import scipy.sparse.linalg as spla
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from smf_lite.geometry import PoissonSolver, face_features, pinned_laplacian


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
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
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
    splu_factor_ms = median_ms(lambda: spla.splu(A.tocsc()), 3)  # float64

    g = torch.Generator().manual_seed(0)
    X = torch.tensor(V)[None] + 0.01 * torch.randn((B, n, 3), dtype=torch.float64, generator=g)
    J64 = solver.jacobians(X)  # (B, m, 3, 3)

    print(f"mesh: {name}, n={n} vertices, m={m} faces, {solver.n_components} components; "
          f"backend {solver.backend}; B={B}; torch threads {args.threads}")
    print(f"build PoissonSolver (assembly + factorisation): {build_ms:8.1f} ms")
    print(f"Cholesky factorisation alone (cholespy, float64): {factor_ms:8.1f} ms")
    print(f"SuperLU factorisation alone (scipy splu):         {splu_factor_ms:8.1f} ms")

    superlu = {  # dtype -> (factor, G^T M), both in that dtype
        dt: (spla.splu(A.tocsc().astype(dt)), solver.GtM.astype(dt))
        for dt in (np.float32, np.float64)
    }

    def superlu_loop(J):
        lu, GtM = superlu[np.float32 if J.dtype == torch.float32 else np.float64]
        out = []
        for b in range(J.shape[0]):  # one frame at a time, as NJF's CPU path
            rhs = GtM @ J[b].transpose(1, 2).reshape(3 * m, 3).numpy()  # (n, 3)
            out.append(lu.solve(rhs))
        return out

    def one_rhs_solve(J):
        solver.block_columns = None  # all 3B columns in one cholespy call
        try:
            return solver.solve(J)
        finally:
            solver.block_columns = 24

    cases = {}  # name -> (callable, frames per call)
    for dtype in (torch.float32, torch.float64):
        J = J64.to(dtype).contiguous()
        tag = str(dtype).replace("torch.", "")
        cases[f"single {tag}"] = (lambda J=J: solver.solve(J[0]), 1)
        cases[f"batched {tag}"] = (lambda J=J: solver.solve(J), B)
        cases[f"one-rhs {tag}"] = (lambda J=J: one_rhs_solve(J), B)
        cases[f"superlu {tag}"] = (lambda J=J: superlu_loop(J), B)
        # Back-substitution only, right-hand sides G^T M J precomputed (n, 3B):
        GtM = solver.GtM.astype(np.dtype(tag))
        rhs = GtM @ J.permute(1, 3, 0, 2).reshape(3 * m, 3 * B).numpy()
        lu = superlu[np.float32 if dtype == torch.float32 else np.float64][0]
        cases[f"solve-only {tag}"] = (lambda rhs=rhs: solver.solve_columns(rhs), B)
        cases[f"superlu-solve-only {tag}"] = (
            lambda rhs=rhs, lu=lu: [lu.solve(rhs[:, 3 * b : 3 * b + 3]) for b in range(B)], B)

    # Interleave the cases so every one sees the same machine load; keep the best run.
    best = {name: float("inf") for name in cases}
    for fn, _ in cases.values():
        fn()  # warm-up (builds the float32 factor, caches operators)
    for _ in range(args.repeats):
        for name, (fn, frames) in cases.items():
            t = time.perf_counter()
            fn()
            best[name] = min(best[name], 1e3 * (time.perf_counter() - t) / frames)

    err = float((solver.solve(J64) - solver.centre(X)).norm() / solver.centre(X).norm())
    print(f"round-trip relative error (float64): {err:.1e}")
    print()
    print(f"{'ms per frame (best of ' + str(args.repeats) + ')':<44}{'float32':>10}{'float64':>10}")
    for label, key in [("one frame", "single"),
                       (f"{B} frames batched (blocks of 24 columns)", "batched"),
                       (f"{B} frames batched (one {3 * B}-column solve)", "one-rhs")]:
        print(f"{label:<44}{best[key + ' float32']:>10.3f}{best[key + ' float64']:>10.3f}")
    print(f"{'SuperLU splu loop, one frame at a time':<44}"
          f"{best['superlu float32']:>10.3f}{best['superlu float64']:>10.3f}")
    print(f"{'speed-up, batched over the SuperLU loop':<44}"
          f"{best['superlu float32'] / best['batched float32']:>9.1f}x"
          f"{best['superlu float64'] / best['batched float64']:>9.1f}x")
    print("back-substitution only (right-hand sides G^T M J given):")
    print(f"{f'  cholespy, {B} frames batched (blocks of 24)':<44}"
          f"{best['solve-only float32']:>10.3f}{best['solve-only float64']:>10.3f}")
    print(f"{'  SuperLU, one frame at a time':<44}"
          f"{best['superlu-solve-only float32']:>10.3f}{best['superlu-solve-only float64']:>10.3f}")
    print(f"{'  speed-up':<44}"
          f"{best['superlu-solve-only float32'] / best['solve-only float32']:>9.1f}x"
          f"{best['superlu-solve-only float64'] / best['solve-only float64']:>9.1f}x")
    print(f"{'end to end over the bare back-substitution':<44}"
          f"{best['batched float32'] / best['solve-only float32']:>9.2f}x"
          f"{best['batched float64'] / best['solve-only float64']:>9.2f}x")

    t = time.perf_counter()
    C = face_features(V, F)
    print(f"\nface_features on this mesh: {C.shape} in {time.perf_counter() - t:.2f} s")
    if args.json:
        from smf_lite.io import atomic_write_text

        report = {"mesh": name, "vertices": n, "faces": m, "frames": B, "repeats": args.repeats,
                  "threads": args.threads, "backend": solver.backend, "build_ms": build_ms,
                  "ms_per_frame": best,
                  "batched_over_superlu": {t: best[f"superlu {t}"] / best[f"batched {t}"]
                                           for t in ("float32", "float64")},
                  "end_to_end_over_back_substitution": {
                      t: best[f"batched {t}"] / best[f"solve-only {t}"]
                      for t in ("float32", "float64")}}
        atomic_write_text(args.json, json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
