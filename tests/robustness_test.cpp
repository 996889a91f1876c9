// Every bad input and fault a user can meet, tried on purpose against the `dilute` binary:
// each must exit with its documented code, say one line naming the file and the problem,
// write nothing, leave its inputs as they were and never die by a signal. The table in
// docs/ROBUSTNESS.md is this test's output (DILUTE_UPDATE_DOCS=1 rewrites it; otherwise the
// test fails when the committed table no longer matches what the program does).
#include <gtest/gtest.h>
#include <fcntl.h>
#include <grp.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <thread>

#include <Imath/half.h>
#include <ImfChannelList.h>
#include <ImfDeepFrameBuffer.h>
#include <ImfDeepScanLineOutputFile.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfMultiPartOutputFile.h>
#include <ImfOutputFile.h>
#include <ImfOutputPart.h>
#include <ImfPartType.h>
#include <ImfTiledOutputFile.h>

#include <nlohmann/json.hpp>

#include "exr_io.h"

namespace {

namespace fs = std::filesystem;

struct Outcome {
  int code = -1;    // exit status, or -1 when the process died by a signal
  int signal = 0;   // the signal that killed it, else 0
  std::string out, err;
};

// How a case runs: extra environment, a file-size limit (a disk that fills part-way), an
// interrupt after a delay, or as an unprivileged user (so a read-only directory is one).
struct How {
  std::vector<std::string> env;
  long file_size_limit_bytes = -1;
  double interrupt_after_s = -1;
  int interrupt_signal = SIGINT;
  bool unprivileged = false;
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Whether process `pid` has a handler for `sig` (the SigCgt mask in /proc/PID/status).
bool catches(pid_t pid, int sig) {
  std::ifstream status("/proc/" + std::to_string(pid) + "/status");
  for (std::string line; std::getline(status, line);)
    if (line.rfind("SigCgt:", 0) == 0) return (std::stoull(line.substr(7), nullptr, 16) >> (sig - 1)) & 1;
  return false;
}

Outcome run(const std::vector<std::string>& args, const How& how, const fs::path& scratch) {
  const fs::path out_file = scratch / "stdout.txt", err_file = scratch / "stderr.txt";
  // "nobody" may not reach the build tree (a checkout under /root): it runs a copy of the
  // binary (its shaders are embedded) from the scratch directory.
  std::string binary = DILUTE_BINARY;
  const fs::path copy = fs::temp_directory_path() / ("dilute_unprivileged_" + std::to_string(getpid()));
  if (how.unprivileged && geteuid() == 0) {
    fs::copy_file(DILUTE_BINARY, copy, fs::copy_options::overwrite_existing);
    fs::permissions(copy, fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec |
                              fs::perms::others_read | fs::perms::others_exec);
    binary = copy.string();
  }
  pid_t pid = fork();
  if (pid == 0) {
    int o = open(out_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    int e = open(err_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    dup2(o, 1), dup2(e, 2);
    if (how.unprivileged && geteuid() == 0) {  // "nobody": permissions apply to it
      if (setgroups(0, nullptr) != 0 || setgid(65534) != 0 || setuid(65534) != 0) _exit(126);
    }
    if (how.file_size_limit_bytes >= 0) {
      rlimit r{rlim_t(how.file_size_limit_bytes), rlim_t(how.file_size_limit_bytes)};
      setrlimit(RLIMIT_FSIZE, &r);
    }
    for (const auto& kv : how.env) putenv(const_cast<char*>(kv.c_str()));
    std::vector<char*> argv{const_cast<char*>(binary.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  if (how.interrupt_after_s > 0) {
    // The delay counts from when the program catches the signal (its handlers are installed
    // first thing in main; before that the default action would kill it, whatever the load).
    for (int k = 0; k < 3000 && !catches(pid, how.interrupt_signal); ++k)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    std::this_thread::sleep_for(std::chrono::duration<double>(how.interrupt_after_s));
    kill(pid, how.interrupt_signal);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  Outcome r;
  if (WIFEXITED(status)) r.code = WEXITSTATUS(status);
  else r.signal = WTERMSIG(status);
  r.out = slurp(out_file), r.err = slurp(err_file);
  fs::remove(out_file), fs::remove(err_file), fs::remove(copy);
  return r;
}

// ---- EXR variants -------------------------------------------------------------------------

struct Planes {
  int w = 0, h = 0;
  std::map<std::string, std::vector<float>> ch;  // name -> w*h values
};

Planes planes_of(const dilute::RgbImage& img) {
  Planes p{img.width, img.height, {}};
  p.ch["R"] = img.channel[0], p.ch["G"] = img.channel[1], p.ch["B"] = img.channel[2];
  return p;
}

// Scan lines; `types` per channel (default FLOAT); HALF and UINT are converted by the library.
void write_scanline(const std::string& path, const Planes& p, std::map<std::string, Imf::PixelType> types = {},
                    const Imath::Box2i* display = nullptr) {
  Imf::Header header(p.w, p.h);
  if (display) header.displayWindow() = *display;
  std::map<std::string, std::vector<unsigned>> uints;
  std::map<std::string, std::vector<half>> halves;
  for (auto& [n, v] : p.ch) header.channels().insert(n, Imf::Channel(types.count(n) ? types[n] : Imf::FLOAT));
  Imf::OutputFile file(path.c_str(), header);
  Imf::FrameBuffer fb;
  for (auto& [n, v] : p.ch) {
    if (types.count(n) && types[n] == Imf::UINT) {
      auto& u = uints[n];
      for (float x : v) u.push_back(unsigned(std::max(0.0f, x * 1e6f)));
      fb.insert(n, Imf::Slice(Imf::UINT, (char*)u.data(), sizeof(unsigned), sizeof(unsigned) * p.w));
    } else if (types.count(n) && types[n] == Imf::HALF) {
      auto& hv = halves[n];
      for (float x : v) hv.push_back(half(x));
      fb.insert(n, Imf::Slice(Imf::HALF, (char*)hv.data(), sizeof(half), sizeof(half) * p.w));
    } else {
      fb.insert(n, Imf::Slice(Imf::FLOAT, (char*)v.data(), sizeof(float), sizeof(float) * p.w));
    }
  }
  file.setFrameBuffer(fb);
  file.writePixels(p.h);
}

void write_tiled(const std::string& path, const Planes& p) {
  Imf::Header header(p.w, p.h);
  header.setTileDescription(Imf::TileDescription(16, 16, Imf::ONE_LEVEL));
  for (auto& [n, v] : p.ch) header.channels().insert(n, Imf::Channel(Imf::FLOAT));
  Imf::TiledOutputFile file(path.c_str(), header);
  Imf::FrameBuffer fb;
  for (auto& [n, v] : p.ch) fb.insert(n, Imf::Slice(Imf::FLOAT, (char*)v.data(), sizeof(float), sizeof(float) * p.w));
  file.setFrameBuffer(fb);
  file.writeTiles(0, file.numXTiles() - 1, 0, file.numYTiles() - 1);
}

// Parts named by the map's keys, each with its own channels.
void write_multipart(const std::string& path, const std::map<std::string, Planes>& parts) {
  std::vector<Imf::Header> headers;
  for (auto& [name, p] : parts) {
    Imf::Header h(p.w, p.h);
    h.setName(name);
    h.setType(Imf::SCANLINEIMAGE);
    for (auto& [n, v] : p.ch) h.channels().insert(n, Imf::Channel(Imf::FLOAT));
    headers.push_back(h);
  }
  Imf::MultiPartOutputFile file(path.c_str(), headers.data(), int(headers.size()));
  int k = 0;
  for (auto& [name, p] : parts) {
    Imf::OutputPart part(file, k++);
    Imf::FrameBuffer fb;
    for (auto& [n, v] : p.ch) fb.insert(n, Imf::Slice(Imf::FLOAT, (char*)v.data(), sizeof(float), sizeof(float) * p.w));
    part.setFrameBuffer(fb);
    part.writePixels(p.h);
  }
}

void write_deep(const std::string& path, const Planes& p) {
  Imf::Header header(p.w, p.h);
  header.setType(Imf::DEEPSCANLINE);
  header.compression() = Imf::ZIPS_COMPRESSION;
  for (auto& [n, v] : p.ch) header.channels().insert(n, Imf::Channel(Imf::FLOAT));
  Imf::DeepScanLineOutputFile file(path.c_str(), header);
  Imf::DeepFrameBuffer fb;
  std::vector<unsigned> counts(size_t(p.w) * p.h, 1);
  fb.insertSampleCountSlice(Imf::Slice(Imf::UINT, (char*)counts.data(), sizeof(unsigned), sizeof(unsigned) * p.w));
  std::map<std::string, std::vector<const float*>> ptrs;
  for (auto& [n, v] : p.ch) {
    auto& q = ptrs[n];
    for (const float& x : v) q.push_back(&x);
    fb.insert(n, Imf::DeepSlice(Imf::FLOAT, (char*)q.data(), sizeof(float*), sizeof(float*) * p.w, sizeof(float)));
  }
  file.setFrameBuffer(fb);
  file.writePixels(p.h);
}

// A subsampled channel (2 x 2): legal in OpenEXR (chroma), not one value per pixel.
void write_subsampled(const std::string& path, const Planes& p) {
  Imf::Header header(p.w, p.h);
  std::vector<float> small(size_t(p.w / 2) * (p.h / 2), 1.0f);
  for (auto& [n, v] : p.ch) header.channels().insert(n, n == "B" ? Imf::Channel(Imf::FLOAT, 2, 2) : Imf::Channel(Imf::FLOAT));
  Imf::OutputFile file(path.c_str(), header);
  Imf::FrameBuffer fb;
  for (auto& [n, v] : p.ch) {
    if (n == "B") fb.insert(n, Imf::Slice(Imf::FLOAT, (char*)small.data(), sizeof(float), sizeof(float) * (p.w / 2), 2, 2));
    else fb.insert(n, Imf::Slice(Imf::FLOAT, (char*)v.data(), sizeof(float), sizeof(float) * p.w));
  }
  file.setFrameBuffer(fb);
  file.writePixels(p.h);
}

// A header that promises 40000 x 40000 pixels (1.6e9) in a file of a few kB.
void write_huge_header(const std::string& path) {
  Imf::Header header(40000, 40000);
  for (const char* n : {"R", "G", "B"}) header.channels().insert(n, Imf::Channel(Imf::HALF));
  Imf::OutputFile file(path.c_str(), header);  // no pixels written: only the header and offsets
}

// ---- the cases ------------------------------------------------------------------------------

struct Case {
  std::string area, what;                 // the table's first two columns
  std::vector<std::string> args;          // DIR/ names the scratch directory
  int code;                               // expected exit status
  std::string says;                       // a fragment the message must contain
  std::vector<std::string> outputs;       // files that must not exist afterwards (code != 0) or must (code 0)
  How how;
  std::function<void(const Outcome&)> check;  // more checks on success
};

class Robustness : public ::testing::Test {
 protected:
  static fs::path dir;
  static dilute::RgbImage image;  // a rendered 64 x 48 photograph of the medium below

  static void SetUpTestSuite() {
    dir = fs::temp_directory_path() / ("dilute_robust_" + std::to_string(getpid()));
    fs::create_directories(dir);
    fs::permissions(dir, fs::perms::all);  // the unprivileged cases read inputs here
    text("scene.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "medium": {"extinction": 0.008, "scattering": 0.0072, "g": 0.7},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
    text("start.json", R"({"tank": {"size_mm": [300, 300, 250]},
      "source": {"kind": "point", "position_mm": [0, 150, 125], "intensity": 1},
      "camera": {"pixels": [64, 48], "mm_per_pixel": 4.6875}})");
    scene_with("centre.json", [](auto& j) { j["source"]["position_mm"] = {150, 150, 125}; });
    scene_with("multiple.json", [](auto& j) {
      j["source"]["position_mm"] = {150, 150, 125};
      j["effects"] = {"single", "multiple"};
    });
    Outcome r = run({"render", path("scene.json"), "-o", path("img.exr")}, {}, dir);
    ASSERT_EQ(r.code, 0) << r.err;
    image = dilute::read_rgb_exr(path("img.exr"));
  }
  static void TearDownTestSuite() { fs::remove_all(dir); }

  static std::string path(const std::string& name) { return (dir / name).string(); }
  static void text(const std::string& name, const std::string& body) { std::ofstream(dir / name, std::ios::binary) << body; }
  // A scene that differs from scene.json by one JSON patch (RFC 6902 would be overkill).
  static void scene_with(const std::string& name, const std::function<void(nlohmann::json&)>& edit) {
    nlohmann::json j = nlohmann::json::parse(slurp(dir / "scene.json"));
    edit(j);
    text(name, j.dump());
  }

  // Runs every case, checks its rules and returns the table's rows.
  static std::vector<std::string> run_cases(std::vector<Case>& cases);
};
fs::path Robustness::dir;
dilute::RgbImage Robustness::image;

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
  for (size_t k = s.find(from); k != std::string::npos; k = s.find(from, k + to.size())) s.replace(k, from.size(), to);
  return s;
}

std::map<std::string, std::string> snapshot(const fs::path& d) {
  std::map<std::string, std::string> files;
  for (auto& e : fs::recursive_directory_iterator(d))
    if (e.is_regular_file()) files[e.path().string()] = slurp(e.path());
  return files;
}

std::vector<std::string> Robustness::run_cases(std::vector<Case>& cases) {
  std::vector<std::string> rows;
  const std::string d = dir.string() + "/";
  for (auto& c : cases) {
    for (auto& a : c.args) a = replace_all(a, "DIR/", d);
    for (auto& o : c.outputs) o = replace_all(o, "DIR/", d), fs::remove(o);
    const auto before = snapshot(dir);
    const Outcome r = run(c.args, c.how, dir);
    const std::string label = c.area + ": " + c.what;
    EXPECT_EQ(r.signal, 0) << label << " died by signal " << r.signal << "\n" << r.err;
    EXPECT_EQ(r.code, c.code) << label << "\n" << r.err;
    const std::string said = r.code == 0 ? r.out + r.err : r.err;
    EXPECT_NE(said.find(c.says), std::string::npos) << label << ": expected \"" << c.says << "\" in\n" << said;
    if (r.code != 0) {
      EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << label << ": one line\n" << r.err;
      EXPECT_EQ(r.out, "") << label;
    }
    bool written = false;
    for (auto& o : c.outputs) written = written || fs::exists(o);
    if (r.code == 0) EXPECT_TRUE(written) << label << ": no output";
    else EXPECT_FALSE(written) << label << ": wrote an output on failure";
    // Inputs untouched; nothing else appeared (no temporary left behind).
    auto after = snapshot(dir);
    for (auto& o : c.outputs) after.erase(o);
    for (auto& [file, bytes] : before) {
      auto it = after.find(file);
      EXPECT_TRUE(it != after.end() && it->second == bytes) << label << ": modified or removed " << file;
    }
    for (auto& [file, bytes] : after) EXPECT_TRUE(before.count(file)) << label << ": left " << file;
    if (r.code == 0 && c.check) c.check(r);
    // The row: what was said (the matching line), paths shown relative to the scratch directory.
    std::string line;
    std::istringstream lines(said);
    for (std::string l; std::getline(lines, l);)
      if (l.find(c.says) != std::string::npos) {
        line = l;
        break;
      }
    line = replace_all(replace_all(replace_all(line, d, ""), "|", "\\|"), "`", "'");
    // What depends on the machine, not the program: how many devices it has.
    if (const size_t k = line.find("there are only "); k != std::string::npos)
      line.replace(k + 15, line.find(' ', k + 15) - (k + 15), "N");
    std::string cmd;  // with the environment the case sets (injected faults, small buffers)
    for (const auto& e : c.how.env) cmd += replace_all(e, d, "") + " ";
    if (c.how.file_size_limit_bytes >= 0) cmd += "(ulimit -f " + std::to_string(c.how.file_size_limit_bytes / 1024) + ") ";
    if (c.how.unprivileged) cmd += "(as nobody) ";
    cmd += "dilute";
    for (const auto& a : c.args) cmd += " " + replace_all(a, d, "");
    rows.push_back("| " + c.area + " | " + c.what + " | `" + cmd + "` | " +
                   (r.signal ? "signal " + std::to_string(r.signal) : std::to_string(r.code)) + " | " + line + " | " +
                   (written ? "yes" : "no") + " |");
  }
  return rows;
}

// Compares (or with DILUTE_UPDATE_DOCS=1 rewrites) one generated section of docs/ROBUSTNESS.md.
void check_doc_section(const std::string& section, const std::vector<std::string>& rows) {
  const fs::path doc = fs::path(DILUTE_SOURCE_DIR) / "docs" / "ROBUSTNESS.md";
  const std::string begin = "<!-- " + section + ": generated by tests/robustness_test.cpp -->\n";
  const std::string end = "<!-- end of " + section + " -->\n";
  std::string table = "| area | case | command | exit | what dilute says | output written |\n| --- | --- | --- | --- | --- | --- |\n";
  for (auto& r : rows) table += r + "\n";
  std::string text = slurp(doc);
  const size_t a = text.find(begin), b = text.find(end);
  ASSERT_TRUE(a != std::string::npos && b != std::string::npos && b > a) << doc << " lacks the markers for " << section;
  const std::string committed = text.substr(a + begin.size(), b - a - begin.size());
  if (const char* u = std::getenv("DILUTE_UPDATE_DOCS"); u && std::string(u) == "1") {
    text.replace(a + begin.size(), committed.size(), table);
    std::ofstream(doc, std::ios::binary) << text;
    return;
  }
  EXPECT_EQ(committed, table) << doc << " (" << section
                              << ") no longer says what the program does: rerun with DILUTE_UPDATE_DOCS=1";
}

std::vector<uint8_t> bytes_of(const std::string& p) {
  std::string s = slurp(p);
  return std::vector<uint8_t>(s.begin(), s.end());
}
void write_bytes(const std::string& p, const std::vector<uint8_t>& b, size_t n) {
  std::ofstream(p, std::ios::binary).write((const char*)b.data(), std::streamsize(n));
}

// The fitted extinction of each channel in a RESULT.json.
std::vector<double> fitted_sigma(const std::string& result) {
  auto j = nlohmann::json::parse(slurp(result));
  std::vector<double> s;
  for (auto& ch : j["channels"]) s.push_back(ch["extinction"].get<double>());
  return s;
}

TEST_F(Robustness, ImagesTheFitIsGiven) {
  const Planes base = planes_of(image);
  // Layouts OpenEXR allows.
  write_tiled(path("tiled.exr"), base);
  // Half floats: this scene's radiances (1e-7..1e-4 W mm^-2 sr^-1) lie mostly below half's
  // normal range; scaled by 1e4 (sigma does not change with the scale) they do not.
  Planes bright = base;
  for (auto& [n, v] : bright.ch)
    for (float& x : v) x *= 1e4f;
  write_scanline(path("half.exr"), bright, {{"R", Imf::HALF}, {"G", Imf::HALF}, {"B", Imf::HALF}});
  write_scanline(path("mixed.exr"), bright, {{"R", Imf::HALF}, {"G", Imf::FLOAT}, {"B", Imf::FLOAT}});
  // Which channels were half (the water calibration's clip test reads it: half ends at 65504).
  EXPECT_EQ(dilute::read_rgb_exr(path("mixed.exr")).half, (std::array<bool, 3>{true, false, false}));
  EXPECT_EQ(dilute::read_rgb_exr(path("tiled.exr")).half, (std::array<bool, 3>{false, false, false}));
  write_scanline(path("half_dim.exr"), base, {{"R", Imf::HALF}, {"G", Imf::HALF}, {"B", Imf::HALF}});
  write_scanline(path("uint.exr"), base, {{"R", Imf::UINT}, {"G", Imf::UINT}, {"B", Imf::UINT}});
  Planes depth{base.w, base.h, {{"Z", std::vector<float>(base.ch.at("R").size(), 100.0f)}}};
  write_multipart(path("multipart.exr"), {{"depth", depth}, {"rgb", base}});
  write_multipart(path("two_rgb.exr"), {{"left", base}, {"right", base}});
  write_deep(path("deep.exr"), base);
  write_subsampled(path("subsampled.exr"), base);
  Planes lum{base.w, base.h, {{"Y", base.ch.at("G")}}};
  write_scanline(path("luminance.exr"), lum);
  Planes yc{base.w, base.h, {{"Y", base.ch.at("G")}, {"RY", base.ch.at("R")}, {"BY", base.ch.at("B")}}};
  write_scanline(path("yc.exr"), yc);
  Planes alpha_only{base.w, base.h, {{"A", base.ch.at("G")}}};
  write_scanline(path("alpha.exr"), alpha_only);
  const Imath::Box2i wide(Imath::V2i(0, 0), Imath::V2i(127, 47));
  write_scanline(path("crop.exr"), base, {}, &wide);
  Planes small = base;
  for (auto& [n, v] : small.ch) v.resize(size_t(32) * 48);
  small.w = 32;
  write_scanline(path("small.exr"), small);
  write_huge_header(path("huge.exr"));
  // Damaged files.
  const auto good = bytes_of(path("img.exr"));
  write_bytes(path("truncated.exr"), good, good.size() / 2);
  write_bytes(path("header_only.exr"), good, 40);
  write_bytes(path("empty.exr"), good, 0);
  auto corrupt = good;
  for (size_t k = corrupt.size() / 2; k < corrupt.size() / 2 + 64; ++k) corrupt[k] ^= 0x5a;
  write_bytes(path("corrupt.exr"), corrupt, corrupt.size());
  text("text.exr", "this is not an image\n");
  fs::create_directories(dir / "folder.exr");
  // Pixel values.
  auto edited = [&](const std::string& name, const std::function<void(Planes&)>& f) {
    Planes p = base;
    f(p);
    write_scanline(path(name), p);
  };
  const int w = base.w;
  auto away = [&](int k) { return size_t(40 + k % 20) + size_t(5 + k / 20) * w; };  // pixels far from the source
  edited("nan_some.exr", [&](Planes& p) { for (int k = 0; k < 7; ++k) p.ch["G"][away(k)] = NAN; });
  edited("inf_some.exr", [&](Planes& p) {
    for (int k = 0; k < 5; ++k) p.ch["R"][away(k)] = INFINITY;
    for (int k = 5; k < 9; ++k) p.ch["B"][away(k)] = -INFINITY;
  });
  edited("negative_some.exr", [&](Planes& p) { for (int k = 0; k < 11; ++k) p.ch["B"][away(k)] = -1e-9f; });
  edited("saturated.exr", [&](Planes& p) {  // a sensor ceiling: the brightest 40 pixels clipped to one value
    for (auto& [n, v] : p.ch) {
      std::vector<float> sorted = v;
      std::sort(sorted.rbegin(), sorted.rend());
      const float ceiling = sorted[40];
      for (float& x : v) x = std::min(x, ceiling);
    }
  });
  edited("nan_all.exr", [&](Planes& p) { for (auto& [n, v] : p.ch) std::fill(v.begin(), v.end(), NAN); });
  edited("zero.exr", [&](Planes& p) { for (auto& [n, v] : p.ch) std::fill(v.begin(), v.end(), 0.0f); });
  edited("flat.exr", [&](Planes& p) { for (auto& [n, v] : p.ch) std::fill(v.begin(), v.end(), 65504.0f); });
  edited("negative_all.exr", [&](Planes& p) { for (auto& [n, v] : p.ch) for (float& x : v) x = -x; });

  Outcome plain = run({"fit", path("img.exr"), "--scene", path("start.json"), "-o", path("plain.json")}, {}, dir);
  ASSERT_EQ(plain.code, 0) << plain.err;
  const auto sigma = fitted_sigma(path("plain.json"));
  auto same_fit = [&](double rel) {
    return [&, rel](const Outcome&) {
      const auto s = fitted_sigma(path("out.json"));
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(s[c] / sigma[c], 1.0, rel) << "channel " << c;
    };
  };
  auto fit = [](const std::string& img) {
    return std::vector<std::string>{"fit", "DIR/" + img, "--scene", "DIR/start.json", "-o", "DIR/out.json"};
  };
  const std::vector<std::string> out{"DIR/out.json"};
  std::vector<Case> cases = {
      {"image", "missing file", fit("missing.exr"), 4, "missing.exr: no such file", out},
      {"image", "a directory", fit("folder.exr"), 4, "folder.exr: is not a file", out},
      {"image", "empty file (0 bytes)", fit("empty.exr"), 4, "empty.exr: not an OpenEXR file", out},
      {"image", "not EXR (text)", fit("text.exr"), 4, "text.exr: not an OpenEXR file", out},
      {"image", "truncated to its first 40 bytes", fit("header_only.exr"), 4, "header_only.exr: damaged header", out},
      {"image", "truncated to half its bytes", fit("truncated.exr"), 4, "truncated.exr: cannot read", out},
      {"image", "64 bytes of its compressed pixels altered", fit("corrupt.exr"), 4, "corrupt.exr: cannot read", out},
      {"image", "tiled (16 x 16 tiles)", fit("tiled.exr"), 0, "pixels used", out, {}, same_fit(1e-12)},
      {"image", "half-float channels (x 1e4)", fit("half.exr"), 0, "pixels used", out, {}, same_fit(2e-3)},
      {"image", "R half, G and B float (x 1e4)", fit("mixed.exr"), 0, "pixels used", out, {}, same_fit(2e-3)},
      {"image", "half-float channels, values below half's normal range", fit("half_dim.exr"), 0, "half_dim.exr: channel R is half float", out},
      {"image", "multi-part: depth (Z) + rgb parts", fit("multipart.exr"), 0, "pixels used", out, {}, same_fit(1e-12)},
      {"image", "multi-part: two parts with R, G, B", fit("two_rgb.exr"), 4, "two_rgb.exr: 2 of its parts", out},
      {"image", "deep scan lines", fit("deep.exr"), 4, "deep.exr: holds deep data", out},
      {"image", "unsigned-int channels", fit("uint.exr"), 4, "uint.exr: channel R holds unsigned integers", out},
      {"image", "a 2 x 2 subsampled channel", fit("subsampled.exr"), 4, "subsampled.exr: channel B is subsampled", out},
      {"image", "luminance only (Y)", fit("luminance.exr"), 4, "luminance.exr: has no R, G and B channels", out},
      {"image", "luminance-chroma (Y, RY, BY)", fit("yc.exr"), 4, "yc.exr: has no R, G and B channels", out},
      {"image", "alpha only", fit("alpha.exr"), 4, "alpha.exr: has no R, G and B channels (it has A)", out},
      {"image", "a crop (data window inside a wider display window)", fit("crop.exr"), 4, "crop.exr: its data window", out},
      {"image", "size not the scene's camera (32 x 48 for 64 x 48)", fit("small.exr"), 4, "small.exr: is 32 x 48 pixels", out},
      {"image", "header claims 40000 x 40000 pixels", fit("huge.exr"), 4, "huge.exr: unsupported image size", out},
      {"pixels", "7 NaN pixels", fit("nan_some.exr"), 0, "7 non-finite", out, {}, same_fit(1e-3)},
      {"pixels", "5 +inf and 4 -inf pixels", fit("inf_some.exr"), 0, "9 non-finite", out, {}, same_fit(1e-3)},
      {"pixels", "11 negative pixels", fit("negative_some.exr"), 0, "11 negative", out, {}, same_fit(1e-3)},
      {"pixels", "saturated: the brightest pixels clipped to one value", fit("saturated.exr"), 0, "clipped", out, {}, same_fit(1e-3)},
      {"pixels", "every pixel NaN", fit("nan_all.exr"), 4, "nan_all.exr: no usable pixel", out},
      {"pixels", "every pixel zero", fit("zero.exr"), 4, "has no positive pixel", out},
      {"pixels", "every pixel at one (saturated) value", fit("flat.exr"), 4, "flat.exr: no usable pixel", out},
      {"pixels", "every pixel negative", fit("negative_all.exr"), 4, "negative_all.exr: no usable pixel", out},
      {"image", "mask not an image", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--mask", "DIR/text.exr"}, 4, "text.exr", out},
      {"image", "mask truncated", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--mask", "DIR/truncated.exr"}, 4, "truncated.exr: cannot read", out},
  };
  check_doc_section("images", run_cases(cases));
}

TEST_F(Robustness, ScenesPointsAndRequests) {
  text("not_json.json", "{\"tank\": ");
  text("empty.json", "");
  text("array.json", "[1, 2, 3]");
  text("deep.json", std::string(100000, '[') + std::string(100000, ']'));
  text("huge_number.json", R"({"tank": {"size_mm": [1e400, 300, 250]}})");
  fs::create_directories(dir / "folder.json");
  scene_with("no_tank.json", [](auto& j) { j.erase("tank"); });
  scene_with("unknown_key.json", [](auto& j) { j["medium"]["albedo"] = 0.5; });
  scene_with("wrong_type.json", [](auto& j) { j["tank"]["size_mm"] = "300 x 300 x 250"; });
  scene_with("beta_gt_sigma.json", [](auto& j) { j["medium"]["scattering"] = 0.01; });
  scene_with("g_one.json", [](auto& j) { j["medium"]["g"] = 1.0; });
  scene_with("g_minus.json", [](auto& j) { j["medium"]["g"] = -1.5; });
  scene_with("sigma_negative.json", [](auto& j) { j["medium"]["extinction"] = -0.008; });
  scene_with("size_negative.json", [](auto& j) { j["tank"]["size_mm"][0] = -300; });
  scene_with("size_zero.json", [](auto& j) { j["tank"]["size_mm"][2] = 0; });
  scene_with("outside.json", [](auto& j) { j["source"]["position_mm"] = {0, 150, 400}; });
  scene_with("on_face.json", [](auto& j) { j["source"]["position_mm"] = {0, 150, 0}; });
  scene_with("zero_pixels.json", [](auto& j) { j["camera"]["pixels"] = {0, 48}; });
  scene_with("pitch_negative.json", [](auto& j) { j["camera"]["mm_per_pixel"] = -4.6875; });
  scene_with("giga_pixels.json", [](auto& j) { j["camera"]["pixels"] = {40000, 25000}; j["camera"]["mm_per_pixel"] = 0.0075; });
  scene_with("beyond_buffer.json", [](auto& j) { j["camera"]["pixels"] = {10000, 9000}; j["camera"]["mm_per_pixel"] = 0.03; });
  scene_with("effect_unknown.json", [](auto& j) { j["effects"] = {"single", "fluorescence"}; });
  scene_with("intensity_negative.json", [](auto& j) { j["source"]["intensity"] = -1; });
  scene_with("intensity_1e39.json", [](auto& j) { j["source"]["intensity"] = 1e39; });
  scene_with("intensity_1e44.json", [](auto& j) { j["source"]["intensity"] = 1e44; });
  scene_with("intensity_1e-44.json", [](auto& j) { j["source"]["intensity"] = 1e-44; });
  text("not_sweep.csv", "not,a,sweep\n1,2\n");
  text("not_result.json", R"({"channels": 3})");
  text("bad_catalogue.json", "{bad");
  text("truncated.png", std::string("\x89PNG\r\n\x1a\nxxxx", 12));
  text("points_header.csv", "x,y\n1,2\n");
  text("points_text.csv", "x_mm,y_mm\n1,abc\n");
  text("points_empty.csv", "");
  text("points_axis.csv", "x_mm,y_mm\n0,150\n");
  text("points_off.csv", "x_mm,y_mm\n100,150\n-5,150\n");
  auto render = [](const std::string& scene) {
    return std::vector<std::string>{"render", "DIR/" + scene, "-o", "DIR/out.exr"};
  };
  const std::vector<std::string> out{"DIR/out.exr"};
  const std::vector<std::string> csv{"DIR/out.csv"};
  std::vector<Case> cases = {
      {"scene", "missing file", render("missing.json"), 4, "missing.json: cannot open", out},
      {"scene", "a directory", render("folder.json"), 4, "folder.json: is a directory", out},
      {"scene", "empty file", render("empty.json"), 4, "empty.json: not valid JSON", out},
      {"scene", "not JSON (cut short)", render("not_json.json"), 4, "not_json.json: not valid JSON", out},
      {"scene", "JSON, not an object", render("array.json"), 4, "array.json", out},
      {"scene", "100 000 nested arrays", render("deep.json"), 4, "deep.json", out},
      {"scene", "a number beyond double (1e400)", render("huge_number.json"), 4, "huge_number.json: not valid JSON", out},
      {"scene", "missing key (tank)", render("no_tank.json"), 4, "no_tank.json: tank", out},
      {"scene", "unknown key (medium.albedo)", render("unknown_key.json"), 4, "unknown_key.json: medium.albedo: unknown key", out},
      {"scene", "wrong type (size_mm a string)", render("wrong_type.json"), 4, "wrong_type.json: tank.size_mm: must be an array of 3 numbers", out},
      {"scene", "scattering > extinction", render("beta_gt_sigma.json"), 4, "exceeds extinction", out},
      {"scene", "g = 1", render("g_one.json"), 4, "g_one.json: medium: g", out},
      {"scene", "g = -1.5", render("g_minus.json"), 4, "g_minus.json: medium: g", out},
      {"scene", "negative extinction", render("sigma_negative.json"), 4, "sigma_negative.json: medium: extinction", out},
      {"scene", "negative tank size", render("size_negative.json"), 4, "size_negative.json: tank.size_mm: sizes must be positive", out},
      {"scene", "zero tank depth", render("size_zero.json"), 4, "size_zero.json: tank.size_mm: sizes must be positive", out},
      {"scene", "source outside the tank", render("outside.json"), 4, "outside.json: source.position_mm", out},
      {"scene", "source on the front face", render("on_face.json"), 4, "on_face.json: source.position_mm", out},
      {"scene", "zero pixels", render("zero_pixels.json"), 4, "zero_pixels.json: camera.pixels: must be two positive integers", out},
      {"scene", "negative pixel pitch", render("pitch_negative.json"), 4, "pitch_negative.json: camera.mm_per_pixel: must be positive", out},
      {"scene", "negative intensity", render("intensity_negative.json"), 4, "intensity_negative.json: source.intensity: must be >= 0", out},
      {"scene", "unknown effect", render("effect_unknown.json"), 4, "effect_unknown.json: effects: unknown effect", out},
      {"scene", "intensity 1e39 W/sr, beyond float32, in float32", {"render", "DIR/intensity_1e39.json", "-o", "DIR/out.exr", "--precision", "fp32"}, 2, "intensity_1e39.json: the source's intensity 1e+39 exceeds float32's range", out},
      {"scene", "intensity 1e44 W/sr: radiance beyond the EXR's float32", {"render", "DIR/intensity_1e44.json", "-o", "DIR/out.exr", "--precision", "fp64"}, 2, "pixel values of the rendering exceed float32's range (3.4e38), the EXR's", out},
      {"scene", "intensity 1e-44 W/sr: radiance below float32", render("intensity_1e-44.json"), 0, "intensity_1e-44.json: every pixel of the rendering is 0, its radiance below float32", out},
      {"request", "10^9 pixels (40000 x 25000)", render("giga_pixels.json"), 4, "at most 1e8 are supported", out},
      {"request", "9e7 pixels: a plane beyond one 128 MiB device buffer", render("beyond_buffer.json"), 2, "this device's limit (maxStorageBufferRange)", out, How{{"DILUTE_MAX_BUFFER_BYTES=134217728"}}},
      {"request", "10^12 photons (render)", {"render", "DIR/scene.json", "-o", "DIR/out.exr", "--photons", "1000000000000"}, 2, "--photons must be 1..2^31", out},
      {"request", "10^12 photons (simulate)", {"simulate", "DIR/centre.json", "-o", "DIR/out.csv", "--photons", "1000000000000"}, 2, "photons", csv},
      {"request", "10^9 radial bins (simulate)", {"simulate", "DIR/centre.json", "-o", "DIR/out.csv", "--bins", "1000000000"}, 2, "bins", csv},
      {"request", "a 10^9-point sweep grid", {"sweep", "validity", "--scene", "DIR/centre.json", "--extinction", "0.001:0.04:1000000000", "--absorption", "0", "--g", "0.5", "-o", "DIR/out.csv"}, 2, "2 <= N <= 200", csv},
      {"request", "10^9 noise seeds (sweep accuracy)", {"sweep", "accuracy", "--scene", "DIR/centre.json", "--extinction", "0.01", "--g", "0.5", "--seeds", "1000000000", "-o", "DIR/out.csv"}, 2, "--seeds must be 1..1000", csv},
      {"points", "header not x_mm,y_mm", {"model", "DIR/scene.json", "--points", "DIR/points_header.csv", "-o", "DIR/out.csv"}, 4, "points_header.csv", csv},
      {"points", "a value not a number", {"model", "DIR/scene.json", "--points", "DIR/points_text.csv", "-o", "DIR/out.csv"}, 4, "is not a number", csv},
      {"points", "empty file", {"model", "DIR/scene.json", "--points", "DIR/points_empty.csv", "-o", "DIR/out.csv"}, 4, "points_empty.csv", csv},
      {"points", "a point off the tank's face", {"model", "DIR/scene.json", "--points", "DIR/points_off.csv", "-o", "DIR/out.csv"}, 4, "points_off.csv: point (-5.000000, 150.000000) mm lies off the tank's face", csv},
      {"points", "a point on the source's axis", {"model", "DIR/scene.json", "--points", "DIR/points_axis.csv", "-o", "DIR/out.csv"}, 4, "on the point source's axis", csv},
      {"other inputs", "sweep merge of a CSV that is not a sweep", {"sweep", "merge", "DIR/not_sweep.csv", "-o", "DIR/out.csv"}, 4, "not_sweep.csv: not a sweep CSV", csv},
      {"other inputs", "material save of a JSON that is not a fit result", {"material", "save", "DIR/not_result.json", "--name", "X", "--catalogue", "DIR/out.json"}, 4, "not_result.json: not a dilute fit result", {"DIR/out.json"}},
      {"other inputs", "a user catalogue that is not JSON", {"material", "list"}, 4, "bad_catalogue.json: not valid JSON", {}, How{{"DILUTE_MATERIALS=" + path("bad_catalogue.json")}}},
      {"other inputs", "a material that does not exist", {"material", "show", "no such thing"}, 4, "no material \"no such thing\"", {}},
      {"full transport", "a source on the side wall: no disc around it on the face", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--transport", "full"}, 4, "img.exr: the full-transport fit uses pixels within the largest disc", {"DIR/out.json"}},
      {"full transport", "a method other than Levenberg-Marquardt", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--transport", "full", "--method", "paper"}, 2, "Levenberg-Marquardt only", {"DIR/out.json"}},
      {"full transport", "100 photons per evaluation", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--transport", "full", "--photons", "100"}, 2, "--photons", {"DIR/out.json"}},
      {"full transport", "pixel blocks below 16 pixels (--max-pixels 8)", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--transport", "full", "--max-pixels", "8"}, 2, "--max-pixels", {"DIR/out.json"}},
      {"other inputs", "a PNG mask cut short", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json", "--mask", "DIR/truncated.png"}, 4, "truncated.png: cannot read the PNG mask", {"DIR/out.json"}},
      {"command line", "unknown option", {"render", "DIR/scene.json", "-o", "DIR/out.exr", "--colour", "blue"}, 2, "--colour", out},
      {"command line", "Gaussian noise beyond float32 (sd 1e300)", {"render", "DIR/scene.json", "-o", "DIR/out.exr", "--noise", "gaussian:1e300"}, 2, "--noise gaussian:1e300: the noisy image exceeds float32's range", out},
      {"command line", "unknown noise model", {"render", "DIR/scene.json", "-o", "DIR/out.exr", "--noise", "laser:3"}, 2, "--noise", out},
      {"command line", "no subcommand", {}, 2, "subcommand", out},
  };
  check_doc_section("inputs", run_cases(cases));
}

TEST_F(Robustness, FaultsOfDeviceDiskAndInterrupts) {
  fs::create_directories(dir / "readonly");
  fs::permissions(dir / "readonly", fs::perms::owner_read | fs::perms::owner_exec | fs::perms::group_read |
                                        fs::perms::group_exec | fs::perms::others_read | fs::perms::others_exec);
  text("keep.exr", "an earlier result that a failed run must leave as it was\n");
  const std::string no_icd = "VK_ICD_FILENAMES=/nonexistent.json", no_drv = "VK_DRIVER_FILES=/nonexistent.json";
  const std::vector<std::string> out{"DIR/out.exr"};
  const std::vector<std::string> fit_out{"DIR/out.json"};
  const std::vector<std::string> render{"render", "DIR/scene.json", "-o", "DIR/out.exr"};
  const std::vector<std::string> fit{"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/out.json"};
  // A fit of 256 x 192 pixels: still running half a second after it starts.
  scene_with("scene256.json", [](auto& j) { j["camera"]["pixels"] = {256, 192}, j["camera"]["mm_per_pixel"] = 1.171875; });
  {
    nlohmann::json j = nlohmann::json::parse(slurp(dir / "scene256.json"));
    j.erase("medium");
    text("start256.json", j.dump());
    ASSERT_EQ(run({"render", path("scene256.json"), "-o", path("img256.exr")}, {}, dir).code, 0);
  }
  // Nelder-Mead: hundreds of evaluations, seconds even where the driver is fast.
  const std::vector<std::string> long_fit{"fit", "DIR/img256.exr", "--scene", "DIR/start256.json", "-o", "DIR/out.json",
                                          "--method", "nelder-mead"};
  // Long enough to be interrupted in the middle whatever the machine's load (tens of seconds).
  // (200 points x 2^31 photons: minutes even on a large GPU)
  const std::vector<std::string> long_sweep{"sweep", "validity", "--scene", "DIR/centre.json", "--extinction", "0.001:0.04:200",
                                            "--absorption", "0", "--g", "0.5", "--photons", "2147483648", "-o", "DIR/out.csv"};
  const std::vector<std::string> long_render{"render", "DIR/multiple.json", "-o", "DIR/out.exr", "--photons", "2147483648"};
  // The same sweep writing into a missing directory: refused before the work (were it checked
  // only at the write, this case would run for hours and the test time out).
  std::vector<std::string> long_sweep_nodir = long_sweep;
  long_sweep_nodir.back() = "DIR/nodir/out.csv";
  std::vector<Case> cases = {
      {"device", "no Vulkan driver installed", render, 3, "Vulkan", out, How{{no_icd, no_drv}}},
      {"device", "--device out of range", {"render", "DIR/scene.json", "-o", "DIR/out.exr", "--device", "99"}, 3, "--device 99", out},
      {"device", "device lost during a render (injected)", render, 1, "the Vulkan device was lost", out, How{{"DILUTE_FAULT=device-lost"}}},
      {"device", "device lost during a fit (injected)", fit, 1, "the Vulkan device was lost", fit_out, How{{"DILUTE_FAULT=device-lost"}}},
      {"device", "out of device memory (injected)", render, 1, "out of device memory", out, How{{"DILUTE_FAULT=device-oom"}}},
      {"host", "out of host memory (injected)", fit, 1, "out of host memory", fit_out, How{{"DILUTE_FAULT=host-oom"}}},
      {"output", "directory missing", {"render", "DIR/scene.json", "-o", "DIR/nodir/out.exr"}, 5, "does not exist", {"DIR/nodir/out.exr"}},
      {"output", "directory missing, before an hours-long sweep", long_sweep_nodir, 5, "does not exist", {"DIR/nodir/out.csv"}},
      {"output", "directory read-only (run as an unprivileged user)", {"render", "DIR/scene.json", "-o", "DIR/readonly/out.exr"}, 5, "readonly/out.exr: output directory", {"DIR/readonly/out.exr"}, How{{}, -1, -1, SIGINT, true}},
      {"output", "the path is a directory", {"render", "DIR/scene.json", "-o", "DIR/readonly"}, 5, "readonly: is a directory", {}},
      {"output", "disk full part-way (file-size limit 4 kB)", render, 5, "out.exr: cannot write", out, How{{}, 4096}},
      {"output", "disk full part-way, an earlier result in place", {"render", "DIR/scene.json", "-o", "DIR/keep.exr"}, 5, "keep.exr: cannot write", {}, How{{}, 4096}},
      {"output", "the output is the input", {"fit", "DIR/img.exr", "--scene", "DIR/start.json", "-o", "DIR/img.exr"}, 2, "img.exr: is an input of this command", {}},
      {"interrupt", "SIGINT during a sweep", long_sweep, 130, "interrupted", {"DIR/out.csv"}, How{{}, -1, 4.0, SIGINT}},
      {"interrupt", "SIGTERM during a Monte Carlo render", long_render, 130, "interrupted", out, How{{}, -1, 2.0, SIGTERM}},
      {"interrupt", "SIGINT during a Nelder-Mead fit (256 x 192)", long_fit, 130, "interrupted", fit_out, How{{}, -1, 0.5, SIGINT}},
  };
  check_doc_section("faults", run_cases(cases));
}

// Sizes beyond one device buffer: a 6000 x 4000 float RGB photograph (288 MB; one channel
// plane 96 MB, the per-pixel line buffers GBs) renders and fits; lines are traced in chunks
// that give the same numbers, bit for bit, as one buffer.
TEST_F(Robustness, LargeImagesAndSmallDeviceBuffers) {
  scene_with("full_frame.json", [](auto& j) {
    j["source"]["position_mm"] = {150, 150, 125};
    j["camera"]["pixels"] = {6000, 4000};
    j["camera"]["mm_per_pixel"] = 0.05;
  });
  {
    nlohmann::json j = nlohmann::json::parse(slurp(dir / "full_frame.json"));
    j.erase("medium");
    text("full_frame_start.json", j.dump());
  }
  std::string points = "x_mm,y_mm\n";
  for (int k = 0; k < 5000; ++k) points += std::to_string(1 + 0.05 * k) + "," + std::to_string(150 + 0.01 * k) + "\n";
  text("many_points.csv", points);
  scene_with("fine_pitch.json", [](auto& j) { j["camera"]["mm_per_pixel"] = 0.5; });  // every footprint supersampled
  const How small{{"DILUTE_MAX_BUFFER_BYTES=65536"}};
  std::vector<Case> cases = {
      {"size", "6000 x 4000 render (radial path)", {"render", "DIR/full_frame.json", "-o", "DIR/full.exr"}, 0, "", {"DIR/full.exr"}},
      {"size", "6000 x 4000 float RGB photograph fitted", {"fit", "DIR/full.exr", "--scene", "DIR/full_frame_start.json", "-o", "DIR/full.json"}, 0, "pixels used", {"DIR/full.json"}},
      {"size", "5000 points, one buffer", {"model", "DIR/scene.json", "--points", "DIR/many_points.csv", "--precision", "fp64", "-o", "DIR/points_one.csv"}, 0, "", {"DIR/points_one.csv"}},
      {"size", "5000 points, a device with 64 kB buffers (chunks)", {"model", "DIR/scene.json", "--points", "DIR/many_points.csv", "--precision", "fp64", "-o", "DIR/points_chunked.csv"}, 0, "", {"DIR/points_chunked.csv"}, small},
      {"size", "per-pixel render, every pixel supersampled, one buffer", {"render", "DIR/fine_pitch.json", "--path", "pixel", "-o", "DIR/pixel_one.exr"}, 0, "", {"DIR/pixel_one.exr"}},
      {"size", "the same, a device with 64 kB buffers (chunks)", {"render", "DIR/fine_pitch.json", "--path", "pixel", "-o", "DIR/pixel_chunked.exr"}, 0, "", {"DIR/pixel_chunked.exr"}, small},
      {"size", "64 x 48 render, a device with 4 kB buffers (its radial profile does not fit)", {"render", "DIR/scene.json", "-o", "DIR/tiny.exr"}, 2, "this device's limit", {"DIR/tiny.exr"}, How{{"DILUTE_MAX_BUFFER_BYTES=4096"}}},
  };
  check_doc_section("sizes", run_cases(cases));
  const auto full = fitted_sigma(path("full.json"));
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(full[c], 0.008, 0.008 * 1e-3) << "channel " << c;
  EXPECT_EQ(slurp(dir / "points_one.csv"), slurp(dir / "points_chunked.csv"));
  const auto a = dilute::read_rgb_exr(path("pixel_one.exr")), b = dilute::read_rgb_exr(path("pixel_chunked.exr"));
  for (int c = 0; c < 3; ++c) EXPECT_EQ(a.channel[c], b.channel[c]);
}

}  // namespace
