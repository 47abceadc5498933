// The smooth penalty function of eq. (11) and the BFGS method that minimises it
// (the paper's section 4.2, second step).  The numba kernels _psi_grad and _bfgs
// of odt_cli/engine/fallback.py, same operations in the same order.
#include <cmath>

#include "fallback.hpp"

namespace odt {

namespace {

// Python's max(a, b, ...) and min(...) of floats, as numba lowers them (keep
// the accumulator unless the new value compares greater / smaller).
inline double py_max(double acc, double v) { return v > acc ? v : acc; }
inline double py_min(double acc, double v) { return v < acc ? v : acc; }

}  // namespace

// psi(y) = E(y) + (alpha / q) ln(1 + sum_j exp(q g_j(y)))            (eq. 11)
// with g_j of eq. (9) and E = -sum_j g_j (eq. 7/8): one pass over the star.
// The log-sum-exp is shifted by max(0, max_j q g_j) so no exp overflows; the
// 1 inside the logarithm is the implicit exp(0) term.
double psi_grad(double y0, double y1, double y2, const Star& s, double alpha, double q,
                double* grad, double* energy_out) {
  const index_t nt = s.nt;
  const double yy = y0 * y0 + y1 * y1 + y2 * y2;
  double energy = 0.0;
  double gmax = 0.0;
  for (index_t j = 0; j < nt; ++j) {
    const double n0 = s.nrm[3 * j], n1 = s.nrm[3 * j + 1], n2 = s.nrm[3 * j + 2];
    const double s0 = s.ssum[3 * j], s1 = s.ssum[3 * j + 1], s2 = s.ssum[3 * j + 2];
    const double v = n0 * y0 + n1 * y1 + n2 * y2 + s.cst[j];
    const double d = 3.0 * yy - 2.0 * (s0 * y0 + s1 * y1 + s2 * y2) + s.qsum[j];
    const double g = -0.25 * v * d;  // eq. (9)
    energy -= g;
    const double qg = q * g;
    s.gbuf[j] = qg;
    if (qg > gmax) gmax = qg;
    // grad g_j = -1/4 (d grad V + V grad d), grad d = 6 y - 2 S_j
    s.dgbuf[3 * j] = -0.25 * (n0 * d + v * (6.0 * y0 - 2.0 * s0));
    s.dgbuf[3 * j + 1] = -0.25 * (n1 * d + v * (6.0 * y1 - 2.0 * s1));
    s.dgbuf[3 * j + 2] = -0.25 * (n2 * d + v * (6.0 * y2 - 2.0 * s2));
  }
  double denom = std::exp(-gmax);
  for (index_t j = 0; j < nt; ++j) {
    const double w = std::exp(s.gbuf[j] - gmax);
    s.gbuf[j] = w;
    denom += w;
  }
  const double lse = gmax + std::log(denom);
  const double scale = alpha / denom;
  double gr0 = 0.0, gr1 = 0.0, gr2 = 0.0;
  for (index_t j = 0; j < nt; ++j) {
    const double c = scale * s.gbuf[j] - 1.0;  // d psi / d g_j
    gr0 += c * s.dgbuf[3 * j];
    gr1 += c * s.dgbuf[3 * j + 1];
    gr2 += c * s.dgbuf[3 * j + 2];
  }
  grad[0] = gr0;
  grad[1] = gr1;
  grad[2] = gr2;
  *energy_out = energy;
  return energy + alpha / q * lse;
}

// BFGS on psi (eq. 11) with the inverse-Hessian update, Armijo backtracking with
// safeguarded quadratic interpolation, and a restart from h0^-1 I whenever the
// direction stops descending.
double bfgs(double* y, double h0, index_t maxit, const Star& s, double alpha, double q) {
  double g[3], gn[3], p[3], hy[3];
  double hinv[3][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
  double unused;
  const double inv_h0 = 1.0 / h0;
  for (int a = 0; a < 3; ++a) hinv[a][a] = inv_h0;
  double f = psi_grad(y[0], y[1], y[2], s, alpha, q, g, &unused);
  const double gtol = 1e-10 * h0;
  for (index_t it = 0; it < maxit; ++it) {
    if (py_max(py_max(std::fabs(g[0]), std::fabs(g[1])), std::fabs(g[2])) <= gtol) {
      break;
    }
    for (int a = 0; a < 3; ++a) {
      p[a] = -(hinv[a][0] * g[0] + hinv[a][1] * g[1] + hinv[a][2] * g[2]);
    }
    double slope = p[0] * g[0] + p[1] * g[1] + p[2] * g[2];
    if (!(slope < 0.0)) {  // lost descent: restart from the scaled identity
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) hinv[a][b] = 0.0;
        hinv[a][a] = inv_h0;
        p[a] = -inv_h0 * g[a];
      }
      slope = -inv_h0 * (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    }
    // Armijo backtracking with safeguarded quadratic interpolation.
    double t = 1.0;
    bool accepted = false;
    double fn = f;
    for (int ls = 0; ls < 40; ++ls) {
      fn = psi_grad(y[0] + t * p[0], y[1] + t * p[1], y[2] + t * p[2], s, alpha, q, gn,
                    &unused);
      if (fn <= f + 1e-4 * t * slope) {
        accepted = true;
        break;
      }
      if (std::isfinite(fn)) {
        const double tq = -slope * t * t / (2.0 * (fn - f - slope * t));
        t = py_min(py_max(tq, 0.1 * t), 0.5 * t);
      } else {
        t *= 0.1;
      }
    }
    if (!accepted) break;
    const double sv[3] = {t * p[0], t * p[1], t * p[2]};
    y[0] += sv[0];
    y[1] += sv[1];
    y[2] += sv[2];
    const double y0 = gn[0] - g[0], y1 = gn[1] - g[1], y2 = gn[2] - g[2];
    g[0] = gn[0];
    g[1] = gn[1];
    g[2] = gn[2];
    const double fold = f;
    f = fn;
    const double snorm =
        py_max(py_max(std::fabs(sv[0]), std::fabs(sv[1])), std::fabs(sv[2]));
    const double sy = sv[0] * y0 + sv[1] * y1 + sv[2] * y2;
    if (sy > 1e-12 * std::sqrt((sv[0] * sv[0] + sv[1] * sv[1] + sv[2] * sv[2]) *
                               (y0 * y0 + y1 * y1 + y2 * y2))) {
      // H <- (I - r s y^T) H (I - r y s^T) + r s s^T, written with Hy.
      const double rho = 1.0 / sy;
      for (int a = 0; a < 3; ++a) hy[a] = hinv[a][0] * y0 + hinv[a][1] * y1 + hinv[a][2] * y2;
      const double yhy = y0 * hy[0] + y1 * hy[1] + y2 * hy[2];
      for (int a = 0; a < 3; ++a) {
        for (int b = 0; b < 3; ++b) {
          hinv[a][b] += rho * rho * yhy * sv[a] * sv[b] + rho * sv[a] * sv[b] -
                        rho * (hy[a] * sv[b] + sv[a] * hy[b]);
        }
      }
    }
    if (snorm < 1e-13 || fold - f <= 1e-15 * std::fabs(f)) break;
  }
  return f;
}

}  // namespace odt
