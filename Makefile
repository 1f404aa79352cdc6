# gait_support: make setup | test | demo | bench
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
ROSENV := scripts/ros_env.sh

.PHONY: setup test demo bench clean

setup:
	bash scripts/setup.sh

test: setup
	$(ROSENV) $(PY) -m pytest -q tests

demo: setup
	$(ROSENV) $(VENV)/bin/gait-support demo --output out/demo

bench: setup
	$(ROSENV) $(PY) benchmarks/run.py

clean:
	rm -rf build out .pytest_cache
