# Two commands do all set-up on a fresh machine (Python 3.11):
#   make demo   fit a JoSE dynamics model on MyoHand play data (small default) and print its manifold
#   make test   lint and run the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_TASK ?= JoSE-PenTwirl-Muscles-v0

.PHONY: setup demo test lint lock clean

$(VENV)/.installed: setup.cfg requirements/lock.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements/lock.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(BIN)/jose pretrain $(DEMO_TASK) --out runs/demo/dynamics.pt

lint: setup
	$(BIN)/ruff check jose_gym envs tests benchmarks
	$(BIN)/ruff format --check jose_gym envs tests benchmarks

test: lint
	$(BIN)/python -m pytest -n 2 --doctest-modules jose_gym envs tests

lock: setup
	{ echo "# Exact versions the README's make targets install (Python 3.11, CPU). Regenerate with: make lock"; \
	  $(BIN)/python -m pip freeze --exclude-editable | grep -vi '^jose' | sed 's/+cpu$$//'; } > requirements/lock.txt

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .hypothesis
