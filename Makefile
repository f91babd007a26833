# granxr: the two commands a new user runs are `make demo` and `make test`.
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip

# Debian packages: the LIGGGHTS solver (with Open MPI), the udunits2 library the CF checker
# needs, and the GL/X libraries OVITO's Python module loads (used to check AMBER exports).
APT_PACKAGES := liggghts libudunits2-dev libegl1 libgl1 libglx0 libfontconfig1 libfreetype6 \
	libxkbcommon0 libglib2.0-0 libx11-6 libxcb1

.PHONY: system-deps liggghts install demo test test-fast notebooks bench docs lint

# Installs only what is missing, and only where apt is there (elsewhere the tests that need
# LIGGGHTS skip, unless CI is set).
system-deps:
	@if command -v apt-get >/dev/null 2>&1 && command -v dpkg >/dev/null 2>&1; then \
	  missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	  if [ -n "$$missing" ]; then \
	    echo "installing:$$missing"; \
	    (apt-get update -qq || true) && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  fi; \
	elif ! command -v liggghts >/dev/null 2>&1; then \
	  echo "LIGGGHTS not found and apt-get unavailable: simulation tests will skip (outside CI)"; \
	fi

liggghts:
	@if ! command -v liggghts >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then \
	  (apt-get update -qq || true) && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts; \
	fi

install: system-deps
	$(PIP) install -q -e '.[test,docs]'

demo: liggghts
	$(PIP) install -q -e .
	$(PYTHON) -m granxr.cli demo --out demo-output

# The suite, the docstring examples, every notebook (nbmake), lint, then the docs (-W).
test: install
	$(PYTHON) -m pytest -q -p no:cacheprovider
	$(PYTHON) -m pytest -q -p no:cacheprovider --doctest-modules granxr
	$(PYTHON) -m pytest -q -p no:cacheprovider --nbmake notebooks
	$(PYTHON) -m sphinx -W --keep-going -q -b html docs docs/_build/html

test-fast:
	$(PYTHON) -m pytest -q -x -m "not slow and not liggghts"

notebooks:
	$(PYTHON) -m pytest -q -p no:cacheprovider --nbmake notebooks

bench: install
	@for b in benchmarks/bench_*.py; do echo "== $$b"; $(PYTHON) $$b || exit 1; done

docs:
	$(PIP) install -q -e '.[docs]'
	$(PYTHON) -m sphinx -W --keep-going -b html docs docs/_build/html

lint:
	$(PYTHON) -m ruff check granxr tests benchmarks
