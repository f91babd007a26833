# granxr: the two commands a new user runs are `make demo` and `make test`.
PYTHON ?= python3
PIP ?= $(PYTHON) -m pip

.PHONY: install liggghts demo test test-fast notebooks bench docs lint

# LIGGGHTS from Debian when apt is there and the binary is not.
liggghts:
	@if ! command -v liggghts >/dev/null 2>&1; then \
	  if command -v apt-get >/dev/null 2>&1; then \
	    (apt-get update -qq || true) && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq liggghts; \
	  else echo "LIGGGHTS not found and apt-get unavailable: simulation tests will skip (outside CI)"; fi; \
	fi

install: liggghts
	$(PIP) install -q -e '.[test]'

demo: liggghts
	$(PIP) install -q -e .
	$(PYTHON) -m granxr.demo --out demo-output

test: install
	$(PYTHON) -m pytest -q -p no:cacheprovider
	$(PYTHON) -m pytest -q -p no:cacheprovider --nbmake notebooks

test-fast:
	$(PYTHON) -m pytest -q -x -m "not slow and not liggghts"

bench: install
	$(PYTHON) benchmarks/run_all.py

docs:
	$(PIP) install -q -e '.[docs]'
	$(PYTHON) -m sphinx -W --keep-going -b html docs docs/_build/html

lint:
	$(PYTHON) -m ruff check granxr tests benchmarks
