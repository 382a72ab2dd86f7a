# The two commands a newcomer runs: `make demo` and `make test`. Both install what is missing first.
VENV      := .venv
PY        := $(VENV)/bin/python
STAMP     := $(VENV)/.siam-installed
APT_PKGS  := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libusb-1.0-0
BENCH_N   ?= 10
BENCH_OUT ?= bench/main
# Unit tests on tiny fixtures and analytic scenes: no simulated interaction, no model run.
FAST_TESTS := tests/test_architecture.py tests/test_types.py tests/test_metrics.py tests/test_kinematics.py tests/test_capture.py \
              tests/test_capture_fuzz.py tests/test_urdf_io.py tests/test_reconstruct.py tests/test_objects.py

.PHONY: setup demo test test-fast lint bench clean

setup: $(STAMP)

# The venv is stale when the pinned dependencies change.
$(STAMP): pyproject.toml
	@./scripts/install_system_packages.sh $(APT_PKGS)
	@test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/siam demo --out runs/demo

# The architecture rules (layers, function size) and the whole suite.
test: lint
	$(VENV)/bin/pytest

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests
	$(VENV)/bin/lint-imports

# The edit loop: the rules and the tests that simulate nothing (under a minute).
test-fast: lint
	$(VENV)/bin/pytest $(FAST_TESTS)

bench: $(STAMP)
	$(VENV)/bin/siam bench --split all --per-category $(BENCH_N) --out $(BENCH_OUT)

clean:
	rm -rf runs bench .pytest_cache
