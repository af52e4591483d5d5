# Set-up is part of every target: the venv is created and the package installed on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RUN_STAMP  := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
DATA   ?= ../shared/data/uci-robot-execution-failures
# the real UCI files for the tests and bench scripts that use them: the folder when it is there
# (a wrong DATA given on the command line still fails loudly, in those tests)
UCI    := $(if $(or $(wildcard $(DATA)),$(filter command line,$(origin DATA))),$(abspath $(DATA)),)

.PHONY: run test bench setup clean

setup: $(TEST_STAMP)

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# run: the package alone; test and bench: with pytest and the optional Ray backend (its tests
# start a local Ray instance)
$(RUN_STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/pip install --quiet -c constraints.txt -e .
	touch $(RUN_STAMP)

$(TEST_STAMP): pyproject.toml constraints.txt | $(BIN)/python
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test,ray]'
	touch $(TEST_STAMP) $(RUN_STAMP)

run: $(RUN_STAMP)
	$(BIN)/celltwin run

test: $(TEST_STAMP)
	CELLTWIN_UCI_DATA=$(UCI) $(BIN)/python -m pytest -q

bench: $(TEST_STAMP)
	CELLTWIN_UCI_DATA=$(UCI) $(BIN)/python bench/tick.py

clean:
	rm -rf $(VENV) build *.egg-info
