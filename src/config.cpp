#include "glacier/app/config.hpp"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <memory>
#include <sstream>

#include "glacier/core/error.hpp"

namespace glacier {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

ParamSpec make_spec(std::string key, ParamType type, std::string def, std::string unit,
                    std::string desc) {
  ParamSpec p;
  p.key = std::move(key);
  p.type = type;
  p.default_value = std::move(def);
  p.unit = std::move(unit);
  p.description = std::move(desc);
  return p;
}

ParamSpec real_param(std::string key, std::string def, std::string unit, double lo, double hi,
                     std::string desc, bool lo_open = false) {
  ParamSpec p =
      make_spec(std::move(key), ParamType::Real, std::move(def), std::move(unit), std::move(desc));
  p.min = lo;
  p.max = hi;
  p.min_open = lo_open;
  return p;
}
ParamSpec int_param(std::string key, std::string def, double lo, double hi, std::string desc) {
  ParamSpec p = make_spec(std::move(key), ParamType::Int, std::move(def), "", std::move(desc));
  p.min = lo;
  p.max = hi;
  return p;
}
ParamSpec bool_param(std::string key, std::string def, std::string desc) {
  return make_spec(std::move(key), ParamType::Bool, std::move(def), "", std::move(desc));
}
ParamSpec choice_param(std::string key, std::vector<std::string> choices, std::string desc) {
  ParamSpec p = make_spec(std::move(key), ParamType::Choice, choices.front(), "", std::move(desc));
  p.choices = std::move(choices);
  return p;
}
ParamSpec string_param(std::string key, std::string def, std::string desc) {
  return make_spec(std::move(key), ParamType::String, std::move(def), "", std::move(desc));
}
// A key a restart may change: it says what to write or how far to go.
ParamSpec free_on_restart(ParamSpec p) {
  p.changes_physics = false;
  return p;
}
ParamSpec vec3_param(std::string key, std::string def, std::string unit, std::string desc) {
  ParamSpec p =
      make_spec(std::move(key), ParamType::Vec3, std::move(def), std::move(unit), std::move(desc));
  p.min = -kInf;
  p.max = kInf;
  return p;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

std::string fmt_bound(double v) {
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::ostringstream os;
  os << v;
  return os.str();
}

bool parse_real(const std::string& s, double& out) {
  if (s.empty()) return false;
  char* end = nullptr;
  errno = 0;
  out = std::strtod(s.c_str(), &end);
  return errno == 0 && end == s.c_str() + s.size() && std::isfinite(out);
}

bool parse_bool(const std::string& s, bool& out) {
  std::string l = s;
  std::transform(l.begin(), l.end(), l.begin(), [](unsigned char c) { return std::tolower(c); });
  if (l == "true" || l == "on" || l == "yes" || l == "1") return out = true, true;
  if (l == "false" || l == "off" || l == "no" || l == "0") return out = false, true;
  return false;
}

std::size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<std::size_t> prev(b.size() + 1), cur(b.size() + 1);
  for (std::size_t j = 0; j <= b.size(); ++j) prev[j] = j;
  for (std::size_t i = 1; i <= a.size(); ++i) {
    cur[0] = i;
    for (std::size_t j = 1; j <= b.size(); ++j)
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (a[i - 1] != b[j - 1])});
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

const char* type_name(ParamType t) {
  switch (t) {
    case ParamType::Real:
      return "real";
    case ParamType::Int:
      return "integer";
    case ParamType::Bool:
      return "boolean";
    case ParamType::String:
      return "string";
    case ParamType::Vec3:
      return "3 reals";
    case ParamType::Choice:
      return "choice";
  }
  return "";
}

// CLI11 formatter for our INI dialect. CLI11 2.1 reads "[section]" as a
// subcommand, so options named "section.key" are never set from a file; this
// formatter returns each entry as one flat item named "section.key" instead,
// and records the line it came from.
class IniFormatter : public CLI::Config {
 public:
  explicit IniFormatter(std::string file) : file_(std::move(file)) {}

  std::string to_config(const CLI::App*, bool, bool, std::string) const override { return ""; }

  std::vector<CLI::ConfigItem> from_config(std::istream& in) const override {
    std::vector<CLI::ConfigItem> items;
    lines_.clear();
    std::string section, raw;
    int lineno = 0;
    while (std::getline(in, raw)) {
      ++lineno;
      std::string line = strip_comment(raw);
      line = trim(line);
      if (line.empty()) continue;
      if (line.front() == '[') {
        if (line.back() != ']' || line.size() < 3)
          fail(lineno, "malformed section header '" + line + "'");
        section = trim(line.substr(1, line.size() - 2));
        continue;
      }
      const auto eq = line.find('=');
      if (eq == std::string::npos) fail(lineno, "expected 'key = value', got '" + line + "'");
      const std::string key = trim(line.substr(0, eq));
      std::string value = trim(line.substr(eq + 1));
      if (key.empty()) fail(lineno, "missing key before '='");
      if (section.empty()) fail(lineno, "key '" + key + "' is outside any [section]");
      if (value.size() >= 2 && value.front() == '"' && value.back() == '"')
        value = value.substr(1, value.size() - 2);
      CLI::ConfigItem item;
      item.name = section + "." + key;
      item.inputs = {value};
      items.push_back(std::move(item));
      lines_.push_back(lineno);
    }
    return items;
  }

  const std::vector<int>& lines() const { return lines_; }

 private:
  // '#' or ';' starts a comment outside double quotes.
  static std::string strip_comment(const std::string& s) {
    bool quoted = false;
    for (std::size_t i = 0; i < s.size(); ++i) {
      if (s[i] == '"') quoted = !quoted;
      if (!quoted && (s[i] == '#' || s[i] == ';')) return s.substr(0, i);
    }
    return s;
  }
  [[noreturn]] void fail(int line, const std::string& what) const {
    throw ConfigError(file_ + ":" + std::to_string(line) + ": " + what);
  }

  std::string file_;
  mutable std::vector<int> lines_;
};
}  // namespace

std::string ParamSpec::range_text() const {
  switch (type) {
    case ParamType::Real:
    case ParamType::Int:
      return std::string(min_open ? "(" : "[") + fmt_bound(min) + ", " + fmt_bound(max) +
             (std::isinf(max) ? ")" : "]");
    case ParamType::Bool:
      return "true | false";
    case ParamType::Choice: {
      std::string s;
      for (const auto& c : choices) s += (s.empty() ? "" : " | ") + c;
      return s;
    }
    case ParamType::Vec3:
      return "three finite reals";
    case ParamType::String:
      return "any text";
  }
  return "";
}

namespace {
// The declarations of the scene and its sizes.
std::vector<ParamSpec> scene_specs() {
  return {
      choice_param("scene.type", {"film", "column", "obstacle_slope", "dam_break"},
                   "built-in scene: a Newtonian film on an incline (periodic in x and y), a "
                   "hydrostatic column in an open box, the paper's slope with a pillar and "
                   "an ice inflow (sections slope, walls, pillar, ice, inflow, outflow), or a "
                   "block of water released in a corner of an open tank (sections tank, dam)"),
      int_param("scene.layers", "10", 2, 1000,
                "film and column: fluid particles across the film depth, or up the column"),
      int_param("scene.width", "6", 1, 1000,
                "film and column: fluid particles across x and y (the film's y only where "
                "bed.wavelength is set)"),
      int_param("scene.wall_layers", "3", 1, 20,
                "film and column: layers of boundary particles in a wall (at least the support, "
                "2h)"),
      real_param("scene.spacing", "0.1", "m", 0, kInf, "particle spacing (diameter)", true),
      choice_param("scene.accuracy", {"custom", "draft", "standard", "precise"},
                   "accuracy preset: sets correction.tolerance, correction.max_iterations, "
                   "correction.chebyshev, time.cfl and scene.resolution where the file and the "
                   "command line leave them at their defaults (docs/performance.md gives each "
                   "preset's values, measured cost and error); custom: no preset"),
      real_param("scene.resolution", "1", "", 0.25, 8,
                 "resolution multiplier of the film, column and dam break: the spacing is "
                 "divided by it, the film's and column's particle counts multiplied by it, and "
                 "time.dt divided by its square (the explicit viscous limit goes with h^2); the "
                 "obstacle slope counts its sizes in particles and takes 1 only"),
      real_param("bed.wavelength", "0", "m", 0, kInf,
                 "film: the period of the bed along x, which is then the film's x extent (a "
                 "whole number of spacings; scene.width counts y only); 0: a flat bed, "
                 "scene.width particles across x"),
      real_param("bed.amplitude", "0", "m", 0, kInf,
                 "film with bed.wavelength: the bed surface is z_b = amplitude sin(2 pi x / "
                 "wavelength) under a flat free surface at z = scene.layers x spacing (ISMIP-HOM "
                 "B); the thinnest column keeps at least 2 spacings"),
      vec3_param("tank.size", "4 3 1.5", "m",
                 "dam_break: inside of the open tank (x, y, height); walls and floor are "
                 "scene.wall_layers thick, outside it"),
      bool_param("tank.periodic_y", "false",
                 "dam_break: no side walls across y, the tank periodic there; dam.size's y must "
                 "equal tank.size's (a quasi-two-dimensional collapse)"),
      vec3_param("dam.size", "1 1 1", "m",
                 "dam_break: the water block in the tank's corner at the origin; round(size / "
                 "spacing) - 1 particles along each axis (39 at 1 m and 0.025 m), with "
                 "tank.periodic_y round(size / spacing): the block fills [0, size]"),
  };
}

// The declarations of the obstacle slope.
std::vector<ParamSpec> slope_specs() {
  return {
      int_param("slope.length", "100", 4, 100000, "bed particles along the slope (x)"),
      int_param("slope.width", "26", 1, 100000, "bed particles across the slope (y)"),
      int_param("slope.layers", "4", 1, 50,
                "bed particles through its thickness (at least the support, 2h)"),
      real_param("slope.angle", "10", "deg", 0, 89.9,
                 "tilt of the bed; gravity is (sin a, 0, -cos a) |g| in the slope frame"),
      bool_param("slope.periodic_y", "true", "periodic across the slope (y)"),
      choice_param("slope.gravity", {"balance", "froude", "vector"},
                   "balance: |g| such that a laminar film of the ice thickness H moves at mean "
                   "speed 1, g sin a H^2 / (3 nu) = 1; froude: |g| such that the Froude number "
                   "U / sqrt(g cos a H) at the reference speed U = 1 is slope.froude; vector: "
                   "physics.gravity as given, in the slope frame"),
      real_param("slope.froude", "0.3", "", 0, 10,
                 "slope.gravity = froude: the Froude number the gravity is set for (a glacier "
                 "is subcritical, well below 1)",
                 true),
      bool_param("walls.headwall", "true", "a wall across the top (upstream) end of the slope"),
      bool_param("walls.sides", "false",
                 "walls along both sides of the slope (for a slope not periodic in y)"),
      int_param("walls.layers", "3", 1, 20, "wall thickness in particles (at least 2h)"),
      int_param("walls.height", "10", 1, 100000, "wall height above the bed, in spacings"),
      bool_param("pillar.enabled", "true", "a pillar of solid particles standing on the bed"),
      choice_param("pillar.shape", {"cylinder", "square"},
                   "cross-section: lattice sites within a circle, or within a square"),
      real_param("pillar.x", "50", "spacing", -kInf, kInf,
                 "pillar axis, distance down the slope from its top end"),
      real_param("pillar.y", "13", "spacing", -kInf, kInf, "pillar axis, across the slope"),
      real_param("pillar.size", "4", "spacing", 0, kInf, "diameter (cylinder) or side (square)",
                 true),
      real_param("pillar.height", "20", "spacing", 0, kInf, "height above the bed", true),
      int_param("ice.layers", "6", 1, 10000, "ice thickness in particles"),
      int_param("ice.length", "10", 0, 100000,
                "initial ice block at the top of the slope, in layers along x (0: none)"),
      real_param("ice.jitter", "0", "spacing", 0, 0.25,
                 "each particle of the initial block is moved by a random offset, uniform in "
                 "[-jitter, jitter] along each axis (a perturbation of the start, for robustness "
                 "runs; 0: the lattice)"),
      int_param("ice.jitter_seed", "1", 0, 2147483647,
                "the seed of ice.jitter's offsets (the same seed gives the same start on every "
                "machine)"),
      bool_param("inflow.enabled", "true",
                 "feed a new ice layer at the top each time the last one has advanced one "
                 "spacing"),
      real_param("inflow.phase", "0", "spacing", 0, 0.99,
                 "the initial block starts this far down the slope from the inlet, so that the "
                 "first fed layer enters after the block has advanced 1 - phase spacings instead "
                 "of one: the feed's phase against the flow"),
      bool_param("outflow.enabled", "true",
                 "remove ice that passes the end of the slope or falls below outflow.depth"),
      real_param("outflow.depth", "5", "spacing", 0, kInf,
                 "ice below this distance under the bed surface is removed", true),
      choice_param("outflow.timing", {"step", "inflow"},
                   "when that ice is removed: step, before every step; inflow, before the steps "
                   "at which the inflow adds a layer and before every 50th step (a removal "
                   "renumbers the particles, which makes the next step reorder them and build "
                   "its neighbour list afresh, as an inflow step does anyway; the ice lingers "
                   "past the end for at most that long, about one spacing at the inflow's pace). "
                   "inflow needs inflow.enabled"),
  };
}

// The declarations of the units, the kernel, the physics and the viscosity.
std::vector<ParamSpec> physics_specs() {
  return {
      real_param("scales.velocity", "0", "m/s", 0, kInf,
                 "reference velocity U; when positive the run is dimensionless: nu is read in "
                 "m^2/s and divided by U L, gravity (vector) multiplied by L / U^2, times are in "
                 "units of L / U, and Re = U L / nu is printed"),
      real_param("scales.length", "1", "m", 0, kInf, "reference length L (with scales.velocity)",
                 true),
      real_param("kernel.h_factor", "1.0", "", 0.5, 3.0, "smoothing length h over the spacing"),
      choice_param("physics.regime", {"inertial", "stokes"},
                   "inertial: the paper's step (viscosity and gravity, the density correction, "
                   "the velocity from the displacement; units as given); stokes: no inertia, "
                   "the velocity and pressure solve the Stokes problem at every step, in metres, "
                   "years (time.dt, time.end, output.interval in a; velocities in m/a) and "
                   "pascals, with physics.rho0 in kg/m^3 and physics.gravity in m/s^2; the film "
                   "scene only"),
      real_param("physics.rho0", "1", "kg/m^3", 0, kInf, "rest density", true),
      real_param("physics.nu", "1", "m^2/s", 0, kInf,
                 "kinematic viscosity (with scales.velocity: divided by U L for the run)"),
      vec3_param(
          "physics.gravity", "2 0 -11.3426", "m/s^2",
          "body force per unit mass; for the film, x is down the slope and z normal to the bed"),
      real_param("physics.gravity_ramp", "0", "s", 0, kInf,
                 "inertial regime: gravity rises from 0 to physics.gravity over this time as "
                 "(1 - cos(pi t / T)) / 2, so that a scene starting from a lattice settles into "
                 "the correction's equilibrium without a start-up jolt (0: full gravity from "
                 "the first step; with scales.velocity: in units of L / U)"),
      choice_param("physics.wall_velocity", {"mirrored", "own", "extrapolated"},
                   "wall velocity seen by the viscous term: mirrored (2 v_wall minus the Shepard "
                   "average of the fluid around the wall particle: no-slip near the interface), "
                   "own (no-slip on the first boundary layer), or extrapolated (v_wall minus the "
                   "particle's depth behind the interface times the fluid's velocity slope, "
                   "fitted as linear in the distance from the interface and zero on it: no-slip "
                   "on the interface at every wall depth; the flat film and the column, explicit "
                   "viscosity, no friction law)"),
      choice_param("viscosity.method", {"explicit", "implicit", "off"},
                   "viscous term (Morris SPH Laplacian): explicit (limits dt to 0.125 h^2 / nu), "
                   "implicit (backward Euler, solved by a Jacobi-preconditioned conjugate "
                   "gradient; no dt limit), or off"),
      real_param("viscosity.tolerance", "1e-6", "", 0, 1,
                 "implicit: stop the conjugate gradient when the mass-weighted residual is below "
                 "this fraction of the right-hand side's norm"),
      int_param("viscosity.max_iterations", "200", 1, 1e6,
                "implicit: conjugate-gradient iteration cap (a step that reaches it is counted "
                "and reported)"),
      bool_param("viscosity.warm_start", "true",
                 "implicit: start each solve from the last step's viscous increment"),
      real_param("viscosity.regularization", "0.01", "", 0, 1,
                 "eta^2 / h^2 in the Morris Laplacian's denominator |r|^2 + eta^2 (explicit and "
                 "implicit): 0.01 as Morris et al., which weakens the viscous term by about 1 % "
                 "at any h / spacing; 1e-6 removes that bias",
                 true),
  };
}

// The declarations of the time stepping and the watchdog.
std::vector<ParamSpec> time_specs() {
  return {
      real_param("time.dt", "0.001125", "s", 0, kInf,
                 "the time step of dt_policy = fixed; with adaptive, the largest step (with "
                 "scales.velocity: in units of L / U)",
                 true),
      choice_param("time.dt_policy", {"fixed", "adaptive"},
                   "fixed: every step is time.dt; adaptive: each step is time.safety x the "
                   "smallest of the CFL, body-force and explicit-viscosity limits, grows by at "
                   "most time.dt_growth per step, never exceeds time.dt, and the run ends at "
                   "time.end exactly"),
      real_param("time.cfl", "0.25", "", 0, 1, "CFL number C of the limit dt <= C h / v_max", true),
      real_param("time.safety", "1", "", 0, 1, "adaptive: fraction of the smallest limit taken",
                 true),
      real_param("time.dt_growth", "1.2", "", 1, 100,
                 "adaptive: largest ratio of a step's dt to the one before"),
      real_param("time.dt_floor", "1e-4", "", 0, 1,
                 "adaptive: a step below dt_floor x time.dt stops the run as a numerical failure "
                 "(exit code 4)"),
      free_on_restart(real_param("time.end", "2.5", "s", 0, kInf,
                                 "simulated end time (with scales.velocity: in units of L / U)",
                                 true)),
      real_param("watchdog.speed_factor", "50", "", 0, kInf,
                 "a fluid speed above this multiple of the scene's velocity scale (printed by "
                 "--dry-run), or any non-finite value, stops the run with exit code 4 and a "
                 "snapshot of the failing state; 0 checks non-finite values only"),
  };
}

// The declarations of the density correction.
std::vector<ParamSpec> correction_specs() {
  return {
      bool_param("correction.enabled", "true", "density uniformization on or off"),
      choice_param("correction.method", {"pbf", "gradient_shift"},
                   "position-based density constraint, or the paper's density-gradient shift"),
      real_param("correction.tolerance", "1e-3", "", 0, 1,
                 "stop when the density error norm is below this"),
      choice_param("correction.norm", {"max", "mean"}, "density error the tolerance applies to"),
      real_param("correction.max_tolerance", "0", "", 0, 1,
                 "where positive, the max density error must also be below this (with "
                 "norm = mean: a bound on the worst particle, which the mean does not see; "
                 "0: no such test)"),
      int_param("correction.min_iterations", "0", 0, 1e6, "iterations made at least"),
      int_param("correction.max_iterations", "100", 0, 1e6, "iteration cap"),
      choice_param("correction.wall_lambda", {"shepard", "linear"},
                   "the lambda a boundary particle carries into the displacement: the "
                   "Shepard average of the fluid's around it, felt only by compressed fluid; or "
                   "the fluid's lambda fitted linearly around it, felt by every fluid particle, "
                   "free surface included (a column at rest beside side walls stays at rest; "
                   "the boxed column's run takes 1.11x as long; not with shift_weight = paper)"),
      bool_param("correction.clamp", "true",
                 "correct compression only (keeps free surfaces from clumping)"),
      real_param("correction.omega", "0.6", "", 0, 1,
                 "under-relaxation of the position-based Jacobi update", true),
      real_param("correction.relaxation", "1e-3", "", 0, 1e3,
                 "constraint relaxation eps_r h^2 of the position-based method"),
      real_param("correction.chebyshev", "0", "", 0, 0.9999,
                 "Chebyshev acceleration of the correction's Jacobi iteration: the estimated "
                 "spectral radius rho (0: plain Jacobi; not with shift_weight = paper)"),
      choice_param("correction.denominator", {"each", "first"},
                   "pbf: the denominator sum |grad C|^2 + eps_r of lambda, summed at each "
                   "iteration, or kept from the step's first (later iterations sum only the "
                   "density: about 10 % faster each, a few more of them)"),
      bool_param("correction.linearize", "false",
                 "pbf: fix the kernel gradients for a round and iterate on the density predicted "
                 "to first order from the displacement (an update is two passes over stored "
                 "gradients); rounds repeat until the density measured at the moved positions "
                 "meets the tolerance (docs/performance.md). The denominator is each round's"),
      real_param("correction.linear_target", "0.7", "", 0, 1,
                 "linearize: a round stops when the predicted error is below this fraction of "
                 "the tolerance (the measured density lies above the first-order prediction)",
                 true),
      real_param("correction.linear_forcing", "0.2", "", 0, 1,
                 "linearize: ... or below this fraction of the error the round started from, "
                 "whichever is larger (where the first-order model is poor, as from a "
                 "disordered start, its rounds stop early)"),
      int_param("correction.linear_rounds", "1", 1, 1000,
                "linearize: rounds of updates made at least, once one is needed (a second "
                "re-linearizes where the first-order model was poorest: the worst particle's "
                "error, which the mean does not see)"),
      choice_param("correction.linear_update", {"jacobi", "orthomin"},
                   "linearize: each update of a round's displacement is a Jacobi step (omega, "
                   "with correction.chebyshev's acceleration), or an Orthomin(1) step: the "
                   "Jacobi direction made conjugate to the last step's and taken to the length "
                   "that minimises the predicted squared compression (omega and chebyshev "
                   "unused; a round whose error has not fallen in two such updates finishes "
                   "with Jacobi ones). Measured faster under norm = mean (the dam break), "
                   "not under norm = max (docs/performance.md)"),
      real_param("correction.shift_step", "1.0", "", 0, 10,
                 "step alpha of the gradient shift, in units of h^2", true),
      choice_param("correction.shift_weight", {"kernel", "paper"},
                   "gradient-shift weight: kernel gradient (convergent) or the paper's sqrt(r)"),
  };
}

// The declarations of the basal friction (docs/model.md §1.14).
std::vector<ParamSpec> friction_specs() {
  return {
      choice_param("friction.law", {"off", "linear", "weertman"},
                   "sliding law at the bed, tau_b = beta2 |u_b|^(m-1) u_b: off (a no-slip bed), "
                   "linear (m = 1) or weertman (m = friction.m); the film's and the obstacle "
                   "slope's bed"),
      string_param("friction.beta2", "0",
                   "the friction coefficient beta^2 [Pa (s/m)^m; Pa (a/m)^m in the Stokes "
                   "regime; with scales.velocity, tau_b / (rho0 U^2) over (u_b / U)^m]: a number "
                   ">= 0, or an expression of the bed position x, y [m] and the scene's x extent "
                   "L, e.g. 1000 + 1000 * sin(2 * pi * x / L) (+ - * / ^, parentheses, pi, e, "
                   "sin cos tan exp log sqrt abs tanh asin acos atan, min max pow atan2), >= 0 "
                   "all over the bed; 0: derived from friction.speed"),
      real_param("friction.speed", "0", "m/s", 0, kInf,
                 "the steady sliding speed beta2 is derived for, beta2 = rho0 g_x H / speed^m "
                 "(g_x the down-slope gravity, H the ice or film thickness; in units of U with "
                 "scales.velocity); 0: beta2 is given"),
      choice_param("friction.grip", {"basal", "column"},
                   "where the law's drag acts: basal, on the ice particles with bed neighbours "
                   "by their share of the bed's area (a pair term against the bed); column, on "
                   "every ice particle by its share m / (rho0 H) of its column's bed area (the "
                   "depth-integrated drag of shallow-ice models: at the obstacle slope's Re the "
                   "ice above a fluid basal layer has no viscous grip on it). column: a flat bed "
                   "(the obstacle slope, the film without bed.wavelength), uniform beta2, the "
                   "explicit viscosity"),
      real_param("friction.m", "0.333333333333", "", 0, 1,
                 "weertman: the exponent m of the sliding law", true),
      real_param("friction.regularization", "1e-3", "m/s", 0, kInf,
                 "weertman: |u_b| is taken as sqrt(|u_b|^2 + u0^2), u0 this, so that the drag "
                 "stays finite at rest",
                 true),
  };
}

// The declarations of the Stokes regime: the rheology and the solve
// (docs/model.md §1.16).
std::vector<ParamSpec> stokes_specs() {
  return {
      choice_param("rheology.law", {"newtonian", "glen"},
                   "stokes: newtonian (eta = rheology.viscosity) or Glen's flow law, eta = 1/2 "
                   "A^(-1/n) (e^2 + e0^2)^((1-n)/(2n)), e the effective strain rate"),
      real_param("rheology.viscosity", "0", "Pa a", 0, kInf,
                 "stokes, newtonian: the dynamic viscosity eta"),
      real_param("rheology.n", "3", "", 1, 5, "glen: the exponent n"),
      real_param("rheology.A", "0", "Pa^-n a^-1", 0, kInf,
                 "glen: the rate factor A (2.4e-24 Pa^-3 s^-1 = 7.5738e-17 Pa^-3 a^-1 at 0 C); "
                 "0: from rheology.temperature"),
      real_param("rheology.temperature", "-10", "C", -60, 0,
                 "glen with rheology.A = 0: A from this ice temperature (relative to the "
                 "pressure-melting point) by the Arrhenius relation of Cuffey & Paterson (2010)"),
      real_param("rheology.strain_rate_floor", "1e-10", "a^-1", 0, kInf,
                 "glen: e0, which keeps the viscosity finite where the ice does not deform", true),
      choice_param("rheology.pair_mean", {"harmonic", "arithmetic"},
                   "how a pair's viscosity is formed from its two particles' (harmonic keeps the "
                   "shear stress continuous across a jump; docs/validation.md measures both)"),
      real_param("stokes.tolerance", "1e-6", "", 0, 1,
                 "the outer (Picard-Uzawa) loop stops when the relative velocity change and "
                 "h |div u| / |u| are both below this",
                 true),
      int_param("stokes.max_iterations", "200", 1, 1e6,
                "outer iterations; a step that reaches it stops the run (exit code 4)"),
      real_param("stokes.cg_tolerance", "1e-9", "", 0, 1,
                 "each velocity solve's conjugate gradient stops at this relative residual", true),
      int_param("stokes.cg_max_iterations", "5000", 1, 1e7,
                "the conjugate gradient's iteration cap"),
      real_param("stokes.pressure_step", "1", "", 0, 2,
                 "omega of the Uzawa update p <- p - omega eta div u", true),
      int_param("stokes.anderson_depth", "8", 0, 50,
                "the outer loop's Anderson acceleration: iterates mixed (0: the plain "
                "iteration, 8.4 times the outer iterations on the Glen slab)"),
      choice_param("stokes.stress", {"full", "laplacian"},
                   "the viscous stress: full, div(2 eta D), the Morris sum with the transposed "
                   "part div(eta (grad u)^T) in the velocity system and the free surface's "
                   "normal stress 2 eta n.D.n in its pressure and its traction; laplacian, "
                   "div(eta grad u) alone, exact only where eta varies across the flow alone "
                   "(the slab)"),
  };
}

// The declarations of the clusters and the neighbour grid.
std::vector<ParamSpec> cluster_specs() {
  return {
      bool_param("clusters.enabled", "false", "group formation and fluidization on or off"),
      real_param("clusters.epsilon", "0", "m/s", 0, kInf,
                 "velocity tolerance of group formation and fluidization"),
      choice_param("clusters.fluidization", {"any", "all"},
                   "a cluster particle fluidizes when any (or all) velocity components change "
                   "by epsilon or more"),
      choice_param("clusters.fluidize_on", {"after", "provisional"},
                   "the velocity a cluster particle's change is tested on: its velocity after "
                   "the step (a cluster's member: its cluster's), or its own provisional "
                   "velocity, after the forces and before its cluster's mean replaces it"),
      bool_param("clusters.rigid_correction", "false",
                 "the density correction moves each cluster as one body at every iteration "
                 "(along the bed normal as far as its bed contacts need, across it with the "
                 "cluster's mass), and the first clusters form on the initial state; otherwise "
                 "members move alone, the cluster takes their mean after it, and the first "
                 "clusters form at the end of the first step"),
      bool_param("clusters.yield", "false",
                 "with clusters.rigid_correction (obstacle_slope): a member within the kernel "
                 "support of the pillar that the correction pushes, in one iteration, by "
                 "epsilon dt or more across its body's bed normal (on the fluidization rule's "
                 "components) leaves its body at once and moves alone for the rest of the "
                 "step; it counts as fluidized"),
      real_param("clusters.yield_distance", "0", "spacing", 0, kInf,
                 "with clusters.yield: the yield zone is the members whose centre lies within "
                 "this distance of a pillar particle's (0: the kernel support, 2h)"),
      bool_param("clusters.yield_bodies", "false",
                 "with clusters.yield: a member with a member of another cluster within its "
                 "kernel support yields by the same test (where two bodies slide past each "
                 "other, which their rigid moves cannot part), and a member whose density at "
                 "the step's start is above rho0 (1 + correction.tolerance) leaves its body at "
                 "once (a compression inside it that its body's moves cannot undo)"),
      bool_param("clusters.yield_compressed", "true",
                 "with clusters.yield_bodies: a member whose density at the step's start is "
                 "above rho0 (1 + correction.tolerance) leaves its body at once; false: only "
                 "members touching another body yield there"),
      real_param("clusters.link_distance", "0", "spacing", 0, kInf,
                 "group formation links two particles whose centres are closer than this (and "
                 "whose velocities match within epsilon); at most the kernel support (0: the "
                 "support, 2h; about 1.1: the nearest lattice neighbours alone)"),
      int_param("clusters.yield_body_size", "1", 1, 1000000000,
                "with clusters.yield_bodies: a member yields at another cluster's contact only "
                "where that cluster has at least this many particles (a smaller one is moved "
                "by its own pushes, as fluid is; 1: any cluster)"),
      int_param("clusters.member_shift", "0", 0, 1000000,
                "with clusters.rigid_correction: where the bodies' moves have not met "
                "correction.tolerance after this many iterations, members move alone for the "
                "rest of the correction (up to correction.max_iterations in all), and their "
                "moves shift their positions without entering their velocity, which stays "
                "their body's (0: never)"),
      choice_param("clusters.member_shift_zone", {"all", "pressed"},
                   "with clusters.member_shift: which members move alone after the rigid "
                   "iterations: all, or only those within the support of a particle whose "
                   "density is above correction.tolerance (where the rigid iterations left them, "
                   "and where the moves press more), the rest of each body holding still (its "
                   "pairs summed once: fewer pairs an iteration)"),
      real_param("clusters.member_shift_chebyshev", "0", "", 0, 0.9999,
                 "with clusters.member_shift: Chebyshev acceleration of the iterations in which "
                 "members move alone (the estimated spectral radius rho, from their third; the "
                 "rigid iterations before them stay as correction.chebyshev sets them; 0: these "
                 "take correction.chebyshev too)"),
      bool_param("clusters.frozen_pairs", "true",
                 "with clusters.rigid_correction: the pairs of two members of one body that "
                 "cannot yield are summed once a correction, not at each rigid iteration (their "
                 "distance does not change; the same result to rounding; false: every pair at "
                 "every iteration)"),
      real_param("grid.skin", "0.1", "", 0, 2,
                 "neighbour-list skin as a fraction of the kernel support"),
  };
}

// The declarations of the output.
std::vector<ParamSpec> output_specs() {
  return {
      free_on_restart(
          string_param("output.dir", "out",
                       "output folder (created if missing; relative to the working directory)")),
      free_on_restart(string_param(
          "output.prefix", "snapshot",
          "file-name prefix of snapshots (PREFIX_000000.h5) and the series (PREFIX.xmf)")),
      free_on_restart(
          real_param("output.interval", "0", "s", 0, kInf,
                     "simulated time between snapshots; 0 writes only the first and last state")),
      free_on_restart(
          bool_param("output.snapshots", "true", "write HDF5 snapshots and their XDMF series")),
      free_on_restart(
          bool_param("output.diagnostics", "true", "write diagnostics.csv, one row per step")),
      free_on_restart(string_param(
          "output.fields", "all",
          "what a snapshot holds beside position: all, or a list of velocity, density, mass, "
          "kind, cluster_id, cluster_size, id, and in the Stokes regime pressure_kpa, viscosity, "
          "strain_rate; a restart point keeps the particle fields left out in its restart group")),
      free_on_restart(int_param("output.compression", "1", 0, 9,
                                "gzip level of the chunked datasets (with the shuffle filter); "
                                "0: chunked but not compressed")),
      free_on_restart(int_param("output.compress_above", "4096", 0, 1e12,
                                "datasets of more rows (particles) than this are chunked and "
                                "compressed; smaller ones are stored contiguous")),
      free_on_restart(int_param("output.restart_every", "1", 1, 1e9,
                                "every this many snapshots is a restart point (and always the "
                                "last one, or the one a SIGINT/SIGTERM stop writes); the others "
                                "hold output.fields alone")),
  };
}

}  // namespace

const std::vector<ParamSpec>& parameter_specs() {
  // Immutable after first use: the one declaration of every key, section by section.
  static const std::vector<ParamSpec> specs = [] {
    std::vector<ParamSpec> all;
    for (auto part : {scene_specs, slope_specs, physics_specs, stokes_specs, time_specs,
                      correction_specs, friction_specs, cluster_specs, output_specs}) {
      const std::vector<ParamSpec> section = part();
      all.insert(all.end(), section.begin(), section.end());
    }
    return all;
  }();
  return specs;
}

const ParamSpec* find_param(const std::string& key) {
  for (const ParamSpec& p : parameter_specs())
    if (p.key == key) return &p;
  return nullptr;
}

Config::Config() {
  for (const ParamSpec& p : parameter_specs()) values_[p.key] = {p.default_value, "default"};
}

const Setting& Config::setting(const std::string& key) const {
  const auto it = values_.find(key);
  if (it == values_.end()) throw ConfigError("internal: undeclared key '" + key + "'");
  return it->second;
}

void Config::set(const std::string& key, const std::string& value, const std::string& origin) {
  const ParamSpec* spec = find_param(key);
  if (!spec)
    throw ConfigError(origin + ": unknown key '" + key + "' (did you mean '" + nearest_key(key) +
                      "'?)");
  const std::string v = trim(value);
  auto bad = [&](const std::string& why) {
    throw ConfigError(
        origin + ": " + key + " = \"" + v + "\" " + why + "; allowed: " + spec->range_text() +
        (spec->unit.empty() ? "" : " [" + spec->unit + "]") + " (" + spec->description + ")");
  };
  switch (spec->type) {
    case ParamType::Real:
    case ParamType::Int: {
      double d;
      if (!parse_real(v, d)) bad(std::string("is not a ") + type_name(spec->type));
      if (spec->type == ParamType::Int && d != std::floor(d)) bad("is not an integer");
      if (d < spec->min || d > spec->max || (spec->min_open && d == spec->min))
        bad("is out of range");
      break;
    }
    case ParamType::Bool: {
      bool b;
      if (!parse_bool(v, b)) bad("is not a boolean");
      break;
    }
    case ParamType::Vec3: {
      std::istringstream is(v);
      std::string tok;
      int n = 0;
      double d;
      while (is >> tok) {
        if (!parse_real(tok, d)) bad("has a component that is not a finite real");
        ++n;
      }
      if (n != 3) bad("has " + std::to_string(n) + " components");
      break;
    }
    case ParamType::Choice:
      if (std::find(spec->choices.begin(), spec->choices.end(), v) == spec->choices.end())
        bad("is not one of the choices");
      break;
    case ParamType::String:
      break;
  }
  values_[key] = {v, origin};
}

void Config::unmatched_choice(const std::string& key,
                              const std::vector<std::string>& allowed) const {
  const ParamSpec* spec = find_param(key);
  const Setting& st = setting(key);
  std::string names;
  for (const std::string& a : allowed) names += (names.empty() ? "" : " | ") + a;
  throw ConfigError(st.origin + ": " + key + " = \"" + st.value +
                    "\" is not one of the choices; allowed: " + names +
                    (spec ? " (" + spec->description + ")" : std::string()));
}

real Config::real_value(const std::string& key) const {
  return std::strtod(setting(key).value.c_str(), nullptr);
}
long Config::int_value(const std::string& key) const {
  return static_cast<long>(std::llround(std::strtod(setting(key).value.c_str(), nullptr)));
}
bool Config::bool_value(const std::string& key) const {
  bool b = false;
  parse_bool(setting(key).value, b);
  return b;
}
std::string Config::string_value(const std::string& key) const {
  return setting(key).value;
}
Vec3 Config::vec3_value(const std::string& key) const {
  std::istringstream is(setting(key).value);
  Vec3 v;
  is >> v.x() >> v.y() >> v.z();
  return v;
}

std::string Config::to_ini() const {
  std::ostringstream os;
  std::string section;
  for (const ParamSpec& p : parameter_specs()) {
    const auto dot = p.key.find('.');
    const std::string sec = p.key.substr(0, dot);
    if (sec != section) {
      os << (section.empty() ? "" : "\n") << "[" << sec << "]\n";
      section = sec;
    }
    const Setting& s = setting(p.key);
    os << p.key.substr(dot + 1) << " = " << s.value << "  # " << s.origin << "\n";
  }
  return os.str();
}

std::vector<IniEntry> read_ini(const std::string& path) {
  // A folder opens as a stream that reads as empty: it would run the default
  // scene with every default. Anything but a readable regular file is
  // refused, naming what the path is.
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  std::string what;
  if (!fs::exists(st))
    what = "does not exist";
  else if (fs::is_directory(st))
    what = "is a directory";
  else if (!fs::is_regular_file(st))
    what = "is not a regular file";
  std::ifstream in;
  if (what.empty()) {
    in.open(path);
    if (!in) what = "cannot be read";
  }
  if (!what.empty())
    throw ConfigError("the config file '" + path + "' " + what +
                      " (give the path of a scene file, e.g. configs/obstacle_slope.ini)");
  return parse_ini(in, path);
}

std::vector<IniEntry> parse_ini(std::istream& in, const std::string& name) {
  IniFormatter fmt(name);
  const std::vector<CLI::ConfigItem> items = fmt.from_config(in);
  std::vector<IniEntry> out;
  for (std::size_t k = 0; k < items.size(); ++k)
    out.push_back({items[k].name, items[k].inputs.front(), fmt.lines()[k]});
  return out;
}

std::string nearest_key(const std::string& key) {
  // A key that moved to another section: its new name.
  if (key == "physics.viscosity") return "viscosity.method";
  std::string best;
  std::size_t dist = std::numeric_limits<std::size_t>::max();
  for (const ParamSpec& p : parameter_specs()) {
    // Compare whole keys and, for a right name in the wrong section, names
    // alone. A distance is at least the difference in length: skip what
    // cannot beat the best so far.
    const std::string name = key.substr(key.find('.') + 1);
    const std::string pname = p.key.substr(p.key.find('.') + 1);
    auto gap = [](const std::string& a, const std::string& b) {
      return a.size() > b.size() ? a.size() - b.size() : b.size() - a.size();
    };
    std::size_t d = dist;
    if (gap(key, p.key) < d) d = std::min(d, edit_distance(key, p.key));
    if (gap(name, pname) + 1 < d) d = std::min(d, edit_distance(name, pname) + 1);
    if (d < dist) dist = d, best = p.key;
  }
  return best;
}

Config load_config(const std::string& path, const std::vector<std::string>& overrides) {
  Config cfg;
  cfg.source_file = path;
  std::vector<IniEntry> entries = read_ini(path);
  // The first kListed unknown keys are listed, the first kSuggested of them
  // with the nearest valid name (a suggestion costs an edit distance to every
  // key, and a file of garbage should not take long to refuse).
  constexpr int kListed = 20, kSuggested = 5;
  std::string unknown;
  int unknown_count = 0;
  auto add_unknown = [&](const std::string& where, const std::string& key) {
    if (++unknown_count > kListed) return;
    unknown += "\n  " + where + ": '" + key + "'";
    const std::string near =
        unknown_count <= kSuggested && key.size() <= 64 ? nearest_key(key) : std::string();
    if (!near.empty()) unknown += " (did you mean '" + near + "'?)";
  };
  std::map<std::string, int> seen;
  for (const IniEntry& e : entries) {
    const std::string where = path + ":" + std::to_string(e.line);
    if (!find_param(e.key)) {
      add_unknown(where, e.key);
      continue;
    }
    if (seen.count(e.key))
      throw ConfigError(where + ": " + e.key + " is set twice (first at line " +
                        std::to_string(seen[e.key]) + ")");
    seen[e.key] = e.line;
  }
  std::vector<std::pair<std::string, std::string>> sets;
  for (const std::string& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos) throw ConfigError("--set " + o + ": expected section.key=value");
    const std::string key = trim(o.substr(0, eq));
    if (!find_param(key)) add_unknown("command line", key);
    sets.emplace_back(key, o.substr(eq + 1));
  }
  if (unknown_count > kListed)
    unknown += "\n  ... and " + std::to_string(unknown_count - kListed) + " more";
  if (unknown_count > 0) throw ConfigError("unknown config keys:" + unknown);
  for (const IniEntry& e : entries) cfg.set(e.key, e.value, path + ":" + std::to_string(e.line));
  for (const auto& [key, value] : sets) cfg.set(key, value, "command line");
  apply_accuracy_preset(cfg);
  return cfg;
}

const std::vector<AccuracyPreset>& accuracy_presets() {
  // Chosen from the sweeps of scripts/tradeoff.py (docs/tradeoff.md); the
  // measured cost and error of each are in docs/performance.md.
  static const std::vector<AccuracyPreset> presets = {
      {"draft",
       {{"correction.tolerance", "1e-2"},
        {"correction.max_iterations", "10"},
        {"correction.chebyshev", "0.9"},
        {"time.cfl", "0.5"},
        {"scene.resolution", "1"}}},
      {"standard",
       {{"correction.tolerance", "1e-3"},
        {"correction.max_iterations", "100"},
        {"correction.chebyshev", "0.9"},
        {"time.cfl", "0.4"},
        {"scene.resolution", "1"}}},
      {"precise",
       {{"correction.tolerance", "1e-4"},
        {"correction.max_iterations", "1000"},
        {"correction.chebyshev", "0.95"},
        {"time.cfl", "0.2"},
        {"scene.resolution", "1.5"}}},
  };
  return presets;
}

void apply_accuracy_preset(Config& cfg) {
  std::vector<std::pair<std::string, const AccuracyPreset*>> named = {{"custom", nullptr}};
  for (const AccuracyPreset& p : accuracy_presets()) named.emplace_back(p.name, &p);
  const AccuracyPreset* preset = cfg.choice("scene.accuracy", named);
  if (!preset) return;  // custom
  const std::string origin =
      "scene.accuracy = " + preset->name + " (" + cfg.setting("scene.accuracy").origin + ")";
  // The slope counts its sizes in particles: a preset leaves its resolution.
  const bool slope = cfg.choice<bool>(
      "scene.type",
      {{"film", false}, {"column", false}, {"obstacle_slope", true}, {"dam_break", false}});
  for (const auto& [key, value] : preset->values) {
    if (key == "scene.resolution" && slope) continue;
    if (cfg.setting(key).origin == "default") cfg.set(key, value, origin);
  }
}

std::string config_reference_markdown() {
  std::ostringstream os;
  os << "# Configuration reference\n\n"
     << "Generated from the declaration table in `src/config.cpp` by `glacier_sph "
        "--print-config-doc`; `tests/test_config.cpp` fails when this file is stale.\n\n"
     << "A scene file is INI: `[section]` headers, `key = value` lines, `#` or `;` comments. "
        "Every key below may also be set on the command line with `--set section.key=value` "
        "(repeatable), which wins over the file. Unknown keys are errors.\n";
  std::string free;
  for (const ParamSpec& p : parameter_specs())
    if (!p.changes_physics) free += std::string(free.empty() ? "" : ", ") + "`" + p.key + "`";
  os << "\nA restart (`--restart`, `--resume`) refuses a config that differs from the snapshot's "
        "in a key that changes the physics, unless `--force` is given; the keys it may change "
        "say what to write and how far to go: "
     << free
     << ". A key that a snapshot written by an older version lacks counts at its default, "
        "the behaviour before the key existed.\n";
  std::string section;
  for (const ParamSpec& p : parameter_specs()) {
    const std::string sec = p.key.substr(0, p.key.find('.'));
    if (sec != section) {
      os << "\n## [" << sec << "]\n\n| key | type | default | unit | allowed | meaning |\n"
         << "| --- | --- | --- | --- | --- | --- |\n";
      section = sec;
    }
    std::string range = p.range_text();
    for (std::size_t at = range.find('|'); at != std::string::npos; at = range.find('|', at + 2))
      range.replace(at, 1, "\\|");  // a literal bar inside a table cell
    os << "| `" << p.key << "` | " << type_name(p.type) << " | `" << p.default_value << "` | "
       << (p.unit.empty() ? "-" : p.unit) << " | " << range << " | " << p.description << " |\n";
  }
  return os.str();
}

}  // namespace glacier
