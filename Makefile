# herd: set-up from nothing, build, test, run.  Every target is idempotent.
#   make demo   - the main job (sets up whatever is missing first)
#   make test   - every test (sets up whatever is missing first)
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.requirements-installed
ENV := source scripts/env.sh &&
PKG_SOURCES := $(shell find src -name '*.py' -o -name '*.xml' -o -name '*.cfg' -o -name '*.yaml' -o -name '*.pt' -o -name '*.md' | grep -v __pycache__)

.PHONY: setup build test demo bench soak clean

setup: $(STAMP)

$(STAMP): requirements.txt
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade 'pip<27'
	$(VENV)/bin/python -m pip install --quiet -r requirements.txt
	@touch $@

build: install/.built

install/.built: $(STAMP) $(PKG_SOURCES) colcon.meta
	$(ENV) colcon --log-base log build --symlink-install --base-paths src
	@touch $@

test: build
	$(ENV) python -m pytest

# The main job: simulator + the shipped DQN policy node (+ recorder) as separate ROS processes,
# one lockstep episode on filter-1, recorded to MCAP; then the bag's own report and pictures.
DEMO_OUT := out/demo
demo: build
	$(ENV) scripts/ros2run herd_sim bringup --controller state-dqn --scenario filter-1 --seed 0 --episodes 1 \
	    --record $(DEMO_OUT)/run.mcap --out $(DEMO_OUT) --png && \
	  scripts/ros2run herd_sim bag_info $(DEMO_OUT)/run.mcap && \
	  scripts/ros2run herd_sim bag_report $(DEMO_OUT)/run.mcap --png $(DEMO_OUT)/report --json $(DEMO_OUT)/report.json

# The soak (docs/reliability.md, "Soak"): 1,000 lockstep episodes through the ROS processes with
# recording, then realtime 1x and 4x with two CPU burners; reports in out/soak/. Not part of
# `make test` (which runs the 50-episode tests/test_soak.py). EPISODES=200 make soak: shorter.
soak: build
	$(ENV) scripts/soak.sh

bench: build
	$(ENV) for b in bench/bench_*.py; do echo "== $$b"; python $$b || exit 1; done

clean:
	rm -rf build install log
