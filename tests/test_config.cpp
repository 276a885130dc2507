// Config: every shipped file reaches its keys, unknown keys and bad values are
// errors that say where and what is allowed, overrides win, the reference is fresh.
#include <algorithm>
#include <array>
#include <catch2/catch.hpp>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/core/error.hpp"
#include "glacier/scene/scene_params.hpp"
#include "glacier/scene/scenes.hpp"
#include "support/run_app.hpp"

using namespace glacier;
using glacier::test::run_app;
namespace fs = std::filesystem;

namespace {
std::string write_temp(const std::string& name, const std::string& text) {
  const fs::path p = fs::temp_directory_path() / ("glacier_test_" + name);
  std::ofstream(p) << text;
  return p.string();
}
std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}
}  // namespace

TEST_CASE("every key of every shipped config reaches its setting", "[config]") {
  int files = 0;
  for (const auto& entry : fs::directory_iterator(fs::path(GLACIER_SOURCE_DIR) / "configs")) {
    if (entry.path().extension() != ".ini") continue;
    ++files;
    const std::string path = entry.path().string();
    const auto entries = read_ini(path);
    REQUIRE_FALSE(entries.empty());
    const Config cfg = load_config(path, {});
    for (const IniEntry& e : entries) {
      INFO(path << ":" << e.line << " " << e.key);
      CHECK(cfg.setting(e.key).origin == path + ":" + std::to_string(e.line));
      CHECK(cfg.setting(e.key).value == e.value);
    }
    CHECK_NOTHROW(make_scene(cfg));
  }
  CHECK(files >= 2);
}

TEST_CASE("unknown keys are all listed with the nearest valid name", "[config]") {
  const std::string path = write_temp("unknown.ini",
                                      "[physics]\nnu = 1\nviscosity = explicit\n"
                                      "[correction]\ntolerence = 1e-3\n[scene]\ndepth = 3\n");
  try {
    load_config(path, {"clusters.epsilom=1"});
    FAIL("no error");
  } catch (const ConfigError& e) {
    const std::string m = e.what();
    CHECK_THAT(
        m, Catch::Contains(path + ":3: 'physics.viscosity' (did you mean 'viscosity.method'?)"));
    CHECK_THAT(m, Catch::Contains(
                      path + ":5: 'correction.tolerence' (did you mean 'correction.tolerance'?)"));
    CHECK_THAT(m, Catch::Contains(path + ":7: 'scene.depth'"));
    CHECK_THAT(
        m, Catch::Contains("command line: 'clusters.epsilom' (did you mean 'clusters.epsilon'?)"));
    CHECK(e.exit_code() == kExitConfig);
  }
}

TEST_CASE("a bad value names the key, the value, the range and file:line", "[config]") {
  struct Case {
    std::string text, expect;
  };
  const Case cases[] = {
      {"[correction]\n\ntolerance = 2\n",
       ":3: correction.tolerance = \"2\" is out of range; allowed: [0, 1]"},
      {"[scene]\nspacing = 0\n",
       ":2: scene.spacing = \"0\" is out of range; allowed: (0, inf) [m]"},
      {"[scene]\nlayers = 3.5\n", "scene.layers = \"3.5\" is not an integer"},
      {"[physics]\nnu = fast\n", "physics.nu = \"fast\" is not a real"},
      {"[physics]\ngravity = 0 0\n", "physics.gravity = \"0 0\" has 2 components"},
      {"[physics]\ngravity = 0 nan -1\n", "has a component that is not a finite real"},
      {"[correction]\nmethod = sph\n",
       "correction.method = \"sph\" is not one of the choices; allowed: pbf | gradient_shift"},
      {"[clusters]\nenabled = maybe\n", "clusters.enabled = \"maybe\" is not a boolean"},
      {"nu = 1\n", ":1: key 'nu' is outside any [section]"},
      {"[physics\n", ":1: malformed section header"},
      {"[physics]\nnu\n", ":2: expected 'key = value'"},
      {"[physics]\nnu = 1\nnu = 2\n", ":3: physics.nu is set twice (first at line 2)"},
  };
  for (const Case& c : cases) {
    const std::string path = write_temp("bad.ini", c.text);
    INFO(c.text);
    CHECK_THROWS_WITH(load_config(path, {}), Catch::Contains(c.expect));
    CHECK_THROWS_AS(load_config(path, {}), ConfigError);
  }
  CHECK_THROWS_AS(load_config("/nonexistent/glacier.ini", {}), ConfigError);
}

TEST_CASE("vectors, booleans, enums, quoted strings and comments parse", "[config]") {
  const std::string path =
      write_temp("types.ini",
                 "# comment\n[physics]\ngravity = 0.5 0 -9.81   # inline comment\n"
                 "[clusters]\nenabled = on\nfluidization = all ; other comment\n"
                 "[correction]\nmethod = \"gradient_shift\"\n"
                 "[output]\ndir = \"my run # 1\"   # a quoted string keeps its spaces and '#'\n");
  const Config cfg = load_config(path, {});
  CHECK(cfg.vec3_value("physics.gravity") == Vec3(0.5, 0, -9.81));
  CHECK(cfg.bool_value("clusters.enabled"));
  CHECK(cfg.string_value("clusters.fluidization") == "all");
  CHECK(cfg.string_value("correction.method") == "gradient_shift");
  CHECK(cfg.string_value("output.dir") == "my run # 1");
  const Scene sc = make_scene(cfg);
  CHECK(sc.solver.clusters);
  CHECK(sc.solver.fluidization == FluidizationRule::All);
  CHECK(sc.solver.correction_params.method == CorrectionMethod::GradientShift);
  CHECK(sc.solver.gravity == Vec3(0.5, 0, -9.81));
}

TEST_CASE("a choice value the code does not map names the allowed values and file:line",
          "[config][choice]") {
  const std::string path =
      write_temp("choice.ini", "[scene]\ntype = film\n[correction]\nmethod = gradient_shift\n");
  const Config cfg = load_config(path, {});
  CHECK(cfg.choice<int>("correction.method", {{"pbf", 1}, {"gradient_shift", 2}}) == 2);
  try {
    cfg.choice<int>("correction.method", {{"pbf", 1}});
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK_THAT(e.what(), Catch::StartsWith(path + ":4: correction.method = \"gradient_shift\" "
                                                  "is not one of the choices; allowed: pbf"));
    CHECK(e.exit_code() == kExitConfig);
  }
  // A default names its origin too.
  CHECK_THROWS_WITH(cfg.choice<int>("viscosity.method", {{"implicit", 1}, {"off", 2}}),
                    Catch::StartsWith("default: viscosity.method = \"explicit\" is not one of the "
                                      "choices; allowed: implicit | off"));
}

TEST_CASE("every declared choice of every choice key maps, in every scene", "[config][choice]") {
  const ParamSpec* type = nullptr;
  for (const ParamSpec& p : parameter_specs())
    if (p.key == "scene.type") type = &p;
  REQUIRE(type);
  int mapped = 0;
  for (const std::string& scene : type->choices) {
    for (const ParamSpec& p : parameter_specs()) {
      if (p.type != ParamType::Choice || p.key == "scene.type") continue;
      for (const std::string& value : p.choices) {
        INFO("scene.type = " << scene << ", " << p.key << " = " << value);
        // Set as defaults, so that no key counts as set where the scene has no use for it.
        Config cfg;
        cfg.set("scene.type", scene, "default");
        cfg.set(p.key, value, "default");
        if (p.key == "scene.accuracy") apply_accuracy_preset(cfg);
        // A sliding law needs its coefficient, here derived from a speed.
        if (p.key == "friction.law" && value != "off") cfg.set("friction.speed", "1", "default");
        // The Stokes regime runs the film (elsewhere it is refused, test_stokes), and the
        // rheology's choices are read in it alone; Glen's law needs its A.
        const bool stokes =
            (p.key == "physics.regime" && value == "stokes") || p.key.rfind("rheology.", 0) == 0;
        if (stokes && scene != "film") continue;
        // Walls extrapolated through planes need a scene whose walls are planes (elsewhere it is
        // refused, test_solver).
        const bool planes = scene == "film" || scene == "column";
        if (p.key == "physics.wall_velocity" && value == "extrapolated" && !planes) continue;
        if (stokes) {
          cfg.set("physics.regime", "stokes", "default");
          if (p.key != "rheology.law") cfg.set("rheology.law", "glen", "default");
          cfg.set("rheology.A", "1e-16", "default");
          cfg.set("rheology.viscosity", "1e6", "default");
        }
        CHECK_NOTHROW(scene_params(cfg));
        ++mapped;
      }
    }
  }
  CHECK(mapped > 4 * 20);
}

TEST_CASE("command-line overrides win and are recorded", "[config]") {
  const std::string path = write_temp("ovr.ini", "[physics]\nnu = 1\n");
  const Config cfg = load_config(path, {"physics.nu=0.25", "time.end = 3"});
  CHECK(cfg.real_value("physics.nu") == 0.25);
  CHECK(cfg.setting("physics.nu").origin == "command line");
  CHECK(cfg.real_value("time.end") == 3);
  CHECK_THAT(cfg.to_ini(), Catch::Contains("nu = 0.25  # command line"));
  CHECK_THAT(cfg.to_ini(), Catch::Contains("skin = 0.1  # default"));
  CHECK_THROWS_WITH(load_config(path, {"physics.nu"}),
                    Catch::Contains("expected section.key=value"));
}

TEST_CASE("a wall thinner than the kernel support is refused", "[config]") {
  const std::string path = write_temp("wall.ini", "[scene]\nwall_layers = 1\n");
  CHECK_THROWS_WITH(make_scene(load_config(path, {})),
                    Catch::Contains("scene.wall_layers = 1") && Catch::Contains("use at least 2"));
}

TEST_CASE("a quasi-two-dimensional tank is periodic across y and its column spans it",
          "[config]") {
  const std::string mm = GLACIER_SOURCE_DIR "/configs/martin_moyce.ini";
  const Scene sc = make_scene(load_config(mm, {}));
  CHECK(sc.solver.periodic == std::array<bool, 3>{false, true, false});
  CHECK(sc.solver.domain_hi.y() == Approx(6 * sc.spacing));
  // The column fills [0, a] x [0, width] x [0, 2a]: 20 x 6 x 40 at a / 20, and
  // no boundary particle stands across y (the tank has no side walls).
  CHECK(sc.particles.count(Kind::Fluid) == 20 * 6 * 40);
  real ylo = 1, yhi = -1;
  for (Index i = 0; i < sc.particles.size(); ++i)
    if (sc.particles.kind[i] == Kind::Boundary) {
      ylo = std::min(ylo, sc.particles.x[i].y());
      yhi = std::max(yhi, sc.particles.x[i].y());
    }
  CHECK(ylo == Approx(0.5 * sc.spacing));
  CHECK(yhi == Approx(5.5 * sc.spacing));
  // A column narrower than the tank cannot be periodic across it.
  CHECK_THROWS_WITH(make_scene(load_config(mm, {"dam.size=0.05715 0.01 0.1143"})),
                    Catch::Contains("command line: dam.size = 0.05715 0.01 0.1143") &&
                        Catch::Contains("must span the tank's width"));
}

TEST_CASE("every declared key has a description and a default that passes its own check",
          "[config]") {
  Config cfg;  // defaults pass their own validation
  for (const ParamSpec& p : parameter_specs()) {
    INFO(p.key);
    CHECK_FALSE(p.description.empty());
    CHECK(p.key.find('.') != std::string::npos);
    CHECK_NOTHROW(cfg.set(p.key, p.default_value, "default"));
  }
}

TEST_CASE("docs/config.md is generated from the declarations", "[config]") {
  const fs::path doc = fs::path(GLACIER_SOURCE_DIR) / "docs" / "config.md";
  INFO("regenerate with: build/release/glacier_sph --print-config-doc > docs/config.md");
  CHECK(slurp(doc) == config_reference_markdown());
}

TEST_CASE("the executable's exit codes", "[config][app]") {
  const std::string cfg = std::string(GLACIER_SOURCE_DIR) + "/configs/film.ini";
  auto run = [](const std::string& args) { return run_app(args).exit_code; };
  CHECK(run(cfg + " --dry-run") == kExitOk);
  CHECK(run("--help") == kExitOk);
  CHECK(run("--version") == kExitOk);
  CHECK(run(cfg + " --no-such-flag") == kExitUsage);
  CHECK(run("") == kExitUsage);
  CHECK(run(cfg + " --dry-run --set physics.nu=-1") == kExitConfig);
  CHECK(run(cfg + " --dry-run --physics.nuu 1") == kExitUsage);  // unknown option
  CHECK(run(cfg + " --dry-run --set physics.nuu=1") == kExitConfig);
  CHECK(run("/nonexistent.ini --dry-run") == kExitConfig);
  const fs::path out = fs::temp_directory_path() / "glacier_exit codes";
  fs::remove_all(out);
  const std::string run_args =
      cfg + " --quiet --set time.end=0.01 --set \"output.dir=" + out.string() + "\"";
  CHECK(run(run_args) == kExitOk);
  CHECK(run(run_args) == kExitIo);  // refuses to overwrite the first run's snapshots
  CHECK(run(run_args + " --overwrite") == kExitOk);
  CHECK(run(cfg + " --dry-run --log /nonexistent/dir/log.txt") == kExitIo);
}

TEST_CASE("a config path that is not a readable regular file is a config error naming it",
          "[config][app]") {
  const fs::path dir = fs::temp_directory_path() / "glacier_config_is_a_folder";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // A folder read as a stream is empty: before this check it ran the default
  // scene with every default and wrote output.
  const test::AppRun r = test::run_app(
      dir.string() + " --quiet --set time.end=0.01 --set output.dir=" + (dir / "out").string());
  CHECK(r.exit_code == kExitConfig);
  CHECK_THAT(r.err, Catch::Contains(dir.string()) && Catch::Contains("is a directory"));
  CHECK_FALSE(fs::exists(dir / "out"));
  CHECK_THROWS_WITH(load_config((dir / "missing.ini").string(), {}),
                    Catch::Contains("missing.ini") && Catch::Contains("does not exist"));
  CHECK_THROWS_AS(load_config("/dev/null", {}), ConfigError);  // not a regular file
  fs::remove_all(dir);
}

TEST_CASE("an accuracy preset fills the keys left at their defaults, and explicit keys win",
          "[config][preset]") {
  const std::string path = write_temp("preset.ini",
                                      "[scene]\ntype = film\naccuracy = draft\n"
                                      "[correction]\nmax_iterations = 7\n");
  const Config cfg = load_config(path, {});
  CHECK(cfg.real_value("correction.tolerance") == Approx(1e-2));
  CHECK(cfg.setting("correction.tolerance").origin.find("scene.accuracy = draft") == 0);
  CHECK(cfg.int_value("correction.max_iterations") == 7);  // the file wins
  CHECK(cfg.setting("correction.max_iterations").origin == path + ":5");
  // The command line wins too, over the preset and the file.
  const Config cli = load_config(path, {"time.cfl=0.3", "scene.accuracy=precise"});
  CHECK(cli.real_value("time.cfl") == Approx(0.3));
  CHECK(cli.real_value("correction.tolerance") == Approx(1e-4));
  // custom sets nothing.
  const Config custom = load_config(path, {"scene.accuracy=custom"});
  CHECK(custom.setting("correction.tolerance").origin == "default");
  // Every preset names declared keys with values that pass their checks.
  for (const AccuracyPreset& p : accuracy_presets()) {
    Config c;
    for (const auto& [key, value] : p.values) CHECK_NOTHROW(c.set(key, value, "preset"));
  }
}

TEST_CASE("scene.resolution refines the film, the column and the dam break", "[config][preset]") {
  const std::string path = write_temp("res.ini",
                                      "[scene]\ntype = film\nlayers = 10\nwidth = 6\n"
                                      "spacing = 0.1\n[time]\ndt = 0.001\n");
  const SceneParams film = scene_params(load_config(path, {"scene.resolution=2"}));
  const FilmSetup& f = std::get<FilmSetup>(film.geometry);
  CHECK(f.layers == 20);
  CHECK(f.width == 12);
  CHECK(f.spacing == Approx(0.05));
  CHECK(film.solver.dt == Approx(0.00025));
  CHECK(f.depth() == Approx(1.0));  // the same film, twice as fine
  // The spacing is kept as worked out, and h derived from it once.
  const Scene sc =
      build_scene(scene_params(load_config(path, {"scene.resolution=2", "kernel.h_factor=1.3"})));
  CHECK(sc.spacing == 0.1 / 2.0);
  CHECK(sc.solver.h == 1.3 * (0.1 / 2.0));
  const Config dam =
      load_config(GLACIER_SOURCE_DIR "/configs/dam_break_coarse.ini", {"scene.resolution=2"});
  CHECK(std::get<DamBreakSetup>(scene_params(dam).geometry).spacing == Approx(0.025));
  // The slope counts its sizes in particles: only 1 is allowed, and a preset leaves it.
  const std::string slope = GLACIER_SOURCE_DIR "/configs/obstacle_slope.ini";
  CHECK_THROWS_WITH(make_scene(load_config(slope, {"scene.resolution=2"})),
                    Catch::Contains("scene.resolution = 2") && Catch::Contains("obstacle_slope"));
  const Config precise = load_config(slope, {"scene.accuracy=precise"});
  CHECK(precise.real_value("scene.resolution") == 1);
  CHECK(precise.real_value("correction.chebyshev") == Approx(0.95));
  CHECK(precise.real_value("correction.tolerance") == Approx(1e-3));  // set in the file
}

TEST_CASE("clusters.link_distance is read in spacings and refused past the kernel support",
          "[config][clusters]") {
  // The film at resolution 2 and h = 1.3 spacings: a spacing is 0.05, the support 2.6 spacings.
  const std::string film = GLACIER_SOURCE_DIR "/configs/film.ini";
  const std::vector<std::string> base{"scene.resolution=2", "kernel.h_factor=1.3",
                                      "clusters.enabled=true", "clusters.epsilon=0.01"};
  auto with = [&](const std::string& set) {
    std::vector<std::string> sets = base;
    sets.push_back(set);
    return load_config(film, sets);
  };
  const real s = 0.1 / 2.0;
  CHECK(scene_params(with("clusters.link_distance=1.1")).solver.cluster_link_distance ==
        Approx(1.1 * s));
  CHECK(scene_params(with("clusters.link_distance=2.6")).solver.cluster_link_distance ==
        Approx(2.6 * s));
  CHECK(scene_params(load_config(film, base)).solver.cluster_link_distance == 0);  // the support
  CHECK_THROWS_WITH(scene_params(with("clusters.link_distance=2.7")),
                    Catch::Contains("command line") && Catch::Contains("clusters.link_distance = 2.7") &&
                        Catch::Contains("[0, 2.6] spacings"));
}

// The revision a snapshot records is the one --version prints, and, in a git
// checkout, the commit the sources are at: it is read when the executable is
// built, not when the build was configured (a build configured at an older
// commit used to stamp that one).
TEST_CASE("snapshots record the revision the executable was built from", "[config][app]") {
  const fs::path dir = fs::temp_directory_path() / "glacier_revision";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const test::AppRun version = run_app("--version");
  REQUIRE(version.exit_code == 0);
  const std::string printed = version.out;
  const std::string prefix = "glacier_sph ";
  REQUIRE(printed.rfind(prefix, 0) == 0);
  const std::size_t open = printed.find('('), close = printed.find(')');
  REQUIRE(open != std::string::npos);
  REQUIRE(close > open + 1);
  const std::string revision = printed.substr(open + 1, close - open - 1);
  const std::string cfg = std::string(GLACIER_SOURCE_DIR) + "/configs/film.ini";
  const fs::path out = dir / "run";
  REQUIRE(run_app(cfg + " --quiet --set time.end=0.01 --set \"output.dir=" + out.string() + "\"")
              .exit_code == 0);
  const SnapshotMeta meta = read_snapshot((out / "snapshot_000000.h5").string()).meta;
  CHECK(meta.git_revision == revision);
  // The sources' commit, where git can tell it.
  const fs::path head = dir / "head.txt";
  const std::string git = "git -C \"" + std::string(GLACIER_SOURCE_DIR) +
                          "\" rev-parse --short=12 HEAD > \"" + head.string() + "\" 2> /dev/null";
  if (test::run_shell(git) == 0) {
    const std::string commit = slurp(head).substr(0, 12);
    INFO("built from " << revision << ", sources at " << commit
                       << " (a commit since the last build? rebuild, then test)");
    CHECK(revision.rfind(commit, 0) == 0);
  } else {
    CHECK(revision == "unknown");
  }
}
