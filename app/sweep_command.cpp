#include "sweep_command.h"

#include <CLI/CLI.hpp>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <fstream>
#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include "app_support.h"
#include "atomic_file.h"
#include "errors.h"
#include "estimator.h"
#include "fit_mask.h"
#include "forward_model.h"
#include "noise.h"
#include "interrupt.h"
#include "monte_carlo.h"
#include "scene.h"
#include "validity_plot.h"
#include "vulkan_context.h"

namespace dilute::cmd {

namespace {

// capped_share: the emitted energy still in the medium at the bounce cap; balance_miss_share: what
// the energy balance misses (both fractions of the emitted); unreliable: 1 where either is past
// its warning threshold (host/monte_carlo.h), the figure then not to be trusted.
const std::string kValidityHeader = "extinction,absorption,g,energy_difference,std_error,capped_share,balance_miss_share,unreliable";
const std::string kAccuracyHeader = "extinction,g,seeds,sigma_error,g_error,sigma_error_max,g_error_max";

MapStyle accuracy_style(const std::vector<ValidityPoint>& map) {
  MapStyle style;
  style.y_label = "g";
  double worst = 0;
  for (const auto& p : map) worst = std::max(worst, p.energy_difference);
  style.full_scale = std::max(worst, 1e-12);
  char buf[160];
  std::snprintf(buf, sizeof buf, "colour: mean relative error of sigma (0 white .. %.2g dark red); black: 1 %% contour", worst);
  style.legend = buf;
  style.contour = 0.01;
  style.paper_domain = false;
  return style;
}

// "A:B:N" -> N values from A to B; "A" -> one value.
std::vector<double> parse_range(const std::string& option, const std::string& text) {
  std::vector<std::string> parts;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ':')) parts.push_back(item);
  try {
    if (parts.size() == 1) return {whole_number(parts[0])};
    if (parts.size() == 3) {
      const double a = whole_number(parts[0]), b = whole_number(parts[1]);
      const int n = whole_int(parts[2]);
      if (n >= 2 && n <= 200 && b > a) {
        std::vector<double> v;
        for (int k = 0; k < n; ++k) v.push_back(a + (b - a) * k / (n - 1));
        return v;
      }
    }
  } catch (const std::exception&) {
  }
  throw Error(kExitUsage, option + " " + text + ": expected A:B:N (B > A, 2 <= N <= 200) or one number");
}

std::vector<double> parse_list(const std::string& option, const std::string& text) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  try {
    while (std::getline(ss, item, ',')) v.push_back(whole_number(item));
  } catch (const std::exception&) {
    throw Error(kExitUsage, option + " " + text + ": expected numbers separated by commas");
  }
  for (double g : v)
    if (!(std::abs(g) < 1)) throw Error(kExitUsage, option + " " + text + ": |g| must be below 1");
  if (v.empty()) throw Error(kExitUsage, option + ": no value");
  // Ascending and distinct: the grid's order is then the one `sweep merge` restores.
  std::sort(v.begin(), v.end());
  if (std::adjacent_find(v.begin(), v.end()) != v.end()) throw Error(kExitUsage, option + " " + text + ": a value is given twice");
  return v;
}

struct Shard {
  size_t index = 0, count = 1;  // 0-based part, parts
  bool takes(size_t point) const { return point % count == index; }
};

Shard parse_shard(const std::string& text) {
  if (text.empty()) return {};
  unsigned i = 0, n = 0;
  char tail;
  if (std::sscanf(text.c_str(), "%u/%u%c", &i, &n, &tail) != 2 || n < 1 || n > 100000 || i < 1 || i > n)
    throw Error(kExitUsage, "--shard " + text + ": expected I/N with 1 <= I <= N");
  return {i - 1, n};
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> v;
  std::stringstream ss(line);
  std::string f;
  while (std::getline(ss, f, ',')) v.push_back(f);
  return v;
}

// The shards' rows joined and put back in the whole run's order: sorted by the grid's loop
// order (validity: g, extinction, absorption; accuracy: extinction, g). A point twice, or
// shards of different sweeps, are refused.
int run_merge(const SweepCommand& a) {
  if (a.inputs.size() < 1) throw Error(kExitUsage, "sweep merge: no input CSV");
  for (const auto& out : {a.output, a.plot})
    if (!out.empty())
      for (const auto& in : a.inputs) check_output(out, {in});
  std::string header;
  std::vector<std::pair<std::vector<double>, std::string>> rows;
  for (const auto& path : a.inputs) {
    std::ifstream in(path);
    if (!in) throw InputError(path + ": cannot open");
    std::string h, line;
    if (!std::getline(in, h)) throw InputError(path + ": empty (no CSV header)");
    if (header.empty()) header = h;
    else if (h != header) throw InputError(path + ": header \"" + h + "\" differs from the first shard's");
    if (header != kValidityHeader && header != kAccuracyHeader)
      throw InputError(path + ": not a sweep CSV (header \"" + h + "\")");
    int row = 1;
    while (std::getline(in, line)) {
      ++row;
      if (line.empty()) continue;
      auto f = split_csv(line);
      std::vector<double> v;
      try {
        for (const auto& x : f) v.push_back(whole_number(x));
      } catch (const std::exception&) {
        throw InputError(path + ": row " + std::to_string(row) + ": not numbers");
      }
      if (v.size() != split_csv(header).size()) throw InputError(path + ": row " + std::to_string(row) + ": wrong number of fields");
      const bool validity = header == kValidityHeader;
      std::vector<double> key = validity ? std::vector<double>{v[2], v[0], v[1]} : std::vector<double>{v[0], v[1]};
      rows.push_back({key, line});
    }
  }
  std::stable_sort(rows.begin(), rows.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
  for (size_t i = 1; i < rows.size(); ++i)
    if (rows[i].first == rows[i - 1].first)
      throw InputError("sweep merge: the point " + rows[i].second.substr(0, rows[i].second.find(',', rows[i].second.find(',') + 1)) +
                       " appears in two shards");
  std::string csv = header + "\n";
  std::vector<ValidityPoint> pts;
  for (const auto& [key, line] : rows) {
    csv += line + "\n";
    auto f = split_csv(line);
    if (header == kValidityHeader)
      pts.push_back({std::stod(f[0]), std::stod(f[1]), std::stod(f[2]), std::stod(f[3]), std::stod(f[4]), std::stod(f[7]) != 0});
    else pts.push_back({std::stod(f[0]), std::stod(f[1]), 0.0, std::stod(f[3]), 0.0});
  }
  write_text_atomically(a.output, csv);
  if (!a.plot.empty()) {
    const std::string title = "merged from " + std::to_string(a.inputs.size()) + " shards";
    if (header == kValidityHeader) write_validity_plot(a.plot, pts, "energy single scattering misses (" + title + ")");
    else write_validity_plot(a.plot, pts, "fit error of sigma (" + title + ")", accuracy_style(pts));
  }
  std::fprintf(stderr, "dilute: %zu points from %zu shards written to %s\n", rows.size(), a.inputs.size(), a.output.c_str());
  return kExitOk;
}

}  // namespace

CLI::App* add_sweep_command(CLI::App& app, SweepCommand& a) {
  auto* sweep = app.add_subcommand("sweep", "Parameter-space sweeps");
  sweep->require_subcommand(1);
  auto* v = sweep->add_subcommand("validity", "Energy single scattering misses, per (extinction, absorption, g): the paper's Fig. 5");
  v->add_option("--scene", a.scene, "Scene JSON: tank, point source, camera (its medium is ignored)")->required();
  v->add_option("--extinction", a.extinction, "sigma grid A:B:N, mm^-1");
  v->add_option("--absorption", a.absorption, "kappa grid A:B:N, mm^-1 (points with kappa >= sigma, where nothing scatters, are skipped)");
  v->add_option("--g", a.g, "g values, comma separated");
  v->add_option("--photons", a.photons, "Photons per point (default 2^20)");
  v->add_option("--seed", a.seed, "Seed (same seed, same output)");
  v->add_option("--exclude-mm", a.exclude_mm, "Count pixels at rho >= this only (default 5 mm, as the paper's)")->check(kFinite);
  v->add_option("-o,--output", a.output,
                "CSV: extinction,absorption,g,energy_difference,std_error,capped_share,balance_miss_share,unreliable")
      ->required();
  v->add_option("--plot", a.plot, "Map with the 5 % contour (PNG)");
  v->add_option("--device", a.device, "Vulkan device index (see `dilute devices`)");
  v->add_option("--shard", a.shard, "I/N: run every N-th point from the I-th (join the parts with `dilute sweep merge`)");
  v->callback([&a] { a.mode = "validity"; });
  auto* acc = sweep->add_subcommand("accuracy", "Fit error per (extinction, g) on noisy synthetic images: the paper's Fig. 8");
  acc->add_option("--scene", a.scene, "Scene JSON: tank, source, camera (its medium is replaced)")->required();
  acc->add_option("--extinction", a.extinction, "sigma grid A:B:N, mm^-1");
  acc->add_option("--g", a.g, "g grid A:B:N (or one value)");
  acc->add_option("--albedo", a.albedo, "beta / sigma of every point (default 0.9)")->check(kFinite);
  acc->add_option("--noise", a.noise, "gaussian:STD or poisson:GAIN (default poisson:1e9)");
  acc->add_option("--seeds", a.seeds, "Noise seeds (and random starts) per point (default 4)");
  acc->add_option("--method", a.method, "lm, nelder-mead or paper")->check(CLI::IsMember({"lm", "nelder-mead", "paper"}));
  acc->add_option("-o,--output", a.output, "CSV: extinction,g,seeds,sigma_error,g_error,sigma_error_max,g_error_max")->required();
  acc->add_option("--plot", a.plot, "Map of the sigma error (PNG)");
  acc->add_option("--device", a.device, "Vulkan device index (see `dilute devices`)");
  acc->add_option("--shard", a.shard, "I/N: run every N-th point from the I-th (join the parts with `dilute sweep merge`)");
  acc->callback([&a] { a.mode = "accuracy"; });
  auto* merge = sweep->add_subcommand("merge", "Join the CSVs of a sweep's shards (--shard I/N) in the whole run's order");
  merge->add_option("inputs", a.inputs, "The shards' CSVs")->required();
  merge->add_option("-o,--output", a.output, "Merged CSV")->required();
  merge->add_option("--plot", a.plot, "The map of the merged sweep (PNG)");
  merge->callback([&a] { a.mode = "merge"; });
  return sweep;
}

int run_accuracy_sweep(const SweepCommand& a);

int run_sweep(const SweepCommand& a) {
  if (a.mode == "accuracy") return run_accuracy_sweep(a);
  if (a.mode == "merge") return run_merge(a);
  const Shard shard = parse_shard(a.shard);
  Scene scene = load_scene(a.scene);
  const auto sigmas = parse_range("--extinction", a.extinction), kappas = parse_range("--absorption", a.absorption);
  const auto gs = parse_list("--g", a.g);
  for (double s : sigmas)
    if (!(s > 0 && s <= 10)) throw Error(kExitUsage, "--extinction " + a.extinction + ": values must be in (0, 10] mm^-1");
  for (double k : kappas)
    if (!(k >= 0)) throw Error(kExitUsage, "--absorption " + a.absorption + ": values must be >= 0");
  for (const auto& out : {a.output, a.plot})
    if (!out.empty()) check_output(out, {a.scene});
  const double room = scene.face_disc_radius_mm();
  if (!(a.exclude_mm > 0 && a.exclude_mm < 0.5 * room))
    throw Error(kExitUsage, "--exclude-mm must be in (0, " + std::to_string(0.5 * room) + ") for this source position");
  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  MonteCarloSettings set;
  set.photons = a.photons;
  set.seed = a.seed;
  set.bins = 16;
  set.rho_min_mm = a.exclude_mm;
  set.rho_max_mm = room;  // the largest disc on the tank's face (corners are not counted)
  InterruptScope interrupt;
  set.stop = &InterruptScope::flag();
  const bool tty = isatty(STDERR_FILENO);
  // The grid in its loop order (g, extinction, absorption); this shard's points, all in one
  // batched Monte Carlo (one dispatch runs every point).
  std::vector<ValidityPoint> pts;
  std::vector<SweepMedium> media;
  size_t index = 0;
  for (double g : gs)
    for (double s : sigmas)
      for (double k : kappas) {
        if (k >= s) continue;  // beta = 0: nothing scatters, the measure is undefined
        if (shard.takes(index++)) {
          pts.push_back({s, k, g, 0, 0});
          media.push_back({s, s - k, g});
        }
      }
  if (media.empty()) throw Error(kExitUsage, "sweep validity: no point in this grid (or shard) has absorption < extinction");
  set.progress = [&](uint64_t done, uint64_t total) {
    if (tty) std::fprintf(stderr, "\rdilute: sweep validity: %zu points: %5.1f %%", media.size(), 100.0 * double(done) / double(total));
  };
  const std::vector<MonteCarloProfile> mc = run_monte_carlo_sweep(ctx, scene, media, set);
  size_t thick = 0, heavy = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    pts[i].energy_difference = mc[i].multiple_fraction, pts[i].std_error = mc[i].multiple_fraction_se;
    const bool capped = capped_share(mc[i]) > kCappedWarnShare, broken = balance_broken(mc[i]);
    thick += capped;
    heavy += broken;
    pts[i].unreliable = capped || broken;
  }
  if (tty) std::fprintf(stderr, "\n");
  if (!InterruptScope::interrupted())
    std::fprintf(stderr, "dilute: sweep validity: %zu points x %llu photons in %.2f s (%.3g points/s)\n", pts.size(),
                 (unsigned long long)a.photons, mc[0].seconds, double(pts.size()) / mc[0].seconds);
  if (InterruptScope::interrupted()) throw Error(ExitCode(130), "interrupted: nothing written");
  if (thick > 0)
    std::fprintf(stderr,
                 "dilute: warning: sweep validity: at %zu of %zu points more than %.1g %% of the emitted energy was still in the medium "
                 "after %d scattering orders: their higher orders (the share single scattering misses) are underestimates\n",
                 thick, pts.size(), 100 * kCappedWarnShare, set.max_bounces);
  if (heavy > 0)
    std::fprintf(stderr,
                 "dilute: warning: sweep validity: at %zu of %zu points the energy balance misses more than %.0f %% of the emitted energy "
                 "(the camera lobe's weights heavy-tailed: |g| near 1 in an optically thick medium): their energy_difference "
                 "and std_error are unreliable\n",
                 heavy, pts.size(), 100 * kBalanceWarnShare);
  interrupt.close();
  std::string csv = kValidityHeader + "\n";
  char buf[200];
  for (size_t i = 0; i < pts.size(); ++i) {
    const auto& p = pts[i];
    const double emitted = mc[i].emitted > 0 ? mc[i].emitted : 1;
    std::snprintf(buf, sizeof buf, "%.6g,%.6g,%.6g,%.6g,%.3g,%.3g,%.3g,%d\n", p.extinction, p.absorption, p.g, p.energy_difference,
                  p.std_error, capped_share(mc[i]), balance_miss(mc[i]) / emitted, p.unreliable ? 1 : 0);
    csv += buf;
  }
  write_text_atomically(a.output, csv);
  if (!a.plot.empty()) {
    std::snprintf(buf, sizeof buf, "%s: energy single scattering misses at rho >= %g mm (%llu photons per point)",
                  a.scene.c_str(), a.exclude_mm, (unsigned long long)a.photons);
    write_validity_plot(a.plot, pts, buf);
  }
  std::fprintf(stderr, "dilute: %zu points written to %s\n", pts.size(), a.output.c_str());
  return kExitOk;
}

// Random starts from the seed: sigma log-uniform over 0.002..0.04, g uniform -0.8..0.8.
static Medium random_start(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  const double s = 0.002 * std::pow(20.0, u(rng)), g = -0.8 + 1.6 * u(rng);
  return Medium{{s, s, s}, {0.5 * s, 0.5 * s, 0.5 * s}, {g, g, g}};
}

int run_accuracy_sweep(const SweepCommand& a) {
  Scene scene = load_scene(a.scene);
  const auto sigmas = parse_range("--extinction", a.extinction), gs = parse_range("--g", a.g);
  for (double s : sigmas)
    if (!(s > 0 && s <= 10)) throw Error(kExitUsage, "--extinction " + a.extinction + ": values must be in (0, 10] mm^-1");
  for (double g : gs)
    if (!(std::abs(g) < 1)) throw Error(kExitUsage, "--g " + a.g + ": |g| must be below 1");
  if (!(a.albedo > 0 && a.albedo <= 1)) throw Error(kExitUsage, "--albedo must be in (0, 1]");
  if (a.seeds < 1 || a.seeds > 1000) throw Error(kExitUsage, "--seeds must be 1..1000");
  if (!scene.symmetric()) throw Error(kExitUsage, a.scene + ": the fit needs a radially symmetric scene");
  const NoiseModel noise = parse_noise(a.noise);
  for (const auto& out : {a.output, a.plot})
    if (!out.empty()) check_output(out, {a.scene});
  vk::Context ctx(a.device < 0 ? std::nullopt : std::optional<uint32_t>(uint32_t(a.device)));
  scene.medium = Medium{{0.01, 0.01, 0.01}, {0.009, 0.009, 0.009}, {0.5, 0.5, 0.5}};
  ForwardModel fm(ctx, scene, Precision::FP64, default_quadrature(Precision::FP64));
  const double excl = (scene.source.kind == Source::Kind::Sphere ? scene.source.radius_mm : 0.0) + 3 * scene.camera.mm_per_pixel;
  fit::FitOptions opt;
  opt.method = a.method == "paper" ? fit::Method::Paper : a.method == "nelder-mead" ? fit::Method::NelderMead : fit::Method::LevenbergMarquardt;
  InterruptScope interrupt;
  const bool tty = isatty(STDERR_FILENO);
  std::vector<ValidityPoint> map;  // (extinction, g) drawn as (x, y)
  std::string csv = kAccuracyHeader + "\n";
  const Shard shard = parse_shard(a.shard);
  size_t total = 0;
  for (size_t i = 0; i < sigmas.size() * gs.size(); ++i) total += shard.takes(i);
  size_t done = 0, index = 0, skipped = 0;
  char buf[200];
  const auto t0 = std::chrono::steady_clock::now();
  for (double s : sigmas)
    for (double g : gs) {
      const size_t point = index++;  // seeds follow the point's place in the whole grid
      if (!shard.takes(point)) continue;
      if (InterruptScope::interrupted()) break;
      const Medium truth{{s, s, s}, {a.albedo * s, a.albedo * s, a.albedo * s}, {g, g, g}};
      fm.set_medium(truth);
      const RgbImage clean = fm.render(EvalPath::Auto);
      double es = 0, eg = 0, es_max = 0, eg_max = 0;
      try {
        for (int k = 0; k < a.seeds && !InterruptScope::interrupted(); ++k) {
          RgbImage img = clean;
          const uint32_t seed = a.seed * 1000003u + uint32_t(point * 1009 + k);
          add_noise(img, noise, seed);
          auto mask = fit::build_mask(scene, img, nullptr, excl);
          opt.start = random_start(seed);
          fit::FitResult r = fit::fit_image(fm, img, mask.mask, opt);
          const double e1 = std::abs(r.channels[0].extinction / s - 1), e2 = std::abs(r.channels[0].g - g);
          es += e1 / a.seeds, eg += e2 / a.seeds, es_max = std::max(es_max, e1), eg_max = std::max(eg_max, e2);
        }
      } catch (const InputError& e) {
        // The image leaves the fit nothing (at sigma 10 mm^-1 the tank's attenuation e^-1250 makes
        // every pixel 0): the point has no fit error to report; the others still do.
        if (tty) std::fprintf(stderr, "\n");
        std::fprintf(stderr, "dilute: warning: sweep accuracy: extinction %g mm^-1, g %g skipped: its image cannot be fitted (%s)\n",
                     s, g, e.what());
        ++skipped;
        continue;
      }
      std::snprintf(buf, sizeof buf, "%.6g,%.6g,%d,%.4g,%.4g,%.4g,%.4g\n", s, g, a.seeds, es, eg, es_max, eg_max);
      csv += buf;
      map.push_back({s, g, 0.0, es, 0.0});
      ++done;
      if (tty) std::fprintf(stderr, "\rdilute: sweep accuracy: %zu / %zu points", done, total);
    }
  if (tty) std::fprintf(stderr, "\n");
  if (InterruptScope::interrupted()) throw Error(ExitCode(130), "interrupted: nothing written");
  interrupt.close();
  // A whole grid of black images has nothing to write; a shard of them writes its header (the
  // merge of the other shards then simply lacks those points).
  if (done == 0 && skipped > 0 && shard.count == 1)
    throw Error(kExitUsage, "sweep accuracy: no point of this grid gives an image the fit can use (see the warnings)");
  if (done == 0 && skipped == 0) throw Error(kExitUsage, "sweep accuracy: this shard has no point");
  const double seconds = std::max(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 1e-9);
  std::fprintf(stderr, "dilute: sweep accuracy: %zu points x %d seeds in %.2f s (%.3g points/s)\n", done, a.seeds, seconds,
               double(done) / seconds);
  write_text_atomically(a.output, csv);
  if (!a.plot.empty() && !map.empty()) {
    const MapStyle style = accuracy_style(map);
    std::snprintf(buf, sizeof buf, "%s: fit error of sigma, %s, %d seeds, albedo %g (%s)", a.scene.c_str(), a.noise.c_str(), a.seeds,
                  a.albedo, a.method.c_str());
    write_validity_plot(a.plot, map, buf, style);
  }
  std::fprintf(stderr, "dilute: %zu points written to %s%s\n", done, a.output.c_str(),
               skipped ? (" (" + std::to_string(skipped) + " skipped: no image to fit)").c_str() : "");
  return kExitOk;
}

}  // namespace dilute::cmd
