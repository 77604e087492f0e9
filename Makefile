# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DEMO_OUT := fgslam-out/demo
# The extras the venv gets: the demo's figures and recording (viz), sweeps (dask), the compiled
# front-end kernels (jit), the tests (dev).
# The Sionna RT bridge is left out by default (its LLVM system need): EXTRAS=viz,dask,import,jit,sionna,dev.
EXTRAS ?= viz,dask,import,jit,dev

.PHONY: demo test lint format bench system-deps venv clean sionna

# open3d (the viz extra) needs Debian's libusb-1.0-0 at import time; install it when we are root,
# else say how.
system-deps:
	@if ! (dpkg -s libusb-1.0-0 >/dev/null 2>&1 || /sbin/ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'); then \
	  if [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	    echo "installing Debian's libusb-1.0-0 (needed by open3d)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	  else \
	    echo "open3d needs the system library libusb-1.0: run 'sudo apt-get install libusb-1.0-0' and retry"; \
	    exit 1; \
	  fi; \
	fi
	@$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "fgslam needs Python >= 3.11; set PYTHON=python3.11 (or newer)")'

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --disable-pip-version-check -e '.[$(EXTRAS)]'
	@touch $(STAMP)

venv: system-deps $(STAMP)

demo: venv
	$(BIN)/fgslam run --out $(DEMO_OUT) --save $(DEMO_OUT)/run.rrd

test: venv
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -n 2

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: venv
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: venv
	cd tools && ../$(BIN)/python bench_sim.py
	cd tools && ../$(BIN)/python bench_backend.py
	cd tools && ../$(BIN)/python bench_backend.py --dims 2 --extra-anchors-2d 2
	cd tools && ../$(BIN)/python bench_accuracy.py --runs 100
	cd tools && ../$(BIN)/python bench_accuracy.py --runs 30 --scenario indoor-3d
	cd tools && ../$(BIN)/python bench_rerun.py
	cd tools && ../$(BIN)/python bench_frontend.py

# Sionna RT (fgslam[sionna]) runs on Dr.Jit's LLVM backend: it needs LLVM >= 16 (Debian's libllvm19).
sionna: venv
	@if ! ls /usr/lib/*/libLLVM-19.so >/dev/null 2>&1 && [ "$$(id -u)" = "0" ] && command -v apt-get >/dev/null; then \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null; \
	elif ! ls /usr/lib/*/libLLVM-19.so >/dev/null 2>&1; then \
	  echo "Sionna RT needs LLVM >= 16: on Debian run 'sudo apt-get install libllvm19'"; \
	fi
	$(BIN)/pip install -q --disable-pip-version-check -e '.[$(EXTRAS),sionna]'
	@echo "fgslam finds Debian's libLLVM-19.so itself; elsewhere set DRJIT_LIBLLVM_PATH=$$(ls /usr/lib/*/libLLVM-19.so 2>/dev/null || echo /path/to/libLLVM.so)"

clean:
	rm -rf $(VENV) fgslam-out .pytest_cache .ruff_cache *.egg-info
