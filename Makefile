# granxr: the two commands a new user runs are `make demo` and `make test`.
#
# Everything goes into a project-local virtual environment (.venv, reused when present), so
# system Pythons that refuse `pip install` (PEP 668) work, and nothing is installed for the
# whole machine but the Debian packages below.
BASE_PYTHON ?= python3
VENV ?= .venv
PYTHON := $(VENV)/bin/python
PIP := $(PYTHON) -m pip
# pytest's per-test timeout comes from pyproject.toml; this bounds each whole pytest command.
PYTEST := $(PYTHON) -m pytest -q -p no:cacheprovider

# Debian packages: the LIGGGHTS solver (with Open MPI), the udunits2 library the CF checker
# needs, the GL/X libraries OVITO's Python module loads (used to check AMBER exports), and
# SLURM with munge (tests/test_sim_slurm.py starts a one-node cluster).
APT_PACKAGES := liggghts libudunits2-dev libegl1 libgl1 libglx0 libfontconfig1 libfreetype6 \
	libxkbcommon0 libglib2.0-0 libx11-6 libxcb1 slurm-wlm munge

# root runs apt-get itself; anyone else through sudo when it works without a password prompt
# failing (sudo -n); otherwise the exact command is printed and the make goes on.
SUDO := $(shell if [ "$$(id -u)" = 0 ]; then echo; elif command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then echo "sudo -n"; else echo NONE; fi)

.PHONY: system-deps liggghts venv install install-demo demo test test-fast notebooks bench docs lint clean-venv

# Installs only what is missing, and only where apt is there (elsewhere the tests that need
# LIGGGHTS skip, unless CI is set). Without recommended packages: Debian's liggghts recommends
# ParaView, about 220 more packages (Qt, GDAL, FFmpeg, a second Python stack) that nothing here
# uses.
define apt_install
	@if command -v apt-get >/dev/null 2>&1 && command -v dpkg >/dev/null 2>&1; then \
	  missing=""; for p in $(1); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  if [ -n "$$missing" ]; then \
	    if [ "$(SUDO)" = NONE ]; then \
	      echo "granxr: cannot install system packages (not root, no password-less sudo). Run:"; \
	      echo "  sudo apt-get update && sudo apt-get install -y --no-install-recommends$$missing"; \
	      echo "granxr: going on without them (tests that need them skip outside CI)"; \
	    else \
	      echo "installing:$$missing"; \
	      ($(SUDO) apt-get update -qq || true) && \
	      DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing \
	        || echo "granxr: apt-get could not install$$missing; going on without them"; \
	    fi; \
	  fi; \
	elif ! command -v liggghts >/dev/null 2>&1; then \
	  echo "granxr: LIGGGHTS not found and apt-get unavailable: simulation tests skip (outside CI)"; \
	fi
endef

system-deps:
	$(call apt_install,$(APT_PACKAGES))

liggghts:
	$(call apt_install,liggghts)

# The environment itself. Debian's python3 without the venv module gets python3-venv first.
$(PYTHON):
	@$(BASE_PYTHON) -m venv --help >/dev/null 2>&1 || { $(MAKE) --no-print-directory _python-venv; }
	$(BASE_PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip

.PHONY: _python-venv
_python-venv:
	$(call apt_install,python3-venv)

venv: $(PYTHON)

# Reinstalled when pyproject.toml, setup.py or the C sources change (the stamp is older than
# one of them): the editable install compiles granxr/io/dump/_rows.c and
# granxr/analysis/_pairs.c in place (without a C compiler it goes on, and dumps are parsed by
# the plain Python parser, pairs searched by the numpy kernel).
BUILD_INPUTS := pyproject.toml setup.py granxr/io/dump/_rows.c granxr/analysis/_pairs.c
$(VENV)/.installed-test: $(BUILD_INPUTS) | $(PYTHON)
	$(PIP) install -q -e '.[test,docs]'
	@touch $@

$(VENV)/.installed-demo: $(BUILD_INPUTS) | $(PYTHON)
	$(PIP) install -q -e .
	@touch $@

install: system-deps $(VENV)/.installed-test
	$(PYTHON) -m granxr.cli compile-kernels

install-demo: liggghts $(VENV)/.installed-demo

demo: install-demo
	$(PYTHON) -m granxr.cli demo --out demo-output

# Lint, the suite (20 slowest printed), the docstring examples, every notebook (nbmake),
# then the docs (-W).
test: install
	$(PYTHON) -m ruff check granxr tests benchmarks
	$(PYTHON) -m ruff format --check granxr tests benchmarks
	$(PYTEST) --durations=20
	$(PYTEST) --doctest-modules granxr
	$(PYTEST) --nbmake notebooks
	$(PYTHON) -m sphinx -W --keep-going -q -b html docs docs/_build/html

test-fast: install
	$(PYTEST) -x -m "not slow and not liggghts"

notebooks: install
	$(PYTEST) --nbmake notebooks

bench: install
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PYTHON) $$b || exit 1; done

docs: install
	$(PYTHON) -m sphinx -W --keep-going -b html docs docs/_build/html

lint: install
	$(PYTHON) -m ruff check granxr tests benchmarks
	$(PYTHON) -m ruff format --check granxr tests benchmarks

clean-venv:
	rm -rf $(VENV)
