// HDF5 snapshots (C API), the XDMF series index and the diagnostics CSV.
#include "glacier/app/output.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <system_error>
#include <utility>

#include "glacier/core/error.hpp"

namespace glacier {
namespace {

namespace fs = std::filesystem;

static_assert(sizeof(Vec3) == 3 * sizeof(double), "Vec3 must be three packed doubles");
static_assert(sizeof(Kind) == sizeof(std::uint8_t), "Kind is stored as uint8");

// Rows per chunk of a chunked dataset (SnapshotLayout::compress_above says
// which are chunked).
constexpr hsize_t kChunkRows = 16384;

// How a dataset is stored: contiguous, or chunked with shuffle and gzip.
struct Storage {
  hsize_t chunk_above = 4096;
  int gzip = 1;
};

// Owns one HDF5 identifier, so every early exit (an exception) closes it.
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle(hid_t id, Closer closer) : id_(id), closer_(closer) {}
  Handle(Handle&& other) noexcept : id_(other.id_), closer_(other.closer_) {
    other.id_ = H5I_INVALID_HID;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle& operator=(Handle&&) = delete;
  ~Handle() { close(); }

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  herr_t close() {
    herr_t r = 0;
    if (id_ >= 0) r = closer_(id_);
    id_ = H5I_INVALID_HID;
    return r;
  }

 private:
  hid_t id_;
  Closer closer_;
};

// HDF5 prints its error stack to stderr by default; the caller gets an
// IoError instead, so the printing is turned off while we work and restored
// afterwards for any other HDF5 user in the process.
class QuietHdf5Errors {
 public:
  QuietHdf5Errors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  QuietHdf5Errors(const QuietHdf5Errors&) = delete;
  QuietHdf5Errors& operator=(const QuietHdf5Errors&) = delete;
  ~QuietHdf5Errors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

herr_t innermost_error(unsigned n, const H5E_error2_t* err, void* out) {
  if (n == 0 && err->desc != nullptr) *static_cast<std::string*>(out) = err->desc;
  return 0;
}

// The most specific message on HDF5's error stack (e.g. "truncated file: eof =
// ..."), which usually says more than the name of the failing call.
std::string hdf5_detail() {
  std::string detail;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, innermost_error, &detail);
  H5Eclear2(H5E_DEFAULT);
  return detail.empty() ? std::string() : " (" + detail + ")";
}

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw IoError("snapshot '" + path + "': " + what + hdf5_detail());
}

void check(herr_t status, const std::string& path, const std::string& what) {
  if (status < 0) fail(path, what);
}

Handle checked(hid_t id, Handle::Closer closer, const std::string& path, const std::string& what) {
  if (id < 0) fail(path, what);
  return Handle(id, closer);
}

// Forces the file's data to disk before it is renamed into place; without it a
// power loss can leave the new name pointing at an empty file.
bool sync_file(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) return false;
  const bool ok = ::fsync(fd) == 0;
  return ::close(fd) == 0 && ok;
}

void remove_quietly(const std::string& path) {
  std::error_code ec;
  fs::remove(path, ec);
}

void rename_into_place(const std::string& tmp, const std::string& path) {
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw IoError("cannot rename '" + tmp + "' to '" + path + "': " + ec.message());
}

// ---------------------------------------------------------------- writing

void write_dataset(hid_t file, const char* name, hid_t file_type, hid_t mem_type, const void* data,
                   hsize_t n, hsize_t cols, const std::string& path, const Storage& storage) {
  const std::string ds_name = std::string("dataset '") + name + "'";
  const hsize_t dims[2] = {n, cols};
  const int rank = cols > 0 ? 2 : 1;
  Handle space = checked(H5Screate_simple(rank, dims, nullptr), H5Sclose, path,
                         "creating the dataspace of " + ds_name);
  Handle dcpl = checked(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, path,
                        "creating the properties of " + ds_name);
  if (n > storage.chunk_above) {
    const hsize_t chunk[2] = {std::min(n, kChunkRows), cols};
    check(H5Pset_chunk(dcpl.get(), rank, chunk), path, "chunking " + ds_name);
    if (storage.gzip > 0) {
      check(H5Pset_shuffle(dcpl.get()), path, "setting the shuffle filter of " + ds_name);
      check(H5Pset_deflate(dcpl.get(), static_cast<unsigned>(storage.gzip)), path,
            "setting deflate on " + ds_name);
    }
  }
  Handle ds =
      checked(H5Dcreate2(file, name, file_type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT),
              H5Dclose, path, "creating " + ds_name);
  // An empty vector may have a null data(), which H5Dwrite rejects; an empty
  // dataset needs no write at all.
  if (n > 0) {
    check(H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), path,
          "writing " + ds_name);
  }
  check(ds.close(), path, "closing " + ds_name);
}

void write_scalar_attribute(hid_t obj, const char* name, hid_t file_type, hid_t mem_type,
                            const void* value, const std::string& path) {
  const std::string what = std::string("attribute '") + name + "'";
  Handle space = checked(H5Screate(H5S_SCALAR), H5Sclose, path, "creating the space of " + what);
  Handle attr = checked(H5Acreate2(obj, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                        H5Aclose, path, "creating " + what);
  check(H5Awrite(attr.get(), mem_type, value), path, "writing " + what);
  check(attr.close(), path, "closing " + what);
}

// Three doubles.
void write_vector_attribute(hid_t obj, const char* name, const Vec3& value,
                            const std::string& path) {
  const std::string what = std::string("attribute '") + name + "'";
  const hsize_t dims[1] = {3};
  Handle space =
      checked(H5Screate_simple(1, dims, nullptr), H5Sclose, path, "creating the space of " + what);
  Handle attr =
      checked(H5Acreate2(obj, name, H5T_IEEE_F64LE, space.get(), H5P_DEFAULT, H5P_DEFAULT),
              H5Aclose, path, "creating " + what);
  check(H5Awrite(attr.get(), H5T_NATIVE_DOUBLE, value.data()), path, "writing " + what);
  check(attr.close(), path, "closing " + what);
}

// Fixed-length, null-padded: the exact bytes come back, and no variable-length
// memory has to be freed by readers.
void write_string_attribute(hid_t obj, const char* name, const std::string& value,
                            const std::string& path) {
  const std::string what = std::string("attribute '") + name + "'";
  Handle type = checked(H5Tcopy(H5T_C_S1), H5Tclose, path, "creating the string type of " + what);
  // HDF5 refuses a zero-size string type; c_str() supplies the one NUL byte.
  check(H5Tset_size(type.get(), std::max<std::size_t>(value.size(), 1)), path, "sizing " + what);
  check(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), path, "padding " + what);
  check(H5Tset_cset(type.get(), H5T_CSET_UTF8), path, "setting the charset of " + what);
  write_scalar_attribute(obj, name, type.get(), type.get(), value.c_str(), path);
}

// Unequal lengths are a bug in the caller, not an I/O problem, and would make
// H5Dwrite read past the end of a vector.
void check_field_sizes(const Particles& p) {
  const std::size_t n = p.x.size();
  const bool same = p.v.size() == n && p.rho.size() == n && p.mass.size() == n &&
                    p.kind.size() == n && p.cluster.size() == n && p.cluster_size.size() == n &&
                    p.id.size() == n;
  if (!same) throw std::logic_error("write_snapshot: particle fields differ in length");
}

// The particle datasets of `names` (of particle_field_names()) into `loc`.
void write_particle_fields(hid_t loc, const Particles& p, const std::vector<std::string>& names,
                           const std::string& path, const Storage& st) {
  const hsize_t n = p.x.size();
  for (const std::string& name : names) {
    const char* c = name.c_str();
    if (name == "velocity")
      write_dataset(loc, c, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                    p.v.empty() ? nullptr : p.v.front().data(), n, 3, path, st);
    else if (name == "density")
      write_dataset(loc, c, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, p.rho.data(), n, 0, path, st);
    else if (name == "mass")
      write_dataset(loc, c, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, p.mass.data(), n, 0, path, st);
    else if (name == "kind")
      write_dataset(loc, c, H5T_STD_U8LE, H5T_NATIVE_UINT8, p.kind.data(), n, 0, path, st);
    else if (name == "cluster_id")
      write_dataset(loc, c, H5T_STD_I32LE, H5T_NATIVE_INT32, p.cluster.data(), n, 0, path, st);
    else if (name == "cluster_size")
      write_dataset(loc, c, H5T_STD_I32LE, H5T_NATIVE_INT32, p.cluster_size.data(), n, 0, path,
                    st);
    else if (name == "id")
      write_dataset(loc, c, H5T_STD_U64LE, H5T_NATIVE_UINT64, p.id.data(), n, 0, path, st);
    else
      throw std::logic_error("write_snapshot: '" + name + "' is not a particle dataset");
  }
}

void write_restart_group(hid_t f, const RestartState& r, const Particles& p,
                         const SnapshotLayout& layout, const std::string& path,
                         const Storage& st) {
  const hsize_t n = p.x.size();
  Handle g = checked(H5Gcreate2(f, "restart", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
                     path, "creating the group 'restart'");
  auto vec3_rows = [&](const char* name, const std::vector<Vec3>& v) {
    if (!v.empty() && v.size() != n)
      throw std::logic_error(std::string("write_snapshot: restart ") + name + " of wrong length");
    write_dataset(g.get(), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                  v.empty() ? nullptr : v.front().data(), v.size(), 3, path, st);
  };
  vec3_rows("list_position", r.list_position);
  vec3_rows("viscosity_increment", r.viscosity_increment);
  if (!r.stokes_pressure.empty() && r.stokes_pressure.size() != n)
    throw std::logic_error("write_snapshot: restart stokes_pressure of wrong length");
  if (!r.stokes_pressure.empty())
    write_dataset(g.get(), "stokes_pressure", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                  r.stokes_pressure.data(), r.stokes_pressure.size(), 0, path, st);
  // What the restart needs that the root does not hold.
  std::vector<std::string> left_out;
  for (const std::string& name : particle_field_names())
    if (!layout.holds(name)) left_out.push_back(name);
  write_particle_fields(g.get(), p, left_out, path, st);
  auto i64 = [&](const char* name, std::int64_t v) {
    write_scalar_attribute(g.get(), name, H5T_STD_I64LE, H5T_NATIVE_INT64, &v, path);
  };
  auto u64 = [&](const char* name, std::uint64_t v) {
    write_scalar_attribute(g.get(), name, H5T_STD_U64LE, H5T_NATIVE_UINT64, &v, path);
  };
  auto f64 = [&](const char* name, double v) {
    write_scalar_attribute(g.get(), name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v, path);
  };
  i64("step", r.step);
  f64("time", r.time);
  f64("dt", r.dt);
  i64("since_sort", r.since_sort);
  u64("next_id", r.next_id);
  i64("inflow_tracking", r.inflow_tracking ? 1 : 0);
  u64("inflow_last_first", r.inflow_last_first);
  i64("inflow_inserted", r.inflow_inserted);
  i64("inflow_layers", r.inflow_layers);
  i64("inflow_skipped", r.inflow_skipped);
  i64("outflow_removed", r.outflow_removed);
  i64("escaped", r.escaped);
  i64("snapshot_index", r.snapshot_index);
  f64("next_snapshot_time", r.next_snapshot_time);
  f64("worst_density_error", r.worst_density_error);
  f64("peak_speed", r.peak_speed);
  check(g.close(), path, "closing the group 'restart'");
}

void write_snapshot_file(const std::string& tmp, const std::string& path, const Particles& p,
                         const SnapshotMeta& meta) {
  const hsize_t n = p.x.size();
  Handle fapl = checked(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, path, "creating file properties");
  // The 1.8 format stores attributes over 64 KiB (a long config text) densely;
  // the earliest format cannot hold them at all.
  check(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_V18), path,
        "selecting the file format");
  Handle file = checked(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl.get()), H5Fclose,
                        path, "cannot create the temporary file '" + tmp + "'");
  const hid_t f = file.get();

  const SnapshotLayout& layout = meta.layout;
  Storage st;
  st.chunk_above = static_cast<hsize_t>(std::max(0L, layout.compress_above));
  st.gzip = layout.compression;
  if (st.gzip > 0 && n > st.chunk_above && H5Zfilter_avail(H5Z_FILTER_DEFLATE) <= 0)
    throw IoError("snapshot '" + path +
                  "': this HDF5 library has no gzip (deflate) filter; set output.compression = 0");
  write_dataset(f, "position", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                p.x.empty() ? nullptr : p.x.front().data(), n, 3, path, st);
  std::vector<std::string> root;
  for (const std::string& name : particle_field_names())
    if (layout.holds(name)) root.push_back(name);
  write_particle_fields(f, p, root, path, st);
  std::vector<std::int64_t> connectivity(n);
  for (hsize_t i = 0; i < n; ++i) connectivity[i] = static_cast<std::int64_t>(i);
  write_dataset(f, "connectivity", H5T_STD_I64LE, H5T_NATIVE_INT64, connectivity.data(), n, 0,
                path, st);

  const std::int64_t step = meta.step;
  const std::int64_t count = static_cast<std::int64_t>(n);
  write_scalar_attribute(f, "time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &meta.time, path);
  write_scalar_attribute(f, "step", H5T_STD_I64LE, H5T_NATIVE_INT64, &step, path);
  write_scalar_attribute(f, "particle_count", H5T_STD_I64LE, H5T_NATIVE_INT64, &count, path);
  write_string_attribute(f, "config", meta.config_text, path);
  write_string_attribute(f, "version", meta.version, path);
  write_string_attribute(f, "git_revision", meta.git_revision, path);
  write_vector_attribute(f, "gravity", meta.gravity, path);
  // The units and the extra fields only where they are not the defaults (run
  // units, none): an inertial run's snapshot keeps the layout of earlier versions.
  if (meta.units != "run") write_string_attribute(f, "units", meta.units, path);
  std::string names;
  for (const ScalarField& fd : meta.fields) {
    if (fd.values.size() != n)
      throw std::logic_error("write_snapshot: field " + fd.name + " of wrong length");
    write_dataset(f, fd.name.c_str(), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, fd.values.data(), n, 0,
                  path, st);
    names += (names.empty() ? "" : ",") + fd.name;
  }
  if (!names.empty()) write_string_attribute(f, "fields", names, path);

  if (meta.restart) write_restart_group(f, *meta.restart, p, layout, path, st);

  check(H5Fflush(f, H5F_SCOPE_GLOBAL), path, "flushing '" + tmp + "'");
  check(file.close(), path, "closing '" + tmp + "'");
}

// ---------------------------------------------------------------- reading

std::string shape_text(const std::vector<hsize_t>& dims) {
  std::string s = "(";
  for (std::size_t k = 0; k < dims.size(); ++k) {
    if (k > 0) s += ", ";
    s += std::to_string(dims[k]);
  }
  return s + (dims.size() == 1 ? ",)" : ")");
}

// Opens `name`, checks its type class and that its shape is (n,) or (n, cols),
// and reads it into `out` (converted to `mem_type`).
void read_dataset(hid_t file, const char* name, H5T_class_t cls, hid_t mem_type, void* out,
                  hsize_t n, hsize_t cols, const std::string& path) {
  const std::string what = std::string("dataset '") + name + "'";
  const htri_t exists = H5Lexists(file, name, H5P_DEFAULT);
  if (exists <= 0) fail(path, what + " is missing");
  Handle ds = checked(H5Dopen2(file, name, H5P_DEFAULT), H5Dclose, path, "cannot open " + what);
  Handle type = checked(H5Dget_type(ds.get()), H5Tclose, path, "cannot get the type of " + what);
  if (H5Tget_class(type.get()) != cls) fail(path, what + " has the wrong element type");
  Handle space =
      checked(H5Dget_space(ds.get()), H5Sclose, path, "cannot get the dataspace of " + what);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) fail(path, "cannot get the rank of " + what);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0 && H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr) < 0) {
    fail(path, "cannot get the shape of " + what);
  }
  std::vector<hsize_t> expected{n};
  if (cols > 0) expected.push_back(cols);
  if (dims != expected) {
    fail(path, what + " has shape " + shape_text(dims) + ", expected " + shape_text(expected));
  }
  if (n > 0) {
    check(H5Dread(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out), path,
          "cannot read " + what);
  }
}

// The number of rows of `position`, which every other dataset must match.
hsize_t particle_rows(hid_t file, const std::string& path) {
  if (H5Lexists(file, "position", H5P_DEFAULT) <= 0) fail(path, "dataset 'position' is missing");
  Handle ds =
      checked(H5Dopen2(file, "position", H5P_DEFAULT), H5Dclose, path, "cannot open 'position'");
  Handle space = checked(H5Dget_space(ds.get()), H5Sclose, path, "cannot get 'position' shape");
  hsize_t dims[2] = {0, 0};
  if (H5Sget_simple_extent_ndims(space.get()) != 2 ||
      H5Sget_simple_extent_dims(space.get(), dims, nullptr) < 0 || dims[1] != 3) {
    fail(path, "dataset 'position' is not an (N, 3) array");
  }
  return dims[0];
}

Handle open_attribute(hid_t obj, const char* name, H5T_class_t cls, const std::string& path) {
  const std::string what = std::string("attribute '") + name + "'";
  if (H5Aexists(obj, name) <= 0) fail(path, what + " is missing");
  Handle attr = checked(H5Aopen(obj, name, H5P_DEFAULT), H5Aclose, path, "cannot open " + what);
  Handle type = checked(H5Aget_type(attr.get()), H5Tclose, path, "cannot get the type of " + what);
  Handle space =
      checked(H5Aget_space(attr.get()), H5Sclose, path, "cannot get the dataspace of " + what);
  if (H5Tget_class(type.get()) != cls || H5Sget_simple_extent_npoints(space.get()) != 1) {
    fail(path, what + " is not a single value of the expected type");
  }
  return attr;
}

template <class T>
T read_scalar_attribute(hid_t obj, const char* name, H5T_class_t cls, hid_t mem_type,
                        const std::string& path) {
  Handle attr = open_attribute(obj, name, cls, path);
  T value{};
  check(H5Aread(attr.get(), mem_type, &value), path,
        std::string("cannot read attribute '") + name + "'");
  return value;
}

// Accepts fixed-length (what we write) and variable-length strings (what
// h5py and other tools write by default).
std::string read_string_attribute(hid_t obj, const char* name, const std::string& path) {
  const std::string what = std::string("attribute '") + name + "'";
  Handle attr = open_attribute(obj, name, H5T_STRING, path);
  Handle ftype = checked(H5Aget_type(attr.get()), H5Tclose, path, "cannot get the type of " + what);
  Handle mtype = checked(H5Tcopy(H5T_C_S1), H5Tclose, path, "creating a string type");
  // HDF5 converts between ASCII and UTF-8 strings not at all, so read in the
  // file's own character set.
  const H5T_cset_t cset = H5Tget_cset(ftype.get());
  if (cset < 0) fail(path, "cannot get the character set of " + what);
  check(H5Tset_cset(mtype.get(), cset), path, "creating a string type");
  const htri_t variable = H5Tis_variable_str(ftype.get());
  if (variable < 0) fail(path, "cannot inspect " + what);
  if (variable > 0) {
    check(H5Tset_size(mtype.get(), H5T_VARIABLE), path, "creating a string type");
    char* buf = nullptr;
    check(H5Aread(attr.get(), mtype.get(), &buf), path, "cannot read " + what);
    std::string s = buf != nullptr ? buf : "";
    H5free_memory(buf);
    return s;
  }
  const std::size_t size = H5Tget_size(ftype.get());
  if (size == 0) fail(path, "cannot get the size of " + what);
  check(H5Tset_size(mtype.get(), size), path, "creating a string type");
  check(H5Tset_strpad(mtype.get(), H5T_STR_NULLPAD), path, "creating a string type");
  std::string s(size, '\0');
  check(H5Aread(attr.get(), mtype.get(), s.data()), path, "cannot read " + what);
  s.erase(s.find_last_not_of('\0') + 1);
  return s;
}

// The rows of an optional-length (n x 3 or 0 x 3) dataset of the restart group.
std::vector<Vec3> read_restart_rows(hid_t g, const char* name, hsize_t n, const std::string& path) {
  const std::string what = std::string("dataset 'restart/") + name + "'";
  if (H5Lexists(g, name, H5P_DEFAULT) <= 0) fail(path, what + " is missing");
  Handle ds = checked(H5Dopen2(g, name, H5P_DEFAULT), H5Dclose, path, "cannot open " + what);
  Handle space = checked(H5Dget_space(ds.get()), H5Sclose, path, "cannot get the space of " + what);
  hsize_t dims[2] = {0, 0};
  if (H5Sget_simple_extent_ndims(space.get()) != 2 ||
      H5Sget_simple_extent_dims(space.get(), dims, nullptr) < 0 || dims[1] != 3 ||
      (dims[0] != 0 && dims[0] != n))
    fail(path, what + " must have shape (" + std::to_string(n) + ", 3) or (0, 3)");
  std::vector<Vec3> v(static_cast<std::size_t>(dims[0]));
  if (dims[0] > 0)
    read_dataset(g, name, H5T_FLOAT, H5T_NATIVE_DOUBLE, v.front().data(), n, 3, path);
  return v;
}

RestartState read_restart_group(hid_t f, hsize_t n, const std::string& path) {
  Handle g = checked(H5Gopen2(f, "restart", H5P_DEFAULT), H5Gclose, path,
                     "cannot open the group 'restart'");
  RestartState r;
  auto i64 = [&](const char* name) {
    return read_scalar_attribute<std::int64_t>(g.get(), name, H5T_INTEGER, H5T_NATIVE_INT64, path);
  };
  auto u64 = [&](const char* name) {
    return read_scalar_attribute<std::uint64_t>(g.get(), name, H5T_INTEGER, H5T_NATIVE_UINT64,
                                                path);
  };
  auto f64 = [&](const char* name) {
    return read_scalar_attribute<double>(g.get(), name, H5T_FLOAT, H5T_NATIVE_DOUBLE, path);
  };
  r.list_position = read_restart_rows(g.get(), "list_position", n, path);
  r.viscosity_increment = read_restart_rows(g.get(), "viscosity_increment", n, path);
  // The Stokes solve's pressure (absent before the Stokes regime: none).
  if (H5Lexists(g.get(), "stokes_pressure", H5P_DEFAULT) > 0) {
    Handle ds = checked(H5Dopen2(g.get(), "stokes_pressure", H5P_DEFAULT), H5Dclose, path,
                        "cannot open dataset 'restart/stokes_pressure'");
    Handle space = checked(H5Dget_space(ds.get()), H5Sclose, path,
                           "cannot get the space of dataset 'restart/stokes_pressure'");
    hsize_t rows = 0;
    if (H5Sget_simple_extent_ndims(space.get()) != 1 ||
        H5Sget_simple_extent_dims(space.get(), &rows, nullptr) < 0 || (rows != 0 && rows != n))
      fail(path, "dataset 'restart/stokes_pressure' must have shape (" + std::to_string(n) +
                     ",) or (0,)");
    r.stokes_pressure.resize(static_cast<std::size_t>(rows));
    if (rows > 0)
      read_dataset(g.get(), "stokes_pressure", H5T_FLOAT, H5T_NATIVE_DOUBLE,
                   r.stokes_pressure.data(), n, 0, path);
  }
  r.step = static_cast<long>(i64("step"));
  r.time = f64("time");
  r.dt = f64("dt");
  r.since_sort = static_cast<int>(i64("since_sort"));
  r.next_id = u64("next_id");
  r.inflow_tracking = i64("inflow_tracking") != 0;
  r.inflow_last_first = u64("inflow_last_first");
  r.inflow_inserted = static_cast<long>(i64("inflow_inserted"));
  r.inflow_layers = static_cast<long>(i64("inflow_layers"));
  r.inflow_skipped = static_cast<long>(i64("inflow_skipped"));
  r.outflow_removed = static_cast<long>(i64("outflow_removed"));
  r.escaped = static_cast<long>(i64("escaped"));
  r.snapshot_index = static_cast<int>(i64("snapshot_index"));
  r.next_snapshot_time = f64("next_snapshot_time");
  // The summary's maxima so far (absent from snapshots before they were kept: 0).
  if (H5Aexists(g.get(), "worst_density_error") > 0) r.worst_density_error = f64("worst_density_error");
  if (H5Aexists(g.get(), "peak_speed") > 0) r.peak_speed = f64("peak_speed");
  if (r.step < 0 || !(r.time >= 0) || !(r.dt >= 0) || r.since_sort < 0 || r.snapshot_index < 0)
    fail(path, "the group 'restart' holds a negative or non-finite step, time, dt or index");
  return r;
}

// The attributes `units` and `fields` (absent from snapshots of earlier
// versions: run units, no extra fields); the fields' names only.
void read_units_and_fields(hid_t f, const std::string& path, SnapshotMeta& m) {
  if (H5Aexists(f, "units") > 0) m.units = read_string_attribute(f, "units", path);
  if (H5Aexists(f, "fields") <= 0) return;
  const std::string names = read_string_attribute(f, "fields", path);
  std::size_t start = 0;
  while (start < names.size()) {
    const std::size_t end = std::min(names.find(',', start), names.size());
    m.fields.push_back(ScalarField{names.substr(start, end - start), {}});
    start = end + 1;
  }
}

SnapshotMeta read_snapshot_meta_file(const std::string& path, Index& n_out) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw IoError("snapshot '" + path + "': no such file");
  Handle file = checked(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, path,
                        "cannot be opened as an HDF5 file");
  const hid_t f = file.get();
  SnapshotMeta m;
  m.time = read_scalar_attribute<double>(f, "time", H5T_FLOAT, H5T_NATIVE_DOUBLE, path);
  m.step = static_cast<long>(
      read_scalar_attribute<std::int64_t>(f, "step", H5T_INTEGER, H5T_NATIVE_INT64, path));
  const auto count =
      read_scalar_attribute<std::int64_t>(f, "particle_count", H5T_INTEGER, H5T_NATIVE_INT64, path);
  if (count < 0) fail(path, "attribute 'particle_count' is negative");
  n_out = static_cast<Index>(count);
  read_units_and_fields(f, path, m);
  m.layout.fields.clear();
  for (const std::string& name : particle_field_names())
    if (H5Lexists(f, name.c_str(), H5P_DEFAULT) > 0) m.layout.fields.push_back(name);
  return m;
}

SnapshotData read_snapshot_file(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) throw IoError("snapshot '" + path + "': no such file");
  Handle file = checked(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, path,
                        "cannot be opened as an HDF5 file");
  const hid_t f = file.get();
  const hsize_t n = particle_rows(f, path);
  if (n > static_cast<hsize_t>(std::numeric_limits<Index>::max())) {
    fail(path, "holds more particles than an Index can count");
  }

  SnapshotData out;
  Particles& p = out.particles;
  const std::size_t sn = static_cast<std::size_t>(n);
  p.x.resize(sn);
  p.v.resize(sn);
  p.mass.resize(sn);
  p.rho.resize(sn);
  p.kind.resize(sn);
  p.cluster.resize(sn);
  p.cluster_size.resize(sn);
  p.id.resize(sn);
  auto vec3 = [](std::vector<Vec3>& v) -> void* { return v.empty() ? nullptr : v.front().data(); };
  read_dataset(f, "position", H5T_FLOAT, H5T_NATIVE_DOUBLE, vec3(p.x), n, 3, path);
  // Each particle dataset at the root, or where output.fields left it out, in
  // the restart group.
  std::optional<Handle> group;
  if (H5Lexists(f, "restart", H5P_DEFAULT) > 0)
    group.emplace(checked(H5Gopen2(f, "restart", H5P_DEFAULT), H5Gclose, path,
                          "cannot open the group 'restart'"));
  SnapshotMeta& m = out.meta;
  m.layout.fields.clear();
  auto where = [&](const char* name) {
    if (H5Lexists(f, name, H5P_DEFAULT) > 0) {
      m.layout.fields.emplace_back(name);
      return f;
    }
    if (group && H5Lexists(group->get(), name, H5P_DEFAULT) > 0) return group->get();
    fail(path, std::string("dataset '") + name + "' is missing" +
                   (group ? " (at the root and in the restart group)"
                          : " (output.fields left it out, and the snapshot is no restart point)"));
  };
  read_dataset(where("velocity"), "velocity", H5T_FLOAT, H5T_NATIVE_DOUBLE, vec3(p.v), n, 3, path);
  read_dataset(where("density"), "density", H5T_FLOAT, H5T_NATIVE_DOUBLE, p.rho.data(), n, 0,
               path);
  read_dataset(where("mass"), "mass", H5T_FLOAT, H5T_NATIVE_DOUBLE, p.mass.data(), n, 0, path);
  read_dataset(where("kind"), "kind", H5T_INTEGER, H5T_NATIVE_UINT8, p.kind.data(), n, 0, path);
  read_dataset(where("cluster_id"), "cluster_id", H5T_INTEGER, H5T_NATIVE_INT32,
               p.cluster.data(), n, 0, path);
  read_dataset(where("cluster_size"), "cluster_size", H5T_INTEGER, H5T_NATIVE_INT32,
               p.cluster_size.data(), n, 0, path);
  read_dataset(where("id"), "id", H5T_INTEGER, H5T_NATIVE_UINT64, p.id.data(), n, 0, path);
  group.reset();
  for (Kind k : p.kind) {
    if (k != Kind::Fluid && k != Kind::Boundary) {
      fail(path, "dataset 'kind' holds " + std::to_string(static_cast<int>(k)) +
                     ", which is not a particle kind");
    }
  }
  if (p.kept_v_prev) p.v_prev = p.v;

  m.time = read_scalar_attribute<double>(f, "time", H5T_FLOAT, H5T_NATIVE_DOUBLE, path);
  m.step = static_cast<long>(
      read_scalar_attribute<std::int64_t>(f, "step", H5T_INTEGER, H5T_NATIVE_INT64, path));
  const auto count =
      read_scalar_attribute<std::int64_t>(f, "particle_count", H5T_INTEGER, H5T_NATIVE_INT64, path);
  if (count < 0 || static_cast<hsize_t>(count) != n) {
    fail(path, "attribute 'particle_count' is " + std::to_string(count) +
                   " but the datasets hold " + std::to_string(n) + " particles");
  }
  m.config_text = read_string_attribute(f, "config", path);
  m.version = read_string_attribute(f, "version", path);
  m.git_revision = read_string_attribute(f, "git_revision", path);
  read_units_and_fields(f, path, m);
  for (ScalarField& fd : m.fields) {
    fd.values.resize(sn);
    read_dataset(f, fd.name.c_str(), H5T_FLOAT, H5T_NATIVE_DOUBLE, fd.values.data(), n, 0, path);
  }
  if (H5Lexists(f, "restart", H5P_DEFAULT) > 0) m.restart = read_restart_group(f, n, path);
  return out;
}

// ---------------------------------------------------------------- text files

std::string format_real(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

std::string xml_escape(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + '"';
}

}  // namespace

void write_text_atomically(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "wb");
  if (f == nullptr) throw IoError("cannot create '" + tmp + "' (for '" + path + "')");
  bool ok = std::fwrite(text.data(), 1, text.size(), f) == text.size();
  ok = std::fflush(f) == 0 && ok;
  ok = ::fsync(::fileno(f)) == 0 && ok;
  ok = std::fclose(f) == 0 && ok;
  if (!ok) {
    remove_quietly(tmp);
    throw IoError("writing '" + tmp + "' (for '" + path + "') failed");
  }
  try {
    rename_into_place(tmp, path);
  } catch (...) {
    remove_quietly(tmp);
    throw;
  }
}

namespace {

// The path of `target` as seen from `folder`, with '/' separators; just the
// file name when both are in the same folder.
std::string relative_to(const std::string& target, const fs::path& folder) {
  std::error_code ec;
  const fs::path abs = fs::absolute(target, ec);
  if (ec) return fs::path(target).generic_string();
  const fs::path rel = fs::relative(abs, folder, ec);
  // No relative path exists across roots (drives); an absolute one still works.
  if (ec || rel.empty()) return abs.generic_string();
  return rel.generic_string();
}

}  // namespace

// ---------------------------------------------------------------- snapshots

const std::vector<std::string>& particle_field_names() {
  static const std::vector<std::string> names{"velocity", "density",      "mass", "kind",
                                              "cluster_id", "cluster_size", "id"};
  return names;
}

bool SnapshotLayout::holds(const std::string& name) const {
  return std::find(fields.begin(), fields.end(), name) != fields.end();
}

bool snapshot_is_restart_point(const std::string& path) {
  QuietHdf5Errors quiet;
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return false;
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return false;
  Handle file(f, H5Fclose);
  return H5Lexists(f, "restart", H5P_DEFAULT) > 0;
}

void skip_hdf5_exit_cleanup() { H5dont_atexit(); }

void write_snapshot(const std::string& path, const Particles& p, const SnapshotMeta& meta) {
  check_field_sizes(p);
  const std::string tmp = path + ".tmp";
  QuietHdf5Errors quiet;
  try {
    write_snapshot_file(tmp, path, p, meta);
    if (!sync_file(tmp)) throw IoError("snapshot '" + path + "': cannot sync '" + tmp + "'");
    rename_into_place(tmp, path);
  } catch (...) {
    remove_quietly(tmp);
    throw;
  }
}

SnapshotData read_snapshot(const std::string& path) {
  QuietHdf5Errors quiet;
  return read_snapshot_file(path);
}

SnapshotMeta read_snapshot_meta(const std::string& path, Index& n) {
  QuietHdf5Errors quiet;
  return read_snapshot_meta_file(path, n);
}

// ---------------------------------------------------------------- XDMF

XdmfSeries::XdmfSeries(std::string xmf_path) : xmf_path_(std::move(xmf_path)) {}

void XdmfSeries::add(const std::string& h5_path, double time, Index n,
                     std::vector<std::string> fields, std::vector<std::string> particle_fields) {
  if (particle_fields.empty()) particle_fields = particle_field_names();
  for (Entry& e : entries_) {
    if (e.h5_path == h5_path) {
      e = Entry{h5_path, time, n, std::move(fields), std::move(particle_fields)};
      return;
    }
  }
  entries_.push_back(Entry{h5_path, time, n, std::move(fields), std::move(particle_fields)});
}

void XdmfSeries::write() const {
  std::error_code ec;
  const fs::path folder = fs::absolute(xmf_path_, ec).parent_path();
  std::ostringstream x;
  x << "<?xml version=\"1.0\" ?>\n"
    << "<Xdmf Version=\"3.0\" xmlns:xi=\"http://www.w3.org/2001/XInclude\">\n"
    << "  <Domain>\n"
    << "    <Grid GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const Entry& e : entries_) {
    if (e.n <= 0) continue;  // see the class comment
    const std::string file = xml_escape(relative_to(e.h5_path, folder));
    const std::string n = std::to_string(e.n);
    auto item = [&](const char* dataset, const char* type, int precision, bool vector) {
      x << "          <DataItem Format=\"HDF\" NumberType=\"" << type << "\" Precision=\""
        << precision << "\" Dimensions=\"" << n << (vector ? " 3" : "") << "\">" << file << ":/"
        << dataset << "</DataItem>\n";
    };
    auto attribute = [&](const char* dataset, const char* type, int precision, bool vector) {
      x << "        <Attribute Name=\"" << dataset << "\" AttributeType=\""
        << (vector ? "Vector" : "Scalar") << "\" Center=\"Node\">\n";
      item(dataset, type, precision, vector);
      x << "        </Attribute>\n";
    };
    x << "      <Grid Name=\"" << xml_escape(fs::path(e.h5_path).stem().string())
      << "\" GridType=\"Uniform\">\n"
      << "        <Time Value=\"" << format_real(e.time) << "\"/>\n"
      << "        <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n
      << "\" NodesPerElement=\"1\">\n";
    item("connectivity", "Int", 8, false);
    x << "        </Topology>\n"
      << "        <Geometry GeometryType=\"XYZ\">\n";
    item("position", "Float", 8, true);
    x << "        </Geometry>\n";
    auto has = [&](const char* name) {
      return std::find(e.particle_fields.begin(), e.particle_fields.end(), name) !=
             e.particle_fields.end();
    };
    if (has("velocity")) attribute("velocity", "Float", 8, true);
    if (has("density")) attribute("density", "Float", 8, false);
    if (has("kind")) attribute("kind", "UInt", 1, false);
    if (has("cluster_id")) attribute("cluster_id", "Int", 4, false);
    if (has("cluster_size")) attribute("cluster_size", "Int", 4, false);
    for (const std::string& name : e.fields) attribute(name.c_str(), "Float", 8, false);
    x << "      </Grid>\n";
  }
  x << "    </Grid>\n"
    << "  </Domain>\n"
    << "</Xdmf>\n";
  write_text_atomically(xmf_path_, x.str());
}

// ---------------------------------------------------------------- diagnostics

DiagnosticsCsv::DiagnosticsCsv(const std::string& path)
    : path_(path), file_(std::fopen(path.c_str(), "w")) {
  if (!file_) throw IoError("cannot create the diagnostics file '" + path_ + "'");
  if (std::fputs("step,time,dt,dt_limit,n_fluid,n_boundary,iterations,max_density_error,"
                 "mean_density_error,viscosity_iterations,viscosity_residual,clusters,"
                 "largest_cluster,cluster_particles,fluidized,inserted,removed,kinetic_energy,"
                 "max_speed,wall_seconds,stokes_iterations,stokes_change,stokes_divergence,"
                 "final_max_density_error,final_mean_density_error\n",
                 file_.get()) < 0) {
    throw IoError("writing the diagnostics file '" + path_ + "' failed: " + std::strerror(errno));
  }
}

namespace {
// A CSV's header and its rows through step `step` (each row starts with its
// step); false where the file cannot be read.
bool rows_through(const std::string& path, long step, std::string& kept) {
  std::ifstream in(path);
  if (!in) return false;
  std::string line;
  bool header = true;
  while (std::getline(in, line)) {
    if (!header && std::strtol(line.c_str(), nullptr, 10) > step) break;
    kept += line + "\n";
    header = false;
  }
  return true;
}
}  // namespace

DiagnosticsCsv::DiagnosticsCsv(const std::string& path, long step) : path_(path) {
  std::string kept;
  if (!rows_through(path, step, kept)) {
    *this = DiagnosticsCsv(path);
    return;
  }
  file_.reset(std::fopen(path.c_str(), "w"));
  if (!file_ || std::fputs(kept.c_str(), file_.get()) < 0)
    throw IoError("cannot rewrite the diagnostics file '" + path_ + "'");
}

void DiagnosticsCsv::write_row(const DiagnosticsRow& r) {
  const int written = std::fprintf(
      file_.get(),
      "%ld,%.17g,%.17g,%s,%ld,%ld,%d,%.17g,%.17g,%d,%.17g,%ld,%ld,%ld,%ld,%ld,%ld,%.17g,%.17g,"
      "%.17g,%d,%.17g,%.17g,%.17g,%.17g\n",
      r.step, r.time, r.dt, csv_field(r.dt_limit).c_str(), r.n_fluid, r.n_boundary, r.iterations,
      r.max_density_error, r.mean_density_error, r.viscosity_iterations, r.viscosity_residual,
      r.clusters, r.largest_cluster, r.cluster_particles, r.fluidized, r.inserted, r.removed,
      r.kinetic_energy, r.max_speed, r.wall_seconds, r.stokes_iterations, r.stokes_change,
      r.stokes_divergence, r.final_max_density_error, r.final_mean_density_error);
  if (written < 0)
    throw IoError("writing the diagnostics file '" + path_ + "' failed: " + std::strerror(errno));
}

void DiagnosticsCsv::flush() {
  if (std::fflush(file_.get()) != 0 || std::ferror(file_.get())) {
    throw IoError("writing the diagnostics file '" + path_ + "' failed: " + std::strerror(errno));
  }
}

StokesConvergenceCsv::StokesConvergenceCsv(const std::string& path, long step) : path_(path) {
  std::string kept;
  if (step < 0 || !rows_through(path, step, kept))
    kept = "step,iteration,velocity_change,divergence\n";
  file_.reset(std::fopen(path.c_str(), "w"));
  if (!file_ || std::fputs(kept.c_str(), file_.get()) < 0)
    throw IoError("cannot write the Stokes convergence file '" + path_ + "'");
}

void StokesConvergenceCsv::write(long step, const std::vector<real>& change,
                                 const std::vector<real>& divergence) {
  for (std::size_t k = 0; k < change.size(); ++k)
    if (std::fprintf(file_.get(), "%ld,%zu,%.17g,%.17g\n", step, k + 1, change[k], divergence[k]) <
        0)
      throw IoError("writing the Stokes convergence file '" + path_ +
                    "' failed: " + std::strerror(errno));
}

void StokesConvergenceCsv::flush() {
  if (std::fflush(file_.get()) != 0 || std::ferror(file_.get()))
    throw IoError("writing the Stokes convergence file '" + path_ +
                  "' failed: " + std::strerror(errno));
}

}  // namespace glacier
