# The two commands of the README: `make bench` and `make test`. Both set up .venv first.
# `make check-wheel` builds the wheel and tries it in a fresh virtualenv outside the checkout (CI does).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: bench test quick setup system-deps clean check-wheel genesis

setup: $(STAMP)

$(STAMP): pyproject.toml constraints.txt
	scripts/system-deps.sh
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[all,test]'
	touch $(STAMP)

# the run's own table is dropped: `bench report` prints the same one and writes the plots
bench: setup
	$(BIN)/bench run --all --out runs/latest > /dev/null
	$(BIN)/bench report runs/latest

quick: setup
	$(BIN)/bench run --all --quick --force --out runs/quick

test: setup
	$(BIN)/python -m pytest -q

# the opt-in Genesis backend in its own ~5 GB virtualenv (torch), kept out of `make bench` and CI
genesis: .venv-genesis/.installed-stamp

.venv-genesis/.installed-stamp: pyproject.toml constraints-genesis.txt
	$(PYTHON) -m venv .venv-genesis
	.venv-genesis/bin/python -m pip install --quiet --upgrade pip
	.venv-genesis/bin/python -m pip install --quiet -c constraints-genesis.txt -e '.[all,genesis,test]'
	touch $@

check-wheel: setup
	scripts/check-wheel.sh $(BIN)/python

clean:
	rm -rf $(VENV) runs
