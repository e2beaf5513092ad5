# The README's two commands: `make demo` and `make test`. Each sets up .venv itself.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv build validate test test-core test-blender demo bench clean

venv: $(STAMP)

$(STAMP): deps/requirements-dev.txt deps/wheels.txt deps/engine.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "bpy 5.0.1 needs Python 3.11, found " + sys.version' 
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r deps/requirements-dev.txt -r deps/wheels.txt -r deps/engine.txt
	touch $(STAMP)

build: venv
	$(PY) tools/build.py build

validate: build
	$(PY) tools/build.py validate

test: build
	$(PY) -m pytest tests -q

test-core: venv
	$(PY) -m pytest tests/core -q

test-blender: build
	$(PY) -m pytest tests/blender -q

demo: build
	$(PY) tools/demo.py

bench: build
	$(PY) -m pip install --quiet --disable-pip-version-check -r deps/bench.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -r deps/bench-vtk.txt
	$(PY) -m bench

clean:
	rm -rf dist out wheels
