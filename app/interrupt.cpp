#include "interrupt.h"

#include <unistd.h>

#include <csignal>
#include <cstring>

#include "atomic_file.h"

namespace dilute::cmd {

namespace {
std::atomic<bool> g_interrupted{false};
std::atomic<int> g_scopes{0};

// Async-signal-safe only: atomics, write, unlink (inside remove_partial_output), _exit.
extern "C" void dilute_on_signal(int sig) {
  if (g_scopes.load() > 0 && !g_interrupted.exchange(true)) return;  // the loop stops itself
  remove_partial_output();
  const char* msg = sig == SIGTERM ? "dilute: interrupted (SIGTERM): nothing written\n"
                                   : "dilute: interrupted (SIGINT): nothing written\n";
  ssize_t ignored = write(STDERR_FILENO, msg, std::strlen(msg));
  (void)ignored;
  _exit(130);
}
}  // namespace

void install_interrupt_handlers() {
  struct sigaction sa {};
  sa.sa_handler = dilute_on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

InterruptScope::InterruptScope() { ++g_scopes; }
InterruptScope::~InterruptScope() { --g_scopes; }
const std::atomic<bool>& InterruptScope::flag() { return g_interrupted; }

}  // namespace dilute::cmd
