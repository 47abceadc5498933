// Loops over "lanes" (a star's tets, a block of tets) that the compiler
// vectorises: the per-lane helpers of tet.hpp end in selects, not early
// returns, and the loops read plain coordinate arrays.
//
// Such a loop is compiled twice, for AVX2 and for the baseline x86-64, and the
// CPU's pick is made once at load time (GCC's target_clones).  Both do the same
// IEEE operations lane by lane (no FMA: the build has -ffp-contract=off; sqrt
// and division are correctly rounded in every width), so the same bits.
#pragma once

#include <cstddef>  // defines __GLIBC__ where the C library is glibc

// The clones are picked through an ifunc, which glibc provides (not musl):
// elsewhere each loop is compiled once, for the baseline.
#if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__) && \
    defined(__GLIBC__)
#define ODT_LANES __attribute__((target_clones("avx2", "default")))
#else
#define ODT_LANES
#endif
