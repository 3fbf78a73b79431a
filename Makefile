# Smart Pack: set-up, run and test on a fresh Debian/Ubuntu machine with Python 3.11, 3.12 or 3.13.
#   make run    set up, then start the dashboard on the simulated station (http://127.0.0.1:8080)
#   make test   set up, then run the whole test suite
#   make check  set up, then run the fast lane: the tests that need no browser, subprocess or rendering
# PYTHON is the newest python3.13, python3.12 or python3.11 that runs (a pyenv shim of a version that is
# not selected is on PATH but fails); `make PYTHON=/path/to/python3.x` chooses another.
SUPPORTED := 3.13 3.12 3.11
ifndef PYTHON
PYTHON := $(firstword $(foreach v,$(SUPPORTED),$(shell python$(v) -c 'import sys; sys.exit("%d.%d" % sys.version_info[:2] != "$(v)")' >/dev/null 2>&1 && echo python$(v))))
endif
NEED_PYTHON = @test -n "$(PYTHON)" && $(PYTHON) -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))' 2>/dev/null || { \
  echo "error: no Python 3.11-3.13 found$(if $(PYTHON), (PYTHON=$(PYTHON))): sudo apt-get install python3 python3-venv (Debian 13, Ubuntu 24.04) or python3.11 python3.11-venv, or make PYTHON=/path/to/python3.x"; exit 1; }
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
FAST   := not browser and not subprocess and not rendering and not slow

.PHONY: setup system-deps run test check bench lint clean

# pyrealsense2 needs libusb-1.0, Debian's Pythons need their -venv package, the browser tests need
# Chromium. Installed with apt where missing.
system-deps:
	$(NEED_PYTHON)
	@PYTHON=$(PYTHON) bash scripts/system-deps.sh

$(STAMP): pyproject.toml
	$(NEED_PYTHON)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	@touch $(STAMP)

setup: system-deps $(STAMP)

run: setup
	$(BIN)/smartpack serve

test: setup
	$(BIN)/python -m pytest

check: setup
	$(BIN)/python -m pytest -q -m "$(FAST)"

bench: setup
	$(BIN)/smartpack bench measure

lint: setup
	$(BIN)/ruff check smartpack app tests benchmarks scripts

clean:
	rm -rf $(VENV) .pytest_cache
