// The batch of the constrained fallback (paper section 4): per vertex, the star
// in normalised coordinates, the chaos search for starting points (section 4.2,
// first step), BFGS on eq. (11) from each (bfgs.cpp), and the choice of the best
// strictly feasible point.  The numba kernels _energy_if_feasible, _min_volume,
// _solve_one and _solve_batch_* of odt_cli/engine/fallback.py, same operations
// in the same order.
#include <cmath>
#include <limits>
#include <vector>

#include "fallback.hpp"
#include "parallel.hpp"

namespace odt {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr int kMaxRounds = 3;  // alpha, 10 alpha, 100 alpha

// For local vertex a of a positively oriented tet (p0, p1, p2, p3), the other
// three vertices (b, c, d) in an order with det(b - x, c - x, d - x) = 6 V(x).
constexpr int kOpp[4][3] = {{1, 2, 3}, {0, 3, 2}, {3, 0, 1}, {2, 1, 0}};

inline double py_min(double acc, double v) { return v < acc ? v : acc; }
inline double py_max(double acc, double v) { return v > acc ? v : acc; }

// E(y) of eq. (7/8), or +inf if the constraint of eq. (8) (V_j > veps) fails
// for some star tet: the objective of the chaos search.
inline double energy_if_feasible(double y0, double y1, double y2, const Star& s,
                                 double veps) {
  for (index_t j = 0; j < s.nt; ++j) {
    const double* n = s.nrm + 3 * j;
    if (n[0] * y0 + n[1] * y1 + n[2] * y2 + s.cst[j] <= veps) return kInf;
  }
  const double yy = y0 * y0 + y1 * y1 + y2 * y2;
  double energy = 0.0;
  for (index_t j = 0; j < s.nt; ++j) {
    const double* n = s.nrm + 3 * j;
    const double* sm = s.ssum + 3 * j;
    const double v = n[0] * y0 + n[1] * y1 + n[2] * y2 + s.cst[j];
    const double d = 3.0 * yy - 2.0 * (sm[0] * y0 + sm[1] * y1 + sm[2] * y2) + s.qsum[j];
    energy += 0.25 * v * d;
  }
  return energy;
}

// The smallest star volume V_j(y).
inline double min_volume(const double* y, const Star& s) {
  double vmin = kInf;
  for (index_t j = 0; j < s.nt; ++j) {
    const double* n = s.nrm + 3 * j;
    const double v = n[0] * y[0] + n[1] * y[1] + n[2] * y[2] + s.cst[j];
    if (v < vmin) vmin = v;
  }
  return vmin;
}

inline double energy_at(const double* y, const Star& s, double alpha, double q,
                        double* psi) {
  double grad[3], energy;
  *psi = psi_grad(y[0], y[1], y[2], s, alpha, q, grad, &energy);
  return energy;
}

// Solve vertex vidx[iv]; write row iv of the outputs.
void solve_one(index_t iv, Points points, Tets tets, Vec<const index_t> indptr,
               Vec<const index_t> indices, Vec<const index_t> vidx,
               Vec<const double> z0, index_t nstarts, const FallbackOptions& opt,
               Points out_pos, Vec<bool> out_ok, Vec<double> out_e0,
               Vec<double> out_e1) {
  const index_t v = vidx[iv];
  const double* x_old = points[v];
  double* pos = out_pos[iv];
  pos[0] = x_old[0];
  pos[1] = x_old[1];
  pos[2] = x_old[2];
  out_ok[iv] = false;
  out_e0[iv] = std::numeric_limits<double>::quiet_NaN();
  out_e1[iv] = std::numeric_limits<double>::quiet_NaN();
  const index_t lo = indptr[v];
  const index_t nt = indptr[v + 1] - lo;
  if (lo < 0 || lo + nt > indices.n) return;  // inconsistent CSR data: NaN energies
  if (nt <= 0) {  // empty star: E is an empty sum; nothing to optimise
    out_e0[iv] = 0.0;
    out_e1[iv] = 0.0;
    return;
  }
  const double dnt = static_cast<double>(nt);
  // ---- star setup: link triangles (the faces opposite x_i) in original coordinates
  std::vector<double> tri(static_cast<std::size_t>(9 * nt));
  double c0 = 0.0, c1 = 0.0, c2 = 0.0;
  for (index_t j = 0; j < nt; ++j) {
    const index_t t = indices[lo + j];
    if (t < 0 || t >= tets.n) return;
    int a = -1;
    for (int k = 0; k < 4; ++k) {
      const index_t w = tets[t][k];
      if (w == v) a = k;
      if (w < 0 || w >= points.n) {
        a = -2;
        break;
      }
    }
    if (a < 0) return;  // the listed tet lacks the vertex or has a bad index
    for (int r = 0; r < 3; ++r) {
      const double* pw = points[tets[t][kOpp[a][r]]];
      for (int d = 0; d < 3; ++d) tri[9 * j + 3 * r + d] = pw[d];
      c0 += pw[0];
      c1 += pw[1];
      c2 += pw[2];
    }
  }
  c0 /= 3.0 * dnt;
  c1 /= 3.0 * dnt;
  c2 /= 3.0 * dnt;
  double elen = 0.0;
  for (index_t j = 0; j < nt; ++j) {
    for (int r = 0; r < 3; ++r) {
      const double* p = &tri[9 * j + 3 * r];
      const double* p2 = &tri[9 * j + 3 * ((r + 1) % 3)];
      const double dx = p[0] - p2[0], dy = p[1] - p2[1], dz = p[2] - p2[2];
      elen += std::sqrt(dx * dx + dy * dy + dz * dz);
    }
  }
  const double L = elen / (3.0 * dnt);
  if (!(L > 0.0 && std::isfinite(L))) return;
  const double inv_l = 1.0 / L;
  // ---- per-tet affine data in normalised coordinates (Star, eqs. 7 and 9)
  std::vector<double> buf(static_cast<std::size_t>(12 * nt));
  Star s;
  s.nt = nt;
  double* nrm = buf.data();
  double* cst = nrm + 3 * nt;
  double* ssum = cst + nt;
  double* qsum = ssum + 3 * nt;
  s.nrm = nrm;
  s.cst = cst;
  s.ssum = ssum;
  s.qsum = qsum;
  s.gbuf = qsum + nt;
  s.dgbuf = s.gbuf + nt;
  double bmin[3] = {kInf, kInf, kInf}, bmax[3] = {-kInf, -kInf, -kInf};
  double omega = 0.0;
  for (index_t j = 0; j < nt; ++j) {
    const double* tj = &tri[9 * j];
    const double b0 = (tj[0] - c0) * inv_l, b1 = (tj[1] - c1) * inv_l,
                 b2 = (tj[2] - c2) * inv_l;
    const double u0 = (tj[3] - c0) * inv_l, u1 = (tj[4] - c1) * inv_l,
                 u2 = (tj[5] - c2) * inv_l;
    const double w0 = (tj[6] - c0) * inv_l, w1 = (tj[7] - c1) * inv_l,
                 w2 = (tj[8] - c2) * inv_l;
    const double e1x = u0 - b0, e1y = u1 - b1, e1z = u2 - b2;
    const double e2x = w0 - b0, e2y = w1 - b1, e2z = w2 - b2;
    // V(x) = -((c - b) x (d - b)) . (x - b) / 6
    const double nx = -(e1y * e2z - e1z * e2y) / 6.0;
    const double ny = -(e1z * e2x - e1x * e2z) / 6.0;
    const double nz = -(e1x * e2y - e1y * e2x) / 6.0;
    nrm[3 * j] = nx;
    nrm[3 * j + 1] = ny;
    nrm[3 * j + 2] = nz;
    cst[j] = -(nx * b0 + ny * b1 + nz * b2);
    ssum[3 * j] = b0 + u0 + w0;
    ssum[3 * j + 1] = b1 + u1 + w1;
    ssum[3 * j + 2] = b2 + u2 + w2;
    double qs = b0 * b0 + b1 * b1 + b2 * b2 + u0 * u0 + u1 * u1 + u2 * u2;
    qs += w0 * w0 + w1 * w1 + w2 * w2;
    bmin[0] = py_min(py_min(py_min(bmin[0], b0), u0), w0);
    bmin[1] = py_min(py_min(py_min(bmin[1], b1), u1), w1);
    bmin[2] = py_min(py_min(py_min(bmin[2], b2), u2), w2);
    bmax[0] = py_max(py_max(py_max(bmax[0], b0), u0), w0);
    bmax[1] = py_max(py_max(py_max(bmax[1], b1), u1), w1);
    bmax[2] = py_max(py_max(py_max(bmax[2], b2), u2), w2);
    qsum[j] = qs;
    omega += cst[j];  // sum_j V_j(x) at x = 0 (constant for closed links)
  }
  const double l5 = L * L * L * L * L;
  const double yold[3] = {(x_old[0] - c0) * inv_l, (x_old[1] - c1) * inv_l,
                          (x_old[2] - c2) * inv_l};
  double psi;
  const double e_old = energy_at(yold, s, 0.0, 1.0, &psi);
  out_e0[iv] = e_old * l5;
  out_e1[iv] = e_old * l5;
  if (!(omega > 0.0)) return;  // not a valid closed star: leave the vertex alone
  const double h0 = 2.5 * omega;  // exact Hessian of E: 5/2 |Omega| I
  // q is relative to g_ref = 3/4 * (mean star tet volume) * L^2, the size of
  // |g_j| for a tet of average volume whose vertices are ~L from x.
  const double qeff = opt.q / (0.75 * omega / dnt);
  const double alpha0 = opt.alpha > 0.0 ? opt.alpha : opt.alpha_per_tet * dnt;

  // ---- starts: chaos search, one logistic sequence z <- 4 z (1 - z) per start
  // and axis mapped into the star's bounding box; the best feasible sample by E
  // of each sequence is a start, and x_i is one more
  std::vector<double> starts(static_cast<std::size_t>(3 * (nstarts + 1)));
  index_t nst = 0;
  for (index_t st = 0; st < nstarts; ++st) {
    const double* zs = &z0[3 * (iv * nstarts + st)];
    double z_0 = zs[0], z_1 = zs[1], z_2 = zs[2];
    double best = kInf, bx0 = 0.0, bx1 = 0.0, bx2 = 0.0;
    for (index_t k = 0; k < opt.chaos_iters; ++k) {
      z_0 = 4.0 * z_0 * (1.0 - z_0);
      z_1 = 4.0 * z_1 * (1.0 - z_1);
      z_2 = 4.0 * z_2 * (1.0 - z_2);
      const double px = bmin[0] + z_0 * (bmax[0] - bmin[0]);
      const double py = bmin[1] + z_1 * (bmax[1] - bmin[1]);
      const double pz = bmin[2] + z_2 * (bmax[2] - bmin[2]);
      const double e = energy_if_feasible(px, py, pz, s, opt.vol_eps);
      if (e < best) {
        best = e;
        bx0 = px;
        bx1 = py;
        bx2 = pz;
      }
    }
    if (best < kInf) {
      starts[3 * nst] = bx0;
      starts[3 * nst + 1] = bx1;
      starts[3 * nst + 2] = bx2;
      ++nst;
    }
  }
  if (min_volume(yold, s) > opt.vol_eps) {
    starts[3 * nst] = yold[0];
    starts[3 * nst + 1] = yold[1];
    starts[3 * nst + 2] = yold[2];
    ++nst;
  }
  if (nst == 0) return;

  // ---- BFGS on psi (eq. 11) from every start; the best strictly feasible psi
  // wins.  If no refined point is feasible, alpha is below the exact-penalty
  // threshold alpha_0 of the paper: retry with 10 alpha (at most twice).
  const double e_cap = opt.require_decrease ? e_old + 1e-12 * std::fabs(e_old) : kInf;
  double ybest[3] = {0.0, 0.0, 0.0};
  double ytry[3];
  bool found = false;
  double alpha = alpha0;
  for (int round = 0; round < kMaxRounds; ++round) {
    double fbest = kInf;
    bool any_feasible = false;
    for (index_t st = 0; st < nst; ++st) {
      ytry[0] = starts[3 * st];
      ytry[1] = starts[3 * st + 1];
      ytry[2] = starts[3 * st + 2];
      const double f = bfgs(ytry, h0, opt.bfgs_iters, s, alpha, qeff);
      if (min_volume(ytry, s) > opt.vol_eps) {
        any_feasible = true;
        if (f < fbest) {
          const double e = energy_at(ytry, s, alpha, qeff, &psi);
          if (e <= e_cap) {
            fbest = f;
            ybest[0] = ytry[0];
            ybest[1] = ytry[1];
            ybest[2] = ytry[2];
            found = true;
          }
        }
      }
    }
    if (found || any_feasible) break;
    alpha *= 10.0;
  }
  if (!found) {  // the best start (every start is strictly feasible)
    double fbest = kInf;
    for (index_t st = 0; st < nst; ++st) {
      const double* y = &starts[3 * st];
      const double e = energy_at(y, s, alpha0, qeff, &psi);
      if (psi < fbest && e <= e_cap) {
        fbest = psi;
        ybest[0] = y[0];
        ybest[1] = y[1];
        ybest[2] = y[2];
        found = true;
      }
    }
  }
  if (!found) return;
  if (ybest[0] == yold[0] && ybest[1] == yold[1] && ybest[2] == yold[2]) {
    return;  // the old position won (compared before rounding back)
  }
  const double xn0 = c0 + L * ybest[0], xn1 = c1 + L * ybest[1],
               xn2 = c2 + L * ybest[2];
  if (xn0 == x_old[0] && xn1 == x_old[1] && xn2 == x_old[2]) return;
  const double e_new = energy_at(ybest, s, alpha0, qeff, &psi);
  pos[0] = xn0;
  pos[1] = xn1;
  pos[2] = xn2;
  out_ok[iv] = true;
  out_e1[iv] = e_new * l5;
}

}  // namespace

void solve_fallback(Points points, Tets tets, Vec<const index_t> indptr,
                    Vec<const index_t> indices, Vec<const index_t> vidx,
                    Vec<const double> z0, index_t nstarts, const FallbackOptions& opt,
                    int threads, Points out_pos, Vec<bool> out_ok,
                    Vec<double> out_e0, Vec<double> out_e1) {
  // Every vertex is solved with all other points fixed and writes only its own
  // row, so the rows are independent; one vertex is tens of microseconds of
  // work, so even a few rows per thread pay for its start.
  parallel_for(
      0, vidx.n, threads,
      [&](index_t iv) {
        solve_one(iv, points, tets, indptr, indices, vidx, z0, nstarts, opt, out_pos,
                  out_ok, out_e0, out_e1);
      },
      16);
}

}  // namespace odt
