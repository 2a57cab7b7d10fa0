# Two commands do all set-up on a fresh machine (Python 3.11):
#   make demo   train JoSEPi on a small muscle body for a few minutes: run directory + learning curves
#   make test   lint and run the test suite
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
DEMO_TASK ?= MuscleFinger
DEMO_OUT ?= runs/demo

.PHONY: setup demo test lint lock clean

$(VENV)/.installed: setup.cfg requirements/lock.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements/lock.txt
	$(BIN)/python -m pip install --quiet --no-deps -e .
	touch $@

setup: $(VENV)/.installed

# Replaces $(DEMO_OUT) each time. The dynamics lr is 1e-3, not the paper's 1e-5, which is meant
# for millions of updates (this run makes 4000).
demo: setup
	rm -rf $(DEMO_OUT)
	$(BIN)/jose train $(DEMO_TASK) --algo josepi --steps 5000 --learning-starts 1000 \
	  --dynamics-lr 1e-3 --eval-freq 1000 --eval-episodes 5 --out $(DEMO_OUT)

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
