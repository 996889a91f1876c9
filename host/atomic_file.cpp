#include "atomic_file.h"

#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "errors.h"

namespace dilute {

namespace fs = std::filesystem;

namespace {
// The temporary being written, for remove_partial_output(): a fixed buffer and a flag, as a
// signal handler may read nothing else.
char g_temp_path[4096];
std::atomic<bool> g_temp_active{false};

struct TempRegistration {
  explicit TempRegistration(const fs::path& p) {
    const std::string s = p.string();
    if (s.size() >= sizeof g_temp_path) return;
    std::memcpy(g_temp_path, s.c_str(), s.size() + 1);
    g_temp_active = true;
  }
  ~TempRegistration() { g_temp_active = false; }
};
}  // namespace

void remove_partial_output() noexcept {
  if (g_temp_active.load()) unlink(g_temp_path);
}

void check_output_path(const std::string& path) {
  const fs::path target(path);
  const fs::path dir = target.parent_path().empty() ? fs::path(".") : target.parent_path();
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw OutputError(path + ": output directory " + dir.string() + " does not exist");
  if (fs::is_directory(target, ec)) throw OutputError(path + ": is a directory");
  if (access(dir.c_str(), W_OK) != 0) throw OutputError(path + ": output directory " + dir.string() + " is not writable");
}

void write_atomically(const std::string& path, const std::function<void(const std::string&)>& write) {
  check_output_path(path);
  fs::path target(path);
  fs::path dir = target.parent_path().empty() ? fs::path(".") : target.parent_path();
  std::error_code ec;
  fs::path temp = dir / ("." + target.filename().string() + ".tmp." + std::to_string(getpid()));
  TempRegistration registered(temp);
  try {
    write(temp.string());
  } catch (const Error&) {
    fs::remove(temp, ec);
    throw;
  } catch (const std::exception& e) {
    fs::remove(temp, ec);
    // Libraries name the file they wrote, the temporary: the user knows only the target.
    std::string why = e.what();
    for (const std::string& t : {temp.string(), temp.filename().string()})
      for (size_t k = why.find(t); k != std::string::npos; k = why.find(t, k + path.size())) why.replace(k, t.size(), path);
    throw OutputError(path + ": cannot write (" + why + ")");
  }
  if (std::rename(temp.c_str(), target.c_str()) != 0) {
    int err = errno;
    fs::remove(temp, ec);
    throw OutputError(path + ": cannot write (" + std::strerror(err) + ")");
  }
}

void write_text_atomically(const std::string& path, const std::string& text) {
  write_atomically(path, [&](const std::string& temp) {
    std::FILE* f = std::fopen(temp.c_str(), "wb");
    if (!f) throw OutputError(path + ": cannot write (" + std::strerror(errno) + ")");
    size_t n = std::fwrite(text.data(), 1, text.size(), f);
    bool ok = n == text.size() && std::fflush(f) == 0 && fsync(fileno(f)) == 0;
    int err = errno;
    ok = (std::fclose(f) == 0) && ok;
    if (!ok) throw OutputError(path + ": cannot write (" + std::strerror(err ? err : EIO) + ")");
  });
}

}  // namespace dilute
