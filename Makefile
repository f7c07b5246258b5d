# Every process that starts rclpy stays on this machine and on a domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= 42

PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin

.PHONY: venv demo test bench reproduce clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: $(BIN)/python setup.py package.xml requirements.txt
	$(BIN)/pip install --upgrade pip
	$(BIN)/pip install -r requirements.txt
	$(BIN)/pip install --no-build-isolation -e '.[test]'
	touch $@

venv: $(VENV)/.installed

demo: venv
	$(BIN)/flexarm demo --out results/demo

test: venv
	$(BIN)/python -m pytest -q test

bench: venv
	$(BIN)/python bench/run_all.py

reproduce: venv
	$(BIN)/flexarm reproduce

clean:
	rm -rf build install log results .pytest_cache
