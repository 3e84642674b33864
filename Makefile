# Two commands for a newcomer:  `make demo` (main job on the built-in default)  and  `make test`.
# Both create ./.venv on first use and are safe to run again.
SHELL := /bin/bash
VENV ?= .venv
BIN := $(VENV)/bin
# The first Python >= 3.12 found (pyenv installs are looked up too).
PYTHON ?= $(shell for p in python3.12 python3.13 python3 $$HOME/.pyenv/versions/3.12*/bin/python3.12 $$HOME/.pyenv/versions/3.13*/bin/python3.13; do \
	if $$p -c 'import sys; sys.exit(sys.version_info < (3, 12))' >/dev/null 2>&1; then echo $$p; break; fi; done)
MENAGERIE_LOCAL := $(abspath ../shared/menagerie)
ifneq ($(wildcard $(MENAGERIE_LOCAL)/franka_emika_panda),)
export MENAGERIE_ROOT ?= $(MENAGERIE_LOCAL)
endif
export OPENBLAS_NUM_THREADS ?= 1
export MUJOCO_GL ?= egl
DEMO_OUT ?= outputs/demo

.PHONY: install demo test lint bench clean

# lerobot plugin distributions: lerobot-train/-eval import them, so --policy.type=bc_rnn_gmm and
# --env.type=softmimicgen work without --env.discover_packages_path (see plugins/README.md)
# extras to install: `dev` (the default) brings pytest, ruff and Ray (`generate --executor=ray` and its tests)
EXTRAS ?= dev
PLUGINS := plugins/lerobot_policy_bc_rnn_gmm plugins/lerobot_env_softmimicgen

$(BIN)/.installed: pyproject.toml setup.py $(addsuffix /pyproject.toml,$(PLUGINS))
	@if [ -z "$(PYTHON)" ]; then echo "error: SoftMimicGen needs Python >= 3.12 (install python3.12)"; exit 1; fi
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[$(EXTRAS)]" $(addprefix -e ,$(PLUGINS))
	@touch $@

install: $(BIN)/.installed

demo: install
	HF_HUB_OFFLINE=1 $(BIN)/softmimicgen demo --output=$(DEMO_OUT)

lint: install
	$(BIN)/ruff check .

test: install lint
	HF_HUB_OFFLINE=1 $(BIN)/python -m pytest -q

bench: install
	HF_HUB_OFFLINE=1 $(BIN)/python benchmarks/registration.py

clean:
	rm -rf outputs build dist *.egg-info
