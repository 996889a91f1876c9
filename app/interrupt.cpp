#include "interrupt.h"

#include <csignal>

namespace dilute::cmd {

namespace {
std::atomic<bool> g_interrupted{false};
extern "C" void dilute_on_sigint(int) { g_interrupted = true; }
}  // namespace

InterruptScope::InterruptScope() { std::signal(SIGINT, dilute_on_sigint); }
InterruptScope::~InterruptScope() { std::signal(SIGINT, SIG_DFL); }
const std::atomic<bool>& InterruptScope::flag() { return g_interrupted; }

}  // namespace dilute::cmd
