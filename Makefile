# micrl: two commands for a newcomer, `make demo` and `make test`; both install on first use.
SHELL := /bin/bash
VENV ?= .venv
PY := $(CURDIR)/$(VENV)/bin/python
WS := ros_ws
INSTALL := $(CURDIR)/$(WS)/install
PKGS := drone_sim demo_recorder micrl_planner
SITE := lib/python3.11/site-packages

# What `source install/setup.bash` would set, for tests and for `micrl`.
export AMENT_PREFIX_PATH := $(subst $(eval) ,:,$(foreach p,$(PKGS),$(INSTALL)/$(p))):$(CURDIR)/$(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp
export MPLBACKEND := Agg

SRC := $(shell find $(WS)/src -type f -not -path '*/__pycache__/*' 2>/dev/null)

.PHONY: all venv build demo test test-all lint bench clean

all: build

venv: $(VENV)/.installed
$(VENV)/.installed: requirements.txt
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	touch $@

build: $(WS)/install/.built
$(WS)/install/.built: $(VENV)/.installed $(SRC)
	cd $(WS) && $(CURDIR)/$(VENV)/bin/colcon build --event-handlers console_cohesion- \
	  > $(CURDIR)/$(WS)/colcon-build.log 2>&1 || { tail -40 $(CURDIR)/$(WS)/colcon-build.log; exit 1; }
	printf '%s\n' $(foreach p,$(PKGS),$(CURDIR)/$(WS)/src/$(p)) \
	  > "$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/micrl-src.pth"
	printf '#!%s\nimport sys\n\nfrom micrl_planner.cli import main\n\nif __name__ == "__main__":\n    sys.exit(main())\n' '$(PY)' \
	  > $(VENV)/bin/micrl && chmod +x $(VENV)/bin/micrl
	touch $@

demo: build
	$(VENV)/bin/micrl demo

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/hadolint docker/Dockerfile

test: build lint
	$(VENV)/bin/pytest -q -m 'not expensive' tests

test-all: build lint
	$(VENV)/bin/pytest -q tests

bench: build
	for b in bench/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(WS)/build $(WS)/install $(WS)/log $(WS)/colcon-build.log
