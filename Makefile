# The two commands of the README: `make demo` (the main job) and `make test`.
# Each does all of its set-up itself (tools/bootstrap.sh: .venv from
# requirements.lock, wheel repairs, colcon build) and skips it when nothing changed.

VENV   := .venv
PY     := $(VENV)/bin/python
NEEDLE := $(VENV)/bin/needle
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export MPLBACKEND := Agg

.PHONY: setup demo test test-unit test-ros bench soak fixtures lock clean

setup:
	@bash tools/bootstrap.sh

demo: setup
	@$(NEEDLE) demo

# The reliability suite (faults, live fuzzing, soak) is `make soak`: see
# docs/reliability.md for what each test proves and its last result.
RELIABILITY := tests/faults tests/fuzz tests/soak

test: setup
	@$(PY) -m pytest -q -rfER --durations=10 tests $(foreach d,$(RELIABILITY),--ignore=$(d))

test-unit: setup
	@$(PY) -m pytest -q tests --ignore=tests/integration $(foreach d,$(RELIABILITY),--ignore=$(d))

bench: setup
	@$(PY) bench/run_all.py

soak: setup
	@$(PY) -m pytest -q -rfER $(RELIABILITY)

fixtures: setup
	@$(PY) tools/make_fixtures.py

lock: setup
	@$(PY) tools/make_lock.py > requirements.lock.new && mv requirements.lock.new requirements.lock

clean:
	rm -rf build $(VENV)
