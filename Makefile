# alice-gym: two commands do all the set-up on a fresh machine.
#   make demo   reproduce the report's experiments into out/
#   make test   lint, type-check and run the default test suite
PYTHON      ?= python3
VENV        ?= .venv
CONSTRAINTS ?= constraints/cpu.txt
EXTRAS      ?= rl,ray,datasets,dev
PY          := $(VENV)/bin/python
STAMP       := $(VENV)/.installed-$(EXTRAS)
PYTEST_ARGS ?=
# the default run spreads test files over both cores (pytest-xdist); PYTEST_WORKERS=0 runs in one process
PYTEST_WORKERS ?= 2
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

CONSTRAINT_FLAG := $(if $(CONSTRAINTS),-c $(CONSTRAINTS),)

.PHONY: install demo test lint typecheck bench clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip >/dev/null

$(STAMP): $(PY) pyproject.toml $(CONSTRAINTS)
	$(PY) -m pip install $(CONSTRAINT_FLAG) -e ".[$(EXTRAS)]"
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(PY) demos/reproduce_report.py --out out

lint: $(STAMP)
	$(PY) -m ruff check alice_gym agents tests demos benchmarks

typecheck: $(STAMP)
	$(PY) -m mypy

test: lint typecheck
	$(PY) -m pytest -n $(PYTEST_WORKERS) --dist loadfile $(PYTEST_ARGS)

bench: $(STAMP)
	$(PY) benchmarks/core.py

clean:
	rm -rf out build dist *.egg-info .pytest_cache .mypy_cache .ruff_cache
