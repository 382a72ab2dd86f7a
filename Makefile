# The two commands a newcomer runs: `make demo` and `make test`. Both install what is missing first.
VENV      := .venv
PY        := $(VENV)/bin/python
STAMP     := $(VENV)/.siam-installed
APT_PKGS  := libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libusb-1.0-0
BENCH_N   ?= 10
BENCH_OUT ?= bench/main

.PHONY: setup demo test bench clean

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

test: $(STAMP)
	$(VENV)/bin/pytest

bench: $(STAMP)
	$(VENV)/bin/siam bench --split all --per-category $(BENCH_N) --out $(BENCH_OUT)

clean:
	rm -rf runs bench .pytest_cache
