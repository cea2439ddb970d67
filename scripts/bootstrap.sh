#!/usr/bin/env bash
# Idempotent setup of everything the project needs, run by `make`, `./pkm` and `.ci/run`:
#   1. .venv with the exact pins of requirements.lock (skipped while the lock is unchanged);
#   2. the repair of the ROS wheels' exported CMake paths (once per lock: .venv/.pkm-repaired);
#   3. colcon build of pkm_interfaces and pkm_controller into ros_ws/ (skipped while the
#      package sources are unchanged);
#   4. the bytecode of src/pkm_controller (skipped while no source is newer than it).
# A second run does nothing but hash a few files. Pass -q to print only on work or failure.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV="$ROOT/.venv"
WS="$ROOT/ros_ws"
QUIET=0
[ "${1:-}" = "-q" ] && QUIET=1

say() { [ "$QUIET" = 1 ] || echo "bootstrap: $*"; }
work() { echo "bootstrap: $*" >&2; }

hash_files() { sha256sum "$@" | sha256sum | cut -c1-16; }

# --- 0. system tools: the interface build needs cmake and a C/C++ compiler; a Debian python3
# without ensurepip needs python3-venv. Installed with apt when missing and we are root.
missing=()
command -v cmake >/dev/null 2>&1 || missing+=(cmake)
command -v g++ >/dev/null 2>&1 || missing+=(g++)
command -v make >/dev/null 2>&1 || missing+=(make)
if [ ! -x "$VENV/bin/python" ] && ! "${PKM_PYTHON:-python3}" -c 'import ensurepip' >/dev/null 2>&1; then
  missing+=(python3-venv)
fi
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    work "installing system packages: ${missing[*]}"
    apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "bootstrap: missing system packages: ${missing[*]} (install them, e.g. with apt-get)" >&2
    exit 2
  fi
fi

# --- 1. virtual environment ----------------------------------------------------------------
# Relative to ROOT: git worktrees that share one .venv (a symlink) agree on the hash of one lock.
lock_hash=$(cd "$ROOT" && hash_files requirements.lock)

# The venv holds only the pins of requirements.lock (the project itself is built into ros_ws/),
# so the clones of one machine share one venv per lock: it is made once under PKM_VENV_CACHE
# (default: ${XDG_CACHE_HOME:-~/.cache}/pkm/venvs), in <lock hash>/, and .venv is a symlink to
# it. A fresh clone then skips the minute of installing. PKM_VENV_CACHE=off keeps a venv inside
# the clone; a .venv that is a directory (made so before) is kept and updated in place.
make_venv() {  # make_venv DIR: create DIR as a venv with the lock installed (or update it)
  local dir=$1 PY=${PKM_PYTHON:-python3}
  if ! "$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
    echo "bootstrap: the ROS 2 Jazzy wheels need CPython 3.11; '$PY' is $("$PY" --version 2>&1)." >&2
    echo "bootstrap: set PKM_PYTHON to a python3.11 interpreter." >&2
    exit 2
  fi
  if [ -x "$dir/bin/python" ]; then
    work "requirements.lock changed: updating $dir"
  else
    work "creating $dir and installing requirements.lock (first run: one to two minutes)"
    rm -rf "$dir"
    "$PY" -m venv "$dir"
  fi
  "$dir/bin/python" -m pip install --quiet --disable-pip-version-check -r "$ROOT/requirements.lock" \
    2> >(grep -v "^WARNING: Location" >&2)
  # Written last: a venv whose install was cut short is not taken for a complete one.
  echo "$lock_hash" > "$dir/.pkm-lock"
}

CACHE=${PKM_VENV_CACHE:-${XDG_CACHE_HOME:-${HOME:-$ROOT}/.cache}/pkm/venvs}
if [ -d "$VENV" ] && [ ! -L "$VENV" ] || [ "$CACHE" = off ]; then
  if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.pkm-lock" 2>/dev/null)" != "$lock_hash" ]; then
    make_venv "$VENV"
  else
    say ".venv up to date"
  fi
else
  shared="$CACHE/$lock_hash"
  if [ "$(readlink -f "$VENV" 2>/dev/null)" = "$(readlink -f "$shared" 2>/dev/null)" ] \
     && [ "$(cat "$shared/.pkm-lock" 2>/dev/null)" = "$lock_hash" ]; then
    say ".venv up to date"
  else
    mkdir -p "$CACHE"
    (
      # One maker per lock: a second clone set up at the same time waits and then uses it.
      flock 9
      if [ "$(cat "$shared/.pkm-lock" 2>/dev/null)" != "$lock_hash" ]; then
        make_venv "$shared"
      else
        say "using the shared venv $shared"
      fi
    ) 9> "$CACHE/$lock_hash.lock"
    rm -f "$VENV"
    ln -s "$shared" "$VENV"
  fi
fi
# The repair and the build below write the venv's own path into files: the real one, which every
# clone sharing it agrees on.
VENV=$(readlink -f "$VENV")

# --- 2. wheel CMake path repair (idempotent; rewrites only files that still name /opt/python) -
# Once per lock (0.2 s of every `./pkm` call otherwise): the stamp holds the lock's hash.
if [ "$(cat "$VENV/.pkm-repaired" 2>/dev/null)" != "$lock_hash" ]; then
  "$VENV/bin/python" "$ROOT/scripts/repair_wheel_cmake.py" "$VENV" $([ "$QUIET" = 1 ] && echo --quiet)
  echo "$lock_hash" > "$VENV/.pkm-repaired"
else
  say "wheel CMake paths repaired"
fi

# --- 3. colcon build -----------------------------------------------------------------------
src_files=$(cd "$ROOT" && find src/pkm_interfaces src/pkm_controller/package.xml src/pkm_controller/setup.py \
  src/pkm_controller/setup.cfg src/pkm_controller/resource src/pkm_controller/config \
  src/pkm_controller/launch -type f | LC_ALL=C sort)
build_hash=$(cd "$ROOT" && { echo "$lock_hash"; hash_files $src_files; } | sha256sum | cut -c1-16)
if [ ! -f "$WS/install/share/pkm_interfaces/package.xml" ] || [ "$(cat "$WS/.pkm-build" 2>/dev/null)" != "$build_hash" ]; then
  work "colcon build of pkm_interfaces and pkm_controller into ros_ws/ (about 15 s)"
  mkdir -p "$WS"
  (
    cd "$WS"
    export VIRTUAL_ENV="$VENV" PATH="$VENV/bin:$PATH"
    export AMENT_PREFIX_PATH="$VENV" CMAKE_PREFIX_PATH="$VENV"
    unset PYTHONPATH
    # colcon's own log goes to ros_ws/log; build output to ros_ws/log/latest on failure.
    if ! colcon --log-base log build --base-paths ../src --build-base build --install-base install \
         --merge-install --event-handlers console_cohesion- summary- status- \
         --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$VENV/bin/python" > "$WS/.colcon-output" 2>&1; then
      cat "$WS/.colcon-output" >&2
      echo "bootstrap: colcon build failed; logs in ros_ws/log/latest" >&2
      exit 1
    fi
  )
  echo "$build_hash" > "$WS/.pkm-build"
else
  say "ros_ws/install up to date"
fi

# --- 4. bytecode of the project's Python ---------------------------------------------------------
# Python caches a module's bytecode in __pycache__ itself, unless PYTHONDONTWRITEBYTECODE is set
# (it is in some containers and CI machines, this project's among them): then every process
# compiles the project's modules from source again, measured at 0.1 s of CPU for each `./pkm`
# client and each node start, on cores the machine's loops need. So they are compiled here, as pip
# does for an installed package, and again when a source is newer than the last compilation.
PKG="$ROOT/src/pkm_controller/pkm_controller"
compiled="$PKG/__pycache__/.pkm-compiled"
if [ ! -f "$compiled" ] || [ -n "$(find "$PKG" -name '*.py' -newer "$compiled" -print -quit)" ]; then
  say "byte-compiling src/pkm_controller"
  mkdir -p "$PKG/__pycache__"
  touch "$compiled.new"  # stamped before: a source edited during the compilation is newer
  "$VENV/bin/python" -m compileall -q "$PKG" > /dev/null
  mv "$compiled.new" "$compiled"
else
  say "bytecode up to date"
fi
