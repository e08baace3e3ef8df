# Two commands from a fresh clone: `make demo` and `make test`.
# Each creates .venv when missing and (re)installs the project only when pyproject.toml changed.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl
export PYOPENGL_PLATFORM ?= egl

.PHONY: demo test lint bench bench-random bench-mpc bench-hostile bench-closed-loop bench-deadline bench-memory bench-period bench-campaign campaign clean

$(STAMP): pyproject.toml
	@test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/mjformation run paper --summary videos/paper_summary.json --plots videos/plots --video videos/paper.mp4

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

test: lint
	$(VENV)/bin/python -m pytest -q

$(VENV)/.bench-installed: $(STAMP)
	$(VENV)/bin/python -m pip install --quiet -e '.[test,bench]'
	@touch $@

bench-random: $(VENV)/.bench-installed
	$(VENV)/bin/python -m benchmarks.random_miqp

bench-mpc: $(VENV)/.bench-installed
	$(VENV)/bin/python -m benchmarks.mpc_miqp

bench-hostile: $(VENV)/.bench-installed
	$(VENV)/bin/python -m benchmarks.hostile_miqp

bench-closed-loop: $(STAMP)
	$(VENV)/bin/python -m benchmarks.closed_loop

bench-deadline: $(STAMP)
	$(VENV)/bin/python -m benchmarks.closed_loop --deadline

bench-memory: $(VENV)/.bench-installed
	$(VENV)/bin/python -m benchmarks.memory

bench-period: $(STAMP)
	$(VENV)/bin/python -m benchmarks.period

bench-campaign: $(STAMP)
	$(VENV)/bin/python -m benchmarks.campaign

bench: bench-random bench-mpc bench-hostile bench-closed-loop bench-deadline bench-memory bench-period bench-campaign

# The safety campaign (docs/campaign.md): EPISODES, SEED, WORKERS and OUT can be overridden,
# e.g. `make campaign EPISODES=100`; an interrupted run continues with `make campaign RESUME=1`;
# RANGES=FILE merges generator ranges, e.g. the stress set: `make campaign EPISODES=300
# RANGES=benchmarks/campaign_stress.toml OUT=stress-out`.
EPISODES ?= 1000
SEED ?= 0
WORKERS ?= 2
OUT ?= campaign-out
campaign: $(STAMP)
	$(VENV)/bin/mjformation campaign --episodes $(EPISODES) --seed $(SEED) --workers $(WORKERS) \
		--out $(OUT) $(if $(RESUME),--resume) $(if $(RANGES),--ranges $(RANGES))

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
