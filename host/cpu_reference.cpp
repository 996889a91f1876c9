#include "cpu_reference.h"

#include "gauss_legendre.h"

#include <cmath>
#include <numbers>
#include <queue>

namespace dilute::reference {

namespace {

// Kronrod 15-point nodes (positive half) and weights, with the embedded Gauss 7-point weights.
constexpr double kXk[8] = {0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
                           0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
                           0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
                           0.207784955007898467600689403773245, 0.0};
constexpr double kWk[8] = {0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
                           0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
                           0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
                           0.204432940075298892414161999234649, 0.209482141084727828012999174891714};
constexpr double kWg[4] = {0.129484966168869693270611432679082, 0.279705391489276667901467771423780,
                           0.381830050505118944950369775488975, 0.417959183673469387755102040816327};

struct Piece {
  double a, b, value, error;
  bool operator<(const Piece& o) const { return error < o.error; }
};

Piece gauss_kronrod(const std::function<double(double)>& f, double a, double b) {
  const double c = 0.5 * (a + b), h = 0.5 * (b - a);
  double fc = f(c);
  double k = kWk[7] * fc, g = kWg[3] * fc;
  for (int i = 0; i < 7; ++i) {
    double s = f(c - h * kXk[i]) + f(c + h * kXk[i]);
    k += kWk[i] * s;
    if (i % 2 == 1) g += kWg[i / 2] * s;
  }
  return {a, b, k * h, std::abs((k - g) * h)};
}

}  // namespace

double integrate(const std::function<double(double)>& f, double a, double b, double rel_tol, double abs_tol,
                 int max_intervals) {
  if (!(b > a)) return 0;
  std::priority_queue<Piece> heap;
  Piece first = gauss_kronrod(f, a, b);
  heap.push(first);
  double value = first.value, error = first.error;
  for (int n = 1; n < max_intervals && error > std::max(rel_tol * std::abs(value), abs_tol); ++n) {
    Piece worst = heap.top();
    heap.pop();
    double m = 0.5 * (worst.a + worst.b);
    if (!(m > worst.a && m < worst.b)) {  // cannot split further
      heap.push({worst.a, worst.b, worst.value, 0});
      error -= worst.error;
      continue;
    }
    Piece l = gauss_kronrod(f, worst.a, m), r = gauss_kronrod(f, m, worst.b);
    value += l.value + r.value - worst.value;
    error += l.error + r.error - worst.error;
    heap.push(l);
    heap.push(r);
  }
  // Re-sum to drop the running sum's rounding.
  double sum = 0;
  while (!heap.empty()) {
    sum += heap.top().value;
    heap.pop();
  }
  return sum;
}

double phase(const Channel& ch, int terms, double cos_a, double versine) {
  const double inv4pi = 1 / (4 * std::numbers::pi);
  if (terms > 0) {
    double p0 = 1, p1 = cos_a, sum = 1, gl = 1;
    if (terms > 1) sum += 3 * ch.g * cos_a, gl = ch.g;
    for (int l = 1; l < terms - 1; ++l) {
      double p2 = ((2 * l + 1) * cos_a * p1 - l * p0) / (l + 1);
      gl *= ch.g;
      sum += (2 * l + 3) * gl * p2;
      p0 = p1;
      p1 = p2;
    }
    return sum * inv4pi;
  }
  const double omg = 1 - ch.g;
  const double den = omg * omg + 2 * ch.g * versine;
  return inv4pi * (1 - ch.g * ch.g) / (den * std::sqrt(den));
}

double point_radiance(const Channel& ch, int terms, double zs, double depth, double rho, double rel_tol) {
  const double a0 = std::atan2(rho, zs), a1 = std::atan2(rho, zs - depth);
  auto f = [&](double a) {
    double s = std::sin(0.5 * a);
    return std::exp(-ch.sigma * (zs + rho * std::tan(0.5 * a))) * phase(ch, terms, std::cos(a), 2 * s * s);
  };
  return ch.beta * ch.intensity * integrate(f, a0, a1, rel_tol) / rho;
}

namespace {

struct Vec {
  double x, y, z;
};
Vec operator+(Vec a, Vec b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
Vec operator*(double s, Vec a) { return {s * a.x, s * a.y, s * a.z}; }
double dot(Vec a, Vec b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

double emission(const Emission& e, Vec n) {
  double mu = n.x * e.axis[0] + n.y * e.axis[1] + n.z * e.axis[2];
  double sum = 1, mk = 1;
  for (double c : e.coefficients) sum += c * (mk *= mu);
  return sum;
}

// Light from the bulb scattered at U (u = U - S) towards the camera: integral over the
// visible cap of L e^{-sigma t} P dw, in (1 - cos theta, phi) about the direction to S.
double cap_inscatter(const Scene& s, const Channel& ch, int terms, Vec u, double rel_tol) {
  const double r = s.source.radius_mm;
  const double d = std::sqrt(dot(u, u));
  const Vec v = (-1 / d) * u;
  // basis around v
  Vec e1 = std::abs(v.x) < 0.9 ? Vec{1, 0, 0} : Vec{0, 1, 0};
  e1 = e1 + (-dot(e1, v)) * v;
  e1 = (1 / std::sqrt(dot(e1, e1))) * e1;
  Vec e2{v.y * e1.z - v.z * e1.y, v.z * e1.x - v.x * e1.z, v.x * e1.y - v.y * e1.x};
  const double q2 = (r / d) * (r / d);
  const double cap = q2 / (1 + std::sqrt(1 - q2));
  const double L0 = ch.intensity / (std::numbers::pi * r * r);
  auto over_theta = [&](double vers) {
    const double ct = 1 - vers, st = std::sqrt(vers * (2 - vers));
    const double t = d * (ct - std::sqrt(std::max(q2 - st * st, 0.0)));
    const double att = std::exp(-ch.sigma * t);
    auto over_phi = [&](double phi) {
      Vec w = ct * v + st * (std::cos(phi) * e1 + std::sin(phi) * e2);
      double cos_a = w.z;  // light travels along -w, the camera looks back along -z
      double versine = (w.x * w.x + w.y * w.y) / (1 + cos_a);
      if (cos_a < 0) versine = 1 - cos_a;
      double L = L0 * emission(s.source.emission, (1 / r) * (u + t * w));
      return L * phase(ch, terms, cos_a, versine);
    };
    return att * integrate(over_phi, 0, 2 * std::numbers::pi, rel_tol * 0.1);
  };
  return integrate(over_theta, 0, cap, rel_tol * 0.3);
}

}  // namespace

double scene_radiance(const Scene& s, int c, double dx, double dy, double rel_tol) {
  const Medium& m = s.require_medium();
  Channel ch{m.extinction[c], m.scattering[c], m.g[c], s.source.intensity[c]};
  const int terms = s.phase.model == Phase::Model::HGLegendre ? s.phase.terms : 0;
  const double zs = s.source.position_mm[2], depth = s.tank.size_mm[2];
  const double rho = std::hypot(dx, dy);
  if (s.source.kind == Source::Kind::Point) {
    return s.effects.single ? point_radiance(ch, terms, zs, depth, rho, rel_tol) : 0.0;
  }
  const double r = s.source.radius_mm;
  double e = 0;
  double a1 = std::atan2(rho, zs - depth);
  const bool hits = rho < r;
  const double w = hits ? std::sqrt(r * r - rho * rho) : 0;
  if (hits) a1 = std::atan2(rho, w);  // the line of sight ends on the bulb's front surface
  if (s.effects.single) {
    // Along the line of sight, in the scattering angle a about the bulb's centre.
    auto f = [&](double a) {
      const double z_rel = -rho / std::tan(a);  // z - z_s
      const double dd = rho / std::sin(a);
      const double dz_da = dd * dd / rho;
      return std::exp(-ch.sigma * (zs + z_rel)) * cap_inscatter(s, ch, terms, Vec{dx, dy, z_rel}, rel_tol) * dz_da;
    };
    e += ch.beta * integrate(f, std::atan2(rho, zs), a1, rel_tol);
  }
  if (s.effects.direct && hits) {
    const double L0 = ch.intensity / (std::numbers::pi * r * r);
    e += L0 * emission(s.source.emission, Vec{dx / r, dy / r, -w / r}) * std::exp(-ch.sigma * (zs - w));
  }
  return e;
}

double point_radiance_annulus(const Channel& ch, int legendre_terms, double zs, double depth, double r0, double r1,
                              double rel_tol) {
  const auto rule = gauss_legendre(12);
  double num = 0, den = 0;
  for (size_t k = 0; k < rule.nodes.size(); ++k) {
    const double rho = 0.5 * (r0 + r1) + 0.5 * (r1 - r0) * rule.nodes[k], w = rule.weights[k] * rho;
    num += w * point_radiance(ch, legendre_terms, zs, depth, rho, rel_tol);
    den += w;
  }
  return num / den;
}

}  // namespace dilute::reference
