#!/usr/bin/env python3
"""Run a parameter sweep of glacier_sph on one workstation.

A sweep file names a base config, the keys to vary and how to combine them;
every combination is one run of glacier_sph in a folder of its own inside the
batch folder. Runs go side by side (--jobs), each on --threads threads, so as
to fill the machine's cores. Rerunning the same command resumes the batch:
finished runs are skipped, interrupted ones continue from their newest
snapshot (glacier_sph --resume, bit-exact), the rest start. docs/batch.md has
the whole story; in short:

    [batch]
    base = ../configs/film.ini   ; the base config, relative to this file
    mode = product               ; product (every combination) or zip (lists taken together)
    output = out/nu_sweep        ; the batch folder, relative to the working directory
    args = --allow-unstable      ; optional: more glacier_sph options for every run
    [vary]
    physics.nu = 0.5, 1          ; comma-separated; quote a value holding a comma: "min(x, 1)"
    time.dt = 0.001, 0.0005
    [set]                        ; optional: overrides for every run
    time.end = 0.5

    .venv/bin/python scripts/batch.py SWEEP.ini                    # run (or resume) the batch
    .venv/bin/python scripts/batch.py SWEEP.ini --jobs 2 --threads 1
    .venv/bin/python scripts/batch.py SWEEP.ini --dry-run          # check every run, print the plan
    .venv/bin/python scripts/batch.py SWEEP.ini --retry-failed     # and continue the failed runs
    .venv/bin/python scripts/batch.py SWEEP.ini --force            # another sweep into this folder

In the batch folder: one folder per run (`003_physics.nu=2_time.dt=0.001`,
its glacier_sph output, summary.json and run.log), batch.json (the runs and
their overrides), batch_state.json (what batch.py saw of each run: exit
codes, signals, wall times), summary.csv and summary.md (one row per run).

A run's status is what its summary.json says (finished, interrupted, failed),
else what batch.py saw of it (batch_state.json), else interrupted where its
folder holds snapshots, else pending. Failed runs are reported and skipped on
a rerun; --retry-failed continues them from their newest snapshot. A rerun
with another sweep into the same batch folder is refused unless --force
(then the runs whose settings changed start afresh).

Before anything runs, every run to start is checked with `glacier_sph BASE
--dry-run --set ...`, so a bad key or value fails the batch with glacier_sph's
own message. SIGINT or SIGTERM (or SIGHUP) sends SIGTERM to the running
children, which finish their step, write a snapshot and exit 5; batch.py
waits for them, writes the summary and exits 5. A second signal kills the
children outright (SIGKILL; they still resume from their last snapshot).

Exit codes: 0 every run finished; 1 bad command line (or no glacier_sph);
2 bad sweep file, a run refused by glacier_sph --dry-run, a batch folder that
holds another sweep (without --force) or is in use; 3 the batch folder could
not be written; 4 a run failed; 5 interrupted (rerun the command to resume).
Standard library only.
"""
import argparse
import concurrent.futures
import configparser
import csv
import datetime
import fcntl
import glob
import hashlib
import io
import itertools
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

EXIT_OK, EXIT_USAGE, EXIT_SWEEP, EXIT_IO, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 5
GLACIER_INTERRUPTED = 5  # glacier_sph's exit code after SIGINT/SIGTERM

BATCH_KEYS = ("base", "mode", "output", "args")
MODES = ("product", "zip")
KEY_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*\.[A-Za-z][A-Za-z0-9_]*$")
# glacier_sph options batch.py sets itself, or that belong in [set].
RESERVED_ARGS = ("--threads", "--resume", "--restart", "--overwrite", "--log", "--dry-run",
                 "--set", "--quiet", "-q", "--help", "-h", "--version", "--print-config-doc")
FORMAT = "glacier_sph batch 1"
STATUSES = ("finished", "interrupted", "failed", "pending", "running")


class BatchError(Exception):
    """An error that ends batch.py with a message and an exit code."""

    def __init__(self, message, code=EXIT_SWEEP):
        super().__init__(message)
        self.code = code


def now_iso():
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def write_atomic(path, text):
    """Writes `path` through a temporary file renamed over it."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as e:
        raise BatchError(f"cannot write '{path}': {e.strerror}", EXIT_IO) from e


def read_json(path):
    """The JSON object in `path`, or None where it is missing or unreadable."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


# ---------------------------------------------------------------------------
# The sweep file

class Sweep:
    """A parsed, validated sweep file."""

    def __init__(self, path):
        self.path = os.path.abspath(path)
        self.base = ""
        self.mode = "product"
        self.output = None
        self.args = []
        self.vary = []   # [(key, [values])], in file order
        self.sets = []   # [(key, value)]
        self._lines = {}

    def where(self, section, key=None):
        """'FILE:LINE' of a key (or a section), for error messages."""
        line = self._lines.get((section, key))
        return f"{self.path}:{line}" if line else self.path

    def fail(self, section, key, value, what):
        shown = f" = {value!r}" if value is not None else ""
        raise BatchError(f"{self.where(section, key)}: [{section}] {key}{shown}: {what}")


def _index_lines(text):
    """Line numbers of each section and key: {(section, key or None): line}."""
    lines, section = {}, None
    for n, line in enumerate(text.splitlines(), 1):
        m = re.match(r"\s*\[([^\]]*)\]", line)
        if m:
            section = m.group(1).strip()
            lines.setdefault((section, None), n)
            continue
        m = re.match(r"([^\s;#=:][^=:]*?)\s*[=:]", line)
        if m and section is not None:
            lines.setdefault((section, m.group(1).strip()), n)
    return lines


def split_values(text):
    """The comma-separated list in a [vary] value: items stripped, a quoted
    item may hold commas, a line ending in a comma continues on the next."""
    items = []
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        row = next(csv.reader([line], skipinitialspace=True))
        if line.endswith(",") and row and row[-1] == "":
            row = row[:-1]
        items += [item.strip() for item in row]
    return items


def load_sweep(path, output_override=None):
    """Reads and checks the sweep file; raises BatchError naming the file,
    section, key and value of the first problem."""
    sw = Sweep(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise BatchError(f"cannot read the sweep file '{path}': {e.strerror}") from e
    sw._lines = _index_lines(text)
    cp = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=(";", "#"),
                                   comment_prefixes=(";", "#"), strict=True,
                                   default_section="\x00none")
    cp.optionxform = str  # keys hold dots and case: keep them as written
    try:
        cp.read_string(text, source=sw.path)
    except configparser.DuplicateOptionError as e:
        raise BatchError(f"{sw.path}:{e.lineno}: [{e.section}] {e.option}: given twice") from e
    except configparser.DuplicateSectionError as e:
        raise BatchError(f"{sw.path}:{e.lineno}: [{e.section}]: the section is given twice") from e
    except configparser.MissingSectionHeaderError as e:
        raise BatchError(f"{sw.path}:{e.lineno}: {e.line.strip()!r}: a key before any section "
                         "header ([batch], [vary] or [set])") from e
    except configparser.ParsingError as e:
        where = "; ".join(f"line {n}: {line}" for n, line in e.errors)
        raise BatchError(f"{sw.path}: cannot be parsed as INI ({where})") from e
    except configparser.Error as e:
        raise BatchError(f"{sw.path}: {e}") from e
    for section in cp.sections():
        if section not in ("batch", "vary", "set"):
            raise BatchError(f"{sw.where(section)}: unknown section [{section}] "
                             "(the sections are [batch], [vary] and [set])")
    if not cp.has_section("batch"):
        raise BatchError(f"{sw.path}: no [batch] section (it names the base config)")
    batch = cp["batch"]
    for key in batch:
        if key not in BATCH_KEYS:
            sw.fail("batch", key, batch[key], "unknown key (the [batch] keys are "
                    + ", ".join(BATCH_KEYS) + ")")
    if not batch.get("base", "").strip():
        raise BatchError(f"{sw.where('batch', 'base')}: [batch] base is missing: "
                         "name the base config, relative to the sweep file")
    base = batch["base"].strip()
    sw.base = os.path.normpath(os.path.join(os.path.dirname(sw.path), base))
    if not os.path.isfile(sw.base):
        sw.fail("batch", "base", base, f"no such file '{sw.base}'")
    sw.mode = batch.get("mode", "product").strip()
    if sw.mode not in MODES:
        sw.fail("batch", "mode", sw.mode, "must be product or zip")
    sw.output = output_override or batch.get("output", "").strip()
    if not sw.output:
        raise BatchError(f"{sw.where('batch')}: [batch] output is missing: name the batch "
                         "folder (relative to the working directory), or pass --output")
    try:
        sw.args = shlex.split(batch.get("args", ""))
    except ValueError as e:
        sw.fail("batch", "args", batch["args"], f"cannot be split into options: {e}")
    for a in sw.args:
        name = a.split("=", 1)[0]
        if name in RESERVED_ARGS:
            sw.fail("batch", "args", batch["args"],
                    f"{name} is set by batch.py (overrides go in [set])")
        if KEY_RE.match(name.lstrip("-")) and name.startswith("--"):
            sw.fail("batch", "args", batch["args"], f"{name}: put key overrides in [set]")
        if not a.startswith("-"):
            sw.fail("batch", "args", batch["args"], f"{a!r} is not an option")

    def check_key(section, key, value):
        if not KEY_RE.match(key):
            sw.fail(section, key, value, "a key must be of the form section.key")
        if key == "output.dir":
            sw.fail(section, key, value, "batch.py sets output.dir to each run's folder")

    if not cp.has_section("vary") or not cp["vary"]:
        raise BatchError(f"{sw.where('vary')}: [vary] is missing or empty: "
                         "name at least one key and its values")
    for key, raw in cp["vary"].items():
        check_key("vary", key, raw)
        values = split_values(raw)
        if not values:
            sw.fail("vary", key, raw, "the list is empty")
        for n, v in enumerate(values, 1):
            if v == "":
                sw.fail("vary", key, raw, f"value {n} of the list is empty")
        dup = sorted({v for v in values if values.count(v) > 1})
        if dup and sw.mode == "product":
            sw.fail("vary", key, raw, f"{', '.join(dup)} appears twice (the runs would repeat)")
        sw.vary.append((key, values))
    if cp.has_section("set"):
        for key, value in cp["set"].items():
            check_key("set", key, value)
            if key in dict(sw.vary):
                sw.fail("set", key, value, f"{key} is in [vary] too")
            if value.strip() == "":
                sw.fail("set", key, value, "empty value")
            sw.sets.append((key, value.strip()))
    if sw.mode == "zip":
        lengths = {len(v) for _, v in sw.vary}
        if len(lengths) > 1:
            listed = ", ".join(f"{k} {len(v)}" for k, v in sw.vary)
            raise BatchError(f"{sw.where('vary')}: [vary] mode = zip takes the lists together, "
                             f"so they must be of equal length; they are: {listed}")
    return sw


# ---------------------------------------------------------------------------
# The runs

def sanitize(value, limit=40):
    """A value as it may appear in a folder name."""
    s = re.sub(r"[^A-Za-z0-9.+\-]+", "_", value).strip("_.") or "_"
    return s[:limit]


class Run:
    def __init__(self, index, width, values):
        self.index = index
        self.values = values  # [(key, value)] of the varied keys
        name = f"{index:0{width}d}_" + "_".join(f"{k}={sanitize(v)}" for k, v in values)
        if len(name) > 200:
            digest = hashlib.sha1(repr(values).encode()).hexdigest()[:8]
            name = name[:190] + "_" + digest
        self.name = name
        self.sets = []  # every override: [set] then [vary]
        self.status = "pending"
        self.exit_code = None
        self.error = ""
        self.summary = None


def expand(sw):
    """The sweep's runs, in a stable order (product: the last key fastest)."""
    keys = [k for k, _ in sw.vary]
    lists = [v for _, v in sw.vary]
    combos = itertools.product(*lists) if sw.mode == "product" else zip(*lists)
    combos = list(combos)
    for i, combo in enumerate(combos):
        if combo in combos[:i]:
            shown = ", ".join(f"{k} = {v}" for k, v in zip(keys, combo))
            raise BatchError(f"{sw.where('vary')}: [vary]: the run {shown} appears twice")
    width = max(3, len(str(len(combos) - 1)))
    runs = []
    for i, combo in enumerate(combos):
        r = Run(i, width, list(zip(keys, combo)))
        r.sets = [f"{k}={v}" for k, v in sw.sets] + [f"{k}={v}" for k, v in r.values]
        runs.append(r)
    return runs


def file_sha256(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def definition(sw, runs):
    """What batch.json records: the sweep and each run's overrides."""
    return {
        "format": FORMAT,
        "sweep": sw.path,
        "base": sw.base,
        "base_sha256": file_sha256(sw.base),
        "mode": sw.mode,
        "args": sw.args,
        "vary": [[k, v] for k, v in sw.vary],
        "set": [[k, v] for k, v in sw.sets],
        "runs": [{"name": r.name, "vary": dict(r.values), "sets": r.sets} for r in runs],
    }


def run_identity(defn, run_entry):
    """What makes a run's result: the base config's content, the extra options
    and the overrides."""
    return (defn.get("base_sha256"), tuple(defn.get("args", [])), tuple(run_entry["sets"]))


def sweep_differences(old, new):
    """How batch.json's sweep differs from this one, in words."""
    diffs = []
    if old.get("format") != FORMAT:
        return [f"batch.json is not a batch.py file of format '{FORMAT}'"]
    if old.get("base_sha256") != new["base_sha256"]:
        if old.get("base") != new["base"]:
            diffs.append(f"the base config was {old.get('base')}, now {new['base']}")
        else:
            diffs.append(f"the base config {new['base']} has changed since")
    if old.get("args") != new["args"]:
        diffs.append(f"[batch] args was {shlex.join(old.get('args', []))!r}, "
                     f"now {shlex.join(new['args'])!r}")
    old_runs = {r["name"]: r["sets"] for r in old.get("runs", [])}
    new_runs = {r["name"]: r["sets"] for r in new["runs"]}
    added = [n for n in new_runs if n not in old_runs]
    gone = [n for n in old_runs if n not in new_runs]
    changed = [n for n in new_runs if n in old_runs and old_runs[n] != new_runs[n]]
    for what, names in (("new runs", added), ("runs no longer in the sweep", gone),
                        ("runs with other overrides", changed)):
        if names:
            more = f" and {len(names) - 3} more" if len(names) > 3 else ""
            diffs.append(f"{what}: {', '.join(names[:3])}{more}")
    return diffs


# ---------------------------------------------------------------------------
# The batch folder: lock, batch.json, state, run status

class BatchFolder:
    def __init__(self, path):
        self.path = os.path.abspath(path)
        self.json_path = os.path.join(self.path, "batch.json")
        self.state_path = os.path.join(self.path, "batch_state.json")
        self.lock_file = None

    def run_dir(self, run):
        return os.path.join(self.path, run.name)

    def lock(self):
        """Holds the folder for this batch.py; refuses a folder another one runs."""
        lock_path = os.path.join(self.path, "batch.lock")
        try:
            self.lock_file = open(lock_path, "a+")
        except OSError as e:
            raise BatchError(f"cannot write '{lock_path}': {e.strerror}", EXIT_IO) from e
        try:
            fcntl.flock(self.lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.lock_file.seek(0)
            pid = self.lock_file.read().strip() or "?"
            raise BatchError(f"{self.path}: another batch.py (pid {pid}) is running this batch "
                             "folder; wait for it, or stop it with SIGTERM") from None
        self.lock_file.seek(0)
        self.lock_file.truncate()
        self.lock_file.write(f"{os.getpid()}\n")
        self.lock_file.flush()

    def unlock_and_remove(self):
        """Removes the folder this batch.py made, where it holds only the lock."""
        self.lock_file.close()
        try:
            os.remove(os.path.join(self.path, "batch.lock"))
            os.rmdir(self.path)
        except OSError:
            pass

    def load_state(self):
        state = read_json(self.state_path) or {}
        state.setdefault("runs", {})
        return state

    def save_state(self, state):
        write_atomic(self.state_path, json.dumps(state, indent=1) + "\n")


def has_snapshots(folder):
    return any(not p.endswith("_failure.h5") for p in glob.glob(os.path.join(folder, "*.h5")))


def process_alive(pid, folder):
    """Whether `pid` is a glacier_sph still writing into `folder` (a child an
    earlier batch.py left running when it was killed)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmdline = f.read().decode(errors="replace")
    except OSError:
        return False
    return folder in cmdline


def describe_exit(code):
    if code is None:
        return ""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def initial_status(folder, entry, summary):
    """The status of a run not started by this batch.py: summary.json where it
    says how the run ended, else what batch.py saw (batch_state.json), else
    interrupted where the folder holds snapshots, else pending."""
    if summary and summary.get("status") in ("finished", "interrupted", "failed"):
        return summary["status"]
    if entry.get("status") in ("finished", "interrupted", "failed"):
        return entry["status"]
    if has_snapshots(folder):
        return "interrupted"
    return "pending"


# ---------------------------------------------------------------------------
# Jobs and threads, the check, the children

def cores():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def choose_jobs(n_runs, n_cores, jobs, threads):
    """(jobs, threads) that fill the cores: one thread a run when there are
    at least as many runs as cores, else the cores shared among the runs."""
    n = max(1, n_runs)
    if jobs and threads:
        return min(jobs, n), threads
    if jobs:
        return min(jobs, n), max(1, n_cores // jobs)
    if threads:
        return max(1, min(n, n_cores // threads)), threads
    if n >= n_cores:
        return n_cores, 1
    return n, max(1, n_cores // n)


def find_exe(given):
    candidates = [given] if given else [os.environ.get("GLACIER_SPH"),
                                        os.path.join(ROOT, "build", "release", "glacier_sph"),
                                        shutil.which("glacier_sph")]
    for c in candidates:
        if c and os.path.isfile(c) and os.access(c, os.X_OK):
            return os.path.abspath(c)
    if given:
        raise BatchError(f"--exe {given}: not an executable file", EXIT_USAGE)
    raise BatchError("no glacier_sph found ($GLACIER_SPH, build/release/glacier_sph, PATH): "
                     "build it or pass --exe", EXIT_USAGE)


def run_command(exe, sw, folder, run, threads):
    cmd = [exe, sw.base]
    for s in run.sets + [f"output.dir={folder}"]:
        cmd += ["--set", s]
    return cmd + sw.args + ["--threads", str(threads)]


def check_runs(exe, sw, bf, runs, n_parallel, stop):
    """glacier_sph --dry-run for each run: a bad key or value fails the batch
    before anything runs, with glacier_sph's own message."""
    def dry(run):
        if stop.requested:
            return run, None, ""
        cmd = run_command(exe, sw, bf.run_dir(run), run, 1) + ["--dry-run"]
        res = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
        return run, res.returncode, res.stderr.strip() or res.stdout.strip()[-2000:]

    t0 = time.monotonic()
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(1, n_parallel)) as pool:
        results = list(pool.map(dry, runs))
    if stop.requested:
        raise BatchError("interrupted while checking the runs", EXIT_INTERRUPTED)
    bad = [(r, code, msg) for r, code, msg in results if code != 0]
    if bad:
        # Runs refused with the same message (a bad key refuses them all) go together.
        by_message = {}
        for r, code, msg in bad:
            by_message.setdefault((code, msg), []).append(r.name)
        lines = [f"{sw.path}: glacier_sph --dry-run refused {len(bad)} of {len(runs)} runs:"]
        for (code, msg), names in list(by_message.items())[:5]:
            more = f" and {len(names) - 3} more" if len(names) > 3 else ""
            lines.append(f"--- {', '.join(names[:3])}{more} (exit code {code}):\n{msg}")
        if len(by_message) > 5:
            lines.append(f"... and {len(by_message) - 5} more messages")
        raise BatchError("\n".join(lines))
    print(f"checked {len(runs)} run{'s' if len(runs) != 1 else ''} with glacier_sph --dry-run "
          f"({time.monotonic() - t0:.1f} s)", flush=True)


class Stop:
    """SIGINT/SIGTERM/SIGHUP: the first forwards SIGTERM to the children, the
    second kills them."""

    def __init__(self):
        self.requested = 0
        self.children = {}  # name -> Child

    def install(self):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, self.handle)

    def handle(self, signum, _frame):
        # Runs between two bytecodes of the main thread, which may be inside
        # print(): the message goes straight to the file descriptor.
        self.requested += 1
        name = signal.Signals(signum).name
        children = list(self.children.values())
        if self.requested == 1:
            say(f"\nbatch: {name} received: stopping the {len(children)} running runs "
                "(SIGTERM: each finishes its step and writes a snapshot); a second signal "
                "kills them\n")
            for c in children:
                c.signal(signal.SIGTERM)
        else:
            say(f"\nbatch: {name} received again: killing the running runs (SIGKILL); "
                "they resume from their last complete snapshot\n")
            for c in children:
                c.signal(signal.SIGKILL)


def say(text):
    try:
        os.write(sys.stdout.fileno(), text.encode())
    except OSError:
        pass


def _parent_death_signal():
    """In the child before exec (Linux): SIGTERM when batch.py dies, so that a
    batch.py killed outright does not leave its runs going unwatched; they
    stop as on a forwarded SIGTERM, with their snapshot."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


class Child:
    def __init__(self, run, proc, log, resumed):
        self.run, self.proc, self.log, self.resumed = run, proc, log, resumed
        self.t0 = time.monotonic()
        self.sent = set()

    def signal(self, sig):
        if self.proc.poll() is None:
            self.sent.add(sig)
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass


# ---------------------------------------------------------------------------
# The summary table

FIXED_COLUMNS = ["status", "exit_code", "wall_s", "time", "steps", "worst_density_error",
                 "peak_speed"]


def measures_of(summary):
    m = (summary or {}).get("measures") or {}
    if isinstance(m, list):  # [{"name": .., "value": ..}]
        m = {e.get("name"): e.get("value") for e in m if isinstance(e, dict)}
    return m if isinstance(m, dict) else {}


def table_rows(sw, bf, runs, state):
    measure_names = []
    for r in runs:
        for name in measures_of(r.summary):
            if name not in measure_names:
                measure_names.append(name)
    header = ["run"] + [k for k, _ in sw.vary] + FIXED_COLUMNS + measure_names + ["error"]
    rows = []
    for r in runs:
        s = r.summary or {}
        entry = state["runs"].get(r.name, {})
        wall = entry.get("wall_seconds")
        if wall is None:
            wall = s.get("wall_seconds")
        # Over the whole run: a resumed run's summary carries the part before it.
        worst, peak = s.get("worst_density_error"), s.get("peak_speed")
        row = [r.name] + [v for _, v in r.values] + [
            r.status, r.exit_code, round(wall, 3) if isinstance(wall, float) else wall,
            s.get("time"), s.get("steps"), worst, peak]
        m = measures_of(s)
        row += [m.get(name) for name in measure_names]
        row.append(r.error)
        rows.append(row)
    return header, rows


def cell(v, md):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.4g}" if md else repr(v)
    text = str(v)
    if md:
        text = text.splitlines()[0] if text else ""
        text = (text[:77] + "...") if len(text) > 80 else text
        text = text.replace("|", "\\|")
    return text


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(cell(v, True) for v in row) + " |")
    return "\n".join(lines) + "\n"


def write_summary(sw, bf, runs, state):
    header, rows = table_rows(sw, bf, runs, state)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([cell(v, False) for v in row])
    write_atomic(os.path.join(bf.path, "summary.csv"), buf.getvalue())
    md = markdown_table(header, rows)
    write_atomic(os.path.join(bf.path, "summary.md"),
                 f"# Batch {os.path.basename(bf.path)}\n\nSweep `{sw.path}`, base "
                 f"`{sw.base}`, {sw.mode} of {', '.join(k for k, _ in sw.vary)}; "
                 f"updated {now_iso()}.\n\n" + md)
    return md


# ---------------------------------------------------------------------------
# The batch

def fmt_seconds(s):
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else \
        (f"{s // 60}:{s % 60:02d}" if s >= 60 else f"{s} s")


class Batch:
    def __init__(self, sw, bf, runs, exe, jobs, threads, stop, state):
        self.sw, self.bf, self.runs, self.exe = sw, bf, runs, exe
        self.jobs, self.threads, self.stop, self.state = jobs, threads, stop, state
        self.t0 = time.monotonic()
        self.last_progress = 0.0

    def entry(self, run):
        return self.state["runs"].setdefault(run.name, {})

    def start(self, run, resume):
        folder = self.bf.run_dir(run)
        os.makedirs(folder, exist_ok=True)
        entry = self.entry(run)
        overwrite = entry.pop("overwrite", False)
        # A summary.json left from an earlier attempt would read as this one's.
        for stale in ("summary.json",):
            try:
                os.remove(os.path.join(folder, stale))
            except FileNotFoundError:
                pass
        cmd = run_command(self.exe, self.sw, folder, run, self.threads)
        cmd += ["--overwrite"] if overwrite else (["--resume"] if resume else [])
        attempt = entry.get("attempts", 0) + 1
        env = dict(os.environ, OMP_NUM_THREADS=str(self.threads))
        mode = "w" if overwrite else "a"
        with open(os.path.join(folder, "run.log"), mode, encoding="utf-8") as log:
            log.write(f"=== batch.py {now_iso()}: attempt {attempt}"
                      f"{' (resumed)' if resume else ''}: {shlex.join(cmd)}\n")
            log.flush()
            # A session of its own: a Ctrl-C at the terminal reaches batch.py
            # alone, which forwards it as SIGTERM.
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, env=env, start_new_session=True,
                                    preexec_fn=_parent_death_signal)
        child = Child(run, proc, os.path.join(folder, "run.log"), resume)
        self.stop.children[run.name] = child
        if self.stop.requested:  # a signal between the check and the registration
            child.signal(signal.SIGTERM if self.stop.requested == 1 else signal.SIGKILL)
        run.status, run.exit_code, run.error, run.summary = "running", None, "", None
        entry.update(status="running", pid=proc.pid, attempts=attempt, started=now_iso(),
                     resumed=resume, exit_code=None, error="")
        self.bf.save_state(self.state)
        print(f"batch: start {run.name}{' (--resume)' if resume else ''}", flush=True)

    def finish(self, child):
        run, rc = child.run, child.proc.returncode
        wall = time.monotonic() - child.t0
        folder = self.bf.run_dir(run)
        summary = read_json(os.path.join(folder, "summary.json"))
        if rc == 0:
            status = "finished"
        elif rc == GLACIER_INTERRUPTED:
            status = "interrupted"
        elif rc < 0 and -rc in child.sent:
            # Stopped by this batch.py before it could write its state (in its
            # set-up), or after it wrote a finished summary.
            finished = summary and summary.get("status") == "finished"
            status = "finished" if finished else "interrupted"
        else:
            status = "failed"
        error = ""
        if summary and summary.get("error"):
            error = str(summary["error"])
        elif status == "failed" or (rc < 0 and status != "finished"):
            error = describe_exit(rc)
        run.status, run.exit_code, run.error = status, rc, error
        run.summary = summary if summary and summary.get("status") != "running" else None
        entry = self.entry(run)
        entry.update(status=status, exit_code=rc, error=error, pid=None, ended=now_iso(),
                     wall_seconds=round((entry.get("wall_seconds") or 0.0) + wall, 3))
        self.bf.save_state(self.state)
        with open(child.log, "a", encoding="utf-8") as log:
            log.write(f"=== batch.py {now_iso()}: {status}, {describe_exit(rc)}, "
                      f"{wall:.2f} s\n")
        print(f"batch: end   {run.name}: {status} ({describe_exit(rc)}, {wall:.1f} s)",
              flush=True)
        write_summary(self.sw, self.bf, self.runs, self.state)

    def progress(self):
        count = {s: 0 for s in STATUSES}
        for r in self.runs:
            count[r.status] += 1
        left = count["pending"] + count["interrupted"]
        elapsed = time.monotonic() - self.t0
        walls = [self.state["runs"][r.name].get("wall_seconds") for r in self.runs
                 if r.status == "finished" and r.name in self.state["runs"]]
        walls = [w for w in walls if w]
        eta = "?"
        if walls:
            mean = sum(walls) / len(walls)
            now = time.monotonic()
            rest = left * mean + sum(max(0.0, mean - (now - c.t0))
                                          for c in self.stop.children.values())
            eta = fmt_seconds(rest / max(1, self.jobs))
        print(f"batch: {count['finished']} done, {count['running']} running, "
              f"{count['failed']} failed, {left} left of {len(self.runs)}; "
              f"elapsed {fmt_seconds(elapsed)}, ETA {eta}", flush=True)
        self.last_progress = time.monotonic()

    def run(self, todo, every_s):
        """Starts the runs of `todo` [(run, resume)], at most `jobs` at a
        time, until all ended or a signal stops the batch."""
        left = list(todo)
        self.progress()
        while (left and not self.stop.requested) or self.stop.children:
            changed = False
            while left and not self.stop.requested and len(self.stop.children) < self.jobs:
                run, resume = left.pop(0)
                self.start(run, resume)
                changed = True
            for name, child in list(self.stop.children.items()):
                if child.proc.poll() is not None:
                    del self.stop.children[name]
                    self.finish(child)
                    changed = True
            if changed or time.monotonic() - self.last_progress >= every_s:
                self.progress()
            time.sleep(0.1)


def parse_args(argv):
    class Parser(argparse.ArgumentParser):
        def error(self, message):  # a bad command line is exit code 1, as for glacier_sph
            self.print_usage(sys.stderr)
            self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")

    ap = Parser(prog="batch.py", description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="docs/batch.md: the sweep format, resume and interrupt, the outputs")
    ap.add_argument("sweep", help="the sweep file (INI: [batch], [vary], [set])")
    ap.add_argument("--output", help="the batch folder (overrides [batch] output)")
    ap.add_argument("--jobs", type=int, help="runs side by side (default: from the cores)")
    ap.add_argument("--threads", type=int, help="threads per run (default: from the cores)")
    ap.add_argument("--exe", help="glacier_sph (default: $GLACIER_SPH, build/release/glacier_sph, "
                    "PATH)")
    ap.add_argument("--retry-failed", action="store_true",
                    help="run the failed runs again (continuing from their newest snapshot)")
    ap.add_argument("--force", action="store_true",
                    help="run this sweep in a batch folder that holds another one (runs whose "
                    "settings changed start afresh)")
    ap.add_argument("--dry-run", action="store_true",
                    help="check every run with glacier_sph --dry-run, print the plan, run nothing")
    ap.add_argument("--progress-seconds", type=float, default=30.0,
                    help="seconds between progress lines (default 30; also at each start and end)")
    a = ap.parse_args(argv)
    for name in ("jobs", "threads"):
        v = getattr(a, name)
        if v is not None and v < 1:
            ap.error(f"--{name} {v}: must be at least 1")
    if a.progress_seconds <= 0:
        ap.error(f"--progress-seconds {a.progress_seconds}: must be positive")
    return a


def reset_changed_runs(bf, runs, old_def, new_def, state, dry_run):
    """--force into a folder of another sweep: the runs whose settings changed
    start afresh (--overwrite), the others keep their state."""
    old_ids = {e["name"]: run_identity(old_def, e) for e in old_def.get("runs", [])}
    reset = []
    for r, e in zip(runs, new_def["runs"]):
        if old_ids.get(r.name) == run_identity(new_def, e):
            continue
        reset.append(r.name)
        if not dry_run:
            try:
                os.remove(os.path.join(bf.run_dir(r), "summary.json"))
            except FileNotFoundError:
                pass
        state["runs"][r.name] = {"overwrite": True}
    stale = [n for n in old_ids if n not in {r.name for r in runs}]
    print(f"batch: --force: {len(reset)} runs start afresh, {len(runs) - len(reset)} keep their "
          "state" + (f"; {len(stale)} folders of the earlier sweep left in place "
                     f"(e.g. {stale[0]})" if stale else ""), flush=True)


def assess_runs(bf, runs, state):
    """Each run's status, exit code, error and summary before this batch.py
    starts anything."""
    for r in runs:
        folder = bf.run_dir(r)
        entry = state["runs"].get(r.name, {})
        if entry.get("status") == "running" and entry.get("pid") and \
                process_alive(entry["pid"], folder):
            raise BatchError(f"{folder}: its glacier_sph (pid {entry['pid']}) from an earlier "
                             "batch.py is still running; wait for it or stop it (SIGTERM)")
        summary = None if entry.get("overwrite") else \
            read_json(os.path.join(folder, "summary.json"))
        r.status = "pending" if entry.get("overwrite") else initial_status(folder, entry, summary)
        r.summary = summary if summary and summary.get("status") != "running" else None
        r.exit_code = (r.summary or {}).get("exit_code", entry.get("exit_code"))
        if r.exit_code is None and r.status == "finished":
            r.exit_code = 0
        r.error = (r.summary or {}).get("error") or entry.get("error") or ""
        if entry.get("status") == "running" and r.status in ("interrupted", "pending") \
                and not r.error:
            r.error = "batch.py was stopped before it saw the run end"


def main(argv):
    a = parse_args(argv)
    stop = Stop()
    stop.install()
    sw = load_sweep(a.sweep, a.output)
    runs = expand(sw)
    exe = find_exe(a.exe)
    bf = BatchFolder(sw.output)
    new_def = definition(sw, runs)
    old_def = read_json(bf.json_path) if os.path.isdir(bf.path) else None
    diffs = sweep_differences(old_def, new_def) if old_def else []
    if diffs and not a.force:
        raise BatchError(f"{bf.json_path}: this batch folder holds another sweep (from "
                         f"{old_def.get('sweep')}):\n  " + "\n  ".join(diffs) +
                         "\nchoose another --output, or pass --force to run this sweep here "
                         "(runs whose settings are unchanged keep their results)")

    created = not os.path.isdir(bf.path)
    if not a.dry_run:
        try:
            os.makedirs(bf.path, exist_ok=True)
        except OSError as e:
            raise BatchError(f"cannot create the batch folder '{bf.path}': {e.strerror}",
                             EXIT_IO) from e
        bf.lock()
    state = bf.load_state() if os.path.isdir(bf.path) else {"runs": {}}
    if diffs:
        reset_changed_runs(bf, runs, old_def, new_def, state, a.dry_run)
    assess_runs(bf, runs, state)

    # Interrupted runs (and failed ones with --retry-failed) continue from
    # their newest snapshot; the pending ones start.
    todo = [(r, r.status != "pending") for r in runs if r.status in ("interrupted", "pending")
            or (r.status == "failed" and a.retry_failed)]
    done = sum(r.status == "finished" for r in runs)
    skipped = sum(r.status == "failed" for r in runs) if not a.retry_failed else 0
    print(f"batch: {len(runs)} runs ({sw.mode} of {', '.join(k for k, _ in sw.vary)}) in "
          f"{bf.path}: {done} finished, {len(todo)} to run" +
          (f", {skipped} failed (skipped; --retry-failed reruns them)" if skipped else ""),
          flush=True)
    n_cores = cores()
    jobs, threads = choose_jobs(len(todo), n_cores, a.jobs, a.threads)
    if todo:
        print(f"batch: {jobs} job{'s' if jobs != 1 else ''} x {threads} "
              f"thread{'s' if threads != 1 else ''} on {n_cores} cores"
              f"{' (--jobs/--threads)' if a.jobs or a.threads else ''}", flush=True)
        try:
            check_runs(exe, sw, bf, [r for r, _ in todo], n_cores, stop)
        except BatchError:
            if created and not a.dry_run:  # leave no trace of a batch that never started
                bf.unlock_and_remove()
            raise
    if a.dry_run:
        for r in runs:
            how = next(("resume" if res else "start" for t, res in todo if t is r), "skip")
            print(f"  {r.name}  {r.status:<11}  {how}")
        return EXIT_OK

    new_def["created"] = old_def.get("created", now_iso()) if old_def and not diffs else now_iso()
    new_def["updated"] = now_iso()
    new_def["exe"] = exe
    write_atomic(bf.json_path, json.dumps(new_def, indent=1) + "\n")
    bf.save_state(state)
    write_summary(sw, bf, runs, state)
    if todo:
        Batch(sw, bf, runs, exe, jobs, threads, stop, state).run(todo, a.progress_seconds)
    md = write_summary(sw, bf, runs, state)
    print("\n" + md, end="")
    print(f"\nbatch: summary in {os.path.join(bf.path, 'summary.md')} and summary.csv")
    if stop.requested:
        print("batch: interrupted; rerun the same command to resume")
        return EXIT_INTERRUPTED
    if any(r.status == "failed" for r in runs):
        return EXIT_FAILED
    if any(r.status != "finished" for r in runs):
        return EXIT_INTERRUPTED
    return EXIT_OK


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except BatchError as e:
        print(f"batch.py: error: {e}", file=sys.stderr)
        sys.exit(e.code)
    except OSError as e:  # the batch folder or a run's folder, mid-batch
        print(f"batch.py: error: {e}", file=sys.stderr)
        sys.exit(EXIT_IO)
