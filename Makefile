# Two commands do all set-up on a fresh machine (Python 3.11):
#   make demo   train JoSEPi on a small muscle body for a few minutes: run directory + learning curves
#   make test   lint and run the test suite (the first run installs requirements/interop.txt and
#               requirements/sweep.txt, and builds .venv-tianshou for make test-tianshou)
#   make docs   the HTML documentation from the docstrings, README and tutorials (docs/_build/html)
# CI also runs make wheel-check: build the wheel, install it into a fresh venv, check it there.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
TIANSHOU_VENV ?= .venv-tianshou
DEMO_TASK ?= MuscleFinger
DEMO_OUT ?= runs/demo

.PHONY: setup demo test test-tianshou lint docs wheel-check lock clean bench-deps

$(VENV)/.installed: setup.cfg pyproject.toml requirements/lock.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements/lock.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

setup: $(VENV)/.installed

# The documentation tools (requirements/docs.txt) go into .venv beside the runtime pins, which
# constrain them so that none moves.
$(VENV)/.docs-installed: $(VENV)/.installed requirements/docs.txt requirements/lock.txt
	$(BIN)/python -m pip install --quiet -r requirements/docs.txt -c requirements/lock.txt
	touch $@

# The RL libraries that tests/test_interop.py trains with (requirements/interop.txt: skrl, TorchRL)
# go into .venv the same way, so that `make test` (and CI) runs those tests instead of skipping them.
$(VENV)/.interop-installed: $(VENV)/.installed requirements/interop.txt requirements/lock.txt
	$(BIN)/python -m pip install --quiet -r requirements/interop.txt -c requirements/lock.txt
	touch $@

# What jose sweep needs (requirements/sweep.txt: Ray core, rliable and arch 8), so that
# tests/test_sweep.py runs a real local Ray. --no-deps: rliable declares arch<8, which pandas 3
# rules out (the file says why); every name it needs beyond lock.txt is pinned there.
$(VENV)/.sweep-installed: $(VENV)/.installed requirements/sweep.txt requirements/lock.txt
	$(BIN)/python -m pip install --quiet --no-deps -r requirements/sweep.txt -c requirements/lock.txt
	touch $@

# What the benchmarks need beyond the tests (requirements/sbx.txt: sbx and its JAX stack, for
# benchmarks/agent_throughput.py --sbx); nothing in jose_gym or tests imports it.
$(VENV)/.bench-installed: $(VENV)/.installed requirements/sbx.txt requirements/lock.txt
	$(BIN)/python -m pip install --quiet -r requirements/sbx.txt -c requirements/lock.txt
	touch $@

bench-deps: $(VENV)/.bench-installed

# tianshou 2.0.1 needs pandas<3 and filelock<4, which the lock's pandas 3 and filelock 4 rule out
# in .venv (requirements/tianshou.txt says why), so its test runs in a venv of its own: the lock
# without the names that file pins, then that file, then jose_gym. torch is the lock's pin, from
# the local wheels as for .venv. The venv ignores itself for git (its own .gitignore).
TIANSHOU_PINS := $(shell sed -n 's/==.*//p' requirements/tianshou.txt | paste -sd'|' -)
$(TIANSHOU_VENV)/.installed: setup.cfg pyproject.toml requirements/lock.txt requirements/tianshou.txt
	$(PYTHON) -m venv $(TIANSHOU_VENV)
	echo '*' > $(TIANSHOU_VENV)/.gitignore
	$(TIANSHOU_VENV)/bin/python -m pip install --quiet --upgrade pip
	grep -viE '^($(TIANSHOU_PINS))==' requirements/lock.txt > $(TIANSHOU_VENV)/lock-for-tianshou.txt
	$(TIANSHOU_VENV)/bin/python -m pip install --quiet -r $(TIANSHOU_VENV)/lock-for-tianshou.txt \
	  -r requirements/tianshou.txt
	$(TIANSHOU_VENV)/bin/python -m pip install --quiet --no-deps -e .
	touch $@

# Only the tianshou tests (tests/test_tianshou.py), in .venv-tianshou; make test runs them too.
test-tianshou: $(TIANSHOU_VENV)/.installed
	$(TIANSHOU_VENV)/bin/python -m pytest -q tests/test_tianshou.py

# Replaces $(DEMO_OUT) each time. The dynamics lr is 1e-3, not the paper's 1e-5, which is meant
# for millions of updates (this run makes 4000).
demo: setup
	rm -rf $(DEMO_OUT)
	$(BIN)/jose train $(DEMO_TASK) --algo josepi --steps 5000 --learning-starts 1000 \
	  --dynamics-lr 1e-3 --eval-freq 1000 --eval-episodes 5 --out $(DEMO_OUT)

lint: setup
	$(BIN)/ruff check jose_gym envs tests benchmarks docs
	$(BIN)/ruff format --check jose_gym envs tests benchmarks docs

test: lint $(VENV)/.interop-installed $(VENV)/.sweep-installed
	$(BIN)/python -m pytest -n 2 --durations=20 --doctest-modules jose_gym envs tests --ignore=tests/test_tianshou.py
	$(MAKE) --no-print-directory test-tianshou

# Sphinx with furo and myst-nb (docs/conf.py); every warning fails the build. The notebooks are
# rendered with their saved outputs, not run (the tests run them). About 15 s on two cores.
docs: $(VENV)/.docs-installed
	$(BIN)/sphinx-build -W --keep-going -q -b html docs docs/_build/html

# What `pip install .` ships, outside the editable install the tests use: builds the wheel,
# installs it into a fresh venv in a temp dir, runs `jose --help`, imports every module and steps
# an env there (.ci/wheel_check.sh). WHEEL_CHECK_DEPS=fresh installs its dependencies anew too.
wheel-check: setup
	VENV_PYTHON=$(abspath $(BIN)/python) bash .ci/wheel_check.sh

# --all keeps setuptools (pinned: wheel-check builds the wheel with .venv's); pip is left out, and
# so are the documentation tools that make docs installs (requirements/docs.txt) and the RL
# libraries that make test installs (requirements/interop.txt, requirements/sweep.txt) and
# make bench-deps (requirements/sbx.txt).
DOCS_PINS := $(shell sed -n 's/==.*//p' requirements/docs.txt | paste -sd'|' -)
INTEROP_PINS := $(shell sed -n 's/==.*//p' requirements/interop.txt | paste -sd'|' -)
SWEEP_PINS := $(shell sed -n 's/==.*//p' requirements/sweep.txt | paste -sd'|' -)
BENCH_PINS := $(shell sed -n 's/==.*//p' requirements/sbx.txt | paste -sd'|' -)
lock: setup
	{ echo "# Exact versions the README's make targets install (Python 3.11, CPU). Regenerate with: make lock"; \
	  $(BIN)/python -m pip freeze --all --exclude-editable | grep -vi '^jose' | grep -v '^pip==' \
	  | grep -viE '^($(DOCS_PINS)|$(INTEROP_PINS)|$(SWEEP_PINS)|$(BENCH_PINS))==' | sed 's/+cpu$$//'; } > requirements/lock.txt

clean:
	rm -rf $(VENV) $(TIANSHOU_VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis docs/_build
