// Ctrl-C for long commands: the first SIGINT sets a flag the work loops poll (they stop after
// the current dispatch and write nothing); the handler is installed only while they run.
#pragma once
#include <atomic>

namespace dilute::cmd {

class InterruptScope {
 public:
  InterruptScope();
  ~InterruptScope();
  static const std::atomic<bool>& flag();
  static bool interrupted() { return flag().load(); }
};

}  // namespace dilute::cmd
