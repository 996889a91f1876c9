#include "multiple_scattering.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "errors.h"
#include "interrupt.h"
#include "monte_carlo.h"

namespace dilute::cmd {

namespace {
bool same_channel(const Scene& s, int a, int b) {
  const Medium& m = *s.medium;
  return m.extinction[a] == m.extinction[b] && m.scattering[a] == m.scattering[b] && m.g[a] == m.g[b] &&
         s.source.intensity[a] == s.source.intensity[b];
}
}  // namespace

namespace {
void require_hg(const Scene& scene) {
  if (scene.phase.model != Phase::Model::HG)
    throw Error(kExitUsage, scene.origin + ": the Monte Carlo samples Henyey-Greenstein only; \"multiple\"/\"auto\" with "
                                           "\"hg-legendre\" would mix two phase functions");
}
}  // namespace

EffectsDecision decide_multiple(vk::Context& ctx, const Scene& scene, const MultipleOptions& o) {
  scene.require_medium();
  require_hg(scene);
  Scene probe = scene;
  std::string note;
  if (!probe.symmetric()) {  // the share is estimated for the same bulb emitting uniformly
    probe.source.emission.coefficients.clear();
    note = " (estimated with the bulb's emission made uniform)";
  }
  const double room = scene.face_disc_radius_mm();
  // The same inner radius as the fit's and choose's checks: the map's 5 mm, or clear of a bulb.
  const double inner = std::max(o.exclude_mm, scene.source.kind == Source::Kind::Sphere ? 1.2 * scene.source.radius_mm : 0.0);
  if (!(room > 1.5 * inner))
    throw Error(kExitUsage, scene.origin + ": \"effects\": \"auto\" needs the source at least " + std::to_string(1.5 * inner) +
                                " mm from the tank's sides (its estimate counts rho >= " + std::to_string(inner) + " mm)");
  MonteCarloSettings set;
  set.photons = o.probe_photons;
  set.seed = o.seed ^ 0x5bd1e995u;  // not the render's own photons
  set.bins = 16;
  set.rho_min_mm = inner;
  set.rho_max_mm = room;
  EffectsDecision d;
  double worst = 0;
  int worst_c = 0;
  for (int c = 0; c < 3; ++c) {
    if (c > 0 && same_channel(scene, c, 0)) {
      d.share[c] = d.share[0], d.share_se[c] = d.share_se[0];
      continue;
    }
    set.channel = c;
    if (scene.medium->scattering[c] == 0) continue;  // nothing scatters: no multiple scattering
    MonteCarloProfile mc = run_monte_carlo(ctx, probe, set);
    d.share[c] = mc.multiple_fraction, d.share_se[c] = mc.multiple_fraction_se;
    if (d.share[c] + 2 * d.share_se[c] > worst) worst = d.share[c] + 2 * d.share_se[c], worst_c = c;
  }
  d.multiple = worst > o.tolerance;
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "effects auto: multiple scattering is %.3g %% +- %.2g %% of the energy at rho >= %g mm in channel %c%s "
                "(tolerance %g %%): %s",
                100 * d.share[worst_c], 100 * d.share_se[worst_c], inner, "RGB"[worst_c], note.c_str(), 100 * o.tolerance,
                d.multiple ? "ran single + multiple" : "ran single only (multiple skipped)");
  d.why = buf;
  if (scene.effects.direct) d.why += " + direct";
  return d;
}

RgbImage add_multiple_scattering(vk::Context& ctx, const Scene& scene, RgbImage& image, const MultipleOptions& o) {
  require_hg(scene);
  const size_t n = size_t(image.width) * size_t(image.height);
  RgbImage se;
  se.width = image.width, se.height = image.height;
  InterruptScope interrupt;
  const bool tty = isatty(STDERR_FILENO);
  MonteCarloSettings set;
  set.photons = o.photons;
  set.seed = o.seed;
  set.stop = &InterruptScope::flag();
  MonteCarloImage runs[3];
  for (int c = 0; c < 3; ++c) {
    if (c > 0 && same_channel(scene, c, 0)) {
      se.channel[c] = se.channel[0];
      if (!runs[0].radiance[1].empty())
        for (size_t i = 0; i < n; ++i) image.channel[c][i] += float(runs[0].radiance[1][i]);
      continue;
    }
    se.channel[c].assign(n, 0.0f);
    if (scene.medium->scattering[c] == 0) continue;
    set.channel = c;
    set.progress = [&](uint64_t done, uint64_t total) {
      if (tty) std::fprintf(stderr, "\rdilute: multiple scattering, channel %c: %5.1f %%", "RGB"[c], 100.0 * double(done) / double(total));
    };
    runs[c] = run_monte_carlo_image(ctx, scene, set, false);
    if (tty) std::fprintf(stderr, "\n");
    if (InterruptScope::interrupted()) throw Error(ExitCode(130), "interrupted: nothing written");
    for (size_t i = 0; i < n; ++i) {
      image.channel[c][i] += float(runs[c].radiance[1][i]);
      se.channel[c][i] = float(runs[c].std_error[1][i]);
    }
    std::fprintf(stderr, "dilute: channel %c: multiple scattering from %llu photons in %.2f s (%d batches)\n", "RGB"[c],
                 (unsigned long long)runs[c].photons, runs[c].seconds, runs[c].batches);
    if (const std::string w = capped_warning(runs[c], "RGB"[c], set.max_bounces, "the image"); !w.empty())
      std::fprintf(stderr, "dilute: warning: %s\n", w.c_str());
    if (const std::string w = balance_warning(runs[c], "RGB"[c], "the image's multiple scattering"); !w.empty())
      std::fprintf(stderr, "dilute: warning: %s\n", w.c_str());
  }
  return se;
}

}  // namespace dilute::cmd
