#include "noise.h"

#include <cmath>
#include <random>

#include "errors.h"

namespace dilute {

namespace {
constexpr double kPoissonNormalFrom = 0x1p50;  // ~1.1e15 counts
}  // namespace

NoiseModel parse_noise(const std::string& spec) {
  auto colon = spec.find(':');
  std::string kind = spec.substr(0, colon);
  NoiseModel m;
  if (kind == "none" && colon == std::string::npos) return m;
  if (colon == std::string::npos || (kind != "gaussian" && kind != "poisson"))
    throw Error(kExitUsage, "--noise: expected gaussian:STD or poisson:GAIN, got \"" + spec + "\"");
  try {
    size_t used = 0;
    m.parameter = std::stod(spec.substr(colon + 1), &used);
    if (used != spec.size() - colon - 1) throw std::invalid_argument("trailing");
  } catch (const std::exception&) {
    throw Error(kExitUsage, "--noise: \"" + spec.substr(colon + 1) + "\" is not a number");
  }
  if (!(m.parameter > 0) || !std::isfinite(m.parameter))
    throw Error(kExitUsage, "--noise: the " + std::string(kind == "gaussian" ? "standard deviation" : "gain") +
                                " must be positive");
  m.kind = kind == "gaussian" ? NoiseModel::Kind::Gaussian : NoiseModel::Kind::Poisson;
  return m;
}

void add_noise(RgbImage& img, const NoiseModel& noise, uint64_t seed) {
  if (noise.kind == NoiseModel::Kind::None) return;
  for (int c = 0; c < 3; ++c) {
    for (int j = 0; j < img.height; ++j) {
      std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + uint64_t(c) * 1000003ull + uint64_t(j));
      float* row = img.channel[c].data() + size_t(j) * img.width;
      for (int i = 0; i < img.width; ++i) {
        if (!std::isfinite(row[i])) continue;  // a missing pixel stays missing (the fit's mask drops it)
        if (noise.kind == NoiseModel::Kind::Gaussian) {
          std::normal_distribution<double> n(0.0, noise.parameter);
          row[i] = float(row[i] + n(rng));
        } else {
          const double e = std::max(0.0, double(row[i])), mean = e * noise.parameter;
          if (mean > kPoissonNormalFrom) {
            // libstdc++'s Poisson never returns beyond long long (a bright HDR pixel at a high
            // gain hung the render); here the Poisson is normal to its skewness 1/sqrt(mean) <
            // 3e-8, below float32's rounding. Relative form: mean * gain cannot overflow.
            std::normal_distribution<double> n(0.0, 1.0);
            row[i] = float(e + std::sqrt(e / noise.parameter) * n(rng));
            continue;
          }
          std::poisson_distribution<long long> p(mean > 0 ? mean : 1e-300);
          row[i] = float(mean > 0 ? double(p(rng)) / noise.parameter : 0.0);
        }
      }
    }
  }
}

}  // namespace dilute
