// Running the executable from a test: glacier_sph (GLACIER_APP, set by
// tests/CMakeLists.txt) with a command line, its exit code and what it wrote.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

namespace glacier::test {

/// The path of the glacier_sph executable under test.
inline std::string app_path() {
  return GLACIER_APP;
}

/// The exit status of a shell command (std::system), or -1 when it did not
/// exit normally (killed by a signal).
inline int run_shell(const std::string& command) {
  const int rc = std::system(command.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/// A finished run of the executable.
struct AppRun {
  int exit_code = -1;  ///< its exit status; -1 when it did not exit normally
  std::string out;     ///< what it wrote to stdout
  std::string err;     ///< what it wrote to stderr
};

/// Runs `wrapper APP args` through the shell and waits for it: `args` is the
/// command line after the executable, as a shell reads it (quote a path with
/// spaces); `wrapper` comes before the executable, "" for none (e.g.
/// "timeout --preserve-status -s TERM 0.7", or bash -c 'ulimit -f 300; exec
/// "$0" "$@"'). stdout and stderr are captured through temporary files, which
/// are removed.
inline AppRun run_app_under(const std::string& wrapper, const std::string& args) {
  namespace fs = std::filesystem;
  static int count = 0;
  const std::string stem =
      "glacier_app_" + std::to_string(getpid()) + "_" + std::to_string(++count);
  const fs::path out = fs::temp_directory_path() / (stem + ".out");
  const fs::path err = fs::temp_directory_path() / (stem + ".err");
  AppRun r;
  r.exit_code = run_shell((wrapper.empty() ? "" : wrapper + " ") + app_path() + " " + args +
                          " > \"" + out.string() + "\" 2> \"" + err.string() + "\"");
  auto slurp = [](const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  };
  r.out = slurp(out);
  r.err = slurp(err);
  std::error_code ec;
  fs::remove(out, ec);
  fs::remove(err, ec);
  return r;
}

/// Runs `APP args` (see run_app_under).
inline AppRun run_app(const std::string& args) {
  return run_app_under("", args);
}

}  // namespace glacier::test
