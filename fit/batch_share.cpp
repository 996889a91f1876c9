#include "batch_share.h"

#include <Eigen/Dense>

#include <algorithm>

namespace dilute::fit {

double top_batch_share(const Eigen::Matrix3d& H, const std::vector<Eigen::Vector3d>& shifts) {
  if (shifts.size() < 4) return 0;
  const Eigen::Matrix3d Hi = H.inverse();
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& x : shifts) mean += Hi * x / double(shifts.size());
  double top = 0;
  for (int j = 0; j < 3; ++j) {
    double sum = 0, most = 0;
    for (const auto& x : shifts) {
      const double d = (Hi * x - mean)(j);
      sum += d * d, most = std::max(most, d * d);
    }
    if (sum > 0) top = std::max(top, most / sum);
  }
  return top;
}

}  // namespace dilute::fit
