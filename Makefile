# Smart Pack: set-up, run and test on a fresh Debian/Ubuntu machine with Python 3.11.
#   make run    set up, then start the dashboard on the simulated station (http://127.0.0.1:8080)
#   make test   set up, then run the whole test suite
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup system-deps run test bench lint clean

# pyrealsense2 needs libusb-1.0; the browser tests need Chromium. Installed with apt where missing.
system-deps:
	@bash scripts/system-deps.sh

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found (sudo apt-get install python3.11 python3.11-venv)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	@touch $(STAMP)

setup: system-deps $(STAMP)

run: setup
	$(BIN)/smartpack serve

test: setup
	$(BIN)/python -m pytest

bench: setup
	$(BIN)/smartpack bench measure

lint: setup
	$(BIN)/ruff check smartpack app tests

clean:
	rm -rf $(VENV) .pytest_cache
