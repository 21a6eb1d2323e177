# The two commands of the README: `make demo` and `make test`. Each sets itself up.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

BROWSER = $(shell command -v chromium || command -v chromium-browser)
DRIVER  = $(shell command -v chromedriver)

.PHONY: demo test lint install clean bench browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	# The CPU build first: an open torch requirement would otherwise pull a CUDA build.
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev,tensorboard,fast,station,opcua,ray,peers]'
	# BenchMARL without its dependencies: the peers extra has the ones it uses (pyproject.toml)
	$(BIN)/python -m pip install --quiet --no-deps benchmarl==1.5.2
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/hrcd demo

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/ruff format --check src tests benchmarks
	$(BIN)/mypy
	$(BIN)/lint-imports

# The report and station tests open pages in a real headless Chromium (Debian's package),
# the station's through Selenium and chromedriver (Debian's chromium-driver).
browser:
ifeq ($(and $(BROWSER),$(DRIVER)),)
	@if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
		echo "installing Debian's chromium and chromium-driver for the browser tests"; \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null; \
	else \
		echo "make test needs Chromium: sudo apt-get install chromium chromium-driver"; exit 1; \
	fi
endif

test: lint browser
	# the slowest tests are listed in every run: the suite must stay under 10 minutes on 2 cores
	$(BIN)/python -m pytest -n 2 --dist loadgroup --durations=25 tests

bench: $(STAMP)
	$(BIN)/python benchmarks/solver.py

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
