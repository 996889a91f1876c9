#include "exr_io.h"

#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImfOutputFile.h>
#include <ImfStringAttribute.h>
#include <ImfTestFile.h>
#include <ImathBox.h>

#include <filesystem>

#include "atomic_file.h"
#include "errors.h"

namespace dilute {

namespace {
const char* kNames[3] = {"R", "G", "B"};
}

void write_rgb_exr(const std::string& path, const RgbImage& img, const RgbImage* se, const std::string& comments) {
  write_atomically(path, [&](const std::string& temp) {
    Imf::Header header(img.width, img.height);
    for (const char* n : kNames) header.channels().insert(n, Imf::Channel(Imf::FLOAT));
    if (se)
      for (const char* n : kNames) header.channels().insert(std::string("se.") + n, Imf::Channel(Imf::FLOAT));
    if (!comments.empty()) header.insert("comments", Imf::StringAttribute(comments));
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

RgbImage read_rgb_exr(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw InputError(path + ": no such file");
  bool tiled = false;
  if (!Imf::isOpenExrFile(path.c_str(), tiled)) throw InputError(path + ": not an OpenEXR file");
  try {
    Imf::InputFile file(path.c_str());
    const Imath::Box2i dw = file.header().dataWindow();
    RgbImage img;
    img.width = dw.max.x - dw.min.x + 1;
    img.height = dw.max.y - dw.min.y + 1;
    if (img.width <= 0 || img.height <= 0 || double(img.width) * img.height > 1e8)
      throw InputError(path + ": unsupported image size");
    for (const char* n : kNames)
      if (!file.header().channels().findChannel(n))
        throw InputError(path + ": has no " + std::string(n) + " channel (needs R, G and B)");
    Imf::FrameBuffer fb;
    const size_t n = size_t(img.width) * img.height;
    for (int c = 0; c < 3; ++c) {
      img.channel[c].assign(n, 0.0f);
      char* base = (char*)(img.channel[c].data() - dw.min.x - size_t(dw.min.y) * img.width);
      fb.insert(kNames[c], Imf::Slice(Imf::FLOAT, base, sizeof(float), sizeof(float) * size_t(img.width)));
    }
    file.setFrameBuffer(fb);
    file.readPixels(dw.min.y, dw.max.y);
    return img;
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    throw InputError(path + ": cannot read the OpenEXR file (" + std::string(e.what()) + ")");
  }
}

}  // namespace dilute
