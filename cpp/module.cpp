#include "bindings.hpp"

PYBIND11_MODULE(_core, m) {
  m.doc() = "mojito's C++ core: LiDAR tokenisation, point-cloud I/O, NAVSIM scoring and the checks of mojito.safe_pickle";
  mojito::bind::lidar(m);
  mojito::bind::pickle(m);
  mojito::bind::scoring(m);
}
