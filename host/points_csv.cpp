#include "points_csv.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

#include "errors.h"

namespace dilute {

namespace {
std::string trim(std::string s) {
  while (!s.empty() && (s.back() == '\r' || s.back() == ' ' || s.back() == '\t')) s.pop_back();
  size_t i = 0;
  while (i < s.size() && (s[i] == ' ' || s[i] == '\t')) ++i;
  return s.substr(i);
}
}  // namespace

std::vector<std::array<double, 2>> read_points_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw InputError(path + ": cannot open the points file");
  std::string line;
  int lineno = 0;
  std::vector<std::array<double, 2>> pts;
  bool header = false;
  while (std::getline(in, line)) {
    ++lineno;
    line = trim(line);
    if (line.empty() || line[0] == '#') continue;
    if (!header) {
      std::string h;
      for (char ch : line) if (ch != ' ') h += ch;
      if (h != "x_mm,y_mm") throw InputError(path + ":" + std::to_string(lineno) + ": header must be x_mm,y_mm");
      header = true;
      continue;
    }
    std::array<double, 2> p{};
    std::stringstream ss(line);
    std::string field;
    for (int k = 0; k < 2; ++k) {
      if (!std::getline(ss, field, ',')) throw InputError(path + ":" + std::to_string(lineno) + ": expected two numbers");
      try {
        size_t used = 0;
        field = trim(field);
        p[k] = std::stod(field, &used);
        if (used != field.size()) throw std::invalid_argument("trailing");
      } catch (const std::exception&) {
        throw InputError(path + ":" + std::to_string(lineno) + ": \"" + field + "\" is not a number");
      }
      if (!std::isfinite(p[k])) throw InputError(path + ":" + std::to_string(lineno) + ": coordinates must be finite");
    }
    if (std::getline(ss, field, ',')) throw InputError(path + ":" + std::to_string(lineno) + ": expected two numbers");
    pts.push_back(p);
    if (pts.size() > 50000000) throw InputError(path + ": more than 5e7 points");
  }
  if (!header) throw InputError(path + ": empty (needs the header x_mm,y_mm)");
  if (pts.empty()) throw InputError(path + ": no points after the header");
  return pts;
}

std::string format_radiance_csv(const std::vector<std::array<double, 2>>& pts, const std::vector<Rgb>& v) {
  std::string out = "x_mm,y_mm,R,G,B\n";
  char buf[160];
  for (size_t i = 0; i < pts.size(); ++i) {
    std::snprintf(buf, sizeof buf, "%.17g,%.17g,%.17g,%.17g,%.17g\n", pts[i][0], pts[i][1], v[i][0], v[i][1], v[i][2]);
    out += buf;
  }
  return out;
}

}  // namespace dilute
