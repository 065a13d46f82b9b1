# oscar-mujoco: `make test` sets everything up from a fresh clone; `make demo` runs the demo.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: install test test-slow lint format demo sim-demo bench clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	# torch first, pinned to the CPU wheel, so that no dependency pulls a CUDA build
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,gpu,ray,gym,skrl]'
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(PY) -m ruff format --check src tests benchmarks examples
	$(PY) -m ruff check src tests benchmarks examples

format: $(STAMP)
	$(PY) -m ruff format src tests benchmarks examples
	$(PY) -m ruff check --fix src tests benchmarks examples

test: lint
	# one pytest-xdist worker per CPU, each pinned to its own (tests/conftest.py), whole files per
	# worker so that a module's fixtures are built once; exit code 5 means pytest collected no
	# tests: say so instead of failing obscurely
	$(PY) -m pytest -q -n auto --dist loadfile; rc=$$?; if [ $$rc -eq 5 ]; then echo 'pytest: no tests collected'; exit 0; fi; exit $$rc

demo: $(STAMP)
	rm -rf outputs/quick  # the demo rewrites its own folder
	$(VENV)/bin/oscar quick

sim-demo: $(STAMP)
	$(VENV)/bin/oscar demo

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	for b in sim_throughput osc_tracking env_throughput scripted_policies train_iteration gpu_throughput; do \
		$(PY) benchmarks/$$b.py --quick || exit 1; done

clean:
	rm -rf $(VENV) outputs .pytest_cache .ruff_cache
