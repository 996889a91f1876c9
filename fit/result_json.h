// RESULT.json: the fit's result object as JSON (units mm^-1), and a printed table.
#pragma once
#include <string>

#include "estimator.h"

namespace dilute::fit {

std::string result_json(const FitResult& r);
std::string result_table(const FitResult& r);

}  // namespace dilute::fit
