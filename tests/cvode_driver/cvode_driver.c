/* CVODE driven directly, with the options scikits.odes 2.7 sets for gear-harness's cvode-bdf: the reference
 * side of tests/test_cvode_fidelity.py. Built by that test with the system C compiler against the installed
 * libsundials (SUNDIALS 6.x), so the binding and this program run the very same library.
 *
 * Usage:  cvode_driver PROBLEM RTOL ATOL USE_JAC MAX_STEPS < times
 *   PROBLEM    e5 | rober | orego (right-hand sides and Jacobians of the IVP Test Set, as in problems/testset.py)
 *   RTOL       relative tolerance
 *   ATOL       absolute tolerance: one number (CVodeSStolerances) or n numbers joined by commas (CVodeSVtolerances)
 *   USE_JAC    1: the analytic Jacobian (CVodeSetJacFn); 0: CVODE's difference quotients
 *   MAX_STEPS  CVodeSetMaxNumSteps
 *   times      on standard input, one per line: t0 first, then the output times (CV_NORMAL to each in turn)
 *
 * Output, one line each, numbers printed with 17 significant digits (exact round trip of a double):
 *   out T Y1 ... Yn        for every output time reached
 *   flag F                 the last return value of CVode (0 when every output time was reached)
 *   stats NSTEPS NFE NLU NETF NJE NFELS   (NFELS: right-hand side calls of difference-quotient Jacobians)
 * The set-up mirrors cvode.pyx of scikits.odes 2.7.0 (CVodeCreate, CVodeInit, tolerances, SetMaxNumSteps,
 * SetStabLimDet(0), dense SUNMatrix and SUNLinSol, SetJacFn): anything the binding changes on the way, a
 * rounding included, shows as a difference in the state or the counters.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_types.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#define IJ(A, i, j) SM_ELEMENT_D(A, i, j)

/* Each expression is written in the order of operations of problems/testset.py, so that both sides round
 * alike and agree to the last bit; y**2 there is libm's pow (NumPy calls it), so pow here, built with
 * -fno-builtin so that the compiler does not fold it to y*y. */

/* ---- E5 (e5.f) ---- */
static const sunrealtype E5_A = 7.89e-10, E5_B = 1.1e7, E5_CM = 1.13e9, E5_C = 1.13e3;

static int e5_rhs(sunrealtype t, N_Vector yv, N_Vector fv, void *data) {
  (void)t; (void)data;
  sunrealtype *y = N_VGetArrayPointer(yv), *f = N_VGetArrayPointer(fv);
  sunrealtype prod1 = E5_A * y[0], prod2 = E5_B * y[0] * y[2], prod3 = E5_CM * y[1] * y[2], prod4 = E5_C * y[3];
  sunrealtype f2 = prod1 - prod3, f4 = prod2 - prod4;
  f[0] = -prod1 - prod2;
  f[1] = f2;
  f[2] = f2 - f4;
  f[3] = f4;
  return 0;
}

static int e5_jac(sunrealtype t, N_Vector yv, N_Vector fy, SUNMatrix J, void *data, N_Vector t1, N_Vector t2,
                  N_Vector t3) {
  (void)t; (void)fy; (void)data; (void)t1; (void)t2; (void)t3;
  sunrealtype *y = N_VGetArrayPointer(yv);
  SUNMatZero(J);
  IJ(J, 0, 0) = -E5_A - E5_B * y[2];
  IJ(J, 0, 2) = -E5_B * y[0];
  IJ(J, 1, 0) = E5_A;
  IJ(J, 1, 1) = -E5_CM * y[2];
  IJ(J, 1, 2) = -E5_CM * y[1];
  IJ(J, 2, 0) = E5_A - E5_B * y[2];
  IJ(J, 2, 1) = -E5_CM * y[2];
  IJ(J, 2, 2) = -E5_B * y[0] - E5_CM * y[1];
  IJ(J, 2, 3) = E5_C;
  IJ(J, 3, 0) = E5_B * y[2];
  IJ(J, 3, 2) = E5_B * y[0];
  IJ(J, 3, 3) = -E5_C;
  return 0;
}

/* ---- ROBER (rober.f) ---- */
static const sunrealtype RK1 = 0.04, RK2 = 3.0e7, RK3 = 1.0e4;

static int rober_rhs(sunrealtype t, N_Vector yv, N_Vector fv, void *data) {
  (void)t; (void)data;
  sunrealtype *y = N_VGetArrayPointer(yv), *f = N_VGetArrayPointer(fv);
  f[0] = -RK1 * y[0] + RK3 * y[1] * y[2];
  f[1] = RK1 * y[0] - RK3 * y[1] * y[2] - RK2 * pow(y[1], 2.0);
  f[2] = RK2 * pow(y[1], 2.0);
  return 0;
}

static int rober_jac(sunrealtype t, N_Vector yv, N_Vector fy, SUNMatrix J, void *data, N_Vector t1, N_Vector t2,
                     N_Vector t3) {
  (void)t; (void)fy; (void)data; (void)t1; (void)t2; (void)t3;
  sunrealtype *y = N_VGetArrayPointer(yv);
  SUNMatZero(J);
  IJ(J, 0, 0) = -RK1;
  IJ(J, 0, 1) = RK3 * y[2];
  IJ(J, 0, 2) = RK3 * y[1];
  IJ(J, 1, 0) = RK1;
  IJ(J, 1, 1) = -RK3 * y[2] - 2.0 * RK2 * y[1];
  IJ(J, 1, 2) = -RK3 * y[1];
  IJ(J, 2, 1) = 2.0 * RK2 * y[1];
  return 0;
}

/* ---- OREGO (orego.f) ---- */
static const sunrealtype OS = 77.27, OW = 0.161, OQ = 8.375e-6;

static int orego_rhs(sunrealtype t, N_Vector yv, N_Vector fv, void *data) {
  (void)t; (void)data;
  sunrealtype *y = N_VGetArrayPointer(yv), *f = N_VGetArrayPointer(fv);
  f[0] = OS * (y[1] + y[0] * (1.0 - OQ * y[0] - y[1]));
  f[1] = (y[2] - (1.0 + y[0]) * y[1]) / OS;
  f[2] = OW * (y[0] - y[2]);
  return 0;
}

static int orego_jac(sunrealtype t, N_Vector yv, N_Vector fy, SUNMatrix J, void *data, N_Vector t1, N_Vector t2,
                     N_Vector t3) {
  (void)t; (void)fy; (void)data; (void)t1; (void)t2; (void)t3;
  sunrealtype *y = N_VGetArrayPointer(yv);
  SUNMatZero(J);
  IJ(J, 0, 0) = OS * (1.0 - 2.0 * OQ * y[0] - y[1]);
  IJ(J, 0, 1) = OS * (1.0 - y[0]);
  IJ(J, 1, 0) = -y[1] / OS;
  IJ(J, 1, 1) = -(1.0 + y[0]) / OS;
  IJ(J, 1, 2) = 1.0 / OS;
  IJ(J, 2, 0) = OW;
  IJ(J, 2, 2) = -OW;
  return 0;
}

typedef struct {
  const char *name;
  int n;
  CVRhsFn rhs;
  CVLsJacFn jac;
  sunrealtype y0[4];
} problem_t;

static const problem_t PROBLEMS[] = {
    {"e5", 4, e5_rhs, e5_jac, {1.76e-3, 0.0, 0.0, 0.0}},
    {"rober", 3, rober_rhs, rober_jac, {1.0, 0.0, 0.0, 0.0}},
    {"orego", 3, orego_rhs, orego_jac, {1.0, 2.0, 3.0, 0.0}},
};

static void silent(int code, const char *module, const char *function, char *msg, void *data) {
  (void)code; (void)module; (void)function; (void)msg; (void)data;
}

static int fail(const char *what) {
  fprintf(stderr, "cvode_driver: %s\n", what);
  return 2;
}

int main(int argc, char **argv) {
  if (argc != 6) return fail("usage: cvode_driver PROBLEM RTOL ATOL USE_JAC MAX_STEPS < times");
  const problem_t *p = NULL;
  for (size_t k = 0; k < sizeof PROBLEMS / sizeof PROBLEMS[0]; k++)
    if (strcmp(argv[1], PROBLEMS[k].name) == 0) p = &PROBLEMS[k];
  if (p == NULL) return fail("unknown problem (e5, rober, orego)");
  sunrealtype rtol = strtod(argv[2], NULL);
  int use_jac = atoi(argv[4]);
  long max_steps = atol(argv[5]);

  static sunrealtype times[100000];
  int ntimes = 0;
  while (ntimes < 100000 && scanf("%lf", &times[ntimes]) == 1) ntimes++;
  if (ntimes < 2) return fail("give t0 and at least one output time on standard input");

  SUNContext ctx;
  if (SUNContext_Create(NULL, &ctx)) return fail("SUNContext_Create");
  N_Vector y = N_VNew_Serial(p->n, ctx);
  for (int i = 0; i < p->n; i++) NV_Ith_S(y, i) = p->y0[i];

  void *mem = CVodeCreate(CV_BDF, ctx);
  if (CVodeInit(mem, p->rhs, times[0], y)) return fail("CVodeInit");
  CVodeSetErrHandlerFn(mem, silent, NULL);

  N_Vector atol_v = NULL;
  if (strchr(argv[3], ',') == NULL) {
    if (CVodeSStolerances(mem, rtol, strtod(argv[3], NULL))) return fail("CVodeSStolerances");
  } else {
    atol_v = N_VNew_Serial(p->n, ctx);
    char *cursor = argv[3];
    for (int i = 0; i < p->n; i++) {
      NV_Ith_S(atol_v, i) = strtod(cursor, &cursor);
      if (*cursor == ',') cursor++;
    }
    if (CVodeSVtolerances(mem, rtol, atol_v)) return fail("CVodeSVtolerances");
  }
  CVodeSetMaxNumSteps(mem, max_steps);
  CVodeSetStabLimDet(mem, 0);
  SUNMatrix A = SUNDenseMatrix(p->n, p->n, ctx);
  SUNLinearSolver LS = SUNLinSol_Dense(y, A, ctx);
  if (CVodeSetLinearSolver(mem, LS, A)) return fail("CVodeSetLinearSolver");
  if (use_jac && CVodeSetJacFn(mem, p->jac)) return fail("CVodeSetJacFn");

  int flag = 0;
  for (int k = 1; k < ntimes; k++) {
    sunrealtype t_out;
    flag = CVode(mem, times[k], y, &t_out, CV_NORMAL);
    if (flag < 0) break;
    printf("out %.17g", t_out);
    for (int i = 0; i < p->n; i++) printf(" %.17g", NV_Ith_S(y, i));
    printf("\n");
  }
  long nsteps, nfe, nlu, netf, nje, nfels;
  CVodeGetNumSteps(mem, &nsteps);
  CVodeGetNumRhsEvals(mem, &nfe);
  CVodeGetNumLinSolvSetups(mem, &nlu);
  CVodeGetNumErrTestFails(mem, &netf);
  CVodeGetNumJacEvals(mem, &nje);
  CVodeGetNumLinRhsEvals(mem, &nfels);
  printf("flag %d\nstats %ld %ld %ld %ld %ld %ld\n", flag, nsteps, nfe, nlu, netf, nje, nfels);

  CVodeFree(&mem);
  SUNLinSolFree(LS);
  SUNMatDestroy(A);
  N_VDestroy(y);
  if (atol_v) N_VDestroy(atol_v);
  SUNContext_Free(&ctx);
  return 0;
}
