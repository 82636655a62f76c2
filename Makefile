# g1stack — the same verbs everywhere. Every target installs what it needs into .venv first (docs/install.md).
#   make demo         set up, then show the G1 (joint table, render), self-test the DDS path, run the deploy daemon
#                     10 s in sim with the standing policy, then the shipped trained squat policy: its evaluation, the
#                     daemon tracking the squat in sim2sim, and a render of that run (out/)
#   make test         set up, then lint and run the whole test suite (what CI runs)
#   make test-fast / lint / format / clean
#   make test-long    the deploy safety properties at >= 10 000 examples each
#   make lock         re-resolve requirements/lock.txt from the pyproject ranges (needs PyPI)
#   make test-latest  a separate .venv-latest with the newest versions the ranges admit, then the fast tests
#
# Variables (make VAR=value …):
#   PYTHON        the interpreter the venv is made from (default python3; needs 3.11+)
#   TORCH_INDEX   a pip index URL to take torch from, e.g. a CUDA build's index; empty (default): the CPU build
#                 (scripts/install_torch.sh says where it looks), or PyPI's default build where a GPU is present
#   TORCH_INDEX=pypi  PyPI's own torch (the CUDA build on Linux x86_64)

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements/lock.txt
# pip is not in the lock (uv leaves installers out): pinned here so every install resolves the same way.
PIP_VERSION := 26.3.1
TORCH_VERSION := 2.13.0
TORCH_INDEX ?=
PIP := $(BIN)/python -m pip --quiet --disable-pip-version-check
STAMP := $(VENV)/.g1stack-installed
# Written by the install when Cyclone DDS cannot be built here; holds the one-line reason (demo and tests read it).
NO_DDS := $(VENV)/.g1stack-no-dds
# Written by the install when Chromium (the browser tests' headless browser) cannot be installed here; the reason.
NO_CHROMIUM := $(VENV)/.g1stack-no-chromium
# The trained policy that ships with the project, by name (policies/README.md says how it was trained).
POLICY := g1_squat_deepmimic
LATEST := .venv-latest

.PHONY: install assets demo test test-fast test-long lint format clean lock test-latest

install: $(STAMP) assets

# torch first, by scripts/install_torch.sh: a plain `torch` requirement would pull a multi-GB CUDA build. Then the
# project with every extra but dds, at the locked versions. cyclonedds 0.10.2 is built from source against Debian's
# cyclonedds-dev by its script; where that cannot be done (no root and no cyclonedds-dev), the install goes on
# without DDS and says so once.
$(STAMP): pyproject.toml $(LOCK) scripts/install_cyclonedds.sh scripts/install_torch.sh scripts/install_chromium.sh
	$(PYTHON) -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "g1stack needs Python 3.11+ (MuJoCo 4.1+ does); this is " + sys.version.split()[0] + ": run make PYTHON=python3.11")'
	$(PYTHON) -m venv $(VENV)
	$(PIP) install pip==$(PIP_VERSION)
	bash scripts/install_torch.sh $(BIN)/python $(TORCH_VERSION) "$(TORCH_INDEX)"
	$(PIP) install -c $(LOCK) -e '.[all,dev]'
	bash scripts/install_cyclonedds.sh $(BIN)/python --or-note $(NO_DDS)
	@if [ -f $(NO_DDS) ]; then echo "install: $$(cat $(NO_DDS))"; fi
	bash scripts/install_chromium.sh --or-note $(NO_CHROMIUM)
	@if [ -f $(NO_CHROMIUM) ]; then echo "install: $$(cat $(NO_CHROMIUM))"; fi
	touch $@

# Idempotent and offline once done: re-running costs a size check of 37 files.
assets: $(STAMP)
	$(BIN)/g1stack assets install

demo: install
	$(BIN)/g1stack robot info
	$(BIN)/g1stack robot render --output out/g1_default_pose.png
	@if [ -f $(NO_DDS) ]; then echo "demo: skipping the DDS self-test. $$(cat $(NO_DDS))"; \
	else echo "$(BIN)/g1stack hw selftest --backend unitree_dds"; $(BIN)/g1stack hw selftest --backend unitree_dds; fi
	$(BIN)/g1stack deploy --sim --headless --duration 10 -o out/sim2sim --report
	$(BIN)/g1stack eval --policy $(POLICY) --episodes 16 -o out/squat_eval
	$(BIN)/g1stack deploy --sim --headless --policy $(POLICY) --duration 7 -o out/squat_sim2sim --report
	$(BIN)/g1stack log render out/squat_sim2sim
	@echo "demo: joint table above; render out/g1_default_pose.png; DDS selftest above;"
	@echo "      sim2sim of the standing policy through the deploy daemon: out/sim2sim/report.json and plots/;"
	@echo "      the shipped squat policy: out/squat_eval/eval.json (+ plots), the daemon tracking the squat:"
	@echo "      out/squat_sim2sim/report.json, plots/ and render/ (contact_sheet.png, run.gif, run.mp4)"

test: install lint
	$(BIN)/pytest

test-fast: install
	$(BIN)/pytest -m "not slow and not hardware"

# The deploy safety properties at >= 10 000 examples each (hypothesis profile "long"), with the counts reported.
test-long: install
	G1STACK_HYPOTHESIS_PROFILE=long $(BIN)/pytest -p no:cacheprovider tests/deploy/test_safety.py \
		--hypothesis-show-statistics

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python scripts/typecheck.py

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

# One lock for every platform and Python the project supports (markers say which line is for which); the suite is
# run on it by `make test`. uv comes with the dev extra.
lock: $(STAMP)
	$(BIN)/uv pip compile pyproject.toml --all-extras --universal --python-version 3.11 \
		--upgrade --custom-compile-command "make lock" --quiet -o $(LOCK)
	@echo "lock: $(LOCK) re-resolved; run make test before committing it"

# The newest versions the pyproject ranges admit, in a venv of their own (torch stays the pinned CPU build, which
# its range admits), then the fast tests: an upstream break shows up here before a user meets it. DDS is left out
# (cyclonedds is pinned to 0.10.2, so there is nothing newer to try); its tests skip, saying so.
test-latest:
	rm -rf $(LATEST)
	$(PYTHON) -m venv $(LATEST)
	$(LATEST)/bin/python -m pip --quiet --disable-pip-version-check install pip==$(PIP_VERSION)
	bash scripts/install_torch.sh $(LATEST)/bin/python $(TORCH_VERSION) "$(TORCH_INDEX)"
	$(LATEST)/bin/python -m pip --quiet --disable-pip-version-check install --upgrade --upgrade-strategy eager -e '.[all,dev]'
	echo "DDS is off in $(LATEST): make test-latest tries newer versions of everything but cyclonedds, which is pinned" > $(LATEST)/.g1stack-no-dds
	$(LATEST)/bin/python scripts/compare_to_lock.py $(LOCK)
	$(LATEST)/bin/g1stack assets install
	$(LATEST)/bin/pytest -m "not slow and not hardware"

clean:
	rm -rf $(VENV) $(LATEST) out .pytest_cache .ruff_cache .hypothesis *.egg-info
