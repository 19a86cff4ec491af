# faceskin — the two commands of the README's Quick start: `make demo`, `make test`.
# Each sets up what it needs (a virtual environment with the pinned dependencies), idempotently.
# `make validate` (optional, large): renders the exports with Mitsuba 3 and Blender Cycles and compares.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.setup-stamp

GLTF_VALIDATOR := tools/gltf-validate/node_modules/.install-stamp
BPY_VENV := .venv-bpy
BPY_STAMP := $(BPY_VENV)/.setup-stamp

.PHONY: setup viewer chromium demo test validate clean

# The web viewer's page (viewer/, TypeScript + three.js, pinned by viewer/package-lock.json), bundled by esbuild
# into src/faceskin/viewer/static/ (generated, not in git). npm ci runs when the lock file changes; the build when
# a source changes.
VIEWER_SRC := $(wildcard viewer/src/*.ts viewer/src/chunks/*.ts) viewer/index.html viewer/bench.html viewer/gltf.html \
	viewer/package.json viewer/tsconfig.json
VIEWER_DEPS := viewer/node_modules/.faceskin-npm-ci
VIEWER_STAMP := src/faceskin/viewer/static/.build-stamp

$(VIEWER_DEPS): viewer/package.json viewer/package-lock.json
	cd viewer && npm ci --no-audit --no-fund
	@touch $@

$(VIEWER_STAMP): $(VIEWER_DEPS) $(VIEWER_SRC)
	cd viewer && npm run --silent typecheck && npm run --silent build
	@touch $@

viewer: $(VIEWER_STAMP)

# The browser tests drive Debian's chromium (no browser downloaded at run time).
chromium:
	@command -v chromium >/dev/null 2>&1 || (apt-get update && apt-get install -y chromium)

$(STAMP): requirements.lock pyproject.toml
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements.lock
	$(BIN)/python -m pip install --quiet --no-deps -e .
	@touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP) $(VIEWER_STAMP) chromium
	$(BIN)/faceskin demo --out out

# the Khronos glTF validator (npm, pinned by package-lock.json) for tests/export; without npm the test skips
$(GLTF_VALIDATOR): tools/gltf-validate/package.json tools/gltf-validate/package-lock.json
	@if command -v npm >/dev/null 2>&1; then \
		cd tools/gltf-validate && npm ci --no-audit --no-fund --loglevel=error && touch node_modules/.install-stamp; \
	else echo "npm not found: tests/export skips the glTF validator run"; fi

test: $(STAMP) $(GLTF_VALIDATOR) $(VIEWER_STAMP) chromium
	$(BIN)/python -m pytest -q

# bpy (Blender 4.5 as a module, ~0.4 GB) in its own venv; a Python without a bpy wheel leaves Blender out
$(BPY_STAMP): tools/blender/requirements.lock
	@if $(PY) -m venv $(BPY_VENV) && $(BPY_VENV)/bin/python -m pip install --quiet --no-deps -r tools/blender/requirements.lock; \
	then touch $(BPY_STAMP); else echo "bpy could not be installed for $$($(PY) --version): validate skips Blender"; fi

validate: $(STAMP) $(GLTF_VALIDATOR) $(BPY_STAMP)
	$(BIN)/python -c "import mitsuba" 2>/dev/null || $(BIN)/python -m pip install --quiet "$$(grep '^mitsuba==' requirements.lock)" "$$(grep '^drjit==' requirements.lock)"
	$(BIN)/python benchmarks/validate_exports.py --out out/validate \
		$$(test -f $(BPY_STAMP) && echo --blender-python $(BPY_VENV)/bin/python)

clean:
	rm -rf out .pytest_cache
