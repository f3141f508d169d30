# The two commands of the README: `make bench` and `make test`. Both set up .venv first.
# `make check-wheel` builds the wheel and tries it in a fresh virtualenv outside the checkout (CI does).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: bench test quick setup system-deps clean check-wheel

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

check-wheel: setup
	scripts/check-wheel.sh $(BIN)/python

clean:
	rm -rf $(VENV) runs
