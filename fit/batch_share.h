#pragma once
// How much one Monte Carlo batch decides the error the batches give an estimate: a check that
// the batch-means error is not hiding a heavy tail (docs/FULL_TRANSPORT.md, "Hard cases").

#include <Eigen/Core>

#include <vector>

namespace dilute::fit {

// Above this the batches' error is not trusted: with 16 normal batch means the share's median is
// 0.27-0.34 (one parameter / three independent ones) and it is above 0.6 0.3-0.9 % of the time
// (tests/batch_share_test.cpp).
inline constexpr double kTopBatchShare = 0.6;

// The largest share one batch has of the variance that the batches give the estimate, over its
// three parameters: each batch's shift of the estimate is H^-1 shift_b (H the Gauss-Newton
// matrix, shift_b the batch's gradient shift); the share is max_j max_b d_bj^2 / sum_b d_bj^2 of
// the shifts d about their mean. 0 with fewer than 4 batches (no tail to see).
double top_batch_share(const Eigen::Matrix3d& H, const std::vector<Eigen::Vector3d>& shifts);

}  // namespace dilute::fit
