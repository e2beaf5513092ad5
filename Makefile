# The README's two commands: `make demo` and `make test`. Each sets up .venv itself.
# .venv runs the newest Blender as a module (bpy 5.3.1, Python 3.13); tools/find_python.sh finds the interpreter
# (a pyenv shim named python3.13 fails unless that version is selected, so candidates are run, not trusted).
PYTHON ?= $(shell tools/find_python.sh 3.13)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
PIP_QUIET := --quiet --disable-pip-version-check

.PHONY: venv build validate repo lint test test-core test-blender test-matrix test-binary fuzz fuzz-short demo bench bench-large clean

venv: $(STAMP)

$(STAMP): deps/requirements-dev.txt deps/wheels.txt deps/engine.txt deps/farm.txt deps/fuzz.txt
	@test -n "$(PYTHON)" || { echo "Python 3.13 is needed (bpy 5.3.1 is built for it only)"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install $(PIP_QUIET) -r deps/requirements-dev.txt -r deps/wheels.txt -r deps/engine.txt -r deps/farm.txt -r deps/fuzz.txt
	touch $(STAMP)

build: venv
	$(PY) tools/build.py build

validate: build
	$(PY) tools/build.py validate

# A static extension repository of the built zips (dist/repo: the zips, index.json, index.html): serve it, or add
# its file:// URL in Blender's Preferences › Get Extensions; newer versions then arrive as updates.
repo: build
	$(PY) tools/build.py repo

# ruff's linter and formatter (ruff.toml); `ruff format .` rewrites what --check finds.
lint: venv
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

test: build
	$(PY) -m pytest tests/core tests/blender -q

test-core: venv
	$(PY) -m pytest tests/core -q

test-blender: build
	$(PY) -m pytest tests/blender -q

# The smoke suite (tests/matrix) on every Blender of deps/matrix.txt, each in .venv-<version> with that
# release's numpy; images compared against the newest; table in out/matrix/matrix.md.
MATRIX_ARGS ?=
test-matrix: build
	$(PY) tools/matrix.py run $(MATRIX_ARGS)

# Debian 13's real Blender 4.3.2 binary in a debootstrap root (cached outside the repository), a real window
# under Xvfb: install, every sample spec through `blender -b --command voxel_optics render`, the UI walk.
test-binary: build
	$(PY) -m pytest tests/binary -q

# Coverage-guided fuzzing (tools/fuzz.py): every reader, the spec loader and the TF importers, 100 000 inputs
# each (at most 10 minutes each); out/fuzz/report.json. fuzz-short is CI's pass: a few seconds per target.
fuzz: venv
	$(PY) tools/fuzz.py --strict --runs 100000 --seconds 600

fuzz-short: venv
	$(PY) tools/fuzz.py --strict --seconds 6

demo: build
	$(PY) tools/demo.py

bench: build
	$(PY) -m pip install $(PIP_QUIET) -r deps/bench.txt
	$(PY) -m pip install $(PIP_QUIET) --no-deps -r deps/bench-vtk.txt
	$(PY) -m bench

# Opt-in: an OME-Zarr larger than this machine's memory (33.6 GiB raw; ~ 10 GiB on disk, made and deleted by the
# bench; bench/cases/large_zarr.py), rendered with its peak memory measured.
bench-large: build
	$(PY) -m bench --only large_zarr

clean:
	rm -rf dist out wheels
