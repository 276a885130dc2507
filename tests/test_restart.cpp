// Restart: a run continued from a snapshot takes exactly the steps the
// uninterrupted run takes; signals and kills lose nothing; a config that would
// change the physics, or a damaged snapshot, is refused with a clear error.
#include <omp.h>

#include <catch2/catch.hpp>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "glacier/app/config.hpp"
#include "glacier/app/output.hpp"
#include "glacier/app/restart.hpp"
#include "glacier/app/run.hpp"
#include "glacier/scene/scenes.hpp"
#include "support/run_app.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
const std::string kConfigs = std::string(GLACIER_SOURCE_DIR) + "/configs/";

Scene scene(const std::string& config, const std::vector<std::string>& sets) {
  return make_scene(load_config(kConfigs + config, sets));
}

using Catch::Matchers::Contains;

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::ostringstream os;
  os << in.rdbuf();
  return os.str();
}

// Positions and velocities equal to the last bit, and the same particles.
void require_identical(const Particles& a, const Particles& b) {
  REQUIRE(a.size() == b.size());
  for (Index i = 0; i < a.size(); ++i) {
    REQUIRE(a.id[i] == b.id[i]);
    REQUIRE(a.x[i] == b.x[i]);
    REQUIRE(a.v[i] == b.v[i]);
    REQUIRE(a.cluster[i] == b.cluster[i]);
  }
}

// 2n steps straight, against n steps, a snapshot written and read back, a
// scene built afresh from the config and restored from it, and n more steps.
void check_restart(const std::string& config, const std::vector<std::string>& sets, long n) {
  Scene straight = scene(config, sets);
  run_scene(straight, nullptr, 0, {}, 2 * n);

  Scene first = scene(config, sets);
  RestartState state;
  run_scene(
      first, nullptr, 0,
      [&](const Solver& s, const Particles&, const StepStats& st) {
        if (st.last) state = restart_state(first, s);
      },
      n);
  const fs::path file = fs::temp_directory_path() / "glacier_restart_point.h5";
  SnapshotMeta meta;
  meta.step = state.step;
  meta.time = state.time;
  meta.restart = state;
  write_snapshot(file.string(), first.particles, meta);
  SnapshotData back = read_snapshot(file.string());
  REQUIRE(back.meta.restart);

  Scene second = scene(config, sets);
  restore_scene(second, std::move(back.particles), *back.meta.restart);
  const RunSummary sum = run_scene(second, nullptr, 0, {}, n, &*back.meta.restart);
  CHECK(sum.steps == n);
  require_identical(straight.particles, second.particles);
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// The snapshot with the highest index in `dir`.
fs::path newest(const fs::path& dir) {
  fs::path best;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.size() == 18 && name.rfind("snapshot_", 0) == 0 && e.path() > best) best = e.path();
  }
  return best;
}

// Reads every snapshot under a final name in `dir` (none may be half-written);
// returns how many there are, and whether a temporary file was left.
int check_complete_snapshots(const fs::path& dir, bool* tmp_left = nullptr) {
  int complete = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (tmp_left && name.find(".tmp") != std::string::npos) *tmp_left = true;
    if (name.size() == 18 && name.rfind("snapshot_", 0) == 0) {
      CHECK_NOTHROW(read_snapshot(e.path().string()));
      ++complete;
    }
  }
  return complete;
}

// The kill-and-resume tests run the executable a dozen times over; under the
// sanitizers that takes minutes and tests nothing the other restart cases do
// not (the same write, read and restore code). They run in the Release suite.
// (gcc defines __SANITIZE_*__; clang answers __has_feature.)
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
constexpr bool kSanitized = true;
#elif defined(__has_feature)
constexpr bool kSanitized = __has_feature(address_sanitizer) || __has_feature(thread_sanitizer);
#else
constexpr bool kSanitized = false;
#endif
}  // namespace

TEST_CASE("a restarted run matches the straight run to the last bit", "[restart]") {
  SECTION("the film: periodic, implicit viscosity with its warm start") {
    check_restart("film.ini", {"viscosity.method=implicit", "time.dt=0.005"}, 23);
  }
  SECTION("the coarse dam break: adaptive steps, lists reused, linearized, a max tolerance") {
    check_restart("dam_break_coarse.ini", {}, 17);
  }
  SECTION("the coarse dam break, nonlinear with the denominator kept") {
    check_restart("dam_break_coarse.ini", {"correction.linearize=false"}, 17);
  }
  SECTION("the coarse dam break with the linearized correction, two rounds") {
    check_restart("dam_break_coarse.ini",
                  {"correction.max_tolerance=0", "correction.linear_rounds=2"}, 17);
  }
  SECTION("the seed scene: inflow, outflow, clusters and fluidization") {
    check_restart("obstacle_slope_balance.ini", {}, 150);
  }
  SECTION("the seed scene as a glacier: bodies, yield, members moving alone, frozen pairs") {
    // The shipped config on a bed 30 long with the pillar at x = 14: the ice
    // meets the pillar from about step 40, and members move alone in most
    // steps after it.
    check_restart("obstacle_slope.ini", {"slope.length=30", "pillar.x=14"}, 40);
  }
  SECTION("the Glen slab: the Stokes solve warm-started from the saved pressure") {
    check_restart("glen_slab.ini", {}, 8);
  }
}

TEST_CASE("1 and 2 threads, and two runs, give the same result to the bit", "[restart][threads]") {
  // Sums add fixed blocks in order; every other stage writes per particle.
  // The config's linearized correction, and the nonlinear one.
  const bool linearized = GENERATE(true, false);
  INFO("linearized " << linearized);
  auto run_with = [&](int threads) {
    omp_set_num_threads(threads);
    Scene sc = scene("dam_break_coarse.ini",
                     {linearized ? "correction.linearize=true" : "correction.linearize=false"});
    run_scene(sc, nullptr, 0, {}, 15);
    return sc.particles;
  };
  const int before = omp_get_max_threads();
  const Particles one = run_with(1), two = run_with(2), again = run_with(2);
  omp_set_num_threads(before);
  require_identical(one, two);
  require_identical(two, again);  // and run to run: the spread is zero
}

TEST_CASE("the Stokes regime gives the same result to the bit on 1 and 2 threads",
          "[restart][threads][stokes]") {
  auto run_with = [&](int threads) {
    omp_set_num_threads(threads);
    Scene sc = scene("glen_slab.ini", {});
    run_scene(sc, nullptr, 0, {}, 6);
    return sc.particles;
  };
  const int before = omp_get_max_threads();
  const Particles one = run_with(1), two = run_with(2);
  omp_set_num_threads(before);
  require_identical(one, two);
}

TEST_CASE("only keys that change the physics count as a difference", "[restart][config]") {
  const Config a = load_config(kConfigs + "film.ini", {});
  const Config b = load_config(kConfigs + "film.ini",
                               {"output.dir=elsewhere", "time.end=9", "output.interval=1"});
  CHECK(physics_differences(a.to_ini(), b.to_ini()).empty());
  const Config c = load_config(kConfigs + "film.ini", {"correction.tolerance=1e-4"});
  const auto d = physics_differences(a.to_ini(), c.to_ini());
  REQUIRE(d.size() == 1u);
  CHECK(d[0].key == "correction.tolerance");
  CHECK(d[0].snapshot_value == "1e-3");
  CHECK(d[0].current_value == "1e-4");
}

TEST_CASE("a key an older snapshot lacks counts at its default", "[restart][config]") {
  // A snapshot written before viscosity.regularization existed: its config
  // text without that line (friction.regularization, in another section, stays).
  const Config a = load_config(kConfigs + "film.ini", {});
  std::istringstream in(a.to_ini());
  std::string older, line, section;
  int dropped = 0;
  while (std::getline(in, line)) {
    if (!line.empty() && line[0] == '[') section = line;
    if (section == "[viscosity]" && line.rfind("regularization", 0) == 0) {
      ++dropped;
      continue;
    }
    older += line + "\n";
  }
  REQUIRE(dropped == 1);
  std::vector<std::string> defaulted;
  CHECK(physics_differences(older, a.to_ini(), &defaulted).empty());
  CHECK(defaulted == std::vector<std::string>{"viscosity.regularization"});
  // Set to another value now, it is a difference from the default.
  const Config b = load_config(kConfigs + "film.ini", {"viscosity.regularization=0.02"});
  defaulted.clear();
  const auto d = physics_differences(older, b.to_ini(), &defaulted);
  REQUIRE(d.size() == 1u);
  CHECK(d[0].key == "viscosity.regularization");
  CHECK(d[0].snapshot_value == "0.01 (not in the snapshot's older version: its default)");
  CHECK(d[0].current_value == "0.02");
  CHECK(defaulted.empty());
}

namespace {
// A value of `p` other than its default that passes its own check.
std::string other_value(const ParamSpec& p) {
  switch (p.type) {
    case ParamType::Bool:
      return p.default_value == "true" ? "false" : "true";
    case ParamType::Choice:
      return p.choices.back() == p.default_value ? p.choices.front() : p.choices.back();
    case ParamType::Vec3:
      return "0.5 0.25 -2";
    case ParamType::String:
      return p.default_value + "_other";
    case ParamType::Real:
    case ParamType::Int:
      break;
  }
  const double d = std::stod(p.default_value);
  for (const double v : {d + 1, d / 2, 0.5 * (p.min + p.max), p.max, p.min}) {
    std::ostringstream os;
    os << v;
    Config c;
    try {
      c.set(p.key, os.str(), "test");
    } catch (const ConfigError&) {
      continue;
    }
    if (c.real_value(p.key) != d) return os.str();
  }
  return p.default_value;
}
}  // namespace

TEST_CASE("a key flagged as changing the physics is a difference, any other is not",
          "[restart][config]") {
  const Config base;
  int physics = 0, free = 0;
  for (const ParamSpec& p : parameter_specs()) {
    INFO(p.key);
    Config changed;
    const std::string value = other_value(p);
    REQUIRE(value != p.default_value);
    changed.set(p.key, value, "test");
    const std::vector<ConfigDifference> d = physics_differences(base.to_ini(), changed.to_ini());
    if (p.changes_physics) {
      ++physics;
      REQUIRE(d.size() == 1u);
      CHECK(d[0].key == p.key);
      CHECK(d[0].snapshot_value == p.default_value);
      CHECK(d[0].current_value == value);
    } else {
      ++free;
      CHECK(d.empty());
    }
  }
  CHECK(free == 10);  // time.end and the nine output keys
  CHECK(physics > 60);
  // A key the snapshot has and no declaration knows counts as changing the physics.
  const auto gone =
      physics_differences(base.to_ini() + "\n[old]\nkey = 1  # default\n", base.to_ini());
  REQUIRE(gone.size() == 1u);
  CHECK(gone[0].key == "old.key");
  CHECK(gone[0].current_value == "(no such key now)");
  // The resolved text is read by the config's parser: a malformed one is refused.
  CHECK_THROWS_AS(physics_differences("[physics\nnu = 1\n", base.to_ini()), ConfigError);
}

TEST_CASE("the executable restarts, refuses a changed physics without --force, and a bad file",
          "[restart][app]") {
  const fs::path dir = fs::temp_directory_path() / "glacier_restart_app";
  fs::remove_all(dir);
  const std::string film = kConfigs + "film.ini --quiet --set time.end=0.1 " +
                           "--set output.interval=0.05 --set output.dir=" + dir.string();
  REQUIRE(test::run_app(film).exit_code == kExitOk);
  const fs::path mid = dir / "snapshot_000001.h5";
  const SnapshotData straight = read_snapshot((dir / "snapshot_000002.h5").string());

  const test::AppRun refused =
      test::run_app(film + " --restart " + mid.string() + " --set correction.tolerance=1e-4");
  CHECK(refused.exit_code == kExitConfig);
  CHECK_THAT(refused.err, Catch::Contains("correction.tolerance: 1e-3 in the snapshot, 1e-4 now") &&
                              Catch::Contains("--force"));
  CHECK(test::run_app(film + " --restart " + mid.string()).exit_code == kExitOk);
  const SnapshotData again = read_snapshot((dir / "snapshot_000002.h5").string());
  require_identical(straight.particles, again.particles);
  // The diagnostics hold each step once.
  long rows = -1;
  std::ifstream csv(dir / "diagnostics.csv");
  for (std::string line; std::getline(csv, line);) ++rows;
  CHECK(rows == straight.meta.step);
  CHECK(test::run_app(film + " --restart " + mid.string() +
                      " --set correction.tolerance=1e-4 --force")
            .exit_code == kExitOk);
  // output.interval may change on a restart: from t = 0.05 at 0.025, a
  // snapshot falls at the first step at or past 0.075 (dt = 0.001125), and the
  // last at the end; the snapshot's own next time was 0.1.
  REQUIRE(test::run_app(film + " --restart " + mid.string() + " --set output.interval=0.025")
              .exit_code == kExitOk);
  const double dt = 0.001125, t2 = read_snapshot((dir / "snapshot_000002.h5").string()).meta.time;
  CHECK(t2 >= 0.075 - 1e-9);
  CHECK(t2 < 0.075 + dt);
  CHECK(read_snapshot((dir / "snapshot_000003.h5").string()).meta.time >= 0.1 - 1e-9);

  // Damaged files: a clear I/O error naming the file, never a crash.
  const fs::path cut = dir.string() + "_cut.h5", junk = dir.string() + "_junk.h5";
  {
    const std::string bytes = slurp(mid);
    std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
    std::ofstream(junk, std::ios::binary) << "not an HDF5 file at all\n";
  }
  // A snapshot whose stored config does not read as INI.
  const fs::path garbled = dir.string() + "_garbled.h5";
  {
    SnapshotData data = read_snapshot(mid.string());
    data.meta.config_text = "[physics\nnu = 1\n";
    write_snapshot(garbled.string(), data.particles, data.meta);
  }
  for (const fs::path& bad : {cut, junk, garbled, fs::path(dir / "missing.h5")}) {
    INFO(bad);
    const test::AppRun r = test::run_app(film + " --restart " + bad.string());
    CHECK(r.exit_code == kExitIo);
    CHECK_THAT(r.err, Catch::Contains(bad.string()));
  }
}

TEST_CASE("SIGTERM and SIGKILL lose nothing: --resume ends where the straight run ends",
          "[restart][signals][app]") {
  if (kSanitized) {
    WARN("skipped in a sanitizer build: it runs in the Release suite");
    return;
  }
  // The seed scene to t = 250 (500 steps), a snapshot every 2.5 (5 steps), so
  // that much of the run is spent writing and a kill lands in a write.
  const fs::path base = fs::temp_directory_path() / "glacier_kill";
  const std::string args = kConfigs +
                           "obstacle_slope_balance.ini --quiet --set time.end=250 "
                           "--set output.interval=2.5 --set output.dir=";
  fs::remove_all(base);
  REQUIRE(test::run_app(args + (base / "straight").string()).exit_code == kExitOk);
  const SnapshotData straight = read_snapshot(newest(base / "straight").string());

  for (const char* sig : {"TERM", "KILL"}) {
    const fs::path dir = base / sig;
    // timeout sends the signal after 0.7 s; --preserve-status returns ours.
    const int rc = test::run_app_under(std::string("timeout --preserve-status -s ") + sig + " 0.7",
                                       args + dir.string())
                       .exit_code;
    INFO("signal " << sig << ": exit status " << rc);
    // summary.json: SIGTERM's stop is reported; SIGKILL leaves "running".
    const std::string stopped = read_text(dir / "summary.json");
    if (std::string(sig) == "TERM") {
      CHECK(rc == kExitInterrupted);
      CHECK_THAT(stopped, Contains("\"status\": \"interrupted\"") &&
                              Contains("\"exit_code\": 5") && Contains("SIGTERM received"));
    } else {
      CHECK_THAT(stopped, Contains("\"status\": \"running\""));
    }
    // Nothing under a final name is half-written.
    CHECK(check_complete_snapshots(dir) >= 1);
    REQUIRE(test::run_app(args + dir.string() + " --resume").exit_code == kExitOk);
    // SIGTERM's snapshot is one more than the schedule's: compare the last ones.
    const SnapshotData resumed = read_snapshot(newest(dir).string());
    require_identical(straight.particles, resumed.particles);
    CHECK(resumed.meta.step == straight.meta.step);
    const std::string done = read_text(dir / "summary.json");
    // The whole run's maxima, the part before the stop included: the straight run's.
    const std::string whole = read_text(base / "straight" / "summary.json");
    for (const char* key : {"\"worst_density_error\": ", "\"peak_speed\": "}) {
      const auto line = [&](const std::string& text) {
        const std::size_t at = text.find(key);
        return at == std::string::npos ? std::string() : text.substr(at, text.find('\n', at) - at);
      };
      CHECK(!line(whole).empty());
      CHECK(line(done) == line(whole));
    }
    CHECK_THAT(done, Contains("\"status\": \"finished\"") &&
                         Contains("\"steps\": " + std::to_string(straight.meta.step) + ",") &&
                         Contains("\"restarted_from\": \"" + dir.string() + "/snapshot_") &&
                         Contains("\"largest_cluster_share\": "));
  }
}

TEST_CASE(
    "SIGKILL in the middle of a snapshot write: --resume continues from the last complete one",
    "[restart][signals][app]") {
  if (kSanitized) {
    WARN("skipped in a sanitizer build: it runs in the Release suite");
    return;
  }
  // The coarse dam break (35 000 particles: a 3 MB compressed snapshot, tens
  // of milliseconds to write) is killed the moment a snapshot's temporary file
  // appears, so the kill lands inside the write. Should the write win the race
  // (no temporary file left), the attempt is repeated, up to 5 times.
  const fs::path base = fs::temp_directory_path() / "glacier_kill_write";
  fs::remove_all(base);
  const std::string args = kConfigs + "dam_break_coarse.ini --quiet --set time.end=0.12 " +
                           "--set output.interval=0.015 --set output.dir=";
  REQUIRE(test::run_app(args + (base / "straight").string()).exit_code == kExitOk);
  const SnapshotData straight = read_snapshot(newest(base / "straight").string());
  bool landed = false;
  fs::path dir;
  for (int attempt = 0; attempt < 5 && !landed; ++attempt) {
    dir = base / ("killed" + std::to_string(attempt));
    const std::string watch = "bash -c '" + test::app_path() + " " + args + dir.string() +
                              " > /dev/null 2>&1 & pid=$!; " + "for i in $(seq 100000); do ls " +
                              dir.string() + "/*_00000[2-9].h5.tmp > /dev/null " +
                              "2>&1 && break; done; kill -9 $pid; wait $pid; exit 0'";
    REQUIRE(test::run_shell(watch) == 0);
    check_complete_snapshots(dir, &landed);  // nothing under a final name half-written
  }
  CHECK(landed);  // a kill did land inside a write
  REQUIRE(test::run_app(args + dir.string() + " --resume").exit_code == kExitOk);
  const SnapshotData resumed = read_snapshot(newest(dir).string());
  require_identical(straight.particles, resumed.particles);
}

TEST_CASE("a disk that fills during the run: a clear I/O error, the snapshots so far intact",
          "[restart][io][app]") {
  // A 600 KiB tmpfs where it can be mounted (as root): the film writes a
  // 50 KiB snapshot every 0.05, and the disk fills within the run. Elsewhere a
  // 300 KiB file-size limit (ulimit -f), which fails the write that crosses it
  // the same way: the diagnostics (550 KiB by the end) cross it mid-run.
  const fs::path dir = fs::temp_directory_path() / "glacier_full_disk";
  test::run_shell("umount " + dir.string() + " > /dev/null 2>&1");
  fs::remove_all(dir);
  fs::create_directories(dir);
  const bool tmpfs =
      test::run_shell("mount -t tmpfs -o size=600k tmpfs " + dir.string() + " 2> /dev/null") == 0;
  const fs::path out = dir / "out";
  const std::string args = kConfigs + "film.ini --quiet --set output.interval=0.05 " +
                           "--set output.dir=" + out.string();
  const test::AppRun r =
      test::run_app_under(tmpfs ? "" : "bash -c 'ulimit -f 300; exec \"$0\" \"$@\"'", args);
  INFO((tmpfs ? "tmpfs" : "ulimit -f") << ": " << r.err);
  CHECK(r.exit_code == kExitIo);
  // The write that fails names its file: a snapshot, the series (snapshot.xmf)
  // or the diagnostics, whichever crosses the limit first.
  CHECK_THAT(r.err, Catch::Contains(out.string()) &&
                        (Catch::Contains("snapshot") || Catch::Contains("diagnostics")));
  // Every snapshot under a final name, and every one the series lists, reads;
  // the failed write left no temporary file behind.
  bool tmp_left = false;
  const int complete = check_complete_snapshots(out, &tmp_left);
  CHECK(complete >= 2);
  CHECK_FALSE(tmp_left);
  const std::string xmf = slurp(out / "snapshot.xmf");
  for (int k = 0; k < complete + 2; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "snapshot_%06d.h5", k);
    if (xmf.find(name) != std::string::npos) CHECK(fs::exists(out / name));
  }
  // The Glen slab's larger snapshots make the write fail at another place
  // (closing a dataset): HDF5's own exit handler crashed there before the
  // executable turned it off (skip_hdf5_exit_cleanup).
  if (tmpfs) {
    fs::remove_all(out);
    const fs::path out2 = dir / "glen";
    const test::AppRun g = test::run_app(kConfigs + "glen_slab.ini --quiet --set time.end=10 " +
                                         "--set output.interval=0.1 --set output.dir=" +
                                         out2.string());
    INFO("glen slab: " << g.err);
    CHECK(g.exit_code == kExitIo);
    test::run_shell("umount " + dir.string());
  }
}

TEST_CASE("output.fields and restart_every: --resume continues from the newest restart point",
          "[restart][layout][app]") {
  // The film to t = 0.05 with a snapshot every 0.01: 0 .. 5 (the last at
  // t = 0.050625), position and velocity alone but in restart points 0, 3
  // and the last.
  const fs::path base = fs::temp_directory_path() / "glacier_restart_every";
  fs::remove_all(base);
  const std::string args = kConfigs + "film.ini --quiet --set time.end=0.05 " +
                           "--set output.interval=0.01 --set output.fields=position,velocity " +
                           "--set output.restart_every=3 --set output.dir=";
  REQUIRE(test::run_app(args + (base / "straight").string()).exit_code == kExitOk);
  const SnapshotData straight = read_snapshot(newest(base / "straight").string());
  for (int k = 0; k <= 5; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "snapshot_%06d.h5", k);
    INFO(name);
    CHECK(snapshot_is_restart_point((base / "straight" / name).string()) ==
          (k == 0 || k == 3 || k == 5));
  }
  // A snapshot that is no restart point is refused as one.
  const test::AppRun refused =
      test::run_app(args + (base / "other").string() + " --restart " +
                    (base / "straight" / "snapshot_000004.h5").string());
  CHECK(refused.exit_code == kExitIo);
  CHECK_THAT(refused.err, Contains("snapshot_000004.h5") && Contains("holds no restart state"));
  // A run that got to snapshot 4 (its last one lost): --resume takes 3.
  fs::copy(base / "straight", base / "cut");
  fs::remove(base / "cut" / "snapshot_000005.h5");
  const test::AppRun resumed = test::run_app(args + (base / "cut").string() + " --resume");
  REQUIRE(resumed.exit_code == kExitOk);
  CHECK_THAT(resumed.out, Contains("restarting from " + (base / "cut").string() +
                                   "/snapshot_000003.h5"));
  const SnapshotData end = read_snapshot(newest(base / "cut").string());
  require_identical(straight.particles, end.particles);
  CHECK(end.meta.step == straight.meta.step);
}
