"""The two-dimensional Brusselator with diffusion, a large sparse stiff system by the method of lines.

The problem of Hairer & Wanner, *Solving Ordinary Differential Equations II* (2nd ed., Springer 1996),
sec. IV.10 (the two-dimensional Brusselator with diffusion and a localized source):

    u_t = 1 + u² v − 4.4 u + α (u_xx + u_yy) + f(x, y, t)
    v_t = 3.4 u − u² v + α (v_xx + v_yy)

on the unit square, periodic in x and y, with α = 0.1 and

    u(x, y, 0) = 22 y (1 − y)^(3/2),   v(x, y, 0) = 27 x (1 − x)^(3/2),
    f(x, y, t) = 5 where (x − 0.3)² + (y − 0.6)² ≤ 0.1² and t ≥ 1.1, else 0.

(The same definition as pySDC's ``Brusselator`` problem class. SciMLBenchmarks' "Bruss" uses the same
source term but α = 10, (y(1 − y))^(3/2) and a grid that holds both x = 0 and x = 1.)

Discretization: the N × N grid x_i = i/N, y_j = j/N (i, j = 0 … N−1), the periodic 5-point Laplacian
with spacing 1/N. The state is ``[u.ravel(), v.ravel()]`` with ``u[i, j] ≈ u(x_i, y_j)``, so
n = 2 N²; N = 64 gives 8192 unknowns. The source switches on at t = 1.1: the right-hand side jumps
there, and adaptive methods pay for it with rejected steps.

The Jacobian is a ``scipy.sparse`` CSR matrix (the Laplacian blocks plus the diagonal reaction
blocks), and ``jac_sparsity`` gives its pattern.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from gear_harness.core import Parameter, Problem, ProblemFactory
from gear_harness.references import ComputedReferenceSpec
from gear_harness.validate import bounded

BRUSS_A = 1.0  # u' = A + u² v − (B + 1) u, v' = B u − u² v in the usual Brusselator notation
BRUSS_B = 3.4
ALPHA_HW = 0.1  # Hairer & Wanner's diffusion coefficient
SOURCE_ON = 1.1  # f switches on at this time
SOURCE_STRENGTH = 5.0
SOURCE_CENTRE = (0.3, 0.6)
SOURCE_RADIUS = 0.1
#: relative slack of the disk test, for the rounding of 0.3 N, 0.6 N and 0.1 N
SOURCE_SLACK = 1e-12
#: Hairer & Wanner's end of the span; SciPy's BDF with the sparse Jacobian solves N = 64 at rtol 1e-6
#: in about 11 s on the 2-core machine the test suite runs on
T_END_HW = 11.5
#: the smallest grid whose points reach the source disk (at N = 4 no point lies in it)
N_MIN = 5
#: up to this N (n = 512) the computed reference is the default one (Radau at rtol 1e-13 and CVODE with its
#: dense linear solver at 1e-12; Radau takes about 10 s at N = 16)
REFERENCE_MAX_N = 16
#: above REFERENCE_MAX_N and up to this N the reference comes from two solvers that suit large sparse systems
#: (see LARGE_REFERENCE); above it there is none
LARGE_REFERENCE_MAX_N = 64
#: LARGE_REFERENCE: CVODE BDF with the SuperLU-preconditioned Krylov solver at rtol 1e-12 gives the values
#: (about 30 s at N = 64), the handwritten Gear BDF at 1e-11 the error estimate (about 20 s and 1.4 GB), once.
#: Why these tolerances: at N = 64 the two BDF codes, both at 1e-10, agreed with each other to 9e-10 while both
#: were 3.5e-8 off (an error common to both), so two BDFs at one tolerance can understate the error. With the
#: second ten times looser the disagreement is about the second's own error (4.5e-9), an overestimate of the
#: values' error (Radau with the sparse Jacobian at rtol 1e-10, run once, 7 min and 1.1 GB: 6.9e-10 from the
#: values). Radau would be the independent family, but it is too slow to be the reference.
LARGE_REFERENCE = ComputedReferenceSpec(
    solvers=(("cvode-bdf-spgmr-lu", 1e-12), ("gear", 1e-11)),
    source=(
        "for large grids: CVODE BDF (SuperLU-preconditioned SPGMR) at rtol 1e-12, the Gear BDF at 1e-11 for the "
        "error estimate; at N = 64 scipy-radau at rtol 1e-10 (run once, not part of the reference) agreed with "
        "the values to 6.9e-10"
    ),
)

CITATION = (
    "Hairer & Wanner, Solving Ordinary Differential Equations II, 2nd ed., Springer 1996, sec. IV.10 "
    "(two-dimensional Brusselator with diffusion, periodic, with the source at t >= 1.1); the same definition "
    "in pySDC's Brusselator problem class"
)


def periodic_laplacian(N: int) -> sp.csr_matrix:
    """The 5-point Laplacian on the periodic N × N grid of spacing 1/N, acting on ``u.ravel()``."""
    ring = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(N, N), format="lil")
    ring[0, N - 1] = ring[N - 1, 0] = 1.0
    ring = ring.tocsr()
    eye = sp.identity(N, format="csr")
    return (N * N * (sp.kron(ring, eye) + sp.kron(eye, ring))).tocsr()


def _reference(N: int) -> tuple[ComputedReferenceSpec | None, str]:
    """The reference of the N × N grid, and the description's note on it."""
    if N <= REFERENCE_MAX_N:
        return ComputedReferenceSpec(), "Computed reference (Radau at rtol 1e-13, CVODE BDF at 1e-12)"
    if N <= LARGE_REFERENCE_MAX_N:
        return LARGE_REFERENCE, ("Computed reference (CVODE BDF with SuperLU-preconditioned SPGMR at rtol 1e-12, "
                                 "the Gear BDF at 1e-11)")
    return None, (f"No reference above N = {LARGE_REFERENCE_MAX_N}: its solvers at rtol 1e-12 and 1e-11 would "
                  "take many minutes")


#: what the problem and one sparse solve take per grid point: the problem itself (grids, initial values, the
#: sparse Laplacian, Jacobian and pattern) about 1 KB, and a solve's history and output far more: SciPy's BDF
#: and the Gear BDF at rtol 1e-6 on [0, 11.5] peaked at 78 KiB per grid point at N = 64 (80 KiB with margin)
SOLVE_BYTES_PER_POINT = 80 * 1024
#: the sparse LU factors of I - γJ (SuperLU with COLAMD ordering): nonzeros per unknown, 203 at N = 64, 262 at
#: N = 128 and 365 at N = 256, growing about like n^0.25; SuperLU took 23 B per nonzero with its working space
#: at N = 256 (24 with margin); a real and a complex factorization (Radau IIA) may be held at once
LU_FILL_AT_64 = 205
LU_FILL_GROWTH = 0.25
LU_BYTES_PER_NONZERO = 24
LU_FACTORIZATIONS = 2
#: the largest N accepted anywhere (n = 8.4 million unknowns), also when the machine's memory is unknown
N_MAX = 2048


def memory_estimate(N: int) -> int:
    """Bytes the N × N problem and one sparse solve of it take, about (see :data:`SOLVE_BYTES_PER_POINT`)."""
    n = 2 * N * N
    fill = LU_FILL_AT_64 * max(1.0, n / (2 * 64 * 64)) ** LU_FILL_GROWTH
    return int(SOLVE_BYTES_PER_POINT * N * N + LU_FACTORIZATIONS * LU_BYTES_PER_NONZERO * fill * n)


def largest_n(memory: int | None) -> int:
    """The largest N whose :func:`memory_estimate` fits in ``memory`` bytes (``None``: unknown, :data:`N_MAX`)."""
    if memory is None:
        return N_MAX
    low, high = N_MIN - 1, N_MAX
    while low < high:
        mid = (low + high + 1) // 2
        if memory_estimate(mid) <= memory:
            low = mid
        else:
            high = mid - 1
    return low


def _check_n(value: int) -> str | None:
    from gear_harness.runner import physical_memory

    memory = physical_memory()
    most = largest_n(memory)
    allowed = f"allowed here: {N_MIN} ≤ N ≤ {most}"
    if value < N_MIN:
        return f"must be >= {N_MIN} (N x N grid points); {allowed}"
    if value > most:
        if memory is None or memory_estimate(value) <= memory:
            return f"is too large; {allowed} (N x N grid points, n = 2 N^2 unknowns)"
        return (f"is too large for this machine: the problem and a sparse solve need about "
                f"{memory_estimate(value) / 2**30:.3g} GiB, and it has {memory / 2**30:.3g} GiB; {allowed}")
    return None


def build(N: int, t_end: float, alpha: float) -> Problem:
    """The Brusselator on the N × N grid over [0, t_end] with diffusion coefficient ``alpha``."""
    M = N * N
    coords = np.arange(N) / N
    x, y = np.meshgrid(coords, coords, indexing="ij")  # x[i, j] = x_i, y[i, j] = y_j
    # in integers: (i - 0.3 N)² + (j - 0.6 N)² ≤ (0.1 N)², so grid points on the circle count exactly
    # (in floating point, some of them land just outside it)
    i, j = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
    in_disk = ((i - SOURCE_CENTRE[0] * N) ** 2 + (j - SOURCE_CENTRE[1] * N) ** 2
               <= (SOURCE_RADIUS * N) ** 2 * (1 + SOURCE_SLACK)).ravel()
    source = np.where(in_disk, SOURCE_STRENGTH, 0.0)
    reference, reference_note = _reference(N)
    diffusion = (alpha * periodic_laplacian(N)).tocsr()
    linear = sp.block_diag([diffusion, diffusion], format="csr")
    u0 = 22.0 * y * (1.0 - y) ** 1.5
    v0 = 27.0 * x * (1.0 - x) ** 1.5

    def rhs(t, state):
        u, v = state[:M], state[M:]
        u2v = u * u * v
        du = BRUSS_A + u2v - (BRUSS_B + 1.0) * u
        if t >= SOURCE_ON:
            du = du + source
        dv = BRUSS_B * u - u2v
        return linear @ state + np.concatenate((du, dv))

    def jac(t, state):
        u, v = state[:M], state[M:]
        uv2 = 2.0 * u * v
        reaction = sp.diags(
            [np.concatenate((uv2 - (BRUSS_B + 1.0), -u * u)), u * u, BRUSS_B - uv2],
            [0, M, -M],
            format="csr",
        )
        return (linear + reaction).tocsr()

    ones = np.ones(M)
    pattern = ((linear != 0).astype(float) + sp.diags([np.ones(2 * M), ones, ones], [0, M, -M], format="csr")).tocsr()
    pattern.data[:] = 1.0

    return Problem(
        name="brusselator-2d",
        rhs=rhs,
        jac=jac,
        jac_sparsity=pattern,
        y0=np.concatenate((u0.ravel(), v0.ravel())),
        t_span=(0.0, t_end),
        stiff=True,
        tags=frozenset({"stiff", "large", "sparse", "pde"}),
        reference=reference,
        description=(
            f"2-D Brusselator with diffusion (alpha = {alpha:g}), periodic {N} x {N} grid, method of lines: "
            f"{2 * M} unknowns, sparse Jacobian; the source switches on at t = {SOURCE_ON:g}; on [0, {t_end:g}]. "
            + reference_note
        ),
        citation=CITATION,
        atol_for=lambda rtol: 1e-2 * rtol,  # u and v are O(1), between 0 (at t = 0) and about 7
        params={"N": N, "t_end": t_end, "alpha": alpha},
    )


brusselator_2d = ProblemFactory(
    name="brusselator-2d",
    build=build,
    parameters=(
        Parameter("N", 64, int, "grid points per direction (n = 2 N^2 unknowns)", check=_check_n),
        Parameter(
            "t_end",
            T_END_HW,
            float,
            "end of the span [0, t_end] (Hairer & Wanner: 11.5; the source starts at 1.1)",
            check=bounded("t_end", 1e-6, 1e3, why="Hairer & Wanner: 11.5"),
        ),
        Parameter("alpha", ALPHA_HW, float, "diffusion coefficient (Hairer & Wanner: 0.1)",
                  check=bounded("alpha", 0.0, 100.0, low_open=True,
                                why="Hairer & Wanner take 0.1, SciMLBenchmarks 10")),
    ),
    summary="2-D Brusselator reaction-diffusion, periodic N x N grid (Hairer & Wanner II, sec. IV.10)",
    quick_params={"N": 8},  # the conformance kit's member: its reference takes seconds, N = 64's about a minute
)
