// The paper's constrained fallback (section 4, eqs. 8-11): a vertex whose
// formula-(5) update is illegal moves to the minimiser of its local ODT energy
// subject to positive star volumes, found by chaos search + BFGS on the
// aggregate penalty function (odt_cli/engine/fallback.py explains the method and
// the normalisation; these kernels are its numba kernels, same operations in the
// same order, so the results agree bit for bit).
#pragma once

#include "arrays.hpp"

namespace odt {

// One star in normalised coordinates y = (x - c) / L, star tet j has
//   V_j(y) = nrm_j . y + cst_j                    (signed volume, affine in y)
//   d_j(y) = 3 |y|^2 - 2 ssum_j . y + qsum_j      (sum_k ||y - y_k||^2, eq. 7)
//   g_j(y) = -1/4 V_j(y) d_j(y)                   (the constraint of eq. 9)
// so E = -sum_j g_j (eq. 7/8).  gbuf (nt) and dgbuf (nt x 3) are scratch.
struct Star {
  const double* nrm = nullptr;   // (nt, 3)
  const double* cst = nullptr;   // (nt,)
  const double* ssum = nullptr;  // (nt, 3)
  const double* qsum = nullptr;  // (nt,)
  index_t nt = 0;
  double* gbuf = nullptr;   // (nt,)
  double* dgbuf = nullptr;  // (nt, 3)
};

// Settings of solve_fallback (the keyword arguments of fallback.solve_fallback).
struct FallbackOptions {
  index_t chaos_iters = 40;
  index_t bfgs_iters = 30;
  double alpha = -1.0;  // eq. (11)'s alpha for every vertex; <= 0: alpha_per_tet * nt
  double alpha_per_tet = 10.0;
  double q = 100.0;  // eq. (11)'s q relative to the star's g_ref
  double vol_eps = 1e-6;
  bool require_decrease = true;
};

// psi(y) of eq. (11) (returned) and E(y) of eq. (7) (in *energy), grad psi in grad.
double psi_grad(double y0, double y1, double y2, const Star& s, double alpha, double q,
                double* grad, double* energy);

// BFGS on psi from y (overwritten with the result); returns psi there.  h0 is
// the scale of the initial Hessian h0 * I (the exact one of E: 5/2 |Omega|).
double bfgs(double* y, double h0, index_t maxit, const Star& s, double alpha, double q);

// Solve every vertex vidx[i] independently (all other points fixed) and write
// row i of the outputs.  z0 holds the logistic seeds, (p, nstarts, 3).  Rows are
// split over `threads` threads; the results do not depend on the count.
void solve_fallback(Points points, Tets tets, Vec<const index_t> indptr,
                    Vec<const index_t> indices, Vec<const index_t> vidx,
                    Vec<const double> z0, index_t nstarts, const FallbackOptions& opt,
                    int threads, Points out_pos, Vec<bool> out_ok,
                    Vec<double> out_e0, Vec<double> out_e1);

}  // namespace odt
