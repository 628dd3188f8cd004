# Two commands set everything up from nothing: `make demo` and `make test`.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out

.PHONY: all venv test demo bench bags clean

all: test

$(STAMP): requirements.txt requirements-lock.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt -c requirements-lock.txt 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e . 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider test

demo: $(STAMP)
	$(BIN)/excavator-payload demo --out $(OUT)/demo

bench: $(STAMP)
	$(BIN)/python -m excavator_payload.bench --out $(OUT)/bench

bags: $(STAMP)
	$(BIN)/python -m excavator_payload.simulation.reference --machine config/machine.yaml --out bags

clean:
	rm -rf $(VENV) build install log $(OUT) *.egg-info
