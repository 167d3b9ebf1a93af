# The two commands of the README: `make serve` and `make test`. Both create .venv and install
# what they need on first use (and again when pyproject.toml changes).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# `make test` runs in two parts. First the tests that only compute, on TEST_WORKERS pytest-xdist
# workers (one per core; a test file stays on one worker, so a module's fixture runs once;
# TEST_WORKERS=0: in this process). Then, without the learning runs beside them (on CI's 2
# cores Chromium missed its timeouts there and the SSC-32 double its replies), the browser tests
# and the tests that answer within timeouts, on ALONE_WORKERS workers: the browser tests one at a
# time on one, the real-time tests on the other (tests/conftest.py groups them; 0: one after the
# other in this process). Last, alone, the e-stop's latencies: beside a Chromium and a learning
# service, a hold measured 0.58 s against its 0.15 s bound.
TEST_WORKERS ?= auto
ALONE_WORKERS ?= 2
ALONE := browser or realtime or latency

# Small Cholesky solves get a hundred times slower with oversubscribed BLAS threads.
export OPENBLAS_NUM_THREADS := 1
export MUJOCO_GL := egl

.PHONY: serve test test-fast bench lint clean system-deps test-deps constraints

# System libraries the project needs beyond Python packages: EGL/Mesa for MuJoCo's offscreen
# rendering (osmesa as the fallback). Installed with apt-get where they are missing.
SYSTEM_LIBS := libEGL.so.1 libGL.so.1 libOSMesa.so
APT_PACKAGES := libegl1 libgl1 libgl1-mesa-dri libosmesa6
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo -n)

system-deps:
	@missing=""; for lib in $(SYSTEM_LIBS); do \
	  ldconfig -p | grep -q "$$lib" || missing="$$missing $$lib"; done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system libraries for$$missing"; \
	  if command -v apt-get >/dev/null; then \
	    $(SUDO) apt-get update -qq && \
	    DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $(APT_PACKAGES); \
	  else echo "no apt-get: install EGL/Mesa (or OSMesa) libraries by hand" >&2; exit 1; fi; \
	fi

# The browser tests drive Debian's Chromium through Playwright (no browser download).
test-deps:
	@command -v chromium >/dev/null || { echo "installing Debian's chromium for the browser tests"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium; }

$(STAMP): pyproject.toml constraints.txt | system-deps
	$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "pilco-lab needs Python >= 3.11"'
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[dev]'
	touch $@

# Pin the newest versions pyproject.toml's ranges allow: install them into a scratch venv and
# write what it holds into constraints.txt (then `make test`, and commit both).
LOCK_VENV := .venv-constraints
constraints:
	rm -rf $(LOCK_VENV) && $(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install --quiet --upgrade pip
	$(LOCK_VENV)/bin/python -m pip install --quiet -e '.[dev]'
	{ sed -n '/^#/p' constraints.txt; $(LOCK_VENV)/bin/python -m pip freeze --exclude-editable; } \
	  > constraints.txt.new && mv constraints.txt.new constraints.txt
	rm -rf $(LOCK_VENV)

serve: $(STAMP)
	$(BIN)/pilco-lab serve

test: $(STAMP) test-deps
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m "not ($(ALONE))"
	$(BIN)/python -m pytest -n $(ALONE_WORKERS) --dist loadgroup -m "($(ALONE)) and not latency"
	$(BIN)/python -m pytest -m latency

# Everything but the slow and the browser tests (CI runs everything).
test-fast: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m "not slow and not ($(ALONE))"

bench: $(STAMP)
	taskset -c 0 $(BIN)/pilco-lab bench learner

lint: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
