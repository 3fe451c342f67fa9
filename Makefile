# ate-jax: two commands do all set-up.
#   make train [ENV=pointmass] [ALGO=ate-ppo] [SEED=0] [ARGS="--total-steps 200000 --set pr_lr=3e-4"]
#   make test
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
ENV    ?= pointmass
ALGO   ?= ate-ppo
SEED   ?= 0
ARGS   ?=

.PHONY: train test install clean

# Re-install whenever pyproject.toml changes.
$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

install: $(VENV)/.installed

train: $(VENV)/.installed
	$(PY) -m experiments.train --env $(ENV) --algo $(ALGO) --seed $(SEED) $(ARGS)

# CPU only, tiny batches (CI has no GPU and 2 cores).
test: $(VENV)/.installed
	JAX_PLATFORMS=cpu $(PY) -m pytest tests

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache
