# faceskin — the two commands of the README's Quick start: `make demo`, `make test`.
# Each sets up what it needs (a virtual environment with the pinned dependencies), idempotently.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.setup-stamp

.PHONY: setup viewer chromium demo test clean

# The web viewer's page (viewer/, TypeScript + three.js, pinned by viewer/package-lock.json), bundled by esbuild
# into src/faceskin/viewer/static/ (generated, not in git). npm ci runs when the lock file changes; the build when
# a source changes.
VIEWER_SRC := $(wildcard viewer/src/*.ts viewer/src/chunks/*.ts) viewer/index.html viewer/bench.html viewer/tsconfig.json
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

demo: $(STAMP) $(VIEWER_STAMP)
	$(BIN)/faceskin demo --out out

test: $(STAMP) $(VIEWER_STAMP) chromium
	$(BIN)/python -m pytest -q

clean:
	rm -rf out .pytest_cache
