# Set-up on a fresh machine is `make demo` or `make test`: both create the venv on first use.
# The venv lives in a per-user cache keyed by requirements.txt, so fresh clones reuse it.
PYTHON  ?= python3.11
REQ_HASH := $(shell sha1sum requirements.txt | cut -c1-12)
VENV    ?= $(HOME)/.cache/keypose/venv-$(REQ_HASH)
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
SCENE   ?= out/demo-scene

.PHONY: venv browser test test-real test-engine test-blender-versions demo bench bench-scale scene extension dask clean prior test-prior

venv: $(STAMP)

$(STAMP):  # keyed by the hash of requirements.txt, so no mtime dependency
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	ln -sfn $(VENV) .venv
	touch $(STAMP)

# The report test looks at report.html in a real headless browser (Debian's chromium).
browser:
	@command -v chromium >/dev/null 2>&1 || { apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; }

test: $(STAMP) browser
	ln -sfn $(VENV) .venv
	$(PY) -m pytest -q tests

test-real: $(STAMP)
	KEYPOSE_REAL=1 $(PY) -m pytest -q tests/addon/test_real_footage.py

test-engine: $(STAMP)
	$(PY) -m pytest -q tests/engine

# The Blender version matrix (4.2 LTS, 4.4, 4.5 LTS, 5.0): a venv per bpy wheel in
# ~/.cache/keypose/ (built once, under nice), the range's zip installed and enabled, the
# workflow and export round-trip tests on each. Too long for CI (BENCHMARKS.md): run it
# before each release.
test-blender-versions: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m tests.versions.matrix

demo: $(STAMP)
	$(PY) -m addon.demo --out out/demo

scene: $(STAMP)
	$(PY) -m scenes.build --bvh scenes/motion/cmu_002_07.bvh --out $(SCENE) --frames 0:300

# The pose prior (engine/data/pose_prior.npz, committed) from ../shared/data/prior; single-threaded
# BLAS so that a rebuild gives the same bytes.
prior: $(STAMP)
	OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PY) -m engine.prior.build

# Rebuilds the prior from ../shared/data/prior and checks it is byte for byte the committed one.
test-prior: $(STAMP)
	$(PY) -m pytest -q -m slow tests/engine/test_prior.py

bench: $(STAMP)
	$(PY) -m bench.run

extension: $(STAMP)
	$(PY) -m addon.build_extension

# Optional: Dask for many videos (runner/many.py); never part of the Blender extension.
dask: $(STAMP)
	$(PY) -m pip install -q -r requirements-dask.txt

clean:
	rm -rf out build dist .pytest_cache

# The whole method at N = 300, 1800 and 5400 frames (the long sequence cut or looped): wall and CPU
# per stage, peak memory, disk (issue 17 item 7; BENCHMARKS.md "Scale"). Many minutes: not in `make bench`.
# `make bench-scale SCALE_FRAMES=18000` for the ten-minute video (bench/loop_scene.py builds it).
SCALE_FRAMES ?= 300,1800,5400
bench-scale: $(STAMP)
	$(PY) -m bench.scale --frames $(SCALE_FRAMES)
