// Benchmark peer: CGAL's tetrahedral isotropic remeshing (CGAL >= 5.1, e.g.
// Debian's libcgal-dev 5.5) of a Medit mesh, its boundary and interface
// triangles given and not remeshed.  benchmarks/peers.py compiles and runs it.
// usage: cgal_remesh IN.mesh OUT.mesh TARGET_EDGE_LENGTH ITERATIONS
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Tetrahedral_remeshing/Remeshing_triangulation_3.h>
#include <CGAL/tetrahedral_remeshing.h>
#include <CGAL/IO/File_medit.h>
#include <fstream>
#include <iostream>
#include <cstdlib>
#include <iomanip>

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Remeshing_triangulation = CGAL::Tetrahedral_remeshing::Remeshing_triangulation_3<K>;

int main(int argc, char** argv) {
  if (argc != 5) {
    std::cerr << "usage: cgal_remesh IN.mesh OUT.mesh TARGET_EDGE_LENGTH ITERATIONS\n";
    return 2;
  }
  Remeshing_triangulation tr;
  std::ifstream in(argv[1]);
  if (!in || !CGAL::IO::read_MEDIT(in, tr)) {
    std::cerr << "cannot read " << argv[1] << "\n";
    return 1;
  }
  const double target = std::atof(argv[3]);
  const int iterations = std::atoi(argv[4]);
  CGAL::tetrahedral_isotropic_remeshing(
      tr, target,
      CGAL::parameters::number_of_iterations(iterations).remesh_boundaries(false));
  std::ofstream out(argv[2]);
  out.precision(17);
  CGAL::IO::write_MEDIT(out, tr);
  return out ? 0 : 1;
}
