// RESULT.json: the fit's result object as JSON (units mm^-1), and a printed table.
#pragma once
#include <string>

#include "estimator.h"
#include "water_calibration.h"

namespace dilute::fit {

// calibration: the --water block, when there was one.
std::string result_json(const FitResult& r, const BulbCalibration* calibration = nullptr);
std::string calibration_table(const BulbCalibration& c);
std::string result_table(const FitResult& r);

}  // namespace dilute::fit
