#include "scene.h"

#include <algorithm>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "material_catalogue.h"

namespace dilute {

using nlohmann::json;

namespace {

std::string fmt_num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

// Reads one JSON object, tracking its keys so that unknown ones are reported.
class ObjectReader {
 public:
  ObjectReader(const json& j, std::string path, const std::string& origin) : j_(j), path_(std::move(path)), origin_(origin) {
    if (!j.is_object()) fail("must be an object");
  }
  [[noreturn]] void fail(const std::string& what, const std::string& key = "") const {
    std::string where = path_.empty() ? key : (key.empty() ? path_ : path_ + "." + key);
    throw InputError(origin_ + ": " + (where.empty() ? "" : where + ": ") + what);
  }
  bool has(const std::string& key) {
    known_.insert(key);
    return j_.contains(key);
  }
  const json& get(const std::string& key) {
    if (!has(key)) fail("missing (required)", key);
    return j_.at(key);
  }
  double number(const std::string& key) {
    const json& v = get(key);
    if (!v.is_number()) fail("must be a number, got " + std::string(v.type_name()), key);
    double d = v.get<double>();
    if (!std::isfinite(d)) fail("must be finite", key);
    return d;
  }
  int integer(const std::string& key, const json& v) {
    if (!v.is_number_integer()) fail("must be an integer, got " + std::string(v.type_name()), key);
    auto i = v.get<long long>();
    if (i < -(1LL << 30) || i > (1LL << 30)) fail("is out of range: " + std::to_string(i), key);
    return int(i);
  }
  std::string string(const std::string& key) {
    const json& v = get(key);
    if (!v.is_string()) fail("must be a string, got " + std::string(v.type_name()), key);
    return v.get<std::string>();
  }
  template <size_t N>
  std::array<double, N> numbers(const std::string& key) {
    const json& v = get(key);
    if (!v.is_array() || v.size() != N) fail("must be an array of " + std::to_string(N) + " numbers", key);
    std::array<double, N> out{};
    for (size_t i = 0; i < N; ++i) {
      if (!v[i].is_number()) fail("must be an array of " + std::to_string(N) + " numbers", key);
      out[i] = v[i].get<double>();
      if (!std::isfinite(out[i])) fail("must be finite", key);
    }
    return out;
  }
  // A number (same for the three colour channels) or [r, g, b].
  Rgb rgb(const std::string& key) {
    const json& v = get(key);
    if (v.is_number()) {
      double d = v.get<double>();
      if (!std::isfinite(d)) fail("must be finite", key);
      return {d, d, d};
    }
    if (v.is_array() && v.size() == 3) return numbers<3>(key);
    fail("must be a number or an array of 3 numbers (R, G, B)", key);
  }
  template <size_t N>
  std::array<int, N> integers(const std::string& key) {
    const json& v = get(key);
    if (!v.is_array() || v.size() != N) fail("must be an array of " + std::to_string(N) + " integers", key);
    std::array<int, N> out{};
    for (size_t i = 0; i < N; ++i) out[i] = integer(key, v[i]);
    return out;
  }
  void finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!known_.count(it.key())) fail("unknown key (known: " + known_list() + ")", it.key());
  }
  const std::string& path() const { return path_; }

 private:
  std::string known_list() const {
    std::string s;
    for (auto& k : known_) s += (s.empty() ? "" : ", ") + k;
    return s;
  }
  const json& j_;
  std::string path_;
  const std::string& origin_;
  std::set<std::string> known_;
};

const char* kChannel[3] = {"R", "G", "B"};

Medium read_medium(ObjectReader& r) {
  if (r.has("material")) {  // a catalogue medium at a concentration
    const std::string name = r.string("material");
    auto all = catalogue();
    const Material* mat;
    try {
      mat = &find_material(all, name);
    } catch (const InputError& e) {
      r.fail(e.what(), "material");
    }
    double fraction = measured_fraction(*mat);
    if (r.has("volume_ml") && r.has("fraction")) r.fail("give volume_ml or fraction, not both");
    if (r.has("volume_ml")) {
      double v = r.number("volume_ml");
      if (!(v > 0 && v <= kTankLitres * 1000)) r.fail("must be in (0, 23000] ml (the tank holds 23 l)", "volume_ml");
      fraction = v / (kTankLitres * 1000);
    } else if (r.has("fraction")) {
      fraction = r.number("fraction");
      if (!(fraction > 0 && fraction <= 1)) r.fail("must be in (0, 1]", "fraction");
    }
    r.finish();
    return at_fraction(*mat, fraction).medium();
  }
  Medium m;
  m.extinction = r.rgb("extinction");
  m.scattering = r.rgb("scattering");
  m.g = r.rgb("g");
  r.finish();
  return m;
}

}  // namespace

bool Emission::uniform() const {
  for (double c : coefficients)
    if (c != 0) return false;
  return true;
}

bool Emission::symmetric_about_z() const {
  return uniform() || (axis[0] == 0 && axis[1] == 0);
}

bool Scene::symmetric() const {
  return source.kind == Source::Kind::Point || source.emission.symmetric_about_z();
}

double Scene::face_disc_radius_mm() const {
  const auto& sp = source.position_mm;
  return std::min({sp[0], sp[1], tank.size_mm[0] - sp[0], tank.size_mm[1] - sp[1]});
}

double Scene::pixel_distance_to_source_mm(int i, int j) const {
  const double p = camera.mm_per_pixel, x0 = camera.origin_mm[0] + i * p, y0 = camera.origin_mm[1] + j * p;
  const auto& sp = source.position_mm;
  return std::hypot(std::max({x0 - sp[0], sp[0] - (x0 + p), 0.0}), std::max({y0 - sp[1], sp[1] - (y0 + p), 0.0}));
}

const Medium& Scene::require_medium() const {
  if (!medium) throw InputError(origin + ": medium: missing (required to evaluate the model)");
  return *medium;
}

void validate_medium(const Medium& m, const std::string& where) {
  for (int c = 0; c < 3; ++c) {
    auto bad = [&](const std::string& what) {
      throw InputError(where + ": " + what + " (channel " + kChannel[c] + ")");
    };
    if (m.extinction[c] < 0) bad("extinction must be >= 0, got " + fmt_num(m.extinction[c]));
    if (m.scattering[c] < 0) bad("scattering must be >= 0, got " + fmt_num(m.scattering[c]));
    if (m.scattering[c] > m.extinction[c])
      bad("scattering " + fmt_num(m.scattering[c]) + " exceeds extinction " + fmt_num(m.extinction[c]) +
          " (beta <= sigma)");
    if (!(std::abs(m.g[c]) < 1)) bad("g must satisfy |g| < 1, got " + fmt_num(m.g[c]));
    if (m.extinction[c] > 10) bad("extinction " + fmt_num(m.extinction[c]) + " mm^-1 is beyond any dilution (max 10)");
  }
}

Scene parse_scene(const json& j, const std::string& origin) {
  Scene s;
  s.origin = origin;
  ObjectReader top(j, "", origin);

  {
    ObjectReader r(top.get("tank"), "tank", origin);
    s.tank.size_mm = r.numbers<3>("size_mm");
    for (double v : s.tank.size_mm)
      if (!(v > 0) || v > 1e5) r.fail("sizes must be positive and at most 100 m, got " + fmt_num(v), "size_mm");
    r.finish();
  }
  {
    ObjectReader r(top.get("source"), "source", origin);
    std::string kind = r.string("kind");
    if (kind == "point") s.source.kind = Source::Kind::Point;
    else if (kind == "sphere") s.source.kind = Source::Kind::Sphere;
    else r.fail("must be \"point\" or \"sphere\", got \"" + kind + "\"", "kind");
    s.source.position_mm = r.numbers<3>("position_mm");
    s.source.intensity = r.rgb("intensity");
    for (double v : s.source.intensity)
      if (!(v >= 0)) r.fail("must be >= 0, got " + fmt_num(v), "intensity");
    const bool sphere = s.source.kind == Source::Kind::Sphere;
    if (sphere) {
      s.source.radius_mm = r.number("radius_mm");
      if (!(s.source.radius_mm > 0)) r.fail("must be positive, got " + fmt_num(s.source.radius_mm), "radius_mm");
      if (r.has("samples")) {
        s.source.samples = r.integers<2>("samples");
        if (s.source.samples[0] < 1 || s.source.samples[0] > 64 || s.source.samples[1] < 1 ||
            s.source.samples[1] > 128)
          r.fail("must be [n, m] with 1 <= n <= 64 and 1 <= m <= 128", "samples");
      }
      if (r.has("emission")) {
        ObjectReader e(r.get("emission"), "source.emission", origin);
        if (e.has("axis")) {
          auto a = e.numbers<3>("axis");
          double n = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
          if (!(n > 0)) e.fail("must be a non-zero vector", "axis");
          s.source.emission.axis = {a[0] / n, a[1] / n, a[2] / n};
        }
        const json& c = e.get("coefficients");
        if (!c.is_array() || c.size() > 4) e.fail("must be an array of at most 4 numbers", "coefficients");
        for (auto& v : c) {
          if (!v.is_number() || !std::isfinite(v.get<double>())) e.fail("must be an array of numbers", "coefficients");
          s.source.emission.coefficients.push_back(v.get<double>());
        }
        for (int k = 0; k <= 200; ++k) {  // L must stay positive over the bulb
          double mu = -1 + k / 100.0, sum = 1, mk = 1;
          for (double cf : s.source.emission.coefficients) sum += cf * (mk *= mu);
          if (!(sum > 0)) e.fail("emission 1 + sum c_k mu^k must be positive for all mu in [-1, 1]", "coefficients");
        }
        e.finish();
      }
    } else {
      for (const char* k : {"radius_mm", "samples", "emission"})
        if (r.has(k)) r.fail("only for a \"sphere\" source", k);
    }
    r.finish();
    const auto& p = s.source.position_mm;
    double rad = s.source.radius_mm;
    for (int a = 0; a < 3; ++a) {
      // A point source may sit on a wall (the paper's bulb is fixed to the left wall);
      // a sphere must lie inside the tank.
      if (p[a] - rad < 0 || p[a] + rad > s.tank.size_mm[a])
        throw InputError(origin + ": source.position_mm: the source " + (sphere ? "(with its radius) " : "") +
                         "lies outside the tank [0, " + fmt_num(s.tank.size_mm[a]) + "] along " +
                         std::string(1, "xyz"[a]));
    }
    if (p[2] - rad <= 0 || p[2] + rad >= s.tank.size_mm[2])
      throw InputError(origin + ": source.position_mm: the source must lie strictly between the front and back faces");
  }
  if (top.has("medium")) {
    ObjectReader r(top.get("medium"), "medium", origin);
    s.medium = read_medium(r);
    validate_medium(*s.medium, origin + ": medium");
  }
  if (top.has("phase")) {
    ObjectReader r(top.get("phase"), "phase", origin);
    std::string model = r.string("model");
    if (model == "hg") s.phase.model = Phase::Model::HG;
    else if (model == "hg-legendre") s.phase.model = Phase::Model::HGLegendre;
    else r.fail("must be \"hg\" or \"hg-legendre\", got \"" + model + "\"", "model");
    if (s.phase.model == Phase::Model::HGLegendre) {
      s.phase.terms = r.integer("terms", r.get("terms"));
      if (s.phase.terms < 1 || s.phase.terms > 99) r.fail("must be 1..99, got " + std::to_string(s.phase.terms), "terms");
    } else if (r.has("terms")) {
      r.fail("only for \"hg-legendre\"", "terms");
    }
    r.finish();
  }
  {
    ObjectReader r(top.get("camera"), "camera", origin);
    s.camera.pixels = r.integers<2>("pixels");
    if (s.camera.pixels[0] < 1 || s.camera.pixels[1] < 1)
      r.fail("must be two positive integers", "pixels");
    if (double(s.camera.pixels[0]) * s.camera.pixels[1] > 1.0e8)
      r.fail("requests " + fmt_num(double(s.camera.pixels[0]) * s.camera.pixels[1]) +
                 " pixels; at most 1e8 are supported", "pixels");
    s.camera.mm_per_pixel = r.number("mm_per_pixel");
    if (!(s.camera.mm_per_pixel > 0)) r.fail("must be positive, got " + fmt_num(s.camera.mm_per_pixel), "mm_per_pixel");
    s.camera.origin_mm = r.has("origin_mm") ? r.numbers<2>("origin_mm") : std::array<double, 2>{0, 0};
    r.finish();
  }
  if (top.has("effects")) {
    const json& e = top.get("effects");
    if (e.is_string() && e.get<std::string>() == "auto") {
      s.effects = {true, s.source.kind == Source::Kind::Sphere, false, true};
    } else {
      if (!e.is_array() || e.empty()) top.fail("must be \"auto\" or a non-empty array of effect names", "effects");
      s.effects = {false, false, false, false};
      for (auto& v : e) {
        std::string name = v.is_string() ? v.get<std::string>() : "";
        if (name == "single") s.effects.single = true;
        else if (name == "direct") s.effects.direct = true;
        else if (name == "multiple") s.effects.multiple = true;
        else top.fail("unknown effect " + v.dump() + " (known: \"single\", \"direct\", \"multiple\"; or \"auto\" alone)", "effects");
      }
      if (s.effects.direct && s.source.kind == Source::Kind::Point)
        top.fail("\"direct\" needs a \"sphere\" source (a point source shows no disk)", "effects");
    }
  }
  top.finish();
  return s;
}

Scene parse_scene_text(std::string_view text, const std::string& origin) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // syntax, and numbers beyond double (out_of_range)
    throw InputError(origin + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  return parse_scene(j, origin);
}

Scene load_scene(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(path + ": is a directory, not a scene file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open the scene file");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError(path + ": cannot read the scene file");
  return parse_scene_text(text, path);
}

}  // namespace dilute
