#include "exr_io.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <ImfStringAttribute.h>
#include <ImfTestFile.h>
#include <ImfInputPart.h>
#include <ImfMultiPartInputFile.h>
#include <ImfPartType.h>
#include <ImfStdIO.h>
#include <ImfThreading.h>
#include <ImathBox.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <span>
#include <stdexcept>

#include "atomic_file.h"
#include "errors.h"

namespace dilute {

namespace {
const char* kNames[3] = {"R", "G", "B"};
}

void write_rgb_exr(const std::string& path, const RgbImage& img, const RgbImage* se, const std::string& comments,
                   const std::string& effects) {
  write_atomically(path, [&](const std::string& temp) {
    Imf::Header header(img.width, img.height);
    for (const char* n : kNames) header.channels().insert(n, Imf::Channel(Imf::FLOAT));
    if (se)
      for (const char* n : kNames) header.channels().insert(std::string("se.") + n, Imf::Channel(Imf::FLOAT));
    if (!comments.empty()) header.insert("comments", Imf::StringAttribute(comments));
    if (!effects.empty()) header.insert(kEffectsAttribute, Imf::StringAttribute(effects));
    Imf::OutputFile file(temp.c_str(), header);
    Imf::FrameBuffer fb;
    for (int c = 0; c < 3; ++c) {
      fb.insert(kNames[c], Imf::Slice(Imf::FLOAT, (char*)img.channel[c].data(), sizeof(float),
                                      sizeof(float) * size_t(img.width)));
      if (se)
        fb.insert(std::string("se.") + kNames[c], Imf::Slice(Imf::FLOAT, (char*)se->channel[c].data(), sizeof(float),
                                                              sizeof(float) * size_t(img.width)));
    }
    file.setFrameBuffer(fb);
    file.writePixels(img.height);
  });
}

namespace {

// An in-memory OpenEXR stream (the fuzzer's input, or bytes already read); reads past the end throw.
class MemoryStream : public Imf::IStream {
 public:
  MemoryStream(std::span<const uint8_t> bytes, const std::string& name) : Imf::IStream(name.c_str()), bytes_(bytes) {}
  bool read(char c[], int n) override {
    if (n < 0 || pos_ > bytes_.size() || uint64_t(n) > bytes_.size() - pos_)
      throw std::runtime_error("the file ends early (truncated?)");
    std::memcpy(c, bytes_.data() + pos_, size_t(n));
    pos_ += uint64_t(n);
    return pos_ < bytes_.size();
  }
  uint64_t tellg() override { return pos_; }
  void seekg(uint64_t pos) override { pos_ = pos; }
  void clear() override {}

 private:
  std::span<const uint8_t> bytes_;
  uint64_t pos_ = 0;
};

// Bytes from a file, fit for a one-line message: control and non-ASCII bytes become '?'.
std::string printable(std::string s) {
  for (char& ch : s)
    if (uint8_t(ch) < 0x20 || uint8_t(ch) >= 0x7f) ch = '?';
  if (s.size() > 64) s = s.substr(0, 64) + "...";
  return s;
}

// Library messages can span lines; the command line prints one.
std::string one_line(std::string s) {
  for (char& ch : s)
    if (uint8_t(ch) < 0x20 || ch == 0x7f) ch = ' ';  // line breaks, and terminal escapes a file name could carry
  if (s.size() > 300) s = s.substr(0, 300) + "...";
  return s;
}

std::string fmt_pixels(double n) { return std::to_string((long long)n); }

std::string channel_names(const Imf::ChannelList& list) {
  std::string names;
  for (auto it = list.begin(); it != list.end(); ++it) names += (names.empty() ? "" : ", ") + printable(it.name());
  return names.empty() ? "none" : names;
}

bool has_rgb(const Imf::Header& h) {
  for (const char* n : kNames)
    if (!h.channels().findChannel(n)) return false;
  return true;
}

// Walks the headers' attribute lists (name, type, int32 size, value) the way OpenEXR will
// read them, and refuses a header whose values claim more bytes than the file holds or whose
// declared sizes disagree with their types: OpenEXR allocates what an attribute claims before
// reading it, and its readers of fixed-size types and channel lists ignore the declared size
// (the fuzzer found a 300-byte file that made it allocate 1.7 GB). Valid files always agree.
void check_attribute_sizes(Imf::IStream& stream, uint64_t total, const std::string& origin) {
  auto fail = [&](const std::string& what) { throw InputError(origin + ": damaged header (" + what + ")"); };
  auto read = [&](char* out, uint64_t n) {
    if (stream.tellg() > total || n > total - stream.tellg()) fail("it ends inside the header");
    stream.read(out, int(n));
  };
  auto read_name = [&](std::string& name) {
    name.clear();
    for (char c;;) {
      read(&c, 1);
      if (c == 0) return;
      if (name.size() >= 255) fail("a name longer than 255 bytes");
      name += c;
    }
  };
  // Names come from the file: shown in a one-line message, control bytes are not.
  auto shown = [](std::string n) { return printable(std::move(n)); };
  auto read_int = [&] {
    unsigned char b[4];
    read(reinterpret_cast<char*>(b), 4);
    return int32_t(uint32_t(b[0]) | uint32_t(b[1]) << 8 | uint32_t(b[2]) << 16 | uint32_t(b[3]) << 24);
  };
  // The value sizes OpenEXR's readers consume whatever the declared size says.
  static const std::map<std::string, int> fixed = {
      {"box2i", 16}, {"box2f", 16}, {"chromaticities", 32}, {"compression", 1}, {"double", 8},
      {"envmap", 1}, {"float", 4}, {"int", 4}, {"keycode", 28}, {"lineOrder", 1}, {"m33f", 36},
      {"m33d", 72}, {"m44f", 64}, {"m44d", 128}, {"rational", 8}, {"tiledesc", 9}, {"timecode", 8},
      {"v2i", 8}, {"v2f", 8}, {"v2d", 16}, {"v3i", 12}, {"v3f", 12}, {"v3d", 24}, {"deepImageState", 1}};
  char magic_version[8];
  read(magic_version, 8);
  // The version field: a little-endian int, the format version in its low byte, flags above.
  const uint32_t version = uint32_t(uint8_t(magic_version[4])) | uint32_t(uint8_t(magic_version[5])) << 8 |
                           uint32_t(uint8_t(magic_version[6])) << 16 | uint32_t(uint8_t(magic_version[7])) << 24;
  const bool multipart = version & 0x1000;  // headers follow each other; an empty one ends the list
  for (int part = 0;; ++part) {
    std::string name, type;
    read_name(name);
    if (name.empty()) {
      if (!multipart || part > 0) return;  // single part: its header ended; multipart: the list ended
      fail("an empty header");
    }
    for (; !name.empty(); read_name(name)) {
      read_name(type);
      const int32_t size = read_int();
      const std::string what = "attribute \"" + shown(name) + "\" of type " + shown(type);
      if (size < 0 || stream.tellg() > total || uint64_t(size) > total - stream.tellg())
        fail(what + " claims " + std::to_string(size) + " bytes, more than the file holds");
      const uint64_t end = stream.tellg() + uint64_t(size);
      if (auto f = fixed.find(type); f != fixed.end()) {
        if (size != f->second) fail(what + " declares " + std::to_string(size) + " bytes, its type has " + std::to_string(f->second));
      } else if (type == "chlist") {  // records until an empty name: they must fill the size
        std::string channel;
        for (read_name(channel); !channel.empty(); read_name(channel)) {
          char record[16];
          read(record, 16);
        }
        if (stream.tellg() != end) fail(what + ": its channel records do not fill its declared size");
      } else if (type == "floatvector") {  // whole floats only: a remainder would be the next name
        if (size % 4 != 0) fail(what + " declares " + std::to_string(size) + " bytes, not whole floats");
      } else if (type == "stringvector") {  // length-prefixed strings that must end at its size
        while (stream.tellg() < end) {
          if (end - stream.tellg() < 4) fail(what + ": a string length runs past its size");
          const int32_t length = read_int();
          if (length < 0 || uint64_t(length) > end - stream.tellg()) fail(what + ": a string runs past its size");
          stream.seekg(stream.tellg() + uint64_t(length));
        }
      } else if (type == "idmanifest") {  // an int, then the compressed manifest
        if (size < 4) fail(what + " declares " + std::to_string(size) + " bytes, fewer than its header");
      } else if (type == "preview") {  // width, height, then 4 bytes a pixel
        const uint32_t w = uint32_t(read_int()), h = uint32_t(read_int());
        // In double: w x h x 4 can exceed int64 (UBSan under the fuzzer); exact below 2^53.
        if (8.0 + 4.0 * double(w) * double(h) != double(size)) fail(what + ": " + std::to_string(w) + " x " + std::to_string(h) + " does not fit its size");
      }
      stream.seekg(end);
    }
    if (!multipart) return;
  }
}

// The header's kEffectsAttribute: a comma-separated list of known effects, or nothing (a value
// of another form is ignored: a photograph's header edited by hand must not make the fit drop
// its higher orders on a guess).
std::optional<std::string> rendered_effects(const Imf::Header& h, const std::string& origin, std::vector<std::string>* warnings) {
  if (h.find(kEffectsAttribute) == h.end()) return std::nullopt;
  const auto* text = h.findTypedAttribute<Imf::StringAttribute>(kEffectsAttribute);
  bool ok = text != nullptr && !text->value().empty();
  if (ok) {
    const std::string& v = text->value();
    for (size_t start = 0; ok && start <= v.size();) {
      const size_t end = std::min(v.find(',', start), v.size());
      const std::string token = v.substr(start, end - start);
      ok = token == "single" || token == "direct" || token == "multiple";
      start = end + 1;
    }
  }
  if (!ok) {
    if (warnings)
      warnings->push_back(origin + ": its \"" + kEffectsAttribute + "\" header attribute is not a list of single, direct, "
                          "multiple (ignored: taken as a photograph, which holds every order)");
    return std::nullopt;
  }
  return text->value();
}

// Every layout OpenEXR reads (scan lines or tiles, one part or several); the part with R, G
// and B is the image. Checked before any pixel memory is allocated.
RgbImage read_rgb(Imf::IStream& stream, uint64_t total_bytes, const std::string& origin, std::vector<std::string>* warnings,
                  double max_pixels, std::optional<std::string>* effects = nullptr) {
  // OpenEXR sizes its offset tables and tile buffers from the header before we see it: its
  // own sanity check bounds them (a damaged header must not allocate gigabytes).
  const int side = int(std::min(1e5, max_pixels)), tile = int(std::min(4096.0, std::sqrt(max_pixels)));
  Imf::Header::setMaxImageSize(side, side);
  Imf::Header::setMaxTileSize(tile, tile);
  bool tiled = false, deep = false, multipart = false;
  if (total_bytes < 8 || !Imf::isOpenExrFile(stream, tiled, deep, multipart))
    throw InputError(origin + ": not an OpenEXR file");
  stream.seekg(0);
  check_attribute_sizes(stream, total_bytes, origin);
  stream.seekg(0);
  Imf::MultiPartInputFile file(stream, Imf::globalThreadCount(), /*reconstructChunkOffsetTable=*/false);
  std::vector<int> rgb_parts;
  int deep_rgb = 0;
  for (int p = 0; p < file.parts(); ++p) {
    const Imf::Header& h = file.header(p);
    if (!has_rgb(h)) continue;
    if (h.hasType() && Imf::isDeepData(h.type())) ++deep_rgb;
    else rgb_parts.push_back(p);
  }
  if (rgb_parts.empty()) {
    if (deep_rgb) throw InputError(origin + ": holds deep data (samples per pixel), not a flat image");
    const Imf::ChannelList& ch = file.header(0).channels();
    const bool luminance = ch.findChannel("Y") != nullptr;
    throw InputError(origin + ": has no R, G and B channels (it has " + channel_names(ch) +
                     (luminance ? "; a luminance image: the fit needs colour channels R, G and B" : "") + ")");
  }
  if (rgb_parts.size() > 1)
    throw InputError(origin + ": " + std::to_string(rgb_parts.size()) +
                     " of its parts have R, G and B channels; save the image to fit as a file of its own");
  const int part = rgb_parts[0];
  const Imf::Header& h = file.header(part);
  const Imath::Box2i dw = h.dataWindow(), disp = h.displayWindow();
  const int64_t w = int64_t(dw.max.x) - dw.min.x + 1, ht = int64_t(dw.max.y) - dw.min.y + 1;
  if (w <= 0 || ht <= 0 || double(w) * double(ht) > max_pixels)
    throw InputError(origin + ": unsupported image size " + std::to_string(w) + " x " + std::to_string(ht) +
                     " (at most " + fmt_pixels(max_pixels) + " pixels)");
  // Read as scan lines, a tiled part buffers a whole row of tiles first.
  if (h.hasTileDescription() && double(w) * double(h.tileDescription().ySize) > max_pixels)
    throw InputError(origin + ": tiles of " + std::to_string(h.tileDescription().ySize) + " rows across " +
                     std::to_string(w) + " pixels exceed the largest image read (" + fmt_pixels(max_pixels) + " pixels)");
  if (dw != disp)
    throw InputError(origin + ": its data window (" + std::to_string(w) + " x " + std::to_string(ht) +
                     " pixels) is not its display window: a crop, not the camera's whole frame");
  for (const char* n : kNames) {
    const Imf::Channel* c = h.channels().findChannel(n);
    if (c->type == Imf::UINT)
      throw InputError(origin + ": channel " + n + " holds unsigned integers (ids, not radiance); needs half or float");
    if (c->xSampling != 1 || c->ySampling != 1)
      throw InputError(origin + ": channel " + n + " is subsampled; needs one sample per pixel");
  }
  if (effects) *effects = rendered_effects(h, origin, warnings);
  Imf::InputPart in(file, part);
  RgbImage img;
  img.width = int(w);
  img.height = int(ht);
  Imf::FrameBuffer fb;
  const size_t n = size_t(w) * size_t(ht);
  for (int c = 0; c < 3; ++c) {
    img.channel[c].assign(n, 0.0f);
    fb.insert(kNames[c], Imf::Slice::Make(Imf::FLOAT, img.channel[c].data(), dw, sizeof(float), sizeof(float) * size_t(w)));
  }
  in.setFrameBuffer(fb);
  in.readPixels(dw.min.y, dw.max.y);
  for (int c = 0; c < 3; ++c) img.half[c] = h.channels().findChannel(kNames[c])->type == Imf::HALF;
  // Half floats keep 11 bits only down to 6.1e-5; below they lose precision fast (a fit of
  // physical radiances stored so moved sigma by 4 % in the robustness test).
  for (int c = 0; c < 3 && warnings; ++c) {
    if (h.channels().findChannel(kNames[c])->type != Imf::HALF) continue;
    size_t positive = 0, subnormal = 0;
    for (float v : img.channel[c])
      if (v > 0 && std::isfinite(v)) ++positive, subnormal += v < 6.103515625e-05f;
    if (subnormal > positive / 100)
      warnings->push_back(origin + ": channel " + kNames[c] + " is half float and " +
                          std::to_string(int(std::round(100.0 * double(subnormal) / double(positive)))) +
                          " % of its positive pixels lie below half's normal range (6.1e-5), with fewer than 11 bits: "
                          "scale the image before saving it as half, or save float");
  }
  return img;
}

}  // namespace

RgbImage read_rgb_exr(const std::string& path, std::vector<std::string>* warnings, std::optional<std::string>* effects) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(path + ": no such file");
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(path + ": is not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the file");
  try {
    Imf::StdIFStream stream(in, path.c_str());
    return read_rgb(stream, std::filesystem::file_size(path), path, warnings, kMaxImagePixels, effects);
  } catch (const Error&) {
    throw;
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(path + ": cannot read the OpenEXR file (" + one_line(e.what()) + ")");
  }
}

RgbImage read_rgb_exr_bytes(std::span<const uint8_t> bytes, const std::string& origin, double max_pixels) {
  try {
    MemoryStream stream(bytes, origin);
    std::optional<std::string> effects;  // read as from a file (the fuzzer's entry point reaches it)
    return read_rgb(stream, bytes.size(), origin, nullptr, max_pixels, &effects);
  } catch (const Error&) {
    throw;
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(origin + ": cannot read the OpenEXR file (" + one_line(e.what()) + ")");
  }
}

}  // namespace dilute
