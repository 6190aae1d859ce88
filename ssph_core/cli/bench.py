"""Benchmarks that print figures (speed targets are checked here, never by timed tests).

``ssph bench`` measures, in one process:

* the Galerkin triple-product kernel's throughput in multiply-adds per second
  (non-zeros of E[Φ_i Φ_j Φ_k] × particles per call) for the shapes of the
  built-in scenes — the generic kernel and, for bases up to ``generated.MAX_SIZE``, the
  kernels generated for the tensor (:mod:`ssph_core.stochastic.generated`); for the 2-D
  shape also the call a 2-D Burgers right-hand side makes (two outputs of two products
  each, ``u ∂x u + v ∂y u`` and ``u ∂x v + v ∂y v``) — next to
* numpy's dgemm rate on the same machine (a square matrix product), so the
  kernel's efficiency reads as a fraction of the BLAS peak, and its copy
  bandwidth (``numpy.copyto`` of 256 MiB: bytes read + written per second);
* the ceiling of the triple-product kernel's first form (:func:`update_ceiling`):
  its innermost loop ``o[b] += v · x[b] · y[b]`` over 64 lanes alone, rows in
  L1, on one thread, against one thread's dgemm; no kernel of that form is
  faster (the generic kernel now keeps its outputs in registers instead,
  :mod:`ssph_core.stochastic.lanes`, and is not bound by it);
* one 2-D right-hand side (``burgers2d-fourier-ic``, 128², q = 3 by default)
  against its bound: every sparse-operator and triple-product kernel call of
  one evaluation is counted (the couplings of random coefficients and KL
  fields are not: for a scene with them the bound is lower still) (multiply-adds, and the bytes it must move: the
  operator or tensor, its inputs and its output, once each), and the bound
  is ``Σ max(bytes / bandwidth, multiply-adds / dgemm rate)`` over the
  calls, measured in the same process.  numpy's element-wise passes between
  the kernels (sums, scalings) are not counted, so the bound is a lower one.
  The bandwidth is a copy over all threads between arrays of the state's
  size (:func:`stream_bandwidth`), much of it from the last-level cache; the
  memory's rate (256 MiB) is printed beside it.  Until session 20 the bound
  took ``numpy.copyto`` of 256 MiB on one thread (30.0 GB/s in the run where
  two threads moved 39.6 GB/s at 256 MiB and 106.8 GB/s at the state's size),
  and so was not a lower bound for state-sized calls;
* one time step of the same scene against its bound (:func:`step_bound`):
  a short real solve (splitting, substeps, integrator), its kernel calls
  counted as above plus Heun's update passes over the state, per step, and
  scaled to the scene's ``t_end / dt`` steps: the least the whole run can
  take on this machine with this time step.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from ..stochastic.basis import PolynomialBasis, askey_germ, make_distribution, multi_indices
from ..stochastic.products import TripleProduct

CASES = [
    ("1-D Burgers, 2 inputs, q = 3", 2, 3, 512),
    ("1-D Burgers, 2 inputs, q = 5", 2, 5, 512),
    ("2-D Burgers, 5 inputs, q = 3", 5, 3, 16384),
]


def _best(fn, repeat: int, min_time: float = 0.2) -> float:
    """Best of ``repeat`` mean times per call of ``fn()``, each over at least ``min_time`` seconds."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        n, start = 0, time.perf_counter()
        while True:
            fn()
            n += 1
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                break
        best = min(best, elapsed / n)
    return best


def dgemm_rate(n: int = 1500, repeat: int = 3) -> float:
    """Multiply-adds per second of numpy's matrix product (n × n).

    Parameters
    ----------
    n : int
        Matrix size.
    repeat : int
        Timings taken; the best counts.

    Returns
    -------
    float
        ``n**3`` divided by the best time of one product.
    """
    a = np.random.default_rng(0).random((n, n))
    b = np.random.default_rng(1).random((n, n))
    return n ** 3 / _best(lambda: a @ b, repeat)


def product_rates(repeat: int = 3) -> list[dict]:
    """Time the triple-product kernels for each shape of :data:`CASES`.

    Parameters
    ----------
    repeat : int
        Best of this many timings per kernel.

    Returns
    -------
    list of dict
        Per case: ``case``, ``particles``, ``P``, ``nnz`` and, per kernel (``generic``, and ``generated`` and
        ``generated_square`` where the tensor is small enough, and ``generic_two_outputs`` for the 2-D case: the
        call a 2-D Burgers right-hand side makes, two outputs of two products each sharing their left
        operands, counted at 4 x nnz x N), ``{"seconds", "fma_per_s"}``.
    """
    rows = []
    for label, p, q, n in CASES:
        germs = [askey_germ(f"g{d}", make_distribution("g", {"dist": "Normal", "mu": 0.0, "sigma": 1.0}),
                            {"mu": 0.0, "sigma": 1.0}) for d in range(p)]
        basis = PolynomialBasis(germs, multi_indices(p, q))
        tp = TripleProduct(*basis.triple_tensor(), basis.size)
        tp.compile()
        rng = np.random.default_rng(2)
        x, y = rng.random((n, basis.size)), rng.random((n, basis.size))
        out = np.empty_like(x)
        row = {"case": label, "particles": n, "P": basis.size, "nnz": tp.nnz}
        special = TripleProduct(tp.i, tp.j, tp.k, tp.v, tp.size)
        kernels = {"generic": lambda: tp(x, y)}
        if special.specialise():         # kernels unrolled for this tensor (compiled once, then cached)
            kernels["generated"] = lambda: special.generated.product(x, y, 1.0, out, False)
            kernels["generated_square"] = lambda: special.generated.square(x, 1.0, out, False)
        for name, fn in kernels.items():
            sec = _best(fn, repeat)
            row[name] = {"seconds": sec, "fma_per_s": tp.nnz * n / sec}
        if p == 5:              # the call a 2-D Burgers right-hand side makes: two outputs sharing two left operands
            xs = (x, y)
            ys = [[rng.random((n, basis.size)) for _ in range(2)] for _ in range(2)]
            outs = [np.empty_like(x), np.empty_like(x)]
            sec = _best(lambda: tp.sums(xs, ys, [[-1.0, -1.0], [-1.0, -1.0]], outs), repeat)
            row["generic_two_outputs"] = {"seconds": sec, "fma_per_s": 4 * tp.nnz * n / sec}
        rows.append(row)
    return rows


def copy_bandwidth(size_mib: int = 256, repeat: int = 3) -> float:
    """Bytes per second ``numpy.copyto`` moves (read + write) for ``size_mib`` MiB arrays.

    Parameters
    ----------
    size_mib : int
        Size of each array.
    repeat : int
        Timings taken; the best counts.

    Returns
    -------
    float
    """
    n = size_mib * 2**20 // 8
    a, b = np.ones(n), np.empty(n)
    return 2 * a.nbytes / _best(lambda: np.copyto(b, a), repeat, min_time=0.1)


@numba.njit(cache=True, parallel=True)
def _stream_copy(a, b):
    """``b[:] = a`` (flat arrays), spread over the threads."""
    for n in numba.prange(a.size):
        b[n] = a[n]


def stream_bandwidth(nbytes: int, repeat: int = 5) -> float:
    """Bytes per second (read + written) a copy over numba's threads moves between two arrays of ``nbytes`` each.

    At 256 MiB this is the memory's rate; at the size of a 2-D state (a few MiB to tens of MiB)
    much of it comes from the last-level cache, at a higher rate.  A bound that counts a
    state-sized call's bytes at the memory's rate is not a lower one (:func:`rhs_bound`).

    Parameters
    ----------
    nbytes : int
        The size of each array.
    repeat : int
        Timings taken; the best counts.

    Returns
    -------
    float
        ``2 · nbytes`` divided by the best time of one copy.
    """
    n = max(1, int(nbytes) // 8)
    a, b = np.ones(n), np.empty(n)
    return 2 * a.nbytes / _best(lambda: _stream_copy(a, b), repeat, min_time=0.05)


@numba.njit(cache=True, fastmath={"contract"})
def update_loop(o, x, y, reps):
    """The triple-product kernel's innermost loop alone: ``o[b] += v · x[b] · y[b]`` over 64 lanes, ``reps`` times."""
    for r in range(reps):
        v = 1e-12 * r
        for b in range(64):
            o[b] += v * x[b] * y[b]


@numba.njit(cache=True)
def _rows():
    """Three rows of 64 as numba allocates them (32-byte aligned, as the kernel's block buffers are:
    numpy's 16-byte alignment splits every other 32-byte load across cache lines and halves the rate)."""
    return np.zeros(64), np.zeros(64), np.zeros(64)


def update_ceiling(repeat: int = 3) -> tuple[float, float]:
    """The kernel's innermost loop with its rows in L1, and dgemm, each on one thread (multiply-adds per second).

    The generic kernel's first form spent its time in ``o[b] += v · x[b] · y[b]`` over the 64
    particles of a block: three loads, a store, a multiply and a multiply-add per lane, where dgemm keeps
    its accumulators in registers.  Timed alone, with no index loads, transposes or cache misses, the loop
    is the most a kernel of that form can do on this core; the present kernel
    (:mod:`ssph_core.stochastic.lanes`) keeps a block's outputs in registers and is not bound by it.

    Parameters
    ----------
    repeat : int
        Timings taken; the best counts.

    Returns
    -------
    (float, float)
        The loop's lane updates per second and dgemm's multiply-adds per second, one thread each.
    """
    from threadpoolctl import threadpool_limits
    o, x, y = _rows()
    x[:], y[:] = np.random.default_rng(0).random(64), np.random.default_rng(1).random(64)
    reps = 1_000_000
    update_loop(o, x, y, 1)
    loop = reps * 64 / _best(lambda: update_loop(o, x, y, reps), repeat, min_time=0.1)
    with threadpool_limits(1):
        gemm = dgemm_rate(repeat=repeat)
    return loop, gemm


class KernelCounter:
    """Counts the multiply-adds and bytes of the sparse-operator and triple-product calls made inside it.

    A context manager that wraps :class:`~ssph_core.particles.spmm.SparseOperator` ``apply`` /
    ``apply_right``, :class:`~ssph_core.stochastic.products.TripleProduct` calls and Heun's threaded
    update passes (:mod:`ssph_core.engine.integrate`); ``calls`` lists
    ``(kind, multiply_adds, bytes)`` per call (nested calls counted once, at the outermost), and
    ``seconds`` each one's wall time.
    """

    def __init__(self):
        self.calls: list[tuple[str, float, float]] = []
        self.seconds: list[float] = []           # each counted call's wall time
        self._depth = 0
        self._saved = []

    def _wrap(self, cls, name, count):
        """Count a class's method: ``count(obj, args, result)`` (:meth:`_wrap_function`, whose first
        argument is then the instance)."""
        self._wrap_function(cls, name, lambda args, result: count(args[0], args[1:], result))

    def _wrap_function(self, owner, name, count):
        """Replace ``owner.name`` (a module's function, or a class's method) by one that times and counts
        each outermost call, ``count(args, result) -> (kind, multiply_adds, bytes)``; restored on exit."""
        original = getattr(owner, name)
        counter = self

        def wrapped(*args, **kwargs):
            counter._depth += 1
            start = time.perf_counter()
            try:
                result = original(*args, **kwargs)
            finally:
                counter._depth -= 1
            if counter._depth == 0:
                counter.seconds.append(time.perf_counter() - start)
                counter.calls.append(count(args, result))
            return result
        self._saved.append((owner, name, original))
        setattr(owner, name, wrapped)

    def __enter__(self):
        from ..particles.spmm import SparseOperator

        def spmm(op, args, result):
            x = np.asarray(args[0])
            cols = x.shape[1] if x.ndim == 2 else 1
            return "sparse operator", op.nnz * cols, op.nnz * 12 + x.nbytes + np.asarray(result).nbytes

        def spmm_right(op, args, result):
            x, right = np.asarray(args[0]), np.asarray(args[1])
            cols = x.shape[1] if x.ndim == 2 else 1
            return ("sparse operator × coupling", op.nnz * cols + x.shape[0] * cols * right.shape[1],
                    op.nnz * 12 + x.nbytes + right.nbytes + np.asarray(result).nbytes)

        def triple_call(tp, args, result):
            x = np.asarray(args[0])
            return "triple product", tp.nnz * x.shape[0], 3 * x.nbytes

        def triple_sum(tp, args, result):
            pairs = args[0]
            n, size = np.asarray(pairs[0][0]).shape
            return "triple product", tp.nnz * n * len(pairs), (2 * len(pairs) + 1) * 8 * n * size

        def triple_sums(tp, args, result):
            xs, ys = args[0], args[1]
            n, size = np.asarray(xs[0]).shape
            k = sum(len(row) for row in ys)
            return "triple product", tp.nnz * n * k, (len(xs) + k + len(ys)) * 8 * n * size

        def derivative_sums(tp, args, result):
            xs, derivatives, indptr, indices, datas, slots = args[:6]
            n, size = np.asarray(xs[0]).shape
            k = sum(len(row) for row in slots)
            fields = len({id(f) for f, _ in derivatives})
            kept = len(derivatives) if result is not None else 0
            return ("derivatives and triple product, fused", tp.nnz * n * k + indices.size * size * len(derivatives),
                    8 * n * size * (len(xs) + fields + len(slots) + kept) + indices.size * (4 + 8 * len(datas)))

        def update(arrays):
            def count(args, result):
                u = np.asarray(args[0])
                return "state update", u.size, arrays * u.nbytes
            return count

        from ..engine import integrate           # Heun's two passes per step over the whole state
        try:
            self._wrap_function(integrate, "_euler_predictor", update(3))
            self._wrap_function(integrate, "_trapezoidal_corrector", update(4))
            self._wrap(SparseOperator, "apply", spmm)
            self._wrap(TripleProduct, "derivative_sums", derivative_sums)
            self._wrap(SparseOperator, "apply_right", spmm_right)
            self._wrap(TripleProduct, "__call__", triple_call)
            self._wrap(TripleProduct, "sum", triple_sum)
            self._wrap(TripleProduct, "sums", triple_sums)
        except BaseException:                     # nothing stays patched when entering fails
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        for cls, name, original in reversed(self._saved):
            setattr(cls, name, original)
        self._saved.clear()
        return False


def rhs_bound(scene: str = "burgers2d-fourier-ic", n: int = 128, order: int = 3, repeat: int = 5,
              gemm: float | None = None, bandwidth: float | None = None) -> dict:
    """One S-SPH right-hand side of ``scene`` at n × n particles, timed, against its counted bound.

    Parameters
    ----------
    scene : str
        A 2-D built-in scene.
    n : int
        Particles per axis.
    order : int
        Total degree.
    repeat : int
        Evaluations timed; the best counts.
    gemm, bandwidth : float, optional
        Measured rates (default: measured here; the bandwidth :func:`stream_bandwidth` at the state's
        size, where the memory's rate would count cache-resident bytes too slowly for a lower bound).

    Returns
    -------
    dict
        ``seconds`` (best evaluation), ``multiply_adds``, ``bytes``, ``bound_s``, ``calls`` (count by kind),
        ``P``, ``particles``, and the rates used.
    """
    import ssph_core
    from ..engine.algebra import GalerkinAlgebra
    from ..engine.problem import Problem
    from ..engine.rhs import build_rhs, splits, warm_up
    gemm = dgemm_rate() if gemm is None else gemm
    problem = Problem(ssph_core.load_scene(scene, {"particles.n": [n, n]}))
    algebra = GalerkinAlgebra(problem, problem.basis(order))
    warm_up(problem, algebra)
    U = np.stack([algebra.initial(f) for f in problem.fields])
    bandwidth = stream_bandwidth(U.nbytes) if bandwidth is None else bandwidth
    parts = [build_rhs(problem, algebra, part) for part in (("diffusion", "rest") if splits(problem) else ("all",))]

    def evaluate():
        for rhs in parts:
            rhs(0.0, U)
    seconds = _best(evaluate, repeat, min_time=0.05)
    with KernelCounter() as counter:
        evaluate()
    fma = sum(c[1] for c in counter.calls)
    moved = sum(c[2] for c in counter.calls)
    bound = sum(max(b / bandwidth, f / gemm) for _, f, b in counter.calls)
    kinds: dict[str, int] = {}
    for kind, _, _ in counter.calls:
        kinds[kind] = kinds.get(kind, 0) + 1
    return {"scene": scene, "particles": n * n, "P": algebra.basis.size, "seconds": seconds, "multiply_adds": fma,
            "bytes": moved, "bound_s": bound, "calls": kinds, "gemm": gemm, "bandwidth": bandwidth,
            "state_bytes": U.nbytes}


def step_bound(scene: str = "burgers2d-fourier-ic", n: int = 128, order: int = 3, steps: int = 20,
               gemm: float | None = None, bandwidth: float | None = None) -> dict:
    """A short solve of ``scene`` (``steps`` steps of its dt), timed, against the bound of its counted kernels.

    The solve is a real one (the scene's splitting, substeps and integrator), so the count holds every
    kernel a step calls: the sparse-operator and triple-product calls of each right-hand side
    evaluation, as in :func:`rhs_bound`, and Heun's two update passes over the whole state
    (``ũ = u + Δt R``: 3 arrays; ``u⁺ = u + Δt/2 (R + R̃)``: 4; counted where Heun takes its threaded
    passes, states of ``integrate.PARALLEL_MIN_SIZE`` entries and more).  numpy's passes and the couplings of
    random coefficients are not counted, so the bound is a lower one.  Scaled to the scene's
    ``t_end / dt`` steps it is the least the whole run can take on this machine with this step.

    Parameters
    ----------
    scene : str
        A built-in scene with a numeric ``time.dt``.
    n : int
        Particles per axis.
    order : int
        Total degree.
    steps : int
        Steps of the longer counted solve (more than 2).  A first solve of 2 steps compiles the
        kernels and warms the caches; a second one of 2 steps is counted and timed, and its calls and
        seconds are taken off the longer solve's, so set-up calls (warm-up evaluations, stability
        checks) cancel and the rest is per step.
    gemm, bandwidth : float, optional
        Measured rates (default: measured here, as in :func:`rhs_bound`).

    Returns
    -------
    dict
        ``seconds`` (per step: the two solves' integration seconds differenced), ``multiply_adds``, ``bytes`` and
        ``bound_s`` per step, ``calls`` (count per step by kind), ``kinds`` (per kind its
        ``bound_s`` and measured ``seconds`` per step), ``run_steps`` (the scene's steps),
        ``P``, ``particles`` and the rates used.

    Raises
    ------
    ValueError
        If the scene's ``time.dt`` is not a number, or ``steps`` ≤ 2.
    """
    import ssph_core
    if steps <= 2:
        raise ValueError(f"step_bound: steps = {steps}; it needs more than the 2 steps whose calls it takes off")
    base = ssph_core.load_scene(scene, {"particles.n": [n, n]})
    tim = base.data["time"]
    if not isinstance(tim["dt"], (int, float)) or isinstance(tim["dt"], bool):
        raise ValueError(f"step_bound: scene {scene!r} has time.dt = {tim['dt']!r}; it needs a number")
    dt = float(tim["dt"])

    def short(k):
        return base.with_overrides({"time.t_end": k * dt, "time.snapshots": 2})
    ssph_core.solve(short(2), order=order)            # compiles the kernels (or loads them) and warms the caches
    counts, solved = [], []
    for k in (2, steps):             # the calls of the longer solve less the shorter one's: set-up calls cancel
        with KernelCounter() as counter:
            sol = ssph_core.solve(short(k), order=order)
        counts.append([c + (t,) for c, t in zip(counter.calls, counter.seconds)])
        solved.append(sol.timings["solve_s"])
    gemm = dgemm_rate() if gemm is None else gemm
    bandwidth = stream_bandwidth(sol.coeffs[0].nbytes) if bandwidth is None else bandwidth   # one state's size
    per_step: dict[str, list] = {}
    for sign, calls in ((-1, counts[0]), (1, counts[1])):
        for kind, f, b, t in calls:
            row = per_step.setdefault(kind, [0.0, 0.0, 0.0, 0.0, 0.0])
            for i, v in enumerate((1.0, f, b, max(b / bandwidth, f / gemm), t)):
                row[i] += sign * v / (steps - 2)
    seconds = (solved[1] - solved[0]) / (steps - 2)       # the integration's seconds, differenced alike
    return {"scene": scene, "particles": n * n, "P": sol.coeffs.shape[-1], "seconds": seconds,
            "multiply_adds": sum(r[1] for r in per_step.values()), "bytes": sum(r[2] for r in per_step.values()),
            "bound_s": sum(r[3] for r in per_step.values()),
            "calls": {kind: round(r[0], 6) for kind, r in per_step.items()},
            "kinds": {kind: {"bound_s": r[3], "seconds": r[4]} for kind, r in per_step.items()},
            "run_steps": int(round(float(tim["t_end"]) / dt)), "gemm": gemm, "bandwidth": bandwidth}


#: Printed names of :func:`product_rates`' kernels other than ``<name> kernel``.
KERNEL_LABELS = {"generic_two_outputs": "2-D Burgers call"}


def main() -> int:
    """Print the dgemm rate and every kernel's throughput (``ssph bench``).

    Returns
    -------
    int
        Exit code 0.
    """
    gemm = dgemm_rate()
    bandwidth = copy_bandwidth()
    print(f"numpy dgemm (1500 x 1500): {gemm / 1e9:.2f} G multiply-adds/s; copy bandwidth (256 MiB): "
          f"{bandwidth / 1e9:.1f} GB/s")
    for r in product_rates():
        print(f"triple product, {r['case']}: N = {r['particles']}, P = {r['P']}, nnz = {r['nnz']}:")
        for name in ("generic", "generated", "generated_square", "generic_two_outputs"):
            if name in r:
                k = r[name]
                label = KERNEL_LABELS.get(name, name + " kernel")
                print(f"  {label:<24} {k['seconds'] * 1e3:8.3f} ms/call, {k['fma_per_s'] / 1e9:6.2f} G "
                      f"multiply-adds/s ({100 * k['fma_per_s'] / gemm:.1f} % of dgemm)")
    print("(multiply-adds: tensor non-zeros x particles per call, x4 for the 2-D Burgers call (two outputs of two "
          "products each); the square kernel, x * x, does about half of them and is counted at the full number)")
    loop, gemm_1 = update_ceiling()
    print(f"ceiling of the generic kernel's first form (load-add-store per non-zero): its update loop alone, "
          f"rows in L1, one thread: {loop / 1e9:.2f} G multiply-adds/s against one thread's dgemm "
          f"{gemm_1 / 1e9:.2f} G ({100 * loop / gemm_1:.1f} %; docs/validation/product_ceiling.py)")
    r = rhs_bound(gemm=gemm)                       # its bandwidth: a copy at its state's size
    state, memory = r["bandwidth"], stream_bandwidth(256 * 2**20)
    print(f"{numba.get_num_threads()}-thread copy: {memory / 1e9:.1f} GB/s at 256 MiB, {state / 1e9:.1f} GB/s at "
          f"the 2-D state's size ({r['state_bytes'] / 2**20:.1f} MiB; the bounds below use it)")
    calls = ", ".join(f"{v} {k}" for k, v in r["calls"].items())
    print(f"one right-hand side, {r['scene']}, {r['particles']} particles, P = {r['P']}: {r['seconds'] * 1e3:.1f} ms; "
          f"counted kernels ({calls}): {r['multiply_adds'] / 1e6:.0f} M multiply-adds, {r['bytes'] / 1e6:.0f} MB "
          f"moved; bound {r['bound_s'] * 1e3:.1f} ms (each call at the slower of the two rates): "
          f"{r['seconds'] / r['bound_s']:.1f}x the bound")
    s = step_bound(gemm=gemm, bandwidth=state)
    calls = ", ".join(f"{v:g} {k}" for k, v in s["calls"].items())
    print(f"one time step, {s['scene']} (a 20-step solve): {s['seconds'] * 1e3:.1f} ms; counted kernels per step "
          f"({calls}): {s['multiply_adds'] / 1e6:.0f} M multiply-adds, {s['bytes'] / 1e6:.0f} MB moved; bound "
          f"{s['bound_s'] * 1e3:.1f} ms: {s['seconds'] / s['bound_s']:.1f}x the bound; the run's {s['run_steps']} "
          f"steps: {s['run_steps'] * s['seconds']:.1f} s at this rate, bound {s['run_steps'] * s['bound_s']:.1f} s")
    counted = sum(k["seconds"] for k in s["kinds"].values())
    print("  per step: " + "; ".join(f"{kind} {k['seconds'] * 1e3:.1f} ms (bound {k['bound_s'] * 1e3:.1f})"
                                     for kind, k in s["kinds"].items())
          + f"; the rest (numpy passes, Python) {(s['seconds'] - counted) * 1e3:.1f} ms")
    return 0
