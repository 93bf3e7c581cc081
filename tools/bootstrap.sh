#!/usr/bin/env bash
# Set up the workspace on a fresh machine, or do nothing when nothing changed.
#   1. .venv with the exact versions of requirements.lock (ROS 2 Kilted wheels,
#      colcon, Python deps), plus the project itself (needle_core, needle CLI).
#   2. Repair the wheels' exported CMake files (they name the build machine's Python).
#   3. colcon build of needle_interfaces and the three ament_python packages,
#      merged into .venv so nothing needs sourcing (.venv/lib/<pkg>/<exe>).
# Each stage is skipped when the stamp of its inputs is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PY=${PYTHON:-python3}

hash_of() { cat "$@" 2>/dev/null | sha256sum | cut -c1-16; }

venv_inputs=(requirements.lock pyproject.toml tools/bootstrap.sh tools/repair_wheels.py)
venv_stamp=$(hash_of "${venv_inputs[@]}")
if [ ! -x "$VENV/bin/python" ] || [ "$(cat "$VENV/.stamp-venv" 2>/dev/null)" != "$venv_stamp" ]; then
  echo "bootstrap: creating .venv from requirements.lock"
  t0=$(date +%s)
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/pip" install -q --disable-pip-version-check -r requirements.lock 2> >(grep -v "^WARNING: Location" >&2)
  "$VENV/bin/pip" install -q --disable-pip-version-check --no-deps -e . 2> >(grep -v "^WARNING: Location" >&2)
  "$VENV/bin/python" tools/repair_wheels.py
  echo "$venv_stamp" > "$VENV/.stamp-venv"
  rm -f "$VENV/.stamp-colcon"
  echo "bootstrap: .venv ready in $(( $(date +%s) - t0 )) s"
fi

colcon_inputs=$(find needle_interfaces needle_planner needle_driver needle_sim -maxdepth 2 \
  \( -name '*.msg' -o -name '*.srv' -o -name '*.action' -o -name CMakeLists.txt -o -name package.xml \
     -o -name setup.py -o -name setup.cfg \) | sort)
colcon_stamp=$(hash_of $colcon_inputs colcon.meta "$VENV/.stamp-venv")
if [ "$(cat "$VENV/.stamp-colcon" 2>/dev/null)" != "$colcon_stamp" ] || [ ! -x "$VENV/lib/needle_planner/planner" ]; then
  echo "bootstrap: colcon build (needle_interfaces, needle_planner, needle_driver, needle_sim)"
  mkdir -p build
  t0=$(date +%s)
  export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
  export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
  export PATH="$VENV/bin:$PATH"
  "$VENV/bin/colcon" --log-base build/log build --metas colcon.meta \
    --base-paths needle_interfaces needle_planner needle_driver needle_sim \
    --build-base build --install-base "$VENV" --merge-install --symlink-install \
     > build/colcon.log 2>&1 \
    || { tail -40 build/colcon.log; echo "bootstrap: colcon build failed (build/colcon.log)"; exit 1; }
  echo "$colcon_stamp" > "$VENV/.stamp-colcon"
  echo "bootstrap: workspace built in $(( $(date +%s) - t0 )) s"
fi

# colcon's symlink install of an ament_python package leaves an egg-link to
# build/<pkg> that only `. install/setup.sh` would put on sys.path; a .pth
# does it for every process of the venv, so nothing needs sourcing.
site=$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
pth="$site/needle_workspace.pth"
want=$(for p in needle_planner needle_driver needle_sim; do echo "$ROOT/build/$p"; done)
if [ "$(cat "$pth" 2>/dev/null)" != "$want" ]; then echo "$want" > "$pth"; fi
