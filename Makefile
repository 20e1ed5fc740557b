# micrl: two commands for a newcomer, `make demo` and `make test`; both install on first use.
SHELL := /bin/bash
VENV ?= .venv
PY := $(CURDIR)/$(VENV)/bin/python
WS := ros_ws
INSTALL := $(CURDIR)/$(WS)/install
PKGS := drone_sim demo_recorder micrl_planner
# The interpreter that creates the venv (PYTHON; once $(VENV) exists, its own python) picks the
# lock: docs/install.md. `make demo PYTHON=python3.12` on a machine with several.
PYTHON ?= python3
ifneq ($(origin PYTHON_VERSION),command line)
PYTHON_VERSION := $(shell $(if $(wildcard $(PY)),$(PY),$(PYTHON)) -c \
  'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)
endif
LOCK_3.11 := requirements.lock
LOCK_3.12 := requirements-py312.lock
LOCK := $(LOCK_$(PYTHON_VERSION))
SITE := lib/python$(PYTHON_VERSION)/site-packages
NO_LOCK = $(if $(wildcard $(PY)),$(VENV)/bin/python,$(PYTHON)) $(if $(PYTHON_VERSION),is Python $(PYTHON_VERSION),did not run): \
  micrl installs on 3.11 ($(LOCK_3.11)) or 3.12 ($(LOCK_3.12)): \
  $(if $(wildcard $(PY)),remove $(VENV) and )set PYTHON=python3.12 or python3.11

# What `source install/setup.bash` would set, for tests and for `micrl`.
export AMENT_PREFIX_PATH := $(subst $(eval) ,:,$(foreach p,$(PKGS),$(INSTALL)/$(p))):$(CURDIR)/$(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export MPLBACKEND := Agg

SRC := $(shell find $(WS)/src -type f -not -path '*/__pycache__/*' 2>/dev/null)

.PHONY: all venv lock build demo test test-all test-sitl lint bench clean

all: build

# The lock pins every package with its hashes (pip's hash-checking mode).
venv: $(VENV)/.installed
$(VENV)/.installed: $(LOCK)
	$(if $(LOCK),,$(error $(NO_LOCK)))
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q --require-hashes -r $(LOCK)
	touch $@

# Re-resolve requirements.txt into both locks for Linux x86_64 (after editing requirements.txt;
# `make lock LOCK_ARGS=--upgrade` moves to newer releases): the 3.11 lock first, then the 3.12
# one from the 3.11 pins (seeded without hashes, so that each wheel's own hashes are taken).
# TORCH_WHEELS: where torch's CPU builds are found (folders work too; several, space-separated);
# UV: the uv binary (the venv's own, pinned in the lock, or any other). Refuses a lock with a
# CUDA torch (nvidia-* packages, or no +cpu torch), then checks each pin has a wheel for its
# Python (tools/check_lock.py).
TORCH_WHEELS ?= https://download.pytorch.org/whl/cpu/torch/
UV ?= $(VENV)/bin/uv
LOCK_PLATFORM := x86_64-manylinux_2_28
LOCK_ARGS ?=
LOCK_COMPILE = $(UV) pip compile requirements.txt --generate-hashes \
  --python-platform $(LOCK_PLATFORM) $(addprefix --find-links ,$(TORCH_WHEELS)) --quiet
# Pins that pip installs from their locked sdist: empy (pure Python; no wheel for any Python)
# and, on 3.12, pybullet 3.2.7 (wheels up to cp311 only: pip compiles it, with g++).
SDIST_3.11 := empy
SDIST_3.12 := empy pybullet
CHECK_LOCK = $(PY) tools/check_lock.py $(LOCK_$(1)) --python $(1) \
  $(addprefix --find-links ,$(TORCH_WHEELS)) $(addprefix --sdist ,$(SDIST_$(1))) | tail -2
lock:
	$(LOCK_COMPILE) -o $(LOCK_3.11) --python-version 3.11 $(LOCK_ARGS)
	[ ! -e $(LOCK_3.12) ] || mv $(LOCK_3.12) $(LOCK_3.12).prev
	grep -E '^[a-z0-9]' $(LOCK_3.11) | cut -d' ' -f1 > $(LOCK_3.12)
	$(LOCK_COMPILE) -o $(LOCK_3.12) --python-version 3.12 \
	  || { [ ! -e $(LOCK_3.12).prev ] || mv $(LOCK_3.12).prev $(LOCK_3.12); exit 1; }
	rm -f $(LOCK_3.12).prev
	for f in $(LOCK_3.11) $(LOCK_3.12); do \
	  ! grep -q '^nvidia-' $$f && grep -q '^torch==[^ ]*+cpu ' $$f \
	  || { echo "$$f: a CUDA torch (nvidia-*, or no +cpu torch for its Python in TORCH_WHEELS)"; exit 1; }; \
	done
	set -o pipefail; $(call CHECK_LOCK,3.11)
	set -o pipefail; $(call CHECK_LOCK,3.12)

# Message packages the ROS wheels do not ship, built from interfaces/ into the venv beside
# the wheels' own messages: tf2_msgs (the sim's /tf), px4_msgs (PX4's uXRCE-DDS topics) and
# nav2_msgs (the ComputePathToPose action). Each is skipped where a ROS install already
# provides it (IFACE_CHECK: the module that shows it; the Docker image's tf2_msgs, nav2_msgs).
IFACES := tf2_msgs px4_msgs nav2_msgs
IFACE_CHECK_tf2_msgs := tf2_msgs.msg
IFACE_CHECK_px4_msgs := px4_msgs.msg
IFACE_CHECK_nav2_msgs := nav2_msgs.action
IFACE_BUILD := $(CURDIR)/build-interfaces
.SECONDEXPANSION:
$(VENV)/.%_msgs: $(VENV)/.installed $$(wildcard interfaces/$$*_msgs/* interfaces/$$*_msgs/*/*)
	if [ ! -e $@ ] && $(PY) -c 'import $(IFACE_CHECK_$*_msgs)' 2>/dev/null; then \
	  echo '$*_msgs: provided by this ROS install'; \
	else \
	  b=$(IFACE_BUILD)/$*_msgs; rm -rf $$b && mkdir -p $$b && { cmake -S interfaces/$*_msgs -B $$b \
	    -DBUILD_TESTING=OFF -DCMAKE_INSTALL_PREFIX=$(CURDIR)/$(VENV) \
	    -DCMAKE_PREFIX_PATH=$(CURDIR)/$(VENV) -DPython3_EXECUTABLE=$(PY) \
	    && cmake --build $$b -j2 && cmake --install $$b; } > $$b.log 2>&1 \
	  || { tail -40 $$b.log; exit 1; }; \
	fi
	touch $@

build: $(WS)/install/.built
$(WS)/install/.built: $(VENV)/.installed $(addprefix $(VENV)/.,$(IFACES)) $(SRC)
	cd $(WS) && $(CURDIR)/$(VENV)/bin/colcon build --event-handlers console_cohesion- \
	  > $(CURDIR)/$(WS)/colcon-build.log 2>&1 || { tail -40 $(CURDIR)/$(WS)/colcon-build.log; exit 1; }
	printf '%s\n' $(foreach p,$(PKGS),$(CURDIR)/$(WS)/src/$(p)) \
	  > "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/micrl-src.pth"
	printf '#!%s\nimport sys\n\nfrom micrl_planner.cli.micrl import main\n\nif __name__ == "__main__":\n    sys.exit(main())\n' '$(PY)' \
	  > $(VENV)/bin/micrl && chmod +x $(VENV)/bin/micrl
	touch $@

demo: build
	$(VENV)/bin/micrl demo

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/hadolint docker/Dockerfile

# TEST_WORKERS: pytest-xdist processes for `make test`, each with a file at a time (a module's
# fixtures are made once) and its own DDS domain (tests/conftest.py); 1 runs it in one process.
TEST_WORKERS ?= 2
test: build lint
	$(VENV)/bin/pytest -q --durations=20 -m 'not expensive' \
	  $(if $(filter-out 1,$(TEST_WORKERS)),-n $(TEST_WORKERS) --dist loadfile) tests

test-all: build lint
	$(VENV)/bin/pytest -q tests

# Against ArduPilot's ArduCopter SITL (tests/test_sitl.py skips, saying why, without a build).
test-sitl: build
	$(VENV)/bin/pytest -q tests/test_sitl.py

# The systems benches of docs/reproducing.md §15 that need no dataset, each with its defaults
# (the others take a dataset, results or a cache: their commands are in docs/reproducing.md).
BENCH := sim_throughput recorder solver adapt_process adapt_latency cli_help scaling
bench: build
	for b in $(BENCH); do $(PY) bench/$$b.py || exit 1; done

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log $(WS)/colcon-build.log build-interfaces
