/* Plain C RK4 on the reduced equations (2.9) of MODEL.md: the speed baseline of bench_engine.py.
 *
 * Same equations as gear_dynamics/_kernels.py, no switch location (the flank region is read from
 * lambda at every stage, as a straightforward implementation would). Compiled with -O3 at
 * benchmark time. Usage:
 *   rk4_baseline OMEGA_H STEPS_PER_PERIOD PERIODS P0 ... P24 KH1_AMP KH1_PH KH2_AMP KH2_PH FE FE_PH
 *                Y0 ... Y13
 * Prints: seconds per mesh period, the 14 final states, then the minimum and maximum of lambda
 * over the run (refined between grid points on the step's cubic Hermite, as the engine does).
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

enum { NP = 25 };
static double P[NP], KH1A, KH1P, KH2A, KH2P, FEA, FEP;

static void rhs(double phase, double omega, const double *y, double *dy) {
  const double b = P[20], lam = y[6], lamd = y[13];
  double load = 0.0;
  if (lam > b) load = (P[22] + KH1A * cos(phase + KH1P)) * (lam - b);
  else if (lam < -b) load = (P[23] + KH2A * cos(phase + KH2P)) * (lam + b);
  const double fe = FEA * omega * omega * cos(phase + FEP);
  const double a1 = P[17], a2 = P[18], a3 = P[19];
  const double m1 = 2.0 * P[12] * lamd + P[14] * load;
  const double m2 = 2.0 * P[13] * lamd + P[15] * load;
  for (int i = 0; i < 7; ++i) dy[i] = y[7 + i];
  for (int i = 0; i < 6; ++i) dy[7 + i] = -2.0 * P[i] * y[7 + i] - P[6 + i] * y[i];
  dy[7] += a1 * m1; dy[8] -= a2 * m1; dy[9] -= a3 * m1;
  dy[10] -= a1 * m2; dy[11] += a2 * m2; dy[12] += a3 * m2;
  dy[13] = a3 * P[21] + fe - 2.0 * a3 * a3 * P[16] * lamd - a3 * a3 * load
           - (a1 * dy[7] - a2 * dy[8] - a3 * dy[9] - a1 * dy[10] + a2 * dy[11] + a3 * dy[12]);
}

/* The interior extreme of the cubic Hermite of lambda over a step where its rate changes sign. */
static double hermite_extremum(double l0, double m0, double l1, double m1, double h) {
  const double a = 6.0 * (l0 - l1) + 3.0 * h * (m0 + m1);
  const double bb = -6.0 * (l0 - l1) - h * (4.0 * m0 + 2.0 * m1);
  const double c = h * m0;
  double theta = -1.0;
  if (fabs(a) < 1e-300) {
    if (bb != 0.0) theta = -c / bb;
  } else {
    const double disc = bb * bb - 4.0 * a * c;
    if (disc >= 0.0) {
      const double q = -0.5 * (bb + copysign(sqrt(disc), bb));
      const double r1 = q / a, r2 = q != 0.0 ? c / q : -1.0;
      theta = (r1 >= 0.0 && r1 <= 1.0) ? r1 : r2;
    }
  }
  if (!(theta >= 0.0 && theta <= 1.0)) return fabs(m0) < fabs(m1) ? l0 : l1;
  const double t2 = theta * theta, t3 = t2 * theta;
  return (2 * t3 - 3 * t2 + 1) * l0 + (t3 - 2 * t2 + theta) * h * m0 +
         (-2 * t3 + 3 * t2) * l1 + (t3 - t2) * h * m1;
}

int main(int argc, char **argv) {
  if (argc != 4 + NP + 6 + 14) { fprintf(stderr, "bad arguments\n"); return 2; }
  const double omega = atof(argv[1]);
  const long n = atol(argv[2]), periods = atol(argv[3]);
  for (int i = 0; i < NP; ++i) P[i] = atof(argv[4 + i]);
  KH1A = atof(argv[4 + NP]); KH1P = atof(argv[5 + NP]);
  KH2A = atof(argv[6 + NP]); KH2P = atof(argv[7 + NP]);
  FEA = atof(argv[8 + NP]); FEP = atof(argv[9 + NP]);
  double y[14], k1[14], k2[14], k3[14], k4[14], t[14];
  for (int i = 0; i < 14; ++i) y[i] = atof(argv[10 + NP + i]);
  const double h = 2.0 * M_PI / (omega * n), hh = 0.5 * h;
  double phase = 0.0, lo = y[6], hi = y[6];
  struct timespec a, c;
  clock_gettime(CLOCK_MONOTONIC, &a);
  for (long s = 0; s < n * periods; ++s) {
    rhs(phase, omega, y, k1);
    for (int i = 0; i < 14; ++i) t[i] = y[i] + hh * k1[i];
    rhs(phase + omega * hh, omega, t, k2);
    for (int i = 0; i < 14; ++i) t[i] = y[i] + hh * k2[i];
    rhs(phase + omega * hh, omega, t, k3);
    for (int i = 0; i < 14; ++i) t[i] = y[i] + h * k3[i];
    rhs(phase + omega * h, omega, t, k4);
    const double l0 = y[6], m0 = y[13];
    for (int i = 0; i < 14; ++i) y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    phase += omega * h;
    double e = y[6];
    if (m0 * y[13] <= 0.0) e = hermite_extremum(l0, m0, y[6], y[13], h);
    if (y[6] < lo) lo = y[6];
    if (y[6] > hi) hi = y[6];
    if (e < lo) lo = e;
    if (e > hi) hi = e;
  }
  clock_gettime(CLOCK_MONOTONIC, &c);
  printf("%.9e\n", ((c.tv_sec - a.tv_sec) + 1e-9 * (c.tv_nsec - a.tv_nsec)) / periods);
  for (int i = 0; i < 14; ++i) printf("%.17g\n", y[i]);
  printf("%.17g\n%.17g\n", lo, hi);
  return 0;
}
