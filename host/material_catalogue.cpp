#include "material_catalogue.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "atomic_file.h"
#include "errors.h"
#include "table1_json.h"

namespace dilute {

using nlohmann::json;

namespace {

std::string lower(std::string s) {
  for (auto& ch : s) ch = char(std::tolower((unsigned char)ch));
  return s;
}

std::vector<Material> parse_materials(const json& list, bool user, const std::string& origin) {
  std::vector<Material> out;
  try {
    for (const auto& j : list) {
      Material m;
      m.name = j.at("name").get<std::string>();
      if (!j.at("volume").is_null()) m.volume = j.at("volume").get<double>(), m.volume_unit = j.at("volume_unit").get<std::string>();
      for (int c = 0; c < 3; ++c) {
        m.extinction[c] = j.at("extinction")[c].get<double>();
        m.scattering[c] = j.at("scattering")[c].get<double>();
        if (!j.at("g")[c].is_null()) m.g[c] = j.at("g")[c].get<double>();
      }
      if (j.contains("rms_error_percent") && j["rms_error_percent"].is_number()) m.rms_error_percent = j["rms_error_percent"];
      m.user = user;
      out.push_back(m);
    }
  } catch (const json::exception& e) {
    throw InputError(origin + ": malformed material entry (" + std::string(e.what()) + ")");
  }
  return out;
}

json rgb(const Rgb& v) { return json::array({v[0], v[1], v[2]}); }
json opt_rgb(const OptRgb& v) {
  json a = json::array();
  for (auto& x : v) a.push_back(x ? json(*x) : json(nullptr));
  return a;
}

// One g for renderers that take one: the scattering-weighted mean over channels.
std::optional<double> mean_g(const MediumDescription& d) {
  double num = 0, den = 0;
  for (int c = 0; c < 3; ++c)
    if (d.g[c]) num += d.scattering[c] * *d.g[c], den += d.scattering[c];
  if (!(den > 0)) return std::nullopt;
  return num / den;
}

std::string fmt(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

}  // namespace

Medium MediumDescription::medium() const {
  Medium m;
  for (int c = 0; c < 3; ++c) m.extinction[c] = extinction[c], m.scattering[c] = scattering[c], m.g[c] = g[c].value_or(0.0);
  return m;
}

double volume_ml(double v, const std::string& unit) {
  if (unit == "ml") return v;
  if (unit == "tsp") return v * 4.92892159375;   // US customary teaspoon
  if (unit == "tbsp") return v * 14.78676478125; // US customary tablespoon
  if (unit == "cup") return v * 236.5882365;     // US customary cup
  throw InputError("unknown volume unit \"" + unit + "\" (ml, tsp, tbsp, cup)");
}

double measured_fraction(const Material& m) {
  return m.volume ? volume_ml(*m.volume, m.volume_unit) / (kTankLitres * 1000) : 1.0;
}

const std::vector<Material>& table1() {
  static const std::vector<Material> t = parse_materials(json::parse(kTable1Json).at("materials"), false, "data/table1.json");
  return t;
}

std::string user_catalogue_path() {
  if (const char* p = std::getenv("DILUTE_MATERIALS")) return p;
  const char* home = std::getenv("HOME");
  return std::string(home ? home : ".") + "/.config/dilute/materials.json";
}

std::vector<Material> catalogue() {
  std::vector<Material> all = table1();
  const std::string path = user_catalogue_path();
  std::ifstream in(path);
  if (in) {
    json j;
    try {
      j = json::parse(in);
    } catch (const json::exception& e) {
      throw InputError(path + ": not valid JSON (" + std::string(e.what()) + ")");
    }
    if (!j.contains("materials") || !j["materials"].is_array()) throw InputError(path + ": needs a \"materials\" array");
    auto user = parse_materials(j["materials"], true, path);
    all.insert(all.end(), user.begin(), user.end());
  }
  return all;
}

const Material& find_material(const std::vector<Material>& all, const std::string& name) {
  const std::string key = lower(name);
  std::vector<const Material*> prefix, inside;
  for (const auto& m : all) {
    if (lower(m.name) == key) return m;
    if (lower(m.name).rfind(key, 0) == 0) prefix.push_back(&m);
    else if (key.size() >= 3 && lower(m.name).find(key) != std::string::npos) inside.push_back(&m);
  }
  if (prefix.size() == 1) return *prefix[0];
  if (prefix.empty() && inside.size() == 1) return *inside[0];  // "Espresso" -> "Coffee (espresso)"
  if (prefix.empty() && inside.size() > 1) prefix = inside;
  std::string close;
  auto add = [&](const Material& m) { close += (close.empty() ? "" : ", ") + m.name; };
  if (!prefix.empty()) {
    for (auto* m : prefix) add(*m);
    throw InputError("material \"" + name + "\" is ambiguous: " + close);
  }
  for (const auto& m : all) {  // names sharing a word with the request
    std::istringstream words(key);
    std::string w;
    bool hit = false;
    while (words >> w)
      if (w.size() >= 3 && lower(m.name).find(w) != std::string::npos) hit = true;
    if (hit) add(m);
  }
  throw InputError("no material \"" + name + "\"" + (close.empty() ? " (see `dilute material list`)" : "; close: " + close));
}

MediumDescription at_fraction(const Material& m, double fraction) {
  if (!(fraction > 0 && fraction <= 1)) throw InputError("volume fraction must be in (0, 1], got " + fmt(fraction));
  MediumDescription d;
  d.name = m.name;
  d.fraction = fraction;
  const double k = fraction / measured_fraction(m);  // Eq. 8: sigma, beta scale with concentration
  for (int c = 0; c < 3; ++c) {
    d.extinction[c] = m.extinction[c] * k;
    d.scattering[c] = m.scattering[c] * k;
    d.absorption[c] = std::max(d.extinction[c] - d.scattering[c], 0.0);
    d.g[c] = m.g[c];
  }
  return d;
}

MediumDescription mix(const std::vector<std::pair<const Material*, double>>& parts, double fraction) {
  if (parts.empty()) throw InputError("a mixture needs at least one component");
  double total = 0;
  for (auto& [m, v] : parts) {
    if (!(v > 0)) throw InputError("mixture parts must be positive (" + m->name + ": " + fmt(v) + ")");
    total += v;
  }
  MediumDescription d;
  d.fraction = fraction;
  Rgb gnum{0, 0, 0}, gden{0, 0, 0};
  for (auto& [m, v] : parts) {
    MediumDescription u = at_fraction(*m, 1.0);  // undiluted
    d.name += (d.name.empty() ? "" : " + ") + fmt(100 * v / total) + "% " + m->name;
    for (int c = 0; c < 3; ++c) {
      d.extinction[c] += v * u.extinction[c] / total;
      d.scattering[c] += v * u.scattering[c] / total;
      if (u.g[c]) gnum[c] += v * u.scattering[c] * *u.g[c], gden[c] += v * u.scattering[c];
    }
  }
  for (int c = 0; c < 3; ++c) {
    d.extinction[c] *= fraction;
    d.scattering[c] *= fraction;
    d.absorption[c] = std::max(d.extinction[c] - d.scattering[c], 0.0);
    if (gden[c] > 0) d.g[c] = gnum[c] / gden[c];
  }
  return d;
}

std::string to_json(const MediumDescription& d) {
  json j = {{"name", d.name},           {"fraction", d.fraction},           {"extinction", rgb(d.extinction)},
            {"scattering", rgb(d.scattering)}, {"absorption", rgb(d.absorption)}, {"g", opt_rgb(d.g)},
            {"units", "mm^-1"}};
  return j.dump(2) + "\n";
}

std::string to_pbrt(const MediumDescription& d, double scale, const std::string& unit) {
  auto g = mean_g(d);
  std::string s = "# dilute: " + d.name + " at volume fraction " + fmt(d.fraction) + "\n";
  s += "# sigma_a, sigma_s in mm^-1; \"scale\" " + fmt(scale) + " converts them to 1/" + unit + " (scene units)\n";
  s += "# pbrt-v4's homogeneous medium takes one g: the scattering-weighted mean of R, G, B";
  s += g ? " (per channel " + fmt(d.g[0].value_or(NAN)) + " " + fmt(d.g[1].value_or(NAN)) + " " + fmt(d.g[2].value_or(NAN)) + ")\n"
         : " (undefined here: no scattering; 0 written)\n";
  s += "MakeNamedMedium \"" + d.name + "\"\n  \"string type\" \"homogeneous\"\n";
  s += "  \"rgb sigma_a\" [ " + fmt(d.absorption[0]) + " " + fmt(d.absorption[1]) + " " + fmt(d.absorption[2]) + " ]\n";
  s += "  \"rgb sigma_s\" [ " + fmt(d.scattering[0]) + " " + fmt(d.scattering[1]) + " " + fmt(d.scattering[2]) + " ]\n";
  s += "  \"float scale\" " + fmt(scale) + "\n";
  s += "  \"float g\" " + fmt(g.value_or(0.0)) + "\n";
  return s;
}

std::string to_mitsuba(const MediumDescription& d, double scale, const std::string& unit) {
  auto g = mean_g(d);
  Rgb albedo;
  for (int c = 0; c < 3; ++c) albedo[c] = d.extinction[c] > 0 ? d.scattering[c] / d.extinction[c] : 0;
  std::string s = "<!-- dilute: " + d.name + " at volume fraction " + fmt(d.fraction) + "; sigma_t in mm^-1, scale " +
                  fmt(scale) + " converts to 1/" + unit + " (scene units). Mitsuba's hg phase takes one g: the " +
                  "scattering-weighted mean of R, G, B" +
                  (g ? " (per channel " + fmt(d.g[0].value_or(NAN)) + " " + fmt(d.g[1].value_or(NAN)) + " " +
                           fmt(d.g[2].value_or(NAN)) + ")" : " (undefined here: no scattering; 0 written)") + " -->\n";
  std::string id;  // XML ids: letters, digits, underscores
  for (char ch : d.name) id += std::isalnum((unsigned char)ch) ? ch : '_';
  s += "<medium type=\"homogeneous\" id=\"" + id + "\">\n";
  s += "    <rgb name=\"sigma_t\" value=\"" + fmt(d.extinction[0]) + ", " + fmt(d.extinction[1]) + ", " + fmt(d.extinction[2]) + "\"/>\n";
  s += "    <rgb name=\"albedo\" value=\"" + fmt(albedo[0]) + ", " + fmt(albedo[1]) + ", " + fmt(albedo[2]) + "\"/>\n";
  s += "    <float name=\"scale\" value=\"" + fmt(scale) + "\"/>\n";
  s += "    <phase type=\"hg\">\n        <float name=\"g\" value=\"" + fmt(g.value_or(0.0)) + "\"/>\n    </phase>\n";
  s += "</medium>\n";
  return s;
}

void save_fit_result(const std::string& result_path, const std::string& name, std::optional<double> vol_ml,
                     const std::string& catalogue_path) {
  std::ifstream in(result_path);
  if (!in) throw InputError(result_path + ": cannot open the fit result");
  json r;
  try {
    r = json::parse(in);
  } catch (const json::exception& e) {
    throw InputError(result_path + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  if (!r.contains("channels") || !r["channels"].is_array() || r["channels"].size() != 3)
    throw InputError(result_path + ": not a dilute fit result (needs three \"channels\")");
  json entry = {{"name", name}, {"volume", vol_ml ? json(*vol_ml) : json(nullptr)}, {"volume_unit", vol_ml ? json("ml") : json(nullptr)}};
  json ext = json::array(), sca = json::array(), g = json::array(), rms = 0.0;
  try {
    for (const auto& ch : r["channels"]) {
      // The full-transport fit's estimate may have albedo above 1 (left free past it so that a
      // truth at 1 is not biased up; docs/FULL_TRANSPORT.md): a material has it at most 1.
      const double e = ch.at("extinction").get<double>();
      ext.push_back(e);
      sca.push_back(std::min(ch.at("scattering").get<double>(), e));
      g.push_back(ch.at("g"));
      rms = std::max(rms.get<double>(), ch.value("rms_error_percent", 0.0));
    }
  } catch (const json::exception& e) {
    throw InputError(result_path + ": malformed channel (" + std::string(e.what()) + ")");
  }
  entry["extinction"] = ext, entry["scattering"] = sca, entry["g"] = g, entry["rms_error_percent"] = rms;
  json cat = {{"materials", json::array()}};
  std::ifstream old(catalogue_path);
  if (old) {
    try {
      cat = json::parse(old);
    } catch (const json::exception& e) {
      throw InputError(catalogue_path + ": not valid JSON (" + std::string(e.what()) + ")");
    }
  }
  for (const auto& m : table1())
    if (lower(m.name) == lower(name)) throw InputError("\"" + name + "\" is a Table 1 material; choose another name");
  auto& list = cat["materials"];
  list.erase(std::remove_if(list.begin(), list.end(), [&](const json& m) { return lower(m.value("name", "")) == lower(name); }), list.end());
  list.push_back(entry);
  std::filesystem::create_directories(std::filesystem::path(catalogue_path).parent_path().empty() ? "." : std::filesystem::path(catalogue_path).parent_path());
  write_text_atomically(catalogue_path, cat.dump(2) + "\n");
}

}  // namespace dilute
