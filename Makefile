# `make demo`: create .venv, install rilnav, run the main job (`rilnav compare`: every learner, 5 seeds; docs/BENCHMARKS.md).
# `make test`: create/update .venv, run the contributor's tier (unit and fast integration tests, at most 5 minutes).
# `make test-all`: every test, the `slow` end-to-end checks included (what .ci/run calls).
VENV ?= .venv
PYTHON ?= python3
STAMP := $(VENV)/.installed
DEV_STAMP := $(VENV)/.installed-dev

.PHONY: demo test test-all bench clean

# The main job needs rilnav alone; the tests also need the peers they check against (SB3, MiniGrid, Minari, ...).
$(STAMP): pyproject.toml constraints.txt
	test -x $(VENV)/bin/python || $(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet -c constraints.txt -e .
	touch $(STAMP)

$(DEV_STAMP): $(STAMP)
	$(VENV)/bin/pip install --quiet -c constraints.txt -e '.[dev]'
	# imitation 1.0.1 pins gymnasium~=0.29 and stable-baselines3~=2.2; its data types and BC work with the
	# newer ones (tests/test_demos_imitation.py proves it), so it goes in without its pins.
	$(VENV)/bin/pip install --quiet --no-deps 'imitation==1.0.1'
	touch $(DEV_STAMP)

demo: $(STAMP)
	$(VENV)/bin/rilnav compare --out out/compare

test: $(DEV_STAMP)
	SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy $(VENV)/bin/python -m pytest -m "not slow"

test-all: $(DEV_STAMP)
	SDL_VIDEODRIVER=dummy SDL_AUDIODRIVER=dummy $(VENV)/bin/python -m pytest

bench: $(STAMP)
	$(VENV)/bin/python benchmarks/env_throughput.py

clean:
	rm -rf $(VENV) out .pytest_cache
