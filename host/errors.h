// Error kinds that reach the command line, each with its exit code (README "Exit codes").
#pragma once
#include <stdexcept>
#include <string>

namespace dilute {

enum ExitCode : int {
  kExitOk = 0,
  kExitInternal = 1,   // a bug or an unexpected failure
  kExitUsage = 2,      // bad command line
  kExitNoDevice = 3,   // no usable Vulkan device
  kExitBadInput = 4,   // an input file or value is wrong
  kExitOutput = 5,     // an output could not be written
};

struct Error : std::runtime_error {
  Error(ExitCode code, const std::string& what) : std::runtime_error(what), code(code) {}
  ExitCode code;
};

// "FILE: problem" - the message names the input and what is wrong with it.
struct InputError : Error {
  explicit InputError(const std::string& what) : Error(kExitBadInput, what) {}
};
struct NoDeviceError : Error {
  explicit NoDeviceError(const std::string& what) : Error(kExitNoDevice, what) {}
};
struct OutputError : Error {
  explicit OutputError(const std::string& what) : Error(kExitOutput, what) {}
};
// The Monte Carlo's orders diverged (albedo above 1 in a medium too thick for it): a caller
// that tried albedo past 1 can fall back.
struct DivergedError : Error {
  explicit DivergedError(const std::string& what) : Error(kExitUsage, what) {}
};

}  // namespace dilute
