// Ctrl-C (SIGINT) and SIGTERM for every command. Inside an InterruptScope (the long loops:
// sweeps, Monte Carlo) the first signal sets a flag the loops poll - they stop after the
// current dispatch, write nothing and exit 130. Anywhere else (a fit, a render) the handler
// removes the output's temporary file, if one is being written, and exits 130 at once: the
// result is never half-written and nothing is left behind. A second signal always exits.
#pragma once
#include <atomic>

namespace dilute::cmd {

void install_interrupt_handlers();  // first thing in main

class InterruptScope {
 public:
  InterruptScope();
  ~InterruptScope();
  // Ends the polling before the outputs are written: a signal from here on exits at once,
  // removing the temporary. Throws the interrupt (exit 130) if one came before.
  void close();
  static const std::atomic<bool>& flag();
  static bool interrupted() { return flag().load(); }

 private:
  bool open_ = true;
};

}  // namespace dilute::cmd
