# Set-up is part of every target: the venv is created and the package installed on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
RUN_STAMP  := $(VENV)/.installed-run
TEST_STAMP := $(VENV)/.installed-test
# the folder of the real UCI files for the tests and bench scripts that use them: DATA=FOLDER,
# else $CELLTWIN_UCI_DATA; without either those tests skip, and a folder named that does not
# exist makes them fail loudly
DATA   ?= $(CELLTWIN_UCI_DATA)
UCI    := $(if $(DATA),$(abspath $(DATA)),)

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
