// Numbers in error messages: short and exact enough to recognise (std::to_string prints 1e38 as 39 digits).
#pragma once

#include <cstdio>
#include <string>

namespace mojito {

/// `v` as printf's %.9g: 1e+38, -3.5, 0.1, inf, nan.
inline std::string format_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace mojito
