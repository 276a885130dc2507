// Snapshot output: HDF5 round trips, atomic writes, failure modes, the XDMF
// index and the diagnostics CSV.
#include <hdf5.h>
#include <unistd.h>

#include <atomic>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "glacier/app/output.hpp"
#include "glacier/app/restart.hpp"
#include "glacier/core/error.hpp"

using namespace glacier;
namespace fs = std::filesystem;

namespace {

// A fresh folder per test, removed afterwards, so tests cannot see each
// other's files and may run in parallel processes.
class TempDir {
 public:
  TempDir() {
    static std::atomic<int> counter{0};
    path_ = fs::temp_directory_path() /
            ("glacier_output_" + std::to_string(::getpid()) + "_" + std::to_string(counter++));
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

Particles sample_particles(Index n) {
  Particles p;
  for (Index i = 0; i < n; ++i) {
    const double a = 0.1 * i + 1.0 / 3.0;
    p.add(i % 4 == 0 ? Kind::Boundary : Kind::Fluid, Vec3(a, -a * 1e-300, a * 1e300), 2.5 + i,
          917.0 + 1e-13 * i, std::numeric_limits<std::uint64_t>::max() - static_cast<unsigned>(i));
    p.v[i] = Vec3(std::sqrt(2.0) * i, -0.0, 1e-310);
    p.cluster[i] = i % 3 == 0 ? kNoCluster : i / 3;
    p.cluster_size[i] = i % 3 == 0 ? 1 : 2 + i;
  }
  return p;
}

SnapshotMeta sample_meta() {
  SnapshotMeta m;
  m.time = 12.000000000000002;
  m.step = 1234567890123L;
  m.config_text =
      "[scene]\nname = \"slab\"  # quotes, commas, tabs\t and UTF-8: \xc3\xa9\xe2\x88\x87\n";
  m.version = "0.1.0";
  m.git_revision = "0123456789abcdef0123456789abcdef01234567-dirty";
  return m;
}

void require_same(const Particles& a, const Particles& b) {
  REQUIRE(a.size() == b.size());
  for (Index i = 0; i < a.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      // Bitwise equality: -0.0 and denormals must survive too.
      REQUIRE(std::signbit(a.x[i][k]) == std::signbit(b.x[i][k]));
      REQUIRE(a.x[i][k] == b.x[i][k]);
      REQUIRE(std::signbit(a.v[i][k]) == std::signbit(b.v[i][k]));
      REQUIRE(a.v[i][k] == b.v[i][k]);
    }
    REQUIRE(a.rho[i] == b.rho[i]);
    REQUIRE(a.mass[i] == b.mass[i]);
    REQUIRE(a.kind[i] == b.kind[i]);
    REQUIRE(a.cluster[i] == b.cluster[i]);
    REQUIRE(a.cluster_size[i] == b.cluster_size[i]);
    REQUIRE(a.id[i] == b.id[i]);
    REQUIRE(b.v_prev[i] == b.v[i]);
  }
}

void require_same(const SnapshotMeta& a, const SnapshotMeta& b) {
  REQUIRE(a.time == b.time);
  REQUIRE(a.step == b.step);
  REQUIRE(a.config_text == b.config_text);
  REQUIRE(a.version == b.version);
  REQUIRE(a.git_revision == b.git_revision);
}

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + 1)) ++n;
  return n;
}

std::vector<std::string> dir_entries(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  return names;
}

std::string message_of(const std::string& path) {
  try {
    read_snapshot(path);
  } catch (const IoError& e) {
    return e.what();
  }
  return "(no IoError)";
}

}  // namespace

TEST_CASE("a snapshot round trip keeps every field and the metadata exactly", "[output]") {
  TempDir dir;
  const std::string path = dir.file("snap_000010.h5");
  const Particles p = sample_particles(37);
  const SnapshotMeta meta = sample_meta();
  write_snapshot(path, p, meta);

  const SnapshotData d = read_snapshot(path);
  require_same(p, d.particles);
  require_same(meta, d.meta);
  REQUIRE(dir_entries(dir.path()) == std::vector<std::string>{"snap_000010.h5"});
}

TEST_CASE("a large snapshot (chunked, compressed) round trips", "[output]") {
  TempDir dir;
  const std::string path = dir.file("big.h5");
  const Particles p = sample_particles(20000);
  SnapshotMeta meta = sample_meta();
  // Over HDF5's 64 KiB limit for compactly stored attributes.
  meta.config_text = std::string(200000, 'c') + "\nend";
  write_snapshot(path, p, meta);
  const SnapshotData d = read_snapshot(path);
  require_same(p, d.particles);
  require_same(meta, d.meta);
}

TEST_CASE("an empty snapshot round trips", "[output]") {
  TempDir dir;
  const std::string path = dir.file("empty.h5");
  SnapshotMeta meta = sample_meta();
  meta.config_text.clear();
  meta.git_revision.clear();
  write_snapshot(path, Particles{}, meta);
  const SnapshotData d = read_snapshot(path);
  REQUIRE(d.particles.size() == 0);
  REQUIRE(d.particles.v_prev.empty());
  require_same(meta, d.meta);
}

TEST_CASE("a snapshot holds the connectivity 0..N-1 for XDMF", "[output]") {
  TempDir dir;
  const std::string path = dir.file("conn.h5");
  write_snapshot(path, sample_particles(9), sample_meta());
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  const hid_t ds = H5Dopen2(f, "connectivity", H5P_DEFAULT);
  REQUIRE(ds >= 0);
  std::vector<std::int64_t> c(9, -1);
  REQUIRE(H5Dread(ds, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, c.data()) >= 0);
  H5Dclose(ds);
  H5Fclose(f);
  for (std::int64_t i = 0; i < 9; ++i) REQUIRE(c[static_cast<std::size_t>(i)] == i);
}

TEST_CASE("overwriting a snapshot leaves no temporary file", "[output]") {
  TempDir dir;
  const std::string path = dir.file("snap.h5");
  write_snapshot(path, sample_particles(5), sample_meta());
  SnapshotMeta meta = sample_meta();
  meta.step = 99;
  write_snapshot(path, sample_particles(7), meta);
  REQUIRE_FALSE(fs::exists(path + ".tmp"));
  REQUIRE(dir_entries(dir.path()).size() == 1);
  const SnapshotData d = read_snapshot(path);
  REQUIRE(d.particles.size() == 7);
  REQUIRE(d.meta.step == 99);
}

TEST_CASE("writing into a missing folder throws IoError and leaves nothing", "[output]") {
  TempDir dir;
  const std::string path = dir.file("no_such_folder/snap.h5");
  try {
    write_snapshot(path, sample_particles(3), sample_meta());
    FAIL("no IoError");
  } catch (const IoError& e) {
    REQUIRE(std::string(e.what()).find(path) != std::string::npos);
    REQUIRE(e.exit_code() == kExitIo);
  }
  REQUIRE(dir_entries(dir.path()).empty());
}

TEST_CASE("a truncated snapshot throws IoError naming the file", "[output]") {
  TempDir dir;
  for (Index n : {Index(20), Index(6000)}) {
    const std::string path = dir.file("cut_" + std::to_string(n) + ".h5");
    write_snapshot(path, sample_particles(n), sample_meta());
    fs::resize_file(path, fs::file_size(path) / 2);
    REQUIRE_THROWS_AS(read_snapshot(path), IoError);
    REQUIRE(message_of(path).find(path) != std::string::npos);
  }
}

TEST_CASE("a missing file or a text file throws IoError", "[output]") {
  TempDir dir;
  REQUIRE_THROWS_AS(read_snapshot(dir.file("missing.h5")), IoError);
  REQUIRE(message_of(dir.file("missing.h5")).find("missing.h5") != std::string::npos);

  const std::string text = dir.file("notes.h5");
  std::ofstream(text) << "this is not an HDF5 file\n";
  REQUIRE_THROWS_AS(read_snapshot(text), IoError);
  REQUIRE(message_of(text).find(text) != std::string::npos);

  const std::string empty = dir.file("empty.h5");
  std::ofstream{empty};
  REQUIRE_THROWS_AS(read_snapshot(empty), IoError);
}

TEST_CASE("a dataset of the wrong length is named in the error", "[output]") {
  TempDir dir;
  const std::string path = dir.file("bad.h5");
  write_snapshot(path, sample_particles(10), sample_meta());
  {  // Replace `density` by one element too many.
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    REQUIRE(f >= 0);
    REQUIRE(H5Ldelete(f, "density", H5P_DEFAULT) >= 0);
    const hsize_t dims[1] = {11};
    const hid_t space = H5Screate_simple(1, dims, nullptr);
    const hid_t ds =
        H5Dcreate2(f, "density", H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    REQUIRE(ds >= 0);
    H5Dclose(ds);
    H5Sclose(space);
    H5Fclose(f);
  }
  const std::string msg = message_of(path);
  REQUIRE(msg.find("'density'") != std::string::npos);
  REQUIRE(msg.find("(11,)") != std::string::npos);
  REQUIRE(msg.find(path) != std::string::npos);
}

TEST_CASE("the XDMF series indexes the snapshots with relative paths", "[output]") {
  TempDir dir;
  const std::string xmf = dir.file("series.xmf");
  XdmfSeries series(xmf);
  const std::vector<double> times{0.0, 0.5, 0.1};
  for (std::size_t k = 0; k < times.size(); ++k) {
    const std::string h5 = dir.file("snap_" + std::to_string(k) + ".h5");
    write_snapshot(h5, sample_particles(4 + static_cast<Index>(k)), sample_meta());
    series.add(h5, times[k], 4 + static_cast<Index>(k));
    series.write();  // rewritten after every snapshot, as a run does
  }
  series.add(dir.file("snap_empty.h5"), 0.7, 0);
  series.write();
  REQUIRE_FALSE(fs::exists(xmf + ".tmp"));

  const std::string x = slurp(xmf);
  REQUIRE(x.find("<Xdmf Version=\"3.0\"") != std::string::npos);
  REQUIRE(count_of(x, "<Grid GridType=\"Collection\" CollectionType=\"Temporal\">") == 1);
  REQUIRE(count_of(x, "<Grid Name=") == 3);  // the empty snapshot is left out
  REQUIRE(count_of(x, "<Grid ") == count_of(x, "</Grid>"));
  REQUIRE(count_of(x, "TopologyType=\"Polyvertex\"") == 3);
  REQUIRE(count_of(x, "NodesPerElement=\"1\"") == 3);
  REQUIRE(count_of(x, ":/connectivity</DataItem>") == 3);
  REQUIRE(count_of(x, "GeometryType=\"XYZ\"") == 3);
  REQUIRE(count_of(x, ">snap_1.h5:/position</DataItem>") == 1);
  REQUIRE(x.find("NumberOfElements=\"5\"") != std::string::npos);
  REQUIRE(x.find("Dimensions=\"6 3\">snap_2.h5:/velocity") != std::string::npos);
  REQUIRE(x.find("<Time Value=\"0\"/>") != std::string::npos);
  REQUIRE(x.find("<Time Value=\"0.5\"/>") != std::string::npos);
  REQUIRE(x.find("<Time Value=\"0.10000000000000001\"/>") != std::string::npos);
  REQUIRE(x.find("0.7") == std::string::npos);
  REQUIRE(x.find("NumberType=\"UInt\" Precision=\"1\" Dimensions=\"4\">snap_0.h5:/kind") !=
          std::string::npos);
  REQUIRE(x.find("NumberType=\"Int\" Precision=\"4\" Dimensions=\"4\">snap_0.h5:/cluster_id") !=
          std::string::npos);
  REQUIRE(count_of(x, "Center=\"Node\"") == 3 * 5);
  // Every HDF reference is a bare file name: the h5 files sit beside the xmf.
  for (auto pos = x.find(".h5:/"); pos != std::string::npos; pos = x.find(".h5:/", pos + 1)) {
    const auto start = x.rfind('>', pos) + 1;
    REQUIRE(x.substr(start, pos - start).find('/') == std::string::npos);
  }
}

TEST_CASE("the XDMF series uses a relative path into a subfolder", "[output]") {
  TempDir dir;
  fs::create_directories(dir.path() / "h5");
  XdmfSeries series(dir.file("run.xmf"));
  series.add(dir.file("h5/s.h5"), 1.0, 2);
  series.write();
  const std::string x = slurp(dir.file("run.xmf"));
  REQUIRE(x.find(">h5/s.h5:/position<") != std::string::npos);
  REQUIRE(x.find(dir.path().string()) == std::string::npos);
}

TEST_CASE("the XDMF series throws IoError when its folder is missing", "[output]") {
  TempDir dir;
  XdmfSeries series(dir.file("gone/run.xmf"));
  series.add(dir.file("gone/s.h5"), 1.0, 2);
  REQUIRE_THROWS_AS(series.write(), IoError);
}

TEST_CASE("the diagnostics CSV has the header and one line per row", "[output]") {
  TempDir dir;
  const std::string path = dir.file("diag.csv");
  {
    DiagnosticsCsv csv(path);
    for (long s = 1; s <= 3; ++s) {
      DiagnosticsRow r;
      r.step = s;
      r.time = 0.1 * static_cast<double>(s);
      r.dt = 0.1;
      r.dt_limit = s == 2 ? "viscous, capped" : "fixed";
      r.n_fluid = 100;
      r.n_boundary = 20;
      r.iterations = 4;
      r.max_density_error = 1.0 / 3.0;
      r.clusters = 2;
      r.largest_cluster = 50;
      r.cluster_particles = 90;
      r.fluidized = 3;
      r.inserted = 7;
      r.removed = 5;
      csv.write_row(r);
    }
    csv.flush();
  }
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  REQUIRE(lines.size() == 4);
  REQUIRE(lines[0] ==
          "step,time,dt,dt_limit,n_fluid,n_boundary,iterations,max_density_error,"
          "mean_density_error,viscosity_iterations,viscosity_residual,clusters,largest_cluster,"
          "cluster_particles,fluidized,inserted,removed,kinetic_energy,max_speed,wall_seconds,"
          "stokes_iterations,stokes_change,stokes_divergence,final_max_density_error,"
          "final_mean_density_error");
  REQUIRE(lines[1] ==
          "1,0.10000000000000001,0.10000000000000001,fixed,100,20,4,"
          "0.33333333333333331,0,0,0,2,50,90,3,7,5,0,0,0,0,0,0,0,0");
  REQUIRE(lines[2].find(",\"viscous, capped\",") != std::string::npos);
  REQUIRE(lines[3].rfind("3,0.30000000000000004,", 0) == 0);
}

TEST_CASE("the diagnostics CSV throws IoError naming an unwritable path", "[output]") {
  TempDir dir;
  const std::string path = dir.file("missing/diag.csv");
  try {
    DiagnosticsCsv csv(path);
    FAIL("no IoError");
  } catch (const IoError& e) {
    REQUIRE(std::string(e.what()).find(path) != std::string::npos);
  }
}

TEST_CASE("output.fields: a restart point keeps what the root leaves out, and reads in full",
          "[output][layout]") {
  TempDir dir;
  const Particles p = sample_particles(50);
  SnapshotMeta meta = sample_meta();
  meta.layout.fields = {"velocity", "cluster_id"};
  // No restart group: the root holds position, connectivity and the two fields alone.
  write_snapshot(dir.file("slim.h5"), p, meta);
  {
    const hid_t f = H5Fopen(dir.file("slim.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    REQUIRE(f >= 0);
    for (const char* name : {"position", "connectivity", "velocity", "cluster_id"})
      CHECK(H5Lexists(f, name, H5P_DEFAULT) > 0);
    for (const char* name : {"density", "mass", "kind", "cluster_size", "id", "restart"})
      CHECK(H5Lexists(f, name, H5P_DEFAULT) == 0);
    H5Fclose(f);
  }
  CHECK_FALSE(snapshot_is_restart_point(dir.file("slim.h5")));
  CHECK_THAT(message_of(dir.file("slim.h5")),
             Catch::Contains("dataset 'density' is missing") &&
                 Catch::Contains("output.fields left it out"));
  Index n = 0;
  CHECK(read_snapshot_meta(dir.file("slim.h5"), n).layout.fields ==
        std::vector<std::string>{"velocity", "cluster_id"});
  // A restart point: the rest in its restart group, and a full read.
  meta.restart = RestartState{};
  write_snapshot(dir.file("point.h5"), p, meta);
  CHECK(snapshot_is_restart_point(dir.file("point.h5")));
  const SnapshotData d = read_snapshot(dir.file("point.h5"));
  require_same(p, d.particles);
  CHECK(d.meta.layout.fields == std::vector<std::string>{"velocity", "cluster_id"});
  const hid_t f = H5Fopen(dir.file("point.h5").c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  REQUIRE(f >= 0);
  CHECK(H5Lexists(f, "density", H5P_DEFAULT) == 0);
  CHECK(H5Lexists(f, "restart/density", H5P_DEFAULT) > 0);
  CHECK(H5Lexists(f, "restart/velocity", H5P_DEFAULT) == 0);  // at the root, not twice
  H5Fclose(f);
}

TEST_CASE("output.compression and compress_above: chunked, gzipped at the level, or contiguous",
          "[output][layout]") {
  TempDir dir;
  const Particles p = sample_particles(3000);
  // The gzip level of a dataset, 0 where it has no deflate filter; -1 contiguous.
  auto level_of = [](const std::string& path, const char* name) {
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, name, H5P_DEFAULT);
    const hid_t dcpl = H5Dget_create_plist(ds);
    int level = -1;
    if (H5Pget_layout(dcpl) == H5D_CHUNKED) {
      level = 0;
      for (int k = 0; k < H5Pget_nfilters(dcpl); ++k) {
        unsigned flags = 0, values[4] = {0, 0, 0, 0};
        std::size_t nvalues = 4;
        if (H5Pget_filter2(dcpl, static_cast<unsigned>(k), &flags, &nvalues, values, 0, nullptr,
                           nullptr) == H5Z_FILTER_DEFLATE)
          level = static_cast<int>(values[0]);
      }
    }
    H5Pclose(dcpl);
    H5Dclose(ds);
    H5Fclose(f);
    return level;
  };
  struct Case {
    int compression;
    long above;
    int expected;  // level_of for every dataset
  };
  for (const Case c : {Case{1, 4096, -1}, Case{1, 2999, 1}, Case{9, 0, 9}, Case{0, 0, 0}}) {
    SnapshotMeta meta = sample_meta();
    meta.layout.compression = c.compression;
    meta.layout.compress_above = c.above;
    const std::string path =
        dir.file("c" + std::to_string(c.compression) + "_" + std::to_string(c.above) + ".h5");
    write_snapshot(path, p, meta);
    INFO("compression " << c.compression << ", compress_above " << c.above);
    for (const char* name : {"position", "velocity", "density", "kind", "id", "connectivity"})
      CHECK(level_of(path, name) == c.expected);
    require_same(p, read_snapshot(path).particles);
  }
}
