#include "interrupt.h"

#include <unistd.h>

#include <csignal>
#include <cstring>

#include "atomic_file.h"
#include "errors.h"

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
  sa.sa_flags = SA_RESTART;  // as std::signal did: a blocking write is not cut short by EINTR
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
}

InterruptScope::InterruptScope() { ++g_scopes; }
InterruptScope::~InterruptScope() {
  if (open_) --g_scopes;
}
void InterruptScope::close() {
  if (!open_) return;
  open_ = false;
  --g_scopes;
  if (g_interrupted.load()) throw Error(ExitCode(130), "interrupted: nothing written");
}
const std::atomic<bool>& InterruptScope::flag() { return g_interrupted; }

}  // namespace dilute::cmd
