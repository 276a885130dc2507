// Recorder: snapshot schedule, the output folder checks, switches that write nothing.
#include <catch2/catch.hpp>
#include <filesystem>
#include <fstream>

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
std::vector<std::string> record(RecorderOptions opt, real end_time) {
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
  rec.start(sc.particles);
  const Solver* last = nullptr;
  run_scene(sc, nullptr, 0, [&](const Solver& s, const Particles& p, const StepStats& st) {
    rec.after_step(s, p, st, "viscous", 0.0);
    last = &s;
    if (s.time() >= sc.end_time - 1e-12) rec.finish(s, p);
  });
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
