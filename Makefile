# Set-up is part of every target: the venv is created and the package installed on first use.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
DATA   ?= ../shared/data/uci-robot-execution-failures

.PHONY: run test bench setup clean

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test,ray]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/celltwin run

test: $(STAMP)
	CELLTWIN_UCI_DATA=$(abspath $(DATA)) $(BIN)/python -m pytest -q

bench: $(STAMP)
	CELLTWIN_UCI_DATA=$(abspath $(DATA)) $(BIN)/python bench/tick.py

clean:
	rm -rf $(VENV) build *.egg-info
