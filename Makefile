# g1stack — the same verbs everywhere. Every target installs what it needs into .venv first.
#   make demo    set up, then show the G1 (joint table, render), self-test the DDS path, run the deploy daemon
#                10 s in sim with the standing policy, then the shipped trained squat policy: its evaluation, the
#                daemon tracking the squat in sim2sim, and a render of that run (out/)
#   make test    set up, then lint and run the whole test suite (what CI runs)
#   make test-fast / lint / format / clean

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TORCH_VERSION := 2.13.0
STAMP := $(VENV)/.g1stack-installed
# The trained policy that ships with the project (policies/README.md says how it was trained).
POLICY := policies/g1_squat_deepmimic/policy.onnx

.PHONY: install assets demo test test-fast lint format clean

install: $(STAMP) assets

# torch is pinned and installed first: a plain `torch` requirement would pull a multi-GB CUDA build.
# Every bus backend is installed so the whole conformance suite runs; cyclonedds 0.10.2 is built from source
# against Debian's cyclonedds-dev by its script (the `dds` extra cannot build without CYCLONEDDS_HOME).
$(STAMP): pyproject.toml scripts/install_cyclonedds.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install --quiet --disable-pip-version-check torch==$(TORCH_VERSION)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -e '.[dev,can,serial,dynamixel]'
	bash scripts/install_cyclonedds.sh $(BIN)/python
	touch $@

# Idempotent and offline once done: re-running costs a size check of 37 files.
assets: $(STAMP)
	$(BIN)/g1stack assets install

demo: install
	$(BIN)/g1stack robot info
	$(BIN)/g1stack robot render --output out/g1_default_pose.png
	$(BIN)/g1stack hw selftest --backend unitree_dds
	$(BIN)/g1stack deploy --backend sim --headless --duration 10 --report out/sim2sim
	$(BIN)/g1stack eval $(POLICY) --episodes 16 --out out/squat_eval
	$(BIN)/g1stack deploy --backend sim --headless --policy $(POLICY) --duration 7 --report out/squat_sim2sim
	$(BIN)/python -m g1stack.sim.replay out/squat_sim2sim --out out/squat_sim2sim/render
	@echo "demo: joint table above; render out/g1_default_pose.png; DDS selftest above;"
	@echo "      sim2sim of the standing policy through the deploy daemon: out/sim2sim/report.json and plots/;"
	@echo "      the shipped squat policy: out/squat_eval/eval.json (+ plots), the daemon tracking the squat:"
	@echo "      out/squat_sim2sim/report.json, plots/ and render/ (contact_sheet.png, run.gif)"

test: install lint
	$(BIN)/pytest

test-fast: install
	$(BIN)/pytest -m "not slow and not hardware"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis *.egg-info
