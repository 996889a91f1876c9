// Outputs are written to a temporary file beside the target and renamed into place, so an
// interrupted run never leaves a half-written result and an existing file is replaced whole.
#pragma once
#include <functional>
#include <string>

namespace dilute {

// Throws OutputError naming path where it cannot be written: its directory missing or not
// writable, or path itself a directory. Commands call it before their work (a sweep or a fit
// may run for an hour); write_atomically checks again.
void check_output_path(const std::string& path);
// Calls write(temp_path), then renames temp_path to path. Throws OutputError naming path
// (missing directory, not writable, disk full...) and removes the temporary on failure.
void write_atomically(const std::string& path, const std::function<void(const std::string& temp_path)>& write);
// Async-signal-safe: removes the temporary file being written, if any (a signal handler's
// last act before it exits, so an interrupted run leaves nothing behind).
void remove_partial_output() noexcept;
// Convenience for text outputs.
void write_text_atomically(const std::string& path, const std::string& text);

}  // namespace dilute
