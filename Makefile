# narutojax: the two commands are `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
STAMP_CLUSTER := $(VENV)/.installed-cluster
STAMP_VIEWER := $(VENV)/.installed-viewer
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
SCENE ?= office0
TRIALS ?= 1
STEPS ?=
OUT ?= runs

.PHONY: install test test-fast test-integration test-browser lint bench clean demo replica mp3d results notebooks gpu-wheels gpu-check

$(STAMP): pyproject.toml setup.py narutojax/mapping/hashgrid_cpu.cc narutojax/host_call.cc
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@touch $(STAMP)

install: $(STAMP)

# the test tiers (markers in pyproject.toml): make test = unit and component tests and one short run;
# make test-fast = the same less the tests marked slow (the edit loop); make test-integration = whole-system
# runs, notebooks, the wheel build, converged-map checks and the Ray cluster (CI runs all three)
PYTEST := $(PY) -m pytest -q -n 2 --dist loadgroup --ignore=tests/browser

test: $(STAMP)
	$(PYTEST) --durations=15 -m "not integration and not browser and not cluster" tests

test-fast: $(STAMP)
	$(PYTEST) --durations=5 -m "not slow and not integration and not browser and not cluster" tests

# the cluster extra (Ray) and evo (the trajectory metrics' reference) on top of the dev install, then
# the integration tests and those that start a local Ray cluster
$(STAMP_CLUSTER): $(STAMP) pyproject.toml
	$(PY) -m pip install -q -e '.[dev,cluster,evo]'
	@touch $(STAMP_CLUSTER)

test-integration: $(STAMP_CLUSTER)
	$(PYTEST) --durations=10 -m "integration and not cluster" tests
	$(PY) -m pytest -q -m cluster --durations=5 tests/integration

# the viewer extra (viser) on top of the dev install, Debian's chromium when missing, then the
# headless-browser test of the run viewer (WebGL through SwiftShader; bounded: under 5 minutes)
$(STAMP_VIEWER): $(STAMP) pyproject.toml
	$(PY) -m pip install -q -e '.[dev,viewer]'
	@touch $(STAMP_VIEWER)

test-browser: $(STAMP_VIEWER)
	@command -v chromium >/dev/null 2>&1 || { $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq chromium; }
	timeout 300 $(PY) -m pytest -q -m browser --durations=5 tests/browser

lint: $(STAMP)
	$(VENV)/bin/ruff check narutojax tests experiments

bench: $(STAMP)
	$(VENV)/bin/narutojax bench --json

demo: $(STAMP)
	$(VENV)/bin/narutojax demo --out $(OUT)/demo

replica: $(STAMP)
	$(VENV)/bin/narutojax run replica:$(SCENE) --preset replica --trials $(TRIALS) $(if $(STEPS),--steps $(STEPS)) --out $(OUT)/replica_$(SCENE)

mp3d: $(STAMP)
	$(VENV)/bin/narutojax run mp3d:$(SCENE) --preset mp3d --trials $(TRIALS) $(if $(STEPS),--steps $(STEPS)) --out $(OUT)/mp3d_$(SCENE)

clean:
	rm -rf $(VENV) build dist *.egg-info .pytest_cache .ruff_cache narutojax/mapping/_hashgrid_cpu*.so narutojax/_host_call*.so

# docs/RESULTS.md from the committed job folders under experiments/results (report-only: no run)
results: $(STAMP)
	$(PY) experiments/results_page.py

# execute the notebooks in place and keep their outputs (committed, so a code host shows the plots)
notebooks: $(STAMP)
	$(PY) notebooks/refresh.py

# the GPU check (issue 39; README "On a GPU"). Here: `make gpu-wheels` downloads the Python 3.12 wheels of
# the packages the GPU machine's image lacks (MuJoCo, trimesh) into .whl/ (ignored by git). There, with
# .whl carried: `make gpu-check` installs them beside the image's JAX, builds the native kernels in place
# for that Python and jaxlib, and runs experiments/gpu_check.py (tests marked gpu, bench, a 300-step demo
# run; about 5 minutes), which writes experiments/results/gpu_check/<device>.json.
GPU_WHEELS := mujoco==4.2.0 mujoco-core==4.2.0 trimesh==5.2.5 glfw==2.11.1 pyopengl==4.0.0
GPU_PY ?= python3

gpu-wheels: $(STAMP)
	$(PY) -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
		--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
		--platform manylinux2014_x86_64 -d .whl $(GPU_WHEELS)

gpu-check:
	$(GPU_PY) -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/narutojax-site .whl/*.whl
	PYTHONPATH=/tmp/narutojax-site:$(CURDIR) $(GPU_PY) setup.py -q build_ext --inplace
	PYTHONPATH=/tmp/narutojax-site:$(CURDIR) MUJOCO_GL=egl $(GPU_PY) experiments/gpu_check.py --steps 300
