// Declarations of the per-area binding functions that make up the module mojito._core.
// Bindings only convert and check arguments and release the GIL; the algorithms live in src/.
#pragma once

#include <pybind11/pybind11.h>

namespace mojito::bind {
void lidar(pybind11::module_& m);
void pickle(pybind11::module_& m);
void scoring(pybind11::module_& m);
}  // namespace mojito::bind
