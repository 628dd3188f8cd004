# Two commands set everything up from nothing: `make demo` and `make test`.
# The repository is a colcon workspace: src/ holds the ROS 2 packages (excavator_payload,
# ament_python, and its interface package beside it).
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
OUT    ?= out
PKG    := src/excavator_payload

.PHONY: all venv test demo bench bags clean

all: test

$(STAMP): requirements.txt requirements-lock.txt $(PKG)/setup.py $(PKG)/setup.cfg $(PKG)/package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -r requirements.txt -c requirements-lock.txt 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	$(BIN)/pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation --use-pep517 -e $(PKG) 2>&1 | { grep -v 'is ignored: it is neither' || true; }
	touch $(STAMP)

venv: $(STAMP)

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider $(PKG)/test

demo: $(STAMP)
	$(BIN)/excavator-payload demo --out $(OUT)/demo

bench: $(STAMP)
	$(BIN)/python -m excavator_payload.bench --out $(OUT)/bench

bags: $(STAMP)
	$(BIN)/python -m excavator_payload.simulation.reference --machine $(PKG)/config/machine.yaml --out $(PKG)/bags

clean:
	rm -rf $(VENV) build install log $(OUT) $(PKG)/*.egg-info
