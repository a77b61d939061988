# The two commands of the README: `make run` starts the studio, `make test` runs the suite.
# Each sets itself up on a fresh machine (creates .venv and installs the pinned dependencies).
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# pytest-xdist workers of `make test` (auto: one per core; browser tests run one at a time)
TEST_WORKERS ?= auto

.PHONY: run test checks kernel-cache lint lint-js bench install

$(STAMP): pyproject.toml package.json package-lock.json
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[dev]'
	# browser libraries (plotly.js basic bundle) and the JavaScript lint tools; without npm the
	# studio serves the plotly Python package's full bundle instead (and lint-js cannot run)
	if command -v npm >/dev/null 2>&1; then npm ci --no-audit --no-fund --silent; \
	else echo "npm not found: serving the full plotly.js bundle of the plotly package"; fi
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(PY) -m backend

# the checks and the kernel's compilation run side by side (two jobs), then the tests
test: $(STAMP)
	$(MAKE) --no-print-directory -j2 checks kernel-cache
	$(PY) -m pytest -n $(TEST_WORKERS) --dist loadgroup

checks: $(STAMP) lint-js
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m mypy

# numba's on-disk cache of the model's compiled kernel, for both powertrains (what the Docker
# image's build does too): the test workers and the studio's processes they start load it
# instead of each compiling it first (about 45 s of a core apiece on a fresh clone)
kernel-cache: $(STAMP)
	$(PY) -m sim_core compare --vehicles fcv_midsize,conventional_midsize --conditions start_30 --no-progress >/dev/null

# the pages' ES modules: ESLint (eslint.config.js) and the JSDoc type check (frontend/tsconfig.json)
lint-js: $(STAMP)
	npx --no-install eslint frontend eslint.config.js
	npx --no-install tsc -p frontend

lint: $(STAMP)
	$(PY) -m ruff check --fix .
	$(PY) -m ruff format .

bench: $(STAMP)
	$(PY) -m sim_core bench
