# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled step loop of :class:`gear_harness.methods.gear.GearBDF` and ``GearAdams``: the same algorithm as
the Python kernel (``GearBDF._step_impl`` and the functions it calls), operation for operation, in C.

:class:`StepLoop` takes over one solver after its construction (the initial step, the history and the Jacobian
set-up stay in Python) and replaces its ``_step_impl``: adjust, predict, the corrector (modified Newton with LU
reuse for BDF, fixed point for Adams), the error test, the recovery from failures, the corrected history and the
choice of step size and order. What it calls back into Python is what CVODE's binding calls: the right-hand side
(through the solver's counting ``fun``), and, when J is evaluated (every MSBJ steps or after a failure), the
solver's own ``IterationMatrix.evaluate`` (a callable ``jac``, or the finite differences of the Python kernel). A
dense M = I − gamma J is formed and factored here, with LAPACK's dgetrf/dgetrs from ``scipy.linalg.cython_lapack``
(the library ``scipy.linalg.lapack`` wraps for the Python kernel); a sparse M stays with the IterationMatrix
(SuperLU). Real (float64) states only: the solver keeps the Python kernel for complex ones.

The same bits: every elementwise operation is the Python kernel's, in the same order; norms sum in index order,
the predictor adds, the rescale multiplies powers out one by one (``methods/nordsieck.py`` computes them so for
this reason); ``pow``, ``sqrt`` and the C library are the same. The module is built with ``-ffp-contract=off``
(no fused multiply-adds). tests/test_gear_kernel.py compares the two kernels step by step.

The constants (MAX_CORRECTOR_ITERS, DGMAX, …) are not repeated here: the solver hands over its module's values
(``methods/gear.py``, :data:`KERNEL_CONSTANTS`), and the coefficients of each order (``nordsieck.coefficients``).
``SOURCE_SHA256`` is the sha256 of this file when it was compiled (setup.py passes it to the compiler);
``methods/gear.py`` refuses a build whose source has changed since.
"""

import numpy as np

cimport numpy as cnp
from libc.math cimport INFINITY, fabs, isfinite, isinf, isnan, nextafter, pow, sqrt
from libc.string cimport memcpy
from scipy.linalg.cython_lapack cimport dgetrf, dgetrs

cnp.import_array()

cdef extern from *:
    """
    #ifndef GEAR_KERNEL_SOURCE_SHA256
    #define GEAR_KERNEL_SOURCE_SHA256 "unknown"
    #endif
    """
    const char* GEAR_KERNEL_SOURCE_SHA256

#: the sha256 of gear_kernel.pyx as compiled ("unknown" when the build did not say)
SOURCE_SHA256 = GEAR_KERNEL_SOURCE_SHA256.decode("ascii")

# what happened to the previous attempt of a step (gear.Previous)
cdef enum:
    FIRST_CALL = 0
    CONV_FAIL = 1
    ERR_FAIL = 2

# the outcome of one attempt of the corrector (gear.Outcome)
cdef enum:
    CONVERGED = 0
    NO_CONVERGENCE = 1
    SINGULAR = 2
    NONFINITE = 3

# why one run of the iteration stopped (gear.Stop)
cdef enum:
    STOP_CONVERGED = 0
    STOP_DIVERGING = 1
    STOP_TOO_SLOW = 2
    STOP_NONFINITE_CORRECTION = 3
    STOP_NONFINITE_RHS = 4


cdef inline double py_max(double a, double b) noexcept nogil:
    """Python's ``max(a, b)``: a unless b > a."""
    return b if b > a else a


cdef inline double py_min(double a, double b) noexcept nogil:
    """Python's ``min(a, b)``: a unless b < a."""
    return b if b < a else a


cdef inline double py_ulp(double x) noexcept nogil:
    """Python's ``math.ulp``."""
    cdef double x2
    if isnan(x):
        return x
    x = fabs(x)
    if isinf(x):
        return x
    x2 = nextafter(x, INFINITY)
    if isinf(x2):
        x2 = nextafter(x, -INFINITY)
        return x - x2
    return x2 - x


cdef inline double step_ratio(double error_norm, int order, double bias, double addon) noexcept nogil:
    """nordsieck.step_ratio: ``1 / ((bias · error_norm)^(1/order) + addon)``."""
    return 1.0 / (pow(bias * error_norm, 1.0 / order) + addon)


cdef inline double wrms_norm(const double* v, const double* ewt, Py_ssize_t n) noexcept nogil:
    """nordsieck.wrms_norm: the squares of ``v · ewt`` summed in index order."""
    cdef Py_ssize_t i
    cdef double w, s = 0.0
    if n == 0:
        return 0.0
    w = v[0] * ewt[0]
    s = w * w
    for i in range(1, n):
        w = v[i] * ewt[i]
        s = s + w * w
    return sqrt(s / n)


cdef inline bint all_finite(const double* v, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t i
    for i in range(n):
        if not isfinite(v[i]):
            return False
    return True


cdef class StepLoop:
    """The step loop of one GearBDF/GearAdams solver, in C (see the module docstring).

    ``StepLoop(solver, constants, adams)``: ``solver`` is a constructed GearBDF (real float64 ``y``, n ≥ 1)
    whose ``zn``, ``zp``, ``h``, ``t``, ``order``, counters and ``linsys`` it takes over; ``constants`` maps the
    names of ``gear.KERNEL_CONSTANTS`` to their values; ``adams`` selects the fixed-point corrector. ``step()``
    is ``_step_impl``: ``(True, None)`` for an accepted step, ``(False, message)`` for a failure, with the
    Python kernel's messages. After each call the solver's ``t``, ``y``, ``h``, ``order``, ``zn``, ``nsteps``,
    ``nreject``, ``nlu``, ``njev`` and ``ewt`` are what the Python kernel leaves there; the last correction, the
    step control and the corrector state (the Python kernel's ``acor``, ``ctl`` and ``nls``) are in ``state()``.
    """

    cdef object solver, fun, linsys, y_new, ewt_array, r_array
    cdef Py_ssize_t n
    cdef int qmax, adams, constant
    cdef double max_step, t_bound, direction, bound_fuzz
    cdef double[::1] rtol, atol
    # coefficients per order q = 1 … qmax (index q; row q of l holds l[0 … q])
    cdef double[:, ::1] l
    cdef double[::1] gamma_factor, tq_down, tq, tq_up, increase
    cdef int[::1] damped
    # the history (the solver's own arrays) and work vectors
    cdef double[:, ::1] zn, zp
    cdef double[::1] ewt, acor, acor_saved, psi, r
    cdef double[::1] M
    cdef int[::1] ipiv
    # the solver's state while the loop runs
    cdef double t, h
    cdef int q
    cdef long nsteps, nreject
    # step control (gear.StepControl)
    cdef double eta, h_saved
    cdef int q_next, qwait, has_saved
    # corrector state (gear.CorrectorState) and the factors of M
    cdef double crate, gamma_m, acnrm
    cdef long nstlp, nstlj
    cdef int have_lu
    # constants
    cdef int MAX_CORRECTOR_ITERS, MSBP, MSBJ, MAX_CONV_FAILS, MAX_ERR_FAILS, ERR_FAILS_BEFORE_ORDER_DROP
    cdef int SMALL_NEF, LONG_WAIT
    cdef double CORRECTOR_COEF, CRDOWN, RDIV, CRATE_FLOOR, DGMAX, ETA_CONV_FAIL, ETA_MIN_ERR_FAIL
    cdef double ETA_MAX_ERR_FAIL, ETA_MAX, ETA_KEEP_BELOW, BIAS_DOWN, BIAS_SAME, BIAS_UP, ETA_ADDON, MIN_STEP_ULPS
    cdef object OUTCOME_MESSAGES, STEP_UNDERFLOW

    def __init__(self, solver, constants, bint adams):
        cdef int q, j
        y = solver.y
        if y.dtype != np.float64:
            raise TypeError(f"the compiled Gear kernel takes real float64 states, got {y.dtype}")
        self.solver = solver
        self.fun = solver.fun
        self.linsys = solver.linsys
        self.adams = adams
        self.n = y.size
        self.qmax = solver.qmax
        self.rtol = np.array(np.broadcast_to(np.asarray(solver.rtol, dtype=float), (self.n,)))
        self.atol = np.array(np.broadcast_to(np.asarray(solver.atol, dtype=float), (self.n,)))
        self.max_step = float(solver.max_step)
        self.t_bound = float(solver.t_bound)
        self.direction = float(solver.direction)
        self.bound_fuzz = float(solver._bound_fuzz)
        self.constant = bool(self.linsys is not None and self.linsys.constant)
        self.MAX_CORRECTOR_ITERS = constants["MAX_CORRECTOR_ITERS"]
        self.MSBP = constants["MSBP"]
        self.MSBJ = constants["MSBJ"]
        self.MAX_CONV_FAILS = constants["MAX_CONV_FAILS"]
        self.MAX_ERR_FAILS = constants["MAX_ERR_FAILS"]
        self.ERR_FAILS_BEFORE_ORDER_DROP = constants["ERR_FAILS_BEFORE_ORDER_DROP"]
        self.SMALL_NEF = constants["SMALL_NEF"]
        self.LONG_WAIT = constants["LONG_WAIT"]
        self.CORRECTOR_COEF = constants["CORRECTOR_COEF"]
        self.CRDOWN = constants["CRDOWN"]
        self.RDIV = constants["RDIV"]
        self.CRATE_FLOOR = constants["CRATE_FLOOR"]
        self.DGMAX = constants["DGMAX"]
        self.ETA_CONV_FAIL = constants["ETA_CONV_FAIL"]
        self.ETA_MIN_ERR_FAIL = constants["ETA_MIN_ERR_FAIL"]
        self.ETA_MAX_ERR_FAIL = constants["ETA_MAX_ERR_FAIL"]
        self.ETA_MAX = constants["ETA_MAX"]
        self.ETA_KEEP_BELOW = constants["ETA_KEEP_BELOW"]
        self.BIAS_DOWN = constants["BIAS_DOWN"]
        self.BIAS_SAME = constants["BIAS_SAME"]
        self.BIAS_UP = constants["BIAS_UP"]
        self.ETA_ADDON = constants["ETA_ADDON"]
        self.MIN_STEP_ULPS = constants["MIN_STEP_ULPS"]
        self.OUTCOME_MESSAGES = constants["OUTCOME_MESSAGES"]
        self.STEP_UNDERFLOW = constants["STEP_UNDERFLOW"]

        size = self.qmax + 1
        self.l = np.zeros((size, size))
        self.gamma_factor = np.zeros(size)
        self.tq_down = np.zeros(size)
        self.tq = np.zeros(size)
        self.tq_up = np.zeros(size)
        self.increase = np.zeros(size)
        self.damped = np.ones(size, dtype=np.intc)
        for q in range(1, size):
            coef = solver._coef[q]
            for j in range(q + 1):
                self.l[q, j] = coef.l[j]
            self.gamma_factor[q] = coef.gamma_factor
            self.tq_down[q] = coef.tq_down
            self.tq[q] = coef.tq
            self.tq_up[q] = coef.tq_up
            self.increase[q] = coef.increase
            self.damped[q] = 1 if coef.damped_when_h_shrinks else 0

        self.zn = solver.zn
        self.zp = solver.zp
        self.ewt_array = np.zeros(self.n)
        self.ewt = self.ewt_array
        solver.ewt = self.ewt_array
        self.acor = np.array(solver.acor, dtype=float)
        self.acor_saved = np.zeros(self.n)
        self.psi = np.zeros(self.n)
        self.r_array = np.zeros(self.n)
        self.r = self.r_array
        self.M = None  # n × n, made at the first dense factorization (a sparse M never needs it)
        self.ipiv = np.zeros(self.n, dtype=np.intc)

        self.t = float(solver.t)
        self.h = float(solver.h)
        self.q = solver.order
        self.nsteps = solver.nsteps
        self.nreject = solver.nreject
        ctl = solver.ctl
        self.eta = ctl.eta
        self.h_saved = ctl.h_saved
        self.q_next = ctl.q_next
        self.qwait = ctl.qwait
        self.has_saved = 0
        nls = solver.nls
        self.crate = nls.crate
        self.gamma_m = nls.gamma_m
        self.nstlp = nls.nstlp
        self.nstlj = nls.nstlj
        self.have_lu = 0
        self.y_new = None

    def state(self):
        """The step control and corrector state: what the Python kernel keeps in ``ctl`` and ``nls``."""
        return {"acor": np.array(self.acor), "eta": self.eta, "q_next": self.q_next, "qwait": self.qwait, "h_saved": self.h_saved,
                "acor_saved": np.array(self.acor_saved) if self.has_saved else None,
                "crate": self.crate, "gamma_m": self.gamma_m, "nstlp": self.nstlp, "nstlj": self.nstlj}

    # --- calls into Python -------------------------------------------------------------------------

    cdef object vector(self):
        """A new float64 array of n (what a call of ``fun`` is handed, as the Python kernel hands new arrays)."""
        cdef cnp.npy_intp dims[1]
        dims[0] = self.n
        return cnp.PyArray_EMPTY(1, dims, cnp.NPY_DOUBLE, 0)

    cdef object call_fun(self, double t, object y):
        """``solver.fun(t, y)`` as a C-contiguous float64 array of n."""
        f = self.fun(t, y)
        if not (cnp.PyArray_Check(f) and cnp.PyArray_TYPE(f) == cnp.NPY_DOUBLE and cnp.PyArray_NDIM(f) == 1
                and cnp.PyArray_DIM(f, 0) == self.n and cnp.PyArray_IS_C_CONTIGUOUS(f)):
            f = np.ascontiguousarray(f, dtype=float)
            if f.shape != (self.n,):
                raise ValueError(f"the right-hand side returned an array of shape {f.shape}; "
                                 f"expected ({self.n},)")
        return f

    cdef object iterate(self):
        """A new array y_pred + acor (y_pred = zp[0]): the corrector's iterate."""
        cdef Py_ssize_t i
        y = self.vector()
        cdef double* out = <double*>cnp.PyArray_DATA(y)
        for i in range(self.n):
            out[i] = self.zp[0, i] + self.acor[i]
        return y

    cdef object copy_row(self, double[:, ::1] z, int j):
        y = self.vector()
        memcpy(cnp.PyArray_DATA(y), &z[j, 0], self.n * sizeof(double))
        return y

    cdef sync(self):
        """Write the loop's state back to the solver (the attributes the Python kernel keeps up to date)."""
        solver = self.solver
        solver.t = self.t
        solver.h = self.h
        solver.order = self.q
        solver.nsteps = self.nsteps
        solver.nreject = self.nreject

    # --- the step --------------------------------------------------------------------------------

    def step(self):
        """One step: ``(True, None)`` when a step was accepted, else ``(False, message)`` (GearBDF._step_impl)."""
        cdef int ncf = 0, nef = 0, previous = FIRST_CALL, outcome, q
        cdef double t, h, t_new, dsm = 0.0
        cdef Py_ssize_t i
        if (self.eta != 1.0 or self.q_next != self.q or (self.nsteps and fabs(self.h) > self.max_step)
                or self.direction * (self.t + self.h - self.t_bound) > 0):
            self.adjust()
        t = self.t
        for i in range(self.n):
            self.ewt[i] = 1.0 / (self.rtol[i] * fabs(self.zn[0, i]) + self.atol[i])
        while True:
            q = self.q
            h = self.h
            if fabs(h) < self.MIN_STEP_ULPS * py_ulp(t):
                last = self.solver.last_rejection
                cause = f"; last rejection: {last}" if last else ""
                self.sync()
                return False, f"{self.STEP_UNDERFLOW} (h={h:.3g} at t={t:.8g}{cause})"
            t_new = t + h
            if self.direction * (t_new - self.t_bound) >= -self.bound_fuzz:
                t_new = self.t_bound
            self.predict(q)
            if self.adams:
                outcome = self.solve_fixed_point(t_new, h * self.gamma_factor[q], q)
            else:
                outcome = self.solve_newton(t_new, h * self.gamma_factor[q], q, previous)
            if outcome != CONVERGED:
                message = self.OUTCOME_MESSAGES[outcome]
                self.solver.last_rejection = message
                ncf += 1
                self.nreject += 1
                if ncf == self.MAX_CONV_FAILS:
                    self.sync()
                    return False, f"{message} ({ncf} failures in one step at t={t:.8g}, h={h:.3g})"
                self.rescale(self.ETA_CONV_FAIL)
                previous = CONV_FAIL
                continue
            dsm = self.acnrm * self.tq[q]
            if dsm <= 1.0:
                break
            self.solver.last_rejection = "the error test failed"
            nef += 1
            self.nreject += 1
            if nef == self.MAX_ERR_FAILS:
                self.sync()
                return False, f"the error test failed repeatedly ({nef} times in one step at t={t:.8g}, h={h:.3g})"
            self.after_error_failure(nef, dsm)
            previous = ERR_FAIL
        self.complete_step(t_new)
        self.prepare_next_step(dsm, ncf + nef > 0)
        self.sync()
        solver = self.solver
        solver.y = self.y_new
        return True, None

    # --- the Nordsieck array ---------------------------------------------------------------------

    cdef void predict(self, int q) noexcept:
        """nordsieck.predict: zp = zn, then q passes of zp[j−1] += zp[j], j = q … k."""
        cdef int j, k
        cdef Py_ssize_t i, n = self.n
        cdef double[:, ::1] zp = self.zp
        memcpy(&zp[0, 0], &self.zn[0, 0], (q + 1) * n * sizeof(double))
        for k in range(1, q + 1):
            for j in range(q, k - 1, -1):
                for i in range(n):
                    zp[j - 1, i] = zp[j - 1, i] + zp[j, i]

    cdef void rescale(self, double eta) noexcept:
        """GearBDF._rescale: zn[j] *= eta^j (the powers by repeated multiplication), h *= eta, wait L steps."""
        cdef int j
        cdef Py_ssize_t i
        cdef double factor = eta
        for j in range(1, self.q + 1):
            for i in range(self.n):
                self.zn[j, i] = self.zn[j, i] * factor
            factor = factor * eta
        self.h = self.h * eta
        self.qwait = self.q + 1

    cdef void change_order(self, int q_new) noexcept:
        """GearBDF._change_order."""
        cdef Py_ssize_t i
        cdef int q = self.q
        if q_new == q + 1:
            for i in range(self.n):
                self.zn[q_new, i] = self.increase[q] * self.acor[i]
        self.q = q_new
        self.qwait = q_new + 1

    cdef void adjust(self) noexcept:
        """GearBDF._adjust."""
        cdef double eta = self.eta
        cdef double h_abs = fabs(self.h)
        cdef double remaining
        if h_abs * eta > self.max_step:
            eta = self.max_step / h_abs
        remaining = fabs(self.t_bound - self.t)
        if h_abs * eta > remaining:
            eta = remaining / h_abs
        if self.q_next != self.q:
            self.change_order(self.q_next)
        if eta != 1.0:
            self.rescale(eta)
        self.eta = 1.0

    # --- the corrector ---------------------------------------------------------------------------

    cdef int solve_newton(self, double t_new, double gamma, int q, int previous) except -1:
        """GearBDF._solve_corrector: one attempt, with its retry ladder (fresh M, then fresh J)."""
        cdef Py_ssize_t i, n = self.n
        cdef double gf = self.gamma_factor[q]
        cdef double gamrat, scale, tol
        cdef int stop
        cdef bint fresh_m, fresh_j
        for i in range(n):
            self.psi[i] = self.zp[1, i] * gf
        fresh_m = (previous != FIRST_CALL or not self.have_lu or self.nsteps >= self.nstlp + self.MSBP
                   or fabs(gamma / self.gamma_m - 1.0) > self.DGMAX)
        fresh_j = not self.constant and (
            self.linsys.J is None or previous == CONV_FAIL or self.nsteps >= self.nstlj + self.MSBJ)
        y_pred = self.copy_row(self.zp, 0)
        f_pred = self.call_fun(t_new, y_pred)
        tol = self.CORRECTOR_COEF / self.tq[q]
        while True:
            if fresh_m:
                if fresh_j and not all_finite(<double*>cnp.PyArray_DATA(f_pred), n):
                    return NONFINITE
                if not self.setup(t_new, y_pred, f_pred, gamma, fresh_j):
                    if fresh_j or self.constant:
                        return SINGULAR
                    fresh_j = True
                    continue
            gamrat = gamma / self.gamma_m
            scale = 2.0 / (1.0 + gamrat) if gamrat != 1.0 else 1.0
            stop = self.newton_iteration(t_new, f_pred, gamma, scale, tol)
            if stop == STOP_CONVERGED:
                return CONVERGED
            if stop == STOP_NONFINITE_RHS:
                return NONFINITE
            if not fresh_m:
                fresh_m = True
            elif not fresh_j and not self.constant:
                fresh_j = True
            else:
                return NO_CONVERGENCE

    cdef bint setup(self, double t_new, object y_pred, object f_pred, double gamma, bint fresh_j) except -1:
        """GearBDF._setup: J at the predicted point when ``fresh_j``, then M = I − gamma J factored."""
        if fresh_j:
            self.linsys.evaluate(t_new, y_pred, f_pred, self.ewt_array, self.h)
            self.nstlj = self.nsteps
        self.gamma_m = gamma
        self.crate = 1.0
        self.nstlp = self.nsteps
        return self.factor(gamma)

    cdef bint factor(self, double gamma) except -1:
        """IterationMatrix.factor: M = J · (−gamma), M_ii += 1, LU by dgetrf (dense); the IterationMatrix's
        own SuperLU when J is sparse. False (and no factors) when M is singular or not finite."""
        cdef int n = <int>self.n, info = 0, i, j
        cdef double[:, :] J
        cdef double* m
        if self.linsys.sparse:
            self.have_lu = 1 if self.linsys.factor(gamma) else 0
            return self.have_lu
        self.solver.nlu += 1
        J = self.linsys.J
        if self.M is None:
            self.M = np.zeros(self.n * self.n)
        m = &self.M[0]
        for j in range(n):  # column-major, as LAPACK wants it (scipy's getrf copies M so too)
            for i in range(n):
                m[i + j * n] = J[i, j] * (-gamma)
        for i in range(n):
            m[i + i * n] = m[i + i * n] + 1.0
        dgetrf(&n, &n, m, &n, &self.ipiv[0], &info)
        if info != 0 or not all_finite(m, self.n * self.n):
            self.have_lu = 0
            self.linsys.lu = None
            return False
        self.have_lu = 1
        return True

    cdef int solve_linear(self) except -1:
        """r ← M⁻¹ r (IterationMatrix.solve)."""
        cdef int n = <int>self.n, one = 1, info = 0
        cdef char trans = b"N"
        if self.linsys.sparse:
            x = self.linsys.solve(self.r_array)
            x = np.ascontiguousarray(x, dtype=float)
            memcpy(&self.r[0], cnp.PyArray_DATA(x), self.n * sizeof(double))
            return 0
        dgetrs(&trans, &n, &one, &self.M[0], &n, &self.ipiv[0], &self.r[0], &n, &info)
        return 0

    cdef int newton_iteration(self, double t_new, object f_pred, double gamma, double scale,
                              double tol) except -1:
        """gear.newton_iteration: modified Newton from acor = 0 with M fixed. Leaves the correction in
        ``acor``, its norm in ``acnrm`` and the last iterate in ``y_new``; returns the stop."""
        cdef Py_ssize_t i, n = self.n
        cdef int m, stop = STOP_TOO_SLOW
        cdef double crate = self.crate
        cdef double dnorm, delp = 0.0, rate
        cdef double* f
        cdef double* r = &self.r[0]
        cdef double* acor = &self.acor[0]
        cdef double* psi = &self.psi[0]
        cdef double* ewt = &self.ewt[0]
        fobj = f_pred
        yobj = None
        for m in range(self.MAX_CORRECTOR_ITERS):
            if m > 0:
                fobj = self.call_fun(t_new, yobj)
            f = <double*>cnp.PyArray_DATA(fobj)
            for i in range(n):
                r[i] = gamma * f[i]
                r[i] = r[i] - psi[i]
            if m > 0:
                for i in range(n):
                    r[i] = r[i] - acor[i]
            self.solve_linear()
            if scale != 1.0:
                for i in range(n):
                    r[i] = r[i] * scale
            if m == 0:
                for i in range(n):
                    acor[i] = r[i]
            else:
                for i in range(n):
                    acor[i] = acor[i] + r[i]
            yobj = self.iterate()
            dnorm = wrms_norm(r, ewt, n)
            if not isfinite(dnorm):
                stop = STOP_NONFINITE_CORRECTION
                break
            if m > 0:
                crate = py_max(self.CRDOWN * crate, dnorm / delp)
            rate = crate if m else py_max(crate, self.CRATE_FLOOR)
            if dnorm * py_min(1.0, rate) <= tol:
                self.acnrm = dnorm if m == 0 else wrms_norm(acor, ewt, n)
                self.crate = crate
                self.y_new = yobj
                return STOP_CONVERGED
            if m > 0 and dnorm > self.RDIV * delp:
                stop = STOP_DIVERGING
                break
            delp = dnorm
        if not all_finite(<double*>cnp.PyArray_DATA(fobj), n):
            stop = STOP_NONFINITE_RHS
        self.crate = crate
        return stop

    cdef int solve_fixed_point(self, double t_new, double gamma, int q) except -1:
        """GearAdams._solve_corrector with gear.fixed_point_iteration: acor ← gamma f(y_pred + acor) − psi
        from acor = 0, at most MAX_CORRECTOR_ITERS times (rate from 1, no floor)."""
        cdef Py_ssize_t i, n = self.n
        cdef int m
        cdef double gf = self.gamma_factor[q]
        cdef double tol = self.CORRECTOR_COEF / self.tq[q]
        cdef double crate = 1.0, dnorm, delp = 0.0, a
        cdef double* f
        cdef double* r = &self.r[0]
        cdef double* acor = &self.acor[0]
        cdef double* psi = &self.psi[0]
        cdef double* ewt = &self.ewt[0]
        cdef double[:, ::1] zp = self.zp
        for i in range(n):
            psi[i] = zp[1, i] * gf
            acor[i] = 0.0
        yobj = self.copy_row(zp, 0)
        for m in range(self.MAX_CORRECTOR_ITERS):
            fobj = self.call_fun(t_new, yobj)
            f = <double*>cnp.PyArray_DATA(fobj)
            for i in range(n):
                a = gamma * f[i]
                a = a - psi[i]
                r[i] = a - acor[i]  # delta
                acor[i] = a
            yobj = self.iterate()
            dnorm = wrms_norm(r, ewt, n)
            if not isfinite(dnorm):
                return NONFINITE
            if m > 0:
                crate = py_max(self.CRDOWN * crate, dnorm / delp)
            if dnorm * py_min(1.0, crate) <= tol:
                self.acnrm = dnorm if m == 0 else wrms_norm(acor, ewt, n)
                self.y_new = yobj
                return CONVERGED
            if m > 0 and dnorm > self.RDIV * delp:
                return NO_CONVERGENCE
            delp = dnorm
        return NO_CONVERGENCE

    # --- after the error test ----------------------------------------------------------------------

    cdef int after_error_failure(self, int nef, double dsm) except -1:
        """GearBDF._after_error_failure: shrink h; drop the order; at q = 1 restart from f(t, y)."""
        cdef int q = self.q
        cdef Py_ssize_t i
        cdef double eta, eta_down
        cdef double* f
        if nef <= self.ERR_FAILS_BEFORE_ORDER_DROP:
            eta = step_ratio(dsm, q + 1, self.BIAS_SAME, self.ETA_ADDON)
            if not self.damped[q]:
                eta_down = step_ratio(wrms_norm(&self.zn[q, 0], &self.ewt[0], self.n) * self.tq_down[q], q,
                                      self.BIAS_DOWN, self.ETA_ADDON)
                if eta_down > eta:
                    self.change_order(q - 1)
                    eta = py_min(eta_down, 1.0)
            eta = py_max(self.ETA_MIN_ERR_FAIL, eta)
            if nef >= self.SMALL_NEF:
                eta = py_min(eta, self.ETA_MAX_ERR_FAIL)
            self.rescale(eta)
        elif q > 1:
            self.change_order(q - 1)
            self.rescale(self.ETA_MIN_ERR_FAIL)
        else:
            self.h = self.h * self.ETA_MIN_ERR_FAIL
            fobj = self.call_fun(self.t, self.copy_row(self.zn, 0))
            f = <double*>cnp.PyArray_DATA(fobj)
            for i in range(self.n):
                self.zn[1, i] = self.h * f[i]
            self.qwait = self.LONG_WAIT
        return 0

    cdef void complete_step(self, double t_new) noexcept:
        """GearBDF._complete_step: zn = zp + l ⊗ acor; the counters; acor kept for the order q+1 estimate."""
        cdef int j, q = self.q
        cdef Py_ssize_t i, n = self.n
        for j in range(q + 1):
            for i in range(n):
                self.zn[j, i] = self.l[q, j] * self.acor[i] + self.zp[j, i]
        self.t = t_new
        self.nsteps += 1
        self.qwait -= 1
        if self.qwait == 1 and q != self.qmax:
            memcpy(&self.acor_saved[0], &self.acor[0], n * sizeof(double))
            self.has_saved = 1
            self.h_saved = self.h

    cdef void prepare_next_step(self, double dsm, bint had_failures) noexcept:
        """GearBDF._prepare_next_step."""
        cdef int q = self.q
        if had_failures or self.qwait != 0:
            if had_failures:
                self.qwait = self.qwait if self.qwait > 2 else 2
            self.q_next = q
            self.eta = 1.0
        else:
            self.choose_order(step_ratio(dsm, q + 1, self.BIAS_SAME, self.ETA_ADDON))
            if self.eta < self.ETA_KEEP_BELOW:
                self.q_next = q
                self.eta = 1.0
                self.qwait = 2
            else:
                self.eta = py_min(self.eta, self.ETA_MAX)

    cdef void choose_order(self, double eta_q) noexcept:
        """GearBDF._choose_order: the largest of the step ratios at q−1, q, q+1 (ties: keep, then lower)."""
        cdef int q = self.q
        cdef Py_ssize_t i, n = self.n
        cdef double eta_down = 0.0, eta_up = 0.0, cquot, dup, best
        if q > 1:
            eta_down = step_ratio(wrms_norm(&self.zn[q, 0], &self.ewt[0], n) * self.tq_down[q], q,
                                  self.BIAS_DOWN, self.ETA_ADDON)
        if q < self.qmax and self.has_saved:
            cquot = pow(self.h / self.h_saved, <double>(q + 1))
            for i in range(n):  # r is free between steps
                self.r[i] = self.acor[i] - cquot * self.acor_saved[i]
            dup = wrms_norm(&self.r[0], &self.ewt[0], n) * self.tq_up[q]
            eta_up = step_ratio(dup, q + 2, self.BIAS_UP, self.ETA_ADDON)
        best = eta_down
        if eta_q > best:
            best = eta_q
        if eta_up > best:
            best = eta_up
        if best < self.ETA_KEEP_BELOW or best == eta_q:
            self.q_next, self.eta = q, eta_q
        elif best == eta_down:
            self.q_next, self.eta = q - 1, eta_down
        else:
            self.q_next, self.eta = q + 1, eta_up
