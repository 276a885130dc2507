// Recorder: snapshot schedule, the output folder checks, switches that write nothing.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "glacier/app/recorder.hpp"
#include "glacier/app/run.hpp"
#include "glacier/core/error.hpp"
#include "glacier/scene/scenes.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {
fs::path fresh_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("glacier_rec_" + name);
  fs::remove_all(d);
  return d;
}

// A small film run recorded with the given options; returns the recorder's files.
// With `stop_at` > 0 the run stops after the step that reaches it, as a
// SIGTERM stop does (finish, then no more steps); `restart` gives the
// snapshots a restart state.
std::vector<std::string> record(RecorderOptions opt, real end_time, real stop_at = 0,
                                bool restart = false) {
  FilmSetup f;
  f.width = 5;  // periodic length 1.25 >= twice the search radius 0.55
  f.layers = 4;
  f.bed_layers = 3;
  f.spacing = 0.25;
  SolverParams sp;
  sp.h = f.spacing;
  sp.nu = 1;
  sp.gravity = Vec3(2, 0, -11.3426);
  sp.dt = 0.01;
  Scene sc = make_film(f, sp, end_time);
  Recorder rec(std::move(opt));
  const Solver* last = nullptr;
  if (restart)
    rec.set_restart_source([&] {
      RestartState r;
      r.step = last ? last->step_count() : 0;
      return r;
    });
  rec.start(sc.particles);
  struct Stopped {};
  try {
    run_scene(sc, nullptr, 0, [&](const Solver& s, const Particles& p, const StepStats& st) {
      last = &s;
      rec.after_step(s, p, st, "viscous", 0.0);
      if (s.time() >= sc.end_time - 1e-12) rec.finish(s, p);
      if (stop_at > 0 && s.time() >= stop_at - 1e-12) {
        rec.finish(s, p);
        throw Stopped{};
      }
    });
  } catch (const Stopped&) {
  }
  REQUIRE(last != nullptr);
  return rec.written();
}
}  // namespace

TEST_CASE("snapshots at t = 0, every interval, and the end", "[recorder]") {
  const fs::path dir = fresh_dir("schedule");
  RecorderOptions opt;
  opt.dir = dir.string();
  opt.interval = 0.1;
  const auto files = record(opt, 0.35);  // 35 steps of 0.01
  REQUIRE(files.size() == 5u);           // 0, 0.1, 0.2, 0.3, 0.35
  const double expect[] = {0, 0.1, 0.2, 0.3, 0.35};
  for (std::size_t k = 0; k < files.size(); ++k) {
    const SnapshotData d = read_snapshot(files[k]);
    CHECK(d.meta.time == Approx(expect[k]).margin(1e-9));
  }
  CHECK(fs::exists(dir / "snapshot.xmf"));
  std::ifstream csv(dir / "diagnostics.csv");
  int lines = 0;
  for (std::string l; std::getline(csv, l);) ++lines;
  CHECK(lines == 1 + 35);
}

TEST_CASE("interval 0 writes only the first and the last state", "[recorder]") {
  RecorderOptions opt;
  opt.dir = fresh_dir("firstlast").string();
  const auto files = record(opt, 0.05);
  REQUIRE(files.size() == 2u);
  CHECK(read_snapshot(files[0]).meta.step == 0);
  CHECK(read_snapshot(files[1]).meta.step == 5);
}

TEST_CASE("switched-off outputs write nothing", "[recorder]") {
  const fs::path dir = fresh_dir("off");
  RecorderOptions opt;
  opt.dir = dir.string();
  opt.snapshots = false;
  opt.diagnostics = false;
  CHECK(record(opt, 0.03).empty());
  CHECK(fs::is_empty(dir));
}

TEST_CASE("an earlier run's snapshots are kept unless overwrite is asked for", "[recorder]") {
  const fs::path dir = fresh_dir("existing");
  RecorderOptions opt;
  opt.dir = dir.string();
  record(opt, 0.02);
  CHECK_THROWS_WITH(Recorder(opt),
                    Catch::Contains("already holds snapshots") && Catch::Contains("--overwrite"));
  opt.overwrite = true;
  CHECK_NOTHROW(Recorder(opt));
  opt.overwrite = false;
  opt.prefix = "other";
  CHECK_NOTHROW(Recorder(opt));
}

TEST_CASE("an output folder that cannot be made is an I/O error before the run", "[recorder]") {
  const fs::path file = fs::temp_directory_path() / "glacier_rec_plain_file";
  std::ofstream(file) << "x";
  RecorderOptions opt;
  opt.dir = (file / "sub").string();
  try {
    Recorder r(opt);
    FAIL("no error");
  } catch (const IoError& e) {
    CHECK_THAT(e.what(), Catch::Contains(opt.dir));
    CHECK(e.exit_code() == kExitIo);
  }
  opt.dir = fresh_dir("prefix").string();
  opt.prefix = "a/b";
  CHECK_THROWS_AS(Recorder(opt), ConfigError);
}

TEST_CASE("output.restart_every: every n-th snapshot and the last one are restart points",
          "[recorder][layout]") {
  auto points = [](const std::vector<std::string>& files) {
    std::vector<int> out;
    for (std::size_t k = 0; k < files.size(); ++k)
      if (snapshot_is_restart_point(files[k])) out.push_back(static_cast<int>(k));
    return out;
  };
  RecorderOptions opt;
  opt.interval = 0.1;
  opt.restart_every = 2;
  opt.meta.layout.fields = {"velocity"};
  // 0, 0.1, 0.2, 0.3, 0.35: the end is a restart point out of the schedule.
  opt.dir = fresh_dir("every_end").string();
  CHECK(points(record(opt, 0.35, 0, true)) == std::vector<int>{0, 2, 4});
  // 0, 0.1, 0.2, 0.3: the end is the scheduled snapshot 3, a restart point too.
  opt.dir = fresh_dir("every_scheduled").string();
  CHECK(points(record(opt, 0.3, 0, true)) == std::vector<int>{0, 2, 3});
  // Stopped after the step that wrote snapshot 1 (no restart point): it is
  // written again, as one, under its own name.
  opt.dir = fresh_dir("every_stopped").string();
  const auto files = record(opt, 0.35, 0.1, true);
  CHECK(files.size() == 2u);
  CHECK(points(files) == std::vector<int>{0, 1});
  CHECK(read_snapshot(files[1]).meta.time == Approx(0.1).margin(1e-9));
  // The XDMF lists the one particle field at the root.
  std::ifstream xmf(fs::path(opt.dir) / "snapshot.xmf");
  const std::string text((std::istreambuf_iterator<char>(xmf)), std::istreambuf_iterator<char>());
  CHECK_THAT(text, Catch::Contains("Name=\"velocity\"") && !Catch::Contains("Name=\"density\""));
}

TEST_CASE("output.fields: all, a list, and the errors naming the key, value and origin",
          "[recorder][layout]") {
  const OutputFields all = parse_output_fields("all", "a.ini:3", false);
  CHECK(all.particle == particle_field_names());
  CHECK(all.extra.empty());
  CHECK(parse_output_fields("all", "a.ini:3", true).extra.size() == 3u);
  // Any order, commas or spaces, position allowed: written in the file's order.
  const OutputFields some = parse_output_fields("id, position velocity,viscosity", "x", true);
  CHECK(some.particle == std::vector<std::string>{"velocity", "id"});
  CHECK(some.extra == std::vector<std::string>{"viscosity"});
  CHECK(parse_output_fields("position", "x", false).particle.empty());
  CHECK_THROWS_WITH(parse_output_fields("position, speed", "a.ini:7", false),
                    Catch::Contains("a.ini:7") && Catch::Contains("output.fields") &&
                        Catch::Contains("'speed' is not a snapshot field") &&
                        Catch::Contains("cluster_size"));
  CHECK_THROWS_AS(parse_output_fields("strain_rate", "a.ini:7", false), ConfigError);
}
