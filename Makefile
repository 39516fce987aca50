# Every target bootstraps what it needs: the virtualenv (.venv), the packages and, where used, Redis.
SHELL := /bin/bash
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
PACKAGES := shared/schemas shared/common shared/scenes services/geometry services/vision services/vlm-proxy services/agent sim evaluation clients/python
PYPROJECTS := $(addsuffix /pyproject.toml,$(PACKAGES))
export TAB_DATA_DIR ?= $(CURDIR)/var/data

.PHONY: venv lock browser test typecheck image-check lint demo up down status bench bench-all bench-sim bench-geometry bench-vision bench-vlm eval score ablation tables compose-check secrets clean check-models gpu-check snap-eval bench-load chaos eval-real

venv: $(STAMP)

# requirements/lock.txt pins every third-party version; the images install through the same file.
$(STAMP): requirements/dev.txt requirements/lock.txt $(PYPROJECTS)
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	@echo "installing packages into $(VENV) (first run: a few minutes)"
	@$(BIN)/python -m pip install -q --disable-pip-version-check --upgrade pip 2>&1 | sed "/is ignored/d"
	@set -o pipefail; $(BIN)/python -m pip install -q --disable-pip-version-check -r requirements/dev.txt -c requirements/lock.txt 2>&1 | sed "/is ignored/d" || { echo "pip install failed"; exit 1; }
	@set -o pipefail; $(BIN)/python -m pip install -q --disable-pip-version-check --no-deps $(addprefix -e ,$(PACKAGES)) 2>&1 | sed "/is ignored/d" || { echo "pip install of the project failed"; exit 1; }
	@$(BIN)/python scripts/ensure_native_libs.py
	@touch $(STAMP)

lock: $(STAMP)
	$(BIN)/python scripts/lock.py

# Headless Chromium and its driver for the viewer's browser test (tests/viewer), from Debian; without root (or
# apt) it says so and that test skips with the reason.
browser:
	@command -v chromium >/dev/null && command -v chromedriver >/dev/null || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    echo "installing chromium + chromium-driver (apt-get) for the viewer test"; \
	    export DEBIAN_FRONTEND=noninteractive; \
	    apt-get install -y -q chromium chromium-driver >/dev/null 2>&1 || \
	    { apt-get update -q >/dev/null && apt-get install -y -q chromium chromium-driver >/dev/null; } || \
	    echo "could not install chromium: the viewer test will skip"; \
	  else echo "chromium not installed and not root: the viewer test will skip (apt-get install chromium chromium-driver)"; fi; }

test: $(STAMP) browser typecheck
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q

# mypy, strict, on what pyproject.toml's [tool.mypy] lists (the shared packages and the pure algorithm modules)
typecheck: $(STAMP)
	$(BIN)/mypy

# every image's offline start test, the vision image (torch, transformers) included
image-check: $(STAMP)
	TAB_TEST_VISION_IMAGE=1 $(BIN)/python -m pytest -q tests/deploy/test_images.py

lint: $(STAMP)
	$(BIN)/ruff check .

demo: $(STAMP)
	$(BIN)/python scripts/demo.py

up: $(STAMP)
	$(BIN)/python scripts/devstack.py up

down:
	@test -x $(BIN)/python && $(BIN)/python scripts/devstack.py down || true

status: $(STAMP)
	$(BIN)/python scripts/devstack.py status

bench-sim: $(STAMP)
	$(BIN)/python -m tab_sim.bench

bench-geometry: $(STAMP)
	$(BIN)/python -m tab_eval.bench_geometry

bench-vision: $(STAMP)
	$(BIN)/python -m tab_eval.bench_vision

bench-vlm: $(STAMP)
	$(BIN)/python -m tab_eval.bench_vlm

bench: $(STAMP)
	$(BIN)/python -m tab_eval bench $(ARGS)

bench-load: $(STAMP)
	$(BIN)/python -m tab_eval.load $(ARGS)

chaos: $(STAMP)
	$(BIN)/python -m tab_eval.chaos $(ARGS)

bench-all: bench-sim bench-geometry bench-vision bench-vlm bench

eval: $(STAMP)
	$(BIN)/python -m tab_eval eval $(ARGS)

eval-real: $(STAMP)
	$(BIN)/python -m tab_eval real $(ARGS)

score: $(STAMP)
	$(BIN)/python -m tab_eval score $(RESULTS)

snap-eval: $(STAMP)
	$(BIN)/python -m tab_eval.snap_eval

ablation: $(STAMP)
	$(BIN)/python -m tab_eval ablation $(ARGS)

tables: $(STAMP)
	$(BIN)/python scripts/report_tables.py --write
# with real weights or a VLM server configured (TAB_VISION_*, TAB_VLM_*): both checks run, non-zero if either fails
check-models: $(STAMP)
	@rc=0; $(BIN)/python -m tab_vision check $(ARGS) || rc=1; $(BIN)/python -m tab_vlm check || rc=1; exit $$rc

gpu-check: $(STAMP)
	$(BIN)/python scripts/gpu_check.py

compose-check: $(STAMP)
	@for profile in sim gpu; do $$($(BIN)/python -c 'import compose, pathlib; print(pathlib.Path(compose.__file__).parent / "docker-compose")') -f docker-compose.yml --profile $$profile config -q || exit 1; done
	@for overlay in sim gpu; do kubectl kustomize deploy/k8s/overlays/$$overlay > /dev/null || exit 1; done
	@echo "compose profiles and Kubernetes overlays render"

# ./secrets (or $TAB_SECRETS_DIR): a random service token and a first API key for tenant `default`, printed once;
# Compose mounts these files as secrets, Kubernetes reads them into the Secret tab-secrets (docs/security.md).
secrets: $(STAMP)
	$(BIN)/python deploy/credentials.py init

clean: down
	rm -rf var $(VENV)
