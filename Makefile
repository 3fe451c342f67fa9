# ate-jax: two commands do all set-up.
#   make train [ENV=navigation] [ALGO=ate-ppo] [SEED=0] [PROTOCOL=tuned|paper|gpu] [ARGS="--total-steps 200000 --set pr_lr=3e-4"]
#   make test        (make test-fast: without the MJX / Meta-World, multi-process and slow tests, for the inner loop)
#   make sweep [ENV=pointmass] [SEEDS=5] [ARGS="--protocol matched"]
#   make paper [PAPER_ENVS=pointmass,navigation] [PAPER_SEEDS=N]   (add mt5 on a GPU; seeds: each experiment's own)
#   make transfer [FROM=runs/mt5-gpu]   (its te-ppo/s0 and ate-ppo/s0 -> the four transfer tasks; GPU; the archived
#                                        MT5 sweep unpacks there: tar xzf runs-archive/mt5-paper.tgz)
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
ENV    ?= navigation
ALGO   ?= ate-ppo
SEED   ?= 0
# the preset variant: tuned (<env>/<algo>/tuned, the default: the first run learns), paper, or gpu
PROTOCOL ?= tuned
ARGS   ?=
SEEDS  ?= 5
PAPER_ENVS ?= pointmass,navigation
# experiments.train's flag for each PROTOCOL
PRESET_FLAG_tuned := --tuned
PRESET_FLAG_paper :=
PRESET_FLAG_gpu := --gpu
# The tests are compile-bound and XLA compiles mostly on one core: one pytest worker per CI core
# (CI has 2); --dist loadfile keeps a file's tests, and its module fixtures, on one worker, and
# --no-loadscope-reorder hands the files out in tests/conftest.py's order, the slowest first.
TEST_WORKERS ?= 2
PYTEST = JAX_PLATFORMS=cpu $(PY) -m pytest tests --durations=15 -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder

.PHONY: train lint test test-fast sweep paper transfer install clean

# Re-install whenever pyproject.toml changes.
$(VENV)/.installed: pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e ".[dev]"
	touch $@

install: $(VENV)/.installed

train: $(VENV)/.installed
	$(if $(filter $(PROTOCOL),tuned paper gpu),,$(error PROTOCOL=$(PROTOCOL): expected tuned, paper or gpu))
	$(PY) -m experiments.train --env $(ENV) --algo $(ALGO) --seed $(SEED) $(PRESET_FLAG_$(PROTOCOL)) $(ARGS)

sweep: $(VENV)/.installed
	$(PY) -m experiments.sweep --env $(ENV) --seeds $(SEEDS) $(ARGS)

paper: $(VENV)/.installed
	$(PY) -m experiments.paper --envs $(PAPER_ENVS) $(if $(PAPER_SEEDS),--seeds $(PAPER_SEEDS)) $(ARGS)

FROM ?= runs/mt5-gpu
TRANSFER_TASKS ?= push-wall coffee-button push-back faucet-open
transfer: $(VENV)/.installed
	for task in $(TRANSFER_TASKS); do \
		$(PY) -m experiments.transfer --from $(FROM)/te-ppo/s0 --from $(FROM)/ate-ppo/s0 --task $$task --overwrite $(ARGS) || exit 1; \
	done

# CPU only, tiny batches (CI has no GPU and 2 cores).
# ruff (pyproject.toml: format and lint, line length 120) before the tests
lint: $(VENV)/.installed
	$(PY) -m ruff format --check .
	$(PY) -m ruff check .

test: lint
	$(PYTEST)

# The inner loop: `test` without the tests marked mjx (MJX / Meta-World scenes), processes (they start other
# processes) or slow (pyproject.toml's markers). Its compilation cache stays in TEST_CACHE between runs
# (tests/conftest.py), so a run after a change compiles again only the programs the change touched.
TEST_CACHE ?= .jax-cache/tests
test-fast: lint
	ATE_JAX_TEST_CACHE=$(TEST_CACHE) $(PYTEST) -m "not mjx and not processes and not slow"

clean:
	rm -rf $(VENV) *.egg-info .pytest_cache $(TEST_CACHE)
